"""What is done to a recording before the filter runs: units that make a fusion meaningless,
the GNSS clock, stale (frozen) fixes, a start long before the first fix, quantized sensors
(their noise), the magnetic declination. Each returns the corrected recording/config and
appends its warning."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from navtool.errors import DataError
from navtool.geodesy import geodetic_to_enu
from navtool.model import Origin, Recording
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

    fatal = ("accelerometer magnitude", "gyro values", "speed reaches")
    ratio = cfg.vehicle.steering_ratio != 1.0  # a steering-wheel angle, as configured
    if not ratio:  # a road-wheel angle can never pass π/2
        fatal += ("steering angle values",)
    has_acal = calib is not None and "accel" in calib.sections
    for w in sanity_warnings(rec):
        body = w.split(": ", 1)[-1]
        if body.startswith(fatal) and not (has_acal and "accelerometer" in w):
            raise DataError(f"{w}; fusion stopped")
        if "gravity reads on -z" in w or (ratio and body.startswith("steering angle values")):
            continue
        warnings.append(w)


def gnss_clock(rec: Recording, cfg: FuseConfig, warnings: list[str]):
    """Put the GNSS stamps on the IMU clock (``filter.gnss_time_offset``)."""
    from navtool.errors import ConfigError
    from navtool.nav.timesync import apply_offset, estimate_gnss_offset

    want = cfg.filter.gnss_time_offset
    if rec.gnss is None or rec.imu is None:
        return rec, 0.0
    if want == "auto":
        ahead = float(cfg.vehicle.gnss_lever_m[0])
        est = estimate_gnss_offset(rec, antenna_ahead_m=ahead)
        if est is None:
            leap = _leap_second_offset(rec, ahead)
            if leap is not None:
                off, r = leap
                warnings.append(
                    f"{rec.gnss.topic or 'gnss'}: the GNSS stamps are {off:+.2f} s off the IMU "
                    f"clock — the GPS − UTC leap seconds: one of the two is GPS time, the "
                    f"other UTC (correlation {r:.3f} there, none within ±10 s): shifted; fix "
                    "the recorder's time scale, or set --gnss-time-offset to override"
                )
                return apply_offset(rec, off), off
        # below 0.25 s the estimate is within what an antenna lever not configured exactly
        # shifts it by: not applied
        if est is None or est.correlation < 0.8 or abs(est.offset_s) < 0.25:
            return rec, 0.0
        warnings.append(
            f"{rec.gnss.topic or 'gnss'}: the GNSS stamps are {est.offset_s:+.2f} s off the IMU "
            f"clock ({est.signal}, correlation {est.correlation:.3f} over {est.samples} fixes): "
            "shifted; set [filter] gnss_time_offset (or --gnss-time-offset 0) to override"
        )
        return apply_offset(rec, est.offset_s), est.offset_s
    try:
        off = float(want)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f'gnss_time_offset = {want!r}: use "auto" or seconds') from exc
    return (apply_offset(rec, off), off) if off else (rec, 0.0)


def _leap_second_offset(rec: Recording, ahead: float) -> tuple[float, float] | None:
    """(offset s, correlation) when the GNSS stamps sit the GPS − UTC leap seconds (18 s
    since 2017) off the IMU's, give or take a receiver's latency: the classic of a driver
    stamping GPS time into a UTC log (or the reverse), beyond the ±10 s the correlation
    searches (the RTK car shifted by 18 s: 275 of 1080 fixes refused, no offset found).
    Tried only where the first search found nothing; a clear peak within 2 s of ±leap."""
    from navtool.io.gpstime import leap_s
    from navtool.nav.timesync import apply_offset, estimate_gnss_offset

    g = rec.gnss
    if g is None or not len(g) or rec.imu is None or rec.imu.duration_s < 90.0:
        return None
    leap = float(leap_s(float(g.t_ns[0]) * 1e-9 + 18.0))
    best = None
    for sign in (1.0, -1.0):
        est = estimate_gnss_offset(apply_offset(rec, sign * leap), 2.0, ahead)
        if est is not None and est.correlation >= 0.9:
            if best is None or est.correlation > best[1]:
                best = (sign * leap + est.offset_s, est.correlation)
    return best


def wheel_clock(rec: Recording, cfg: FuseConfig, warnings: list[str]):
    """Put the wheel-speed stamps on the IMU clock (``filter.wheel_time_offset``)."""
    from navtool.errors import ConfigError
    from navtool.nav.timesync import apply_offset, estimate_wheel_offset

    want = cfg.filter.wheel_time_offset
    if rec.wheel is None or rec.imu is None:
        return rec, 0.0
    if want == "auto":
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


IMU_GAP_S = 0.5  # an IMU gap the preintegration takes as one long interval, s
MAX_IMU_BRIDGE_S = 3.0  # an IMU gap bridged by interpolation at most, s


def bridge_imu_gaps(rec: Recording, warnings: list[str]) -> tuple[Recording, list]:
    """``rec`` with IMU dropouts of 0.5-3 s (a recorder that lost messages) filled with
    samples at the IMU's rate, interpolated linearly between the samples on either side,
    and the spans filled ((start, end) s from the first sample). Before, any gap over 0.5 s
    stopped the fusion (exit 2: "split the log"): an hour's drive lost to one hiccup. The
    filter there coasts on the interpolated motion with the other sensors' help, its
    covariance opened for what interpolation can miss (``inputs.gap_noise``: without it a
    2 s gap while accelerating, interpolated to 0.2 m/s², made the smoother refuse 34 of 60
    fixes, 7.6 m off; with it 1.3 m). Longer gaps still stop it: interpolated over seconds,
    a turn or a stop is invented (a 4.5 s gap: 12 m)."""
    imu = rec.imu
    if imu is None or len(imu) < 3:
        return rec, []
    t = np.asarray(imu.t_ns, np.int64)
    dt = np.diff(t) * 1e-9
    gaps = np.nonzero(dt > IMU_GAP_S)[0]
    if not len(gaps):
        return rec, []
    name = imu.topic or "imu"
    t0 = int(t[0])
    big = gaps[dt[gaps] > MAX_IMU_BRIDGE_S]
    if len(big):
        i = int(big[np.argmax(dt[big])])
        raise DataError(
            f"{name}: IMU gap of {dt[i]:.2f} s at {(t[i] - t0) * 1e-9:.1f} s from the start; "
            f"gaps up to {MAX_IMU_BRIDGE_S:g} s are bridged, a longer one would invent the "
            "motion in it: split the log there (or cut it with a shorter time window)"
        )
    step = int(round(float(np.median(dt)) * 1e9))
    new_t = [t]
    for i in gaps:
        k = int((t[i + 1] - t[i]) // step)
        new_t.append(t[i] + step * np.arange(1, k))
    tt = np.unique(np.concatenate(new_t))
    x = tt.astype(float)
    xp = t.astype(float)

    def interp(a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, float)
        return np.stack([np.interp(x, xp, a[:, c]) for c in range(a.shape[1])], axis=1)

    q = None
    if imu.quat_nb_xyzw is not None:
        q = interp(imu.quat_nb_xyzw)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
    filled = replace(
        imu,
        t_ns=tt,
        accel_b_mps2=interp(imu.accel_b_mps2),
        gyro_b_rps=interp(imu.gyro_b_rps),
        quat_nb_xyzw=q,
    )
    spans = [((t[i] - t0) * 1e-9, (t[i + 1] - t0) * 1e-9) for i in gaps]
    where = ", ".join(f"{a:.1f} s ({b - a:.2f} s)" for a, b in spans[:5])
    more = f" and {len(spans) - 5} more" if len(spans) > 5 else ""
    warnings.append(
        f"{name}: {len(spans)} IMU gap(s) over {IMU_GAP_S:g} s, at {where}{more}: bridged "
        "with samples interpolated between their ends and the covariance opened for what "
        "they miss; the solution there rests on the other sensors (metres off in a turn "
        "or a stop without them; check the recorder: dropped messages)"
    )
    return replace(rec, imu=filled), spans


def wheel_spikes(rec: Recording, warnings: list[str]) -> Recording:
    """``rec`` without wheel-speed samples that leave both their neighbours: beyond
    max(1.5 m/s, 25 %) from the median of the five about them, which a speed through any
    acceleration passes (monotone over five samples: the median is the middle one). A CAN
    glitch (one sample at 0 or 70 m/s at speed) is not a speed: two of them in a 47 min
    drive's first outage took its median drift 0.44 → 23 % (the odometry σ measured from the
    innovations went 10× up and the wheel clock was lost)."""
    w = rec.wheel
    if w is None or len(w) < 5:
        return rec
    from navtool.nav.standstill import neighbour_median

    v = np.asarray(w.speed_mps, float)
    med = neighbour_median(v)
    spike = np.abs(v - med) > np.maximum(1.5, 0.25 * np.abs(med))
    if not spike.any():
        return rec
    t0 = int(rec.imu.t_ns[0]) if rec.imu is not None else int(w.t_ns[0])
    at = ", ".join(
        f"{v[i]:.1f} m/s at {(w.t_ns[i] - t0) * 1e-9:.1f} s (neighbours {med[i]:.1f})"
        for i in np.nonzero(spike)[0][:3]
    )
    more = f" and {int(spike.sum()) - 3} more" if spike.sum() > 3 else ""
    warnings.append(
        f"{w.topic or 'wheel'}: {int(spike.sum())} wheel-speed sample(s) far from their "
        f"neighbours left out ({at}{more}): glitches on the bus, not speeds"
    )
    return replace(rec, wheel=w.select(~spike))


IMU_SPIKE_FLOOR = (50.0, 5.0)  # m/s², rad/s: a one-sample jump a glitch is at least
IMU_SPIKE_TIMES = 20.0  # … and this many times the second's typical sample-to-sample step


def _one_sample_spikes(x: np.ndarray, floor: float, block: int) -> np.ndarray:
    """(N,) bool: samples that jump away from both neighbours and back (the neighbours agree)
    by more than ``floor`` and ``IMU_SPIKE_TIMES`` × the median |step| of their block of
    ``block`` samples (vibration at the Nyquist rate alternates ±A every sample: no spike)."""
    n = len(x)
    out = np.zeros(n, bool)
    if n < 3:
        return out
    d1 = x[1:-1] - x[:-2]
    d2 = x[1:-1] - x[2:]
    big = np.minimum(np.abs(d1), np.abs(d2))
    cand = (big > floor) & (np.sign(d1) == np.sign(d2))
    if not cand.any():  # the usual log: nothing near the floor, no block statistics needed
        return out
    cand &= np.abs(x[2:] - x[:-2]) < 0.25 * big
    step = np.abs(np.diff(x))
    nb = -(-len(step) // block)
    padded = np.empty(nb * block)
    padded[: len(step)] = step
    padded[len(step) :] = step[-1]
    typ = np.repeat(np.median(padded.reshape(nb, block), axis=1), block)[1 : n - 1]
    out[1:-1] = cand & (big > IMU_SPIKE_TIMES * typ)
    return out


def imu_spikes(rec: Recording, warnings: list[str]) -> Recording:
    """``rec`` with one-sample IMU glitches (a saturated or bit-flipped sample: +30 rad/s for
    10 ms is 17° of heading the vehicle never turned) replaced by the mean of their
    neighbours. One such gyro sample in a GNSS outage of the RTK car put the smoothed path
    29 m off and the causal 140 m; an accelerometer one made the smoother refuse 30 fixes.
    A shock (a pothole) lasts several samples and rings: not taken for one."""
    imu = rec.imu
    if imu is None or len(imu) < 10:
        return rec
    rate = (len(imu) - 1) / max(imu.duration_s, 1e-9)
    block = max(int(round(rate)), 10)
    fixed = {}
    counts = []
    for key, floor, unit in (
        ("accel_b_mps2", IMU_SPIKE_FLOOR[0], "m/s²"),
        ("gyro_b_rps", IMU_SPIKE_FLOOR[1], "rad/s"),
    ):
        a = np.array(getattr(imu, key), float)
        hit = np.zeros(len(a), bool)
        for c in range(3):
            s = _one_sample_spikes(a[:, c], floor, block)
            if s.any():
                i = np.nonzero(s)[0]
                a[i, c] = 0.5 * (a[i - 1, c] + a[i + 1, c])
                hit |= s
        if hit.any():
            fixed[key] = a
            t = (imu.t_ns[np.nonzero(hit)[0][0]] - imu.t_ns[0]) * 1e-9
            counts.append(f"{int(hit.sum())} {key.split('_')[0]} (first at {t:.1f} s, {unit})")
    if not fixed:
        return rec
    warnings.append(
        f"{imu.topic or 'imu'}: one-sample glitches replaced by their neighbours' mean: "
        f"{', '.join(counts)}: a saturated or corrupted sample, not motion (check the "
        "sensor's range and the recorder)"
    )
    return replace(rec, imu=replace(imu, **fixed))
