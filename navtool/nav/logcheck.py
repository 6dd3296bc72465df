"""What is done to a recording before the filter runs: units that make a fusion meaningless,
the GNSS clock, stale (frozen) fixes, a start long before the first fix, quantized sensors
(their noise), the magnetic declination. Each returns the corrected recording/config and
appends its warning."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from navtool.errors import DataError
from navtool.geodesy import geodetic_to_enu
from navtool.model import Origin, Recording, clock_rate_ns, null_island
from navtool.nav.config import FuseConfig


def _resolution(x: np.ndarray) -> float:
    """The step of a quantized signal (0 when it is not visibly quantized): the smallest
    difference between its distinct values, when they are few for the samples."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    # a quarter of the samples holding more distinct values than a fifth of all of them
    # settles it (the usual unquantized signal) at a quarter of the sort's cost
    head = x[: len(x) // 4 + 1]
    if len(x) > 1000 and len(np.unique(head)) > 0.2 * len(x):
        return 0.0
    u = np.unique(x)
    if len(u) < 3 or len(u) > 0.2 * len(x):
        return 0.0
    d = np.diff(u)
    q = float(np.min(d[d > 1e-12]))
    # every step a multiple of q: a quantizer, not just sparse float values
    return q if np.allclose(d / q, np.round(d / q), atol=0.02) else 0.0


def quantization(rec: Recording, cfg: FuseConfig, warnings: list[str]) -> FuseConfig:
    """Coarsely quantized signals (CAN: accel in 0.125 m/s², rate in 0.25 °/s, speed in whole
    km/h) carry a uniform rounding error of σ = q/√12 per sample (Widrow & Kollár,
    *Quantization Noise*, 2008): added to the noise model in quadrature."""
    n = cfg.noise
    new = {}
    rate = rec.imu.rate_hz or 100.0
    for key, arr in (
        ("accel_nd_mps2_rthz", rec.imu.accel_b_mps2),
        ("gyro_nd_rps_rthz", rec.imu.gyro_b_rps),
    ):
        q = max(_resolution(np.asarray(arr)[:, i]) for i in range(3))
        qd = q / np.sqrt(12.0) / np.sqrt(rate)  # white density of the rounding
        if qd > 0.3 * getattr(n, key):  # raises it by > 5 %
            new[key] = float(np.hypot(getattr(n, key), qd))
    if rec.wheel is not None:
        q = _resolution(rec.wheel.speed_mps) / np.sqrt(12)
        if q > 0.3 * n.wheel_speed_sigma_mps:
            new["wheel_speed_sigma_mps"] = float(np.hypot(n.wheel_speed_sigma_mps, q))
    if not new:
        return cfg
    warnings.append(
        "quantized sensor data: noise model raised for "
        + ", ".join(f"{k} {getattr(n, k):.3g} → {v:.3g}" for k, v in new.items())
    )
    return replace(cfg, noise=replace(n, **new))


def thin_fast_fixes(rec: Recording, cfg: FuseConfig, warnings: list[str]) -> Recording:
    """Positions faster than the filter's epochs (a GPS/INS unit's 100 Hz output given as
    fixes: KITTI's extract drives, an MTi-G's /position) one per epoch: each epoch of a fix
    is an epoch of every update, and at 100 Hz the no-sideslip and wheel updates taken as
    white went 10× overconfident while the fixes' errors, correlated over such spans, pulled
    the lever arms 30 m off (a simulated drive: 44 m RMS; at 10 Hz 0.95 m). Said."""
    g = rec.gnss
    if g is None or len(g) < 10:
        return rec
    t = np.asarray(g.t_ns, np.int64)
    step = int(round(1e9 / cfg.filter.epoch_hz))
    if float(np.median(np.diff(t))) >= 0.45 * step:  # (a 20 Hz receiver is fused as it is)
        return rec
    b = (t - t[0]) // step
    keep = np.r_[True, b[1:] != b[:-1]]
    warnings.append(
        f"{g.topic or 'gnss'}: fixes at {1e9 / float(np.median(np.diff(t))):.0f} Hz, faster "
        f"than the filter's {cfg.filter.epoch_hz:g} Hz epochs (a GPS/INS unit's output?): "
        f"one per epoch used ({int(keep.sum())} of {len(t)}); [filter] epoch_hz sets the rate"
    )
    return replace(rec, gnss=g.select(keep))


def null_island_fixes(rec: Recording, warnings: list[str]) -> Recording:
    """Fixes at 0° N 0° E (``model.null_island``) in a recording built through the API (a
    file's are no fix already, said by the reader): no fix, said; an origin there goes."""
    g = rec.gnss
    if g is None or not len(g):
        return rec
    zeros = (np.asarray(g.status) >= 0) & null_island(g.lat_deg, g.lon_deg)
    if not zeros.any():
        return rec
    warnings.append(
        f"{g.topic or 'gnss'}: {int(zeros.sum())} fixes at 0° N 0° E (a receiver's zeros "
        "before its first fix): taken as no fix"
    )
    o = rec.origin
    if o is not None and abs(o.lat_deg) + abs(o.lon_deg) < 1e-7:
        o = None  # (the first real fix's, as a file without an origin gets)
    status = np.where(zeros, -1, np.asarray(g.status)).astype(np.int8)
    return replace(rec, gnss=replace(g, status=status), origin=o)


def frozen_fixes(rec: Recording, warnings: list[str]) -> Recording:
    """Fixes that repeat the previous position exactly while the vehicle moves (wheel speed
    > 0.5 m/s, or without wheels the IMU turning or shaken) are a stale receiver
    output or a driver repeating its last message, not a measurement: left out, warned."""
    g = rec.gnss
    if g is None or len(g) < 3:
        return rec
    ok = g.has_fix
    lat, lon = np.asarray(g.lat_deg), np.asarray(g.lon_deg)
    same = np.r_[False, (lat[1:] == lat[:-1]) & (lon[1:] == lon[:-1])] & ok
    if not same.any():
        return rec
    if rec.wheel is not None and len(rec.wheel) > 1:
        tw = np.asarray(rec.wheel.t_ns)
        i = np.clip(np.searchsorted(tw, g.t_ns), 0, len(tw) - 1)
        moving = np.abs(np.asarray(rec.wheel.speed_mps)[i]) > 0.5
    else:
        # the IMU: turning (the window's mean rate > 3°/s off the rest rate: the mean, not the
        # samples' norms, which are the noise) or shaken beyond the log's own quiet level (a
        # roof IMU on an idling car reads 0.13 m/s² of engine vibration)
        ti = np.asarray(rec.imu.t_ns)
        gyr = np.asarray(rec.imu.gyro_b_rps)
        ac = np.linalg.norm(np.asarray(rec.imu.accel_b_mps2), axis=1)
        lo = np.searchsorted(ti, np.asarray(g.t_ns) - 500_000_000)
        hi = np.searchsorted(ti, np.asarray(g.t_ns) + 500_000_000)
        have = hi > lo + 2
        gm = np.array(
            [gyr[a:b].mean(axis=0) if h else np.zeros(3) for a, b, h in zip(lo, hi, have)]
        )
        sd = np.array([ac[a:b].std() if h else 0.0 for a, b, h in zip(lo, hi, have)])
        quiet = float(np.percentile(sd[have], 10)) if have.any() else 0.0
        # the rest rate: a bias, within 0.1 rad/s of zero (a car circling most of the log
        # would make the median window its turn rate)
        calm = have & (np.linalg.norm(gm, axis=1) < 0.1)
        rest = np.median(gm[calm], axis=0) if calm.any() else np.zeros(3)
        moving = have & ((np.linalg.norm(gm - rest, axis=1) > 0.05) | (sd > max(0.1, 3.0 * quiet)))
    # a run of repeated fixes that ends where it began (the next fix within 1 m of the
    # repeated one) is a vehicle standing still, whatever the IMU's vibration says: an RTK
    # receiver repeats a standing car's position to 1e-7°
    if ok.any():
        o = Origin(float(lat[ok][0]), float(lon[ok][0]), 0.0)
        pos = geodetic_to_enu(lat, lon, np.zeros_like(lat), o)
        d = np.diff(np.r_[0, same.astype(np.int8), 0])
        for a, b in zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]):
            nxt = b if b < len(lat) and ok[b] else None
            if nxt is not None and np.hypot(*(pos[nxt, :2] - pos[a - 1, :2])) < 1.0:
                moving[a:b] = False
    frozen = same & moving
    if not frozen.any():
        return rec
    status = np.asarray(g.status).copy()
    status[frozen] = -1
    warnings.append(
        f"{g.topic or 'gnss'}: {int(frozen.sum())} fixes repeat the previous position exactly "
        "while the vehicle moves (a stale receiver or driver output): left out"
    )
    return replace(rec, gnss=replace(g, status=status))


