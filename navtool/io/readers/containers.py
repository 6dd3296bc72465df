"""The containers logs come in, read as raw payloads in bulk: one path for all.

``read_payloads(path, topics)`` gives, per wanted topic, the log times and the serialized
messages (equal-length rows when they are, which the numpy decoders of ``mcap_fast`` /
``decode_ros1`` take whole) for

- an MCAP file of any writer, chunked (zstd, lz4 or none): the chunk scan of ``mcap_fast``;
- a rosbag2 directory (``metadata.yaml`` + files): MCAP storage through the same scan for
  each file (split bags included), sqlite3 storage (``.db3``) by the compiled page reader
  ``db3_scan`` (sqlite's own loop for files it does not take); bags recorded compressed
  (zstd, file or message mode) through ``compressed``;
- a ``.db3`` file alone;
- a ROS 1 bag (uncompressed, bz2 or lz4 chunks): ``bag1_fast``, each chunk's messages
  through its index-data records (the compiled record scan for a chunk without a usable
  index), ROS 1 encoding (no per-message deserialization).

``copy_raw(path, out)`` writes every message of an MCAP file, a rosbag2 directory or a db3
file into a navtool MCAP without decoding it (db3 files carry no schemas, so they are
generated from the type store). ``copy_ros1(path, out)`` writes every message of a ROS 1 bag
converted to CDR, on its own topic with its own type (whole topics at once through
``layout.ros1_to_cdr_rows``, else rosbags' ``ros1_to_cdr`` message by message), as
``rosbags-convert`` does.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np

from navtool.io.readers import compressed
from navtool.io.readers.mcap_fast import FAST_TYPES, Payloads, pick


def kind(path: Path) -> str | None:
    """ "mcap", "rosbag2", "db3", "ros1" or None."""
    p = Path(path)
    if p.is_dir():
        return "rosbag2" if (p / "metadata.yaml").exists() or _bag_files(p) else None
    s = p.suffix.lower()
    return {".mcap": "mcap", ".db3": "db3", ".bag": "ros1"}.get(s)


def _bag_files(d: Path) -> list[Path]:
    """The storage files of a rosbag2 directory, in recording order (metadata.yaml's
    ``relative_file_paths``, else sorted names)."""
    info = compressed.bag_info(d)
    if info is not None:
        try:
            files = [d / f for f in info.get("relative_file_paths") or []]
            files = [f for f in files if f.exists()]
            if files:
                return files
        except (TypeError, ValueError):  # an odd metadata file: fall back to the listing
            pass
    return sorted(
        f
        for f in d.iterdir()
        if f.suffix in (".mcap", ".db3")
        or (f.suffix == ".zstd" and Path(f.stem).suffix in (".mcap", ".db3"))
    )


def files(path: Path) -> list[Path]:
    """The storage files to read: ``path`` itself, or a rosbag2 directory's files (those
    recorded file-compressed, decompressed once into a temporary directory)."""
    k = kind(path)
    if k != "rosbag2":
        return [Path(path)]
    return [compressed.plain_file(f) for f in _bag_files(Path(path))]


def _inflated(t: np.ndarray, pl: Payloads) -> tuple[np.ndarray, Payloads]:
    """One topic of a message-compressed bag with each message's zstd frame decompressed."""
    return _payloads([t], [compressed.inflate(pl.items())])


def _payloads(times: list[np.ndarray], chunks: list[list[bytes]]) -> tuple[np.ndarray, Payloads]:
    t = np.concatenate(times) if times else np.zeros(0, np.int64)
    items = [b for c in chunks for b in c]
    order = np.argsort(t, kind="stable")
    if len(order) and np.any(np.diff(t) < 0):
        t = t[order]
        items = [items[i] for i in order]
    lens = {len(b) for b in items}
    if len(lens) == 1:
        width = lens.pop()
        rows = np.frombuffer(b"".join(items), np.uint8).reshape(len(items), width)
        return t, Payloads(rows, None)
    return t, Payloads(None, items)


