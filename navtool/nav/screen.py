"""Checks of each aiding source against the gyro before the filter trusts it.

A real log brings sensors that do not say what the configuration assumes: an uncalibrated
magnetometer, the yaw rate of a skid-steer robot's wheel odometry, a steering angle with
another sign or ratio, a device orientation that is just the integrated raw gyro. Each check
compares the source with the gyro's rate about the vertical (bias from the standstills
removed) and, when they disagree, leaves the source out or corrects the one parameter that
explains the disagreement — always with a warning that says what to set instead.
"""

from __future__ import annotations

import numpy as np

from navtool.errors import DataError
from navtool.model import Recording, seconds
from navtool.nav.axes_check import chord_speeds
from navtool.nav.config import FuseConfig
from navtool.nav.inputs import NavInputs, odometry_speed
from navtool.nav.preint import Preintegrated
from navtool.nav.so3 import level_rotation, wrap
from navtool.nav.standstill import imu_still, not_a_wheel_speed, true_runs

MIN_TURN_RPS = 0.05  # epochs turning faster than this carry the yaw-rate comparisons
MIN_EPOCHS = 20


def vertical_rate(inp: NavInputs, pre: Preintegrated, static: np.ndarray) -> np.ndarray:
    """(M+1,) gyro rate about the vehicle's vertical at each epoch (rad/s, the interval that
    ends there; NaN at epoch 0), bias at standstill removed. The vertical is the mean
    specific force's direction, so the IMU's mounting does not matter."""
    up = inp.accel.mean(axis=0)
    up = up / max(np.linalg.norm(up), 1e-9)
    w = pre.gyro_mean @ up
    if static.any():
        w = w - float(np.mean(w[static]))
    return np.r_[np.nan, w]


def screen_magnetometer(
    inp: NavInputs, calib, warnings: list[str], max_spread_pct: float = 5.0
) -> None:
    """An uncalibrated magnetometer whose field norm wanders by more than a few percent over
    the log (hard/soft iron larger than the field's own variation) gives no usable heading:
    it is left out, with a warning, rather than pulling the filter."""
    if not inp.has_mag:
        return
    m = inp.mag[np.isfinite(inp.mag[:, 0])]
    n = np.linalg.norm(m, axis=1)
    if not len(m) or np.ptp(m, axis=0).max() == 0.0:
        # one value through the whole log (0: no compass connected, or disabled: an
        # ArduPilot log's MAG message of zeros) has no heading in it; atan2(0, 0) = 0 was
        # taken for one
        inp.mag = np.full_like(inp.mag, np.nan)
        inp.has_mag = False
        what = (
            "0 in every sample (no compass connected, or disabled)"
            if not n.any()
            else ("the same value in every sample (a frozen sensor or driver)")
        )
        warnings.append(f"the magnetometer reads {what}: left out")
        return
    spread = float(np.std(n) / np.mean(n) * 100)
    if spread > max_spread_pct and (calib is None or "mag" not in calib.sections):
        inp.mag = np.full_like(inp.mag, np.nan)
        inp.has_mag = False
        warnings.append(
            f"magnetometer field norm varies by {spread:.1f} % over the log: "
            "uncalibrated (hard/soft iron); not used for heading — run "
            "'navtool calibrate mag' and fuse with --calib"
        )