def hide_masked(rec: Recording, cfg: FuseConfig) -> tuple[Recording, int]:
    """``rec`` with the fixes inside the ``--gnss-outage`` windows (s from the first IMU
    sample) made no-fix, and how many usable fixes that hid. Hidden from every screen, not
    only from the filter: the clock, mounting and frozen-receiver screens had used them, so a
    masked window scored better than the same window missing from the log (the RTK car's
    silent outages: its mounting yaw from the receiver's speed went wrong across the gaps).
    """
    g = rec.gnss
    if g is None or not len(g) or not cfg.outages_s or rec.imu is None:
        return rec, 0
    masked = cfg.in_outage((np.asarray(g.t_ns) - int(rec.imu.t_ns[0])) * 1e-9)
    n = int((masked & g.has_fix).sum())
    if not masked.any():
        return rec, 0
    status = np.where(masked, -1, np.asarray(g.status)).astype(np.asarray(g.status).dtype)
    return replace(rec, gnss=replace(g, status=status)), n


def start_at_first_fix(rec: Recording, cfg: FuseConfig, warnings: list[str]):
    """A log that starts moving long before its first GNSS fix (a car manoeuvring out of a
    garage, a receiver still acquiring) gives the filter no start pose: heading, gyro bias
    and position would be guessed, and tens of seconds of dead reckoning from the guess are
    more than an EKF's linearization survives. The estimate then starts at the first usable
    fix, as a factor graph's prior would; the stretch before it is left out, with a warning.
    Outage windows stay on the clock of the log's first IMU sample."""
    g, imu, w = rec.gnss, rec.imu, rec.wheel
    if g is None or imu is None or w is None or not g.has_fix.any():
        return rec, cfg
    t0 = int(imu.t_ns[0])
    tg = (np.asarray(g.t_ns) - t0) * 1e-9
    ok = g.has_fix & ~cfg.in_outage(tg) & (tg >= 0)
    if not ok.any():
        return rec, cfg
    t_fix = float(tg[ok][0])
    tw = (np.asarray(w.t_ns) - t0) * 1e-9
    moving = np.abs(np.asarray(w.speed_mps)[tw < t_fix]) > 0.5
    if t_fix < 10.0 or moving.sum() < 5:
        return rec, cfg
    cut = t0 + int(round((t_fix - 0.5) * 1e9))
    big = np.iinfo(np.int64).max
    parts = {k: getattr(rec, k) for k in ("imu", "mag", "wheel", "gnss")}
    rec = replace(rec, **{k: v.window(cut, big) for k, v in parts.items() if v is not None})
    shift = (int(rec.imu.t_ns[0]) - t0) * 1e-9
    warnings.append(
        f"the vehicle moves for {t_fix:.0f} s before the first GNSS fix: its start pose is "
        f"unknown, so the fused solution starts at the first fix ({t_fix:.1f} s into the log)"
    )
    return rec, replace(cfg, outages_s=tuple((a - shift, d) for a, d in cfg.outages_s))


