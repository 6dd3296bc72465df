"""An MCAP writer for whole logs at once: messages are collected as numpy batches, sorted by
log time and written in ~1 MiB zstd chunks, each message record and message index built by
a compiled loop instead of one Python call per message.

Why: the mcap library's ``Writer.add_message`` costs ~10 µs of Python per message; a fused
1-hour log has ~900 000 (the copied input plus the results), so writing took longer than
fusing. Every other record (header, schema, channel, chunk, chunk index, statistics,
metadata, attachments, summary offsets, footer) is encoded by the mcap library's own
``mcap.records`` classes, in the layout its ``Writer`` uses (MCAP spec, mcap.dev/spec): data
section = header, schemas, channels, chunks each followed by their message indexes,
attachments, metadata, data end; summary = schemas, channels, statistics, chunk indexes,
attachment and metadata indexes, then the summary offsets and the footer. CRCs are written
for chunks and the summary.
"""

from __future__ import annotations

import struct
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

from navtool.jit import njit

MAGIC = b"\x89MCAP0\r\n"
CHUNK_BYTES = 1 << 20


@njit(cache=True)
def _put(out, pos, value, nbytes):
    for k in range(nbytes):
        out[pos + k] = (value >> (8 * k)) & 0xFF


@njit(cache=True)
def _records(buf, off, ln, cid, seq, lt, pt, out):
    """Message records (opcode 0x05, length, channel u16, sequence u32, log and publish time
    u64, data) of messages in order into ``out``; returns each record's offset in it."""
    at = np.empty(len(off), np.int64)
    pos = 0
    for i in range(len(off)):
        at[i] = pos
        n = ln[i]
        out[pos] = 0x05
        _put(out, pos + 1, np.int64(22 + n), 8)
        _put(out, pos + 9, cid[i], 2)
        _put(out, pos + 11, seq[i], 4)
        _put(out, pos + 15, lt[i], 8)
        _put(out, pos + 23, pt[i], 8)
        o = off[i]
        for k in range(n):
            out[pos + 31 + k] = buf[o + k]
        pos += 31 + n
    return at


def _record(rec) -> bytes:
    b = RecordBuilder()
    rec.write(b)
    return b.end()