def db3_topics(paths: list[Path]) -> list[tuple[str, str]]:
    """(topic, type) of rosbag2 sqlite3 files, from their topics tables (first seen first)."""
    seen: dict[str, str] = {}
    for p in paths:
        con = sqlite3.connect(f"file:{p}?mode=ro", uri=True)
        try:
            for name, ty in con.execute("SELECT name, type FROM topics ORDER BY id"):
                seen.setdefault(name, ty)
        finally:
            con.close()
    return list(seen.items())


def mcap_topics(paths: list[Path]) -> list[tuple[str, str]] | None:
    """(topic, type) of the CDR channels of ROS 2 MCAP files (header profile "ros2"), from
    their summaries (first seen first); None when a file is of another profile or has no
    summary (rosbags' reader reads it, or says what is wrong with it)."""
    from mcap.reader import make_reader

    seen: dict[str, str] = {}
    for p in paths:
        with open(p, "rb") as fh:
            r = make_reader(fh)
            if r.get_header().profile != "ros2":
                return None
            summary = r.get_summary()
        if summary is None:
            return None
        for ch in summary.channels.values():
            sch = summary.schemas.get(ch.schema_id)
            if ch.message_encoding == "cdr" and sch is not None and sch.name:
                seen.setdefault(ch.topic, sch.name)
    return list(seen.items())


# db3 files whose topics read by the loader are kept for the copy into a fused output that
# follows (``keep_for_copy``), so no row is read twice: the kept payloads, and the page
# reader's location of every row when it took the file (the copy reads the others from it)
_kept: dict[Path, tuple[dict[str, tuple[np.ndarray, Payloads]], tuple | None] | None] = {}
# payload bytes the copy of a db3 holds before writing them out (a bag with cameras)
DB3_BATCH_BYTES = 64 << 20


def keep_for_copy(path: Path) -> None:
    """The next read of ``path``'s db3 files keeps the payloads it reads for ``copy_raw``
    (which takes them, once, and reads only the other topics)."""
    if kind(path) in ("db3", "rosbag2"):
        for f in files(path):
            if f.suffix == ".db3":
                _kept[f.resolve()] = None


def _rows_of(con, ids: dict[int, str], batch_bytes: int | None = None, path: Path | None = None):
    """{topic: (log times, Payloads)} of the topics ``ids`` (id → name), one pass over the
    messages table in storage order; with ``batch_bytes``, yielded whenever about that many
    payload bytes are held (else once, at the end). The file's pages are read by the
    compiled ``db3_scan`` when ``path`` is given and it takes the file, else sqlite hands
    over the rows."""
    if not ids:
        return
    if path is not None:
        from navtool.io.readers import db3_scan

        got = db3_scan.read(path, ids)
        if got is not None:
            yield from _scanned(got, ids, batch_bytes)
            return
    q = ",".join(str(i) for i in ids)
    got: dict[int, tuple[list, list]] = {i: ([], []) for i in ids}
    held = 0
    for tid, ts, data in con.execute(
        f"SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({q})"
    ):
        got[tid][0].append(ts)
        got[tid][1].append(data)
        if batch_bytes is not None:
            held += len(data)
            if held >= batch_bytes:
                yield _grouped(got, ids)
                got, held = {i: ([], []) for i in ids}, 0
    yield _grouped(got, ids)


