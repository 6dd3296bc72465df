"""A ROS 2 bag of a PX4 vehicle through the uXRCE-DDS bridge (px4_msgs on /fmu/out/...):
SensorCombined (FRD), SensorGps (or the older VehicleGpsPosition) and VehicleMagnetometer,
written with rosbags' own rosbag2 MCAP writer (the definitions as PX4's msg/*.msg give them,
embedded as the bag's schemas), read back in FLU/ENU and fused."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import truth_rms
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from navtool.io import read_recording
from navtool.nav import fuse
from navtool.sim import simulate

FRD = np.array([1.0, -1.0, -1.0])
MSGS = {
    "px4_msgs/msg/SensorCombined": """uint64 timestamp
float32[3] gyro_rad
uint32 gyro_integral_dt
int32 accelerometer_timestamp_relative
float32[3] accelerometer_m_s2
uint32 accelerometer_integral_dt
uint8 accelerometer_clipping
uint8 gyro_clipping
uint8 accel_calibration_count
uint8 gyro_calibration_count
""",
    "px4_msgs/msg/SensorGps": """uint64 timestamp
uint64 timestamp_sample
uint32 device_id
float64 latitude_deg
float64 longitude_deg
float64 altitude_msl_m
float64 altitude_ellipsoid_m
float32 s_variance_m_s
float32 c_variance_rad
uint8 fix_type
float32 eph
float32 epv
float32 hdop
float32 vdop
int32 noise_per_ms
uint16 automatic_gain_control
uint8 jamming_state
int32 jamming_indicator
uint8 spoofing_state
float32 vel_m_s
float32 vel_n_m_s
float32 vel_e_m_s
float32 vel_d_m_s
float32 cog_rad
bool vel_ned_valid
int32 timestamp_time_relative
uint64 time_utc_usec
uint8 satellites_used
""",
    "px4_msgs/msg/VehicleGpsPosition": """uint64 timestamp
uint64 time_utc_usec
int32 lat
int32 lon
int32 alt
int32 alt_ellipsoid
float32 s_variance_m_s
float32 c_variance_rad
uint8 fix_type
float32 eph
float32 epv
float32 hdop
float32 vdop
int32 noise_per_ms
int32 jamming_indicator
float32 vel_m_s
float32 vel_n_m_s
float32 vel_e_m_s
float32 vel_d_m_s
float32 cog_rad
int32 timestamp_time_relative
float32 heading
bool vel_ned_valid
uint8 satellites_used
""",
    # (a few of its fields: the bag's own schema says which it has)
    "px4_msgs/msg/VehicleStatus": """uint64 timestamp
uint8 arming_state
uint8 nav_state
uint8 system_type
uint8 system_id
""",
    "px4_msgs/msg/VehicleMagnetometer": """uint64 timestamp