def screen_wheel_yaw_rate(
    inp: NavInputs, cfg: FuseConfig, w_vert: np.ndarray, warnings: list[str], topic: str
) -> None:
    """The yaw rate a wheel-odometry message reports (nav_msgs/Odometry, Twist) is left out
    when it is not the gyro's: skid-steer robots report 1.5–3× the true rate (the wheels slip
    sideways in every turn), and a wrong track width scales it."""
    if not cfg.filter.use_wheel_yaw_rate or inp.has_steering:
        return
    yr = inp.yaw_rate
    sel = np.isfinite(yr) & np.isfinite(w_vert) & (np.abs(w_vert) > MIN_TURN_RPS)
    if sel.sum() < MIN_EPOCHS:
        return
    a, b = yr[sel], w_vert[sel]
    slope = float(a @ b / (b @ b))
    corr = float(np.corrcoef(a, b)[0, 1])
    if corr > 0.8 and 45.0 < 1.0 / max(slope, 1e-9) < 70.0:
        raise DataError(
            f"{topic}: the gyro turns {1 / slope:.0f}× faster than the odometry's yaw rate: the "
            "IMU's angular velocity looks like deg/s; map the unit as 'deg/s'"
        )
    if corr >= 0.8 and 0.8 <= slope <= 1.25:
        return
    inp.yaw_rate = np.full_like(yr, np.nan)
    warnings.append(
        f"{topic}: the wheel odometry's yaw rate is {slope:.2f}× the gyro's (correlation "
        f"{corr:.2f} over {int(sel.sum())} turning epochs): skid steer or a wrong track width; "
        "not used (wheel speed still is)"
    )


def screen_wheel_sign(inp: NavInputs, cfg: FuseConfig, warnings: list[str], topic: str) -> None:
    """A wheel speed negative through nearly all of the drive while the fixes move at its
    size: the signal's sign, not a vehicle reversing at speed for minutes (fused as it came,
    the bicycle model's yaw rate turned the wrong way — "the steering's sign" was flipped
    instead — and 1423 of 1659 wheel speeds were refused). Flipped to REP-103's positive
    forward, said. Only for a ground vehicle with fixes: 90 % of the epochs where the fixes
    move faster than 2 m/s, and the two speeds within 30 % of each other."""
    if not inp.has_wheel or not inp.has_gnss or not cfg.vehicle.ground:
        return
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if len(j) < 20:
        return
    g = chord_speeds(inp, j, 1.0, 0.5)
    # the wheel speed at the fixes: from its own epochs (a fix is an epoch of its own, a
    # wheel sample rarely on it), interpolated across a gap of at most 0.5 s
    k = np.nonzero(np.isfinite(inp.speed))[0]
    if len(k) < 2:
        return
    w = np.interp(inp.t_ep[j], inp.t_ep[k], inp.speed[k])
    i = np.clip(np.searchsorted(inp.t_ep[k], inp.t_ep[j]), 1, len(k) - 1)
    w[inp.t_ep[k[i]] - inp.t_ep[k[i - 1]] > 0.5] = np.nan
    sel = np.isfinite(g) & np.isfinite(w) & (g > 2.0) & (np.abs(w) > 0.5)
    if sel.sum() < 20:
        return
    neg = float(np.mean(w[sel] < 0.0))
    ratio = float(np.median(np.abs(w[sel]) / g[sel]))
    if neg < 0.9 or not 0.7 < ratio < 1.3:
        return
    inp.speed = -inp.speed
    inp.speed_sign = -inp.speed_sign
    warnings.append(
        f"{topic}: the wheel speed is negative on {100 * neg:.0f} % of the drive where the "
        f"fixes move (up to {float(np.nanmax(np.abs(w))):.1f} m/s): a sign, not minutes of "
        "reversing: flipped to REP-103's positive forward; give the mapping a scale of -1 to "
        "silence this"
    )