def _scanned(got, ids: dict[int, str], batch_bytes: int | None):
    """``_rows_of``'s batches from ``db3_scan.read``'s rows (the same rows, order and
    batches as sqlite's loop gives)."""
    from navtool.io.readers import db3_scan

    tid, ts, ln = got[0], got[1], got[3]
    names: dict[str, list[int]] = {}  # a name with several topic ids (types): one stream
    for i, name in ids.items():
        names.setdefault(name, []).append(i)
    mine = np.flatnonzero(np.isin(tid, np.fromiter(ids, np.int64, len(ids))))  # (got: more)
    if batch_bytes is None or not len(mine):
        parts = [mine]
    else:  # a batch ends at the row whose data reaches batch_bytes, as the loop's does
        ends = []
        held = 0
        for k, n in enumerate(ln[mine].tolist()):
            held += n
            if held >= batch_bytes:
                ends.append(k + 1)
                held = 0
        parts = np.split(mine, ends)
    for part in parts:
        out = {}
        for name, its in names.items():
            sel = part[tid[part] == its[0]] if len(its) == 1 else part[np.isin(tid[part], its)]
            if not len(sel):
                continue
            t = ts[sel]
            rows, items = db3_scan.payloads(got, sel)
            if rows is None:
                out[name] = _payloads([t], [items])
                continue
            if np.any(np.diff(t) < 0):
                order = np.argsort(t, kind="stable")
                t, rows = t[order], rows[order]
            out[name] = (t, Payloads(rows, None))
        db3_scan.release(got)  # the batch's pages: copied out
        yield out


def _grouped(got: dict[int, tuple[list, list]], ids: dict[int, str]) -> dict:
    parts: dict[str, tuple[list, list]] = {}
    for tid in list(got):
        ts, ds = got.pop(tid)
        if ts:
            t, d = parts.setdefault(ids[tid], ([], []))
            t.append(np.asarray(ts, np.int64))
            d.append(ds)
    return {name: _payloads(t, d) for name, (t, d) in parts.items()}


def _db3(
    path: Path, topics: dict[str, str], inflate: bool = False
) -> dict[str, tuple[np.ndarray, Payloads]]:
    """``topics``' payloads of one db3 file (each message's zstd frame decompressed with
    ``inflate``: a message-compressed bag), kept for the copy when asked."""
    key = path.resolve()
    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        every = dict(con.execute("SELECT id, name FROM topics"))
        ids = {i: name for i, name in every.items() if name in topics}
        out, scan = {}, None
        if key in _kept and ids:
            # the rows of every topic located once: the copy then reads the others from it
            from navtool.io.readers import db3_scan

            scan = db3_scan.read(path, every)
        parts = _scanned(scan, ids, None) if scan is not None else _rows_of(con, ids, path=path)
        for part in parts:
            out.update(part)
    finally:
        con.close()
    if inflate:
        out = {k: _inflated(t, pl) for k, (t, pl) in out.items()}
    if key in _kept:
        _kept[key] = (dict(out), scan)
    return out


def read_payloads(path: Path, topics: dict[str, str]) -> tuple[str, dict] | None:
    """(encoding "cdr" | "ros1", {topic: (log time ns, Payloads)}) for ``topics``, or None
    for a container this module does not read (the generic reader takes it)."""
    from navtool.io.readers import mcap_fast

    k = kind(path)
    if k is None:
        return None
    if k == "ros1":
        from navtool.io.readers import bag1_fast

        return "ros1", bag1_fast.read_fast(Path(path), topics)
    parts: dict[str, list] = {}
    packed = k == "rosbag2" and compressed.mode(path) == "message"  # a zstd frame each
    for f in files(path):
        if f.suffix == ".db3":
            got = _db3(f, topics, packed)
        elif f.suffix == ".mcap":
            got = mcap_fast.read_fast(f, topics)
            if packed:
                got = {k: _inflated(t, p) for k, (t, p) in got.items()}
        else:
            continue
        for topic, (t, pl) in got.items():
            parts.setdefault(topic, []).append((np.asarray(t, np.int64), pl))
    # a split bag: its files' messages joined
    return "cdr", {topic: mcap_fast.merge(lst) for topic, lst in parts.items()}


