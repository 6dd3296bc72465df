"""Model ↔ ROS message conversion (both directions), for the canonical topics.

Canonical topics written by ``ingest`` and read back by every command:

=====================  ==========================================  ==============================
topic                  type                                        content
=====================  ==========================================  ==============================
``/imu``               sensor_msgs/msg/Imu                         accel m/s², gyro rad/s, FLU
``/mag``               sensor_msgs/msg/MagneticField               tesla
``/gnss/fix``          sensor_msgs/msg/NavSatFix                   fixes, ENU covariance m²
``/gnss/gpsfix``       gps_msgs/msg/GPSFix                         same + satellites used
``/gnss/vel``          geometry_msgs/msg/TwistWithCovarianceStamped  ENU velocity m/s
``/wheel/ackermann``   ackermann_msgs/msg/AckermannDriveStamped    speed m/s + steering rad
``/wheel/twist``       geometry_msgs/msg/TwistStamped              linear.x speed, angular.z yaw
``/wheel/speeds``      sensor_msgs/msg/JointState                  per-wheel linear speed m/s
``/wheel/odom``        nav_msgs/msg/Odometry                       body twist + altimeter height
``/baro``              sensor_msgs/msg/FluidPressure               static pressure Pa
``/ground_truth/odom`` nav_msgs/msg/Odometry                       simulator truth, frame map
``/ground_truth/fix``  sensor_msgs/msg/NavSatFix                   simulator truth, geodetic
=====================  ==========================================  ==============================
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from navtool.geodesy import enu_to_geodetic
from navtool.model import GnssFixes, ImuSamples, MagSamples, Trajectory, WheelOdometry

TOPIC_IMU = "/imu"
TOPIC_MAG = "/mag"
TOPIC_FIX = "/gnss/fix"
TOPIC_GPSFIX = "/gnss/gpsfix"
TOPIC_GNSS_VEL = "/gnss/vel"
TOPIC_ACKERMANN = "/wheel/ackermann"
TOPIC_TWIST = "/wheel/twist"
TOPIC_WHEELS = "/wheel/speeds"
TOPIC_ODOM = "/wheel/odom"  # an aircraft's odometry with its altimeter's height
TOPIC_BARO = "/baro"
TOPIC_GT_ODOM = "/ground_truth/odom"
TOPIC_GT_FIX = "/ground_truth/fix"

IMU = "sensor_msgs/msg/Imu"
MAG = "sensor_msgs/msg/MagneticField"
FLUID_PRESSURE = "sensor_msgs/msg/FluidPressure"
NAVSATFIX = "sensor_msgs/msg/NavSatFix"
GPSFIX = "gps_msgs/msg/GPSFix"
GPSFIX_ROS1 = "gps_common/msg/GPSFix"  # ROS 1's gps_common: the same fields
ODOM = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/TwistStamped"
TWISTCOV = "geometry_msgs/msg/TwistWithCovarianceStamped"
ACKERMANN = "ackermann_msgs/msg/AckermannDriveStamped"
JOINTSTATE = "sensor_msgs/msg/JointState"
TFMSG = "tf2_msgs/msg/TFMessage"
PATH = "nav_msgs/msg/Path"
# Autoware's vehicle interface (autoware_auto_vehicle_msgs up to 2023, then
# autoware_vehicle_msgs): the vehicle's own speed / yaw rate and road-wheel angle
VELOCITY_REPORTS = ("autoware_vehicle_msgs/msg/VelocityReport",
                    "autoware_auto_vehicle_msgs/msg/VelocityReport")  # fmt: skip
STEERING_REPORTS = ("autoware_vehicle_msgs/msg/SteeringReport",
                    "autoware_auto_vehicle_msgs/msg/SteeringReport")  # fmt: skip
NMEA_SENTENCE = "nmea_msgs/msg/Sentence"  # raw NMEA, one sentence a message (nmea_navsat_driver)
CAN_FRAME = "can_msgs/msg/Frame"  # raw CAN frames (socketcan_bridge, ros2_socketcan)

# the columns of /navtool/states (std_msgs/Float64MultiArray, 1 Hz): the filter's sensor
# states, written by fuse, read by report (here, so reading them loads no writer)
STATE_LABELS = [
    "accel_bias_x_mps2",
    "accel_bias_y_mps2",
    "accel_bias_z_mps2",
    "gyro_bias_x_rps",
    "gyro_bias_y_rps",
    "gyro_bias_z_rps",
    "odo_scale",
    "steering_offset_rad",
    "mount_roll_rad",
    "mount_pitch_rad",
    "mount_yaw_rad",
    "imu_lever_x_m",
    "imu_lever_y_m",
    "imu_lever_z_m",
    "gnss_lever_x_m",
    "gnss_lever_y_m",
    "gnss_lever_z_m",
    # their 1σ (smoothed when the run was), for σ bands and the report's lever note
    "sigma_odo_scale",
    "sigma_steering_offset_rad",
    "sigma_mount_roll_rad",
    "sigma_mount_pitch_rad",
    "sigma_mount_yaw_rad",
    "sigma_imu_lever_x_m",
    "sigma_imu_lever_y_m",
    "sigma_imu_lever_z_m",
    "sigma_gnss_lever_x_m",
    "sigma_gnss_lever_y_m",
    "sigma_gnss_lever_z_m",
    "gnss_time_offset_s",
    "sigma_gnss_time_offset_s",
    "sigma_accel_bias_x_mps2",
    "sigma_accel_bias_y_mps2",
    "sigma_accel_bias_z_mps2",
    "sigma_gyro_bias_x_rps",
    "sigma_gyro_bias_y_rps",
    "sigma_gyro_bias_z_rps",
    "gyro_scale_error",  # relative, about the vehicle's vertical axis (measured = (1 + s) true)
    "sigma_gyro_scale_error",
]


class MsgFactory:
    """Builds rosbags message objects of one typestore."""

    def __init__(self, ts):
        self.T = ts.types

    def stamp(self, t_ns: int):
        t = int(t_ns)
        return self.T["builtin_interfaces/msg/Time"](
            sec=t // 1_000_000_000, nanosec=t % 1_000_000_000
        )

    def header(self, t_ns: int, frame: str):
        return self.T["std_msgs/msg/Header"](stamp=self.stamp(t_ns), frame_id=frame)

    def vec3(self, v):
        return self.T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat(self, q):
        return self.T["geometry_msgs/msg/Quaternion"](
            x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])
        )

    def point(self, p):
        return self.T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2]))


_ZERO9 = np.zeros(9)
_UNKNOWN9 = np.r_[-1.0, np.zeros(8)]  # REP-145/sensor_msgs: cov[0] = -1 → not provided


def imu_msgs(f: MsgFactory, imu: ImuSamples) -> Iterator[tuple[int, Any]]:
    Imu = f.T[IMU]
    frame = imu.frame_id or "imu_link"
    has_q = imu.quat_nb_xyzw is not None
    for i in range(len(imu)):
        t = int(imu.t_ns[i])
        q = imu.quat_nb_xyzw[i] if has_q else (0.0, 0.0, 0.0, 1.0)
        q_ok = has_q and np.all(np.isfinite(q))
        yield (
            t,
            Imu(
                header=f.header(t, frame),
                orientation=f.quat(q if q_ok else (0, 0, 0, 1)),
                orientation_covariance=_ZERO9 if q_ok else _UNKNOWN9,
                angular_velocity=f.vec3(imu.gyro_b_rps[i]),
                angular_velocity_covariance=_ZERO9,
                linear_acceleration=f.vec3(imu.accel_b_mps2[i]),
                linear_acceleration_covariance=_ZERO9,
            ),
        )


def imu_rows(imu: ImuSamples) -> np.ndarray:
    """CDR rows of ``imu_msgs``' messages, encoded at once (``cdr_fast``)."""
    from navtool.io.codecs import cdr_fast

    n = len(imu)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    cov = np.tile(_UNKNOWN9, (n, 1))
    if imu.quat_nb_xyzw is not None:
        ok = np.all(np.isfinite(np.asarray(imu.quat_nb_xyzw)), axis=1)
        q[ok] = np.asarray(imu.quat_nb_xyzw)[ok]
        cov[ok] = 0.0
    return cdr_fast.imu(
        imu.t_ns, imu.frame_id or "imu_link", q, cov, imu.gyro_b_rps, imu.accel_b_mps2
    )


