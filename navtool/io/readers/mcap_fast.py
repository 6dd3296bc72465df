"""Fast path for the high-rate streams of MCAP files: ``sensor_msgs/msg/Imu``,
``sensor_msgs/msg/MagneticField`` and ``ackermann_msgs/msg/AckermannDriveStamped`` in ROS 2
CDR are decoded with numpy, all messages of a topic at once, instead of one Python object per
message.

The chunk records are read and decompressed here (MCAP spec: chunk = start/end time,
uncompressed size and CRC, compression name, records). A chunk's message records are found
through its message index records (per channel, the offset of each message record), with
numpy; a chunk without them is scanned record by record by a compiled loop (``mcap_scan``,
imported only then): a reader of navtool's files (the report) never sets up numba (~0.5 s).
CDR layout (little endian, after the 4-byte encapsulation header): header stamp (int32 sec,
uint32 nanosec), frame_id (uint32 length incl. NUL, bytes), padding to 8, then float64
fields. A topic whose messages do not all have the same length (frame_id changing) is left
to the generic reader. Falls back (returns None) on anything unexpected.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

# fixed-layout types after the header: (field count, dtype)
FAST_TYPES = {
    "sensor_msgs/msg/Imu": (37, "<f8"),
    "sensor_msgs/msg/MagneticField": (12, "<f8"),
    "ackermann_msgs/msg/AckermannDriveStamped": (5, "<f4"),
}


def _chunks(f, summary, channels=None):
    """Decompressed chunks in file order; with ``channels`` (ids), only those that may hold
    one of them: a chunk whose message indexes name none is skipped undecompressed (a bag's
    camera and lidar chunks, a fused file's copied input when only results are read)."""
    import zstandard

    dz = zstandard.ZstdDecompressor()
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if channels is not None and ci.message_index_offsets:
            if not any(c in channels for c in ci.message_index_offsets):
                continue
        yield ci, chunk_data(f, ci, dz)


def chunk_data(f, ci, dz) -> bytes:
    """The decompressed records of the chunk ``ci`` (an ``mcap.records.ChunkIndex``) of the
    open file ``f``; ``dz`` a ``zstandard.ZstdDecompressor``."""
    f.seek(ci.chunk_start_offset)
    head = f.read(9)
    if head[0] != 0x06:
        raise ValueError("not a chunk record")
    (ln,) = struct.unpack_from("<Q", head, 1)
    rec = f.read(ln)
    pos = 8 + 8 + 8 + 4
    (clen,) = struct.unpack_from("<I", rec, pos)
    comp = rec[pos + 4 : pos + 4 + clen].decode()
    pos += 4 + clen
    (rlen,) = struct.unpack_from("<Q", rec, pos)
    data = rec[pos + 8 : pos + 8 + rlen]
    (usize,) = struct.unpack_from("<Q", rec, 16)
    if comp == "zstd":
        return dz.decompress(data, max_output_size=usize)
    if comp == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    if comp != "":
        raise ValueError(f"compression {comp}")
    return data


class Payloads:
    """The CDR payloads of one topic: ``rows`` (N, L) uint8 when every message has the same
    length (the usual case: fixed frame_id and fixed-size fields), else ``None``; ``items()``
    gives one ``bytes`` per message either way."""

    def __init__(self, rows: np.ndarray | None, items: list[bytes] | None):
        self.rows = rows
        self._items = items

    def __len__(self) -> int:
        return len(self.rows) if self.rows is not None else len(self._items)

    def items(self) -> list[bytes]:
        if self._items is None:
            self._items = [r.tobytes() for r in self.rows]
        return self._items


class _Rows:
    """Payloads of one channel gathered chunk by chunk into one (N, L) array, sized from the
    summary's message count (grown if the count is missing or wrong), so the decompressed
    chunks are not kept: reading holds one chunk plus the topics' payloads, not the whole
    decompressed log (an 8 h drive: ~1.4 GB less). Messages of unequal length switch the
    channel to a list of ``bytes``."""

    def __init__(self, count: int):
        self.count = max(int(count), 0)
        self.times: list[np.ndarray] = []
        self.rows: np.ndarray | None = None
        self.n = 0
        self.items: list[bytes] | None = None

    def add(self, buf: np.ndarray, lt: np.ndarray, off: np.ndarray, ln: np.ndarray) -> None:
        self.times.append(lt)
        width = int(ln[0])
        if (
            self.items is None
            and (ln == width).all()
            and (self.rows is None or self.rows.shape[1] == width)
        ):
            if self.rows is None:
                self.rows = np.empty((max(self.count, len(off)), width), np.uint8)
            if self.n + len(off) > len(self.rows):
                grown = np.empty((max(2 * len(self.rows), self.n + len(off)), width), np.uint8)
                grown[: self.n] = self.rows[: self.n]
                self.rows = grown
            # the rows of a sliding-window view (no copy) picked at the payload offsets
            self.rows[self.n : self.n + len(off)] = byte_windows(buf, width)[off]
            self.n += len(off)
            return
        if self.items is None:
            self.items = [] if self.rows is None else [r.tobytes() for r in self.rows[: self.n]]
            self.rows = None
        self.items += [buf[o : o + k].tobytes() for o, k in zip(off.tolist(), ln.tolist())]

    def result(self) -> tuple[np.ndarray, Payloads]:
        times = np.concatenate(self.times)
        if self.items is not None:
            return times, Payloads(None, self.items)
        rows = self.rows if self.n == len(self.rows) else self.rows[: self.n].copy()
        return times, Payloads(rows, None)


def read_fast(path: Path, topics: dict[str, str]) -> dict[str, tuple[np.ndarray, Payloads]]:
    """For ``topics`` (topic → msgtype): {topic: (log_time ns, payloads)} in one pass over
    the chunks, the record scan compiled with numba. Missing topics are absent."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        if summary is None or not summary.chunk_indexes:
            return {}
        want = {
            cid: ch.topic
            for cid, ch in summary.channels.items()
            if ch.topic in topics and ch.message_encoding == "cdr"
        }
        if not want:
            return {}
        stats = summary.statistics
        counts = stats.channel_message_counts if stats is not None else {}
        acc = {c: _Rows(counts.get(c, 0)) for c in want}
        for ci, data in _chunks(f, summary, want):
            buf = np.frombuffer(data, np.uint8)
            found = _indexed(f, ci, want, buf)
            if found is None:  # no message indexes: the records scanned one by one
                from navtool.io.readers.mcap_scan import _scan

                cid, lt, _, off, ln = _scan(buf)
                found = {}
                for c in want:
                    sel = cid == c
                    if sel.any():
                        found[c] = (lt[sel], off[sel], ln[sel])
            for c, (lt, off, ln) in found.items():
                acc[c].add(buf, lt, off, ln)
    by_topic: dict[str, list] = {}  # a topic may have several channels (one per publisher)
    for c, a in acc.items():
        if a.times:
            by_topic.setdefault(want[c], []).append(a.result())
    return {topic: merge(parts) for topic, parts in by_topic.items()}


def merge(parts: list[tuple[np.ndarray, Payloads]]) -> tuple[np.ndarray, Payloads]:
    """One topic's (log times, payloads) from several channels or files, in log-time order
    (stable: equal stamps keep the order they are given in)."""
    if len(parts) == 1:
        return parts[0]
    t = np.concatenate([np.asarray(p[0], np.int64) for p in parts])
    order = np.argsort(t, kind="stable")
    rows = [p[1].rows for p in parts]
    if all(r is not None for r in rows) and len({r.shape[1] for r in rows}) == 1:
        return t[order], Payloads(np.concatenate(rows)[order], None)
    items = [b for _, pl in parts for b in pl.items()]
    return t[order], Payloads(None, [items[i] for i in order.tolist()])


def byte_windows(buf: np.ndarray, width: int) -> np.ndarray:
    """(len − width + 1, width) view of the contiguous bytes ``buf``: row i is
    buf[i : i + width], to pick (or fill: the MCAP writer) rows at arbitrary offsets at once.
    Built directly: numpy's ``sliding_window_view`` validates its arguments for ~70 µs a
    call, and a 1 h log makes ~5000 calls."""
    n = max(len(buf) - width + 1, 0)
    return np.ndarray((n, width), np.uint8, buffer=buf, strides=(1, 1))


def _indexed(f, ci, want: dict, buf: np.ndarray) -> dict | None:
    """{channel id: (log times, payload offsets, payload lengths)} of the wanted channels in
    the chunk ``ci``, from its message index records (MCAP spec: per channel, (log_time,
    offset of the message record in the uncompressed records) pairs), in record order, as
    ``_scan`` gives them — with numpy, no per-record loop. None when the chunk has no message
    indexes or one does not fit the records."""
    if not ci.message_index_offsets:
        return None
    out = {}
    heads = None  # each message record's fixed head, by offset (a view)
    for c, pos in ci.message_index_offsets.items():
        if c not in want:
            continue
        f.seek(pos)
        head = f.read(15)
        if len(head) < 15 or head[0] != 0x07:
            return None
        (rid,) = struct.unpack_from("<H", head, 9)
        (nbytes,) = struct.unpack_from("<I", head, 11)
        if rid != c or nbytes % 16:
            return None
        pairs = np.frombuffer(f.read(nbytes), "<u8").reshape(-1, 2).astype(np.int64)
        if not len(pairs):
            continue
        rec = np.sort(pairs[:, 1])  # record order
        if rec[0] < 0 or rec[-1] + 31 > len(buf):
            return None
        if heads is None:
            heads = byte_windows(buf, 23)
        # opcode (1), record length (u64), channel id (u16), sequence (u32), log time (u64)
        w = heads[rec]
        size = np.ascontiguousarray(w[:, 1:9]).view("<u8")[:, 0].astype(np.int64)
        chan = np.ascontiguousarray(w[:, 9:11]).view("<u2")[:, 0]
        ok = (w[:, 0] == 0x05) & (size >= 22) & (rec + 9 + size <= len(buf)) & (chan == c)
        if not ok.all():
            return None
        lt = np.ascontiguousarray(w[:, 15:23]).view("<u8")[:, 0].astype(np.int64)
        out[c] = (lt, rec + 31, size - 22)
    return out


#: the fields navtool uses of each ``FAST_TYPES`` layout: name → (first field, count). Only
#: these are copied out of the payloads (an IMU message has 37 float64, navtool uses 11)
USED = {
    "sensor_msgs/msg/Imu": {"quat": (0, 4), "quat_cov0": (4, 1), "gyro": (13, 3), "accel": (25, 3)},
    "sensor_msgs/msg/MagneticField": {"field": (0, 3)},
    "ackermann_msgs/msg/AckermannDriveStamped": {"steering": (0, 1), "speed": (2, 1)},
}


def pick(rows: np.ndarray, off: int, msgtype: str) -> dict[str, np.ndarray]:
    """The ``USED`` fields of equal-length rows whose fixed fields start at byte ``off``, as
    float64: (N,) for one field, (N, k) for several."""
    _, dtype = FAST_TYPES[msgtype]
    size = np.dtype(dtype).itemsize
    out = {}
    for name, (i, n) in USED[msgtype].items():
        a = rows[:, off + i * size : off + (i + n) * size].copy().view(dtype)
        a = a.astype(np.float64, copy=False)
        out[name] = a if n > 1 else a[:, 0]
    return out


def decode(rows: np.ndarray, msgtype: str) -> tuple[np.ndarray, str, dict] | None:
    """(header stamp ns, frame_id, {field: float64 array} of ``USED``) from equal-length CDR
    rows."""
    if rows.shape[1] < 16 or not np.all(rows[:, 1] == rows[0, 1]):
        return None
    if rows[0, 1] != 1:  # 0x0001 = CDR little endian
        return None
    p = rows[:, 4:]
    sec = p[:, 0:4].copy().view("<i4")[:, 0].astype(np.int64)
    nsec = p[:, 4:8].copy().view("<u4")[:, 0].astype(np.int64)
    slen = int(p[0, 8:12].copy().view("<u4")[0])
    frame = bytes(p[0, 12 : 12 + slen]).rstrip(b"\0").decode(errors="replace")
    k, dtype = FAST_TYPES[msgtype]
    size = np.dtype(dtype).itemsize
    off = 12 + slen
    off = (off + size - 1) // size * size
    if p.shape[1] < off + size * k:
        return None
    return sec * 1_000_000_000 + nsec, frame, pick(p, off, msgtype)


def iter_chunks(path: Path):
    """(chunk buffer, channel ids, log times, publish times, payload offsets, payload
    lengths) per chunk in file order, one chunk in memory at a time. Raises ValueError before
    the first chunk when the file has no chunk index (the caller uses the mcap reader)."""
    from mcap.reader import make_reader

    f = open(path, "rb")  # noqa: SIM115 - closed when the generator ends
    try:
        summary = make_reader(f).get_summary()
        if summary is None or not summary.chunk_indexes:
            raise ValueError("no chunk index")
    except BaseException:
        f.close()
        raise

    from navtool.io.readers.mcap_scan import scan

    def gen():
        with f:
            for _, data in _chunks(f, summary):
                yield scan(data)

    return gen()