def check_units(rec: Recording, cfg: FuseConfig, calib, warnings: list[str]) -> None:
    """Units that make the fusion meaningless (accelerometer in g or mg, gyro in deg/s, wheel
    speed in km/h) stop it with the mapping fix; the harmless ones (magnetometer scale: only
    its direction is used; FRD axes: the mounting is measured) are warnings."""
    from navtool.info import sanity_warnings

    fatal = ("accelerometer magnitude", "gyro values", "speed reaches", "latitude/longitude in",
             "GNSS heights of")  # fmt: skip
    ratio = cfg.vehicle.steering_ratio != 1.0  # a steering-wheel angle, as configured
    if not ratio:  # a road-wheel angle can never pass π/2
        fatal += ("steering angle values",)
    has_acal = calib is not None and "accel" in calib.sections
    for w in sanity_warnings(rec):
        body = w.split(": ", 1)[-1]
        if body.startswith("accelerometer axis") and "exactly 0" in body:
            # (its gravity or its motion is missing: no strapdown solution without it)
            raise DataError(f"{w}; fusion stopped")
        if body.startswith(fatal) and not (has_acal and "accelerometer" in w):
            raise DataError(f"{w}; fusion stopped")
        if "gravity reads on -z" in w or (ratio and body.startswith("steering angle values")):
            continue
        if "magnetometer reads 0 in every sample" in body:  # the magnetometer screen says so
            continue
        warnings.append(w)