def decode_ros1(rows: np.ndarray, msgtype: str) -> tuple[np.ndarray, str, dict] | None:
    """(header stamp ns, frame_id, {field: float64 array} of ``mcap_fast.USED``) from
    equal-length ROS 1 rows of a ``FAST_TYPES`` message: header (uint32 seq, uint32 sec,
    uint32 nsec, uint32 length + frame_id; seq absent in bags written from ROS 2
    definitions), then the fields packed without alignment (ROS 1 serialization)."""
    if msgtype not in FAST_TYPES or rows.shape[1] < 16:
        return None
    k, dtype = FAST_TYPES[msgtype]
    size = np.dtype(dtype).itemsize
    # std_msgs/Header of ROS 1 starts with uint32 seq; a bag written from ROS 2 definitions
    # (rosbags' converter, our own writer) has none: the row width tells which
    for s0 in (4, 0):
        slen = int(rows[0, s0 + 8 : s0 + 12].copy().view("<u4")[0])
        off = s0 + 12 + slen
        if rows.shape[1] == off + size * k:
            break
    else:
        return None
    if not np.all(rows[:, s0 + 8 : s0 + 12] == rows[0, s0 + 8 : s0 + 12]):
        return None
    sec = rows[:, s0 : s0 + 4].copy().view("<u4")[:, 0].astype(np.int64)
    nsec = rows[:, s0 + 4 : s0 + 8].copy().view("<u4")[:, 0].astype(np.int64)
    frame = bytes(rows[0, s0 + 12 : off]).decode(errors="replace")
    return sec * 1_000_000_000 + nsec, frame, pick(rows, off, msgtype)


# channel metadata of navtool's results in a fused MCAP (its /tf included): left out when that
# file is read or copied again as an input
RESULT_KEY, RESULT_VALUE = "navtool", "result"


def copy_raw(path: Path, out, skip_prefix: str = "/navtool/") -> bool:
    """Every message of ``path`` (MCAP file, rosbag2 directory, db3) into ``out`` (a
    ``McapOut``) as it is — an MCAP file's channels in any encoding, schemaless ones too, and
    its metadata and attachments (an earlier run's ``navtool.fuse`` / ``navtool.metrics``
    left out); topics under ``skip_prefix`` and channels marked as results (``RESULT_KEY``
    metadata: an earlier run's results, its /tf included) left out. False when
    the container is not one of those or an MCAP file has no summary (nothing written)."""
    from mcap.reader import make_reader

    if kind(path) not in ("mcap", "rosbag2", "db3"):
        return False
    if kind(path) == "rosbag2" and compressed.mode(path) == "message":
        compressed.copy_messages(Path(path), out, skip_prefix)  # stored bytes are not CDR
        return True
    fs = files(path)
    summaries = {}
    for f in fs:
        if f.suffix == ".mcap":
            with open(f, "rb") as fh:
                summaries[f] = make_reader(fh).get_summary()
            if summaries[f] is None:
                return False
    seen: dict[tuple, int] = {}  # one output channel per topic across a split bag's files

    def channel(ch, schema) -> int:
        key = (
            ch.topic,
            ch.message_encoding,
            schema.name if schema else "",
            schema.data if schema else b"",
        )
        if key not in seen:
            seen[key] = out.copy_channel(
                ch.topic, ch.message_encoding, schema, ch.metadata, cid=ch.id
            )
        return seen[key]

    for f in fs:
        if f.suffix == ".mcap":
            summ = summaries[f]
            cmap = {
                cid: channel(ch, summ.schemas.get(ch.schema_id))
                for cid, ch in summ.channels.items()
                if not ch.topic.startswith(skip_prefix)
                and ch.metadata.get(RESULT_KEY) != RESULT_VALUE
            }
            _copy_mcap(f, out, cmap, summ)
        elif f.suffix == ".db3":
            _copy_db3(f, out, skip_prefix)
    return True


def copies_whole(path: Path) -> bool:
    """``copy_raw`` or ``copy_ros1`` will copy every topic of ``path`` (so a caller need not
    decode what it only copies, such as reference topics)."""
    k = kind(path)
    if k in ("mcap", "rosbag2", "db3"):
        return True
    if k != "ros1":
        return False
    from navtool.io.readers import bag1_fast

    try:
        conns = bag1_fast.connections(Path(path)).values()
    except (OSError, ValueError, KeyError, StopIteration):
        return False
    return not any(_header_without_seq(d) for _, _, d in conns)


