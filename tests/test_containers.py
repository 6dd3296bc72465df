"""Every container through both read paths (bulk payloads + numpy decoding, and rosbags'
generic reader message by message): the same arrays, bit for bit; the fused output of a
rosbag2 directory carries the input's messages unchanged."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from conftest import JACKAL

from navtool.io import read_recording, write_recording
from navtool.io.writers.bag1 import write_ros1_bag
from navtool.io.writers.convert import to_plain_mcap, to_rosbag2
from navtool.sim import simulate


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("containers")
    rec = simulate("drive", seed=6, duration_s=60, n_outages=0)
    src = write_recording(rec, d / "drive.mcap")
    return {
        "navtool": src,
        "rosbag2-mcap": to_rosbag2(src, d / "bag_mcap", "mcap"),
        "rosbag2-db3": to_rosbag2(src, d / "bag_db3", "sqlite3"),
        "ros1": write_ros1_bag(rec, d / "drive.bag"),
        "mcap-lz4": to_plain_mcap(src, d / "lz4.mcap", "lz4"),
        "mcap-none": to_plain_mcap(src, d / "none.mcap", "none"),
        "mcap-unchunked": to_plain_mcap(src, d / "flat.mcap", "none", chunked=False),
    }


def _arrays(rec):
    return {
        "imu_t": rec.imu.t_ns,
        "accel": rec.imu.accel_b_mps2,
        "gyro": rec.imu.gyro_b_rps,
        "mag": rec.mag.field_b_T,
        "wheel_t": rec.wheel.t_ns,
        "speed": rec.wheel.speed_mps,
        "steer": rec.wheel.steering_rad,
        "lat": rec.gnss.lat_deg,
        "gnss_t": rec.gnss.t_ns,
        "gnss_cov": rec.gnss.pos_cov_m2,
        "gnss_status": rec.gnss.status,
        "gnss_sats": rec.gnss.num_sats,
        "gnss_topic": np.array([rec.gnss.topic]),
        "truth": rec.references["/ground_truth/odom"].pos_n_m,
    }


@pytest.mark.parametrize(
    "name",
    ["rosbag2-mcap", "rosbag2-db3", "ros1", "mcap-lz4", "mcap-none", "mcap-unchunked"],
)
def test_each_container_reads_the_same_through_both_paths(logs, name, monkeypatch):
    ref = _arrays(read_recording(logs["navtool"]))
    fast = _arrays(read_recording(logs[name]))
    import navtool.io.readers.bag_read as br

    monkeypatch.setattr(br, "_fast_streams", lambda *a, **k: set())
    slow = _arrays(read_recording(logs[name]))
    for k in ref:
        np.testing.assert_array_equal(fast[k], slow[k], err_msg=f"{name} {k}")
        np.testing.assert_array_equal(fast[k], ref[k], err_msg=f"{name} {k}")


def _payload_hashes(path):
    from mcap.reader import make_reader

    h: dict[str, hashlib._Hash] = {}
    n: dict[str, int] = {}
    with open(path, "rb") as f:
        for _, ch, m in make_reader(f).iter_messages(log_time_order=True):
            if ch.topic.startswith("/navtool/"):
                continue
            h.setdefault(ch.topic, hashlib.sha256()).update(m.data)
            n[ch.topic] = n.get(ch.topic, 0) + 1
    return {k: (n[k], v.hexdigest()) for k, v in h.items()}


@pytest.mark.parametrize("name", ["rosbag2-mcap", "rosbag2-db3"])
def test_fused_output_copies_a_rosbag2_input_unchanged(logs, name, cli, tmp_path, monkeypatch):
    import navtool.io.readers.containers as containers

    # a db3's topics not read for the fusion are copied in batches (here of 64 kB)
    monkeypatch.setattr(containers, "DB3_BATCH_BYTES", 1 << 16)
    out = tmp_path / "f.mcap"
    r = cli("fuse", logs[name], "-o", out)
    assert r.code == 0, r.err
    src = _payload_hashes(logs["navtool"])
    got = _payload_hashes(out)
    assert {k: v for k, v in got.items() if k in src} == src  # every message, same bytes
    # and the result reads back with rosbags (as ros2 bag / Foxglove would)
    from rosbags.highlevel import AnyReader

    with AnyReader([out]) as rd:
        topics = {c.topic for c in rd.connections}
        assert {"/imu", "/gnss/fix", "/navtool/fused/odom"} <= topics
        con = [c for c in rd.connections if c.topic == "/imu"]
        msg = next(iter(rd.messages(connections=con)))
        assert rd.deserialize(msg[2], con[0].msgtype).linear_acceleration.z > 9


def _chunks(path):
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    return (
        {
            (c.compression, c.compressed_size, c.uncompressed_size, c.message_start_time)
            for c in s.chunk_indexes
        },
        s.statistics.channel_message_counts,
        {c.id: c.topic for c in s.channels.values()},
    )


@pytest.mark.parametrize("name", ["navtool", "rosbag2-mcap", "mcap-lz4", "mcap-none"])
def test_fused_output_copies_mcap_chunks_as_they_are(logs, name, cli, tmp_path):
    """An MCAP input's chunks go into the output compressed, byte for byte (no decompression,
    no re-encoding: its channels keep their ids); a fused file given again as input has its
    /navtool/ channels left out, so those chunks are re-chunked without them."""
    from mcap.reader import make_reader

    out = tmp_path / "f.mcap"
    assert cli("fuse", logs[name], "-o", out).code == 0
    src = logs[name]
    src_file = next(src.glob("*.mcap")) if src.is_dir() else src
    c_in, n_in, ch_in = _chunks(src_file)
    c_out, n_out, ch_out = _chunks(out)
    assert c_in <= c_out  # every input chunk, same compression and sizes
    assert all(ch_out[i] == t and n_out[i] == n_in[i] for i, t in ch_in.items())
    with open(out, "rb") as f:  # CRCs valid, every message once
        r = make_reader(f, validate_crcs=True)
        assert sum(1 for _ in r.iter_messages()) == r.get_summary().statistics.message_count
    ref = _payload_hashes(src_file)
    got = _payload_hashes(out)
    assert {k: got[k] for k in ref} == ref
    again = tmp_path / "g.mcap"
    assert cli("fuse", out, "-o", again).code == 0
    _, n2, ch2 = _chunks(again)
    odom = [i for i, t in ch2.items() if t == "/navtool/fused/odom"]
    first = [i for i, t in ch_out.items() if t == "/navtool/fused/odom"]
    assert len(odom) == 1 and n2[odom[0]] == n_out[first[0]]  # results not doubled
    tf = [sum(n[i] for i, t in ch.items() if t == "/tf") for n, ch in ((n_out, ch_out), (n2, ch2))]
    assert tf[0] == tf[1] > 0  # nor the fused pose on /tf (marked as a result, left out)
    got = _payload_hashes(again)
    assert {k: got[k] for k in ref} == ref


def test_bulk_writer_streams_batches_into_a_valid_mcap(tmp_path):
    """Batches written as they come (not collected): chunks of different batches overlap in
    time, and the mcap library still reads every message once, in log-time order, with the
    summary's counts and per-channel sequence numbers continuing across batches."""
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    from navtool.io.writers import mcap_bulk

    path = tmp_path / "s.mcap"
    rng = np.random.default_rng(0)
    with open(path, "wb") as fh:
        w = mcap_bulk.BulkMcapWriter(fh)
        sid = w.register_schema("x", "ros2msg", b"")
        a, b = w.register_channel("/a", "cdr", sid), w.register_channel("/b", "cdr", sid)
        # /a in two batches of 0.4 MB rows, /b in one batch spanning the same time
        for t0 in (0, 5_000):
            t = np.arange(t0, t0 + 5_000, dtype=np.int64) * 1_000_000
            w.add_rows(a, t, rng.integers(0, 255, (5_000, 80), dtype=np.uint8))
        tb = np.arange(0, 10_000, 3, dtype=np.int64) * 1_000_000 + 7
        w.add_rows(b, tb, rng.integers(0, 255, (len(tb), 300), dtype=np.uint8))
        w.add(a, 10_000 * 1_000_000, 10_000 * 1_000_000, b"single")
        w.finish()
    with open(path, "rb") as fh:
        list(StreamReader(fh, validate_crcs=True).records)  # every CRC right
    with open(path, "rb") as fh:
        r = make_reader(fh)
        s = r.get_summary()
        got = [(ch.topic, m.log_time, m.sequence) for _, ch, m in r.iter_messages()]
    assert s.statistics.message_count == len(got) == 10_001 + len(tb)
    assert s.statistics.channel_message_counts == {a: 10_001, b: len(tb)}
    times = [g[1] for g in got]
    assert times == sorted(times)
    seq_a = [g[2] for g in got if g[0] == "/a"]
    assert seq_a == list(range(10_001))
    assert len(s.chunk_indexes) > 3  # ~1 MiB chunks, per batch