def screen_steering(
    inp: NavInputs,
    cfg: FuseConfig,
    w_vert: np.ndarray,
    warnings: list[str],
    topic: str,
    bias_removed: bool = True,
    accel_left: np.ndarray | None = None,
    imu_topic: str = "imu",
) -> None:
    """The bicycle model's yaw rate v/L·tan(δ) against the gyro: the least-squares effective
    wheelbase L' = Σ(u²)/Σ(u·ω), u = v·tan(δ). A sign flip (steering positive to the right,
    not REP-103's left) is corrected; L' more than 10 % off the configured wheelbase ×
    steering ratio replaces it (a steering-wheel angle given as road-wheel angle shows as
    L' ≈ ratio × L); no clear relation turns the model off. Each with a warning.
    ``bias_removed``: ``w_vert`` is free of the gyro's bias (a standstill measured it).
    ``accel_left`` (M,) m/s²: the specific force to the vehicle's left per epoch interval,
    the judge where steering and gyro turn opposite ways (``_mirrored_gyro``)."""
    if not inp.has_steering:
        return
    u = inp.speed * np.tan(inp.steer)
    moving = np.isfinite(u) & np.isfinite(w_vert) & (np.abs(inp.speed) > 0.5)
    if moving.sum() < MIN_EPOCHS:
        return
    # The steering sensor's zero sits a fraction of a degree off the road wheels' straight
    # ahead (the filter estimates that offset δ0): at highway speed 0.3° is 2.5 °/s of "turn"
    # on a straight road (a simulated drive: correlation 0.35, the model refused). Fitted
    # beside the slope, ω = (u − v·δ0)/L', and taken out of u.
    # Without a standstill that took the gyro's bias out of its vertical rate (a log that
    # starts moving: 3.9 °/s on a phone) a constant too, fitted and removed, so that a
    # straight road does not pass for a steady turn (a real highway minute: "1055 turning
    # epochs", correlation 0.78, the model refused). Not after a standstill: there the
    # intercept is the model's own mismatch (1 °/s on a simulated car, whose wheelbase it
    # would have put at 2.65 m for 2.70)
    # (the offset only where a standstill took the bias out: beside an unknown bias the
    # offset's v·δ0 and a constant are one regressor at a steady speed — a simulated phone
    # minute's fit put its wheelbase at 4.6 m for 2.7)
    n = int(moving.sum())
    cols = [u[moving], inp.speed[moving] if bias_removed else np.ones(n)]
    coef = np.linalg.lstsq(np.column_stack(cols), w_vert[moving], rcond=None)[0]
    if bias_removed:
        d0 = -float(coef[1] / coef[0]) if abs(coef[0]) > 1e-3 else 0.0
        if abs(d0) < 0.05:  # (beyond 3° no offset: the fit is of something else)
            u = inp.speed * np.tan(inp.steer - d0)
    else:
        w_vert = w_vert - float(coef[1])
    sel = moving & (np.abs(w_vert) > MIN_TURN_RPS)
    if sel.sum() < MIN_EPOCHS:
        _few_turns(inp, u[moving], w_vert[moving], cfg, warnings, topic)
        return
    a, b = u[sel], w_vert[sel]
    corr = float(np.corrcoef(a, b)[0, 1])
    # a drive whose turns are steady ones just above the threshold leaves a band too narrow
    # for a correlation (0.35 within a held 3.7 °/s turn of a simulated car): the relation
    # over the whole moving drive, straights included, when it is the clearer one
    whole = float(np.corrcoef(u[moving], w_vert[moving])[0, 1])
    if abs(whole) > abs(corr):
        corr = whole
    L = cfg.vehicle.wheelbase_m
    if abs(corr) < 0.8:
        inp.has_steering = False
        warnings.append(
            f"{topic}: the steering angle does not follow the gyro's yaw rate (correlation "
            f"{corr:.2f} over {int(sel.sum())} turning epochs): bicycle model not used; check "
            "the steering field and its units"
        )
        return
    if corr < 0:
        _mirrored_gyro(inp, u, w_vert, accel_left, sel, imu_topic)
        inp.steer = -inp.steer
        inp.steer_sign = -inp.steer_sign
        a = -a
        warnings.append(
            f"{topic}: the steering angle turns the vehicle the wrong way (positive = right; "
            f"correlation with the gyro {corr:.2f}): sign flipped to REP-103's positive left; "
            "give the mapping a scale of -1 to silence this"
        )
    L_eff = float(a @ a / (a @ b))
    if 45.0 < L / L_eff < 70.0:
        _steering_in_radians(inp, w_vert, accel_left, sel, topic, L / L_eff)
        raise DataError(
            f"{topic}: the gyro turns {L / L_eff:.0f}× faster than the steering says: the IMU's "
            "angular velocity looks like deg/s; map the unit as 'deg/s'"
        )
    if abs(L_eff / L - 1.0) > 0.1:
        inp.steer = np.arctan(np.tan(inp.steer) * L / L_eff)  # keeps tan(δ)/L consistent
        inp.steer_tan_gain *= L / L_eff
        warnings.append(
            f"{topic}: steering and gyro imply an effective wheelbase of {L_eff:.2f} m (with "
            f"steering_ratio {cfg.vehicle.steering_ratio:g}), not the configured {L:.2f} m: "
            "steering rescaled to match; check [vehicle] wheelbase_m and steering_ratio (a "
            "steering-wheel angle needs the ratio, ~15 on cars)"
        )