def copy_ros1(path: Path, out, skip_prefix: str = "/navtool/") -> bool:
    """Every message of a ROS 1 bag into ``out`` (a ``McapOut``) as ROS 2 CDR, on the bag's
    topics with its types: what ``rosbags-convert`` gives (a Header without seq, types the
    type store lacks taken from the bag's own definitions). False when ``path`` is not a ROS 1
    bag. A topic whose type cannot be converted is left out with a warning."""
    import warnings

    from rosbags.typesys import get_types_from_msg

    from navtool.io.codecs import layout
    from navtool.io.readers import bag1_fast

    if kind(path) != "ros1":
        return False
    conns = bag1_fast.connections(Path(path)).values()
    if any(_header_without_seq(msgdef) for _, _, msgdef in conns):
        return False  # not ROS 1's Header (a bag written from ROS 2 definitions): rosbags'
        # conversion assumes seq, so the caller writes the canonical streams instead
    ts = out.ts
    topics: dict[str, str] = {}
    for topic, ty, msgdef in conns:
        if topic.startswith(skip_prefix) or topic in topics:
            continue
        if ty not in ts.fielddefs:
            if ts is out.ts:  # the bag's own types in a copy: the shared store stays as it is
                from rosbags.typesys import Stores, get_typestore

                ts = get_typestore(Stores.EMPTY)
                ts.register(dict(out.ts.fielddefs))
            try:
                typs = get_types_from_msg(msgdef, ty)
                typs.pop("std_msgs/msg/Header", None)  # ROS 2's, without seq
                ts.register({k: v for k, v in typs.items() if k not in ts.fielddefs})
            except Exception as exc:  # noqa: BLE001 - rosbags raises several parser errors
                warnings.warn(f"{path}: {topic} [{ty}] not copied: {exc}", stacklevel=2)
                continue
        topics[topic] = ty
    defined: dict[str, bool] = {}  # topic → its channel written (False: left out)
    for batch in bag1_fast.iter_batches(Path(path), topics):  # bounded memory: cameras too
        for topic, (t, pl) in batch.items():
            ty = topics[topic]
            if topic not in defined:
                try:
                    definition, _ = ts.generate_msgdef(ty, ros_version=2)
                    ts.ros1_to_cdr(pl.items()[0] if pl.rows is None else pl.rows[0], ty)
                except Exception as exc:  # noqa: BLE001 - a definition that does not fit its bytes
                    warnings.warn(f"{path}: {topic} [{ty}] not copied: {exc}", stacklevel=2)
                    defined[topic] = False
                    continue
                out.channel(topic, ty, definition)
                defined[topic] = True
            if not defined[topic]:
                continue
            rows = pl.rows
            if rows is not None:  # whole batch at once when its messages share one layout
                first = bytes(ts.ros1_to_cdr(rows[0], ty))
                rows = layout.ros1_to_cdr_rows(rows, ty, ts.fielddefs, first)
            if rows is not None:
                out.write_rows(topic, ty, t, rows)
                continue
            for ti, raw in zip(t.tolist(), pl.items()):
                out.write_raw(topic, ty, ti, bytes(ts.ros1_to_cdr(raw, ty)))
    return True


def _header_without_seq(msgdef: str) -> bool:
    """The definition's std_msgs/Header has no ``uint32 seq`` (a bag written by a tool with ROS
    2 definitions; ROS 1's own Header always has it)."""
    _, sep, rest = msgdef.partition("MSG: std_msgs/Header")
    if not sep:
        return False
    section = rest.split("\n===", 1)[0].splitlines()
    return not any(ln.split("#", 1)[0].split() == ["uint32", "seq"] for ln in section)