def test_ingest_to_a_ros1_bag_reads_back_with_rosbags(logs, cli, tmp_path):
    """``ingest -o x.bag`` writes a ROS 1 bag (not an MCAP named .bag): rosbags' own reader
    gives every message, and navtool's chunk scan reads the same payloads."""
    from rosbags.highlevel import AnyReader

    from navtool.io.readers import bag1_fast

    out = tmp_path / "canon.bag"
    r = cli("ingest", logs["navtool"], "-o", out)
    assert r.code == 0, r.err
    assert out.read_bytes()[:13] == bag1_fast.MAGIC
    with AnyReader([out]) as reader:
        want = {c.topic: c.msgtype for c in reader.connections}
        ref = {}
        for conn, t, data in reader.messages():
            ref.setdefault(conn.topic, []).append((t, bytes(data)))
        # standard ROS 1 messages: Header with seq, as rosbag, rqt and ROS 1 nodes expect
        con = next(c for c in reader.connections if c.topic == "/imu")
        assert "uint32 seq" in con.msgdef.data
        imu = reader.deserialize(ref["/imu"][1][1], con.msgtype)
        assert imu.header.seq == 0 and imu.header.frame_id and imu.linear_acceleration.z > 9
    got = bag1_fast.read_fast(out, want)
    assert set(got) == set(ref) and {"/imu", "/gnss/gpsfix"} <= set(got)
    for topic, msgs in ref.items():
        t, pl = got[topic]
        assert t.tolist() == [m[0] for m in msgs], topic
        assert [bytes(b) for b in pl.items()] == [m[1] for m in msgs], topic


