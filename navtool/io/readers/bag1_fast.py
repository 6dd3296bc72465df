"""ROS 1 bags (format 2.0) read in one pass, with numpy.

A bag is a sequence of records, each ``uint32 header length, header, uint32 data length,
data``; a header is repeated ``uint32 length, "name=value"`` fields, ``op`` the record kind
(ROS wiki, "Bags/Format/2.0"): the bag header (op 3: where the index starts), chunks (op 5:
compressed with none, bz2 or lz4, holding connection (op 7) and message-data (op 2, fields
``conn`` and ``time``) records), each chunk followed by one index-data record (op 4) per
connection in it (per message: time and the record's offset in the uncompressed chunk), and
after the chunks the index: connection records and one chunk-info record (op 6) per chunk (its
message count per connection). The few top-level records are walked in Python; a chunk's
messages are gathered through its index data with numpy, every record's header checked
against the index (``_indexed``). A chunk whose index is missing or does not fit is scanned
record by record by the compiled ``bag1_scan`` (imported only then: reading a closed bag
never sets up numba). rosbags' reader instead seeks through the index message by message,
decompressing a chunk again for most messages of interleaved topics.
"""

from __future__ import annotations

import mmap
import struct
from pathlib import Path

import numpy as np

from navtool.io.readers.mcap_fast import Payloads, _Rows, byte_windows

MAGIC = b"#ROSBAG V2.0\n"
_U32 = struct.Struct("<I")


def fields(h: bytes, strict: bool = False) -> dict[str, bytes]:
    """A record header's fields: repeated (uint32 length, "name=value"). ``strict``: a field
    running past the header, or without "=", raises ValueError (a damaged connection record
    would otherwise lose its type and definition without a word)."""
    out, i = {}, 0
    while i + 4 <= len(h):
        (n,) = _U32.unpack_from(h, i)
        if strict and (i + 4 + n > len(h) or b"=" not in h[i + 4 : i + 4 + n]):
            raise ValueError("a connection record's header is damaged")
        k, _, v = h[i + 4 : i + 4 + n].partition(b"=")
        out[k.decode(errors="replace")] = v
        i += 4 + n
    return out


def _records(buf, start: int = 0):
    """(header, data offset, data length) of the top-level records in ``buf``."""
    i, n = start, len(buf)
    while i + 8 <= n:
        (hl,) = _U32.unpack_from(buf, i)
        if i + 8 + hl > n:
            raise ValueError("record header runs past the end of the file")
        h = buf[i + 4 : i + 4 + hl]
        (dl,) = _U32.unpack_from(buf, i + 4 + hl)
        d0 = i + 8 + hl
        if d0 + dl > n:
            raise ValueError("record runs past the end of the file (truncated?)")
        yield h, d0, dl
        i = d0 + dl


def _decompress(comp: str, raw):
    if comp == "none":
        return raw
    if comp == "lz4":
        import lz4.frame

        return lz4.frame.decompress(raw)
    if comp == "bz2":
        import bz2

        return bz2.decompress(raw)
    raise ValueError(f"chunk compression {comp}")


def _norm(msgtype: str) -> str:
    """ROS 1's "pkg/Type" as rosbags names it: "pkg/msg/Type"."""
    pkg, _, name = msgtype.partition("/")
    return msgtype if "/msg/" in msgtype or not name else f"{pkg}/msg/{name}"


def connections(path: Path) -> dict[int, tuple[str, str, str]]:
    """{connection id: (topic, message type, message definition)} from the bag's index (the
    records after its chunks): without reading a chunk."""
    with open(path, "rb") as fh:
        data = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        return _index(data)[0]
    finally:
        data.close()


def _index(data) -> tuple[dict[int, tuple[str, str, str]], dict[int, dict[int, int]]]:
    """The bag's index: its connections, and per chunk (by the chunk record's position) the
    message count of each connection in it (chunk-info records)."""
    if data[:13] != MAGIC:
        raise ValueError("not a ROS bag 2.0")
    h, d0, dl = next(_records(data, 13))
    f = fields(h)
    if f.get("op", b"\0")[0] != 0x03 or "index_pos" not in f:
        raise ValueError("no bag header record")
    (index_pos,) = struct.unpack("<Q", f["index_pos"])
    if index_pos == 0 or index_pos >= len(data):
        raise ValueError("no index (the bag was not closed; reindex it with rosbag)")
    conns, counts = {}, {}
    for h, d0, dl in _records(data, index_pos):
        f = fields(h)
        op = f.get("op", b"\0")[:1]
        if op == b"\x07":
            f = fields(h, strict=True)
            if len(f.get("conn", b"")) != 4:
                raise ValueError("a connection record without its id")
            conns[_U32.unpack(f["conn"])[0]] = _connection(f, data[d0 : d0 + dl])
        elif op == b"\x06" and len(f.get("chunk_pos", b"")) == 8 and dl % 8 == 0:
            (pos,) = struct.unpack("<Q", f["chunk_pos"])
            pairs = np.frombuffer(data[d0 : d0 + dl], "<u4").reshape(-1, 2)
            counts[pos] = dict(pairs.tolist())
    return conns, counts


