"""Recordings their recorder never closed (killed, out of disk, power cut): read what is intact.

A ROS 1 bag is written as chunks, and its index (connections, chunk infos) only when the
recording is closed; ``rosbag record`` leaves a ``.bag.active`` file with ``index_pos = 0``
when it is killed, and a file cut short loses the index and the last chunk. An MCAP file
written by ``ros2 bag record`` or a Foxglove/custom logger ends with its summary and footer,
which a cut-off file lacks. Both formats are self-describing before the index: a ROS 1
bag's chunks carry their connection records (ROS wiki, "Bags/Format/2.0": op 7 inside the
chunk before the first message of each connection), an MCAP's stream its Schema and Channel
records before their Messages (MCAP specification, "Records"). ``rosbag reindex`` and
``mcap recover`` rebuild such files in place; here the intact records are copied into a
temporary closed file with the formats' own writers (rosbags' ``rosbag1.Writer``, mcap's
``Writer``) and read from there, so the input is never modified. A rosbag2 sqlite3 file
(``.db3``) cut short (an interrupted copy) is one sqlite refuses whole ("malformed"): its
intact table leaf pages are read by the page reader of ``db3_scan`` (SQLite file format,
sections 1.6 and 2.1), its topics table by sqlite from a copy padded to its declared size.
"""

from __future__ import annotations

import atexit
import mmap
import shutil
import struct
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass(frozen=True)
class Recovered:
    """A closed copy of a recording that was not: ``path`` (in its own temporary directory,
    removed by ``cleanup``), what was kept (messages, topics, span in s) and what was lost."""

    path: Path
    messages: int
    topics: int
    span_s: float
    lost: str  # "" when the cut fell between records
    damaged: int = 0  # chunks skipped for a failed checksum or decompression

    def note(self, original: Path) -> str:
        fmt = {".bag": "a ROS 1 bag", ".db3": "a rosbag2 sqlite3 file"}.get(
            self.path.suffix, "an MCAP file"
        )
        if original.is_dir():
            fmt = "a rosbag2 bag (its files read as one)"
        tail = f"; {self.lost}" if self.lost else ""
        kept = (
            f"{self.messages} messages on {self.topics} topics over {self.span_s:.1f} s{tail}; "
            "the file is not changed"
        )
        if self.damaged:
            return (
                f"{original.name}: {fmt} with {self.damaged} damaged chunk(s) (a failed "
                f"checksum or decompression: a bad disk or copy): skipped, their messages "
                f"lost (gaps in the log); read from the rest, {kept}"
            )
        fix = {".bag": "rosbag reindex", ".mcap": "mcap recover"}.get(self.path.suffix)
        if fix is None:  # (sqlite: a copy cut short; nothing repairs it in place)
            return (
                f"{original.name}: {fmt} cut short or damaged (sqlite refuses it): its "
                f"intact pages read, {kept}; copy it again if you can"
            )
        return (
            f"{original.name}: {fmt} without its index (not closed by its recorder, cut "
            f"off, or the index damaged): read from its intact records, {kept} ('{fix}' "
            "repairs it in place)"
        )

    def cleanup(self) -> None:
        shutil.rmtree(self.path.parent, ignore_errors=True)


# the copies made in this process, by the original's path, size and time: the output's copy
# of the input (``fused_out.copy_input``) reads the same one; the oldest removed beyond KEEP
# (a batch of cut-off logs), the rest at exit
_MADE: dict[tuple, Recovered] = {}
KEEP = 4


def copy_of(path: Path) -> Path:
    """The closed copy this process made of ``path`` (a file, or a rosbag2 directory's
    files as one), or ``path`` itself."""
    for key, got in _MADE.items():
        if key[0] == str(Path(path).resolve()):
            return got.path
    return Path(path)


