"""Re-containering an MCAP file's ROS 2 messages without decoding them: as a rosbag2
directory (MCAP or sqlite3 storage, rosbags' writer, what ``ros2 bag record`` makes) or as
a plain MCAP file with another chunk compression (the mcap library's writer). Used to test and
benchmark every container navtool reads with the same drive."""

from __future__ import annotations

from pathlib import Path


def _messages(src: Path):
    """(topic, msgtype, msgdef, log time, CDR bytes) in log-time order."""
    from mcap.reader import make_reader

    with open(src, "rb") as f:
        for sch, ch, m in make_reader(f).iter_messages(log_time_order=True):
            yield ch.topic, sch.name, sch.data.decode(), m.log_time, m.data


def to_rosbag2(src: Path, dst: Path, storage: str = "mcap") -> Path:
    """``dst`` (a new directory) as a rosbag2 bag with ``storage`` "mcap" or "sqlite3"."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg

    from navtool.io.codecs.typestore import typestore

    ts = typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    conns = {}
    with Writer(dst, version=8, storage_plugin=plugin) as w:
        for topic, ty, msgdef, t, data in _messages(src):
            if topic not in conns:
                if ty not in ts.types:
                    ts.register(get_types_from_msg(msgdef, ty))
                conns[topic] = w.add_connection(topic, ty, typestore=ts)
            w.write(conns[topic], t, data)
    return Path(dst)


def to_plain_mcap(src: Path, dst: Path, compression: str = "zstd", chunked: bool = True) -> Path:
    """``dst`` with the same channels, ``compression`` "zstd", "lz4" or "none"."""
    from mcap.writer import CompressionType, Writer

    comp = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD}.get(
        compression, CompressionType.NONE
    )
    with open(dst, "wb") as f:
        w = Writer(f, compression=comp, use_chunking=chunked)
        w.start(profile="ros2", library="navtool convert")
        schemas, chans = {}, {}
        for topic, ty, msgdef, t, data in _messages(src):
            if topic not in chans:
                if ty not in schemas:
                    schemas[ty] = w.register_schema(ty, "ros2msg", msgdef.encode())
                chans[topic] = w.register_channel(topic, "cdr", schemas[ty])
            w.add_message(chans[topic], log_time=t, data=data, publish_time=t)
        w.finish()
    return Path(dst)