def _mirrored_gyro(inp: NavInputs, u, w_vert, accel_left, sel, topic: str) -> None:
    """Steering and gyro turning opposite ways: the steering's sign is the usual mistake,
    but a gyro whose vertical axis is mirrored (its sign lost, or accelerometer and gyro in
    different conventions, FRD against FLU) looks the same — and flipping the steering then
    fused 451 m off with every check failed (a simulated drive, its turns in GNSS outages
    where the course could not tell). The turns' centripetal force, speed × yaw rate to the
    left (Groves 2013, §5.3), judges: with the steering and against the gyro, the gyro is
    the wrong one. One line, exit 2."""
    if accel_left is None:
        return
    a = np.r_[np.nan, np.asarray(accel_left, float)]  # epoch k: the interval ending there
    k = sel & np.isfinite(a)
    if k.sum() < MIN_EPOCHS:
        return
    by_gyro = float(np.corrcoef(a[k], inp.speed[k] * w_vert[k])[0, 1])
    by_steer = float(np.corrcoef(a[k], inp.speed[k] * u[k])[0, 1])
    if by_gyro < -0.5 and by_steer > 0.5:
        raise DataError(
            f"{topic}: the gyro turns against both the steering and the turns' centripetal "
            f"acceleration (correlations {by_gyro:+.2f} with the gyro, {by_steer:+.2f} with "
            "the steering): the gyro's vertical axis is mirrored — its sign lost, or the gyro "
            "and accelerometer in different axis conventions (FRD / FLU); map both in one "
            "convention (a [fields] / [csv] scale of -1 on the wrong axes)"
        )


def _steering_in_radians(inp: NavInputs, w_vert, accel_left, sel, topic: str, k: float):
    """The gyro turning ~57× what the steering says is a gyro in deg/s read as rad/s — or a
    steering angle in rad declared deg (its values divided by 57.3: a simulated drive was
    told to map the gyro as deg/s). The turns' centripetal force judges: speed × the gyro's
    yaw rate within a factor 2 of it (Groves 2013, §5.3), the gyro is right and the
    steering is the one scaled. One line, exit 2."""
    if accel_left is None:
        return
    a = np.r_[np.nan, np.asarray(accel_left, float)]
    m = sel & np.isfinite(a)
    if m.sum() < MIN_EPOCHS:
        return
    x = inp.speed[m] * w_vert[m]
    X = np.column_stack([x, np.ones(len(x))])  # (a constant: camber, the accelerometer's bias)
    slope = float(np.linalg.lstsq(X, a[m], rcond=None)[0][0])
    if 0.5 < slope < 2.0:
        raise DataError(
            f"{topic}: the gyro turns {k:.0f}× faster than the steering says, but the turns' "
            f"centripetal acceleration agrees with the gyro (speed × yaw rate, slope "
            f"{slope:.2f}): the steering angle is in radians read as degrees; map its unit as "
            "'rad'"
        )


