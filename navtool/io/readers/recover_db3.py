"""A rosbag2 sqlite3 file (``.db3``) cut short (an interrupted copy) or with a damaged page:
sqlite refuses it whole ("database disk image is malformed"). Its intact table leaf pages are
read by the page reader of ``db3_scan`` (SQLite file format, https://www.sqlite.org/
fileformat2.html, sections 1.6 "B-tree Pages" and 2.1 "Record Format"), its topics table by
sqlite itself from a copy padded to the page count its header declares, and the rows are
written into a new file with rosbag2's tables (``navtool.io.readers.recover``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from navtool.io.readers.recover import Recovered, _Tally

# rosbag2's tables (every distro has these two; newer ones add schema and definitions)
_DB3_TABLES = (
    "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
    "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL)",
    "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
    "timestamp INTEGER NOT NULL, data BLOB NOT NULL)",
)


def db3_copy(sources: list[Path], out: Path, skip: bool = False, progress=None) -> Recovered | None:
    """The rows of rosbag2 sqlite3 files that sqlite refuses (cut short, a damaged page):
    topics from each file's copy padded to its declared page count, messages from every
    table leaf page that parses as a messages row page (``db3_scan._cells``), blobs spilled
    onto overflow pages kept where those pages are intact; into one new file."""
    import sqlite3

    dst = sqlite3.connect(out)
    try:
        for q in _DB3_TABLES:
            dst.execute(q)
        ids: dict[tuple[str, str], int] = {}  # (name, type) → the new file's topic id
        tally, lost = _Tally(progress), 0
        for source in sources:
            got = _db3_rows(source, out.parent / "padded.db3")
            if got is None:
                continue
            topics, rows, dropped = got
            lost += dropped
            remap = {}
            for tid, name, ty, fmt, qos in topics:
                k = (name, ty)
                if k not in ids:
                    ids[k] = len(ids) + 1
                    dst.execute(
                        "INSERT INTO topics VALUES (?, ?, ?, ?, ?)", (ids[k], name, ty, fmt, qos)
                    )
                remap[tid] = ids[k]
            for tid, stamp, blob in rows:
                if tid not in remap:
                    continue
                dst.execute(
                    "INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)",
                    (remap[tid], stamp, blob),
                )
                tally.count(remap[tid], stamp)
        dst.commit()
    finally:
        dst.close()
    (out.parent / "padded.db3").unlink(missing_ok=True)
    return tally.recovered(out, f"{lost} rows on missing overflow pages dropped" if lost else "")


def _db3_rows(source: Path, padded: Path):
    """(topics rows, [(topic id, timestamp, data)], rows dropped) of one sqlite3 file, or None
    (not a rosbag2 file, its topics table unreadable, the page reader not compiled)."""
    import sqlite3

    from navtool import jit
    from navtool.io.readers import db3_scan

    if jit.numba is None:
        return None
    raw = source.read_bytes()
    page = int.from_bytes(raw[16:18], "big")
    page = 65536 if page == 1 else page
    if page < 512 or page & (page - 1):
        return None
    usable = page - raw[20]
    whole = len(raw) // page * page
    declared = int.from_bytes(raw[28:32], "big") * page
    with open(padded, "wb") as f:  # sqlite refuses a file shorter than its header says
        f.write(raw[:whole])
        if declared > whole:
            f.write(bytes(declared - whole))
    try:
        con = sqlite3.connect(f"file:{padded}?mode=ro", uri=True)
        try:
            topics = con.execute(
                "SELECT id, name, type, serialization_format, offered_qos_profiles FROM topics"
            ).fetchall()
        finally:
            con.close()
    except sqlite3.Error:
        return None
    if not topics:
        return None
    buf = np.frombuffer(raw[:whole], np.uint8)
    want = np.zeros(max(t[0] for t in topics) + 1, np.bool_)
    want[[t[0] for t in topics]] = True
    leaves = [
        p
        for p in range(2, whole // page + 1)
        if buf[(p - 1) * page] == 0x0D  # a table leaf page (page 1 is sqlite's schema)
    ]
    rows, dropped = [], 0
    for p in leaves:
        try:
            tid, ts, off, ln, spill = db3_scan._cells(buf, page, usable, np.array([p]), want)
        except ValueError:  # another table's page (topics, schema), or a damaged one
            continue
        for k in range(len(tid)):
            if spill[k]:
                extra = np.empty(int(ln[k]), np.uint8)
                try:
                    db3_scan._spilled(buf, page, usable, off, ln, np.array([k]), extra)
                except (ValueError, IndexError):
                    dropped += 1
                    continue
                blob = extra.tobytes()
            else:
                blob = buf[off[k] : off[k] + ln[k]].tobytes()
            rows.append((int(tid[k]), int(ts[k]), blob))
    return topics, rows, dropped