uint64 timestamp_sample
uint32 device_id
float32[3] magnetometer_ga
uint8 calibration_count
""",
}


def _write(path, rec, gps_type):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    for name, text in MSGS.items():
        ts.register(get_types_from_msg(text, name))
    T = {n.rsplit("/", 1)[1]: ts.types[n] for n in MSGS}
    boot = int(rec.imu.t_ns[0]) - 5_000_000_000  # the autopilot booted 5 s before
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        ci = w.add_connection("/fmu/out/sensor_combined", "px4_msgs/msg/SensorCombined",
                              typestore=ts)  # fmt: skip
        cg = w.add_connection("/fmu/out/vehicle_gps_position", gps_type, typestore=ts)
        cm = w.add_connection("/fmu/out/vehicle_magnetometer", "px4_msgs/msg/VehicleMagnetometer",
                              typestore=ts)  # fmt: skip
        cs = w.add_connection("/fmu/out/vehicle_status", "px4_msgs/msg/VehicleStatus",
                              typestore=ts)  # fmt: skip
        st = T["VehicleStatus"](timestamp=1, arming_state=2, nav_state=0, system_type=10,
                                system_id=1)  # fmt: skip
        msgs = [(int(rec.imu.t_ns[0]), cs, "px4_msgs/msg/VehicleStatus", st)]
        imu = rec.imu
        for i, t in enumerate(imu.t_ns.tolist()):
            m = T["SensorCombined"](
                timestamp=(t - boot) // 1000, gyro_rad=(imu.gyro_b_rps[i] * FRD).astype(np.float32),
                gyro_integral_dt=10000, accelerometer_timestamp_relative=0,
                accelerometer_m_s2=(imu.accel_b_mps2[i] * FRD).astype(np.float32),
                accelerometer_integral_dt=10000, accelerometer_clipping=0, gyro_clipping=0,
                accel_calibration_count=0, gyro_calibration_count=0,
            )  # fmt: skip
            msgs.append((t, ci, "px4_msgs/msg/SensorCombined", m))
        g = rec.gnss
        for i, t in enumerate(g.t_ns.tolist()):
            sig = float(np.sqrt(g.pos_cov_m2[i][0, 0]))
            common = dict(timestamp=(t - boot) // 1000, s_variance_m_s=0.0, c_variance_rad=0.0,
                          fix_type=3, eph=sig, epv=2 * sig, hdop=1.0, vdop=1.5, noise_per_ms=0,
                          jamming_indicator=0, vel_m_s=0.0, vel_n_m_s=0.0, vel_e_m_s=0.0,
                          vel_d_m_s=0.0, cog_rad=0.0, timestamp_time_relative=0,
                          time_utc_usec=t // 1000, vel_ned_valid=False,
                          satellites_used=11)  # fmt: skip
            if gps_type.endswith("SensorGps"):
                m = T["SensorGps"](**common, timestamp_sample=common["timestamp"], device_id=1,
                                   latitude_deg=float(g.lat_deg[i]),
                                   longitude_deg=float(g.lon_deg[i]),
                                   altitude_msl_m=float(g.alt_m[i]) - 48.0,
                                   altitude_ellipsoid_m=float(g.alt_m[i]),
                                   automatic_gain_control=0, jamming_state=0,
                                   spoofing_state=0)  # fmt: skip
            else:
                m = T["VehicleGpsPosition"](**common, lat=int(round(g.lat_deg[i] * 1e7)),
                                            lon=int(round(g.lon_deg[i] * 1e7)),
                                            alt=int(round((g.alt_m[i] - 48.0) * 1e3)),
                                            alt_ellipsoid=int(round(g.alt_m[i] * 1e3)),
                                            heading=0.0)  # fmt: skip
            msgs.append((t, cg, gps_type, m))
        for i, t in enumerate(rec.mag.t_ns.tolist()):
            m = T["VehicleMagnetometer"](
                timestamp=(t - boot) // 1000,
                timestamp_sample=(t - boot) // 1000,
                device_id=2,
                magnetometer_ga=(rec.mag.field_b_T[i] * 1e4 * FRD).astype(np.float32),
                calibration_count=0,
            )
            msgs.append((t, cm, "px4_msgs/msg/VehicleMagnetometer", m))
        for t, c, ty, m in sorted(msgs, key=lambda x: x[0]):
            w.write(c, t, ts.serialize_cdr(m, ty))


@pytest.mark.parametrize("gps_type", ["px4_msgs/msg/SensorGps", "px4_msgs/msg/VehicleGpsPosition"])
def test_px4_ros2_bag_reads_and_fuses(tmp_path, gps_type):
    """The IMU in FLU (to float32), the fixes on the record time (the messages' own
    timestamp is µs since boot), the magnetometer from gauss; the drive fused from the bag
    as well as from its own streams. It was "no IMU stream"."""
    rec = simulate("drive", seed=5, duration_s=60, n_outages=0)
    path = tmp_path / "px4_bag"
    _write(path, rec, gps_type)
    r = read_recording(path)
    np.testing.assert_array_equal(r.imu.t_ns, rec.imu.t_ns)
    np.testing.assert_allclose(r.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=1e-5)
    np.testing.assert_allclose(r.imu.gyro_b_rps, rec.imu.gyro_b_rps, atol=1e-6)
    np.testing.assert_allclose(r.mag.field_b_T, rec.mag.field_b_T, rtol=1e-5, atol=1e-12)
    np.testing.assert_array_equal(r.gnss.t_ns, rec.gnss.t_ns)
    np.testing.assert_allclose(r.gnss.lat_deg, rec.gnss.lat_deg, atol=1e-7)
    np.testing.assert_allclose(r.gnss.alt_m, rec.gnss.alt_m, atol=1e-3)
    np.testing.assert_allclose(r.gnss.pos_cov_m2[:, 0, 0], rec.gnss.pos_cov_m2[:, 0, 0], rtol=1e-5)
    assert (r.gnss.num_sats == 11).all()
    # its VehicleStatus says a ground rover (MAV_TYPE 10): fused as one, the IMU in its
    # airframe's axes
    assert r.metadata["navtool.vehicle"]["kind"] == "robot"
    from navtool.model import replace

    res = fuse(r)
    assert any('kind = "robot"' in x for x in res.warnings)
    assert truth_rms(res, rec) < 1.2 * truth_rms(fuse(replace(rec, wheel=None)), rec) + 0.1