def recovered_copy(
    path: Path, skip_damaged: bool = False, progress: Callable[[int], None] | None = None
) -> Recovered | None:
    """A closed temporary copy of the ROS 1 bag or MCAP file ``path`` from its intact records,
    or None: not such a file, or nothing to recover (no message before the damage). Up to the
    first damaged chunk, or (``skip_damaged``) around every one. Made once per file, mode and
    process; removed at exit. ``progress(messages copied)``: the reading's bar."""
    path = Path(path)
    if path.is_dir():  # a rosbag2 directory's MCAP files (its metadata.yaml or not), as one
        from navtool.io.readers.containers import files

        sources = files(path)
        kinds = {f.suffix for f in sources}
        if not sources or len(kinds) != 1 or not kinds <= {".mcap", ".db3"}:
            return None
        if not all(f.is_file() for f in sources):
            return None
        name = path.name + kinds.pop()
    elif path.is_file():
        sources, name = [path], path.name
    else:
        return None
    st = [f.stat() for f in sources]
    key = (
        str(path.resolve()),
        sum(x.st_size for x in st),
        max(x.st_mtime_ns for x in st),
        skip_damaged,
    )
    if key in _MADE:
        return _MADE[key]
    got = _recover(sources, name, skip_damaged, progress)
    if got is not None:
        _MADE[key] = got
        while len(_MADE) > KEEP:
            _MADE.pop(next(iter(_MADE))).cleanup()
    return got


@atexit.register
def _cleanup() -> None:
    while _MADE:
        _MADE.popitem()[1].cleanup()


def _recover(sources: list[Path], name: str, skip: bool, progress) -> Recovered | None:
    with open(sources[0], "rb") as f:
        head = f.read(16)
    name = name.removesuffix(".active")
    if head.startswith(ROS1_MAGIC) and len(sources) == 1:
        how, suffix, src = _ros1, ".bag", sources[0]
    elif head.startswith(MCAP_MAGIC):
        how, suffix, src = _mcap, ".mcap", sources
    elif head.startswith(SQLITE_MAGIC):
        from navtool.io.readers.recover_db3 import db3_copy as how

        suffix, src = ".db3", sources
    else:
        return None
    out = Path(tempfile.mkdtemp(prefix="navtool-recovered-")) / (
        name if name.endswith(suffix) else name + suffix
    )
    try:
        got = how(src, out, skip, progress)
    except Exception:  # noqa: BLE001 - recovery is a second chance: the caller's error stands
        got = None
    if got is None:
        shutil.rmtree(out.parent, ignore_errors=True)
    return got


class _Tally:
    """The messages a copy has taken: how many, on which topics, over what span; the
    reading's progress bar told every 20 000."""

    def __init__(self, progress=None):
        self.progress = progress
        self.n, self.topics, self.t_lo, self.t_hi = 0, set(), None, None

    def count(self, topic, t_ns: int) -> None:
        self.n += 1
        if self.progress is not None and self.n % 20000 == 0:
            self.progress(self.n)
        self.topics.add(topic)
        self.t_lo = t_ns if self.t_lo is None else min(self.t_lo, t_ns)
        self.t_hi = t_ns if self.t_hi is None else max(self.t_hi, t_ns)

    def recovered(self, out: Path, lost: str, damaged: int = 0) -> Recovered | None:
        if not self.n:
            return None
        span = (self.t_hi - self.t_lo) * 1e-9
        return Recovered(out, self.n, len(self.topics), span, lost, damaged)


