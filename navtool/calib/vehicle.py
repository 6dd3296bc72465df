"""Vehicle calibrations from a drive: odometer scale, steering offset and ratio (from the
fusion filter, which estimates them as states), and the IMU mounting rotation (roll/pitch from
gravity at standstill — the thesis's gravity compensation, §10.1 — and yaw from the direction
of the forward acceleration while driving straight: ``navtool.nav.mounting``, which the fusion
uses too)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import CalibrationError
from navtool.model import Recording, seconds
from navtool.nav.mounting import mounting

__all__ = ["gyro_bias_from_drive", "mounting", "mounting_from_drive", "odometer"]


ODO_SCALE_BOUNDS = (0.8, 1.25)  # tyre wear, pressure and load move a scale by a few %
# a fused mounting angle is taken where the fusion pins it this well (deg, 1σ)
MOUNT_FUSED_SIGMA_DEG = 0.3


def mounting_from_drive(rec: Recording, cfg) -> dict:
    """``mounting`` (roll/pitch from gravity at the stops, yaw from the forward acceleration),
    its pitch and yaw then refined by the fusion started from it where the log has GNSS: a
    stop on a grade tilts the gravity pitch by the grade (a simulated car stopping on 1-2 %
    grades: 0.5-1.5° off), while the fusion's no-sideslip / no-climb constraint along the
    whole drive pins the pitch and yaw (σ ≲ 0.05°: within 0.15° of the truth on ten simulated
    drives, where gravity's pitch was up to 1.5° off and the yaw 0.25°). The roll stays
    gravity's: nothing while driving tells it from the road's camber or a lateral
    accelerometer bias (the fused roll's σ stays ~1.5°). A fused solution that fails its
    self-checks keeps gravity's angles, said."""
    from dataclasses import replace as _replace

    from navtool.nav.pipeline import fuse

    sec = mounting(rec)
    level = (
        "gravity at the stops, the vehicle taken as level there (a camber tilts it)"
        if sec["static_samples"] >= 100
        else "gravity while driving steadily straight (the roads' mean grade and camber in it)"
    )
    sec["roll_from"] = level
    sec["pitch_yaw_from"] = f"pitch: {level}; yaw: the forward acceleration"
    if not sec["yaw_observed"]:
        sec["pitch_yaw_from"] = f"pitch: {level}; yaw: not observed (the log never moves)"
        return sec
    if rec.gnss is None or not rec.gnss.has_fix.any():
        sec["pitch_yaw_from"] += " (no GNSS in the log to refine them by the fusion)"
        return sec
    cfg = cfg.with_vehicle(imu_mounting_rpy_deg=tuple(float(x) for x in sec["rpy_deg"]))
    cfg = _replace(cfg, outages_s=())
    res = fuse(rec, cfg)
    if res.checks["fused"]["verdict"] != "pass":
        sec["pitch_yaw_from"] += " (the fusion over the drive failed its self-checks: not refined)"
        return sec
    fused = np.degrees(np.asarray(res.states["mounting_rpy_rad"], float)[-1])
    sd = np.degrees(np.asarray(res.states["sigma_mounting_rad"], float)[-1])
    rpy = list(map(float, sec["rpy_deg"]))
    used = [i for i in (1, 2) if sd[i] < MOUNT_FUSED_SIGMA_DEG]
    for i in used:
        rpy[i] = float(fused[i])
    sec["rpy_gravity_accel_deg"] = list(map(float, sec["rpy_deg"]))
    sec["rpy_deg"] = rpy
    sec["rotation_xyzw"] = Rotation.from_euler("xyz", rpy, degrees=True).as_quat().tolist()
    sec["sigma_rpy_fused_deg"] = [float(x) for x in sd]
    if used:
        names = " and ".join(("pitch", "yaw")[i - 1] for i in used)
        sec["pitch_yaw_from"] = (
            f"{names}: the fusion over the drive (no-sideslip and no-climb constraints with "
            "GNSS), started from gravity's / the forward acceleration's"
        )
    return sec


def odometer(rec: Recording, cfg) -> dict:
    from navtool.nav.pipeline import fuse

    if rec.wheel is None:
        raise CalibrationError("odometer calibration needs wheel speed (and steering) data")
    if rec.gnss is None or not rec.gnss.has_fix.any():
        raise CalibrationError("odometer calibration needs GNSS fixes to compare against")
    res = fuse(rec, cfg)  # stops with the unit fix when the speed is off by 2–4× (km/h, mph)
    st = res.states
    k = float(st["odo_scale"][-1])
    if not ODO_SCALE_BOUNDS[0] <= k <= ODO_SCALE_BOUNDS[1]:
        raise CalibrationError(
            f"odometer: scale {k:.3f} is outside the plausible {ODO_SCALE_BOUNDS[0]}–"
            f"{ODO_SCALE_BOUNDS[1]} (a tyre is never that far off): the wheel speed's unit, "
            "wheel radius or encoder scale is wrong; fix the mapping ([units] speed) first"
        )
    out = {
        "scale": float(st["odo_scale"][-1]),
        "sigma_scale": float(st["sigma_odo_scale"][-1]),
        "method": "EKF state estimate (smoothed) over the drive",
    }
    w = rec.wheel
    if w.steering_rad is None:
        # the steering offset would be its prior (0 ± 1°), a number nothing measured
        out["note"] = "no steering angle in the log: the steering offset is not calibrated"
        return out
    out |= {
        "steering_offset_rad": float(st["steering_offset_rad"][-1]),  # road wheel
        "sigma_steering_offset_rad": float(st["sigma_steering_offset_rad"][-1]),
        "wheelbase_m": cfg.vehicle.wheelbase_m,
        "steering_ratio": cfg.vehicle.steering_ratio,
    }
    # steering ratio / wheelbase check: regress the fused yaw rate on v·tan(δ), δ the
    # road-wheel angle (the signal over the ratio, less the offset the filter estimated)
    f = res.solutions["fused"]
    yaw = np.unwrap(Rotation.from_quat(np.array(f.quat_nb_xyzw)).as_euler("ZYX")[:, 0])
    tf = seconds(f.t_ns, f.t_ns[0])
    rate = np.gradient(yaw, tf)
    tw = seconds(w.t_ns, f.t_ns[0])
    v = np.interp(tf, tw, w.speed_mps) / out["scale"]
    d = np.interp(tf, tw, w.steering_rad) / cfg.vehicle.steering_ratio
    d -= out["steering_offset_rad"]
    sel = (v > 3) & (np.abs(v * np.tan(d) / cfg.vehicle.wheelbase_m) > 0.01)  # > 0.6 °/s
    if sel.sum() > 50:
        x = v[sel] * np.tan(d[sel])
        k = float(np.sum(x * rate[sel]) / np.sum(x * x))  # = 1/L_effective
        out["wheelbase_implied_m"] = 1.0 / k
        out["wheelbase_check_speed_mps"] = float(np.median(v[sel]))
        out["wheelbase_check"] = (
            "ok"
            if abs(1.0 / k / cfg.vehicle.wheelbase_m - 1) < 0.05
            else f"the yaw rate implies a wheelbase of {1 / k:.2f} m (configured "
            f"{cfg.vehicle.wheelbase_m:.2f} m) at {np.median(v[sel]):.0f} m/s: check the "
            "wheelbase or the steering ratio (a car's understeer also lengthens it at "
            "speed: L + K·v²; the fusion's bicycle model assumes none)"
        )
    return out


def gyro_bias_from_drive(rec: Recording, cfg) -> dict:
    """The gyro bias of a log that never stands still (a drive cut while moving, a phone's
    minute on the road): the fusion's smoothed bias state (Groves 2013, §14.2: observable
    from GNSS through the attitude — roll/pitch from gravity, yaw from the track), its median
    over the drive and its σ. rad/s in the IMU's axes, as a static calibration's. Only the
    bias: a scale needs known turns or a tumble."""
    from navtool.nav.pipeline import fuse

    if rec.gnss is None or not rec.gnss.has_fix.any():
        raise CalibrationError(
            "gyro calibration: the log never stands still and has no GNSS fixes to observe "
            "the bias while moving; record the IMU at rest for a few seconds"
        )
    res = fuse(rec, cfg)
    st = res.states
    b = np.median(st["gyro_bias_rps"], axis=0)
    sd = np.median(st["sigma_gyro_bias_rps"], axis=0)
    return {
        "bias_rps": b.tolist(),
        "sigma_bias_rps": sd.tolist(),
        # the bias's own wander over the drive (a temperature drift): beside σ
        "bias_spread_rps": np.ptp(st["gyro_bias_rps"], axis=0).tolist(),
        "matrix": np.eye(3).tolist(),
        "method": "bias only: EKF state estimate (smoothed) over the drive (no standstill)",
    }