@pytest.mark.parametrize("cut", ["half", "unindexed", "active", "open chunk"])
def test_ros1_bag_not_closed_is_read_from_its_chunks(logs, cli, tmp_path, cut):
    """A ROS 1 bag cut in the middle of a chunk, or one whose index was never written (a
    recorder that was killed: index_pos 0, left as ``.bag.active``): its intact chunks read
    (the messages a prefix of the closed bag's, to the ns and bit), said in one line, the
    output's copy of the input from them too; the input untouched."""
    from rosbags.highlevel import AnyReader

    from navtool.io.readers import bag1_fast

    closed = _as_recorded(logs["ros1"], tmp_path / "recorded.bag")
    data = bytearray(closed.read_bytes())
    if cut == "half":
        data = data[: len(data) // 2]
    else:
        at = data.index(b"index_pos=", 13) + len(b"index_pos=")
        data[at : at + 8] = bytes(8)
    if cut == "open chunk":
        # as a killed ``rosbag record`` leaves its last chunk: the records written straight
        # after a chunk header whose length is still 0, and nothing after them
        last = [(h, d0, dl) for h, d0, dl in bag1_fast._records(bytes(data), 13)]
        last = [r for r in last if bag1_fast.fields(r[0]).get("op") == b"\x05"][-1]
        _, d0, dl = last
        data[d0 - 4 : d0] = bytes(4)
        data = data[: d0 + dl]
    bad = tmp_path / ("cut.bag.active" if cut in ("active", "open chunk") else "cut.bag")
    bad.write_bytes(bytes(data))
    before = hashlib.sha256(bad.read_bytes()).hexdigest()
    r = cli("fuse", bad, "-o", tmp_path / "f.mcap")
    assert r.code == 0, r.err
    assert f"{bad.name}: a ROS 1 bag without its index" in r.err
    assert ("cut off, dropped" in r.err) == (cut == "half")
    assert "Traceback" not in r.err
    assert hashlib.sha256(bad.read_bytes()).hexdigest() == before
    full = read_recording(closed)
    got = read_recording(bad)
    n, m = len(got.imu.t_ns), len(got.gnss.t_ns)
    if cut == "half":
        assert 0.3 < n / len(full.imu.t_ns) < 0.7 and 0.3 < m / len(full.gnss.t_ns) < 0.7
    else:
        assert n == len(full.imu.t_ns) and m == len(full.gnss.t_ns)
    assert got.provenance["sources"] == [str(bad)]
    np.testing.assert_array_equal(got.imu.t_ns, full.imu.t_ns[:n])
    np.testing.assert_array_equal(got.imu.accel_b_mps2, full.imu.accel_b_mps2[:n])
    np.testing.assert_array_equal(got.gnss.lat_deg, full.gnss.lat_deg[:m])
    k = len(got.wheel.t_ns)
    np.testing.assert_array_equal(got.wheel.speed_mps, full.wheel.speed_mps[:k])
    with AnyReader([tmp_path / "f.mcap"]) as reader:  # the input's topics copied from it
        topics = {c.topic for c in reader.connections}
        imu = [c for c in reader.connections if c.topic == "/imu"]
        n_imu = sum(1 for _ in reader.messages(imu))
    assert "/imu" in topics and "/navtool/fused/odom" in topics and n_imu == n


def _as_recorded(src: Path, out: Path) -> Path:
    """``src``'s messages in time order, as ``rosbag record`` writes them (navtool's writer
    puts each topic's together): a cut file then holds every topic up to the cut."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer

    with AnyReader([src]) as reader, Writer(out) as w:
        conns = {
            c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest)
            for c in reader.connections
        }
        msgs = sorted(((t, c.id, bytes(d)) for c, t, d in reader.messages()), key=lambda m: m[0])
        for t, cid, d in msgs:
            w.write(conns[cid], t, d)
    return out


def test_split_rosbag2_with_its_last_file_cut(logs, cli, tmp_path):
    """A rosbag2 bag recorded in two files (``--max-bag-duration``), the recorder killed in
    the second: its metadata.yaml from the last split, the second MCAP file without summary.
    Both read as one, the cut said; every IMU sample up to the cut as in the whole bag."""
    import re

    from mcap.reader import make_reader
    from mcap.writer import Writer

    src = logs["rosbag2-mcap"]
    (one,) = sorted(src.glob("*.mcap"))
    with open(one, "rb") as fh:
        r = make_reader(fh)
        summ = r.get_summary()
        msgs = [(ch.id, m) for _, ch, m in r.iter_messages(log_time_order=True)]
    d = tmp_path / "split"
    d.mkdir()
    t_mid = msgs[len(msgs) // 2][1].log_time
    outs = []
    for k in range(2):
        fh = open(d / f"split_{k}.mcap", "wb")  # noqa: SIM115 - closed below
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = {i: w.register_schema(x.name, x.encoding, x.data) for i, x in summ.schemas.items()}
        cid = {
            i: w.register_channel(c.topic, c.message_encoding, sid[c.schema_id], c.metadata)
            for i, c in summ.channels.items()
        }
        outs.append((fh, w, cid))
    for ch, m in msgs:
        fh, w, cid = outs[int(m.log_time >= t_mid)]
        w.add_message(cid[ch], m.log_time, m.data, m.publish_time)
    for fh, w, _ in outs:
        w.finish()
        fh.close()
    last = d / "split_1.mcap"
    last.write_bytes(last.read_bytes()[: last.stat().st_size // 2])
    meta = (src / "metadata.yaml").read_text()
    meta = re.sub(
        r"relative_file_paths:\n(\s+- .*\n)+",
        "relative_file_paths:\n    - split_0.mcap\n    - split_1.mcap\n",
        meta,
    )
    (d / "metadata.yaml").write_text(meta)
    r = cli("info", d)
    assert r.code == 0, r.err
    assert "split: a rosbag2 bag (its files read as one) without its index" in r.err
    got, ref = read_recording(d), read_recording(src)
    n = len(got.imu.t_ns)
    assert 0.6 * len(ref.imu.t_ns) < n < 0.9 * len(ref.imu.t_ns)
    np.testing.assert_array_equal(got.imu.t_ns, ref.imu.t_ns[:n])
    np.testing.assert_array_equal(got.imu.gyro_b_rps, ref.imu.gyro_b_rps[:n])


def test_ros1_bag_whose_first_chunk_is_damaged_keeps_its_later_chunks(logs, tmp_path):
    """navtool's bag puts each topic's messages together, its connection record in the
    topic's first chunk only; that chunk scrambled, the index's copy of the record types the
    chunks after it (without it, the IMU was lost whole: "no accel or gyro")."""
    from navtool.io.readers import bag1_fast

    data = bytearray(logs["ros1"].read_bytes())
    recs = bag1_fast._records(bytes(data), 13)
    chunks = [(d0, dl) for h, d0, dl in recs if bag1_fast.fields(h).get("op") == b"\x05"]
    d0, dl = chunks[0]
    mid = d0 + dl // 2
    data[mid : mid + 64] = bytes(b ^ 0x5A for b in data[mid : mid + 64])
    bad = tmp_path / "first.bag"
    bad.write_bytes(bytes(data))
    got, ref = read_recording(bad), read_recording(logs["ros1"])
    n = len(got.imu.t_ns)
    assert 0.3 * len(ref.imu.t_ns) < n < len(ref.imu.t_ns)
    np.testing.assert_array_equal(got.imu.t_ns, ref.imu.t_ns[-n:])  # the chunks after it
    assert len(got.gnss.t_ns) == len(ref.gnss.t_ns)


def test_ros1_bag_cut_in_its_first_chunk_is_one_clear_line(logs, cli, tmp_path):
    """Nothing intact to read (cut inside the first chunk): exit 2 naming the file."""
    bad = tmp_path / "cut.bag"
    bad.write_bytes(logs["ros1"].read_bytes()[:3000])
    r = cli("fuse", bad, "-o", tmp_path / "f.mcap")
    assert r.code == 2, r.err
    assert "cut.bag" in r.err and "Traceback" not in r.err
    assert len(r.err.strip().splitlines()) == 1
    assert not (tmp_path / "f.mcap").exists()


@pytest.mark.parametrize("conn", [0, 1])
@pytest.mark.parametrize("cmd", ["ingest", "fuse"])
def test_damaged_ros1_index_is_read_from_the_chunks(cmd, conn, cli, tmp_path):
    """A connection record in a bag's index whose message-definition field claims more bytes
    than its header holds (Jackal: 0 the IMU's, 1 the odometry's): the chunks' own connection
    records hold the types, so every message is read from them, said — not a reader that
    loses the topic's type and goes on without the wheel odometry, nor a traceback."""
    import struct

    data = bytearray(JACKAL.read_bytes())
    hits, i = [], data.find(b"message_definition=")
    while i >= 0:
        hits.append(i)
        i = data.find(b"message_definition=", i + 1)
    assert len(hits) == 2  # the index's connection records (the chunks are compressed)
    data[hits[conn] - 4 : hits[conn]] = struct.pack("<I", 0xFFFFFF00)
    bad = tmp_path / "damaged.bag"
    bad.write_bytes(bytes(data))
    r = cli(cmd, bad, "-o", tmp_path / "out.mcap")
    assert r.code == 0, r.err
    assert "damaged.bag: a ROS 1 bag without its index" in r.err and "Traceback" not in r.err
    got, ref = read_recording(bad), read_recording(JACKAL)
    np.testing.assert_array_equal(got.imu.t_ns, ref.imu.t_ns)
    np.testing.assert_array_equal(got.wheel.speed_mps, ref.wheel.speed_mps)


def test_damaged_record_of_a_copied_ros1_topic_is_one_clear_line(cli, tmp_path):
    """A bag whose damaged record belongs to a topic the fusion does not read (here the
    reference /ground_truth/odom): the fusion's topics come through their index, the copy
    into the output meets the damage — exit 2 naming the file and --no-copy-input, no
    traceback, no output; with --no-copy-input the bag fuses."""
    import struct

    from navtool.io.readers import bag1_fast

    rec = simulate("drive", seed=6, duration_s=60, n_outages=0)
    bag = write_ros1_bag(rec, tmp_path / "plain.bag", compression="none")
    data = bytearray(bag.read_bytes())
    conn = next(c for c, (t, _, _) in bag1_fast.connections(bag).items() if "ground" in t)
    chunk0 = None
    for h, d0, _ in bag1_fast._records(bytes(data), 13):
        f = bag1_fast.fields(h)
        if f.get("op") == b"\x05":
            chunk0 = d0
        elif f.get("op") == b"\x04" and struct.unpack("<I", f["conn"])[0] == conn:
            off = struct.unpack_from("<I", data, d0 + 8)[0]  # its first record in that chunk
            data[chunk0 + off : chunk0 + off + 4] = struct.pack("<I", 0xFFFFFF)
            break
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    r = cli("fuse", bad, "-o", tmp_path / "f.mcap")
    assert r.code == 2, r.err
    assert "bad.bag" in r.err and "--no-copy-input" in r.err and "Traceback" not in r.err
    assert not (tmp_path / "f.mcap").exists()
    r = cli("fuse", bad, "--no-copy-input", "-o", tmp_path / "g.mcap")
    assert r.code == 0, r.err


def test_fused_output_is_atomic_when_the_copy_or_the_fusion_fails(logs, cli, tmp_path, monkeypatch):
    """The input is copied on a second thread while the log is fused: an error in either
    leaves neither the output nor its temporary file."""
    import navtool.io.writers.fused_out as fo

    def broken_copy(out, rec):
        raise OSError("disk full")

    monkeypatch.setattr(fo, "copy_input", broken_copy)
    r = cli("fuse", logs["navtool"], "-o", tmp_path / "a.mcap")
    assert r.code == 2 and "disk full" in r.err and "Traceback" not in r.err
    monkeypatch.undo()
    import navtool.nav as nav

    def broken_fuse(*a, **k):
        from navtool.errors import DataError

        raise DataError("wheel: speed is 3.6x the GNSS speed")

    monkeypatch.setattr(nav, "fuse", broken_fuse)
    r = cli("fuse", logs["navtool"], "-o", tmp_path / "b.mcap")
    assert r.code == 2 and "3.6x" in r.err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("bag", ["rl_husky_test1/test1.bag", "rl_jackal_test2/test2.bag"])
def test_recorded_ros1_bags_read_the_same_through_both_paths(bag, monkeypatch):
    """Bags recorded by ROS 1's own rosbag (Header with seq, the recorder's chunking):
    the compiled chunk scan and whole-topic decoding give every stream exactly as rosbags'
    reader message by message does."""
    import dataclasses

    import navtool.io.readers.bag_read as br

    path = Path(__file__).parent / "data" / bag
    fast = read_recording(path)
    monkeypatch.setattr(br, "_fast_streams", lambda *a, **k: set())
    monkeypatch.setattr(br._LazyReader, "open_or_none", classmethod(lambda cls, *a: None))
    slow = read_recording(path)
    assert set(fast.streams()) == set(slow.streams()) and "imu" in fast.streams()
    for name, a in fast.streams().items():
        b = slow.streams()[name]
        for f in dataclasses.fields(a):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            if isinstance(va, np.ndarray):
                np.testing.assert_array_equal(va, vb, err_msg=f"{bag} {name}.{f.name}")
            else:
                assert va == vb, (bag, name, f.name)


@pytest.mark.parametrize(
    "bag, batch",
    [("rl_husky_test1/test1.bag", 1 << 16), ("rl_jackal_test2/test2.bag", 64 << 20)],
)
def test_fused_output_of_a_recorded_ros1_bag_holds_its_topics_converted(
    bag, batch, cli, tmp_path, monkeypatch
):
    """A ROS 1 bag's fused output carries the bag's own topics and types (not navtool's
    canonical ones), every message as rosbags' ``ros1_to_cdr`` converts it, streamed in
    batches of bounded size (Husky: 64 kB, one per chunk of the bag); the report finds the
    fixes on the bag's own topic (Husky: /fix)."""
    import functools

    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from navtool.io.readers import bag1_fast
    from navtool.io.readers.results import read_fused

    real = bag1_fast.iter_batches
    sizes = []

    def batches(*a, **k):
        for b in functools.partial(real, max_bytes=batch)(*a, **k):
            sizes.append(len(b))
            yield b

    monkeypatch.setattr(bag1_fast, "iter_batches", batches)
    path = Path(__file__).parent / "data" / bag
    out = tmp_path / "f.mcap"
    r = cli("fuse", path, "-o", out)
    assert r.code == 0, r.err
    ts = get_typestore(Stores.ROS2_HUMBLE)  # as rosbags-convert: ROS 1 payloads → ROS 2 CDR
    with AnyReader([path]) as rd:
        want = {
            c.topic: (
                c.msgtype,
                [(t, bytes(ts.ros1_to_cdr(d, c.msgtype))) for _, t, d in rd.messages([c])],
            )
            for c in rd.connections
        }
    with AnyReader([out]) as rd:
        got = {c.topic: c for c in rd.connections if c.topic in want}
        assert set(got) == set(want)
        assert not {"/imu", "/gnss/fix", "/wheel/twist"} & {c.topic for c in rd.connections}
        for topic, (ty, msgs) in want.items():
            assert got[topic].msgtype == ty
            pairs = [(t, bytes(d)) for _, t, d in rd.messages([got[topic]])]
            assert pairs == msgs, topic  # same log times, same CDR bytes, in order
    assert len(sizes) > 1 if batch < 1 << 20 else len(sizes) == 1  # batches end with chunks
    log = read_fused(out)
    if "husky" in bag:
        assert log.gnss is not None and len(log.gnss.t_ns) > 900
        assert log.reference_name.startswith("/fix")
    else:
        assert log.gnss is None


def test_a_ros1_bag_without_header_seq_is_fused_on_canonical_topics(cli, tmp_path):
    """A bag written with ROS 2 definitions (a Header without seq, as navtool < 0.9 wrote
    them) cannot be converted as ROS 1: its streams are written on the canonical topics."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer

    from navtool.io.codecs import ros_msgs as rm
    from navtool.io.codecs.typestore import typestore

    rec = simulate("drive", seed=2, duration_s=30, n_outages=0)
    ts = typestore()
    f = rm.MsgFactory(ts)
    src = tmp_path / "noseq.bag"
    fixes = [(t, m) for topic, _, t, m in rm.gnss_msgs(f, rec.gnss) if topic == rm.TOPIC_FIX]
    with Writer(src) as w:
        for topic, ty, items in (
            (rm.TOPIC_IMU, rm.IMU, rm.imu_msgs(f, rec.imu)),
            (rm.TOPIC_FIX, rm.NAVSATFIX, fixes),
        ):
            conn = w.add_connection(topic, ty, typestore=ts)  # ROS 2 definitions: no seq
            for t, m in items:
                w.write(conn, int(t), ts.serialize_ros1(m, ty))
    out = tmp_path / "f.mcap"
    r = cli("fuse", src, "-o", out)
    assert r.code == 0, r.err
    with AnyReader([out]) as rd:
        topics = {c.topic for c in rd.connections}
    assert {"/imu", "/gnss/fix", "/navtool/fused/odom"} <= topics


def test_written_references_need_a_known_origin(tmp_path):
    """An Odometry reference is in its own map frame: a NavSatFix made from it (and the
    navtool.origin metadata) is written only when the log's origin was known (simulator,
    metadata), not when navtool took its first GNSS fix as origin."""
    from dataclasses import replace

    from navtool.io.readers.bag_read import read_mcap_metadata

    rec = simulate("drive", seed=3, duration_s=20, n_outages=0)
    guessed = replace(rec, provenance={**rec.provenance, "origin_source": "first GNSS fix"})
    for r, known in ((rec, True), (guessed, False)):
        out = write_recording(r, tmp_path / f"{known}.mcap")
        topics = set(_payload_hashes(out))
        assert "/ground_truth/odom" in topics
        assert ("/ground_truth/fix" in topics) is known
        assert ("navtool.origin" in read_mcap_metadata(out)) is known


def test_fused_tf_goes_to_the_root_of_the_logs_own_tree(cli, tmp_path):
    """A log whose /tf has odom → base_link (wheel odometry): navtool's /tf gives map → odom
    (REP-105), so base_link keeps one parent and map → odom → base_link is the fused pose."""
    from rosbags.highlevel import AnyReader
    from scipy.spatial.transform import Rotation

    from navtool.io.codecs import ros_msgs as rm
    from navtool.io.readers.results import read_fused
    from navtool.io.recording import write_streams
    from navtool.io.writers.mcap_write import McapOut

    rec = simulate("drive", seed=4, duration_s=40, n_outages=0)
    truth = rec.references["/ground_truth/odom"]
    # the odom frame: the map turned by 30° and shifted, as a robot's odometry starts
    r_mo = Rotation.from_euler("z", 30, degrees=True)
    p_mo = np.array([5.0, -3.0, 0.0])
    src = tmp_path / "with_tf.mcap"
    with McapOut(src) as out:
        write_streams(out, rec)
        f = rm.MsgFactory(out.ts)
        for i in range(0, len(truth), 2):  # 5 Hz
            t = int(truth.t_ns[i])
            p = r_mo.inv().apply(np.asarray(truth.pos_n_m[i]) - p_mo)
            q = (r_mo.inv() * Rotation.from_quat(truth.quat_nb_xyzw[i])).as_quat()
            tr = f.T["geometry_msgs/msg/TransformStamped"](
                header=f.header(t, "odom"),
                child_frame_id="base_link",
                transform=f.T["geometry_msgs/msg/Transform"](
                    translation=f.vec3(p), rotation=f.quat(q)
                ),
            )
            out.write("/tf", rm.TFMSG, t, f.T[rm.TFMSG](transforms=[tr]))
    fused = tmp_path / "f.mcap"
    r = cli("fuse", src, "-o", fused)
    assert r.code == 0, r.err
    log = read_fused(fused)
    assert "map -> odom" in log.meta["navtool.fuse"]["tf"]
    with AnyReader([fused]) as rd:
        ours = [c for c in rd.connections if c.topic == "/tf" and "navtool" in str(c.ext)]
        ours = ours or [c for c in rd.connections if c.topic == "/tf"][-1:]
        got = [rd.deserialize(d, c.msgtype) for c, _, d in rd.messages(ours)]
    frames = {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id) for m in got}
    assert frames == {("map", "odom")}

    def pose(m):
        tf = m.transforms[0].transform
        r, q = tf.translation, tf.rotation
        stamp = m.transforms[0].header.stamp
        return (
            stamp.sec * 1_000_000_000 + stamp.nanosec,
            np.array([r.x, r.y, r.z]),
            Rotation.from_quat([q.x, q.y, q.z, q.w]),
        )

    ours = {t: (p, r) for t, p, r in map(pose, got)}
    fz = log.solutions["fused"]
    at = {int(t): i for i, t in enumerate(fz.t_ns)}
    n = 0
    for i in range(0, len(truth), 2):  # where the log has odom → base_link: exact composition
        t = int(truth.t_ns[i])
        if t not in ours or t not in at:
            continue
        p_ob = r_mo.inv().apply(np.asarray(truth.pos_n_m[i]) - p_mo)
        r_ob = r_mo.inv() * Rotation.from_quat(truth.quat_nb_xyzw[i])
        p_mo_nav, r_mo_nav = ours[t]
        k = at[t]
        np.testing.assert_allclose(p_mo_nav + r_mo_nav.apply(p_ob), fz.pos_n_m[k], atol=1e-6)
        d = (r_mo_nav * r_ob) * Rotation.from_quat(fz.quat_nb_xyzw[k]).inv()
        assert d.magnitude() < 1e-7
        n += 1
    assert n > 100


@pytest.mark.parametrize("name", ["navtool", "mcap-lz4", "mcap-none", "rosbag2-mcap"])
def test_mcap_chunks_read_through_their_message_indexes_as_by_the_record_scan(
    logs, name, monkeypatch
):
    """Chunks with message indexes are read through them (numpy, no compiled kernel to set up:
    the report's reading); the payloads and log times are exactly those of the record scan."""
    from mcap.reader import make_reader

    import navtool.io.readers.mcap_fast as mf
    from navtool.io.readers.containers import files

    path = logs[name]
    if path.is_dir():  # a rosbag2 directory: its MCAP file
        path = next(f for f in files(path) if f.suffix == ".mcap")
    with open(path, "rb") as f:
        s = make_reader(f).get_summary()
    assert all(ci.message_index_offsets for ci in s.chunk_indexes)
    types = {c.topic: s.schemas[c.schema_id].name for c in s.channels.values()}
    calls = []
    real = mf._indexed
    monkeypatch.setattr(mf, "_indexed", lambda *a: calls.append(1) or real(*a))
    indexed = mf.read_fast(path, types)
    monkeypatch.setattr(mf, "_indexed", lambda *a: None)
    scanned = mf.read_fast(path, types)
    assert calls and set(indexed) == set(scanned) and len(indexed) >= 5
    for topic, (t, pl) in scanned.items():
        ti, pi = indexed[topic]
        np.testing.assert_array_equal(ti, t, err_msg=topic)
        assert pi.items() == pl.items(), topic


def test_tf_chain_of_a_ros1_bag_through_static_and_dynamic_links(tmp_path):
    """A ROS 1 bag (Header with seq) whose base_link hangs from odom through a static
    base_footprint, beside another publisher on /tf: the chain composes both links,
    interpolates the dynamic one between its stamps and holds it beyond its ends."""
    from rosbags.rosbag1 import Writer
    from scipy.spatial.transform import Rotation

    from navtool.io.codecs.typestore import typestore
    from navtool.io.readers.tf_tree import chain_to
    from navtool.io.writers.bag1 import _ros1_store

    ts = _ros1_store(typestore())
    T = ts.types

    def tf(t, parent, child, xyz, q):
        h = T["std_msgs/msg/Header"](
            seq=0,
            stamp=T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9),
            frame_id=parent,
        )
        tr = T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=xyz[0], y=xyz[1], z=xyz[2]),
            rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        m = T["tf2_msgs/msg/TFMessage"](
            transforms=[T["geometry_msgs/msg/TransformStamped"](h, child, tr)]
        )
        return ts.serialize_ros1(m, "tf2_msgs/msg/TFMessage")

    q_yaw = Rotation.from_euler("z", 90, degrees=True).as_quat()
    bag = tmp_path / "tf.bag"
    with Writer(bag) as w:
        dyn = w.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=ts)
        static = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        w.write(static, 10**9, tf(10**9, "base_footprint", "base_link", (0, 0, 0.1), q_yaw))
        for i in range(20):
            t = 10**9 + i * 10**8
            w.write(dyn, t, tf(t, "odom", "base_footprint", (float(i), 0, 0), (0, 0, 0, 1)))
            # another publisher on /tf (messages of other lengths: decoded one by one)
            w.write(dyn, t + 1, tf(t, "base_link", "camera_optical", (1, 0, 0), (0, 0, 0, 1)))
    root, pose = chain_to(bag)
    assert root == "odom"
    p, r = pose(np.array([1_050_000_000, 2_000_000_000, 9 * 10**9]))
    np.testing.assert_allclose(p, [[0.5, 0, 0.1], [10, 0, 0.1], [19, 0, 0.1]], atol=1e-12)
    np.testing.assert_allclose(r.as_euler("xyz", degrees=True)[:, 2], 90.0, atol=1e-9)
    assert chain_to(bag, "odom") is None  # odom hangs from nothing


