"""An MCAP writer for whole logs: messages come as numpy batches and are written in ~1 MiB
zstd chunks as they come, each chunk's message records and indexes built with numpy for all
its messages at once instead of one Python call per message.

Why: the mcap library's ``Writer.add_message`` costs ~10 µs of Python per message; a fused
1-hour log has ~900 000 (the copied input plus the results), so writing took longer than
fusing. Batches are written when they arrive, not collected: memory holds one batch (one
chunk of a copied input, one result topic), not the whole output (an 8 h log: ~4 GB less).
Chunks of different batches may overlap in time, as the MCAP spec allows (readers order
messages through the chunk and message indexes); within a batch messages keep their order,
sequence numbers count per channel. Every other record (header, schema, channel, chunk,
chunk index, statistics, metadata, attachments, summary offsets, footer) is encoded by the
mcap library's own ``mcap.records`` classes (MCAP spec, mcap.dev/spec): data section =
header, then schemas and channels as they are registered, chunks each followed by their
message indexes, attachments, metadata, data end; summary = schemas, channels, statistics,
chunk indexes, attachment and metadata indexes, then the summary offsets and the footer.
CRCs are written for chunks and the summary.
"""

from __future__ import annotations

import struct
import threading
import zlib
from typing import IO

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from navtool.io.readers.mcap_fast import byte_windows

MAGIC = b"\x89MCAP0\r\n"
CHUNK_BYTES = 1 << 20


_local = threading.local()


def _encode(part) -> tuple[np.ndarray, bytes, int, int]:
    """One chunk's message records assembled and compressed: (record offsets, zstd data,
    CRC-32 and size of the uncompressed records). zstd level 1: 2× faster than 3, ~10 %
    larger. A compressor per thread (they are not shared across threads)."""
    import zstandard

    cid, seq, lt, pt, buf, off, ln, size = part
    comp = getattr(_local, "comp", None)
    if comp is None:
        comp = _local.comp = zstandard.ZstdCompressor(level=1)
    out = np.empty(int(size.sum()), np.uint8)
    at = _records(buf, off, ln, cid, seq, lt, pt, out)
    return at, comp.compress(out), zlib.crc32(out), len(out)


# a message record's fixed part: opcode 0x05, record length (u64), channel id (u16),
# sequence (u32), log and publish time (u64); the payload follows (MCAP spec "Message")
_HEAD = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("lt", "<u8"), ("pt", "<u8")]
)


def _records(buf, off, ln, cid, seq, lt, pt, out):
    """Message records of messages in order into ``out`` (uint8, sized to fit them), their
    payloads ``buf[off : off + ln]``; returns each record's offset in ``out``. In numpy,
    without a compiled loop, so that writing an MCAP (``navtool ingest``) does not load numba
    (~0.5 s of import and target set-up): the fixed parts as one structured array, the
    payloads copied a length at a time (a chunk holds a few: one per topic, mostly). A
    payload outside ``buf`` (a damaged input's offsets) raises ValueError."""
    off, ln = np.asarray(off, np.int64), np.asarray(ln, np.int64)
    n = len(off)
    if n and (off.min() < 0 or ln.min() < 0 or int((off + ln).max()) > len(buf)):
        raise ValueError("a payload outside the buffer")
    at = np.zeros(n, np.int64)
    np.cumsum(31 + ln[:-1], out=at[1:])
    if n and int(at[-1] + 31 + ln[-1]) > len(out):
        raise ValueError("the records do not fit the output")
    head = np.empty(n, _HEAD)
    head["op"] = 0x05
    head["len"] = 22 + ln
    head["ch"], head["seq"], head["lt"], head["pt"] = cid, seq, lt, pt
    byte_windows(out, 31)[at] = head.view(np.uint8).reshape(n, 31)
    for width in np.unique(ln).tolist():
        if width:
            sel = np.flatnonzero(ln == width)
            byte_windows(out, width)[at[sel] + 31] = byte_windows(buf, width)[off[sel]]
    return at


def _record(rec) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return b.end()