def _few_turns(inp: NavInputs, u, w, cfg: FuseConfig, warnings: list[str], topic: str) -> None:
    """Too little turning to fit a wheelbase, but the magnitudes still show a steering-wheel
    angle taken for the road wheels'. The slope of the gyro on v·tan(δ) over all moving epochs
    (an intercept for what is left of a bias) is diluted by the steering's noise: the
    effective wheelbase lies between 1/slope·r² and 1/slope (r their correlation); a
    configured one far outside that turns the model off (a highway minute without
    steering_ratio: the steering said 27× the gyro's yaw rate, fused without a word)."""
    if len(u) < MIN_EPOCHS or np.std(u) <= 0 or np.std(w) <= 0:
        return
    r = float(np.corrcoef(u, w)[0, 1])
    A = np.c_[u, np.ones(len(u))]
    k = float(np.linalg.lstsq(A, w, rcond=None)[0][0])
    if r < 0.5 or k <= 0:
        return
    L, L_reg = cfg.vehicle.wheelbase_m, 1.0 / k
    if 0.5 * L_reg * r * r <= L <= 2.0 * L_reg:
        return
    inp.has_steering = False
    warnings.append(
        f"{topic}: the steering implies yaw rates ~{L_reg * r / L:.2g}× the gyro's (little turning "
        f"in this log, correlation {r:.2f}; with steering_ratio {cfg.vehicle.steering_ratio:g} "
        f"and wheelbase {L:.2f} m): bicycle model not used; a steering-wheel angle needs "
        "[vehicle] steering_ratio (~15 on cars)"
    )


def _yaw(q_xyzw: np.ndarray) -> np.ndarray:
    """Yaw (rad, about z of the ENU frame) of (N, 4) quaternions."""
    x, y, z, w = q_xyzw.T
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def screen_orientation(
    inp: NavInputs,
    cfg: FuseConfig,
    static: np.ndarray,
    quat: np.ndarray | None,
    warnings: list[str],
    topic: str,
    max_drift_dps: float = 0.2,
    still: bool = False,
) -> FuseConfig:
    """Resolve ``imu_orientation = "auto"``: the device's yaw is used only when there is
    neither magnetometer nor GNSS (in a ``still`` log the GNSS has no heading to give), and
    only if it holds still at standstill. An AHRS without magnetometer that integrates the
    raw gyro turns at the gyro's bias (degrees per second on cheap devices) while the vehicle
    stands: that is no absolute heading."""
    mode = cfg.filter.imu_orientation
    if mode != "auto":
        return cfg
    gnss_heading = inp.has_gnss and not still
    if inp.has_mag or gnss_heading or not np.isfinite(inp.imu_yaw).any() or quat is None:
        return cfg.with_filter(imu_orientation="off")
    b = inp.bounds
    js = np.nonzero(static)[0]
    if len(js):
        q0, q1 = quat[b[js]], quat[b[js + 1]]
        ok = np.all(np.isfinite(q0), axis=1) & np.all(np.isfinite(q1), axis=1)
        if ok.any():
            dyaw = wrap(_yaw(q1[ok]) - _yaw(q0[ok]))
            T = inp.t_ep[js + 1][ok] - inp.t_ep[js][ok]
            if T.sum() >= 1.0:
                rate = float(np.degrees(dyaw.sum() / T.sum()))
                if abs(rate) > max_drift_dps:
                    warnings.append(
                        f"{topic}: the IMU's own orientation turns {rate:+.2f}°/s while the "
                        f"vehicle stands ({T.sum():.1f} s): it integrates the raw gyro bias "
                        "and is no absolute heading; not used (set [filter] "
                        'imu_orientation = "yaw" or "full" to fuse it anyway)'
                    )
                    return cfg.with_filter(imu_orientation="off")
    return cfg.with_filter(imu_orientation="yaw")


