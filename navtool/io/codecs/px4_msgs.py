"""PX4's own uORB messages in a ROS 2 bag (``px4_msgs``: the uXRCE-DDS bridge of PX4 v1.14+,
its ``/fmu/out/...`` topics), read by their fields as PX4's ``msg/*.msg`` define them.

- ``SensorCombined``: ``accelerometer_m_s2`` (m/s²) and ``gyro_rad`` (rad/s), the airframe's
  FRD body axes → FLU;
- ``SensorGps`` (v1.14+): ``latitude_deg``/``longitude_deg``, ``altitude_ellipsoid_m``;
  ``VehicleGpsPosition`` (earlier): ``lat``/``lon`` (1e-7°), ``alt_ellipsoid`` (mm) — both
  with ``eph``/``epv`` (m) as σ, ``fix_type`` (3 = 3-D, 4 DGPS, 5/6 RTK float/fixed),
  ``satellites_used`` and the NED velocity when ``vel_ned_valid``;
- ``VehicleMagnetometer``: ``magnetometer_ga`` (gauss, FRD).

``VehicleStatus``'s ``system_type`` (a MAVLink MAV_TYPE) says the vehicle's kind; the IMU is
in the airframe's axes (no mounting screen), as in PX4's own ULog.

The messages have no ``std_msgs/Header``: their ``timestamp`` is µs since the autopilot's
boot, so the bag's record time stamps them (``bag_read``).
"""

from __future__ import annotations

import numpy as np

FRD = np.array([1.0, -1.0, -1.0])
SENSOR_COMBINED = "px4_msgs/msg/SensorCombined"
SENSOR_GPS = ("px4_msgs/msg/SensorGps", "px4_msgs/msg/VehicleGpsPosition")
MAGNETOMETER = "px4_msgs/msg/VehicleMagnetometer"
VEHICLE_STATUS = "px4_msgs/msg/VehicleStatus"  # its system_type (MAV_TYPE): what flies


def read_sensor_combined(m) -> dict:
    return {
        "accel": np.asarray(m.accelerometer_m_s2, float) * FRD,
        "gyro": np.asarray(m.gyro_rad, float) * FRD,
        "quat": (np.nan,) * 4,
    }


def read_magnetometer(m) -> dict:
    return {"field": np.asarray(m.magnetometer_ga, float) * 1e-4 * FRD}


def read_gps(m) -> dict:
    """SensorGps or VehicleGpsPosition → a fix (ENU covariance from eph/epv, m)."""
    if hasattr(m, "latitude_deg"):
        lat, lon = float(m.latitude_deg), float(m.longitude_deg)
        alt = float(getattr(m, "altitude_ellipsoid_m", getattr(m, "altitude_msl_m", np.nan)))
    else:
        lat, lon = m.lat * 1e-7, m.lon * 1e-7
        alt = float(getattr(m, "alt_ellipsoid", m.alt)) * 1e-3
    ft = int(m.fix_type)
    status = -1 if ft < 3 else 1 if ft == 4 else 2 if ft >= 5 else 0
    eph, epv = float(m.eph), float(m.epv)
    cov = np.full((3, 3), np.nan)
    if 0 < eph < 1e3:
        cov = np.diag([eph**2, eph**2, (epv if 0 < epv < 1e4 else 2 * eph) ** 2])
    vel = np.full(3, np.nan)
    vcov = np.full((3, 3), np.nan)
    if getattr(m, "vel_ned_valid", False):
        vel = np.array([m.vel_e_m_s, m.vel_n_m_s, -m.vel_d_m_s], float)
        s = float(getattr(m, "s_variance_m_s", 0.0))
        if s > 0:
            vcov = np.diag([s * s, s * s, 4 * s * s])  # (a speed σ, m/s, despite its name)
    return {
        "lat": lat if status >= 0 else np.nan,
        "lon": lon if status >= 0 else np.nan,
        "alt": alt,
        "cov": cov,
        "status": status,
        "sats": int(getattr(m, "satellites_used", -1)),
        "vel": vel,
        "vcov": vcov,
    }
