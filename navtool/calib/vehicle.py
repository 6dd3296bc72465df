"""Vehicle calibrations from a drive: odometer scale, steering offset and ratio (from the
fusion filter, which estimates them as states), and the IMU mounting rotation (roll/pitch from
gravity at standstill — the thesis's gravity compensation, §10.1 — and yaw from the direction
of the forward acceleration while driving straight)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import CalibrationError
from navtool.model import Recording, seconds
from navtool.nav.so3 import level_rotation


def odometer(rec: Recording, cfg) -> dict:
    from navtool.nav import fuse

    if rec.wheel is None:
        raise CalibrationError("odometer calibration needs wheel speed (and steering) data")
    if rec.gnss is None or not rec.gnss.has_fix.any():
        raise CalibrationError("odometer calibration needs GNSS fixes to compare against")
    res = fuse(rec, cfg)
    st = res.states
    out = {
        "scale": float(st["odo_scale"][-1]),
        "sigma_scale": float(st["sigma_odo_scale"][-1]),
        "steering_offset_rad": float(st["steering_offset_rad"][-1]),
        "sigma_steering_offset_rad": float(st["sigma_steering_offset_rad"][-1]),
        "wheelbase_m": cfg.vehicle.wheelbase_m,
        "steering_ratio": cfg.vehicle.steering_ratio,
        "method": "EKF state estimate (smoothed) over the drive",
    }
    # steering ratio / wheelbase check: regress the fused yaw rate on v·tan(δ)
    w = rec.wheel
    if w.steering_rad is not None:
        f = res.solutions["fused"]
        yaw = np.unwrap(Rotation.from_quat(np.array(f.quat_nb_xyzw)).as_euler("ZYX")[:, 0])
        tf = seconds(f.t_ns, f.t_ns[0])
        rate = np.gradient(yaw, tf)
        tw = seconds(w.t_ns, f.t_ns[0])
        v = np.interp(tf, tw, w.speed_mps) / out["scale"]
        d = np.interp(tf, tw, w.steering_rad) - out["steering_offset_rad"]
        sel = (v > 3) & (np.abs(d) > 0.01)
        if sel.sum() > 50:
            x = v[sel] * np.tan(d[sel] / cfg.vehicle.steering_ratio)
            k = float(np.sum(x * rate[sel]) / np.sum(x * x))  # = 1/L_effective
            out["wheelbase_implied_m"] = 1.0 / k
            out["wheelbase_check"] = (
                "ok"
                if abs(1.0 / k / cfg.vehicle.wheelbase_m - 1) < 0.05
                else f"the yaw rate implies a wheelbase of {1 / k:.2f} m (configured "
                f"{cfg.vehicle.wheelbase_m:.2f} m): check the wheelbase or the steering ratio"
            )
    return out


def mounting(rec: Recording) -> dict:
    if rec.imu is None:
        raise CalibrationError("mounting calibration needs an IMU stream")
    imu = rec.imu
    t = seconds(imu.t_ns, imu.t_ns[0])
    a = np.array(imu.accel_b_mps2)
    if rec.wheel is None:
        raise CalibrationError(
            "mounting calibration needs wheel speed to tell standstill and straight driving"
        )
    tw = seconds(rec.wheel.t_ns, imu.t_ns[0])
    v = np.interp(t, tw, rec.wheel.speed_mps)
    still = np.abs(v) < 0.02  # wheel odometry noise at standstill is a few mm/s
    if still.sum() < 100:
        raise CalibrationError("mounting: no standstill of ≥ 1 s (wheel speed 0) in the log")
    f = a[still].mean(axis=0)
    r_tilt = level_rotation(f)  # IMU axes → level frame
    lev = r_tilt.apply(a)
    # both accelerations smoothed over 0.5 s: the wheel speed's derivative is noisy
    dt = float(np.median(np.diff(t)))
    k = max(int(round(0.5 / dt)), 1)

    def smooth(x):
        return np.convolve(x, np.ones(k) / k, mode="same")

    acc = smooth(np.gradient(v, t))
    yaw_rate = r_tilt.apply(np.array(imu.gyro_b_rps))[:, 2]  # about the vertical, any mounting
    yaw_rate -= yaw_rate[still].mean()  # an uncalibrated gyro's bias
    straight = (np.abs(acc) > 0.5) & (np.abs(smooth(yaw_rate)) < 0.02) & (v > 1)
    if straight.sum() < 100:
        raise CalibrationError(
            "mounting: no straight acceleration or braking (> 0.5 m/s²) found to observe the yaw"
        )
    hx, hy = smooth(lev[:, 0])[straight], smooth(lev[:, 1])[straight]
    u = acc[straight]
    # least squares: the IMU's horizontal acceleration = the wheels' along (cos yaw, sin yaw)
    yaw = float(np.arctan2(u @ hy, u @ hx))
    along = hx * np.cos(yaw) + hy * np.sin(yaw)
    gain = float(u @ along / (u @ u))
    corr = float(np.corrcoef(u, along)[0, 1])
    if corr < 0.7 or not 0.7 < gain < 1.4:
        raise CalibrationError(
            f"mounting: the IMU's acceleration does not follow the wheel speed's (correlation "
            f"{corr:.2f}, gain {gain:.2f} over {int(straight.sum())} straight samples): slip "
            "or a noisy wheel speed; the yaw is not observable from this log"
        )
    # IMU→vehicle: undo the tilt, then the yaw
    r_vb = Rotation.from_euler("z", -yaw) * r_tilt
    return {
        "rotation_xyzw": r_vb.as_quat().tolist(),
        "rpy_deg": np.degrees(r_vb.as_euler("xyz")).tolist(),
        "static_samples": int(still.sum()),
        "straight_samples": int(straight.sum()),
        "accel_correlation": corr,
        "accel_gain": gain,
    }
