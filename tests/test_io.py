"""Ingest of real logs and round trips through the canonical MCAP, read back with the mcap
library's own reader and with rosbags; and the bad inputs a user meets."""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import HUSKY, JACKAL, NEU, XIO

from navtool.errors import DataError, TopicError
from navtool.io import Mapping, read_recording, write_recording
from navtool.io.writers.bag1 import write_ros1_bag
from navtool.model import Recording, WheelOdometry
from navtool.sim import simulate


def mcap_counts(path: Path) -> Counter:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        r = make_reader(f)
        return Counter(ch.topic for _, ch, _ in r.iter_messages())


def rosbags_counts(path: Path) -> Counter:
    from rosbags.highlevel import AnyReader

    with AnyReader([path]) as r:
        return Counter({c.topic: c.msgcount for c in r.connections})


def test_jackal_bag_ingest_round_trip(tmp_path, cli):
    rec = read_recording(JACKAL)
    assert len(rec.imu) == 3061 and len(rec.wheel) == 3060
    assert rec.imu.frame_id == "base_link"
    assert rec.imu.t_ns[0] == 47_580_000_000  # relative (non-epoch) stamps kept as they are
    out = tmp_path / "jackal.mcap"
    r = cli("ingest", JACKAL, "-o", out)
    assert r.code == 0, r.err
    c = mcap_counts(out)
    assert c["/imu"] == 3061 and c["/wheel/twist"] == 3060
    assert rosbags_counts(out)["/imu"] == 3061
    back = read_recording(out)
    np.testing.assert_array_equal(back.imu.t_ns, rec.imu.t_ns)
    np.testing.assert_allclose(back.imu.accel_b_mps2, rec.imu.accel_b_mps2, rtol=0, atol=0)
    np.testing.assert_allclose(back.wheel.speed_mps, rec.wheel.speed_mps, atol=0)
    np.testing.assert_allclose(back.wheel.yaw_rate_rps, rec.wheel.yaw_rate_rps, atol=0)
    # first IMU sample as stored in the bag
    np.testing.assert_allclose(
        back.imu.accel_b_mps2[0], [-0.5942556862503618, 0.15657528786590588, 9.703827518410009]
    )


def test_mcap_metadata_record(tmp_path, cli):
    from mcap.reader import make_reader

    out = tmp_path / "j.mcap"
    assert cli("ingest", JACKAL, "-o", out).code == 0
    with open(out, "rb") as f:
        meta = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert "navtool.ingest" in meta
    assert "test2.bag" in meta["navtool.ingest"]["sources"]
    assert meta["navtool.ingest"]["navtool_version"]


def test_xio_csv(tmp_path):
    rec = read_recording(XIO, Mapping.load("xio"))
    assert len(rec.imu) == 13514
    # g → m/s²: the device sits level at the start
    assert np.linalg.norm(rec.imu.accel_b_mps2[0]) == pytest.approx(9.78, abs=0.05)
    # deg/s → rad/s
    assert rec.imu.gyro_b_rps[1, 1] == pytest.approx(np.radians(-0.3308571))
    # µT → T, held values collapsed to real updates (first reading 15.3017 µT)
    assert rec.mag.field_b_T[0, 0] == pytest.approx(15.3017e-6)
    assert 1500 < len(rec.mag) < 4000
    assert np.all(np.any(np.diff(rec.mag.field_b_T, axis=0) != 0, axis=1))
    out = write_recording(rec, tmp_path / "xio.mcap")
    c = mcap_counts(out)
    assert c["/imu"] == 13514 and c["/mag"] == len(rec.mag)
    back = read_recording(out)
    np.testing.assert_allclose(back.mag.field_b_T, rec.mag.field_b_T, atol=0)


def test_neu_csv_frd_axes_and_gnss(tmp_path):
    rec = read_recording(NEU, Mapping.load("neu_vn100"))
    assert len(rec.gnss) == 98 and len(rec.imu) == len(rec.mag) == 3987
    # FRD → FLU: gravity now reads on +z
    assert np.median(rec.imu.accel_b_mps2[:200, 2]) == pytest.approx(10.18, abs=0.05)
    assert rec.origin.lat_deg == pytest.approx(42.33774333)
    # the orientation quaternion turned into ENU/FLU stays a unit quaternion
    q = rec.imu.quat_nb_xyzw
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-6)
    back = read_recording(write_recording(rec, tmp_path / "neu.mcap"))
    assert len(back.gnss) == 98
    np.testing.assert_allclose(back.gnss.lat_deg, rec.gnss.lat_deg, atol=0)


def test_sim_round_trip_mcap_and_ros1_bag(tmp_path):
    rec = simulate("drive", seed=5, duration_s=120, n_outages=1, outage_s=(20, 30))
    for out in (write_recording(rec, tmp_path / "d.mcap"), write_ros1_bag(rec, tmp_path / "d.bag")):
        back = read_recording(out)
        assert len(back.imu) == len(rec.imu)
        np.testing.assert_allclose(back.imu.gyro_b_rps, rec.imu.gyro_b_rps, atol=0)
        np.testing.assert_allclose(back.wheel.steering_rad, rec.wheel.steering_rad, atol=1e-6)
        np.testing.assert_array_equal(back.gnss.num_sats, rec.gnss.num_sats)
        np.testing.assert_array_equal(back.gnss.status, rec.gnss.status)
        gt = back.references["/ground_truth/odom"]
        np.testing.assert_allclose(
            gt.pos_n_m, rec.references["/ground_truth/odom"].pos_n_m, atol=1e-9
        )
    assert rosbags_counts(tmp_path / "d.bag")["/imu"] == len(rec.imu)
    assert back.origin is None or back.origin.lat_deg == pytest.approx(45.07)


def test_several_inputs_merge(tmp_path):
    rec = simulate("drive", seed=1, duration_s=60, n_outages=0)
    a = write_recording(Recording(imu=rec.imu, origin=rec.origin), tmp_path / "imu.mcap")
    b = write_recording(Recording(gnss=rec.gnss, wheel=rec.wheel), tmp_path / "rest.mcap")
    both = read_recording([a, b])
    assert len(both.imu) == len(rec.imu) and len(both.gnss) == len(rec.gnss)