def mag_rows(mag: MagSamples) -> np.ndarray:
    """CDR rows of ``mag_msgs``' messages (``cdr_fast``)."""
    from navtool.io.codecs import cdr_fast

    return cdr_fast.magnetic_field(mag.t_ns, mag.frame_id or "imu_link", mag.field_b_T)


def mag_msgs(f: MsgFactory, mag: MagSamples) -> Iterator[tuple[int, Any]]:
    M = f.T[MAG]
    frame = mag.frame_id or "imu_link"
    for i in range(len(mag)):
        t = int(mag.t_ns[i])
        yield (
            t,
            M(
                header=f.header(t, frame),
                magnetic_field=f.vec3(mag.field_b_T[i]),
                magnetic_field_covariance=_ZERO9,
            ),
        )


def baro_msgs(f: MsgFactory, baro) -> Iterator[tuple[int, Any]]:
    frame = baro.frame_id or "baro"
    for i in range(len(baro)):
        t = int(baro.t_ns[i])
        yield (
            t,
            f.T[FLUID_PRESSURE](
                header=f.header(t, frame), fluid_pressure=float(baro.pressure_pa[i]), variance=0.0
            ),
        )


def read_fluid_pressure(m) -> dict:
    return {"pressure": float(m.fluid_pressure)}


