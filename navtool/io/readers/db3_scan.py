"""The messages table of a rosbag2 sqlite3 file (``.db3``) read straight from its b-tree pages
(compiled with numba), without sqlite's row-by-row hand-over to Python.

Why: Python's ``sqlite3`` gives one tuple per row, ~1 µs each with the GIL held: 0.6-0.9 s
of an hour's 655 000 messages, the db3 container's whole extra cost over MCAP. The pages are
the documented SQLite file format (https://www.sqlite.org/fileformat2.html, sections 1.3
"The Database Header", 1.6 "B-tree Pages", 2.1 "Record Format"): the table b-tree is walked
from its root page (sqlite_schema's ``rootpage``, asked from sqlite itself) to its leaves in
rowid order — the order of sqlite's own full scan — and each leaf cell's record gives
topic_id, timestamp and the data blob (spilled payloads followed through their overflow
pages).

``read(path, ids)`` returns None whenever the file is not what this reader is sure of — a
write-ahead log beside it holding pages not yet in the file, a messages table of other
columns, a value of an unexpected type, a malformed page — and the caller reads it with
sqlite instead; tests compare both on every layout they write (page sizes, overflow
pages, several b-tree levels).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np

from navtool.jit import copy_bytes, njit

COLUMNS = ("id", "topic_id", "timestamp", "data")  # rosbag2's messages table, every distro
# bytes of a record value by serial type 0-9 (NULL, integers of 1-8 bytes, float, 0, 1)
_SIZES = (0, 1, 2, 3, 4, 6, 8, 8, 0, 0)


def _layout(path: Path) -> tuple[int, int, int] | None:
    """(page size, usable page size, root page of ``messages``) when the file is one this
    reader takes, else None."""
    wal = path.with_name(path.name + "-wal")
    if wal.exists() and wal.stat().st_size > 0:
        return None  # committed pages may still be in the log, not in the file
    with open(path, "rb") as f:
        head = f.read(100)
    if len(head) < 100 or head[:16] != b"SQLite format 3\x00":
        return None
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    if page < 512 or page & (page - 1):
        return None
    usable = page - head[20]
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            cols = [
                (r[1], str(r[2]).upper(), r[5]) for r in con.execute("PRAGMA table_info(messages)")
            ]
            root = con.execute(
                "SELECT rootpage FROM sqlite_schema WHERE type = 'table' AND name = 'messages'"
            ).fetchone()
        finally:
            con.close()
    except (sqlite3.Error, UnicodeDecodeError):  # a damaged schema: sqlite's path says so
        return None
    if tuple(c[0] for c in cols) != COLUMNS or cols[0][1:] != ("INTEGER", 1) or not root:
        return None  # id must be the rowid (INTEGER PRIMARY KEY), stored as NULL in records
    return page, usable, int(root[0])


def read(path: Path, ids: dict[int, str]):
    """(topic ids, log times ns, data offsets, data lengths, spilled, file bytes, spilled
    bytes) of the rows of the topics ``ids`` (id → name) in storage order, or None (read it
    with sqlite). A row's data is ``file[off:off+len]``, or ``spilled[off:off+len]`` for a
    blob continued on overflow pages; ``payloads`` takes them out."""
    from navtool import jit

    if jit.numba is None:  # uncompiled, sqlite's own loop is the faster one
        return None
    lay = _layout(path)
    if lay is None or not ids or min(ids) < 0 or max(ids) > 1 << 20:
        return None  # (topic ids index a lookup table: rosbag2 numbers them 1, 2, …)
    page, usable, root = lay
    buf = np.memmap(path, np.uint8, mode="r")
    if len(buf) % page:
        return None
    want = np.zeros(max(ids) + 1, np.bool_)
    want[list(ids)] = True
    try:
        leaves = _leaves(buf, page, root)
        tid, ts, off, ln, spill = _cells(buf, page, usable, leaves, want)
    except ValueError:  # a malformed page or an unexpected value: sqlite reads it
        return None
    _drop(buf)  # every leaf page was read: only those of the rows gathered come back
    extra = None
    if spill.any():  # payloads continued on overflow pages: gathered into one buffer
        k = np.flatnonzero(spill)
        extra = np.empty(int(ln[k].sum()), np.uint8)
        try:
            _spilled(buf, page, usable, off, ln, k, extra)
        except ValueError:
            return None
    return tid, ts, off, ln, spill, buf, extra


def release(got) -> None:
    """Hand the file's pages read so far back (their copies are taken): they count in this
    process's resident memory (an hour's bag: 210 MB) until dropped. ``payloads`` reads
    them again from the page cache when asked."""
    _drop(got[5])


def _drop(buf) -> None:
    import mmap

    mm = getattr(buf, "_mmap", None)
    if mm is not None and hasattr(mm, "madvise") and hasattr(mmap, "MADV_DONTNEED"):
        try:
            mm.madvise(mmap.MADV_DONTNEED)
        except (OSError, ValueError):
            pass


def payloads(got, sel: np.ndarray):
    """(rows (n, L) uint8 or None, list of bytes or None) of the messages ``sel`` (indexes
    into ``read``'s arrays): equal-length payloads as one array, else one ``bytes`` each."""
    _, _, off, ln, spill, buf, extra = got
    o, n, s = off[sel], ln[sel], spill[sel]
    if len(n) and np.all(n == n[0]) and not s.any():
        rows = np.empty((len(n), int(n[0])), np.uint8)
        _gather(buf, o, rows)
        return rows, None
    items = []
    for oi, ni, si in zip(o.tolist(), n.tolist(), s.tolist()):
        src = extra if si else buf
        items.append(src[oi : oi + ni].tobytes())
    return None, items


@njit(cache=True)
def _varint(b, i):
    """(value, next index) of the SQLite varint at ``b[i]``: big-endian 7 bits a byte, the
    ninth byte whole."""
    v = np.int64(0)
    for k in range(8):
        c = np.int64(b[i + k])
        v = (v << 7) | (c & 0x7F)
        if c < 0x80:
            return v, i + k + 1
    return (v << 8) | np.int64(b[i + 8]), i + 9


@njit(cache=True)
def _u16(b, i):
    return (np.int64(b[i]) << 8) | np.int64(b[i + 1])


@njit(cache=True)
def _u32(b, i):
    return (
        (np.int64(b[i]) << 24)
        | (np.int64(b[i + 1]) << 16)
        | (np.int64(b[i + 2]) << 8)
        | np.int64(b[i + 3])
    )


@njit(cache=True)
def _leaves(buf, page, root):
    """Leaf pages of the table b-tree under ``root``, left to right (rowid order)."""
    npages = len(buf) // page
    out = np.empty(npages, np.int64)
    stack = np.empty(npages + 1, np.int64)
    stack[0] = root
    sp, k, visited = 1, 0, 0
    while sp:
        sp -= 1
        p = stack[sp]
        visited += 1
        if p < 1 or p > npages or visited > npages:
            raise ValueError("b-tree page out of the file")
        base = (p - 1) * page
        h = base + (100 if p == 1 else 0)
        flag = buf[h]
        if flag == 0x0D:
            out[k] = p
            k += 1
        elif flag == 0x05:
            n = _u16(buf, h + 3)
            if 12 + 2 * n > page or sp + n + 1 > len(stack):
                raise ValueError("b-tree deeper than the file")
            stack[sp] = _u32(buf, h + 8)  # right-most child: visited last
            sp += 1
            for c in range(n - 1, -1, -1):
                ptr = _u16(buf, h + 12 + 2 * c)
                if ptr < 12 or ptr > page - 4:
                    raise ValueError("cell pointer off its page")
                stack[sp] = _u32(buf, base + ptr)
                sp += 1
        else:
            raise ValueError("not a table b-tree page")
    return out[:k]


@njit(cache=True)
def _int_value(buf, i, st):
    """The integer of serial type ``st`` at ``buf[i]`` (big-endian two's complement)."""
    if st == 8:
        return np.int64(0)
    if st == 9:
        return np.int64(1)
    size = _SIZES[st]
    v = np.int64(buf[i])
    v = v - 256 if v >= 128 else v  # the sign of the first byte
    for k in range(1, size):
        v = (v << 8) | np.int64(buf[i + k])
    return v


@njit(cache=True)
def _cells(buf, page, usable, leaves, want):
    """Per row of a wanted topic: (topic id, timestamp, data offset, data length, spilled).
    The offset is in the file when the blob lies in the leaf cell, else (spilled) the
    offset of the cell's payload start, resolved by ``_spilled``."""
    total = 0
    for p in leaves:
        h = (p - 1) * page + (100 if p == 1 else 0)
        total += _u16(buf, h + 3)
    tid = np.empty(total, np.int64)
    ts = np.empty(total, np.int64)
    off = np.empty(total, np.int64)
    ln = np.empty(total, np.int64)
    spill = np.zeros(total, np.bool_)
    x = usable - 35  # the most payload a table leaf cell holds on its page
    m = ((usable - 12) * 32) // 255 - 23
    k = 0
    for p in leaves:
        base = (p - 1) * page
        h = base + (100 if p == 1 else 0)
        n = _u16(buf, h + 3)
        if buf[h] != 0x0D or 8 + 2 * n > page:
            raise ValueError("not a table leaf page")
        for c in range(n):
            ptr = _u16(buf, h + 8 + 2 * c)
            if ptr < 8 or ptr > page - 4 or base + ptr + 20 > len(buf):
                raise ValueError("cell pointer off its page")
            cell = base + ptr
            size, i = _varint(buf, cell)
            _, i = _varint(buf, i)  # the rowid (the id column)
            local = size
            if size > x:
                local = m + (size - m) % (usable - 4)
                if local > x:
                    local = m
            hsize, j = _varint(buf, i)
            if hsize > local or i + local + (4 if size > x else 0) > base + page:
                raise ValueError("record off its page")
            sts = np.empty(4, np.int64)
            for col in range(4):
                if j >= i + hsize:
                    raise ValueError("a messages row without four columns")
                sts[col], j = _varint(buf, j)
            if j != i + hsize:
                raise ValueError("a messages row of more than four columns")
            if sts[0] != 0 or not (1 <= sts[1] <= 9 and sts[1] != 7):
                raise ValueError("unexpected id / topic_id value")
            if not (1 <= sts[2] <= 9 and sts[2] != 7) or sts[3] < 12 or sts[3] % 2:
                raise ValueError("unexpected timestamp / data value")
            v = i + hsize
            n1, n2 = _SIZES[sts[1]], _SIZES[sts[2]]
            if hsize + n1 + n2 > local:
                raise ValueError("record values off their cell")
            t = _int_value(buf, v, sts[1])
            if t < 0 or t >= len(want) or not want[t]:
                continue
            stamp = _int_value(buf, v + n1, sts[2])
            v += n1 + n2
            dlen = (sts[3] - 12) // 2
            tid[k] = t
            ts[k] = stamp
            ln[k] = dlen
            if (v - i) + dlen <= local:
                off[k] = v
            else:
                off[k] = i  # resolved by _spilled from the whole payload
                spill[k] = True
            k += 1
    return tid[:k], ts[:k], off[:k], ln[:k], spill[:k]


@njit(cache=True)
def _spilled(buf, page, usable, off, ln, which, extra):
    """Copy the blobs of the spilled rows ``which`` into ``extra`` (one after another) and
    point their offsets there. A spilled cell's payload: its local part, then overflow pages
    of (next page u32, usable - 4 bytes)."""
    x = usable - 35
    m = ((usable - 12) * 32) // 255 - 23
    npages = len(buf) // page
    pos = 0
    for r in which:
        i = off[r]  # the cell's payload start (set by _cells)
        # the payload's size from its record: header + id, topic_id, timestamp + the blob
        hsize, j = _varint(buf, i)
        sts = np.empty(4, np.int64)
        for col in range(4):
            sts[col], j = _varint(buf, j)
        skip = hsize
        for col in range(3):
            skip += _SIZES[sts[col]]
        size = skip + ln[r]
        local = size
        if size > x:
            local = m + (size - m) % (usable - 4)
            if local > x:
                local = m
        # the payload's bytes [skip, size) into extra[pos:]
        got = 0  # payload bytes walked so far
        seg_start, seg_len = i, local
        nxt = _u32(buf, i + local)
        hops = 0
        while True:
            lo = max(skip, got)
            hi = min(size, got + seg_len)
            if hi > lo:
                a = seg_start + (lo - got)
                copy_bytes(extra, pos + (lo - skip), buf, a, hi - lo)
            got += seg_len
            if got >= size:
                break
            hops += 1
            if nxt < 1 or nxt > npages or hops > npages:
                raise ValueError("overflow page out of the file")
            pb = (nxt - 1) * page
            nxt = _u32(buf, pb)
            seg_start, seg_len = pb + 4, min(usable - 4, size - got)
        off[r] = pos
        pos += ln[r]


@njit(cache=True)
def _gather(buf, off, rows):
    w = rows.shape[1]
    flat = rows.reshape(-1)
    for r in range(rows.shape[0]):
        copy_bytes(flat, r * w, buf, off[r], w)


def warm_up() -> None:
    """Compile every kernel here (``python -m navtool.jit build`` ships them): a small file
    with rows in their cells and a blob spilled over overflow pages, read once."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "w.db3"
        con = sqlite3.connect(p)
        con.execute("PRAGMA page_size=512")
        con.execute(
            "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
            "timestamp INTEGER NOT NULL, data BLOB NOT NULL)"
        )
        rows = [(1, k, bytes(48)) for k in range(40)] + [(2, 99, bytes(2000))]
        con.executemany("INSERT INTO messages(topic_id, timestamp, data) VALUES (?, ?, ?)", rows)
        con.commit()
        con.close()
        got = read(p, {1: "a", 2: "b"})
        if got is not None:
            payloads(got, np.flatnonzero(got[0] == 1))
            payloads(got, np.flatnonzero(got[0] == 2))