def check_clocks(rec: Recording) -> None:
    """Every stream's span meets the IMU's (within a minute): one that does not is on
    another clock (a device's time since boot beside UTC, GPS time beside a 1970 epoch),
    and fused as stamped the log spans years (a grid of 132 GiB). One line, exit 2, with
    the spans and how to shift a stream."""
    from navtool.errors import DataError

    if rec.imu is None or len(rec.imu) < 2:
        return
    for name, s, lo, hi in (("IMU", rec.imu, 2e-5, 1.0), ("GNSS", rec.gnss, 1e-3, 300.0),
                            ("wheel", rec.wheel, 5e-5, 60.0), ("magnetometer", rec.mag, 5e-5,
                            60.0)):  # fmt: skip
        if s is None or len(s) < 3:
            continue
        dt = float(np.median(np.diff(np.asarray(s.t_ns, np.int64)))) * 1e-9
        if lo <= dt <= hi or dt <= 0:
            continue
        if dt < lo and name == "IMU":
            from navtool.io.cleanup import restamp_batches

            got = restamp_batches(np.asarray(s.t_ns, np.int64))
            if got is not None:  # (a Recording built by hand: files are re-stamped on reading)
                k, per = got[1]
                raise DataError(
                    f"{s.topic or name}: its samples come stamped in batches of {k} every "
                    f"{per * 1e3:.3g} ms (a driver stamping each read on arrival): spread them "
                    f"{per / k * 1e3:.3g} ms apart, or read the file with navtool.load, which "
                    "does"
                )
        # an IMU every 10 s, or at 100 kHz: a time column in ms read as s (or µs as ms)
        guess = "ms or µs read as s?" if dt > hi else "s read as ms or µs?"
        raise DataError(
            f"{s.topic or name}: its samples are {dt:.3g} s apart ({1.0 / dt:.3g} Hz), a rate "
            f"no {name} has: the time column's unit is wrong ({guess}): give its unit in the "
            'mapping (time = { column = ..., unit = "ms" })'
        )
    a, b = int(rec.imu.t_ns[0]), int(rec.imu.t_ns[-1])
    for name, s, key in (("GNSS", rec.gnss, "gnss_time_offset"), ("wheel", rec.wheel,
                         "wheel_time_offset"), ("magnetometer", rec.mag, None)):  # fmt: skip
        if s is None or len(s) == 0:
            continue
        c, d = int(s.t_ns[0]), int(s.t_ns[-1])
        gap = max(c - b, a - d)
        if gap <= 60_000_000_000:
            continue
        how = (
            f"[filter] {key} = {(a - c) * 1e-9:.3f} (seconds added to its stamps)"
            if key
            else "its stamps shifted"
        )
        raise DataError(
            f"{s.topic or name}: stamped {c * 1e-9:.3f}–{d * 1e-9:.3f} s, the IMU "
            f"({rec.imu.topic or 'imu'}) {a * 1e-9:.3f}–{b * 1e-9:.3f} s: {gap * 1e-9:.0f} s "
            f"apart, on different clocks (a device's time since boot beside UTC?): put them "
            f'on one (a bag\'s record time: time = "log" in a --mapping file; or {how})'
        )


CLOCK_FINE_CORRELATION = 0.95  # the least correlation a latency is held from
CLOCK_FINE_CHORD_S = 0.5  # … and the accelerometer's match only on chords this short (RTK)


def _fine(est) -> bool:
    """A correlation's latency good to a few hundredths of a second: the wheel speed against
    the fixes' speed, or the accelerometer against an RTK track's speed change (0.5 s chords).
    On metre-level fixes (2 s chords) the accelerometer's was 0.10-0.14 s off the simulated
    consumer minutes' 0.15 s latency, the gyro's course-rate match 0.56 s; the wheels' 0-0.12."""
    if est.correlation < CLOCK_FINE_CORRELATION:
        return False
    if est.signal.startswith("wheel speed"):
        return True
    return est.signal.startswith("accelerometer") and 0.0 < est.chord_s <= CLOCK_FINE_CHORD_S