def navsatfix(f: MsgFactory, t: int, frame: str, lat, lon, alt, cov, status: int):
    st = f.T["sensor_msgs/msg/NavSatStatus"](status=int(status), service=1)
    c = np.asarray(cov, dtype=float).reshape(9)
    known = np.all(np.isfinite(c))
    return f.T[NAVSATFIX](
        header=f.header(t, frame),
        status=st,
        latitude=float(lat),
        longitude=float(lon),
        altitude=float(alt),
        position_covariance=c if known else _ZERO9,
        position_covariance_type=3 if known else 0,
    )


def navsat_rows(g: GnssFixes) -> np.ndarray:
    """CDR rows of the NavSatFix messages ``gnss_msgs`` writes (``cdr_fast``)."""
    from navtool.io.codecs import cdr_fast

    n = len(g)
    c = np.asarray(g.pos_cov_m2, float).reshape(n, 9)
    known = np.all(np.isfinite(c), axis=1)
    cov = np.where(known[:, None], c, 0.0)
    return cdr_fast.navsatfix(
        g.t_ns, g.frame_id or "gnss", g.lat_deg, g.lon_deg, g.alt_m, cov,
        np.where(known, 3, 0), np.asarray(g.status),
    )  # fmt: skip


def gnss_msgs(
    f: MsgFactory, g: GnssFixes, navsat: bool = True
) -> Iterator[tuple[str, str, int, Any]]:
    """The fixes as messages; ``navsat=False``: all but the NavSatFix ones (``navsat_rows``)."""
    frame = g.frame_id or "gnss"
    for i in range(len(g)):
        t = int(g.t_ns[i])
        if navsat:
            yield (
                TOPIC_FIX,
                NAVSATFIX,
                t,
                navsatfix(
                    f, t, frame, g.lat_deg[i], g.lon_deg[i], g.alt_m[i], g.pos_cov_m2[i],
                    g.status[i],
                ),
            )  # fmt: skip
        if g.num_sats is not None:
            st = f.T["gps_msgs/msg/GPSStatus"](
                header=f.header(t, frame),
                satellites_used=max(int(g.num_sats[i]), 0),
                satellite_used_prn=np.zeros(0, np.int32),
                satellites_visible=max(int(g.num_sats[i]), 0),
                satellite_visible_prn=np.zeros(0, np.int32),
                satellite_visible_z=np.zeros(0, np.int32),
                satellite_visible_azimuth=np.zeros(0, np.int32),
                satellite_visible_snr=np.zeros(0, np.int32),
                status=int(g.status[i]),
                motion_source=0,
                orientation_source=0,
                position_source=1,
            )
            z = 0.0
            c = g.pos_cov_m2[i]
            yield (
                TOPIC_GPSFIX,
                GPSFIX,
                t,
                f.T[GPSFIX](
                    header=f.header(t, frame),
                    status=st,
                    latitude=float(g.lat_deg[i]),
                    longitude=float(g.lon_deg[i]),
                    altitude=float(g.alt_m[i]),
                    track=z,
                    speed=z,
                    climb=z,
                    pitch=z,
                    roll=z,
                    dip=z,
                    time=t * 1e-9,
                    gdop=z,
                    pdop=z,
                    hdop=z,
                    vdop=z,
                    tdop=z,
                    err=z,
                    err_horz=z,
                    err_vert=z,
                    err_track=z,
                    err_speed=z,
                    err_climb=z,
                    err_time=z,
                    err_pitch=z,
                    err_roll=z,
                    err_dip=z,
                    position_covariance=np.nan_to_num(c.reshape(9)),
                    position_covariance_type=3 if np.all(np.isfinite(c)) else 0,
                ),
            )
        if g.vel_n_mps is not None and np.all(np.isfinite(g.vel_n_mps[i])):
            tw = f.T["geometry_msgs/msg/Twist"](
                linear=f.vec3(g.vel_n_mps[i]), angular=f.vec3((0, 0, 0))
            )
            yield (
                TOPIC_GNSS_VEL,
                TWISTCOV,
                t,
                f.T[TWISTCOV](
                    header=f.header(t, "enu"),
                    twist=f.T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=tw, covariance=_twist_cov(g, i)
                    ),
                ),
            )


