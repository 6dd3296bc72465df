"""IMU→vehicle mounting rotation measured from a drive: roll/pitch from gravity at standstill
(the thesis's gravity compensation, §10.1), yaw from the direction of the forward acceleration
while driving straight, by least squares against the wheels' acceleration (without wheels,
the receiver's speed over ground: a car drives forward). Used by the fusion's
mounting screen and by ``navtool calibrate mounting``."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import CalibrationError
from navtool.model import Recording, seconds
from navtool.nav.so3 import level_rotation
from navtool.nav.standstill import not_a_wheel_speed, samples_still

CHORD_HALF_S = 1.5  # a speed from positions alone: central chords over at most ± this, s


def _yaw_from_turns(lev, acc, v, yaw_rate, smooth, valid):
    """The mounting yaw of a vehicle that never accelerates hard in a straight line (a slow
    robot): the level horizontal specific force against the vehicle-frame acceleration
    (dv/dt forward, v·ω to the left: the centripetal term) over every moving sample — a 2-D
    Procrustes fit, ψ = arg Σ h·conj(g) with h = hx + i·hy, g = dv/dt + i·v·ω.
    Returns (yaw, gain, correlation, samples)."""
    moving = (v > 0.2) & valid
    g = acc + 1j * v * yaw_rate
    strong = moving & (np.abs(g) > 0.05)
    if strong.sum() < 100:
        raise CalibrationError(
            "mounting: no acceleration or turning while moving found to observe the yaw"
        )
    h = smooth(lev[:, 0])[strong] + 1j * smooth(lev[:, 1])[strong]
    g = g[strong]
    yaw = float(np.angle(np.sum(h * np.conj(g))))
    r = h * np.exp(-1j * yaw)
    gain = float(np.real(np.sum(r * np.conj(g))) / np.sum(np.abs(g) ** 2))
    corr = float(np.corrcoef(np.r_[r.real, r.imag], np.r_[g.real, g.imag])[0, 1])
    return yaw, gain, corr, int(strong.sum())


def _jackknife_yaw_deg(h: np.ndarray, g: np.ndarray, idx: np.ndarray, dt: float) -> float:
    """σ (deg) of the yaw fitted from h ≈ e^{iψ}·g (complex: level horizontal specific force
    against the vehicle's acceleration, each centred), by the jackknife over the stretches
    the samples come in (runs of samples less than 0.5 s apart): a stretch's samples share
    its road (camber, grade) and are smoothed together, so the stretches, not the samples,
    are the independent draws (Efron & Tibshirani 1993, ch. 11). NaN below three
    stretches."""
    seg = np.r_[0, np.cumsum(np.diff(idx) * dt > 0.5)]
    n = int(seg[-1]) + 1 if len(seg) else 0
    if n < 3:
        return float("nan")
    ys = []
    for k in range(n):
        m = seg != k
        hk, gk = h[m] - h[m].mean(), g[m] - g[m].mean()
        ys.append(np.angle(np.sum(hk * np.conj(gk))))
    ys = np.unwrap(np.asarray(ys))
    return float(np.degrees(np.sqrt((n - 1) / n * np.sum((ys - ys.mean()) ** 2))))


def chord_half_span(p: np.ndarray, dt_fix: float) -> float:
    """Half the span (s) of the central chords that give a speed good to ~0.2 m/s from
    positions ``p`` (N, 2) m at ``dt_fix`` s apart: the fixes' white scatter σ from their
    second differences (6σ² for white noise; a car's acceleration adds a·dt², centimetres
    at 5 Hz), robustly (MAD), √2·σ / (2·T) ≤ 0.2 m/s; between one fix interval and
    ``CHORD_HALF_S``."""
    if len(p) < 5:
        return dt_fix
    d2 = np.hypot(*(p[2:] - 2 * p[1:-1] + p[:-2]).T)
    sig = float(np.median(d2)) / 1.1774 / np.sqrt(6.0)  # Rayleigh median → per-axis σ
    return float(np.clip(np.sqrt(2.0) * sig / 0.4, dt_fix, CHORD_HALF_S))


def _gnss_speed(rec: Recording, t: np.ndarray):
    """(horizontal speed m/s at the IMU samples, where a fix is within 1 s, the smoothing
    window s that speed's derivative needs), from the receiver's velocity or, without it,
    the central chords of the fixes; (None, None, 0) without. A receiver's speed is a
    sample a fix: its derivative is constant between fixes and its noise (a phone's
    0.2–0.5 m/s at 1 Hz: 0.3–0.7 m/s²) passes for acceleration unless smoothed over two
    fix intervals (a 1 Hz phone log: correlation 0.53, gain 0.33, refused, over 0.5 s), and
    over a chord's whole span."""
    g = rec.gnss
    if g is None or len(g) < 10:
        return None, None, 0.0
    ok = np.asarray(g.has_fix)
    tg = seconds(g.t_ns, rec.imu.t_ns[0])[ok]
    if len(tg) < 10:
        return None, None, 0.0
    dt_fix = float(np.median(np.diff(tg)))
    win = 2.0 * dt_fix
    if g.vel_n_mps is not None and np.isfinite(np.asarray(g.vel_n_mps)[ok, :2]).all():
        sp = np.hypot(*np.asarray(g.vel_n_mps)[ok, :2].T)
    else:
        from navtool.geodesy import geodetic_to_enu
        from navtool.model import Origin

        lat, lon, alt = g.lat_deg[ok], g.lon_deg[ok], g.alt_m[ok]
        p = geodetic_to_enu(lat, lon, alt, Origin(float(lat[0]), float(lon[0]), float(alt[0])))
        # central chords over ± the span that makes them speeds good to ~0.2 m/s at the
        # fixes' own scatter (at least the neighbouring fixes): a 5 Hz phone-grade
        # receiver's consecutive fixes scatter by half a metre, so 0.2 s chords are speeds
        # good to 4 m/s (measured on the simulated consumer drive), ±1 s chords to 0.6 m/s;
        # an RTK receiver's centimetres allow the neighbours
        k = max(1, int(round(chord_half_span(p[:, :2], dt_fix) / max(dt_fix, 1e-3))))
        win = max(win, 2.0 * k * dt_fix)
        i = np.arange(len(tg))
        a, b = np.clip(i - k, 0, len(tg) - 1), np.clip(i + k, 0, len(tg) - 1)
        span = tg[b] - tg[a]
        # a chord across a gap in the fixes (an outage) is the mean speed of the whole gap:
        # averaged into the fixes at its ends it made a step of metres per second there, an
        # "acceleration" of g/2 that outweighed a parking lot's real ones (the mounting
        # yaw's gain 0.5, refused): such chords are left out
        good = (b > a) & (span <= 1.5 * (b - a) * dt_fix + 1e-6)
        sp = np.hypot(*(p[b] - p[a])[:, :2].T) / np.maximum(span, 1e-3)
        tg, sp = tg[good], sp[good]
        if len(tg) < 10:
            return None, None, 0.0
    v = np.interp(t, tg, sp)
    j = np.clip(np.searchsorted(tg, t), 1, len(tg) - 1)
    near = np.minimum(np.abs(tg[j] - t), np.abs(tg[j - 1] - t)) <= 1.0
    return v, near, win


def mounting(rec: Recording) -> dict:
    if rec.imu is None:
        raise CalibrationError("mounting calibration needs an IMU stream")
    imu = rec.imu
    t = seconds(imu.t_ns, imu.t_ns[0])
    a = np.array(imu.accel_b_mps2)
    near = None
    win_s = 0.5  # the smoothing of both accelerations: the wheel speed's derivative is noisy
    if rec.wheel is not None and len(rec.wheel) > 1:
        tw = seconds(rec.wheel.t_ns, imu.t_ns[0])
        v = np.interp(t, tw, rec.wheel.speed_mps)
        still = np.abs(v) < 0.02  # wheel odometry noise at standstill is a few mm/s
        if still.mean() < 0.2 and samples_still(t, a, imu.gyro_b_rps):
            raise not_a_wheel_speed(rec.wheel.topic, rec.wheel.speed_mps)
    elif samples_still(t, a, imu.gyro_b_rps):
        # no wheels and an IMU that never moves (a bench or a parked car): all of it is a
        # standstill, whatever the receiver's wander says (a static Xsens bag's fixes: 2.5 m
        # of scatter, chord "speeds" of metres per second)
        v = np.zeros(len(t))
        still = np.ones(len(t), bool)
    else:
        # no wheels: the receiver's speed over ground (a car drives forward; its Doppler
        # speed at a standstill is a few cm/s), where fixes are close enough to say it
        v, near, win = _gnss_speed(rec, t)
        if v is None:
            raise CalibrationError(
                "mounting calibration needs wheel speed or GNSS velocity to tell standstill "
                "and straight driving"
            )
        still = near & (v < 0.1)
        v = np.where(near, v, 0.0)
        win_s = max(win_s, win)
    dt = float(np.median(np.diff(t)))
    k = max(int(round(win_s / dt)), 1)

    def smooth(x):
        return np.convolve(x, np.ones(k) / k, mode="same")

    acc = smooth(np.gradient(v, t))
    # only where the speed is measured on both sides of the smoothing: across a GNSS gap
    # the speed taken as 0 made a 10 m/s step, an "acceleration" that set the RTK car's
    # mounting yaw wrong (a log with silent 30 s outages: its backward IMU taken as forward)
    valid = np.ones(len(t), bool)
    if near is not None:
        # every sample within 2k of it near a fix (a minimum filter, without scipy.ndimage)
        far = np.convolve((~np.asarray(near, bool)).astype(float), np.ones(4 * k + 1), "same")
        valid = far < 0.5
    level = still
    if still.sum() < 100:
        # a log that never stops (the second half of a drive, cut while moving): gravity
        # from steady straight driving instead — constant speed, the gyro at its median
        # (its bias: a drive is mostly straight) — a road's grades average out over a drive
        w = np.array(imu.gyro_b_rps)
        ws = np.stack([smooth(w[:, i]) for i in range(3)], axis=1)
        calm = np.linalg.norm(ws - np.median(w, axis=0), axis=1) < 0.02
        level = valid & (v > 2.0) & (np.abs(acc) < 0.2) & calm
        if level.sum() < max(100, int(5.0 / dt)):
            raise CalibrationError(
                "mounting: no standstill of ≥ 1 s (wheel speed 0) and no 5 s of steady "
                "straight driving in the log"
            )
    f = a[level].mean(axis=0)
    r_tilt = level_rotation(f)  # IMU axes → level frame
    lev = r_tilt.apply(a)
    yaw_rate = r_tilt.apply(np.array(imu.gyro_b_rps))[:, 2]  # about the vertical, any mounting
    yaw_rate -= yaw_rate[level].mean()  # an uncalibrated gyro's bias
    if still.mean() > 0.95:
        # a log that never moves (a parked car, a bench): the level is measured, the yaw
        # is not — nothing at rest tells the forward axis; it stays the IMU's x, said
        return {
            "rotation_xyzw": r_tilt.as_quat().tolist(),
            "rpy_deg": np.degrees(r_tilt.as_euler("xyz")).tolist(),
            "static_samples": int(still.sum()),
            "straight_samples": 0,
            "yaw_observed": False,
        }
    straight = (np.abs(acc) > 0.5) & (np.abs(smooth(yaw_rate)) < 0.02) & (v > 1) & valid
    if straight.sum() >= 100:
        hx, hy = smooth(lev[:, 0])[straight], smooth(lev[:, 1])[straight]
        u = acc[straight]
        # least squares: the IMU's horizontal acceleration = the wheels' along (cos, sin yaw)
        # plus a constant: the level frame's residual tilt where the car drives (a road's
        # camber, gravity measured at a standstill elsewhere) is a lateral specific force of
        # ~0.1 m/s² that, without the constant, turns the yaw by its ratio to the mean
        # acceleration — when the straight stretches hold more speeding up than braking (a
        # log with GNSS gaps, whose edges are left out: the RTK car's yaw 9-17° off over
        # seven masked cuts, 0-7° with the constant; upstream's misalignment says 174.65°)
        uc = u - u.mean()
        yaw = float(np.arctan2(uc @ hy, uc @ hx))
        along = hx * np.cos(yaw) + hy * np.sin(yaw)
        gain = float(uc @ along / (uc @ u))
        if near is not None:
            # a receiver's speed change is as noisy as the IMU's (more): the regression on it
            # is attenuated by its noise (errors in variables: 0.61 for a true 1 on a phone's
            # 1 Hz fixes), the reverse one by the IMU's (1.18): their geometric mean
            ac = along - along.mean()
            gain = float(np.sqrt(max(gain, 0.0) * max(ac @ ac / (uc @ along), 0.0)))
        corr = float(np.corrcoef(u, along)[0, 1])
        used = int(straight.sum())
        yaw_sd = _jackknife_yaw_deg(hx + 1j * hy, u.astype(complex), np.nonzero(straight)[0], dt)
    else:
        yaw, gain, corr, used = _yaw_from_turns(lev, acc, v, smooth(yaw_rate), smooth, valid)
        yaw_sd = float("nan")
    # a slow robot's accelerations are small beside its vibration: over thousands of samples
    # a weaker correlation still fixes the direction (the Husky: 0.44 over 4705, yaw 95.7°
    # against the 90° its URDF says)
    min_corr = 0.7 if straight.sum() >= 100 or used < 1000 else 0.3
    if straight.sum() >= 100 and used >= 1000 and np.isfinite(yaw_sd) and yaw_sd <= 5.0:
        # a receiver's speed change from 1 Hz fixes without velocity is noisy beside the
        # IMU's (correlation 0.48 on a simulated drive) while the straight stretches agree
        # on the yaw to 0.6° (jackknife): refused at 0.7, its IMU turned 90° went unseen
        # and the drive was fused 51 m off; the stretches' agreement is the evidence
        min_corr = 0.3
    if corr < min_corr or not 0.7 < gain < 1.4:
        src = "wheel speed's" if near is None else "GNSS speed's"
        why = (
            "slip or a noisy wheel speed"
            if near is None
            else "a device not fixed to a vehicle (carried, handheld), or fixes too coarse "
            "for the speed's change"
        )
        raise CalibrationError(
            f"mounting: the IMU's acceleration does not follow the {src} (correlation "
            f"{corr:.2f}, gain {gain:.2f} over {used} samples): {why}; the yaw is not "
            "observable from this log"
        )
    # IMU→vehicle: undo the tilt, then the yaw
    r_vb = Rotation.from_euler("z", -yaw) * r_tilt
    return {
        "rotation_xyzw": r_vb.as_quat().tolist(),
        "rpy_deg": np.degrees(r_vb.as_euler("xyz")).tolist(),
        "static_samples": int(still.sum()),
        "straight_samples": used,
        "accel_correlation": corr,
        "accel_gain": gain,
        # how far the straight stretches disagree on the yaw (jackknife; NaN: < 3 of them)
        "yaw_sigma_deg": yaw_sd,
        "yaw_observed": True,
    }