def gnss_clock(rec: Recording, cfg: FuseConfig, warnings: list[str]):
    """Put the GNSS stamps on the IMU clock (``filter.gnss_time_offset``): (recording, offset
    applied s, latency left after it where a correlation measured it well (``_fine``) — s; 0
    when the shift was that estimate; None otherwise, or an offset given). The latency left
    is held by the causal filter (``pipeline``): its own time-offset state, free from a moving
    start, locks wrongly."""
    from navtool.errors import ConfigError
    from navtool.nav.timesync import apply_offset, estimate_gnss_offset

    want = cfg.filter.gnss_time_offset
    if rec.gnss is None or rec.imu is None:
        return rec, 0.0, None
    rec = gnss_rate(rec, cfg)
    if want == "auto":
        ahead = float(cfg.vehicle.gnss_lever_m[0])
        est = estimate_gnss_offset(rec, antenna_ahead_m=ahead)
        if est is None or est.correlation < 0.8:
            leap = _leap_second_offset(rec, ahead)
            if leap is not None:
                off, r = leap
                warnings.append(
                    f"{rec.gnss.topic or 'gnss'}: the GNSS stamps are {off:+.2f} s off the IMU "
                    f"clock — the GPS − UTC leap seconds: one of the two is GPS time, the "
                    f"other UTC (correlation {r:.3f} there, none within ±10 s): shifted; fix "
                    "the recorder's time scale, or set --gnss-time-offset to override"
                )
                return apply_offset(rec, off), off, None
        if est is None or est.correlation < 0.8:
            return rec, 0.0, None
        # below 0.25 s the estimate is within what an antenna lever not configured exactly
        # shifts it by: not applied to the stamps
        if abs(est.offset_s) < 0.25:
            return rec, 0.0, (est.offset_s if _fine(est) else None)
        warnings.append(
            f"{rec.gnss.topic or 'gnss'}: the GNSS stamps are {est.offset_s:+.2f} s off the IMU "
            f"clock ({est.signal}, correlation {est.correlation:.3f} over {est.samples} fixes): "
            "shifted; set [filter] gnss_time_offset (or --gnss-time-offset 0) to override"
        )
        return apply_offset(rec, est.offset_s), est.offset_s, (0.0 if _fine(est) else None)
    try:
        off = float(want)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'gnss_time_offset = {want!r}: use "auto" or seconds') from exc
    return ((apply_offset(rec, off), off) if off else (rec, 0.0)) + (None,)


def clock_ppm(cfg: FuseConfig) -> float:
    """The IMU clock's rate against the fixes' that ``gnss_rate`` applies, ppm (positive:
    the IMU's runs fast; 0: none)."""
    ppm = cfg.filter.gnss_clock_ppm
    return float(ppm) if isinstance(ppm, (int, float)) else 0.0


def gnss_rate(rec: Recording, cfg: FuseConfig) -> Recording:
    """The GNSS stamps re-stamped onto the IMU clock's rate (``filter.gnss_clock_ppm``): a fix
    stamped t is at t + ppm·1e-6·(t − t0) on the IMU's clock, t0 its first sample — what a
    logger clock not disciplined to GPS time does against fixes stamped in GPS time (or the
    reverse). The constant offset is left to ``gnss_clock``."""
    ppm = clock_ppm(cfg)
    if not ppm or rec.gnss is None or rec.imu is None:
        return rec
    t0 = int(rec.imu.t_ns[0])
    t = np.asarray(rec.gnss.t_ns, np.int64)
    t = t + clock_rate_ns(t, ppm, t0)
    return replace(rec, gnss=replace(rec.gnss, t_ns=t))


