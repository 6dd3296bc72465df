"""Writing a Recording as a ROS 1 bag (to show and test that format), through rosbags."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from navtool.io.codecs.typestore import typestore
from navtool.io.recording import write_streams
from navtool.model import Recording


class _Bag1Out:
    """The subset of ``McapOut``'s interface that ``write_streams`` uses, for ROS 1 bags.

    Messages are built with the ROS 2 type store (``ts``, as for MCAP) and written in ROS 1
    serialization with ROS 1 definitions: a std_msgs/Header with ``seq`` (what rosbag, rqt
    and every ROS 1 node expect, md5sums included), through rosbags' ``cdr_to_ros1``."""

    def __init__(self, writer, ts):
        self._w = writer
        self.ts = ts
        self._ts1 = _ros1_store(ts)
        self._conns: dict[str, object] = {}

    def write(self, topic: str, msgtype: str, log_time_ns: int, msg) -> None:
        if topic not in self._conns:
            self._conns[topic] = self._w.add_connection(topic, msgtype, typestore=self._ts1)
        raw = self.ts.cdr_to_ros1(self.ts.serialize_cdr(msg, msgtype), msgtype)
        self._w.write(self._conns[topic], int(log_time_ns), bytes(raw))

    def write_many(self, topic, msgtype, items) -> None:
        for t, m in items:
            self.write(topic, msgtype, t, m)

    def metadata(self, name, data) -> None:  # ROS 1 bags have no metadata records
        pass


def _ros1_store(ts):
    """ROS 1 Noetic's types plus those of ``ts`` Noetic lacks (ackermann_msgs, gps_msgs, a
    user's), with Noetic's Header."""
    from rosbags.typesys import Stores, get_typestore

    ts1 = get_typestore(Stores.ROS1_NOETIC)
    ts1.register({k: v for k, v in ts.fielddefs.items() if k not in ts1.fielddefs})
    return ts1


def write_ros1_bag(rec: Recording, path: str | Path, compression: str = "lz4") -> Path:
    """Write ``rec`` on the canonical topics as a ROS 1 bag (atomic rename), its chunks
    compressed with ``compression``: "lz4", "bz2" or "none" (``rosbag record``'s default)."""
    from rosbags.rosbag1 import Writer

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".bag", dir=path.parent)
    os.close(fd)
    os.unlink(tmp)  # the rosbags writer refuses to overwrite
    try:
        w = Writer(Path(tmp))
        if compression != "none":  # rosbag's own chunk compression
            w.set_compression(Writer.CompressionFormat[compression.upper()])
        with w:
            write_streams(_Bag1Out(w, typestore()), rec)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
