"""CAN frames recorded in a ROS bag (``can_msgs/Frame``: socketcan_bridge in ROS 1,
ros2_socketcan in ROS 2) decoded with a DBC through the ``[can]`` mapping, as a CAN log's
(``navtool.io.readers.can_read``).

Mapping keys beyond a CAN log's: ``[can] topic = "/can0/received_messages"`` (a name or a
list; default every can_msgs/Frame topic of the bag; ``bus`` does not apply: a topic is one
bus). Frames are stamped with their header
stamp (the driver's receive time, the bag's clock), or the bag's log time where the header
is zero or ``time = "log"``; error and remote frames are left out, bytes past ``dlc`` are
zero."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from navtool.errors import ConfigError, InputError
from navtool.io.codecs import ros_msgs as rm
from navtool.io.mapping import Mapping
from navtool.io.raw import RawLog


def can_topics(conns: dict[str, str], mapping: Mapping, path: Path) -> list[str]:
    """The bag's can_msgs/Frame topics to decode (``[can] topic`` or all)."""
    have = [t for t, ty in conns.items() if ty == rm.CAN_FRAME]
    want = (mapping.can or {}).get("topic")
    if want is None:
        return have
    wants = [want] if isinstance(want, str) else list(want)
    for w in wants:
        if w not in conns:
            raise ConfigError(
                f"[can] topic {w}: no such topic in {path}; its can_msgs/Frame topics: "
                f"{', '.join(have) or 'none'}"
            )
        if conns[w] != rm.CAN_FRAME:
            raise ConfigError(f"[can] topic {w}: of type {conns[w]}, not {rm.CAN_FRAME}")
    return wants


def _columns(path: Path, topics: list[str], reader, ts, log_time: bool):
    """(t_ns, id, data (n, 8), keep) of every frame of ``topics``, in bulk where the container
    allows it, else message by message."""
    from navtool.io.codecs import layout
    from navtool.io.readers import containers

    parts = []
    got = None
    if containers.kind(path) is not None:
        try:
            got = containers.read_payloads(Path(path), {t: rm.CAN_FRAME for t in topics})
        except Exception:  # noqa: BLE001 - the generic reader reads (or reports) it
            got = None
    done: set[str] = set()
    if got is not None:
        encoding, payloads = got
        for topic, (log_t, p) in payloads.items():
            rows = p.rows
            c = None
            if rows is not None:
                c = layout.decode_rows(rows, rm.CAN_FRAME, ts.fielddefs, ros1=encoding == "ros1")
            if c is None:
                continue
            stamp = layout.stamp_ns(c)
            t = np.where((stamp == 0) | log_time, log_t, stamp)
            keep = (c["is_error"] == 0) & (c["is_rtr"] == 0)
            parts.append((t, c["id"], c["data"], c["dlc"], keep))
            done.add(topic)
    rest = [cn for cn in reader.connections if cn.topic in topics and cn.topic not in done]
    if rest:
        t, ids, data, dlc, keep = [], [], [], [], []
        for conn, log_t, raw in reader.messages(connections=rest):
            m = reader.deserialize(raw, conn.msgtype)
            st = rm.stamp_ns(m.header.stamp)
            t.append(int(log_t) if st == 0 or log_time else st)
            ids.append(int(m.id))
            data.append(bytes(m.data)[:8].ljust(8, b"\0"))
            dlc.append(int(m.dlc))
            keep.append(not (m.is_error or m.is_rtr))
        if t:
            rows = np.frombuffer(b"".join(data), np.uint8).reshape(-1, 8)
            parts.append(
                (np.asarray(t, np.int64), np.asarray(ids), rows, np.asarray(dlc), np.array(keep))
            )
    if not parts:
        return None
    t, ids, data, dlc, keep = (np.concatenate([p[i] for p in parts]) for i in range(5))
    data = np.asarray(data, np.uint8).reshape(-1, 8).copy()
    data[np.arange(8)[None, :] >= np.minimum(dlc, 8)[:, None]] = 0  # bytes past the length
    return t.astype(np.int64), ids.astype(np.int64) & 0x1FFFFFFF, data, keep.astype(bool)


def read_bag_can(
    path: Path, reader, conns: dict[str, str], mapping: Mapping, ts, dbc: tuple[str, ...] = ()
) -> RawLog | None:
    """The streams the ``[can]`` mapping names, from the bag's can_msgs/Frame topics; None
    when the mapping has no ``[can]`` table or the bag no such topic."""
    from navtool.io.readers.can_files import Frames
    from navtool.io.readers.can_read import (
        check_can_map,
        dbc_paths,
        decode_frames,
        inferred_map,
    )

    if not mapping.can and not dbc:  # (with --dbc alone: the DBC's names say the signals)
        return None
    topics = can_topics(conns, mapping, path)
    if not topics:
        return None
    names = f"{path.name} ({', '.join(topics)})"
    if mapping.can:
        check_can_map(mapping.can, names)
        src = Path(mapping.source).parent if mapping.source != "default" else None
        dbcs = dbc_paths(mapping.can, ([src] if src else []) + [Path(path).parent], dbc)
    else:
        dbcs = [Path(d) for d in dbc]
    cols = _columns(path, topics, reader, ts, mapping.time == "log")
    if cols is None or not cols[3].any():
        raise InputError(f"{names}: no CAN data frames")
    t, ids, data, keep = (c[cols[3]] for c in cols)
    o = np.argsort(t, kind="stable")
    frames = Frames(t[o], np.zeros(len(t), np.int64), ids[o], data[o], [str(path)])
    if not mapping.can:
        can_map, said = inferred_map(frames, dbcs, names)
        log = decode_frames(frames, can_map, mapping.units, dbcs, Path(path).stem, names)
        log.metadata.setdefault("navtool.notes", {})["can_signals"] = (
            f"{names}: no [can] mapping: signals taken from {', '.join(d.name for d in dbcs)} "
            f"by their names and units ({said}); give --mapping FILE.toml with a [can] table "
            "to choose others"
        )
        return log
    can_map = {k: v for k, v in mapping.can.items() if k != "bus"}  # a topic is one bus
    return decode_frames(frames, can_map, mapping.units, dbcs, Path(path).stem, names)
