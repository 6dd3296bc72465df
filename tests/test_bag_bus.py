"""Raw bus data recorded in ROS bags: NMEA sentences (nmea_msgs/Sentence, as nmea_navsat_driver
and most receiver drivers publish them) and CAN frames (can_msgs/Frame, socketcan_bridge /
ros2_socketcan) decoded with a DBC. Written with rosbags' writers and navtool's own stream
writer, read back through the bag reader."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import TOYOTA_DBC
from test_formats import _nmea_text

from navtool.io import read_recording
from navtool.io.codecs import ros_msgs as rm
from navtool.model import replace
from navtool.sim import simulate

LATENCY_NS = 60_000_000  # the driver stamps a sentence when it has read it


def _sentences(g) -> list[tuple[int, str]]:
    """(receive stamp ns, sentence) per NMEA sentence of the fixes ``g``: RMC, GGA, GST of each
    epoch, a few ms apart, stamped ``LATENCY_NS`` after the fix's time."""
    lines = _nmea_text(g).decode().split("\r\n")[:-1]
    per = len(lines) // len(g)
    return [
        (int(g.t_ns[i // per]) + LATENCY_NS + 2_000_000 * (i % per), ln)
        for i, ln in enumerate(lines)
    ]


def _write_bag(path, rec, extra: list[tuple[str, str, list[tuple[int, object]]]]) -> None:
    """``rec``'s streams on the canonical topics plus ``extra`` (topic, type, [(t, msg)]),
    as a ROS 1 bag (``.bag``) or a ROS 2 MCAP (``.mcap``)."""
    from navtool.io.codecs.typestore import typestore
    from navtool.io.recording import write_streams

    if path.suffix == ".bag":
        from rosbags.rosbag1 import Writer

        from navtool.io.writers.bag1 import _Bag1Out

        with Writer(path) as w:
            out = _Bag1Out(w, typestore())
            write_streams(out, rec)
            for topic, ty, items in extra:
                for t, m in items:
                    out.write(topic, ty, t, m)
    else:
        from navtool.io.writers.mcap_write import McapOut

        with McapOut(path) as out:
            write_streams(out, rec)
            for topic, ty, items in extra:
                for t, m in items:
                    out.write(topic, ty, t, m)


def _sentence_msgs(sentences):
    from navtool.io.codecs.typestore import typestore

    f = rm.MsgFactory(typestore())
    S = f.T[rm.NMEA_SENTENCE]
    return [(t, S(header=f.header(t, "gps"), sentence=s)) for t, s in sentences]


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_nmea_sentence_topic_is_the_gnss_stream(tmp_path, cli, suffix):
    """A bag whose receiver is recorded only as raw NMEA (/nmea_sentence; no NavSatFix) was
    'no GNSS topic': its GGA/RMC/GST epochs are the fixes now, each stamped with the bag's
    stamp of its first sentence, and the drive fuses to the truth."""
    rec = simulate("drive", seed=4, duration_s=120, n_outages=0, gnss_vel_sigma_mps=0.1)
    g = rec.gnss
    path = tmp_path / f"drive{suffix}"
    sent = _sentences(g)
    _write_bag(path, replace(rec, gnss=None), [("/nmea_sentence", rm.NMEA_SENTENCE,
                                                _sentence_msgs(sent))])  # fmt: skip
    r = read_recording(path)
    n = r.gnss
    assert len(n) == len(g)
    # on the bag's clock: the first sentence of each epoch (RMC), LATENCY_NS after the fix
    np.testing.assert_array_equal(n.t_ns, np.asarray(g.t_ns) + LATENCY_NS)
    np.testing.assert_allclose(n.lat_deg, g.lat_deg, atol=2e-7)  # 5 decimals of arc minutes
    np.testing.assert_allclose(n.lon_deg, g.lon_deg, atol=3e-7)
    np.testing.assert_allclose(np.asarray(n.pos_cov_m2)[:, 0, 0], 4.0)  # GST's 2 m
    assert cli("fuse", path, "-o", tmp_path / "f.mcap").code == 0
    from navtool.nav import fuse

    res = fuse(r)
    sol = res.solutions["fused"]
    gt = rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    e = sol.pos_n_m[:, :2] - ref
    e -= np.median(e, axis=0)  # the ENU origins: the first fix vs the simulator's
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 1.0  # 2 m fixes, 60 ms late


def test_nmea_sentence_topic_with_garbled_and_foreign_sentences(tmp_path):
    """Garbled sentences (a checksum that does not match) are counted and left out; a topic of
    sentences without any position says what it holds."""
    rec = simulate("drive", seed=5, duration_s=30, n_outages=0, gnss_vel_sigma_mps=0.1)
    g = rec.gnss
    sent = _sentences(g)
    k = next(i for i, (_, s) in enumerate(sent) if s.startswith("$GPGGA") and i > 10)
    t, s = sent[k]
    sent[k] = (t, s.replace(",N,", ",S,", 1))  # checksum no longer matches
    path = tmp_path / "g.bag"
    _write_bag(path, replace(rec, gnss=None), [("/nmea", rm.NMEA_SENTENCE, _sentence_msgs(sent))])
    r = read_recording(path)
    assert np.isfinite(r.gnss.lat_deg).sum() == len(g) - 1  # that epoch keeps only RMC
    assert np.all(r.gnss.lat_deg[np.isfinite(r.gnss.lat_deg)] > 0)
    notes = " ".join(r.provenance["notes"])
    assert "1 unreadable lines" in notes, notes
    # only satellites in view (GSV-like text without a position)
    from navtool.errors import InputError

    only = [(t, "$GPTXT,01,01,02,u-blox ag - www.u-blox.com*50")] * 5
    p2 = tmp_path / "txt.bag"
    _write_bag(p2, replace(rec, gnss=None), [("/nmea", rm.NMEA_SENTENCE, _sentence_msgs(only))])
    with pytest.raises(InputError, match="topic /nmea: no NMEA GGA or RMC.*GPTXT"):
        read_recording(p2)


TOYOTA_MAP = """
[can]
dbc = ["toyota.dbc"]
[can.wheel]
speed = ["WHEEL_SPEEDS.WHEEL_SPEED_RL", "WHEEL_SPEEDS.WHEEL_SPEED_RR"]
steering = "STEER_ANGLE_SENSOR.STEER_ANGLE"
"""


def _can_msgs(rec, dbc_path, ratio=15.0):
    """can_msgs/Frame messages of ``rec``'s wheel speed (both rear wheels) and steering-wheel
    angle (the road wheels' × ``ratio``) at the wheel stream's stamps, plus an error frame."""
    import cantools

    from navtool.io.codecs.typestore import typestore

    db = cantools.database.load_file(str(dbc_path))
    f = rm.MsgFactory(typestore())
    F = f.T[rm.CAN_FRAME]
    w = rec.wheel
    out = []
    for i, t in enumerate(w.t_ns.tolist()):
        kmh = float(w.speed_mps[i]) * 3.6
        sp = db.encode_message(
            "WHEEL_SPEEDS",
            {f"WHEEL_SPEED_{k}": kmh for k in ("FR", "FL", "RR", "RL")},
            strict=False,  # (the simulated sensor's noise dips below 0 at a stop)
        )
        deg = float(np.clip(np.degrees(w.steering_rad[i]) * ratio, -499, 499))
        st = db.encode_message(
            "STEER_ANGLE_SENSOR", {"STEER_ANGLE": deg, "STEER_FRACTION": 0, "STEER_RATE": 0}
        )
        for cid, data in ((170, sp), (37, st)):
            d = np.frombuffer(bytes(data), np.uint8)
            out.append((t, F(header=f.header(t, "can0"), id=cid, is_rtr=False,
                             is_extended=False, is_error=False, dlc=8, data=d)))  # fmt: skip
    err = np.zeros(8, np.uint8)
    t = int(w.t_ns[len(w) // 2])
    out.append((t, F(header=f.header(t, "can0"), id=170, is_rtr=False, is_extended=False,
                     is_error=True, dlc=8, data=err)))  # fmt: skip
    return out


@pytest.mark.parametrize("suffix", [".bag", ".mcap"])
def test_can_frame_topic_decoded_with_a_dbc(tmp_path, suffix):
    """A bag whose wheel speed and steering are raw CAN frames (can_msgs/Frame, the Toyota
    chassis bus' WHEEL_SPEEDS and STEER_ANGLE_SENSOR): decoded with the DBC through [can]
    (km/h with its offset, big-endian, the steering wheel's degrees) to the speed the car
    drove, and fused as that drive's own wheel topic; without a mapping the bag says what
    its frames could give."""
    from navtool.io.mapping import Mapping
    from navtool.nav import FuseConfig, fuse

    rec = simulate("drive", seed=6, duration_s=60, n_outages=0)
    (tmp_path / "toyota.dbc").write_text(TOYOTA_DBC)
    (tmp_path / "map.toml").write_text(TOYOTA_MAP)
    path = tmp_path / f"car{suffix}"
    msgs = _can_msgs(rec, tmp_path / "toyota.dbc")
    _write_bag(path, replace(rec, wheel=None), [("/can0/received_messages", rm.CAN_FRAME, msgs)])
    r = read_recording(path, Mapping.load(tmp_path / "map.toml"))
    w = r.wheel
    assert len(w) == len(rec.wheel)  # the error frame left out
    np.testing.assert_array_equal(w.t_ns, rec.wheel.t_ns)
    v0 = np.asarray(rec.wheel.speed_mps)
    assert np.abs(w.speed_mps - v0).max() < 0.01 / 3.6 / 2 + 1e-9  # the DBC's 0.01 km/h
    # the steering wheel's 1.5° over the ratio 15 (as the fusion's [vehicle] steering_ratio)
    st = np.asarray(w.steering_rad) / 15.0
    assert np.abs(st - rec.wheel.steering_rad).max() < np.radians(1.5) / 15 / 2 + 1e-9
    gt = rec.references["/ground_truth/odom"]

    def err(sol):  # horizontal error to the truth, the ENU origins' offset taken out
        ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
        e = sol.pos_n_m[:, :2] - ref
        return e - np.median(e, axis=0)

    cfg = FuseConfig().with_vehicle(steering_ratio=15.0)
    e_can = err(fuse(r, cfg).solutions["fused"])
    e_own = err(fuse(rec).solutions["fused"])  # its own wheel topic (road-wheel angle)
    assert np.abs(e_can - e_own).max() < 0.1  # the same: the DBC's quantization only
    # no [can] table: the frames are named with what to give
    r2 = read_recording(path)
    assert r2.wheel is None
    notes = " ".join(r2.provenance["notes"])
    assert "/can0/received_messages hold raw CAN frames" in notes and "[can]" in notes
    # its DBC alone (--dbc, no mapping): the rear wheels and the steering by their names
    r3 = read_recording(path, dbc=(str(tmp_path / "toyota.dbc"),))
    np.testing.assert_array_equal(r3.wheel.speed_mps, w.speed_mps)
    np.testing.assert_array_equal(r3.wheel.steering_rad, w.steering_rad)
    assert "no [can] mapping: signals taken from toyota.dbc" in " ".join(r3.provenance["notes"])


def test_can_frame_topic_mapping_mistakes_are_one_line(tmp_path, cli):
    """A [can] topic not in the bag, and a DBC signal that does not exist: one line, exit 2."""
    rec = simulate("drive", seed=6, duration_s=20, n_outages=0)
    (tmp_path / "toyota.dbc").write_text(TOYOTA_DBC)
    path = tmp_path / "car.bag"
    msgs = _can_msgs(rec, tmp_path / "toyota.dbc")
    _write_bag(path, replace(rec, wheel=None), [("/can/rx", rm.CAN_FRAME, msgs)])
    (tmp_path / "a.toml").write_text(TOYOTA_MAP.replace("[can]\n", '[can]\ntopic = "/can1"\n'))
    r = cli("info", path, "--mapping", tmp_path / "a.toml")
    assert r.code == 2 and "[can] topic /can1: no such topic" in r.err and "/can/rx" in r.err
    assert len(r.err.strip().splitlines()) == 1
    (tmp_path / "b.toml").write_text(TOYOTA_MAP.replace("WHEEL_SPEED_RL", "WHEEL_SPD_RL"))
    r = cli("info", path, "--mapping", tmp_path / "b.toml")
    assert r.code == 2 and "WHEEL_SPD_RL" in r.err, r.err
    assert len(r.err.strip().splitlines()) == 1


def test_a_topic_without_header_stamps_is_on_the_record_time(tmp_path, cli):
    """An IMU driver that never stamps its messages (header stamp 0): its 6001 samples were
    'duplicates' of one instant, one sample left, and the fusion said it needs an IMU. Now on
    the bag's record time, said."""
    from navtool.io.codecs.typestore import typestore

    rec = simulate("drive", seed=3, duration_s=60, n_outages=0)
    f = rm.MsgFactory(typestore())
    msgs = list(rm.imu_msgs(f, rec.imu))
    for _, m in msgs:
        m.header.stamp.sec, m.header.stamp.nanosec = 0, 0
    for suffix in (".bag", ".mcap"):
        path = tmp_path / f"unstamped{suffix}"
        _write_bag(path, replace(rec, imu=None), [("/imu/data", rm.IMU, msgs)])
        r = read_recording(path)
        np.testing.assert_array_equal(r.imu.t_ns, rec.imu.t_ns)  # the record time
        assert any("every header stamp is 0.000000000 s" in n for n in r.provenance["notes"])
    assert cli("fuse", path, "-o", tmp_path / "f.mcap").code == 0


def test_topics_on_other_clocks(tmp_path, cli):
    """An IMU driver stamping with the time since boot beside UTC topics (the bag: put on its
    record time, said), zero stamps before a driver had a clock (left out, said), and two
    recordings on other clocks given together (one line, exit 2: was a traceback after
    trying to allocate 132 GiB)."""
    from navtool.errors import DataError
    from navtool.io.codecs.typestore import typestore
    from navtool.nav import fuse

    rec = simulate("drive", seed=3, duration_s=60, n_outages=0)
    f = rm.MsgFactory(typestore())
    t0 = int(rec.imu.t_ns[0])
    boot, early = list(rm.imu_msgs(f, rec.imu)), list(rm.imu_msgs(f, rec.imu))
    for t, m in boot:
        tt = t - t0 + 1234 * 10**9  # seconds since boot
        m.header.stamp.sec, m.header.stamp.nanosec = tt // 10**9, tt % 10**9
    for _, m in early[:150]:
        m.header.stamp.sec, m.header.stamp.nanosec = 0, 0
    for name, msgs, says in (
        ("boot", boot, "header stamps are 1767224366 s from the other topics'"),
        ("early", early, "150 messages stamped an hour or more from the others"),
    ):
        path = tmp_path / f"{name}.mcap"
        _write_bag(path, replace(rec, imu=None), [("/imu/data", rm.IMU, msgs)])
        r = read_recording(path)
        assert any(says in n for n in r.provenance["notes"]), r.provenance["notes"]
        k = 150 if name == "early" else 0
        np.testing.assert_array_equal(r.imu.t_ns, rec.imu.t_ns[k:])
    res = cli("fuse", path, "-o", tmp_path / "f.mcap")
    assert res.code == 0, res.err
    shifted = replace(rec, imu=replace(rec.imu, t_ns=rec.imu.t_ns - t0 + 1234 * 10**9))
    with pytest.raises(DataError, match="apart, on different clocks"):
        fuse(shifted)
    imu_only = tmp_path / "imu.mcap"
    from navtool.io import write_recording

    write_recording(replace(shifted, gnss=None, wheel=None, mag=None, references={}), imu_only)
    gnss_only = tmp_path / "gnss.mcap"
    write_recording(replace(rec, imu=None, wheel=None, mag=None, references={}), gnss_only)
    res = cli("fuse", imu_only, gnss_only, "-o", tmp_path / "g.mcap")
    assert res.code == 2 and "on different clocks" in res.err, res.err
    assert len(res.err.strip().splitlines()) == 1


@pytest.mark.parametrize("pkg", ["autoware_vehicle_msgs", "autoware_auto_vehicle_msgs"])
def test_autoware_vehicle_status_is_the_wheel_stream(tmp_path, pkg):
    """An Autoware bag: the vehicle interface's VelocityReport (speed, heading rate) and
    SteeringReport (the road wheels' angle, its own stamps without a header) are the wheel
    stream, joined; the localization's /localization/kinematic_state (Odometry) is not taken
    for the wheels."""
    from navtool.io.codecs.typestore import typestore
    from navtool.nav import fuse

    rec = simulate("drive", seed=4, duration_s=60, n_outages=0)
    f = rm.MsgFactory(typestore())
    V, S = f.T[f"{pkg}/msg/VelocityReport"], f.T[f"{pkg}/msg/SteeringReport"]
    w = rec.wheel
    yaw_rate = np.interp(w.t_ns, rec.imu.t_ns, rec.imu.gyro_b_rps[:, 2])  # the ECU's yaw rate
    vel = [
        (t, V(header=f.header(t, "base_link"), longitudinal_velocity=float(w.speed_mps[i]),
              lateral_velocity=0.0, heading_rate=float(yaw_rate[i])))
        for i, t in enumerate(w.t_ns.tolist())
    ]  # fmt: skip
    ts = w.t_ns[:-1] + 13_000_000  # the steering ECU's own clock phase
    st = np.interp(ts, w.t_ns, w.steering_rad)
    steer = [(int(t), S(stamp=f.stamp(int(t)), steering_tire_angle=float(a)))
             for t, a in zip(ts, st)]  # fmt: skip
    gt = rec.references["/ground_truth/odom"]
    loc = [(t, m) for _, ty, t, m in rm.trajectory_msgs(f, gt, "/x", None) if ty == rm.ODOM]
    path = tmp_path / "autoware.mcap"
    extra = [
        ("/vehicle/status/velocity_status", f"{pkg}/msg/VelocityReport", vel),
        ("/vehicle/status/steering_status", f"{pkg}/msg/SteeringReport", steer),
        ("/localization/kinematic_state", rm.ODOM, loc),
    ]
    _write_bag(path, replace(rec, wheel=None, references={}), extra)
    r = read_recording(path)
    assert r.wheel.topic == "/vehicle/status/velocity_status"
    np.testing.assert_allclose(r.wheel.speed_mps, w.speed_mps, atol=1e-6)  # float32
    np.testing.assert_allclose(r.wheel.yaw_rate_rps, yaw_rate, atol=1e-6)
    inner = slice(2, -2)
    assert np.abs(r.wheel.steering_rad[inner] - w.steering_rad[inner]).max() < 2e-3
    res, own = fuse(r), fuse(rec)  # (the drive with its own wheel topic)
    assert res.counts["wheel"]["used"] >= 0.95 * own.counts["wheel"]["used"]
    assert res.counts["yaw_rate"]["used"] > 0 and res.counts["wheel"]["rejected"] <= 2


@pytest.mark.parametrize("world", [False, True])
def test_odometry_twist_in_the_world_frame_is_taken_by_its_magnitude(tmp_path, world):
    """An Odometry whose twist is the ENU velocity (a publisher that ignores REP-105's
    child_frame_id): its x is v·cos(heading), negative half the time on a loop — the speed
    went through zero and backwards. Now its magnitude, said; a body twist is as it was."""
    from scipy.spatial.transform import Rotation

    from navtool.io.codecs.typestore import typestore

    rec = simulate("drive", seed=6, duration_s=60, n_outages=0)
    gt = rec.references["/ground_truth/odom"]
    f = rm.MsgFactory(typestore())
    r_bn = Rotation.from_quat(gt.quat_nb_xyzw).inv().as_matrix()
    msgs = []
    for i in range(len(gt)):
        v = gt.vel_n_mps[i] if world else r_bn[i] @ gt.vel_n_mps[i]
        msgs.append((int(gt.t_ns[i]), rm.odometry_msg(f, gt, i, v, r_bn[i], "base_link",
                                                      "odom")))  # fmt: skip
    path = tmp_path / "odom.mcap"
    _write_bag(path, replace(rec, wheel=None, references={}), [("/odom", rm.ODOM, msgs)])
    r = read_recording(path)
    speed = np.linalg.norm(gt.vel_n_mps, axis=1)
    np.testing.assert_allclose(r.wheel.speed_mps, speed, atol=0.05)
    said = any("world frame" in n for n in r.provenance["notes"])
    assert said == world


def test_imu_and_its_filters_republish_take_the_raw_one(tmp_path):
    """/imu/data_raw and /imu/data (imu_filter_madgwick's output: the same samples with an
    orientation): the raw one, said — it was "several imu topics; choose one"."""
    from navtool.io.codecs.typestore import typestore

    rec = simulate("drive", seed=6, duration_s=20, n_outages=0)
    f = rm.MsgFactory(typestore())
    imu = rec.imu
    msgs = []
    for i, t in enumerate(imu.t_ns.tolist()):
        m = f.T[rm.IMU](header=f.header(t, "imu_link"), orientation=f.quat((0, 0, 0, 1)),
                        orientation_covariance=np.zeros(9),
                        angular_velocity=f.vec3(imu.gyro_b_rps[i]),
                        angular_velocity_covariance=np.zeros(9),
                        linear_acceleration=f.vec3(imu.accel_b_mps2[i]),
                        linear_acceleration_covariance=np.zeros(9))  # fmt: skip
        msgs.append((t, m))
    path = tmp_path / "two_imus.mcap"
    _write_bag(path, replace(rec, imu=None, references={}),
               [("/imu/data_raw", rm.IMU, msgs), ("/imu/data", rm.IMU, msgs)])  # fmt: skip
    r = read_recording(path)
    assert r.imu.topic == "/imu/data_raw" and len(r.imu) == len(imu)
    assert any("not /imu/data" in n for n in r.provenance["notes"])