def screen_mounting(rec, cfg: FuseConfig, calib, warnings: list[str]) -> tuple[FuseConfig, bool]:
    """The filter refines the IMU→vehicle rotation from its prior by a few degrees; it cannot
    turn an IMU mounted upside down (FRD/NED drivers), on its side or facing backwards. The
    mounting is measured from the log itself (gravity at standstill, the direction of the
    forward acceleration while driving straight: ``navtool.nav.mounting``); when it
    is more than 10° from the prior, it replaces the prior, with a warning. Also whether the
    forward axis is known (calibrated, or measured), not assumed."""
    from scipy.spatial.transform import Rotation

    from navtool.errors import NavtoolError
    from navtool.nav.mounting import mounting

    if calib is not None and "mounting" in getattr(calib, "sections", {}):
        return cfg, bool(calib.sections["mounting"].get("yaw_observed", True))
    prior = Rotation.from_euler("xyz", cfg.vehicle.imu_mounting_rpy_deg, degrees=True)
    known = True
    try:
        m = mounting(rec)
        if not m["yaw_observed"]:
            raise NavtoolError("the log never moves: no forward axis")
        est = Rotation.from_quat(m["rotation_xyzw"])
        what = (
            "gravity at standstill and the forward acceleration"
            if m["static_samples"] >= 100
            else "gravity while driving steadily straight and the forward acceleration"
        )
    except (NavtoolError, ValueError, IndexError):
        # no standstill or no straight acceleration: at least put the vertical right
        known = False
        f = np.asarray(rec.imu.accel_b_mps2).mean(axis=0)
        up_prior = prior.inv().apply([0.0, 0.0, 1.0])
        if np.degrees(np.arccos(np.clip(f @ up_prior / np.linalg.norm(f), -1, 1))) < 30:
            return cfg, known
        est = level_rotation(f)
        what = "the mean specific force (forward axis assumed the IMU's x)"
    off = float(np.degrees((est * prior.inv()).magnitude()))
    if off <= 10.0:
        return cfg, known
    rpy = np.degrees(est.as_euler("xyz"))
    warnings.append(
        f"{rec.imu.topic or 'imu'}: the IMU is mounted {off:.0f}° from the configured "
        f"mounting (from {what}): using roll/pitch/yaw ({rpy[0]:.1f}, {rpy[1]:.1f}, "
        f"{rpy[2]:.1f})°; set [vehicle] imu_mounting_rpy_deg or run 'navtool calibrate "
        "mounting'"
    )
    return cfg.with_vehicle(imu_mounting_rpy_deg=tuple(float(x) for x in rpy)), known