class _Bag1Copy(_Tally):
    """The messages of a ROS 1 bag rewritten as they are read: connections by their records'
    (topic, type, md5sum, definition, caller, latching), each added once."""

    def __init__(self, writer, progress=None):
        super().__init__(progress)
        self.writer = writer
        self.conns: dict[int, object] = {}  # the bag's connection id → the writer's
        self.known: dict[tuple, object] = {}

    def connection(self, header: dict[str, bytes], data: bytes) -> None:
        from navtool.io.readers.bag1_fast import _U32, fields

        ch = fields(data)
        key = (header.get("topic", b""),) + tuple(
            ch.get(k, b"") for k in ("type", "md5sum", "message_definition", "callerid", "latching")
        )
        if key not in self.known:
            if not (key[0] and key[1] and key[2] and len(header.get("conn", b"")) == 4):
                return  # a damaged record (the index's): the chunks' own copy types it
            topic, ty, md5, msgdef, caller, latch = (v.decode(errors="replace") for v in key)
            self.known[key] = self.writer.add_connection(
                topic,
                _ros2_name(ty),
                msgdef=msgdef,
                md5sum=md5,
                callerid=caller or None,
                latching=int(latch) if latch.isdigit() else None,
            )
        self.conns[_U32.unpack(header["conn"])[0]] = self.known[key]

    def message(self, conn: int, t_ns: int, payload: bytes) -> None:
        wc = self.conns.get(conn)
        if wc is None:
            return  # a message before its connection record: cannot be typed
        self.writer.write(wc, t_ns, payload)
        self.count(wc.topic, t_ns)


def _ros1(path: Path, out: Path, skip: bool = False, progress=None) -> Recovered | None:
    """The chunks of a ROS 1 bag up to the first one that is cut or damaged, rewritten; and
    the records after a chunk left open (``rosbag record`` killed writes an uncompressed
    chunk's records straight to the file and its length only when it closes it: 0)."""
    from rosbags.rosbag1 import Writer

    from navtool.io.readers.bag1_fast import _U32, _decompress, _records, fields
    from navtool.io.readers.bag1_scan import _scan

    with open(path, "rb") as fh:
        data = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ)
    writer = Writer(out)
    writer.open()
    bag = _Bag1Copy(writer, progress)
    lost, damaged = "", 0
    try:
        _index_connections(data, bag)  # (a damaged chunk may have held a first record)
        records = _records(data, len(ROS1_MAGIC))
        while True:
            try:
                h, d0, dl = next(records)
            except StopIteration:
                break
            except ValueError:  # a record running past the end of the file
                lost = "the last chunk, cut off, dropped"
                break
            f = fields(bytes(h))
            op = f.get("op", b"\0")[:1]
            if op == b"\x07" and len(f.get("conn", b"")) == 4:  # outside a chunk
                bag.connection(f, bytes(data[d0 : d0 + dl]))
                continue
            if op == b"\x02" and len(f.get("conn", b"")) == 4 and len(f.get("time", b"")) == 8:
                sec, nsec = struct.unpack("<II", f["time"])
                bag.message(_U32.unpack(f["conn"])[0], sec * 10**9 + nsec, data[d0 : d0 + dl])
                continue
            if op != b"\x05":
                continue  # the bag header, index data: not needed
            try:
                buf = np.frombuffer(
                    _decompress(f.get("compression", b"none").decode(), data[d0 : d0 + dl]),
                    np.uint8,
                )
                conn, t, off, ln, crec = _scan(buf)
            except Exception:  # noqa: BLE001 - a damaged chunk: what came before it stands
                if skip:
                    damaged += 1
                    continue
                lost = "a damaged chunk and what follows it dropped"
                break
            for h0, hl2 in crec.tolist():
                (cl,) = _U32.unpack_from(buf, h0 + hl2)
                d = bytes(buf[h0 + hl2 + 4 : h0 + hl2 + 4 + cl])
                bag.connection(fields(bytes(buf[h0 : h0 + hl2])), d)
            for c, tt, o, ln1 in zip(conn.tolist(), t.tolist(), off.tolist(), ln.tolist()):
                bag.message(c, tt, bytes(buf[o : o + ln1]))
    finally:
        writer.close()
        data.close()
    return bag.recovered(out, lost, damaged)


