"""Sample-level faults of the sensor streams, repaired or refused before the filter runs:
samples a frozen sensor or driver repeats, IMU dropouts (bridged up to 3 s), one-sample
glitches of the IMU and the wheel speed. Each returns the corrected recording and appends
its warning."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from navtool.errors import DataError
from navtool.model import Recording, seconds

IMU_GAP_S = 0.5  # an IMU gap the preintegration takes as one long interval, s
MAX_IMU_BRIDGE_S = 3.0  # an IMU gap bridged by interpolation at most, s
FROZEN_IMU_S = 0.5  # the same IMU sample repeated this long: a frozen sensor or driver, s
FROZEN_MAG_S = 2.0  # … a magnetometer (held between 10 Hz updates is normal), s


def _parts(t_ns: np.ndarray, gap_before, gap_after=None) -> str:
    """The ``--time-window`` options of the pieces of a log cut at its long gaps: a gap
    from sample ``gap_before[k]`` to ``gap_after[k]`` (default: the next sample)."""
    ends = list(gap_before)
    starts = [i + 1 for i in ends] if gap_after is None else list(gap_after)
    t0 = int(t_ns[0])
    s = lambda i: (t_ns[i] - t0) * 1e-9  # noqa: E731
    edges = [0, *starts]
    stops = [*ends, len(t_ns) - 1]
    return ", ".join(
        f"--time-window {np.floor(s(a) * 10) / 10:g}:{np.ceil(s(b) * 10) / 10:g}"
        for a, b in zip(edges, stops)
    )


def _repeat_runs(t_ns: np.ndarray, x: np.ndarray, min_s: float) -> list[tuple[int, int]]:
    """(first, last) sample indices of runs where every channel repeats the previous sample
    exactly for longer than ``min_s``."""
    same = np.all(x[1:] == x[:-1], axis=1)
    d = np.diff(np.r_[0, same.astype(np.int8), 0])
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0]  # same[a:b] → samples a..b
    dur = (t_ns[ends] - t_ns[starts]) * 1e-9
    return [(int(a), int(b)) for a, b, s in zip(starts, ends, dur) if s > min_s]


def _without_repeats(n: int, runs: list[tuple[int, int]]) -> np.ndarray:
    """(n,) mask keeping each run's first sample and dropping its repeats."""
    keep = np.ones(n, bool)
    for a, b in runs:
        keep[a + 1 : b + 1] = False
    return keep