def ackermann_rows(w: WheelOdometry) -> np.ndarray | None:
    """CDR rows of the Ackermann messages ``wheel_msgs`` writes (None without steering)."""
    from navtool.io.codecs import cdr_fast

    if w.steering_rad is None:
        return None
    return cdr_fast.ackermann(w.t_ns, w.frame_id or "base_link", w.steering_rad, w.speed_mps)


def wheel_msgs(
    f: MsgFactory, w: WheelOdometry, ackermann: bool = True
) -> Iterator[tuple[str, str, int, Any]]:
    """The wheel odometry as messages; ``ackermann=False``: all but the Ackermann ones
    (``ackermann_rows``)."""
    frame = w.frame_id or "base_link"
    twist_needed = (
        w.yaw_rate_rps is not None or w.steering_rad is None or w.vel_left_mps is not None
    )
    for i in range(len(w)):
        t = int(w.t_ns[i])
        if w.steering_rad is not None and ackermann:
            d = f.T["ackermann_msgs/msg/AckermannDrive"](
                steering_angle=float(w.steering_rad[i]),
                steering_angle_velocity=0.0,
                speed=float(w.speed_mps[i]),
                acceleration=0.0,
                jerk=0.0,
            )
            yield TOPIC_ACKERMANN, ACKERMANN, t, f.T[ACKERMANN](header=f.header(t, frame), drive=d)
        if twist_needed:
            yr = float(w.yaw_rate_rps[i]) if w.yaw_rate_rps is not None else float("nan")
            left = 0.0 if w.vel_left_mps is None else float(w.vel_left_mps[i])
            up = 0.0 if w.vel_up_mps is None else float(w.vel_up_mps[i])
            tw = f.T["geometry_msgs/msg/Twist"](
                linear=f.vec3((w.speed_mps[i], left, up)), angular=f.vec3((0, 0, yr))
            )
            if w.height_m is None:
                yield TOPIC_TWIST, TWIST, t, f.T[TWIST](header=f.header(t, frame), twist=tw)
            else:  # an aircraft's odometry with its altimeter: the pose carries the height
                pose = f.T["geometry_msgs/msg/Pose"](
                    position=f.point((0.0, 0.0, float(w.height_m[i]))),
                    orientation=f.quat((0.0, 0.0, 0.0, 1.0)),
                )
                z36 = np.zeros(36)
                yield (
                    TOPIC_ODOM,
                    ODOM,
                    t,
                    f.T[ODOM](
                        header=f.header(t, "odom"),
                        child_frame_id=frame,
                        pose=f.T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=z36),
                        twist=f.T["geometry_msgs/msg/TwistWithCovariance"](
                            twist=tw, covariance=z36
                        ),
                    ),
                )
        if w.wheel_speeds_mps is not None:
            yield (
                TOPIC_WHEELS,
                JOINTSTATE,
                t,
                f.T[JOINTSTATE](
                    header=f.header(t, frame),
                    name=list(w.wheel_names),
                    position=np.zeros(0),
                    velocity=np.asarray(w.wheel_speeds_mps[i], float),
                    effort=np.zeros(0),
                ),
            )


