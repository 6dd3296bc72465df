"""IMU→vehicle mounting rotation measured from a drive: roll/pitch from gravity at standstill
(the thesis's gravity compensation, §10.1), yaw from the direction of the forward acceleration
while driving straight, by least squares against the wheels' acceleration. Used by the fusion's
mounting screen and by ``navtool calibrate mounting``."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.errors import CalibrationError
from navtool.model import Recording, seconds
from navtool.nav.so3 import level_rotation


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
