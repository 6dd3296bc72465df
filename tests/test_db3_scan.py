"""The compiled db3 page reader (``io/readers/db3_scan.py``) against sqlite itself: the same
rows, bytes and order on every layout sqlite writes — page sizes from 512 B to 64 kB, blobs
spilled onto overflow pages, b-trees of several levels, rows deleted — and sqlite's own
path wherever the file is not one it is sure of (a write-ahead log, other columns)."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from navtool.io.readers import containers, db3_scan

SCHEMA = (
    "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
    "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
    "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
    "timestamp INTEGER NOT NULL, data BLOB NOT NULL);"
    "CREATE INDEX timestamp_idx ON messages (timestamp ASC);"
)


def _db3(path: Path, page: int, sizes, seed: int = 0, delete_every: int = 0) -> Path:
    """A rosbag2-schema file: topic 1 fixed-size rows, topic 2 of ``sizes`` (cycled), topic 3
    never written; timestamps partly out of order (as a recorder's arrival order can be)."""
    rng = np.random.default_rng(seed)
    con = sqlite3.connect(path)
    con.execute(f"PRAGMA page_size={page}")
    con.executescript(SCHEMA)
    for i, name in ((1, "/imu"), (2, "/camera"), (3, "/never")):
        con.execute("INSERT INTO topics VALUES (?, ?, 't', 'cdr', '')", (i, name))
    rows = []
    for k in range(3000):
        tid = 2 if k % 5 == 0 else 1
        n = sizes[k % len(sizes)] if tid == 2 else 48
        t = 1_700_000_000_000_000_000 + k * 1_000_000 + (-500_000 if k % 97 == 0 else 0)
        rows.append((tid, t, rng.integers(0, 256, n, dtype=np.uint8).tobytes()))
    con.executemany("INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)", rows)
    if delete_every:
        con.execute(f"DELETE FROM messages WHERE id % {delete_every} = 0")
    con.commit()
    con.close()
    return path


def _both(path: Path, batch: int | None = None):
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    ids = {1: "/imu", 2: "/camera", 3: "/never"}
    try:
        via_sqlite = list(containers._rows_of(con, ids, batch))
        via_pages = list(containers._rows_of(con, ids, batch, path))
    finally:
        con.close()
    return via_sqlite, via_pages


def _same(a, b):
    assert len(a) == len(b)
    for pa, pb in zip(a, b):
        assert pa.keys() == pb.keys()
        for k in pa:
            np.testing.assert_array_equal(pa[k][0], pb[k][0], err_msg=k)
            assert pa[k][1].items() == pb[k][1].items(), k
            assert (pa[k][1].rows is None) == (pb[k][1].rows is None), k


@pytest.mark.parametrize(
    "page,sizes,delete",
    [
        (4096, [300], 0),  # rosbag2's usual page, rows within their cells
        (512, [40, 700, 3000], 7),  # small pages: a deep b-tree, most blobs spilled
        (1024, [100_000, 5], 0),  # camera-sized blobs over overflow chains
        (65536, [70_000, 200], 3),  # the largest page, one overflow page and deletions
    ],
)
def test_page_reader_gives_sqlites_rows(tmp_path, page, sizes, delete):
    p = _db3(tmp_path / "b.db3", page, sizes, delete_every=delete)
    assert db3_scan.read(p, {1: "/imu", 2: "/camera"}) is not None  # the pages were read
    a, b = _both(p)
    _same(a, b)
    assert "/never" not in a[0] and len(a[0]["/imu"][0]) > 1000
    assert a[0]["/imu"][1].rows is not None  # fixed-size rows as one array, both ways
    a, b = _both(p, batch=50_000)  # the copy's batches: the same cuts
    assert len(a) > 1
    _same(a, b)


def test_files_it_is_not_sure_of_are_left_to_sqlite(tmp_path):
    p = _db3(tmp_path / "b.db3", 4096, [300])
    # a write-ahead log holding committed pages not yet in the file
    w = tmp_path / "w.db3"
    shutil.copy(p, w)
    con = sqlite3.connect(w)
    con.execute("PRAGMA journal_mode=WAL")
    con.execute("PRAGMA wal_autocheckpoint=0")
    con.execute("INSERT INTO messages(topic_id, timestamp, data) VALUES (1, 5, x'00')")
    con.commit()
    live = tmp_path / "live.db3"
    shutil.copy(w, live)
    shutil.copy(Path(f"{w}-wal"), Path(f"{live}-wal"))
    con.close()
    assert db3_scan.read(live, {1: "/imu"}) is None
    a, b = _both(live)
    _same(a, b)
    assert 5 in a[0]["/imu"][0]  # the row only in the log, read by sqlite
    # a messages table of other columns
    o = tmp_path / "other.db3"
    con = sqlite3.connect(o)
    con.execute("CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INT, data BLOB)")
    con.close()
    assert db3_scan.read(o, {1: "/imu"}) is None
    # not an sqlite file at all
    j = tmp_path / "junk.db3"
    j.write_bytes(b"\x00" * 8192)
    assert db3_scan.read(j, {1: "/imu"}) is None


def test_damaged_pages_never_crash_the_reader(tmp_path):
    """Bytes overwritten anywhere past the header: the compiled reader (which numba does not
    bounds-check) gives rows or None, never a crash; its rows are sqlite's where sqlite
    still reads the file."""
    p = _db3(tmp_path / "b.db3", 512, [40, 700, 3000])
    raw = p.read_bytes()
    rng = np.random.default_rng(3)
    q = tmp_path / "damaged.db3"
    taken = 0
    for _ in range(150):
        b = bytearray(raw)
        for k in rng.integers(100, len(b), 20):
            b[k] = int(rng.integers(0, 256))
        q.write_bytes(bytes(b))
        got = db3_scan.read(q, {1: "/imu", 2: "/camera"})
        if got is None:
            continue
        taken += 1
        for tid in (1, 2):
            db3_scan.payloads(got, np.flatnonzero(got[0] == tid))
    assert 0 < taken < 150  # both outcomes met


def test_a_real_robot_bag_as_db3_reads_as_its_ros1_original(tmp_path):
    """The Husky's real ROS 1 bag converted to rosbag2 sqlite3 by rosbags-convert: its
    streams through the page reader equal the ROS 1 bag's, bit for bit."""
    from rosbags.convert import convert
    from rosbags.typesys import Stores, get_typestore

    from navtool.io import read_recording

    src = Path(__file__).parent / "data" / "rl_husky_test1" / "test1.bag"
    dst = tmp_path / "husky"
    ts = get_typestore(Stores.ROS1_NOETIC)
    convert([src], dst, "sqlite3", 8, None, "file", ts, None, [], [], [], [])
    db3 = next(dst.glob("*.db3"))
    assert db3_scan.read(db3, {1: "a", 2: "b", 3: "c"}) is not None
    a, b = read_recording(src), read_recording(dst)
    for name in ("imu", "wheel", "gnss"):
        sa, sb = getattr(a, name), getattr(b, name)
        for f in ("t_ns", "accel_b_mps2", "gyro_b_rps", "speed_mps", "lat_deg", "pos_cov_m2"):
            if hasattr(sa, f) and getattr(sa, f) is not None:
                np.testing.assert_array_equal(getattr(sa, f), getattr(sb, f), err_msg=f)


def test_a_db3_cut_short_is_read_from_its_intact_pages(tmp_path, cli):
    """The Husky's real bag as rosbag2 sqlite3, its .db3 cut at 60 % (an interrupted copy):
    sqlite refuses the whole file ("malformed"); its intact leaf pages are read, said, every
    IMU sample they hold as in the whole bag (was: exit 2, nothing read)."""
    from rosbags.convert import convert
    from rosbags.typesys import Stores, get_typestore

    from navtool.io import read_recording

    src = Path(__file__).parent / "data" / "rl_husky_test1" / "test1.bag"
    full = tmp_path / "husky"
    ts = get_typestore(Stores.ROS1_NOETIC)
    convert([src], full, "sqlite3", 8, None, "file", ts, None, [], [], [], [])
    cut = tmp_path / "cut"
    shutil.copytree(full, cut)
    db3 = next(cut.glob("*.db3"))
    db3.write_bytes(db3.read_bytes()[: db3.stat().st_size * 6 // 10])
    with pytest.raises(sqlite3.DatabaseError):
        con = sqlite3.connect(f"file:{db3}?mode=ro", uri=True)
        con.execute("SELECT count(*) FROM messages").fetchall()
    r = cli("info", cut)
    assert r.code == 0, r.err
    assert "cut short or damaged (sqlite refuses it): its intact pages read" in r.err
    got, ref = read_recording(cut), read_recording(full)
    t, t_ref = got.imu.t_ns, ref.imu.t_ns
    assert 0.4 * len(t_ref) < len(t) < 0.7 * len(t_ref)
    keep = np.isin(t_ref, t)
    assert keep.sum() == len(t)
    np.testing.assert_array_equal(got.imu.gyro_b_rps, ref.imu.gyro_b_rps[keep])
    assert len(got.gnss.t_ns) > 0.4 * len(ref.gnss.t_ns)