def _leap_second_offset(rec: Recording, ahead: float) -> tuple[float, float] | None:
    """(offset s, correlation) when the GNSS stamps sit the GPS − UTC leap seconds (18 s
    since 2017) off the IMU's, give or take a receiver's latency: the classic of a driver
    stamping GPS time into a UTC log (or the reverse), beyond the ±10 s the correlation
    searches (the RTK car shifted by 18 s: 275 of 1080 fixes refused, no offset found).
    Tried only where the first search found nothing good. The fixes' motion is scored
    within 2 s of 0 and of ±leap (``timesync.lag_scores``: the wheel speed, standstills
    included, else the accelerometer); a leap that matches clearly (≥ 0.8, and 0.2 above
    both others) is taken, refined by the latency search about it where that finds a peak
    (simulated 3 min drives 18 s off: 0.82–0.95 at the leap, ≤ 0.29 elsewhere — a peak
    in ±2 s of it alone was too flat to tell on them)."""
    from navtool.io.gpstime import leap_s
    from navtool.nav.timesync import apply_offset, estimate_gnss_offset, lag_scores

    g = rec.gnss
    if g is None or not len(g) or rec.imu is None or rec.imu.duration_s < 90.0:
        return None
    leap = float(leap_s(float(g.t_ns[0]) * 1e-9 + 18.0))
    lags = np.arange(-leap - 2.0, leap + 2.0 + 1e-9, 0.25)
    got = lag_scores(rec, lags)
    if got is None:
        return None
    sc = got[0]
    near = {c: float(np.max(sc[np.abs(lags - c) <= 2.0])) for c in (0.0, leap, -leap)}
    best = max(near, key=near.get)
    margin = near[best] - max(v for c, v in near.items() if c != best)
    if best == 0.0 or near[best] < 0.8 or margin < 0.2:
        return None
    est = estimate_gnss_offset(apply_offset(rec, best), 2.0, ahead)
    if est is not None and est.correlation >= 0.9:
        return best + est.offset_s, est.correlation
    return best, near[best]


def wheel_clock(rec: Recording, cfg: FuseConfig, warnings: list[str]):
    """Put the wheel-speed stamps on the IMU clock (``filter.wheel_time_offset``)."""
    from navtool.errors import ConfigError
    from navtool.nav.timesync import apply_offset, estimate_wheel_offset

    want = cfg.filter.wheel_time_offset
    if rec.wheel is None or rec.imu is None:
        return rec, 0.0
    if want == "auto":
        if not cfg.vehicle.ground:
            # (the estimate matches the accelerometer's forward specific force with the
            # speed's change: a ground vehicle's; a multirotor's thrust stays along its
            # body z whatever it accelerates, and the match found 0.8 s in a simulated
            # flight without any offset)
            return rec, 0.0
        est = estimate_wheel_offset(rec)
        # the estimate scatters up to 0.05 s on simulated drives without any offset (road
        # grade, short logs); below 0.075 s a shift is not worth its risk
        if est is None or abs(est.offset_s) < 0.075:
            return rec, 0.0
        warnings.append(
            f"{rec.wheel.topic or 'wheel'}: the wheel-speed stamps are {est.offset_s:+.2f} s off "
            f"the IMU clock ({est.signal}, correlation {est.correlation:.3f}): shifted; set "
            "[filter] wheel_time_offset (0 to keep the stamps) to override"
        )
        return apply_offset(rec, est.offset_s, "wheel"), est.offset_s
    try:
        off = float(want)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'wheel_time_offset = {want!r}: use "auto" or seconds') from exc
    return (apply_offset(rec, off, "wheel"), off) if off else (rec, 0.0)


def declination(cfg: FuseConfig, inp, warnings: list[str]) -> FuseConfig:
    """Resolve ``magnetic_declination_deg = "auto"`` with the World Magnetic Model."""
    from navtool.errors import ConfigError
    from navtool.geodesy import magnetic_declination_deg

    d = cfg.filter.magnetic_declination_deg
    if d == "auto":
        o = inp.origin
        val = None
        if inp.has_mag and (o.lat_deg, o.lon_deg) != (0.0, 0.0):
            val = magnetic_declination_deg(o.lat_deg, o.lon_deg, o.alt_m, inp.t0_ns)
        if val is None and inp.has_mag:
            warnings.append(
                "magnetic declination unknown (no geodetic origin): 0° assumed; set --declination"
            )
        return cfg.with_filter(magnetic_declination_deg=float(val or 0.0))
    try:
        return cfg.with_filter(magnetic_declination_deg=float(d))
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'magnetic_declination_deg = {d!r}: use "auto" or degrees') from exc