class BulkMcapWriter:
    """``register_schema``/``register_channel`` as the mcap ``Writer``; ``add_batch`` takes
    arrays (channel id, log and publish time ns, payload offsets and lengths into a uint8
    buffer) and writes them, ``add`` one message (kept until ``finish``: for the few single
    messages); ``add_metadata``/``add_attachment``; ``finish`` writes the rest and the
    summary."""

    def __init__(self, fh: IO[bytes], profile: str = "ros2", library: str = "navtool"):
        self._fh = fh
        self._base = fh.tell()
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._singles: list[tuple[int, int, int, bytes]] = []
        self._metadata: list[Metadata] = []
        self._attachments: list[Attachment] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._seq: dict[int, int] = {}  # next sequence number per channel
        self._count: dict[int, int] = {}
        self._t = [None, None]  # first and last log time
        self._put(MAGIC)
        self._put(_record(Header(profile=profile, library=library)))

    def _put(self, data: bytes) -> int:
        """Write; returns the offset it was written at, from the file's start."""
        at = self._fh.tell() - self._base
        self._fh.write(data)
        return at

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = max(self._schemas, default=0) + 1
        self._schemas[sid] = Schema(id=sid, name=name, encoding=encoding, data=data)
        self._put(_record(self._schemas[sid]))
        return sid

    def register_channel(
        self,
        topic: str,
        message_encoding: str,
        schema_id: int,
        metadata: dict | None = None,
        cid: int | None = None,
    ) -> int:
        """A channel; ``cid``: the id wanted (a copied file's own, so its chunks can be
        copied as they are), used when free, else the next one."""
        if cid is None or cid in self._channels or not 0 <= cid < 65536:
            cid = max(self._channels, default=-1) + 1
        self._channels[cid] = Channel(
            id=cid,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self._put(_record(self._channels[cid]))
        return cid

    def add(self, cid: int, log_time: int, publish_time: int, data: bytes) -> None:
        self._singles.append((cid, int(log_time), int(publish_time), bytes(data)))

    def add_batch(self, cid, log_time, publish_time, buf, off, ln) -> None:
        """Write the messages (in the order given) as chunks of ~1 MiB."""
        n = len(log_time)
        if n == 0:
            return
        cid = np.full(n, cid, np.int64) if np.ndim(cid) == 0 else np.asarray(cid, np.int64)
        lt = np.asarray(log_time, np.int64)
        pt = np.asarray(publish_time, np.int64)
        buf = np.frombuffer(buf, np.uint8) if not isinstance(buf, np.ndarray) else buf
        off = np.asarray(off, np.int64)
        ln = np.asarray(ln, np.int64)
        # per-channel sequence numbers, continuing from earlier batches
        seq = np.empty(n, np.int64)
        for c in np.unique(cid).tolist():
            sel = cid == c
            k = int(sel.sum())
            s0 = self._seq.get(c, 0)
            seq[sel] = np.arange(s0, s0 + k)
            self._seq[c] = s0 + k
            self._count[c] = self._count.get(c, 0) + k
        lo, hi = int(lt.min()), int(lt.max())
        self._t = [lo, hi] if self._t[0] is None else [min(self._t[0], lo), max(self._t[1], hi)]
        size = 31 + ln
        group = np.cumsum(size) // CHUNK_BYTES
        bounds = np.r_[0, np.flatnonzero(np.diff(group)) + 1, n]
        parts = [
            (cid[a:b], seq[a:b], lt[a:b], pt[a:b], buf, off[a:b], ln[a:b], size[a:b])
            for a, b in zip(bounds[:-1], bounds[1:])
        ]
        if len(parts) < 3:
            for p in parts:
                self._chunk(p, _encode(p))
            return
        # chunks encoded (records assembled, compressed, CRC'd: all without the GIL) on two
        # threads, two ahead of the one being written, and written in order
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=2, thread_name_prefix="mcap-chunk") as pool:
            ahead = [pool.submit(_encode, p) for p in parts[:2]]
            for i, p in enumerate(parts):
                if i + 2 < len(parts):
                    ahead.append(pool.submit(_encode, parts[i + 2]))
                self._chunk(p, ahead[i].result())
                ahead[i] = None

    def _chunk(self, part, encoded) -> None:
        cid, _, lt, *_ = part
        at, data, crc, usize = encoded
        chunk = _record(
            Chunk(
                compression="zstd",
                data=data,
                message_start_time=int(lt.min()),
                message_end_time=int(lt.max()),
                uncompressed_crc=crc,
                uncompressed_size=usize,
            )
        )
        chunk_start = self._put(chunk)
        index_offsets = {}
        index_start = self._fh.tell() - self._base
        for ch in np.unique(cid).tolist():
            sel = cid == ch
            ent = np.empty(int(sel.sum()), dtype=[("t", "<u8"), ("o", "<u8")])
            ent["t"] = lt[sel]
            ent["o"] = at[sel]
            body = ent.tobytes()
            head = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(body), ch, len(body))
            index_offsets[ch] = self._put(head)
            self._put(body)
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=int(lt.min()),
                message_end_time=int(lt.max()),
                chunk_start_offset=chunk_start,
                chunk_length=len(chunk),
                message_index_offsets=index_offsets,
                message_index_length=self._fh.tell() - self._base - index_start,
                compression="zstd",
                compressed_size=len(data),
                uncompressed_size=usize,
            )
        )

    def add_raw_chunk(self, block: bytes, ci) -> None:
        """Another file's chunk record and its message index records (``block``: the bytes
        from ``ci.chunk_start_offset`` over ``ci.chunk_length + ci.message_index_length``;
        ``ci`` its ``mcap.records.ChunkIndex``) written as they are: no decompression, no
        re-encoding. Its channel ids must be this file's (``register_channel(cid=)``)."""
        at = self._put(block)
        base = ci.chunk_start_offset
        offsets = {ch: at + (o - base) for ch, o in ci.message_index_offsets.items()}
        for ch, o in ci.message_index_offsets.items():
            # message index record: opcode u8, length u64, channel u16, entries' bytes u32
            (nbytes,) = struct.unpack_from("<I", block, o - base + 11)
            self._count[ch] = self._count.get(ch, 0) + nbytes // 16
        lo, hi = int(ci.message_start_time), int(ci.message_end_time)
        self._t = [lo, hi] if self._t[0] is None else [min(self._t[0], lo), max(self._t[1], hi)]
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=lo,
                message_end_time=hi,
                chunk_start_offset=at,
                chunk_length=ci.chunk_length,
                message_index_offsets=offsets,
                message_index_length=ci.message_index_length,
                compression=ci.compression,
                compressed_size=ci.compressed_size,
                uncompressed_size=ci.uncompressed_size,
            )
        )

    def add_rows(self, cid: int, log_time, rows: np.ndarray) -> None:
        """Equal-length payloads as the rows of a (N, L) uint8 array."""
        rows = np.ascontiguousarray(rows, np.uint8)
        n, width = rows.shape
        off = np.arange(n, dtype=np.int64) * width
        self.add_batch(cid, log_time, log_time, rows.reshape(-1), off, np.full(n, width))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._metadata.append(Metadata(name=name, metadata=dict(data)))

    def add_attachment(self, create_time, log_time, name, media_type, data) -> None:
        self._attachments.append(
            Attachment(
                create_time=int(create_time),
                log_time=int(log_time),
                name=name,
                media_type=media_type,
                data=bytes(data),
            )
        )

    def finish(self) -> None:
        fh = self._fh
        put = self._put
        if self._singles:  # in time order, per channel
            sing = sorted(self._singles, key=lambda m: m[1])
            self._singles = []
            c, lt, pt, data = zip(*sing)
            ln = np.array([len(d) for d in data], np.int64)
            buf = np.frombuffer(b"".join(data), np.uint8)
            off = np.r_[0, np.cumsum(ln)[:-1]].astype(np.int64)
            self.add_batch(np.array(c, np.int64), np.array(lt), np.array(pt), buf, off, ln)
        base = self._base
        chunk_indexes = self._chunk_indexes
        att_idx, md_idx = [], []
        for at_ in self._attachments:
            r = _record(at_)
            att_idx.append(
                AttachmentIndex(
                    offset=put(r),
                    length=len(r),
                    log_time=at_.log_time,
                    create_time=at_.create_time,
                    data_size=len(at_.data),
                    name=at_.name,
                    media_type=at_.media_type,
                )
            )
        for md in self._metadata:
            r = _record(md)
            md_idx.append(MetadataIndex(offset=put(r), length=len(r), name=md.name))
        put(_record(DataEnd(data_section_crc=0)))
        summary_start = fh.tell() - base
        groups = [
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (
                Opcode.STATISTICS,
                [
                    Statistics(
                        message_count=sum(self._count.values()),
                        schema_count=len(self._schemas),
                        channel_count=len(self._channels),
                        attachment_count=len(self._attachments),
                        metadata_count=len(self._metadata),
                        chunk_count=len(chunk_indexes),
                        message_start_time=self._t[0] or 0,
                        message_end_time=self._t[1] or 0,
                        channel_message_counts=dict(self._count),
                    )
                ],
            ),
            (Opcode.CHUNK_INDEX, chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, att_idx),
            (Opcode.METADATA_INDEX, md_idx),
        ]
        summary = bytearray()
        offsets = []
        for opcode, recs in groups:
            start = len(summary)
            for rec in recs:
                summary += _record(rec)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + start,
                    group_length=len(summary) - start,
                )
            )
        summary_offset_start = summary_start + len(summary)
        for so in offsets:
            summary += _record(so)
        crc = zlib.crc32(bytes(summary))
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc
        )
        fh.write(bytes(summary))
        fh.write(
            _record(
                Footer(
                    summary_start=summary_start,
                    summary_offset_start=summary_offset_start,
                    summary_crc=crc,
                )
            )
        )
        fh.write(MAGIC)
