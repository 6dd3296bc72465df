"""Writing pure ROS 2 CDR MCAP files, atomically (temporary file in the target folder, then
rename), so that a crash never leaves a half-written output under the final name."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from navtool.errors import InputError
from navtool.io.codecs.typestore import typestore
from navtool.io.writers.mcap_bulk import BulkMcapWriter


class McapOut:
    """start → write → finish, with channels registered on first use.

    ``write(topic, msgtype, log_time_ns, msg)`` takes a rosbags message object;
    ``write_raw`` takes already serialized CDR bytes (copying an input file's records).
    """

    def __init__(self, path: str | Path, msg_dirs: tuple[str, ...] = ()):
        self.path = Path(path)
        self.ts = typestore(msg_dirs)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._copied_schemas: dict[tuple, int] = {}
        self._tmp: str | None = None
        # channel metadata of the channels registered from now on (``write_fused`` marks its
        # results, so that a fused file given again as input has them left out, /tf too)
        self.channel_metadata: dict[str, str] = {}

    def __enter__(self) -> McapOut:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, self._tmp = tempfile.mkstemp(
            prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent
        )
        self._fh = os.fdopen(fd, "wb")
        self._w = BulkMcapWriter(self._fh, profile="ros2", library="navtool")
        return self

    def schema(self, msgtype: str, definition: str | None = None) -> int:
        if msgtype not in self._schemas:
            if definition is None:
                definition, _ = self.ts.generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._w.register_schema(
                msgtype, "ros2msg", definition.encode()
            )
        return self._schemas[msgtype]

    def channel(self, topic: str, msgtype: str, definition: str | None = None) -> int:
        key = (topic, msgtype)
        if key not in self._channels:
            sid = self.schema(msgtype, definition)
            self._channels[key] = self._w.register_channel(
                topic, "cdr", sid, dict(self.channel_metadata)
            )
        return self._channels[key]

    def copy_channel(
        self, topic: str, message_encoding: str, schema, metadata: dict, cid: int | None = None
    ) -> int:
        """A channel of another MCAP file as it is (any encoding; ``schema`` is its
        ``mcap.records.Schema`` or None for a schemaless channel); ``cid``: its id there, kept
        when free (then its chunks are copied as they are: ``copy_chunk``)."""
        sid = 0
        if schema is not None:
            key = ("\0copy", schema.name, schema.encoding, bytes(schema.data))
            if key not in self._copied_schemas:
                self._copied_schemas[key] = self._w.register_schema(
                    schema.name, schema.encoding, bytes(schema.data)
                )
            sid = self._copied_schemas[key]
        return self._w.register_channel(topic, message_encoding, sid, dict(metadata), cid)

    def copy_chunk(self, block: bytes, chunk_index) -> None:
        """Another file's chunk and its message indexes, as they are
        (``BulkMcapWriter.add_raw_chunk``)."""
        self._w.add_raw_chunk(block, chunk_index)

    def write_raw(
        self,
        topic: str,
        msgtype: str,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int | None = None,
        definition: str | None = None,
    ) -> None:
        cid = self.channel(topic, msgtype, definition)
        pt = publish_time_ns if publish_time_ns is not None else log_time_ns
        self._w.add(cid, int(log_time_ns), int(pt), data)

    def write_rows(self, topic: str, msgtype: str, t_ns: np.ndarray, rows: np.ndarray) -> None:
        """Many serialized messages of equal length at once: the rows of (N, L) uint8."""
        self._w.add_rows(self.channel(topic, msgtype), t_ns, rows)

    def write_batch(self, cid_map: dict[int, int], cid, lt, pt, buf, off, ln) -> None:
        """Records scanned from another file's chunk (``mcap_fast.iter_chunks``): their channel
        ids mapped through ``cid_map`` (ids not in it are dropped)."""
        lut = np.full(max(max(cid_map, default=0), int(cid.max(initial=0))) + 1, -1, np.int64)
        for a, b in cid_map.items():
            lut[a] = b
        new = lut[cid]
        keep = new >= 0
        if keep.any():
            self._w.add_batch(new[keep], lt[keep], pt[keep], buf, off[keep], ln[keep])

    def write(self, topic: str, msgtype: str, log_time_ns: int, msg: Any) -> None:
        self.write_raw(topic, msgtype, log_time_ns, bytes(self.ts.serialize_cdr(msg, msgtype)))

    def write_many(self, topic: str, msgtype: str, items: Iterable[tuple[int, Any]]) -> None:
        for t, msg in items:
            self.write(topic, msgtype, t, msg)

    def metadata(self, name: str, data: dict[str, Any]) -> None:
        self._w.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def attachment(self, name: str, media_type: str, data: bytes, log_time_ns: int = 0) -> None:
        self._w.add_attachment(int(log_time_ns), int(log_time_ns), name, media_type, data)

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self._w.finish()
            self._fh.close()
            if exc_type is None:
                umask = os.umask(0)
                os.umask(umask)
                os.chmod(self._tmp, 0o666 & ~umask)  # mkstemp makes 0600
                os.replace(self._tmp, self.path)
        finally:
            if self._tmp and os.path.exists(self._tmp):
                os.unlink(self._tmp)


def check_output_path(out: Path, inputs: Iterable[Path]) -> None:
    """Refuse to overwrite an input: inputs are never modified."""
    o = Path(out).resolve()
    for i in inputs:
        if Path(i).resolve() == o:
            raise InputError(
                f"output {out} is also an input; inputs are never modified, "
                "choose another output name"
            )
