"""Batch navigation: error-state EKF + RTS smoother (default), the thesis's method, and the
component solutions (dead reckoning, IMU-only). ``fuse(rec, cfg)`` is the entry point."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import DataError
from navtool.model import Origin, Recording, Trajectory
from navtool.nav.config import FuseConfig
from navtool.nav.ekf import Ekf, rts_smooth
from navtool.nav.init import initialize, measured_noise, static_intervals
from navtool.nav.inputs import prepare
from navtool.nav.preint import preintegrate
from navtool.nav.screen import (
    check_wheel_speed_scale,
    screen_magnetometer,
    screen_mounting,
    screen_orientation,
    screen_steering,
    screen_wheel_yaw_rate,
    vertical_rate,
)
from navtool.nav.solutions import (
    dead_reckoning,
    ins_only,
    outage_windows,
    to_ns,
    vehicle_trajectory,
)

__all__ = ["FuseConfig", "FuseResult", "fuse"]


@dataclass
class FuseResult:
    """Solutions keyed by name (``fused`` = smoothed unless ``--no-smooth``, ``filter``,
    ``dead_reckoning``, ``ins``, ``thesis``), estimated sensor states over time, GNSS outage
    windows (s from ``t0_ns``), measurement statistics and the initialization."""

    origin: Origin
    t0_ns: int
    method: str
    solutions: dict[str, Trajectory]
    states: dict[str, np.ndarray]
    outages: list[dict]
    counts: dict[str, dict[str, int]]
    nis: dict[str, np.ndarray]
    init: dict[str, Any]
    warnings: list[str] = field(default_factory=list)


def fuse(
    rec: Recording,
    cfg: FuseConfig | None = None,
    calib=None,
    method: str = "ekf",
    smooth: bool = True,
) -> FuseResult:
    """Fuse one recording. ``calib`` is a ``navtool.calib.Calibration`` (or None)."""
    cfg = cfg or FuseConfig()
    warnings: list[str] = []
    _check_units(rec, cfg, calib, warnings)
    rec, offset = _gnss_clock(rec, cfg, warnings)
    if rec.imu is not None and len(rec.imu) >= 100:
        cfg = screen_mounting(rec, cfg, calib, warnings)
    inp = prepare(rec, cfg, calib)
    screen_magnetometer(inp, calib, warnings)
    if not (calib is not None and "odometer" in calib.sections):
        check_wheel_speed_scale(inp, (rec.wheel.topic if rec.wheel is not None else "") or "wheel")
    cfg = _declination(cfg, inp, warnings)
    if rec.gnss is not None and not inp.has_gnss:
        warnings.append(
            f"{rec.gnss.topic or 'gnss'}: GNSS never has a usable fix (no fix, or "
            "< 4 satellites): dead-reckoning only; position is relative to the start"
        )
    if not inp.has_wheel:
        warnings.append(
            "no wheel odometry: the INS is aided by GNSS/magnetometer only, so "
            "GNSS outages are bridged by the IMU alone (drift grows fast)"
        )
    if not inp.has_gnss and not inp.has_wheel:
        warnings.append(
            "neither GNSS nor wheel speed: an IMU-only solution drifts within "
            "seconds; the result is for inspection only"
        )
    zero = np.zeros(3)
    pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, zero, zero)
    static = static_intervals(inp, pre, cfg)
    w_vert = vertical_rate(inp, pre, static)
    wheel_topic = (rec.wheel.topic if rec.wheel is not None else "") or "wheel"
    screen_steering(inp, cfg, w_vert, warnings, wheel_topic)
    screen_wheel_yaw_rate(inp, cfg, w_vert, warnings, wheel_topic)
    quat = rec.imu.quat_nb_xyzw
    cfg = screen_orientation(
        inp,
        cfg,
        static,
        None if quat is None else np.asarray(quat),
        warnings,
        rec.imu.topic or "imu",
    )
    meas = measured_noise(inp, static)
    has_noise_cal = calib is not None and "noise" in calib.sections
    if meas is not None and not has_noise_cal:
        na, ng = meas
        n0 = cfg.noise
        if na > 2 * n0.accel_nd_mps2_rthz or ng > 2 * n0.gyro_nd_rps_rthz:
            warnings.append(
                f"the IMU is noisier at standstill than the noise profile (accel {na:.2e} "
                f"m/s²/√Hz, gyro {ng:.2e} rad/s/√Hz measured): using the measured densities; "
                "run 'navtool calibrate noise' for a full model"
            )
            cfg = replace(
                cfg,
                noise=replace(
                    n0,
                    accel_nd_mps2_rthz=max(na, n0.accel_nd_mps2_rthz),
                    gyro_nd_rps_rthz=max(ng, n0.gyro_nd_rps_rthz),
                ),
            )
    cstate = calib.filter_prior() if calib is not None else None
    x0, P0, info = initialize(inp, pre, static, cfg, cstate)
    # relinearize only for large biases: the first-order bias correction is exact to ~1e-6
    if np.linalg.norm(x0.bg) > 0.05 or np.linalg.norm(x0.ba) > 0.5:
        pre = preintegrate(inp.t_imu, inp.accel, inp.gyro, inp.bounds, x0.ba, x0.bg)
        lin_a, lin_g = (
            np.broadcast_to(x0.ba, (len(pre.T), 3)),
            np.broadcast_to(x0.bg, (len(pre.T), 3)),
        )
    else:
        lin_a = lin_g = np.zeros((len(pre.T), 3))
    if info.moving_start:
        warnings.append(
            "the log starts moving: roll/pitch from the first second of "
            "accelerometer data and gyro bias unknown at first (converges later)"
        )
    ekf = Ekf(cfg, inp, pre, lin_a, lin_g)
    run = ekf.run(x0, P0, static)
    for _ in range(2):  # wheel noise from the data when the default σ is refused
        loose = _adapted_wheel_noise(cfg, run, warnings)
        if loose is None:
            break
        cfg = loose
        ekf = Ekf(cfg, inp, pre, lin_a, lin_g)
        run = ekf.run(x0, P0, static)
    g_used, g_rej = run.counts["gnss"]["used"], run.counts["gnss"]["rejected"]
    med = _gnss_nis_median(run)
    if (g_rej > 0.2 * max(g_used + g_rej, 1) and g_rej > 10) or med > 1.6:
        # the fixes disagree with the filter far beyond their covariance (median NIS/3 over
        # twice χ²₃'s 0.79), or the gate refuses them: the IMU is worse than its noise model
        # says (typically an uncalibrated device: scale and cross-axis errors the states do
        # not model). Rerun with a loose model and keep it if the fixes are then consistent.
        loose = replace(cfg, noise=_loosened(cfg.noise))
        ekf2 = Ekf(loose, inp, pre, lin_a, lin_g)
        run2 = ekf2.run(x0, P0, static)
        r2, med2 = run2.counts["gnss"]["rejected"], _gnss_nis_median(run2)
        if r2 < 0.5 * g_rej or (med2 < 0.7 * med and r2 <= g_rej):
            warnings.append(
                f"{g_rej} of {g_used + g_rej} GNSS fixes were rejected and their median "
                f"normalized innovation was {med:.1f} (χ² expects 0.8) with the "
                f"{'calibration' if has_noise_cal else 'default'} noise model: the IMU is "
                f"worse than it says (uncalibrated?); fused with a 5–20× looser model "
                f"({r2} rejected, {med2:.1f})"
            )
            ekf, run = ekf2, run2
    l_imu = ekf.l_imu
    sols: dict[str, Trajectory] = {}
    filt = vehicle_trajectory(inp, run.x_post, run.P_post, run.omega_b, l_imu, "filter")
    sols["filter"] = filt
    xs, Ps = run.x_post, run.P_post
    if smooth:
        xs, Ps = rts_smooth(run)
        sols["smoothed"] = vehicle_trajectory(inp, xs, Ps, run.omega_b, l_imu, "smoothed")
    final = sols["smoothed"] if smooth else filt
    sols["fused"] = replace(final, name="fused")
    # dead reckoning with the odometer scale and steering offset this drive calibrated
    x_dr = x0.copy()
    x_dr.k, x_dr.s = float(xs[-1, 21]), float(xs[-1, 22])
    dr = dead_reckoning(inp, x_dr, l_imu, cfg.vehicle.wheelbase_m)
    if dr is not None:
        sols["dead_reckoning"] = dr
    idx, xi = ins_only(ekf, x0)
    sols["ins"] = vehicle_trajectory(inp, xi, None, run.omega_b[idx], l_imu, "ins", idx)
    if method == "thesis":
        from navtool.nav.thesis import thesis_solution

        sols["thesis"] = thesis_solution(rec, inp, x0, cfg)
    elif method != "ekf":
        raise DataError(f"unknown method '{method}': use ekf or thesis")

    g = rec.gnss
    outages = []
    if g is not None and len(g):
        outages = outage_windows(
            inp, np.asarray(g.t_ns), g.has_fix, run.rejected_gnss_t, cfg.outages_s
        )
    mount = Rotation.from_matrix(xs[:, 23:32].reshape(-1, 3, 3)).as_euler("xyz")
    levers = {"imu_lever_m": xs[:, 32:35], "gnss_lever_m": xs[:, 35:38]}
    states = {
        "t_ns": to_ns(inp, inp.t_ep),
        "accel_bias_mps2": xs[:, 15:18],
        "gyro_bias_rps": xs[:, 18:21],
        "odo_scale": xs[:, 21],
        "steering_offset_rad": xs[:, 22],
        "mounting_rpy_rad": mount,
        "sigma_accel_bias_mps2": np.sqrt(np.diagonal(Ps[:, 9:12, 9:12], axis1=1, axis2=2)),
        "sigma_gyro_bias_rps": np.sqrt(np.diagonal(Ps[:, 12:15, 12:15], axis1=1, axis2=2)),
        "sigma_odo_scale": np.sqrt(Ps[:, 15, 15]),
        "sigma_steering_offset_rad": np.sqrt(Ps[:, 16, 16]),
        **levers,
    }
    counts = dict(run.counts)
    g_used, g_rej = counts["gnss"]["used"], counts["gnss"]["rejected"]
    if g_rej > 0.2 * max(g_used + g_rej, 1) and g_rej > 10:  # even the loose model failed
        warnings.append(
            f"{g_rej} of {g_used + g_rej} GNSS fixes were rejected by the innovation gate: the "
            "IMU is probably uncalibrated or noisier than its profile (run 'navtool calibrate' "
            "and fuse with --calib), or the GNSS is far worse than its covariance says"
        )
    counts["gnss"]["masked"] = inp.gnss_masked
    counts["gnss"]["no_fix"] = inp.gnss_nofix
    nis = {k: np.asarray(v, float).reshape(-1, 3) for k, v in run.nis.items()}
    init = {
        "gnss_time_offset_s": offset,
        "magnetic_declination_deg": float(cfg.filter.magnetic_declination_deg),
        "heading_source": info.heading_source,
        "static_s": info.static_s,
        "roll_deg": info.roll_deg,
        "pitch_deg": info.pitch_deg,
        "yaw_deg": info.yaw_deg,
        "moving_start": info.moving_start,
    }
    return FuseResult(
        inp.origin, inp.t0_ns, method, sols, states, outages, counts, nis, init, warnings
    )


def _check_units(rec: Recording, cfg: FuseConfig, calib, warnings: list[str]) -> None:
    """Units that make the fusion meaningless (accelerometer in g or mg, gyro in deg/s, wheel
    speed in km/h) stop it with the mapping fix; the harmless ones (magnetometer scale: only
    its direction is used; FRD axes: the mounting is measured) are warnings."""
    from navtool.info import sanity_warnings

    fatal = ("accelerometer magnitude", "gyro values", "speed reaches")
    if cfg.vehicle.steering_ratio == 1.0:  # a road-wheel angle can never pass π/2
        fatal += ("steering angle values",)
    has_acal = calib is not None and "accel" in calib.sections
    for w in sanity_warnings(rec):
        if w.split(": ", 1)[-1].startswith(fatal) and not (has_acal and "accelerometer" in w):
            raise DataError(f"{w}; fusion stopped")
        if "gravity reads on -z" not in w:
            warnings.append(w)


def _gnss_clock(rec: Recording, cfg: FuseConfig, warnings: list[str]):
    """Put the GNSS stamps on the IMU clock (``filter.gnss_time_offset``)."""
    from navtool.errors import ConfigError
    from navtool.nav.timesync import apply_offset, estimate_gnss_offset

    want = cfg.filter.gnss_time_offset
    if rec.gnss is None or rec.imu is None:
        return rec, 0.0
    if want == "auto":
        est = estimate_gnss_offset(rec, antenna_ahead_m=float(cfg.vehicle.gnss_lever_m[0]))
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


def _declination(cfg: FuseConfig, inp, warnings: list[str]) -> FuseConfig:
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


def _gnss_nis_median(run) -> float:
    """Median NIS/3 of the GNSS fixes (accepted or not); 0 with fewer than 20 fixes."""
    n = run.nis.get("gnss")
    return float(np.median(n[:, 1])) if n is not None and len(n) >= 20 else 0.0


# median of χ²_m / m, the NIS normalization the filter stores
_NIS_MEDIAN = {1: 0.455, 2: 0.693}


def _adapted_wheel_noise(cfg: FuseConfig, run, warnings: list[str]) -> FuseConfig | None:
    """Wheel speed and the non-holonomic constraint rejected at more than 5 % of the epochs
    mean the vehicle breaks their noise model (skid steer, wheel slip, a soft suspension, a
    lever arm far off): σ is raised to what the innovations say (their median NIS against
    χ²'s), so the gate keeps refusing outliers instead of most of the drive."""
    n = cfg.noise
    new = {}
    for kind, key, m in (("wheel", "wheel_speed_sigma_mps", 1), ("nhc", "nhc_sigma_mps", 2)):
        c = run.counts.get(kind, {})
        used, rej = c.get("used", 0), c.get("rejected", 0)
        if rej <= 10 or rej < 0.05 * (used + rej):
            continue
        med = float(np.median(run.nis[kind][:, 1]))
        f = float(np.clip(np.sqrt(med / _NIS_MEDIAN[m]), 1.5, 10.0))
        old = getattr(n, key)
        new[key] = old * f
        what = "wheel speed" if kind == "wheel" else "the no-sideslip constraint"
        warnings.append(
            f"{what} refused at {rej} of {used + rej} epochs with σ {old:.3g} m/s (skid "
            f"steer, wheel slip, lever arm?): σ raised to {old * f:.3g} m/s from the "
            f"innovations; set [noise] {key} to fix it"
        )
    return replace(cfg, noise=replace(n, **new)) if new else None


def _loosened(n):
    """The noise model for a device worse than its profile (an uncalibrated MEMS IMU)."""
    return replace(
        n,
        gyro_nd_rps_rthz=max(n.gyro_nd_rps_rthz * 6, 5e-4),
        gyro_bias_rw_rps_rts=max(n.gyro_bias_rw_rps_rts * 20, 2e-4),
        accel_nd_mps2_rthz=max(n.accel_nd_mps2_rthz * 5, 0.02),
        accel_bias_rw_mps2_rts=max(n.accel_bias_rw_mps2_rts * 10, 1e-3),
    )
