"""ROS 1 bags (format 2.0) read in one pass, the chunk scan compiled with numba.

A bag is a sequence of records, each ``uint32 header length, header, uint32 data length,
data``; a header is repeated ``uint32 length, "name=value"`` fields, ``op`` the record kind
(ROS wiki, "Bags/Format/2.0"): the bag header (op 3: where the index starts), chunks (op 5:
compressed with none, bz2 or lz4, holding connection (op 7) and message-data (op 2, fields
``conn`` and ``time``) records), and after the chunks the index: connection records and one
chunk-info record (op 6) per chunk. The few top-level records are walked in Python; the
millions of records inside the chunks by ``_scan``. rosbags' reader instead seeks through the
index message by message, decompressing a chunk again for most messages of interleaved topics.
"""

from __future__ import annotations

import mmap
import struct
from pathlib import Path

import numpy as np

from navtool.io.readers.mcap_fast import Payloads, _Rows
from navtool.jit import njit

MAGIC = b"#ROSBAG V2.0\n"
_U32 = struct.Struct("<I")


def fields(h: bytes) -> dict[str, bytes]:
    """A record header's fields: repeated (uint32 length, "name=value")."""
    out, i = {}, 0
    while i + 4 <= len(h):
        (n,) = _U32.unpack_from(h, i)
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


@njit(cache=True)
def _u32(b, i):
    return (
        np.int64(b[i])
        | (np.int64(b[i + 1]) << 8)
        | (np.int64(b[i + 2]) << 16)
        | (np.int64(b[i + 3]) << 24)
    )


@njit(cache=True)
def _scan(buf):
    """The records of one decompressed chunk: message data as (conn, time ns, data offset,
    data length), and the connection records' (header offset, header length) for Python to
    parse (a few per chunk)."""
    n = len(buf)
    cap = n // 30 + 1
    conn = np.empty(cap, np.int64)
    t = np.empty(cap, np.int64)
    off = np.empty(cap, np.int64)
    ln = np.empty(cap, np.int64)
    ccap = n // 200 + 1
    conns = np.empty((ccap, 2), np.int64)
    k = 0
    kc = 0
    pos = 0
    while pos + 8 <= n:
        hl = _u32(buf, pos)
        h0 = pos + 4
        h1 = h0 + hl
        if h1 + 4 > n:
            raise ValueError("record header runs past the chunk")
        dl = _u32(buf, h1)
        d0 = h1 + 4
        if d0 + dl > n:
            raise ValueError("record runs past the chunk")
        op = -1
        c = -1
        tt = np.int64(0)
        i = h0
        while i + 4 <= h1:
            fl = _u32(buf, i)
            f0 = i + 4
            f1 = min(f0 + fl, h1)
            e = f0
            while e < f1 and buf[e] != 61:  # '='
                e += 1
            nl = e - f0
            v = e + 1
            if nl == 2 and buf[f0] == 111 and buf[f0 + 1] == 112 and v < f1:  # op
                op = np.int64(buf[v])
            elif nl == 4 and v + 4 <= f1 and buf[f0] == 99 and buf[f0 + 1] == 111:  # conn
                c = _u32(buf, v)
            elif nl == 4 and v + 8 <= f1 and buf[f0] == 116 and buf[f0 + 1] == 105:  # time
                tt = _u32(buf, v) * 1_000_000_000 + _u32(buf, v + 4)
            i = f0 + fl
        if op == 2 and k < cap:
            conn[k] = c
            t[k] = tt
            off[k] = d0
            ln[k] = dl
            k += 1
        elif op == 7:
            if kc == len(conns):
                grown = np.empty((2 * kc, 2), np.int64)
                grown[:kc] = conns
                conns = grown
            conns[kc, 0] = h0
            conns[kc, 1] = hl
            kc += 1
        pos = d0 + dl
    return conn[:k], t[:k], off[:k], ln[:k], conns[:kc]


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
        if data[:13] != MAGIC:
            raise ValueError("not a ROS bag 2.0")
        h, d0, dl = next(_records(data, 13))
        f = fields(h)
        if f.get("op", b"\0")[0] != 0x03 or "index_pos" not in f:
            raise ValueError("no bag header record")
        (index_pos,) = struct.unpack("<Q", f["index_pos"])
        if index_pos == 0 or index_pos >= len(data):
            raise ValueError("no index (the bag was not closed; reindex it with rosbag)")
        out = {}
        for h, d0, dl in _records(data, index_pos):
            f = fields(h)
            if f.get("op", b"\0")[:1] == b"\x07":
                out[_U32.unpack(f["conn"])[0]] = _connection(f, data[d0 : d0 + dl])
        return out
    finally:
        data.close()


def _connection(f: dict[str, bytes], data) -> tuple[str, str, str]:
    """(topic, type, definition) of a connection record (its data: the connection header)."""
    d = fields(bytes(data))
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
        if data[:13] != MAGIC:
            raise ValueError("not a ROS bag 2.0")
        conn_topic: dict[int, str] = {}
        for h, d0, dl in _records(data, 13):
            f = fields(h)
            if f.get("op", b"\0")[:1] != b"\x05":  # not a chunk (bag header, index records)
                continue
            comp = f.get("compression", b"none").decode()
            chunk = _decompress(comp, data[d0 : d0 + dl])
            buf = np.frombuffer(chunk, np.uint8)
            conn, t, off, ln, crec = _scan(buf)
            for h0, hl in crec.tolist():
                cf = fields(bytes(buf[h0 : h0 + hl]))
                topic = cf.get("topic", b"").decode(errors="replace")
                if topic in topics:
                    conn_topic[_U32.unpack(cf["conn"])[0]] = topic
            got = {}
            for c, topic in conn_topic.items():
                sel = conn == c
                if sel.any():
                    got[topic] = (t[sel], off[sel], ln[sel])
            yield buf, got
    finally:
        data.close()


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
