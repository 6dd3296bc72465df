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

__all__ = ["gyro_bias_from_drive", "mounting", "odometer"]


ODO_SCALE_BOUNDS = (0.8, 1.25)  # tyre wear, pressure and load move a scale by a few %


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