def _index_connections(data, bag: _Bag1Copy) -> None:
    """The connection records of the bag's index, when it has one within the file: known
    before the chunks, so that a connection whose first chunk is the damaged one still types
    its messages in the chunks after it."""
    from navtool.io.readers.bag1_fast import _records, fields

    try:
        h, _, _ = next(_records(data, len(ROS1_MAGIC)))
        (pos,) = struct.unpack("<Q", fields(bytes(h))["index_pos"])
    except (StopIteration, ValueError, KeyError, struct.error):
        return
    if not 0 < pos < len(data):
        return
    try:
        for h, d0, dl in _records(data, pos):
            f = fields(bytes(h))
            if f.get("op", b"\0")[:1] == b"\x07" and len(f.get("conn", b"")) == 4:
                bag.connection(f, bytes(data[d0 : d0 + dl]))
    except ValueError:  # the index cut short: its records before the cut
        return


def _ros2_name(msgtype: str) -> str:
    pkg, _, name = msgtype.partition("/")
    return msgtype if "/msg/" in msgtype or not name else f"{pkg}/msg/{name}"


class _McapCopy(_Tally):
    """MCAP records rewritten as they are read, from one or more files into one: schemas and
    channels added once (by their content), each file's ids mapped to the writer's."""

    def __init__(self, writer, progress=None):
        super().__init__(progress)
        self.writer = writer
        self.known_s: dict[tuple, int] = {}
        self.known_c: dict[tuple, int] = {}
        self.next_file()

    def next_file(self) -> None:
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, tuple[int, str]] = {}

    def take(self, r) -> None:
        from mcap.records import Channel, Message, Metadata, Schema

        w = self.writer
        if isinstance(r, Schema):
            k = (r.name, r.encoding, bytes(r.data))
            if k not in self.known_s:
                self.known_s[k] = w.register_schema(r.name, r.encoding, r.data)
            self.schemas[r.id] = self.known_s[k]
        elif isinstance(r, Channel):
            sid = self.schemas.get(r.schema_id, 0)
            k = (r.topic, r.message_encoding, sid, tuple(sorted(r.metadata.items())))
            if k not in self.known_c:
                self.known_c[k] = w.register_channel(
                    r.topic, r.message_encoding, sid, dict(r.metadata)
                )
            self.channels[r.id] = (self.known_c[k], r.topic)
        elif isinstance(r, Message) and r.channel_id in self.channels:
            cid, topic = self.channels[r.channel_id]
            w.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
            self.count(topic, r.log_time)
        elif isinstance(r, Metadata):
            w.add_metadata(r.name, dict(r.metadata))


def _mcap(sources: list[Path], out: Path, skip: bool = False, progress=None) -> Recovered | None:
    """MCAP streams' schemas, channels, messages and metadata, each up to where it breaks off
    (and, ``skip``, around chunks whose checksum or decompression fails), into one file: a
    rosbag2 directory's split files in their order, its last one cut."""
    from mcap.records import Chunk, Header
    from mcap.stream_reader import StreamReader, breakup_chunk
    from mcap.writer import Writer

    lost, damaged, copy = "", 0, None
    with open(out, "wb") as dst:
        for source in sources:
            if copy is not None:
                copy.next_file()
            with open(source, "rb") as src:
                try:
                    for r in StreamReader(src, skip_magic=False, emit_chunks=True).records:
                        if isinstance(r, Header):
                            if copy is None:
                                writer = Writer(dst)
                                writer.start(profile=r.profile, library=r.library)
                                copy = _McapCopy(writer, progress)
                        elif copy is None:
                            break
                        elif isinstance(r, Chunk):
                            try:
                                inner = breakup_chunk(r, validate_crc=True)
                            except Exception:  # noqa: BLE001 - damaged (checksum, compression)
                                if not skip:
                                    raise
                                damaged += 1
                                continue
                            for q in inner:
                                copy.take(q)
                        else:
                            copy.take(r)
                except Exception:  # noqa: BLE001 - this stream breaks off: what came before stands
                    lost = "the records after the cut (the last chunk's) dropped"
        if copy is not None:
            copy.writer.finish()
    return None if copy is None else copy.recovered(out, lost, damaged)