def frozen_sensors(rec: Recording, warnings: list[str]) -> Recording:
    """Samples that repeat the previous one exactly, every channel, for longer than a real
    sensor's noise allows (a driver re-sending its last message, a sensor that stopped): the
    IMU's over 0.5 s, the magnetometer's over 2 s. Measured: no IMU of the real logs in
    ``tests/data`` repeats a sample beyond 0.04 s (the CANedge's, quantized in 0.125 m/s² and
    0.25 °/s steps, included); a magnetometer held between 10 Hz updates 0.1 s. The repeated
    IMU samples are left out, so the gap bridge (≤ 3 s) or its error (longer) takes over; an
    IMU frozen through the log stops the fusion. (A magnetometer constant through the log is
    the magnetometer screen's.)"""
    imu = rec.imu
    if imu is not None and len(imu) > 10:
        t = np.asarray(imu.t_ns, np.int64)
        x = np.c_[np.asarray(imu.accel_b_mps2), np.asarray(imu.gyro_b_rps)]
        name = imu.topic or "imu"
        runs = _repeat_runs(t, x, FROZEN_IMU_S)
        frozen = sum(b - a for a, b in runs)
        if frozen >= 0.9 * (len(t) - 1):
            raise DataError(
                f"{name}: the IMU repeats one sample through the log (a frozen sensor or "
                "driver): nothing to fuse; check the IMU driver or the mapped topic"
            )
        if runs:
            long = [(a, b) for a, b in runs if (t[b] - t[a]) * 1e-9 > MAX_IMU_BRIDGE_S]
            if long:
                a, b = max(long, key=lambda r: t[r[1]] - t[r[0]])
                raise DataError(
                    f"{name}: the IMU repeats one sample for {(t[b] - t[a]) * 1e-9:.1f} s at "
                    f"{(t[a] - t[0]) * 1e-9:.1f} s from the start (a frozen sensor or driver); "
                    f"up to {MAX_IMU_BRIDGE_S:g} s are bridged: fuse the parts apart "
                    f"({_parts(t, [a], [b])})"
                )
            keep = _without_repeats(len(t), runs)
            total = sum((t[b] - t[a]) * 1e-9 for a, b in runs)
            warnings.append(
                f"{name}: the IMU repeats one sample for {total:.1f} s "
                f"in {len(runs)} run(s) (first at {(t[runs[0][0]] - t[0]) * 1e-9:.1f} s; a frozen "
                "sensor or driver): the repeats left out, bridged as IMU gaps"
            )
            rec = replace(rec, imu=imu.select(keep))
    mag = rec.mag
    if mag is not None and len(mag) > 10:
        t = np.asarray(mag.t_ns, np.int64)
        f = np.asarray(mag.field_b_T)
        runs = _repeat_runs(t, f, FROZEN_MAG_S)
        frozen = sum(b - a for a, b in runs)
        if runs and frozen < 0.9 * (len(t) - 1):
            keep = _without_repeats(len(t), runs)
            warnings.append(
                f"{mag.topic or 'mag'}: the magnetometer repeats one sample for "
                f"{sum((t[b] - t[a]) * 1e-9 for a, b in runs):.1f} s in {len(runs)} run(s) (a "
                "frozen sensor or driver): the repeats left out"
            )
            rec = replace(rec, mag=mag.select(keep))
    return rec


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
        a = (t[i] - t0) * 1e-9
        raise DataError(
            f"{name}: IMU gap of {dt[i]:.2f} s at {a:.1f} s from the start; gaps up to "
            f"{MAX_IMU_BRIDGE_S:g} s are bridged, a longer one would invent the motion in it: "
            f"fuse the parts apart ({_parts(t, big)})"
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


DROPOUT_ACCEL_MPS2 = 15.0  # a step in wheel speed faster than any braking or acceleration
DROPOUT_STEP_MPS = 3.0  # … and at least this large
DROPOUT_MAX_S = 30.0  # a run longer than this between such steps is left to the other checks


def wheel_dropouts(rec: Recording, warnings: list[str]) -> Recording:
    """``rec`` without runs of wheel-speed samples entered and left by steps no vehicle makes
    (≥ 3 m/s at ≥ 15 m/s², 1.5 g, each way, the speed coming back to where it left within
    what ≤ 3 m/s² could change it): a CAN timeout filled with zeros, a signal's "invalid"
    value, a gateway repeating a stale frame. Fused, five seconds of 0 m/s at 19 m/s were a
    standstill (the IMU is quiet at a steady cruise): zero-velocity updates through them,
    665 m RMS on a simulated drive. Left out (the wheel speed is missing there), said."""
    w = rec.wheel
    if w is None or len(w) < 5:
        return rec
    v = np.asarray(w.speed_mps, float)
    t = seconds(w.t_ns, int(w.t_ns[0]))
    dv, dt = np.diff(v), np.maximum(np.diff(t), 1e-6)
    jumps = np.nonzero((np.abs(dv) > DROPOUT_STEP_MPS) & (np.abs(dv) > DROPOUT_ACCEL_MPS2 * dt))[0]
    drop = np.zeros(len(v), bool)
    runs = []
    i = 0
    while i < len(jumps):
        a = jumps[i]  # the run starts at sample a + 1
        back = None
        for k in range(i + 1, len(jumps)):
            j = jumps[k]
            span = t[j + 1] - t[a]
            if span > DROPOUT_MAX_S:
                break
            tol = max(DROPOUT_STEP_MPS, 0.3 * abs(v[a])) + 3.0 * span
            if np.sign(dv[j]) == -np.sign(dv[a]) and abs(v[j + 1] - v[a]) <= tol:
                back = k
                break
        if back is None:
            # no way back: a signal that dropped to zero and stayed (the sensor lost, a
            # default decoded), or came alive at speed after zeros — those zeros, to where
            # they end; a real stop is never entered or left by such a step
            z = np.abs(v) < 0.05
            lo = hi = None
            if dv[a] < 0 and z[a + 1]:
                lo = a + 1
                hi = lo + int(np.argmin(z[lo:])) if not z[lo:].all() else len(v)
            elif dv[a] > 0 and z[a]:
                hi = a + 1
                lo = hi - (int(np.argmin(z[:hi][::-1])) if not z[:hi].all() else hi)
            if lo is not None and hi - lo >= 2:
                drop[lo:hi] = True
                runs.append((t[lo], t[hi - 1] - t[lo], v[lo - 1] if lo else 0.0, 0.0))
            i += 1
            continue
        j = jumps[back]
        drop[a + 1 : j + 1] = True
        runs.append((t[a + 1], t[j + 1] - t[a + 1], v[a], v[a + 1]))
        i = back + 1
    if not runs:
        return rec
    t0 = seconds(w.t_ns[:1], int(rec.imu.t_ns[0]))[0] if rec.imu is not None else 0.0
    at = ", ".join(
        f"{t0 + s:.1f} s for {d:.1f} s ({x:.1f} → {y:.1f} m/s)" for s, d, x, y in runs[:3]
    )
    more = f" and {len(runs) - 3} more" if len(runs) > 3 else ""
    warnings.append(
        f"{w.topic or 'wheel'}: {int(drop.sum())} wheel-speed samples in {len(runs)} run(s) "
        f"entered or left by steps no vehicle makes (at {at}{more}): a dropout on the bus "
        "(zeros, an invalid value, a stale frame), not speeds: left out"
    )
    return replace(rec, wheel=w.select(~drop))


FROZEN_WHEEL_S = 2.0  # a wheel speed repeated exactly this long is looked at, s


def frozen_wheel(rec: Recording, warnings: list[str]) -> Recording:
    """Runs of one wheel speed repeated exactly for over 2 s while the fixes move at another
    (their speed over the run ≥ 1.5 m/s and 20 % from it at most of them): a gateway or
    driver re-sending its last frame after the sensor stopped. A cruise holds a speed too,
    or a robot's commanded twist, so only the fixes judge. Fused, 20 s of a stale 8.7 m/s
    through a stop pulled the mounting 12° and the wheel clock 0.2 s and put the fusion
    1.3 m off (0.55 m without). Left out, said."""
    w, g = rec.wheel, rec.gnss
    if w is None or g is None or len(w) < 20 or g.has_fix.sum() < 10:
        return rec
    from navtool.geodesy import geodetic_to_enu
    from navtool.model import Origin

    v = np.asarray(w.speed_mps, float)
    runs = [(a, b) for a, b in _repeat_runs(w.t_ns, v[:, None], FROZEN_WHEEL_S) if v[a] != 0]
    if not runs:
        return rec
    ok = g.has_fix
    tg = np.asarray(g.t_ns, np.int64)[ok]
    lat, lon = np.asarray(g.lat_deg)[ok], np.asarray(g.lon_deg)[ok]
    p = geodetic_to_enu(lat, lon, np.zeros(len(lat)), Origin(float(lat[0]), float(lon[0]), 0))
    drop = np.zeros(len(v), bool)
    bad = []
    for a, b in runs:
        k = np.nonzero((tg >= w.t_ns[a]) & (tg <= w.t_ns[b]))[0]
        if len(k) < 3:
            continue
        # the fixes' speed over chords of 5 s (or the run) across it: a metre receiver's 1 s
        # chords scatter by metres per second
        span_s = min(5.0, (tg[k[-1]] - tg[k[0]]) * 1e-9)
        step = max(1, int(round(span_s * 1e9 / max(float(np.median(np.diff(tg[k]))), 1.0))))
        i, j = k[:-step], k[step:]
        if not len(i):
            continue
        sp = np.hypot(*(p[j, :2] - p[i, :2]).T) / ((tg[j] - tg[i]) * 1e-9)
        off = np.abs(sp - abs(v[a])) > np.maximum(1.5, 0.2 * abs(v[a]))
        if off.mean() > 0.6:
            drop[a + 1 : b + 1] = True
            bad.append((a, b, float(np.median(sp))))
    if not bad:
        return rec
    t0 = int(rec.imu.t_ns[0]) if rec.imu is not None else int(w.t_ns[0])
    a, b, sp = bad[0]
    warnings.append(
        f"{w.topic or 'wheel'}: the wheel speed repeats {v[a]:.2f} m/s exactly for "
        f"{(w.t_ns[b] - w.t_ns[a]) * 1e-9:.1f} s from {(w.t_ns[a] - t0) * 1e-9:.1f} s while the "
        f"fixes move at {sp:.1f} m/s"
        + (f" ({len(bad)} such runs)" if len(bad) > 1 else "")
        + ": a stale frame re-sent (a gateway or driver after the sensor stopped), not a "
        "speed: left out"
    )
    return replace(rec, wheel=w.select(~drop))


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