@pytest.fixture(scope="module")
def compressed_bags(logs, tmp_path_factory):
    """The drive as rosbag2 bags recorded compressed (``ros2 bag record --compression-mode
    file|message --compression-format zstd``), written by rosbags' rosbag2 writer."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

    from navtool.io.codecs.typestore import typestore
    from navtool.io.writers.convert import _messages

    d = tmp_path_factory.mktemp("compressed")
    ts = typestore()
    out = {}
    for storage, plugin in (("db3", StoragePlugin.SQLITE3), ("mcap", StoragePlugin.MCAP)):
        for mode in ("file", "message"):
            dst = d / f"{storage}_{mode}"
            w = Writer(dst, version=8, storage_plugin=plugin)
            w.set_compression(getattr(CompressionMode, mode.upper()), CompressionFormat.ZSTD)
            conns = {}
            with w:
                for topic, ty, _, t, data in _messages(logs["navtool"]):
                    if topic not in conns:
                        conns[topic] = w.add_connection(topic, ty, typestore=ts)
                    w.write(conns[topic], t, data)
            out[f"{storage}-{mode}"] = dst
    return out


@pytest.mark.parametrize("name", ["db3-file", "db3-message", "mcap-file", "mcap-message"])
def test_compressed_rosbag2_reads_and_copies_like_the_plain_one(
    logs, compressed_bags, name, cli, tmp_path
):
    """A compressed bag: the same arrays as the plain log through the bulk path, and the
    fused output carries its messages decompressed (CDR, as ros2 bag play gives them), not
    the zstd frames; the bag itself is left as it was."""
    import navtool.io.readers.bag_read as br

    bag = compressed_bags[name]
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in bag.iterdir()}
    ref = _arrays(read_recording(logs["navtool"]))
    calls = []
    fast = br._fast_streams

    def spy(*a, **k):
        done = fast(*a, **k)
        calls.append(done)
        return done

    br._fast_streams = spy
    try:
        got = _arrays(read_recording(bag))
    finally:
        br._fast_streams = fast
    assert calls and {"/imu", "/wheel/ackermann"} <= calls[0]  # the bulk path read them
    for k in ref:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=f"{name} {k}")
    out = tmp_path / "f.mcap"
    r = cli("fuse", bag, "-o", out)
    assert r.code == 0, r.err
    src = _payload_hashes(logs["navtool"])
    assert {k: v for k, v in _payload_hashes(out).items() if k in src} == src
    assert {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in bag.iterdir()} == before


def test_damaged_compressed_bags_fail_in_one_line(compressed_bags, cli, tmp_path):
    """A file-compressed bag with bytes changed inside its zstd frame, and a
    message-compressed one with a broken frame: exit 2 with one line naming the bag, no
    traceback, nothing left in the temp dir. One cut short: what its frame holds is read
    (its sqlite file cut short: the intact pages), said."""
    import shutil
    import sqlite3
    import tempfile

    cut = tmp_path / "cut"
    shutil.copytree(compressed_bags["db3-file"], cut)
    z = next(cut.glob("*.zstd"))
    z.write_bytes(z.read_bytes()[: z.stat().st_size // 2])
    flipped = tmp_path / "flipped"
    shutil.copytree(compressed_bags["mcap-file"], flipped)
    z = next(flipped.glob("*.zstd"))
    data = bytearray(z.read_bytes())
    data[len(data) // 2 : len(data) // 2 + 8] = bytes(8)
    z.write_bytes(bytes(data))
    broken = tmp_path / "broken"
    shutil.copytree(compressed_bags["db3-message"], broken)
    con = sqlite3.connect(next(broken.glob("*.db3")))
    con.execute("UPDATE messages SET data = x'28b52ffd00112233' WHERE id % 100 = 5")
    con.commit()
    con.close()
    before = set(Path(tempfile.gettempdir()).glob("navtool-bag-*"))
    r = cli("fuse", cut, "-o", tmp_path / "out.mcap")
    assert r.code == 0, r.err
    assert "cut: a rosbag2 bag (its files read as one) cut short or damaged" in r.err
    assert "Traceback" not in r.err and "tf, parent" not in r.err
    (tmp_path / "out.mcap").unlink()
    for bag in (flipped, broken):
        r = cli("fuse", bag, "-o", tmp_path / "out.mcap")
        assert r.code == 2, (bag, r.err)
        lines = [ln for ln in r.err.strip().splitlines() if ln.startswith("navtool: error")]
        assert len(lines) == 1 and str(bag) in lines[0] and "Traceback" not in r.err
        assert not (tmp_path / "out.mcap").exists()
    from navtool.io.readers import compressed

    if compressed._tmp is not None:  # the run's unpacked files go with it (here: at exit)
        compressed._tmp.cleanup()
        compressed._tmp, compressed._unpacked = None, {}
    assert set(Path(tempfile.gettempdir()).glob("navtool-bag-*")) <= before


def test_message_indexes_that_do_not_fit_the_records_are_not_trusted(logs):
    """A chunk's message index pointing at something other than that channel's message
    records (damaged, or another writer's bug) is refused (None: the records are scanned)."""
    import zstandard
    from mcap.reader import make_reader

    import navtool.io.readers.mcap_fast as mf

    with open(logs["mcap-none"], "rb") as f:
        ci = make_reader(f).get_summary().chunk_indexes[0]
        buf = np.frombuffer(mf.chunk_data(f, ci, zstandard.ZstdDecompressor()), np.uint8)
        want = {c: "" for c in ci.message_index_offsets}
        good = mf._indexed(f, ci, want, buf)
        assert good and all(len(v[0]) for v in good.values())
        c, (lt, off, ln) = next(iter(good.items()))
        first = int(off[0]) - 31  # that channel's first message record
        for damage in ("opcode", "channel", "length", "short"):
            b = buf.copy()
            if damage == "opcode":
                b[first] = 0x06
            elif damage == "channel":
                b[first + 9] ^= 0xFF
            elif damage == "length":
                b[first + 1 : first + 9] = 0xFF  # a record running past the chunk
            else:
                b = b[: first + 20]
            assert mf._indexed(f, ci, want, b) is None, damage


@pytest.mark.parametrize("name", ["navtool", "rosbag2-mcap", "mcap-lz4", "ros1"])
def test_ingest_of_an_indexed_input_does_not_load_numba(logs, name, tmp_path):
    """Reading an indexed MCAP (a file or a rosbag2 directory of them) or a closed ROS 1 bag
    and writing the canonical MCAP need no compiled kernel: a fresh interpreter ingests
    without importing
    numba (~0.5 s of import and target set-up), nor rosbags' generic reader (the topics come
    from the files' summaries: ~0.15 s), and the file reads back with mcap's reader."""
    import subprocess
    import sys

    from mcap.reader import make_reader

    out = tmp_path / "out.mcap"
    code = (
        "import sys\n"
        "from navtool.io import read_recording, write_recording\n"
        f"write_recording(read_recording({str(logs[name])!r}), {str(out)!r})\n"
        "print('numba' in sys.modules, 'rosbags.highlevel' in sys.modules)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "False False"

    def imu_count(path):
        with open(path, "rb") as f:
            return sum(1 for _ in make_reader(f).iter_messages(topics=["/imu"]))

    assert imu_count(out) == imu_count(logs["navtool"]) > 1000


def _index_data_records(data: bytes):
    """(header offset, header length, data offset, data length) of a ROS 1 bag's index-data
    records (op 4): the header starts after its uint32 length."""
    from navtool.io.readers import bag1_fast

    out = []
    for h, d0, dl in bag1_fast._records(data, 13):
        if bag1_fast.fields(h).get("op") == b"\x04":
            out.append((d0 - 4 - len(h), len(h), d0, dl))
    return out


@pytest.mark.parametrize("bag", ["rl_husky_test1/test1.bag", "rl_jackal_test2/test2.bag", "sim"])
def test_ros1_chunks_read_through_their_index_as_by_the_record_scan(bag, logs, monkeypatch):
    """A ROS 1 chunk's messages gathered through its index-data records (numpy) are the
    record scan's (compiled), message for message, on bags recorded by ROS 1's rosbag and on
    rosbags' writer; the scan is not even imported for a closed bag."""
    import sys

    from navtool.io.readers import bag1_fast

    path = logs["ros1"] if bag == "sim" else Path(__file__).parent / "data" / bag
    topics = {t: ty for t, ty, _ in bag1_fast.connections(path).values()}
    indexed = bag1_fast.read_fast(path, topics)
    monkeypatch.setattr(bag1_fast, "_indexed", lambda *a: None)
    scanned = bag1_fast.read_fast(path, topics)
    assert "navtool.io.readers.bag1_scan" in sys.modules
    assert indexed.keys() == scanned.keys() and len(indexed) >= 2
    for topic, (t, pl) in indexed.items():
        np.testing.assert_array_equal(t, scanned[topic][0])
        assert [bytes(x) for x in pl.items()] == [bytes(x) for x in scanned[topic][1].items()]


@pytest.mark.parametrize("damage", ["offset", "time", "count", "conn", "past-end"])
def test_ros1_index_data_that_do_not_fit_the_records_are_not_trusted(damage, tmp_path):
    """A damaged index-data record (an entry's offset or time changed, its count or
    connection not the chunk-info record's, an offset past the chunk) is refused for its chunk,
    which is scanned instead: the same messages as from the undamaged bag, no exception."""
    import struct

    from navtool.io.readers import bag1_fast

    src = Path(__file__).parent / "data" / "rl_jackal_test2" / "test2.bag"
    topics = {t: ty for t, ty, _ in bag1_fast.connections(src).values()}
    want = bag1_fast.read_fast(src, topics)
    data = bytearray(src.read_bytes())
    h0, hl, d0, dl = _index_data_records(bytes(data))[1]
    head = bag1_fast.fields(bytes(data[h0 : h0 + hl]))
    at = {k: bytes(data[h0 : h0 + hl]).find(k.encode() + b"=") + len(k) + 1 for k in head}
    entry = d0 + 12 * (dl // 24)  # an entry in the middle: sec, nsec, offset (u32 each)
    if damage == "offset":
        data[entry + 8 : entry + 12] = struct.pack(
            "<I", struct.unpack_from("<I", data, entry + 8)[0] + 1
        )
    elif damage == "time":
        data[entry + 4] ^= 0x01
    elif damage == "count":
        data[h0 + at["count"]] ^= 0x01
    elif damage == "conn":
        data[h0 + at["conn"]] ^= 0x07
    else:
        data[entry + 8 : entry + 12] = struct.pack("<I", 0xFFFFFF00)
    bad = tmp_path / "bad.bag"
    bad.write_bytes(bytes(data))
    refused = []
    real = bag1_fast._indexed
    monkeypatch = pytest.MonkeyPatch()
    monkeypatch.setattr(bag1_fast, "_indexed", lambda *a: refused.append(r := real(*a)) or r)
    try:
        got = bag1_fast.read_fast(bad, topics)
    finally:
        monkeypatch.undo()
    assert refused.count(None) == 1, damage  # that chunk only
    assert got.keys() == want.keys()
    for topic, (t, pl) in want.items():
        np.testing.assert_array_equal(got[topic][0], t)
        assert [bytes(x) for x in got[topic][1].items()] == [bytes(x) for x in pl.items()]


@pytest.mark.parametrize("compression", ["none", "lz4"])
@pytest.mark.parametrize("path", ["index", "scan"])
def test_ros1_topic_of_several_connections_reads_every_message(
    compression, path, tmp_path, monkeypatch
):
    """rosbag records a connection per publisher: a topic published by two nodes (/tf, a
    restarted driver) has two connections in the same chunks. Every message of both is read,
    in time order, as rosbags' reader gives them (an earlier reader kept one connection's
    messages per chunk: half of them here)."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    from navtool.io.readers import bag1_fast

    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    bag = tmp_path / "two.bag"
    w = Writer(bag)
    if compression == "lz4":
        w.set_compression(Writer.CompressionFormat.LZ4)
    with w:
        conns = [
            w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts, callerid=c)
            for c in ("/a", "/b")
        ]
        for i in range(3000):
            t = 1_000_000_000 + i * 10_000_000
            head = T["std_msgs/msg/Header"](i, T["builtin_interfaces/msg/Time"](1, i), "imu")
            v = T["geometry_msgs/msg/Vector3"]
            m = T["sensor_msgs/msg/Imu"](
                head, T["geometry_msgs/msg/Quaternion"](0, 0, 0, 1), np.zeros(9),
                v(0, 0, 1e-3 * i), np.zeros(9), v(0, 0, 9.81), np.zeros(9),
            )  # fmt: skip
            w.write(conns[i % 2], t, ts.serialize_ros1(m, "sensor_msgs/msg/Imu"))
    if path == "scan":
        monkeypatch.setattr(bag1_fast, "_indexed", lambda *a: None)
    t, pl = bag1_fast.read_fast(bag, {"/imu": "sensor_msgs/msg/Imu"})["/imu"]
    with AnyReader([bag]) as r:
        want = [(c.topic, ti, bytes(raw)) for c, ti, raw in r.messages()]
    assert len(t) == len(want) == 3000
    assert t.tolist() == [ti for _, ti, _ in want]
    assert [bytes(x) for x in pl.items()] == [raw for _, _, raw in want]
    assert len(read_recording(bag).imu) == 3000


@pytest.mark.parametrize("indexed", [True, False])
def test_mcap_topic_of_several_channels_reads_every_message(logs, indexed, tmp_path):
    """An MCAP writer may give one topic several channels (one per publisher, as a ROS 1
    bag's connections become): every message of all of them is read, in log-time order, as
    mcap's own reader orders them — through the message indexes and the record scan."""
    from mcap.reader import make_reader
    from mcap.writer import IndexType, Writer

    with open(logs["navtool"], "rb") as f:
        r = make_reader(f)
        summ = r.get_summary()
        ch = next(c for c in summ.channels.values() if c.topic == "/imu")
        schema = summ.schemas[ch.schema_id]
        src = [(m.log_time, m.data) for _, _, m in r.iter_messages(topics=["/imu"])]
    out = tmp_path / "two.mcap"
    with open(out, "wb") as f:
        # without message indexes (chunk indexes only) the chunks' records are scanned
        index = IndexType.ALL if indexed else IndexType.CHUNK
        w = Writer(f, use_chunking=True, chunk_size=64 << 10, index_types=index)
        w.start(profile="ros2", library="test")
        sid = w.register_schema(schema.name, schema.encoding, schema.data)
        cids = [w.register_channel("/imu", "cdr", sid, metadata={"pub": p}) for p in "ab"]
        for i, (t, data) in enumerate(src):
            w.add_message(cids[i % 2], log_time=t, data=data, publish_time=t)
        w.finish()
    import navtool.io.readers.mcap_fast as mf

    with open(out, "rb") as f:
        summ = make_reader(f).get_summary()
        assert bool(summ.chunk_indexes[0].message_index_offsets) == indexed

    t, pl = mf.read_fast(out, {"/imu": schema.name})["/imu"]
    with open(out, "rb") as f:
        want = [(m.log_time, m.data) for _, _, m in make_reader(f).iter_messages(topics=["/imu"])]
    assert len(t) == len(src) > 1000
    assert t.tolist() == [x for x, _ in want]
    assert [bytes(x) for x in pl.items()] == [bytes(d) for _, d in want]
    np.testing.assert_array_equal(
        read_recording(out).imu.accel_b_mps2, read_recording(logs["navtool"]).imu.accel_b_mps2
    )


def _json_mcap(path, rec, imu_schema: str = "acme.ImuSample"):
    """An MCAP as a non-ROS logger writes one (profile "", JSON messages with jsonschema
    schemas, written with the mcap library's own writer): the GNSS as Foxglove's
    LocationFix, the IMU in a custom schema with ROS-like fields and a Foxglove timestamp."""
    import json

    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        s_imu = w.register_schema(name=imu_schema, encoding="jsonschema", data=b"{}")
        s_fix = w.register_schema(name="foxglove.LocationFix", encoding="jsonschema", data=b"{}")
        c_imu = w.register_channel(topic="/imu", message_encoding="json", schema_id=s_imu)
        c_fix = w.register_channel(topic="/gps", message_encoding="json", schema_id=s_fix)
        for t, a, g in zip(rec.imu.t_ns, rec.imu.accel_b_mps2, rec.imu.gyro_b_rps):
            m = {
                "timestamp": {"sec": int(t) // 10**9, "nsec": int(t) % 10**9},
                "linear_acceleration": dict(zip("xyz", map(float, a))),
                "angular_velocity": dict(zip("xyz", map(float, g))),
            }
            w.add_message(c_imu, log_time=int(t), publish_time=int(t), data=json.dumps(m).encode())
        g = rec.gnss
        for i in range(len(g)):
            t = int(g.t_ns[i]) + 50_000_000  # logged 50 ms after the fix: the stamp counts
            c = np.asarray(g.pos_cov_m2[i]).ravel().tolist()
            m = {
                "timestamp": {"sec": int(g.t_ns[i]) // 10**9, "nsec": int(g.t_ns[i]) % 10**9},
                "latitude": float(g.lat_deg[i]), "longitude": float(g.lon_deg[i]),
                "altitude": float(g.alt_m[i]), "position_covariance": c,
                "position_covariance_type": 3,
            }  # fmt: skip
            w.add_message(c_fix, log_time=t, publish_time=t, data=json.dumps(m).encode())
        w.finish()


def _fuse_with_imu_fields(cli, rec, src, mapping, out):
    """Fuse ``src`` with the IMU topic /imu mapped by field paths (ROS-like names and a
    Foxglove timestamp); the fused path against the simulator's truth (< 1.5 m RMS, the ENU
    origins' offset — the first fix vs the simulator's — removed). Returns the output."""
    from navtool.io.readers.results import read_fused

    mapping.write_text(
        '[topics]\nimu = "/imu"\n[fields.imu]\naccel = "linear_acceleration"\n'
        'gyro = "angular_velocity"\nstamp = "timestamp"\n'
    )
    res = cli("fuse", src, "-m", mapping, "-o", out)
    assert res.code == 0, res.err
    sol = read_fused(out).solutions["fused"]
    gt = rec.references["/ground_truth/odom"]
    ref = np.stack([np.interp(sol.t_ns, gt.t_ns, gt.pos_n_m[:, i]) for i in range(2)], 1)
    e = sol.pos_n_m[:, :2] - ref
    e -= np.median(e, axis=0)
    assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 1.5
    return out


def test_json_mcap_of_a_non_ros_logger(tmp_path, cli):
    """JSON channels of an MCAP written by other tools (Foxglove's schemas, a custom one):
    'topics: none' before. Foxglove's LocationFix reads as GNSS by its schema name, on its own
    timestamp (not the log time); a custom IMU schema by its sensor_msgs/Imu field names, or
    with a [fields.imu] mapping; fused as the simulated log; the output copies the JSON
    channels as they are."""

    rec = simulate("drive", seed=2, duration_s=60, n_outages=0)
    src = tmp_path / "logger.mcap"
    _json_mcap(src, rec)
    r = read_recording(src)
    assert len(r.gnss) == len(rec.gnss)
    np.testing.assert_array_equal(r.gnss.t_ns, rec.gnss.t_ns)
    # the custom IMU schema has sensor_msgs/Imu's field names: taken by them, said
    np.testing.assert_allclose(r.imu.accel_b_mps2, rec.imu.accel_b_mps2)
    np.testing.assert_array_equal(r.imu.t_ns, rec.imu.t_ns)
    assert any("read as IMU by its fields' names" in n for n in r.provenance.get("notes", []))
    np.testing.assert_allclose(r.gnss.pos_cov_m2, rec.gnss.pos_cov_m2)
    m = tmp_path / "m.toml"
    out = _fuse_with_imu_fields(cli, rec, src, m, tmp_path / "f.mcap")
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        enc = {c.topic: c.message_encoding for c in make_reader(f).get_summary().channels.values()}
    assert enc["/imu"] == "json" and enc["/gps"] == "json"
    # a field path the JSON messages do not have: named, with the fields they do have
    m.write_text('[topics]\nimu = "/imu"\n[fields.imu]\naccel = "acc"\ngyro = "angular_velocity"\n')
    res = cli("info", src, "-m", m)
    assert res.code == 2 and "'acc' not found" in res.err and "linear_acceleration" in res.err


def _imu_proto_class():
    """A custom protobuf IMU message (acme.Imu: a Timestamp and two foxglove.Vector3), built
    from a descriptor as a team's .proto would compile to."""
    from foxglove_schemas_protobuf import Vector3_pb2  # noqa: F401 - registers foxglove.Vector3
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

    fdp = descriptor_pb2.FileDescriptorProto(
        name="acme/Imu.proto", package="acme",
        dependency=["google/protobuf/timestamp.proto", "foxglove/Vector3.proto"],
    )  # fmt: skip
    m = fdp.message_type.add(name="Imu")
    for i, (fname, tname) in enumerate(
        [
            ("timestamp", ".google.protobuf.Timestamp"),
            ("linear_acceleration", ".foxglove.Vector3"),
            ("angular_velocity", ".foxglove.Vector3"),
        ],
        start=1,
    ):
        m.field.add(name=fname, number=i, type=11, label=1, type_name=tname)
    pool = descriptor_pool.Default()
    assert timestamp_pb2 is not None
    try:
        fd = pool.Add(fdp)
    except TypeError:  # already added by an earlier test run in this process
        fd = pool.FindFileByName("acme/Imu.proto")
    if not hasattr(fd, "message_types_by_name"):
        fd = pool.FindFileByName("acme/Imu.proto")
    return message_factory.GetMessageClass(fd.message_types_by_name["Imu"])


def test_protobuf_mcap_of_a_foxglove_sdk_logger(tmp_path, cli):
    """Protobuf channels (Foxglove's SDK: foxglove.LocationFix, a team's own IMU message),
    decoded from the file's descriptors (mcap-protobuf-support, navtool[protobuf]), written
    with the mcap library's protobuf writer: GNSS by the schema's name, the IMU through a
    field mapping, fused as the simulated log."""
    pytest.importorskip("mcap_protobuf")
    pytest.importorskip("foxglove_schemas_protobuf")
    from foxglove_schemas_protobuf.LocationFix_pb2 import LocationFix
    from mcap_protobuf.writer import Writer

    Imu = _imu_proto_class()
    rec = simulate("drive", seed=2, duration_s=60, n_outages=0)
    src = tmp_path / "sdk.mcap"
    with open(src, "wb") as f, Writer(f) as w:
        for t, a, g in zip(rec.imu.t_ns, rec.imu.accel_b_mps2, rec.imu.gyro_b_rps):
            m = Imu()
            m.timestamp.FromNanoseconds(int(t))
            m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = map(
                float, a
            )
            m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, g)
            w.write_message("/imu", m, log_time=int(t), publish_time=int(t))
        fx = rec.gnss
        for i in range(len(fx)):
            m = LocationFix(
                latitude=float(fx.lat_deg[i]), longitude=float(fx.lon_deg[i]),
                altitude=float(fx.alt_m[i]),
                position_covariance=np.asarray(fx.pos_cov_m2[i]).ravel().tolist(),
                position_covariance_type=3,
            )  # fmt: skip
            m.timestamp.FromNanoseconds(int(fx.t_ns[i]))
            t = int(fx.t_ns[i]) + 30_000_000
            w.write_message("/gps", m, log_time=t, publish_time=t)
    r = read_recording(src)
    np.testing.assert_array_equal(r.gnss.t_ns, rec.gnss.t_ns)  # its own timestamp
    np.testing.assert_allclose(r.gnss.lat_deg, rec.gnss.lat_deg)
    np.testing.assert_allclose(r.imu.gyro_b_rps, rec.imu.gyro_b_rps)  # by its field names
    _fuse_with_imu_fields(cli, rec, src, tmp_path / "m.toml", tmp_path / "f.mcap")