def check_wheel_speed_scale(inp: NavInputs, topic: str) -> None:
    """Wheel speed against the GNSS track: a ratio the odometer scale state cannot absorb
    (outside 0.7–1.4: km/h is 3.6, mph 2.24, a wheel radius or encoder count off) stops the
    fusion with the fix, instead of every wheel update being refused.

    Distance, not speed: over chords between fixes ≥ 5 s apart along which the wheels went
    ≥ 4 σ (so a slow robot's metre-level fix noise does not pass for motion), the wheel
    distance over the GNSS chord; a chord is shorter than a curved path, so turns push the
    ratio up a little."""
    if not inp.has_wheel:
        return
    sp = odometry_speed(inp, horizontal=True)
    sp = sp[np.isfinite(sp)]
    if len(sp) >= 10 and float(np.median(sp)) > 0.2 and imu_still(inp):
        # the IMU never moved: a "wheel speed" that is not zero is no wheel speed (a static
        # Xsens MTi-G's filter velocity, TwistStamped /velocity: 0.4 m/s)
        raise not_a_wheel_speed(topic, sp)
    if not inp.has_gnss:
        return
    j = np.nonzero(np.isfinite(inp.gnss_z[:, 0]))[0]
    if len(j) < 10:
        return
    t = inp.t_ep[j]
    # the wheel speed on every epoch (a 2 Hz CAN speed is on one epoch in five), not across
    # gaps of more than 2 s
    have = np.isfinite(inp.speed)
    if have.sum() < 2:
        return
    tw = inp.t_ep[have]
    spd = np.interp(inp.t_ep, tw, odometry_speed(inp, horizontal=True)[have])
    k = np.clip(np.searchsorted(tw, inp.t_ep), 1, len(tw) - 1)
    spd[(tw[k] - tw[k - 1] > 2.0) | (inp.t_ep < tw[0]) | (inp.t_ep > tw[-1])] = 0.0
    dt = np.r_[0.0, np.diff(inp.t_ep)]
    c = np.cumsum(spd * dt)
    n = np.r_[0, np.cumsum(have)]
    # chords of 5 s; on a short or slow log (a rover at walking pace, fixes of metres) 5 s
    # chords are within the fixes' noise: longer ones, up to 60 s, with fewer of them
    for lag, need in ((5.0, 10), (10.0, 8), (20.0, 6), (40.0, 5), (60.0, 5)):
        b = np.searchsorted(t, t + lag)
        ok = b < len(j)
        a, b = j[ok], j[b[ok]]
        d_g = np.hypot(*(inp.gnss_z[b] - inp.gnss_z[a])[:, :2].T)
        sig = np.sqrt(0.5 * (inp.gnss_cov[a, 0, 0] + inp.gnss_cov[a, 1, 1]))
        d_w = c[b] - c[a]
        # chords chosen by their odometry distance: chosen by the GNSS one, those the fixes'
        # noise lengthened pass first (a drone's 0.5–3 m/s legs with 2 m fixes: 0.47× for a
        # right odometry)
        good = (d_w > np.maximum(4 * sig, 2.0)) & (inp.t_ep[b] - inp.t_ep[a] <= 2 * lag)
        good &= (n[b + 1] - n[a]) > 0
        if good.sum() >= need:
            break
    else:
        return
    ratio = float(np.median(d_w[good] / d_g[good]))
    if 0.7 <= ratio <= 1.4:
        return
    if imu_still(inp):
        # the IMU never moved: the GNSS chords are the receiver's wander, and a "wheel
        # speed" that is not zero is no wheel speed
        raise not_a_wheel_speed(topic, sp)
    hint = (
        " (57.3 = 180/π: the GNSS latitude/longitude in radians read as degrees? map them "
        "in degrees)"
        if 45 < ratio < 75
        else " (km/h? map the unit as 'km/h')"
        if 2.7 < ratio < 4.5  # 3.6; GNSS noise lengthens short chords, turns shorten them
        else " (mph? map the unit as 'mph')"
        if 1.8 < ratio <= 2.7  # 2.24
        else " (check the unit, wheel radius or encoder scale)"
    )
    raise DataError(
        f"{topic}: wheel speed is {ratio:.2f}× the speed along the GNSS track over "
        f"{int(good.sum())} stretches{hint}"
    )


REVERSE_MAX_S = 60.0  # a reversing manoeuvre is short and slow (backing out, parking)
REVERSE_MAX_MPS = 5.0