# ------------------------------------------------------------------ bad input


def test_missing_file(cli, tmp_path):
    r = cli("ingest", tmp_path / "nope.bag", "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "no such file" in r.err and "Traceback" not in r.err


def test_truncated_mcap(cli, tmp_path):
    """An MCAP file cut off (a recorder killed before its summary and footer): the records
    before the cut read, said in one line; cut before its first message, one clear line,
    exit 2."""
    rec = simulate("static", seed=1, duration_s=120)  # (several chunks: one is cut)
    full_path = write_recording(rec, tmp_path / "full.mcap")
    full = full_path.read_bytes()
    bad = tmp_path / "trunc.mcap"
    bad.write_bytes(full[: len(full) // 2])
    r = cli("info", bad)
    assert r.code == 0, r.err
    assert "trunc.mcap: an MCAP file without its index" in r.err
    got, ref = read_recording([bad]), read_recording([full_path])
    n = len(got.imu.t_ns)
    assert 0 < n < len(ref.imu.t_ns)
    np.testing.assert_array_equal(got.imu.t_ns, ref.imu.t_ns[:n])
    np.testing.assert_array_equal(got.imu.gyro_b_rps, ref.imu.gyro_b_rps[:n])
    bad.write_bytes(full[:300])
    r = cli("info", bad)
    assert r.code == 2 and "trunc.mcap" in r.err and "Traceback" not in r.err
    assert len(r.err.strip().splitlines()) == 1


def test_real_bag_cut_off(cli, tmp_path):
    """The real Husky bag (rosbag record, chunks interleaved in time) cut at 83 %, as a
    recorder killed by a flat battery leaves it: fused from its first 331 s, the cut said.
    Its skid-steer turns' vibration reads as 8 m/s of "centripetal" speed against the 0.9 m/s
    its fixes and wheels agree on: that alone is not a fault of the fixes (it was: exit 2)."""
    data = HUSKY.read_bytes()
    bad = tmp_path / "husky.bag"
    bad.write_bytes(data[: len(data) * 83 // 100])
    r = cli("fuse", bad, "-o", tmp_path / "f.mcap")
    assert r.code == 0, r.err
    assert "husky.bag: a ROS 1 bag without its index" in r.err
    assert "over 331.0 s; the last chunk, cut off, dropped" in r.err
    rec = read_recording([bad])
    assert (rec.imu.t_ns[-1] - rec.imu.t_ns[0]) * 1e-9 == pytest.approx(331.0, abs=0.1)
    assert len(rec.imu.t_ns) == 9935 and len(rec.gnss.t_ns) == 828


@pytest.mark.parametrize("path", [XIO, NEU])
@pytest.mark.parametrize("frac", [37, 83])
def test_real_csv_cut_off(cli, tmp_path, path, frac):
    """A real CSV cut in the middle of a line (a logger killed): its last row, incomplete or
    cut inside a number ("…e-0" of "…e-05", a trailing delimiter), is left out and said; the
    rows before it read as in the whole file (it was: exit 2, "NaN values, fix the source")."""
    data = path.read_bytes()
    bad = tmp_path / path.name
    bad.write_bytes(data[: len(data) * frac // 100])
    r = cli("info", bad)
    assert r.code == 0, r.err
    assert f"{path.name}: its last row is cut off" in r.err
    got, ref = read_recording([bad]), read_recording([path])
    n = len(got.imu.t_ns)
    assert abs(n / len(ref.imu.t_ns) - frac / 100) < 0.05
    np.testing.assert_array_equal(got.imu.t_ns, ref.imu.t_ns[:n])
    np.testing.assert_array_equal(got.imu.gyro_b_rps, ref.imu.gyro_b_rps[:n])


@pytest.mark.parametrize("name", ["husky.bag", "drive.mcap"])
def test_damaged_chunk_is_read_around(cli, tmp_path, name):
    """200 bytes scrambled in the middle of the real Husky bag (an lz4 chunk) or the sample
    MCAP (a zstd chunk whose CRC then fails), as a bad disk or copy leaves them: the damaged
    chunk is skipped, said, every other sample read as in the whole file; the gap it leaves
    in the IMU is one clear line naming the windows to fuse apart (was: exit 2, "may be
    truncated or corrupt", nothing read)."""
    src = HUSKY if name.endswith(".bag") else Path(__file__).parent.parent / "sample_logs" / name
    data = bytearray(src.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 200] = bytes(b ^ 0x5A for b in data[mid : mid + 200])
    bad = tmp_path / name
    bad.write_bytes(bytes(data))
    r = cli("info", bad)
    assert r.code == 0, r.err
    assert f"{name}: " in r.err and "with 1 damaged chunk(s)" in r.err
    got, ref = read_recording([bad]), read_recording([src])
    t, t_ref = got.imu.t_ns, ref.imu.t_ns
    assert 0.8 * len(t_ref) < len(t) < len(t_ref)
    keep = np.isin(t_ref, t)
    assert keep.sum() == len(t)  # a subset: every sample read is the whole file's, unchanged
    np.testing.assert_array_equal(got.imu.accel_b_mps2, ref.imu.accel_b_mps2[keep])
    r = cli("fuse", bad, "-o", tmp_path / "f.mcap")
    assert r.code == 2 and "IMU gap of" in r.err and "--time-window" in r.err, r.err
    assert "Traceback" not in r.err


def test_recovery_copies_are_removed_when_the_process_ends(tmp_path):
    """The temporary closed copy of a cut-off bag lives as long as the process that read it
    (the output copies the input from it), and no longer: a whole ``navtool`` run leaves
    no navtool-recovered-* directory behind."""
    import os
    import subprocess

    data = JACKAL.read_bytes()
    bad = tmp_path / "cut.bag"
    bad.write_bytes(data[: len(data) * 2 // 3])
    tmp = tmp_path / "tmp"  # the run's own temporary directory: nothing else writes there
    tmp.mkdir()
    r = subprocess.run(
        [sys.executable, "-m", "navtool", "info", str(bad)],
        capture_output=True,
        text=True,
        env={**os.environ, "TMPDIR": str(tmp)},
    )
    assert r.returncode == 0, r.stderr
    assert "cut.bag: a ROS 1 bag without its index" in r.stderr
    assert not list(tmp.glob("navtool-recovered-*"))


def test_bag_without_imu(cli, tmp_path):
    t = np.arange(10, dtype=np.int64) * 100_000_000
    bag = write_ros1_bag(Recording(wheel=WheelOdometry(t, np.ones(10))), tmp_path / "odom.bag")
    r = cli("ingest", bag, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "no imu stream" in r.err and "--topic imu=" in r.err
    assert not (tmp_path / "o.mcap").exists()


def test_unknown_topic(cli, tmp_path):
    r = cli("ingest", JACKAL, "-o", tmp_path / "o.mcap", "--topic", "imu=/does/not/exist")
    assert r.code == 2 and "/does/not/exist" in r.err and "/imu/data" in r.err
    r = cli("ingest", JACKAL, "-o", tmp_path / "o.mcap", "--topic", "imux=/imu/data")
    assert r.code == 2 and "unknown stream name" in r.err


def _csv(tmp_path, rows, header="t,ax,ay,az,gx,gy,gz"):
    p = tmp_path / "log.csv"
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    m = tmp_path / "map.toml"
    m.write_text(
        '[csv]\ntime = { column = "t", unit = "s" }\n[csv.imu]\n'
        'accel = { columns = ["ax", "ay", "az"] }\n'
        'gyro = { columns = ["gx", "gy", "gz"] }\n'
    )
    return p, m


def test_csv_missing_column(cli, tmp_path):
    p, m = _csv(tmp_path, ["0,0,0,9.8,0,0,0"], header="t,ax,ay,az,gx,gy")
    r = cli("ingest", p, "-m", m, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "column 'gz'" in r.err


def test_csv_with_a_header_and_no_rows_is_one_clear_line(cli, tmp_path):
    # (was a traceback: an empty array reshaped)
    p, m = _csv(tmp_path, [], header="t,ax,ay,az,gx,gy,gz")
    for args in (("-m", m), ()):
        r = cli("ingest", p, *args, "-o", tmp_path / "o.mcap")
        assert r.code == 2 and "no rows of data" in r.err and "Traceback" not in r.err


def test_a_directory_without_logs_is_one_clear_line(cli, tmp_path):
    (tmp_path / "notes.txt").write_text("not a log")
    r = cli("info", tmp_path)
    assert r.code == 2 and "no log files" in r.err and "Traceback" not in r.err


def test_csv_with_a_quote_left_open_is_one_clear_line(cli, tmp_path):
    """A damaged CSV whose stray quote opens a field that swallows the rest of the file
    (longer than the csv module's 128 kB field limit): exit 2 naming the file."""
    rows = [f"{i * 0.01:.2f},0,0,9.8,0,0,0" for i in range(8000)]
    rows[3] = '"' + rows[3]
    p, m = _csv(tmp_path, rows)
    r = cli("ingest", p, "-m", m, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "log.csv: not a readable CSV file" in r.err
    assert "Traceback" not in r.err


def test_nan_values(cli, tmp_path):
    rows = [f"{i * 0.01},0,0,9.8,0,0,0" for i in range(20)]
    rows[7] = "0.07,nan,0,9.8,0,0,0"
    p, m = _csv(tmp_path, rows)
    r = cli("ingest", p, "-m", m, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "NaN" in r.err and "--drop-invalid" in r.err
    r = cli("ingest", p, "-m", m, "-o", tmp_path / "o.mcap", "--drop-invalid")
    assert r.code == 0 and "dropped invalid 1" in r.out
    assert len(read_recording(tmp_path / "o.mcap").imu) == 19


def test_values_beyond_any_physical_range_are_bad_input(cli, tmp_path):
    """A float whose exponent was hit by a damaged byte (3e92 m/s²) is no measurement: like
    NaN, one line naming the topic and --drop-invalid (it would blow up the filter)."""
    rows = [f"{i * 0.01},0,0,9.8,0,0,0" for i in range(20)]
    rows[7] = "0.07,3e92,0,9.8,0,0,0"
    p, m = _csv(tmp_path, rows)
    r = cli("ingest", p, "-m", m, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "physical range" in r.err and "3e+92 m/s²" in r.err
    assert "sample 7" in r.err and "--drop-invalid" in r.err
    r = cli("ingest", p, "-m", m, "-o", tmp_path / "o.mcap", "--drop-invalid")
    assert r.code == 0 and "dropped invalid 1" in r.out
    assert len(read_recording(tmp_path / "o.mcap").imu) == 19


def test_isolated_imu_glitches_are_left_out_with_a_note(tmp_path):
    """One accelerometer sample of 4000 m/s² and two gyro samples of 50 rad/s among smooth
    data (a corrupted frame): left out, said in a note; a sustained step of the same size is
    motion and kept."""
    from navtool.io.cleanup import isolated_spikes

    rows = []
    for i in range(200):
        ax = 4000.0 if i == 50 else (300.0 if 120 <= i < 140 else 0.1 * np.sin(i / 9))
        gx = 50.0 if i in (80, 81) else 0.01 * i
        rows.append(f"{i * 0.01:.2f},{ax},0,9.8,{gx},0,0")
    p, m = _csv(tmp_path, rows)
    rec = read_recording(p, Mapping.load(m))
    assert len(rec.imu) == 197
    kept = np.round(rec.imu.t_ns * 1e-7).astype(int)
    assert not {50, 80, 81} & set(kept.tolist()) and {120, 139} <= set(kept.tolist())
    note = " ".join(rec.provenance["notes"])
    assert "1 accelerometer samples" in note and "2 gyro samples" in note
    assert "0.50 s into the stream" in note
    # the screen is a running median of 5: three samples in a row are a change, not a glitch
    x = np.zeros(50)
    x[20:23] = 500.0
    assert not isolated_spikes(x, 150.0).any()
    x[30] = -500.0
    assert np.flatnonzero(isolated_spikes(x, 150.0)).tolist() == [30]


def test_time_backwards_small_is_sorted_and_reported(tmp_path):
    rows = [f"{i * 0.01:.2f},0,0,9.8,{i},0,0" for i in range(20)]
    rows[5], rows[6] = rows[6], rows[5]  # one late message
    rows.insert(11, rows[10])  # exact duplicate
    p, m = _csv(tmp_path, rows)
    rec = read_recording(p, Mapping.load(m))
    c = rec.provenance["cleanup"][0]
    assert c["out_of_order"] == 1 and c["duplicates_exact"] == 1
    assert len(rec.imu) == 20
    np.testing.assert_allclose(rec.imu.gyro_b_rps[:, 0], np.arange(20))


def test_time_backwards_clock_jump_is_an_error(cli, tmp_path):
    rows = [f"{i * 0.01:.2f},0,0,9.8,0,0,0" for i in range(300)]
    rows += [f"{i * 0.01:.2f},0,0,9.8,0,0,0" for i in range(300, 400)]
    rows[200:] = [f"{(i - 150) * 0.01:.2f},0,0,9.8,0,0,0" for i in range(200, 400)]
    p, m = _csv(tmp_path, rows)
    r = cli("ingest", p, "-m", m, "-o", tmp_path / "o.mcap")
    assert r.code == 2 and "time goes backwards by 1.490 s" in r.err and "log.csv" in r.err


def test_gaps_are_listed(tmp_path):
    rows = [f"{i * 0.01:.2f},0,0,9.8,0,0,0" for i in range(100)]
    del rows[40:60]
    p, m = _csv(tmp_path, rows)
    rec = read_recording(p, Mapping.load(m))
    gaps = rec.provenance["cleanup"][0]["gaps"]
    assert len(gaps) == 1 and gaps[0][1] == pytest.approx(0.21, abs=1e-6)


def test_output_never_overwrites_input(cli, tmp_path):
    rec = simulate("static", seed=1, duration_s=5)
    p = write_recording(rec, tmp_path / "a.mcap")
    before = p.read_bytes()
    r = cli("ingest", p, "-o", p)
    assert r.code == 2 and "also an input" in r.err
    assert p.read_bytes() == before


def test_info_warns_g_units(cli, tmp_path):
    m = tmp_path / "xio_si.toml"
    text = (Path(__file__).parents[1] / "navtool/io/mappings/xio.toml").read_text()
    m.write_text(text.replace('unit = "g"', 'unit = "m/s^2"'))
    r = cli("info", XIO, "-m", m)
    assert r.code == 0
    assert "look like g" in r.err
    r = cli("info", XIO, "-m", "xio")
    assert "look like g" not in r.err


def test_info_warns_frd_axes(cli, tmp_path):
    m = tmp_path / "neu_flu.toml"
    text = (Path(__file__).parents[1] / "navtool/io/mappings/neu_vn100.toml").read_text()
    m.write_text(text.replace('axes = "frd"', 'axes = "flu"'))
    r = cli("info", NEU, "-m", m)
    assert "FRD/NED-like" in r.err


def test_api_errors_are_typed():
    with pytest.raises(TopicError):
        read_recording(JACKAL, Mapping().with_topics(["imu=/x"]))
    with pytest.raises(DataError):
        read_recording(XIO, Mapping.load("neu_vn100"))


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_custom_vendor_message_with_field_mapping(tmp_path, storage):
    """A ROS 2 bag (sqlite3 or MCAP storage) whose IMU is a vendor message with nested fields
    (like the NEU VN-100 driver's IMUmsg): the mapping names the fields, --msg-dir registers
    the type; the topic goes to rosbags' generic reader, opened only for it."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg

    from navtool.io.codecs.typestore import typestore

    msg_dir = tmp_path / "msgs" / "vn_msgs" / "msg"
    msg_dir.mkdir(parents=True)
    text = (Path(__file__).parent / "data/neu_car_circles_vn100_csv/msg/IMUmsg.msg").read_text()
    (msg_dir / "IMUmsg.msg").write_text(text)
    ts = typestore((str(tmp_path / "msgs"),))
    ts.register(get_types_from_msg(text, "vn_msgs/msg/IMUmsg"))
    T = ts.types
    bag = tmp_path / "bag"
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(bag, version=8, storage_plugin=plugin) as w:
        c = w.add_connection("/vectornav/imu", "vn_msgs/msg/IMUmsg", typestore=ts)
        for i in range(50):
            t = 1_700_000_000_000_000_000 + i * 10_000_000
            st = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            hd = T["std_msgs/msg/Header"](stamp=st, frame_id="imu")
            v3 = T["geometry_msgs/msg/Vector3"]
            imu = T["sensor_msgs/msg/Imu"](
                header=hd,
                orientation=T["geometry_msgs/msg/Quaternion"](x=0, y=0, z=0, w=1),
                orientation_covariance=np.zeros(9),
                angular_velocity=v3(x=0.01 * i, y=0, z=0),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=v3(x=0, y=0, z=9.8),
                linear_acceleration_covariance=np.zeros(9),
            )
            mag = T["sensor_msgs/msg/MagneticField"](
                header=hd,
                magnetic_field=v3(x=2e-5, y=0, z=-4e-5),
                magnetic_field_covariance=np.zeros(9),
            )
            m = T["vn_msgs/msg/IMUmsg"](header=hd, imu=imu, mag_field=mag, raw_data="x")
            w.write(c, t, ts.serialize_cdr(m, "vn_msgs/msg/IMUmsg"))
    mp = tmp_path / "vn.toml"
    mp.write_text(
        '[topics]\nimu = "/vectornav/imu"\nmag = "/vectornav/imu"\n'
        '[fields.imu]\naccel = "imu.linear_acceleration"\ngyro = "imu.angular_velocity"\n'
        '[fields.mag]\nfield = "mag_field.magnetic_field"\n'
    )
    single = next(bag.glob("*.db3" if storage == "sqlite3" else "*.mcap"))
    for src in (bag, single):
        rec = read_recording(src, Mapping.load(mp), msg_dirs=(str(tmp_path / "msgs"),))
        assert len(rec.imu) == 50 and len(rec.mag) == 50
        np.testing.assert_allclose(rec.imu.gyro_b_rps[:, 0], 0.01 * np.arange(50))
        np.testing.assert_allclose(rec.mag.field_b_T[0], [2e-5, 0, -4e-5])


def test_per_wheel_speeds_round_trip(tmp_path):
    t = np.arange(20, dtype=np.int64) * 100_000_000
    ws = np.c_[np.linspace(1, 2, 20), np.linspace(1.1, 2.1, 20)]
    w = WheelOdometry(
        t, ws.mean(axis=1), steering_rad=np.zeros(20), wheel_speeds_mps=ws, wheel_names=("rl", "rr")
    )
    back = read_recording(write_recording(Recording(wheel=w), tmp_path / "w.mcap"))
    np.testing.assert_allclose(back.wheel.wheel_speeds_mps, ws)
    assert back.wheel.wheel_names == ("rl", "rr")


def test_unfilled_yaw_rate_is_not_a_measurement(tmp_path):
    t = np.arange(50, dtype=np.int64) * 100_000_000
    w = WheelOdometry(t, np.full(50, 5.0), yaw_rate_rps=np.zeros(50))
    back = read_recording(write_recording(Recording(wheel=w), tmp_path / "w.mcap"))
    assert back.wheel.yaw_rate_rps is None
    assert any("exactly 0" in n for n in back.provenance["notes"])


def test_fast_cdr_rows_match_rosbags_serialization():
    from navtool.io.codecs import ros_msgs as rm
    from navtool.io.codecs.typestore import typestore
    from navtool.model import Trajectory

    rng = np.random.default_rng(0)
    n = 20
    cov = np.tile(np.diag([1.0, 2.0, 3.0]), (n, 1, 1))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    tr = Trajectory(
        np.arange(n, dtype=np.int64) * 10**8 + 5,
        rng.normal(size=(n, 3)) * 100,
        rng.normal(size=(n, 3)),
        q,
        rec_origin(),
        pos_cov_m2=cov,
        vel_cov_m2ps2=cov * 0.1,
        att_cov_rad2=cov * 0.01,
    )
    ts = typestore()
    slow = list(rm.trajectory_msgs(rm.MsgFactory(ts), tr, "/o", "/f"))
    odom, fix, tf = rm.trajectory_rows(tr)
    for i in range(n):
        assert bytes(ts.serialize_cdr(slow[2 * i][3], rm.ODOM)) == odom[i].tobytes()
        assert bytes(ts.serialize_cdr(slow[2 * i + 1][3], rm.NAVSATFIX)) == fix[i].tobytes()
        m = ts.deserialize_cdr(tf[i].tobytes(), rm.TFMSG)
        assert m.transforms[0].transform.rotation.w == pytest.approx(q[i, 3])


def test_sensor_rows_are_the_bytes_rosbags_writes():
    """IMU (with and without a device orientation, NaN rows), magnetometer, Ackermann and
    NavSatFix (unknown covariance, no fix) rows encoded at once: the same bytes as rosbags'
    serializer on the messages ``write_streams`` used to build one by one."""
    from scipy.spatial.transform import Rotation

    from navtool.io.codecs import ros_msgs as rm
    from navtool.io.codecs.typestore import typestore
    from navtool.model import GnssFixes, ImuSamples, MagSamples

    rng = np.random.default_rng(5)
    n = 6
    t = 1_767_225_600_000_000_000 + np.arange(n, dtype=np.int64) * 10_000_001
    q = Rotation.random(n, random_state=1).as_quat()
    q[2] = np.nan
    v3 = rng.normal(size=(n, 3))
    cov = np.tile(np.eye(3), (n, 1, 1)) * 4.0
    cov[1] = np.nan
    lat = 45 + rng.normal(size=n) * 1e-4
    lat[3] = np.nan
    cases = [
        (ImuSamples(t, v3, v3[::-1].copy(), frame_id="imu_a"), rm.imu_rows, rm.imu_msgs, rm.IMU),
        (ImuSamples(t, v3, v3 * 2, quat_nb_xyzw=q), rm.imu_rows, rm.imu_msgs, rm.IMU),
        (MagSamples(t, v3 * 1e-5, frame_id="m"), rm.mag_rows, rm.mag_msgs, rm.MAG),
    ]
    ts = typestore()
    f = rm.MsgFactory(ts)
    for stream, rows_of, msgs_of, ty in cases:
        rows = rows_of(stream)
        for i, (_, m) in enumerate(msgs_of(f, stream)):
            assert bytes(ts.serialize_cdr(m, ty)) == rows[i].tobytes(), (ty, i)
    w = WheelOdometry(t, np.abs(v3[:, 0]), steering_rad=v3[:, 1] * 0.1)
    slow = [m for tp, _, _, m in rm.wheel_msgs(f, w) if tp == rm.TOPIC_ACKERMANN]
    for i, m in enumerate(slow):
        assert bytes(ts.serialize_cdr(m, rm.ACKERMANN)) == rm.ackermann_rows(w)[i].tobytes()
    g = GnssFixes(t, lat, lat - 38, np.full(n, 200.0), cov, np.r_[0, 0, 0, -1, 2, 0])
    slow = [m for tp, _, _, m in rm.gnss_msgs(f, g) if tp == rm.TOPIC_FIX]
    fast = rm.navsat_rows(g)
    assert len(slow) == n
    for i, m in enumerate(slow):
        assert bytes(ts.serialize_cdr(m, rm.NAVSATFIX)) == fast[i].tobytes(), i
    assert not [1 for tp, *_ in rm.gnss_msgs(f, g, navsat=False) if tp == rm.TOPIC_FIX]


def rec_origin():
    from navtool.model import Origin

    return Origin(45.0, 7.0, 100.0)


@pytest.mark.parametrize("name", ["drive.mcap", "tumble.mcap", "mag_sphere.mcap", "gyro_turns.bag"])
def test_every_sample_log_ingests(cli, tmp_path, name):
    src = Path(__file__).parents[1] / "sample_logs" / name
    out = tmp_path / "o.mcap"
    r = cli("ingest", src, "-o", out)
    assert r.code == 0, r.err
    a, b = read_recording(src), read_recording(out)
    assert len(a.imu) == len(b.imu) > 1000
    np.testing.assert_array_equal(a.imu.gyro_b_rps, b.imu.gyro_b_rps)
    assert mcap_counts(out)["/imu"] == len(a.imu)


@pytest.mark.filterwarnings("ignore:start_time is deprecated", "ignore:end_time is deprecated")
def test_bulk_mcap_writer_reads_back_with_the_mcap_library_and_rosbags(tmp_path):
    """McapOut's bulk writer (numpy batches, compiled record builder): messages out of time
    order and from several batches come back sorted, complete, byte-identical, with valid
    CRCs, message indexes that the indexed reader uses, and summary statistics."""
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from navtool.io.codecs.typestore import typestore
    from navtool.io.writers.mcap_write import McapOut

    ts = typestore(())
    T = ts.types
    rng = np.random.default_rng(0)
    n = 60_000  # several 1 MiB chunks
    t_rows = np.sort(rng.integers(10**9, 2 * 10**9, n))
    rows = rng.integers(0, 255, (n, 40), dtype=np.uint8)
    rows[:, :4] = [0, 1, 0, 0]  # CDR little-endian encapsulation header
    singles = []
    path = tmp_path / "bulk.mcap"
    with McapOut(path) as out:
        out.write_rows("/rows", "std_msgs/msg/String", t_rows, rows)
        for k in range(200):  # interleaved in time with the rows, written in reverse
            t = int(2 * 10**9 - k * 5_000_000)
            m = T["std_msgs/msg/String"](data=f"msg {k}")
            out.write("/single", "std_msgs/msg/String", t, m)
            singles.append((t, f"msg {k}"))
        out.metadata("navtool.test", {"a": "1"})
        out.attachment("x.txt", "text/plain", b"hello", 5)
    with open(path, "rb") as f:
        r = make_reader(f, validate_crcs=True)
        s = r.get_summary()
        assert s.statistics.message_count == n + 200 and len(s.chunk_indexes) >= 3
        got = list(r.iter_messages(log_time_order=True))
        assert [m.log_time for _, _, m in got] == sorted(m.log_time for _, _, m in got)
        row_msgs = [m for _, ch, m in got if ch.topic == "/rows"]
        assert len(row_msgs) == n and row_msgs[123].data == rows[123].tobytes()
        assert [m.sequence for m in row_msgs[:3]] == [0, 1, 2]
        # the indexed reader (message indexes) on a time window
        lo, hi = int(t_rows[1000]), int(t_rows[2000])
        win = list(r.iter_messages(topics=["/rows"], start_time=lo, end_time=hi))
        assert len(win) == int(((t_rows >= lo) & (t_rows < hi)).sum())
        assert {m.name for m in r.iter_metadata()} == {"navtool.test"}
        assert [a.data for a in r.iter_attachments()] == [b"hello"]
    with AnyReader([path]) as ar:
        conn = [c for c in ar.connections if c.topic == "/single"]
        back = [(t, ar.deserialize(raw, c.msgtype).data) for c, t, raw in ar.messages(conn)]
    assert back == sorted(singles)


def test_gnss_velocity_from_a_receiver_twist_topic_and_from_gpsfix(tmp_path):
    """A receiver's ENU velocity twist (ublox's /fix_velocity) is GNSS velocity, never wheel
    odometry; it is attached to the fixes by stamp with its covariance. GPSFix speed/track
    count only with a stated error."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from navtool.io.codecs import ros_msgs as rm
    from navtool.io.codecs.ros_msgs import read_gpsfix

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    V3 = T["geometry_msgs/msg/Vector3"]

    def hdr(t):
        return T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
            frame_id="gps",
        )

    bag = tmp_path / "ublox"
    with Writer(bag, version=8) as w:
        ci = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        cf = w.add_connection("/ublox/fix", "sensor_msgs/msg/NavSatFix", typestore=ts)
        cv = w.add_connection("/ublox/fix_velocity", rm.TWISTCOV, typestore=ts)
        for k in range(300):
            t = 10**9 + k * 10_000_000
            m = T["sensor_msgs/msg/Imu"](
                header=hdr(t),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.r_[-1.0, np.zeros(8)],
                angular_velocity=V3(x=0.0, y=0.0, z=0.0),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=V3(x=0.0, y=0.0, z=9.81),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write(ci, t, ts.serialize_cdr(m, "sensor_msgs/msg/Imu"))
            if k % 100 == 0:
                fix = T["sensor_msgs/msg/NavSatFix"](
                    header=hdr(t),
                    status=T["sensor_msgs/msg/NavSatStatus"](status=0, service=1),
                    latitude=45.0 + k * 1e-7,
                    longitude=7.0,
                    altitude=200.0,
                    position_covariance=np.diag([4.0, 4.0, 9.0]).reshape(9),
                    position_covariance_type=3,
                )
                w.write(cf, t, ts.serialize_cdr(fix, "sensor_msgs/msg/NavSatFix"))
                cov = np.zeros((6, 6))
                cov[:3, :3] = np.diag([0.01, 0.01, 0.04])
                tw = T[rm.TWISTCOV](
                    header=hdr(t + 20_000_000),  # 20 ms after the fix
                    twist=T["geometry_msgs/msg/TwistWithCovariance"](
                        twist=T["geometry_msgs/msg/Twist"](
                            linear=V3(x=1.0, y=2.0 + k, z=0.1), angular=V3(x=0.0, y=0.0, z=0.0)
                        ),
                        covariance=cov.reshape(36),
                    ),
                )
                w.write(cv, t + 20_000_000, ts.serialize_cdr(tw, rm.TWISTCOV))
    rec = read_recording(bag)
    assert rec.wheel is None  # the velocity twist is not taken for wheel odometry
    g = rec.gnss
    assert g.vel_n_mps is not None and len(g) == 3
    np.testing.assert_allclose(g.vel_n_mps[1], [1.0, 102.0, 0.1])
    np.testing.assert_allclose(np.diag(g.vel_cov_m2ps2[2]), [0.01, 0.01, 0.04])

    # GPSFix: track is degrees clockwise from north; zeros without an error are "not given"
    class St:
        status, satellites_used = 0, 9

    class Fix:
        latitude, longitude, altitude = 45.0, 7.0, 200.0
        position_covariance, position_covariance_type = np.eye(3).reshape(9), 3
        status = St()
        speed, track, climb, err_speed, err_climb = 10.0, 90.0, 0.5, 0.4, 0.0

    v = read_gpsfix(Fix())
    np.testing.assert_allclose(v["vel"], [10.0, 0.0, 0.5], atol=1e-12)
    assert v["vcov"][0, 0] == pytest.approx(0.04)
    Fix.err_speed = 0.0
    assert np.isnan(read_gpsfix(Fix())["vel"]).all()


def test_fuse_copies_every_input_channel_as_it_is(cli, tmp_path):
    """A plain MCAP written by another tool (header profile "", not "ros2") with, besides
    the ROS 2 sensor topics, a JSON channel and a schemaless one: it is read (types from its
    own schemas) and `fuse` writes both extra channels back byte for byte."""
    from mcap.reader import make_reader
    from mcap.writer import Writer

    from navtool.sim import simulate

    base = write_recording(
        simulate("drive", seed=2, duration_s=120, n_outages=0), tmp_path / "a.mcap"
    )
    src = tmp_path / "mixed.mcap"
    extra = [(10**9 * k + 1_767_225_600 * 10**9, f'{{"k": {k}}}'.encode()) for k in range(5)]
    with open(base, "rb") as f, open(src, "wb") as g:
        r = make_reader(f)
        w = Writer(g)
        w.start(profile="", library="test")
        ids = {}
        for sch, ch, msg in r.iter_messages():
            if ch.id not in ids:
                sid = w.register_schema(sch.name, sch.encoding, sch.data)
                ids[ch.id] = w.register_channel(ch.topic, ch.message_encoding, sid)
            w.add_message(ids[ch.id], msg.log_time, msg.data, msg.publish_time)
        js = w.register_schema("Note", "jsonschema", b'{"type": "object"}')
        cj = w.register_channel("/notes", "json", js)
        cn = w.register_channel("/blob", "octet-stream", 0)
        for t, d in extra:
            w.add_message(cj, t, d, t)
            w.add_message(cn, t, d[::-1], t)
        w.finish()
    out = tmp_path / "f.mcap"
    assert cli("fuse", src, "-o", out).code == 0
    with open(out, "rb") as f:
        got = {}
        for _, ch, msg in make_reader(f).iter_messages(topics=["/notes", "/blob"]):
            got.setdefault(ch.topic, []).append((msg.log_time, msg.data, ch.message_encoding))
    assert got["/notes"] == [(t, d, "json") for t, d in extra]
    assert got["/blob"] == [(t, d[::-1], "octet-stream") for t, d in extra]


def test_odometry_rows_decode_like_rosbags():
    """The numpy Odometry decoder the report reads fused files with gives rosbags' values,
    and refuses rows of another layout."""
    from navtool.io.codecs.cdr_fast import decode_odometry, odometry
    from navtool.io.codecs.typestore import typestore

    rng = np.random.default_rng(3)
    n = 7
    t = 1_767_225_600_000_000_000 + np.arange(n, dtype=np.int64) * 123_456_789
    rows = odometry(
        t,
        "map",
        "base_link",
        rng.normal(size=(n, 3)),
        rng.normal(size=(n, 4)),
        rng.normal(size=(n, 36)),
        rng.normal(size=(n, 3)),
        rng.normal(size=(n, 36)),
    )
    d = decode_odometry(rows)
    ts = typestore(())
    for i in (0, 4):
        m = ts.deserialize_cdr(rows[i].tobytes(), "nav_msgs/msg/Odometry")
        assert d["t_ns"][i] == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        p = m.pose.pose.position
        np.testing.assert_array_equal(d["pos"][i], [p.x, p.y, p.z])
        np.testing.assert_array_equal(d["pose_cov"][i], m.pose.covariance)
        v = m.twist.twist.linear
        np.testing.assert_array_equal(d["lin"][i], [v.x, v.y, v.z])
    assert decode_odometry(rows[:, :-8]) is None  # truncated rows
    from navtool.io.codecs.cdr_fast import decode_navsatfix, navsatfix

    lla = rng.normal(size=(3, n))
    ctype, status = np.r_[0, 3, 3, 0, 3, 3, 3], np.r_[0, -1, 2, 0, 0, 1, 0]
    fix = navsatfix(t, "gps", *lla, rng.normal(size=(n, 9)), ctype, status)
    g = decode_navsatfix(fix)
    for i in (0, 1, 6):
        m = ts.deserialize_cdr(fix[i].tobytes(), "sensor_msgs/msg/NavSatFix")
        assert g["frame"] == m.header.frame_id and g["status"][i, 0] == m.status.status
        assert g["lat"][i, 0] == m.latitude and g["cov_type"][i, 0] == m.position_covariance_type
        np.testing.assert_array_equal(g["cov"][i], m.position_covariance)
    assert decode_navsatfix(rows) is None  # an Odometry is not a NavSatFix
    bad = rows.copy()
    bad[:, 1] = 0  # big-endian CDR header
    assert decode_odometry(bad) is None


def test_path_message_is_rosbags_serialization():
    """nav_msgs/Path in one numpy pass (the fused output's /navtool/fused/path): the bytes
    rosbags serializes, for frame names of every alignment, 0-5 poses, negative stamps."""
    from navtool.io.codecs import cdr_fast
    from navtool.io.codecs import ros_msgs as rm
    from navtool.io.codecs.typestore import typestore

    ts = typestore(())
    f = rm.MsgFactory(ts)
    rng = np.random.default_rng(1)
    for frame in ("map", "m", "odom_frame", "ab", "abcdefg", ""):
        for n in (0, 1, 2, 5):
            t = -3 * 10**9 + np.arange(n, dtype=np.int64) * 987_654_321 + 17
            pos, q = rng.normal(size=(n, 3)), rng.normal(size=(n, 4))
            poses = [
                f.T["geometry_msgs/msg/PoseStamped"](
                    header=f.header(int(t[i]), frame),
                    pose=f.T["geometry_msgs/msg/Pose"](
                        position=f.point(pos[i]), orientation=f.quat(q[i])
                    ),
                )
                for i in range(n)
            ]
            msg = f.T[rm.PATH](header=f.header(123_456_789_012, frame), poses=poses)
            ref = bytes(ts.serialize_cdr(msg, rm.PATH))
            assert cdr_fast.path(123_456_789_012, frame, t, pos, q) == ref, (frame, n)
            back = ts.deserialize_cdr(ref, rm.PATH)
            assert len(back.poses) == n


def test_stream_switched_off_by_topic_none_or_empty_mapping(cli, tmp_path):
    # a log whose wheel topic must not be used: --topic wheel=none, or [topics] wheel = ""
    from navtool.io import Mapping

    rec = simulate("drive", seed=5, duration_s=60, n_outages=0)
    path = tmp_path / "d.mcap"
    write_recording(rec, path)
    assert read_recording(path).wheel is not None
    off = read_recording(path, Mapping().with_topics(["wheel=none"]))
    assert off.wheel is None and off.imu is not None and off.gnss is not None
    toml = tmp_path / "m.toml"
    toml.write_text('[topics]\nwheel = ""\ngnss = "none"\n')
    off2 = read_recording(path, Mapping.load(toml))
    assert off2.wheel is None and off2.gnss is None and off2.imu is not None
    r = cli("info", path, "--topic", "wheel=none")
    assert r.code == 0 and "\nwheel " not in r.out
    r = cli("fuse", path, "-o", tmp_path / "f.mcap", "--topic", "wheel=none")
    assert r.code == 0, r.err
    assert "no wheel odometry" in r.err


def test_csv_as_people_export_it(tmp_path):
    """Accelerometer and gyroscope in two files (one IMU joined on the faster one's stamps),
    time from the row number at a rate, and GNSS rows with their own accuracy, NED velocity
    and fix quality — each read back against what was written."""
    import csv

    rows = list(csv.reader(open(XIO)))[1:]
    with open(tmp_path / "acc.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["x", "y", "z"])  # no time column: 100 Hz rows
        w.writerows([r[4:7] for r in rows])
    with open(tmp_path / "gyro.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["i", "x", "y", "z"])  # a sample counter at 50 Hz
        w.writerows([[k, *r[1:4]] for k, r in enumerate(rows[::2])])
    m = tmp_path / "two.toml"
    m.write_text(
        '[csv.files."acc.csv"]\ntime = { index = true, rate_hz = 100 }\n'
        'imu = { accel = { columns = ["x", "y", "z"], unit = "g" } }\n'
        '[csv.files."gyro.csv"]\ntime = { column = "i", rate_hz = 50 }\n'
        'imu = { gyro = { columns = ["x", "y", "z"], unit = "deg/s" } }\n'
    )
    r = read_recording([tmp_path / "acc.csv", tmp_path / "gyro.csv"], Mapping.load(m))
    x = read_recording(XIO, Mapping.load("xio"))
    n = len(r.imu)
    assert n >= len(x.imu) - 2
    np.testing.assert_allclose(r.imu.accel_b_mps2, x.imu.accel_b_mps2[:n], atol=1e-9)
    np.testing.assert_allclose(r.imu.gyro_b_rps[::2], x.imu.gyro_b_rps[:n:2], atol=1e-9)
    assert np.all(np.diff(r.imu.t_ns) == 10_000_000)  # the row number at 100 Hz
    # a file the tables do not name: one line naming it
    (tmp_path / "mag.csv").write_text("a\n1\n")
    from navtool.errors import ConfigError

    with pytest.raises(ConfigError, match="mag.csv"):
        read_recording([tmp_path / "acc.csv", tmp_path / "mag.csv"], Mapping.load(m))
    # GNSS with per-row accuracy, NED velocity and fix quality
    g = tmp_path / "gnss.csv"
    g.write_text(
        "t,lat,lon,h,hacc,vacc,vn,ve,vd,sacc,q,imu_t,ax,ay,az,gx,gy,gz\n"
        + "".join(
            f"{k * 0.2:.1f},45.0{k:03d},7.6,240,{20 + k},{40 + k},1.0,2.0,0.5,50,{4 if k else 0},"
            ",,,,,,\n"
            for k in range(10)
        )
        + "".join(f",,,,,,,,,,,{k * 0.01:.2f},0,0,1,0,0,0\n" for k in range(200))
    )
    mg = tmp_path / "g.toml"
    mg.write_text(
        '[csv.gnss]\ntime = { column = "t", unit = "s" }\nlat = "lat"\nlon = "lon"\nalt = "h"\n'
        'sigma_h = { column = "hacc", unit = "mm" }\nsigma_up = { column = "vacc", unit = "mm" }\n'
        'vel = { columns = ["vn", "ve", "vd"], unit = "m/s" }\nvel_frame = "ned"\n'
        'vel_sigma = { column = "sacc", unit = "mm/s" }\nfix_quality = "q"\n'
        '[csv.imu]\ntime = { column = "imu_t", unit = "s" }\n'
        'accel = { columns = ["ax", "ay", "az"], unit = "g" }\n'
        'gyro = { columns = ["gx", "gy", "gz"], unit = "rad/s" }\n'
    )
    rg = read_recording(g, Mapping.load(mg)).gnss
    assert np.asarray(rg.status)[0] == -1 and np.all(np.asarray(rg.status)[1:] == 2)  # q 0 / 4
    np.testing.assert_allclose(
        np.sqrt(np.asarray(rg.pos_cov_m2)[:, 0, 0]), 0.02 + 0.001 * np.arange(10)
    )
    np.testing.assert_allclose(
        np.sqrt(np.asarray(rg.pos_cov_m2)[:, 2, 2]), 0.04 + 0.001 * np.arange(10)
    )
    np.testing.assert_allclose(np.asarray(rg.vel_n_mps)[1:], [[2.0, 1.0, -0.5]] * 9)