def _connection(f: dict[str, bytes], data) -> tuple[str, str, str]:
    """(topic, type, definition) of a connection record (its data: the connection header)."""
    d = fields(bytes(data), strict=True)
    if not d.get("type") or "topic" not in f:
        raise ValueError("a connection record without its topic or type")
    return (
        f["topic"].decode(errors="replace"),
        _norm(d.get("type", b"").decode(errors="replace")),
        d.get("message_definition", b"").decode(errors="replace"),
    )


def _chunk_messages(path: Path, topics: dict[str, str]):
    """Per chunk, in file order: (chunk buffer, {topic: (log times, payload offsets,
    lengths)}) of the messages of ``topics``; one decompressed chunk in memory at a time."""
    with open(path, "rb") as fh:  # mapped, not read: a bag of many GB stays on disk
        data = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        conns, counts = _index(data)
        want = {c: topic for c, (topic, _, _) in conns.items() if topic in topics}
        chunk = None  # (position, compression, data offset, data length, index data)
        for h, d0, dl in _records(data, 13):
            f = fields(h)
            op = f.get("op", b"\0")[:1]
            if op == b"\x04" and chunk is not None:  # the index data of the chunk before
                chunk[4].append((f, d0, dl))
                continue
            if chunk is not None:
                yield _chunk(data, chunk, want, counts.get(chunk[0]), topics)
                chunk = None
            if op == b"\x05":
                comp = f.get("compression", b"none").decode()
                chunk = (d0 - 8 - len(h), comp, d0, dl, [])
        if chunk is not None:
            yield _chunk(data, chunk, want, counts.get(chunk[0]), topics)
    finally:
        data.close()


def _chunk(data, chunk, want: dict[int, str], counts: dict[int, int] | None, topics):
    """(chunk buffer, {topic: (times, offsets, lengths)}) of one chunk: through its index
    data when they fit, else by the record scan."""
    _, comp, d0, dl, index = chunk
    buf = np.frombuffer(_decompress(comp, data[d0 : d0 + dl]), np.uint8)
    got = _indexed(data, buf, index, want, counts)
    if got is not None:
        return buf, got
    from navtool.io.readers.bag1_scan import _scan  # compiled: numba loads with it

    conn, t, off, ln, crec = _scan(buf)
    conn_topic = dict(want)  # the chunk's own connection records, for an index without them
    for h0, hl in crec.tolist():
        cf = fields(bytes(buf[h0 : h0 + hl]))
        topic = cf.get("topic", b"").decode(errors="replace")
        if topic in topics:
            conn_topic[_U32.unpack(cf["conn"])[0]] = topic
    got = {}
    for c, topic in conn_topic.items():
        sel = conn == c
        if sel.any():
            got.setdefault(topic, []).append((t[sel], off[sel], ln[sel]))
    return buf, {k: _merge(v) for k, v in got.items()}