def sign_wheel_speed(rec: Recording, cfg: FuseConfig, warnings: list[str]) -> Recording:
    """An unsigned wheel speed (many cars' CAN speed: a reversing car reads +v) signed from
    the IMU: the recording with those stretches negative. Between standstills, the
    vehicle's forward specific force follows the change of speed, d|v|/dt, when the car
    drives forward and its opposite when it backs up (out of its parking space at the start
    of a log, a parking manoeuvre): short (≤ 60 s) and slow (≤ 5 m/s) stretches whose
    regression slope says −1 are signed negative, with a warning. Taken as forward, each is
    a run of wheel updates against the IMU (2·v innovations), a dead-reckoning path driven
    the wrong way and a heading 180° off for the start's GNSS course.

    Only on a wheel speed that is never negative, and only when the drive's other stretches
    show the slope +1 in the configured (screened) IMU mounting, so a mounting still wrong
    cannot flip a log's every stop-and-go."""
    from dataclasses import replace

    from scipy.spatial.transform import Rotation

    w, imu = rec.wheel, rec.imu
    if w is None or imu is None or len(w) < 20 or len(imu) < 100:
        return rec
    sp = np.asarray(w.speed_mps, float)
    if not np.isfinite(sp).all() or sp.min() < 0.0:
        return rec  # signed already (or not a plain speed signal)
    t = seconds(w.t_ns, imu.t_ns[0])
    ti = seconds(imu.t_ns, imu.t_ns[0])
    R_vb = Rotation.from_euler("xyz", cfg.vehicle.imu_mounting_rpy_deg, degrees=True)
    fwd = np.asarray(imu.accel_b_mps2) @ R_vb.as_matrix()[0]  # the vehicle's x
    ki = max(int(round(0.5 / float(np.median(np.diff(ti))))), 1)
    f = np.interp(t, ti, np.convolve(fwd, np.ones(ki) / ki, mode="same"))
    k = max(int(round(0.5 / max(float(np.median(np.diff(t))), 1e-3))), 1)
    u = np.convolve(np.gradient(sp, t), np.ones(k) / k, mode="same")
    moving = sp > 0.05
    runs = true_runs(moving)

    def slope(i: np.ndarray) -> tuple[float, float]:
        if len(i) < 10 or np.std(u[i]) < 0.1:
            return np.nan, np.nan
        return float(np.polyfit(u[i], f[i], 1)[0]), float(np.corrcoef(u[i], f[i])[0, 1])

    short = [
        (a, b)
        for a, b in runs
        if t[b - 1] - t[a] <= REVERSE_MAX_S and sp[a:b].max() <= REVERSE_MAX_MPS
    ]
    if not short:
        return rec
    rest = moving.copy()
    for a, b in short:
        rest[a:b] = False
    s_fwd, c_fwd = slope(np.flatnonzero(rest))
    if not (s_fwd > 0.5 and c_fwd > 0.5):
        return rec  # the drive itself does not show its forward acceleration: no reference
    # each stretch with its standstills' edges (the speed's change starts and ends there)
    back = []
    for a, b in short:
        s, c = slope(np.arange(max(a - k, 0), min(b + k, len(t))))
        if s < -0.5 and c < -0.5:
            back.append((a, b))
    if not back:
        return rec
    signed = sp.copy()
    for a, b in back:
        signed[a:b] = -signed[a:b]
    dur = sum(t[b - 1] - t[a] for a, b in back)
    warnings.append(
        f"{w.topic or 'wheel'}: the wheel speed is never negative, but the car backs up "
        f"{len(back)} time(s) ({dur:.0f} s; there the IMU's acceleration runs against the "
        "speed's change): those stretches are taken as reversing; map a signed speed or the "
        "gear if the log has one"
    )
    return replace(rec, wheel=replace(w, speed_mps=signed))


HEADING_DISAGREE_DEG = 30.0  # a magnetometer's heading indoors or near iron: ~10–20° off


def heading_references(info, topic: str, warnings: list[str]) -> None:
    """Say when the magnetometer's heading and the device's own orientation (an AHRS's
    quaternion) disagree at the start by more than ``HEADING_DISAGREE_DEG``: one of them is
    disturbed or in another convention (a NED yaw, clockwise from north, read as ENU; the
    magnetometer's axes not the IMU's). The static Xsens MTi-G bag: 79° apart; fused with the
    magnetometer and nothing said, the device's yaw silently dropped."""
    if info.mag_yaw is None or info.device_yaw is None:
        return
    d = float(np.degrees(wrap(info.device_yaw - info.mag_yaw)))
    if abs(d) <= HEADING_DISAGREE_DEG:
        return
    used = "the magnetometer's" if info.heading_source == "magnetometer" else info.heading_source
    warnings.append(
        f"{topic}: the IMU's own orientation puts the start's heading {d:+.0f}° from the "
        f"magnetometer's ({np.degrees(info.device_yaw):.0f}° vs "
        f"{np.degrees(info.mag_yaw):.0f}°, ENU: counter-clockwise from east): one is disturbed "
        "or in another convention (a NED yaw read as ENU, the magnetometer's axes not the "
        f"IMU's, a declination missing); {used} is used: check both frames"
    )