def _cov6(p_cov, a_cov):
    c = np.zeros((6, 6))
    if p_cov is not None:
        c[:3, :3] = p_cov
    if a_cov is not None:
        c[3:, 3:] = a_cov
    return c.reshape(36)


def odometry_msg(
    f: MsgFactory,
    traj: Trajectory,
    i: int,
    vb: np.ndarray,
    r_bn: np.ndarray,
    child: str = "base_link",
    frame: str = "map",
):
    """nav_msgs/Odometry: pose in ``frame`` (ENU), twist ``vb`` in the child (body) frame."""
    t = int(traj.t_ns[i])
    q = traj.quat_nb_xyzw[i]
    pose = f.T["geometry_msgs/msg/Pose"](position=f.point(traj.pos_n_m[i]), orientation=f.quat(q))
    pcov = traj.pos_cov_m2[i] if traj.pos_cov_m2 is not None else None
    acov = traj.att_cov_rad2[i] if traj.att_cov_rad2 is not None else None
    tcov = np.zeros((6, 6))
    if traj.vel_cov_m2ps2 is not None:
        tcov[:3, :3] = r_bn @ traj.vel_cov_m2ps2[i] @ r_bn.T
    return f.T[ODOM](
        header=f.header(t, frame),
        child_frame_id=child,
        pose=f.T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=_cov6(pcov, acov)),
        twist=f.T["geometry_msgs/msg/TwistWithCovariance"](
            twist=f.T["geometry_msgs/msg/Twist"](
                linear=f.vec3(vb),
                angular=f.vec3(traj.rate_b_rps[i] if traj.rate_b_rps is not None else (0, 0, 0)),
            ),
            covariance=tcov.reshape(36),
        ),
    )


def trajectory_msgs(
    f: MsgFactory,
    traj: Trajectory,
    odom_topic: str,
    fix_topic: str | None,
    child: str = "base_link",
) -> Iterator[tuple[str, str, int, Any]]:
    from scipy.spatial.transform import Rotation

    lat, lon, alt = enu_to_geodetic(traj.pos_n_m, traj.origin)
    r_bn = Rotation.from_quat(np.array(traj.quat_nb_xyzw)).inv()
    vb = r_bn.apply(np.array(traj.vel_n_mps))
    m_bn = r_bn.as_matrix()
    for i in range(len(traj)):
        t = int(traj.t_ns[i])
        yield odom_topic, ODOM, t, odometry_msg(f, traj, i, vb[i], m_bn[i], child)
        if fix_topic:
            cov = traj.pos_cov_m2[i] if traj.pos_cov_m2 is not None else np.full((3, 3), np.nan)
            yield fix_topic, NAVSATFIX, t, navsatfix(f, t, child, lat[i], lon[i], alt[i], cov, 0)


# ---------------------------------------------------------------- reading: msg → values


def stamp_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _v(v) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def read_imu(m) -> dict:
    q = m.orientation
    qc = np.asarray(m.orientation_covariance)
    qv = (
        (q.x, q.y, q.z, q.w)
        if qc.size and qc[0] >= 0 and (q.x or q.y or q.z or q.w)
        else (np.nan,) * 4
    )
    return {"accel": _v(m.linear_acceleration), "gyro": _v(m.angular_velocity), "quat": qv}


def read_mag(m) -> dict:
    return {"field": _v(m.magnetic_field)}


def read_navsatfix(m) -> dict:
    cov = np.asarray(m.position_covariance, float).reshape(3, 3)
    if m.position_covariance_type == 0:
        cov = np.full((3, 3), np.nan)
    return {
        "lat": m.latitude,
        "lon": m.longitude,
        "alt": m.altitude,
        "cov": cov,
        "status": int(m.status.status),
        "sats": -1,
    }