def _merge(parts: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A topic's messages of several connections of one chunk, in record order."""
    if len(parts) == 1:
        return parts[0]
    t, off, ln = (np.concatenate(x) for x in zip(*parts))
    order = np.argsort(off, kind="stable")
    return t[order], off[order], ln[order]


def _indexed(data, buf, index, want: dict[int, str], counts: dict[int, int] | None):
    """{topic: (log time ns, data offsets, data lengths)} of the wanted connections' messages
    in the chunk ``buf`` from its index-data records (``index``: their fields and data
    positions in ``data``), in record order, as the record scan gives them. Every listed
    record is checked: its header must be the first one's with only the connection and time
    values changed, naming the listed connection and time, op 2, and its data inside the
    chunk and before the next record. None (scan the chunk) when the chunk has no index
    data, its counts differ from the chunk-info record's, or a record does not fit."""
    if not index or counts is None:
        return None
    listed = {}
    for f, d0, dl in index:
        if len(f.get("conn", b"")) != 4 or len(f.get("count", b"")) != 4 or dl % 12:
            return None
        c, n = _U32.unpack(f["conn"])[0], _U32.unpack(f["count"])[0]
        if n * 12 != dl or c in listed:
            return None
        listed[c] = np.frombuffer(data[d0 : d0 + dl], "<u4").reshape(n, 3)
    if {c: len(e) for c, e in listed.items() if len(e)} != {c: n for c, n in counts.items() if n}:
        return None
    parts: dict[str, list] = {}
    size = len(buf)
    for c, topic in want.items():
        e = listed.get(c)
        if e is None or not len(e):
            continue
        got = _check(buf, size, c, e)
        if got is None:
            return None
        parts.setdefault(topic, []).append(got)
    return {k: _merge(v) for k, v in parts.items()}


def _check(buf, size: int, conn: int, e: np.ndarray):
    """(times, data offsets, data lengths) of one connection's index entries ``e`` (sec,
    nsec, record offset) once every record they point to is verified; None if one is not."""
    e = e[np.argsort(e[:, 2], kind="stable")]  # record order
    off = e[:, 2].astype(np.int64)
    if off[-1] + 8 > size:
        return None
    first = bytes(buf[off[0] : off[0] + 4])
    (hl,) = _U32.unpack(first)
    if off[-1] + 8 + hl > size:
        return None
    head = fields(bytes(buf[off[0] + 4 : off[0] + 4 + hl]))
    if head.get("op") != b"\x02" or len(head.get("conn", b"")) != 4:
        return None
    if len(head.get("time", b"")) != 8:
        return None
    # where the conn and time values sit in the first header: the rest must repeat
    hb = bytes(buf[off[0] : off[0] + 4 + hl])
    vc = _value_at(hb, b"conn=")
    vt = _value_at(hb, b"time=")
    if vc is None or vt is None:
        return None
    rows = byte_windows(buf, 4 + hl)[off]
    mask = np.ones(4 + hl, bool)
    mask[vc : vc + 4] = False
    mask[vt : vt + 8] = False
    if not (rows[:, mask] == np.frombuffer(hb, np.uint8)[mask]).all():
        return None
    if not (rows[:, vc : vc + 4].copy().view("<u4")[:, 0] == conn).all():
        return None
    tv = rows[:, vt : vt + 8].copy().view("<u4")
    if not (tv == e[:, :2]).all():
        return None
    d0 = off + 8 + hl
    ln = byte_windows(buf, 4)[off + 4 + hl].copy().view("<u4")[:, 0].astype(np.int64)
    end = d0 + ln
    if end[-1] > size or (len(off) > 1 and (end[:-1] > off[1:]).any()):
        return None
    t = tv[:, 0].astype(np.int64) * 1_000_000_000 + tv[:, 1].astype(np.int64)
    return t, d0, ln


def _value_at(hb: bytes, name: bytes) -> int | None:
    """Offset in the record ``hb`` (header length, header) of the value of field ``name=``."""
    i = 4
    while i + 4 <= len(hb):
        (n,) = _U32.unpack_from(hb, i)
        if hb[i + 4 : i + 4 + len(name)] == name:
            return i + 4 + len(name)
        i += 4 + n
    return None


def _sorted(times: np.ndarray, pl: Payloads) -> tuple[np.ndarray, Payloads]:
    if len(times) > 1 and np.any(np.diff(times) < 0):  # chunks or connections interleaved
        order = np.argsort(times, kind="stable")
        times = times[order]
        pl = (
            Payloads(pl.rows[order], None)
            if pl.rows is not None
            else Payloads(None, [pl.items()[i] for i in order])
        )
    return times, pl


def read_fast(path: Path, topics: dict[str, str]) -> dict[str, tuple[np.ndarray, Payloads]]:
    """For ``topics`` (topic → msgtype): {topic: (log time ns, payloads in ROS 1
    serialization)}, in time order, from one pass over the chunks. Missing topics are absent."""
    acc: dict[str, _Rows] = {}
    for buf, got in _chunk_messages(path, topics):
        for topic, (t, off, ln) in got.items():
            acc.setdefault(topic, _Rows(0)).add(buf, t, off, ln)
    return {topic: _sorted(*rows.result()) for topic, rows in acc.items()}


def iter_batches(path: Path, topics: dict[str, str], max_bytes: int = 64 << 20):
    """{topic: (log time ns, payloads)} of ``topics`` in batches of about ``max_bytes`` of
    payloads, in file order (each topic's messages in time order within a batch): a bag of
    many GB, cameras included, streamed with bounded memory."""
    acc: dict[str, _Rows] = {}
    held = 0
    for buf, got in _chunk_messages(path, topics):
        for topic, (t, off, ln) in got.items():
            acc.setdefault(topic, _Rows(0)).add(buf, t, off, ln)
            held += int(ln.sum())
        if held >= max_bytes:
            yield {topic: _sorted(*rows.result()) for topic, rows in acc.items()}
            acc, held = {}, 0
    if acc:
        yield {topic: _sorted(*rows.result()) for topic, rows in acc.items()}
