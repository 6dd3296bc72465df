"""Mapping vendor messages onto canonical streams, on ROS 2 bags written here with rosbags'
own writer and custom message definitions: flat scalar fields, scale/sign, FRD axes, custom
GNSS with a scalar σ and a fix type, accelerometer and gyro in separate bags joined, and
the errors (unknown key, missing definition)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from navtool.errors import ConfigError
from navtool.io import Mapping, read_recording, write_recording
from navtool.sim import simulate

T0 = 1_700_000_000_000_000_000
FLAT_IMU = "std_msgs/Header header\n" + "".join(f"float64 {a}_{x}\n" for a in "aw" for x in "xyz")
MY_FIX = (
    "std_msgs/Header header\nfloat64 latitude\nfloat64 longitude\nfloat64 height\n"
    "float32 h_acc\nfloat32 v_acc\nuint8 fix_type\nuint8 num_sv\n"
)


def _store(tmp_path: Path, defs: dict[str, str]):
    from rosbags.typesys import get_types_from_msg

    from navtool.io.codecs.typestore import typestore

    root = tmp_path / "msgs"
    for name, text in defs.items():
        pkg, _, typ = name.split("/")
        d = root / pkg / "msg"
        d.mkdir(parents=True, exist_ok=True)
        (d / f"{typ}.msg").write_text(text)
    ts = typestore((str(root),))
    for name, text in defs.items():
        ts.register(get_types_from_msg(text, name))
    return ts, str(root)


def _header(T, t: int, frame: str = "imu"):
    st = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    return T["std_msgs/msg/Header"](stamp=st, frame_id=frame)


def _flat_bag(tmp_path: Path, n: int = 200, version: int = 8):
    ts, root = _store(tmp_path, {"acme_msgs/msg/FlatImu": FLAT_IMU, "acme_msgs/msg/MyFix": MY_FIX})
    from rosbags.rosbag2 import Writer

    T = ts.types
    bag = tmp_path / "flat"
    rng = np.random.default_rng(1)
    acc = rng.normal(0, 0.1, (n, 3)) + [0, 0, -9.8]  # an FRD device at rest: gravity on −z
    gyr = rng.normal(0, 0.01, (n, 3))
    with Writer(bag, version=version) as w:
        ci = w.add_connection("/acme/imu", "acme_msgs/msg/FlatImu", typestore=ts)
        cg = w.add_connection("/acme/fix", "acme_msgs/msg/MyFix", typestore=ts)
        for i in range(n):
            t = T0 + i * 10_000_000
            m = T["acme_msgs/msg/FlatImu"](_header(T, t), *acc[i], *gyr[i])
            w.write(ci, t, ts.serialize_cdr(m, "acme_msgs/msg/FlatImu"))
            if i % 20 == 0:
                f = T["acme_msgs/msg/MyFix"](
                    _header(T, t, "gps"),
                    45.0 + i * 1e-7,
                    7.0,
                    250.0,
                    1.5,
                    3.0,
                    3 if i < n // 2 else 1,
                    12,
                )
                w.write(cg, t, ts.serialize_cdr(f, "acme_msgs/msg/MyFix"))
    return bag, root, acc, gyr


def test_flat_fields_scale_axes_and_custom_gnss(tmp_path):
    bag, root, acc, gyr = _flat_bag(tmp_path)
    m = tmp_path / "acme.toml"
    m.write_text(
        '[topics]\nimu = "/acme/imu"\ngnss = "/acme/fix"\n'
        '[fields.imu]\naccel = ["a_x", "a_y", "a_z"]\n'
        'gyro = { paths = ["w_x", "w_y", "w_z"], scale = [2, 2, 2] }\naxes = "frd"\n'
        '[fields.gnss]\nlat = "latitude"\nlon = "longitude"\nalt = "height"\n'
        'sigma_m = "h_acc"\nsigma_up_m = "v_acc"\nfix_type = "fix_type"\nsats = "num_sv"\n'
    )
    rec = read_recording(bag, Mapping.load(m), msg_dirs=(root,))
    frd = np.array([1, -1, -1])
    np.testing.assert_allclose(rec.imu.accel_b_mps2, acc * frd)  # gravity now on +z (FLU)
    np.testing.assert_allclose(rec.imu.gyro_b_rps, 2 * gyr * frd)
    g = rec.gnss
    assert len(g) == 10
    np.testing.assert_allclose(np.asarray(g.pos_cov_m2)[0], np.diag([2.25, 2.25, 9.0]))
    # fix_type 1 (no 3-D fix) in the second half: no fix there
    np.testing.assert_array_equal(g.has_fix, [True] * 5 + [False] * 5)
    assert list(np.asarray(g.num_sats)[:2]) == [12, 12]


def test_mapping_errors_name_the_key(tmp_path):
    bag, root, _, _ = _flat_bag(tmp_path, 40)
    m = tmp_path / "bad.toml"
    m.write_text(
        '[topics]\nimu = "/acme/imu"\n[fields.imu]\naccel = ["a_x", "a_y", "a_z"]\ngyr = "w"\n'
    )
    with pytest.raises(ConfigError, match=r"\[fields.imu\] gyr: unknown key; valid: .*gyro"):
        Mapping.load(m)
    m.write_text('[units]\naccl = "g"\n')
    with pytest.raises(ConfigError, match=r"\[units\] accl: unknown key; valid: accel"):
        Mapping.load(m)
    m.write_text('[units]\naccel = "gee"\n')
    with pytest.raises(ConfigError, match="unknown accel unit 'gee'"):
        Mapping.load(m)
    m.write_text('[axes]\nimu = "ned"\n')
    with pytest.raises(ConfigError, match='"flu" or "frd"'):
        Mapping.load(m)
    # a field path that is not in the message: names the path and the type
    m.write_text(
        '[topics]\nimu = "/acme/imu"\n[fields.imu]\naccel = ["a_x", "a_y", "a_q"]\n'
        'gyro = ["w_x", "w_y", "w_z"]\n'
    )
    with pytest.raises(
        ConfigError, match="'a_q' not found in acme_msgs/msg/FlatImu; its fields: header, a_x"
    ):
        read_recording(bag, Mapping.load(m), msg_dirs=(root,))


def test_missing_message_definition_names_the_type_and_msg_dir(cli, tmp_path):
    import sqlite3

    bag, _, _, _ = _flat_bag(tmp_path, 40)
    db3 = next(bag.glob("*.db3"))
    # as rosbag2 before Iron wrote it: no message definitions stored in the bag
    with sqlite3.connect(db3) as con:
        tables = [r[0] for r in con.execute("select name from sqlite_master where type='table'")]
        if "message_definitions" in tables:
            con.execute("delete from message_definitions")
    (bag / "metadata.yaml").unlink()
    r = cli("info", db3)  # no mapping: the topics and their types, and what to do
    assert r.code == 2 and "Traceback" not in r.err and len(r.err.strip().splitlines()) == 1
    assert "/acme/imu [acme_msgs/msg/FlatImu]" in r.err and "--msg-dir" in r.err
    m = tmp_path / "acme.toml"
    m.write_text(
        '[topics]\nimu = "/acme/imu"\n[fields.imu]\naccel = ["a_x", "a_y", "a_z"]\n'
        'gyro = ["w_x", "w_y", "w_z"]\n'
    )
    r = cli("info", db3, "--mapping", m)  # mapped, but the definition is not given
    assert r.code == 2 and "Traceback" not in r.err and len(r.err.strip().splitlines()) == 1
    assert "definition missing for acme_msgs/msg/FlatImu" in r.err and "--msg-dir" in r.err
    assert "truncated" not in r.err


def test_accel_and_gyro_in_separate_bags_are_joined(tmp_path):
    # one bag per sensor (geometry_msgs/Vector3Stamped), gyro at 200 Hz, accel at 100 Hz
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    rec = simulate("static", seed=1, duration_s=5)
    for name, topic, rate in (("acc", "/acc", 100), ("gyro", "/gyro", 200)):
        with Writer(tmp_path / name, version=8) as w:
            c = w.add_connection(topic, "geometry_msgs/msg/Vector3Stamped", typestore=ts)
            for i in range(rate * 4):
                t = T0 + i * (10**9 // rate)
                v = (0.0, 0.0, 9.8) if name == "acc" else (0.001 * i / rate, 0.0, 0.0)
                m = T["geometry_msgs/msg/Vector3Stamped"](
                    _header(T, t), T["geometry_msgs/msg/Vector3"](*v)
                )
                w.write(c, t, ts.serialize_cdr(m, "geometry_msgs/msg/Vector3Stamped"))
    m = tmp_path / "two.toml"
    m.write_text(
        '[topics]\nimu = ["/acc", "/gyro"]\n'
        '[fields.imu."/acc"]\naccel = "vector"\n[fields.imu."/gyro"]\ngyro = "vector"\n'
    )
    r = read_recording([tmp_path / "acc", tmp_path / "gyro"], Mapping.load(m))
    imu = r.imu
    # on the gyro's (faster) stamps where both sensors have samples, gyro exact, accel held
    assert 790 <= len(imu) <= 800
    t = (imu.t_ns - T0) * 1e-9
    np.testing.assert_allclose(imu.gyro_b_rps[:, 0], 0.001 * t, atol=1e-9)
    np.testing.assert_allclose(imu.accel_b_mps2, np.tile([0, 0, 9.8], (len(imu), 1)))
    assert rec is not None
    # the same recording written canonically and read back needs no mapping
    back = read_recording(write_recording(r, tmp_path / "joined.mcap"))
    assert len(back.imu) == len(imu)


def test_axes_section_on_a_standard_ros_bag(tmp_path):
    # a sensor_msgs/Imu from an FRD driver (gravity on −z at rest): [axes] imu = "frd"
    from navtool.io.writers.bag1 import write_ros1_bag
    from navtool.model import replace

    rec = simulate("static", seed=3, duration_s=5)
    frd = np.array([1.0, -1.0, -1.0])
    imu = replace(
        rec.imu,
        accel_b_mps2=np.asarray(rec.imu.accel_b_mps2) * frd,
        gyro_b_rps=np.asarray(rec.imu.gyro_b_rps) * frd,
    )
    bag = tmp_path / "frd.bag"
    write_ros1_bag(replace(rec, imu=imu, mag=None), bag)
    m = tmp_path / "axes.toml"
    m.write_text('[axes]\nimu = "frd"\n')
    back = read_recording(bag, Mapping.load(m))
    np.testing.assert_allclose(back.imu.accel_b_mps2, rec.imu.accel_b_mps2, atol=1e-6)
    np.testing.assert_allclose(back.imu.gyro_b_rps, rec.imu.gyro_b_rps, atol=1e-9)
    assert np.median(np.asarray(back.imu.accel_b_mps2)[:, 2]) > 9.0


def test_topics_with_or_without_the_leading_slash(tmp_path):
    """``[topics]`` and per-topic ``[fields.STREAM."topic"]`` tables name a topic with or
    without its "/" (a ROS 1 topic written "acc_data" failed with a misleading error)."""
    from conftest import XSENS

    from navtool.io import read_recording

    for name in ("magnetic_vector", "/magnetic_vector"):
        m = tmp_path / "m.toml"
        m.write_text(
            f'[topics]\nwheel = "none"\nmag = "{name}"\nimu = "{name[:-15]}imu_data"\n'
            f'[fields.mag."{name}"]\nfield = "vector"\n[units]\nmag = "gauss"\n'
        )
        rec = read_recording(XSENS, Mapping.load(m))
        assert len(rec.mag) == 356 and rec.mag.topic == "/magnetic_vector"
        assert len(rec.imu) == 356