def read_gpsfix(m) -> dict:
    cov = np.asarray(m.position_covariance, float).reshape(3, 3)
    if m.position_covariance_type == 0:
        cov = np.full((3, 3), np.nan)
    st = int(m.status.status)
    # speed/track/climb count only with a stated error (gpsd: 95 % bounds); zeros = not given
    vel = np.full(3, np.nan)
    vcov = np.full((3, 3), np.nan)
    if m.err_speed > 0 and np.isfinite(m.speed) and np.isfinite(m.track):
        tr = np.radians(m.track)  # degrees clockwise from north
        climb = m.climb if np.isfinite(m.climb) else 0.0
        vel = np.array([m.speed * np.sin(tr), m.speed * np.cos(tr), climb])
        s_h = m.err_speed / 2.0
        s_v = m.err_climb / 2.0 if m.err_climb > 0 else 2 * s_h
        vcov = np.diag([s_h * s_h, s_h * s_h, s_v * s_v])
    return {
        "lat": m.latitude,
        "lon": m.longitude,
        "alt": m.altitude,
        "cov": cov,
        "status": -1 if st < -1 else min(st, 2),
        "sats": int(m.status.satellites_used),
        "vel": vel,
        "vcov": vcov,
    }


def gpsfix_columns(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``read_gpsfix`` for a whole topic at once: from the columns of ``layout.decode_rows``."""
    n = len(c["latitude"])
    cov = c["position_covariance"].reshape(n, 3, 3).astype(float)
    cov[c["position_covariance_type"] == 0] = np.nan
    st = c["status.status"].astype(int)
    speed, track, climb = c["speed"], c["track"], c["climb"]
    ok = (c["err_speed"] > 0) & np.isfinite(speed) & np.isfinite(track)
    tr = np.radians(track)
    vel = np.full((n, 3), np.nan)
    vel[ok] = np.c_[speed * np.sin(tr), speed * np.cos(tr), np.where(np.isfinite(climb), climb, 0)][
        ok
    ]
    s_h = c["err_speed"] / 2.0
    s_v = np.where(c["err_climb"] > 0, c["err_climb"] / 2.0, 2 * s_h)
    vcov = np.full((n, 3, 3), np.nan)
    vcov[ok] = 0.0
    vcov[ok, 0, 0] = vcov[ok, 1, 1] = (s_h * s_h)[ok]
    vcov[ok, 2, 2] = (s_v * s_v)[ok]
    return {
        "lat": c["latitude"],
        "lon": c["longitude"],
        "alt": c["altitude"],
        "cov": cov,
        "status": np.where(st < -1, -1, np.minimum(st, 2)).astype(float),
        "sats": c["status.satellites_used"].astype(float),
        "vel": vel,
        "vcov": vcov,
    }


def _twist_cols(t) -> dict:
    return {
        "speed": t.linear.x, "yaw_rate": t.angular.z, "speed_y": t.linear.y,
        "speed_z": t.linear.z,
    }  # fmt: skip


def quat_yaw(q) -> np.ndarray:
    """Yaw (rad, about z) of (N, 4) x, y, z, w quaternions (an odometry's pose)."""
    q = np.asarray(q, float).reshape(-1, 4)
    x, y, z, w = q.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def read_odom_as_wheel(m) -> dict:
    o = m.pose.pose.orientation
    return {
        **_twist_cols(m.twist.twist),
        "pose_yaw": float(quat_yaw((o.x, o.y, o.z, o.w))[0]),
        "pose_z": m.pose.pose.position.z,
    }


def read_twist(m) -> dict:
    return _twist_cols(m.twist)


def _twist_cov(g, i: int) -> np.ndarray:
    c = np.zeros((6, 6))
    if g.vel_cov_m2ps2 is not None and np.all(np.isfinite(g.vel_cov_m2ps2[i])):
        c[:3, :3] = g.vel_cov_m2ps2[i]
    return c.reshape(36)


def read_twistcov(m) -> dict:
    return _twist_cols(m.twist.twist)


def is_gnss_velocity_topic(topic: str) -> bool:
    """Receiver velocity topics (ENU twist): /gnss/vel, ublox's /fix_velocity, /gps/vel…"""
    t = topic.lower()
    return t.endswith("fix_velocity") or (
        any(k in t for k in ("gnss", "gps", "fix", "ublox", "septentrio", "novatel"))
        and "vel" in t.rsplit("/", 1)[-1]
    )


def read_gnss_vel(m) -> dict:
    """ENU velocity of the antenna (m/s) and its covariance (the twist's linear block; NaN
    when not given) from a TwistWithCovarianceStamped or TwistStamped."""
    tw = m.twist.twist if hasattr(m.twist, "twist") else m.twist
    cov = np.full((3, 3), np.nan)
    if hasattr(m.twist, "covariance"):
        c = np.asarray(m.twist.covariance, float).reshape(6, 6)[:3, :3]
        if np.all(np.isfinite(c)) and np.all(np.diag(c) > 0):
            cov = c
    return {"vel": (tw.linear.x, tw.linear.y, tw.linear.z), "vcov": cov}


def read_velocity_report(m) -> dict:
    """Autoware VelocityReport: longitudinal velocity m/s, heading rate rad/s (vehicle frame)."""
    return {"speed": float(m.longitudinal_velocity), "yaw_rate": float(m.heading_rate)}


def read_steering_report(m) -> dict:
    """Autoware SteeringReport: the road wheels' (tire) angle, rad, positive left."""
    return {"steering": float(m.steering_tire_angle)}


def read_sentence(m) -> dict:
    """The text of an nmea_msgs/Sentence; parsed into fixes per topic
    (``navtool.io.readers.nmea_read.sentence_stream``)."""
    return {"sentence": str(m.sentence)}


def read_ackermann(m) -> dict:
    return {"speed": m.drive.speed, "steering": m.drive.steering_angle}


def read_jointstate(m) -> dict:
    return {"names": tuple(m.name), "wheels": np.asarray(m.velocity, float)}


def read_odom_as_traj(m) -> dict:
    p = m.pose.pose.position
    q = m.pose.pose.orientation
    return {
        "pos": (p.x, p.y, p.z),
        "quat": (q.x, q.y, q.z, q.w),
        "vel_b": _v(m.twist.twist.linear),
        "cov": np.asarray(m.pose.covariance, float).reshape(6, 6)[:3, :3],
    }


def trajectory_rows(traj: Trajectory, child: str = "base_link", frame: str = "map"):
    """CDR rows of nav_msgs/Odometry and sensor_msgs/NavSatFix for every sample of ``traj``,
    encoded at once (``navtool.io.codecs.cdr_fast``); same content as ``trajectory_msgs``."""
    from scipy.spatial.transform import Rotation

    from navtool.io.codecs import cdr_fast

    n = len(traj)
    q = np.array(traj.quat_nb_xyzw)
    r_bn = Rotation.from_quat(q).inv()
    vb = r_bn.apply(np.array(traj.vel_n_mps))
    pose_cov = np.zeros((n, 6, 6))
    if traj.pos_cov_m2 is not None:
        pose_cov[:, :3, :3] = traj.pos_cov_m2
    if traj.att_cov_rad2 is not None:
        pose_cov[:, 3:, 3:] = traj.att_cov_rad2
    twist_cov = np.zeros((n, 6, 6))
    if traj.vel_cov_m2ps2 is not None:
        m = r_bn.as_matrix()
        twist_cov[:, :3, :3] = m @ np.array(traj.vel_cov_m2ps2) @ np.swapaxes(m, 1, 2)
    odom = cdr_fast.odometry(
        traj.t_ns,
        frame,
        child,
        traj.pos_n_m,
        q,
        pose_cov.reshape(n, 36),
        vb,
        twist_cov.reshape(n, 36),
        None if traj.rate_b_rps is None else np.asarray(traj.rate_b_rps),
    )
    lat, lon, alt = enu_to_geodetic(traj.pos_n_m, traj.origin)
    if traj.pos_cov_m2 is not None:
        cov, ctype = np.array(traj.pos_cov_m2).reshape(n, 9), np.full(n, 3)
    else:
        cov, ctype = np.zeros((n, 9)), np.zeros(n)
    fix = cdr_fast.navsatfix(traj.t_ns, child, lat, lon, alt, cov, ctype, np.zeros(n))
    tf = cdr_fast.tf_single(traj.t_ns, frame, child, traj.pos_n_m, q)
    return odom, fix, tf