class BulkMcapWriter:
    """``register_schema``/``register_channel`` as the mcap ``Writer``; ``add_batch`` takes
    arrays (channel id, log and publish time ns, payload offsets and lengths into a uint8
    buffer), ``add`` one message; ``add_metadata``/``add_attachment``; ``finish`` writes
    everything (messages sorted by log time, sequence numbers per channel in that order)."""

    def __init__(self, fh: IO[bytes], profile: str = "ros2", library: str = "navtool"):
        self._fh = fh
        self._profile, self._library = profile, library
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._batches: list[tuple] = []
        self._singles: list[tuple[int, int, int, bytes]] = []
        self._metadata: list[Metadata] = []
        self._attachments: list[Attachment] = []

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        self._schemas[sid] = Schema(id=sid, name=name, encoding=encoding, data=data)
        return sid

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict | None = None
    ) -> int:
        cid = len(self._channels)
        self._channels[cid] = Channel(
            id=cid,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        return cid

    def add(self, cid: int, log_time: int, publish_time: int, data: bytes) -> None:
        self._singles.append((cid, int(log_time), int(publish_time), bytes(data)))

    def add_batch(self, cid, log_time, publish_time, buf, off, ln) -> None:
        n = len(log_time)
        if n == 0:
            return
        c = np.full(n, cid, np.int64) if np.ndim(cid) == 0 else np.asarray(cid, np.int64)
        self._batches.append(
            (
                c,
                np.asarray(log_time, np.int64),
                np.asarray(publish_time, np.int64),
                np.frombuffer(buf, np.uint8) if not isinstance(buf, np.ndarray) else buf,
                np.asarray(off, np.int64),
                np.asarray(ln, np.int64),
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

    def _messages(self):
        if self._singles:
            c, lt, pt, data = zip(*self._singles)
            ln = np.array([len(d) for d in data], np.int64)
            buf = np.frombuffer(b"".join(data), np.uint8)
            off = np.r_[0, np.cumsum(ln)[:-1]].astype(np.int64)
            self._batches.append((np.array(c, np.int64), np.array(lt), np.array(pt), buf, off, ln))
            self._singles = []
        if not self._batches:
            e = np.zeros(0, np.int64)
            return e, e, e, np.zeros(0, np.uint8), e, e
        bufs = [b[3] for b in self._batches]
        base = np.r_[0, np.cumsum([len(b) for b in bufs])[:-1]]
        cid = np.concatenate([b[0] for b in self._batches])
        lt = np.concatenate([b[1] for b in self._batches])
        pt = np.concatenate([b[2] for b in self._batches])
        off = np.concatenate([b[4] + o for b, o in zip(self._batches, base)])
        ln = np.concatenate([b[5] for b in self._batches])
        buf = np.concatenate(bufs) if len(bufs) > 1 else bufs[0]
        self._batches = []  # the per-batch buffers are copied: let them go
        del bufs
        order = np.argsort(lt, kind="stable")
        return cid[order], lt[order], pt[order], buf, off[order], ln[order]

    def finish(self) -> None:
        import zstandard

        fh = self._fh
        cid, lt, pt, buf, off, ln = self._messages()
        # per-channel sequence numbers in time order
        seq = np.zeros(len(cid), np.int64)
        by = np.argsort(cid, kind="stable")
        starts = np.r_[0, np.flatnonzero(np.diff(cid[by])) + 1]
        counts = np.diff(np.r_[starts, len(by)])
        seq[by] = np.arange(len(by)) - np.repeat(starts, counts)
        base = fh.tell()

        def put(data: bytes) -> int:
            """Write; returns the offset it was written at, from the file's start."""
            at = fh.tell() - base
            fh.write(data)
            return at

        put(MAGIC)
        put(_record(Header(profile=self._profile, library=self._library)))
        for rec in (*self._schemas.values(), *self._channels.values()):
            put(_record(rec))
        size = 31 + ln
        group = np.cumsum(size) // CHUNK_BYTES
        bounds = np.r_[0, np.flatnonzero(np.diff(group)) + 1, len(ln)] if len(ln) else [0]
        comp = zstandard.ZstdCompressor(level=1)  # 2× faster than 3, ~10 % larger
        chunk_indexes = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            out = np.empty(int(size[a:b].sum()), np.uint8)
            at = _records(buf, off[a:b], ln[a:b], cid[a:b], seq[a:b], lt[a:b], pt[a:b], out)
            raw = out.tobytes()
            data = comp.compress(raw)
            chunk = _record(
                Chunk(
                    compression="zstd",
                    data=data,
                    message_start_time=int(lt[a:b].min()),
                    message_end_time=int(lt[a:b].max()),
                    uncompressed_crc=zlib.crc32(raw),
                    uncompressed_size=len(raw),
                )
            )
            chunk_start = put(chunk)
            index_offsets = {}
            index_start = fh.tell() - base
            c = cid[a:b]
            for ch in np.unique(c).tolist():
                sel = c == ch
                ent = np.empty(int(sel.sum()), dtype=[("t", "<u8"), ("o", "<u8")])
                ent["t"] = lt[a:b][sel]
                ent["o"] = at[sel]
                body = ent.tobytes()
                head = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(body), ch, len(body))
                index_offsets[ch] = put(head)
                put(body)
            chunk_indexes.append(
                ChunkIndex(
                    message_start_time=int(lt[a:b].min()),
                    message_end_time=int(lt[a:b].max()),
                    chunk_start_offset=chunk_start,
                    chunk_length=len(chunk),
                    message_index_offsets=index_offsets,
                    message_index_length=fh.tell() - base - index_start,
                    compression="zstd",
                    compressed_size=len(data),
                    uncompressed_size=len(raw),
                )
            )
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
                        message_count=len(lt),
                        schema_count=len(self._schemas),
                        channel_count=len(self._channels),
                        attachment_count=len(self._attachments),
                        metadata_count=len(self._metadata),
                        chunk_count=len(chunk_indexes),
                        message_start_time=int(lt.min()) if len(lt) else 0,
                        message_end_time=int(lt.max()) if len(lt) else 0,
                        channel_message_counts={
                            int(k): int(v) for k, v in zip(*np.unique(cid, return_counts=True))
                        },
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