def _copy_mcap(path: Path, out, cmap: dict[int, int], summary) -> None:
    """The records of the channels in ``cmap`` (input id → output id), the metadata and the
    attachments of one MCAP file. A chunk whose channels all keep their ids (the usual case:
    ``copy_raw`` asks for the input's ids) is copied as it is, compressed, with its message
    indexes; any other chunk is decompressed and its records re-chunked (a channel left out,
    a split bag's second file); a file without chunk indexes goes through the library's
    reader."""
    from mcap.reader import make_reader

    from navtool.io.readers.mcap_fast import chunk_data
    from navtool.io.readers.mcap_scan import scan

    indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        if indexes:
            import zstandard

            dz = zstandard.ZstdDecompressor()
            for ci in indexes:
                if _copies_as_is(ci, cmap):
                    fh.seek(ci.chunk_start_offset)
                    out.copy_chunk(fh.read(ci.chunk_length + ci.message_index_length), ci)
                else:
                    buf, cid, lt, pt, off, ln = scan(chunk_data(fh, ci, dz))
                    out.write_batch(cmap, cid, lt, pt, buf, off, ln)
        else:
            for _, ch, msg in reader.iter_messages():
                if ch.id in cmap:
                    n = len(msg.data)
                    out.write_batch(
                        cmap,
                        np.array([ch.id]),
                        np.array([msg.log_time]),
                        np.array([msg.publish_time]),
                        np.frombuffer(msg.data, np.uint8),
                        np.array([0]),
                        np.array([n]),
                    )
        for m in reader.iter_metadata():
            if not m.name.startswith(("navtool.fuse", "navtool.metrics")):
                out.metadata(m.name, dict(m.metadata))
        for att in reader.iter_attachments():
            out.attachment(att.name, att.media_type, att.data, att.log_time)


def _copies_as_is(ci, cmap: dict[int, int]) -> bool:
    """A chunk can be copied byte for byte: it has message indexes (they name its channels),
    every channel keeps its id, and the indexes follow the chunk within the span its index
    gives."""
    chans = ci.message_index_offsets
    if not chans or any(cmap.get(c) != c for c in chans):
        return False
    lo = ci.chunk_start_offset + ci.chunk_length
    return all(lo <= o < lo + ci.message_index_length for o in chans.values())


def _copy_db3(path: Path, out, skip_prefix: str, inflate: bool = False) -> None:
    """Every topic of a db3 file into ``out``: those the loader kept (``keep_for_copy``) as
    they are, the others read in one pass and written every ``DB3_BATCH_BYTES`` (a bag with
    cameras stays within memory); with ``inflate`` each message's zstd frame of the others
    decompressed (a bag recorded with ``--compression-mode message``)."""
    import warnings

    con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        listed = [
            (i, name, ty)
            for i, name, ty in con.execute("SELECT id, name, type FROM topics")
            if not name.startswith(skip_prefix)
        ]
        types = {name: ty for _, name, ty in listed}
        ids = {i: name for i, name, _ in listed}
        ok: dict[str, bool] = {}

        def write(topic: str, t: np.ndarray, pl: Payloads) -> None:
            ty = types[topic]
            if topic not in ok:
                try:
                    out.channel(topic, ty)  # its schema generated from the type store
                    ok[topic] = True
                except Exception:  # noqa: BLE001 - a type the store lacks: left out, said
                    warnings.warn(
                        f"{path}: topic {topic} ({ty}) not copied: no definition", stacklevel=3
                    )
                    ok[topic] = False
            if not ok[topic]:
                return
            if pl.rows is not None:
                out.write_rows(topic, ty, t, pl.rows)
            else:
                for ti, d in zip(t.tolist(), pl.items()):
                    out.write_raw(topic, ty, ti, d)

        kept, scan = _kept.pop(path.resolve(), None) or ({}, None)
        for topic, (t, pl) in kept.items():
            if topic in types:
                write(topic, t, pl)
        rest = {i: name for i, name in ids.items() if name not in kept}
        parts = (
            _scanned(scan, rest, DB3_BATCH_BYTES)
            if scan is not None and rest
            else _rows_of(con, rest, DB3_BATCH_BYTES, path)
        )
        for part in parts:
            for topic, (t, pl) in part.items():
                if inflate:  # (the kept payloads were inflated when read)
                    t, pl = _inflated(t, pl)
                write(topic, t, pl)
    finally:
        con.close()
