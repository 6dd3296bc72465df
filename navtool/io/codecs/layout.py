"""Every message of a topic decoded at once, for any message type, from its definition.

A topic's messages usually share one layout: the same frame names, the same sequence lengths
(empty satellite lists, nine covariance numbers). Then each field sits at the same byte
offset in every message, and the whole topic is a (n, width) byte array whose columns are the
fields. ``decode_rows`` derives that layout from the message definition (a rosbags typestore's
field definitions) and the first message, checks that every message has it (the same string
contents and sequence lengths, the same width), and returns each field as a numpy column.
When the messages differ (a frame name changes, a list grows), it returns None and the caller
decodes message by message.

Serializations: ROS 2 CDR (little endian; each primitive aligned to its size, up to 8, from
the start of the payload after the 4-byte encapsulation header; a sequence's elements aligned
only when it is not empty, as rosbags and rmw do) and ROS 1 (no alignment, no header; a
std_msgs/Header starts with uint32 seq unless the bag was written from ROS 2 definitions).
"""

from __future__ import annotations

import numpy as np

from navtool.io.codecs.cdr_fast import _Layout

# rosbags' Nodetype values (rosbags.interfaces.Nodetype): BASE, NAME, ARRAY, SEQUENCE
_BASE, _NAME, _ARRAY, _SEQUENCE = 1, 2, 3, 4
_DTYPES = {
    "bool": "u1", "byte": "u1", "char": "u1", "int8": "i1", "uint8": "u1",
    "int16": "<i2", "uint16": "<u2", "int32": "<i4", "uint32": "<u4",
    "int64": "<i8", "uint64": "<u8", "float32": "<f4", "float64": "<f8",
}  # fmt: skip
HEADER = "std_msgs/msg/Header"


class _Unsupported(Exception):
    """The first message does not fit its definition (truncated, another type)."""


class _Builder:
    """Walks a message definition along the first message's bytes, recording every field's
    offset in a ``_Layout`` (strings and sequence lengths as constants every row must share)."""

    def __init__(self, fielddefs, body: np.ndarray, ros1: bool, header_seq: bool):
        self.defs = fielddefs
        self.body = body
        self.ros1 = ros1
        self.header_seq = header_seq
        self.lay = _Layout(align=not ros1)
        self.strings: dict[str, str] = {}  # the first message's strings, by path
        self.in_array = False  # inside an array/sequence: a field of length 1 stays (n, 1)

    def u32_at(self) -> int:
        self.lay.align(4)
        p = self.lay.pos
        if p + 4 > len(self.body):
            raise _Unsupported
        return int(self.body[p : p + 4].view("<u4")[0])

    def string(self, name: str) -> None:
        n = self.u32_at()
        p = self.lay.pos
        end = p + 4 + n
        if end > len(self.body) or (not self.ros1 and (n < 1 or self.body[end - 1] != 0)):
            raise _Unsupported
        raw = bytes(self.body[p + 4 : end])
        self.lay.raw(np.frombuffer(np.uint32(n).tobytes() + raw, np.uint8))
        self.strings[name] = raw.rstrip(b"\0").decode(errors="replace")

    def base(self, name: str, typ: str, count: int) -> None:
        if typ in ("string", "wstring"):
            if typ == "wstring":
                raise _Unsupported
            for i in range(count):
                self.string(name if count == 1 else f"{name}[{i}]")
            return
        self.lay.field(name, _DTYPES[typ], count)
        if count == 1 and not self.in_array:
            self.lay.scalars.add(name)

    def element(self, name: str, desc, count: int) -> None:
        kind, spec = desc
        if kind == _BASE:
            self.in_array = True
            self.base(name, spec[0], count)
            self.in_array = False
        elif kind == _NAME:
            for i in range(count):
                self.message(spec, f"{name}[{i}]." if count > 1 else f"{name}.")
        else:
            raise _Unsupported  # nested arrays do not exist in ROS definitions

    def message(self, msgtype: str, prefix: str = "") -> None:
        if msgtype not in self.defs:
            raise _Unsupported
        if self.ros1 and self.header_seq and msgtype == HEADER:
            self.lay.field(f"{prefix}seq", "<u4")
        for fname, (kind, spec) in self.defs[msgtype][1]:
            name = prefix + fname
            if kind == _BASE:
                self.base(name, spec[0], 1)
            elif kind == _NAME:
                self.message(spec, name + ".")
            elif kind == _ARRAY:
                sub, count = spec
                self.element(name, sub, count)
            elif kind == _SEQUENCE:
                sub, _ = spec
                count = self.u32_at()
                self.lay.const("<u4", count)
                if count:
                    self.element(name, sub, count)
                elif sub[0] == _BASE and sub[1][0] not in ("string", "wstring"):
                    self.lay.empty(name, _DTYPES[sub[1][0]])
            else:
                raise _Unsupported


def _row_layout(rows: np.ndarray, msgtype: str, fielddefs, ros1: bool) -> _Builder | None:
    """The layout every row of ``rows`` shares (a walked ``_Builder``: fields, strings and
    sequence lengths of the first message, the width of all), or None."""
    if rows.ndim != 2 or len(rows) == 0:
        return None
    start = 0 if ros1 else 4
    for seq in (True, False) if ros1 else (False,):
        b = _Builder(fielddefs, rows[0, start:], ros1, seq)
        try:
            b.message(msgtype)
        except (_Unsupported, KeyError):
            continue
        if b.lay.pos == rows.shape[1] - start and b.lay.same_constants(rows):
            return b
    return None


def decode_rows(
    rows: np.ndarray, msgtype: str, fielddefs, ros1: bool = False
) -> dict[str, np.ndarray] | None:
    """{field path: column} for (n, width) rows of ``msgtype`` (CDR payloads with their
    4-byte header, or ROS 1 payloads): scalars as (n,), arrays and sequences as (n, k); the
    paths are dotted ("status.satellites_used", "header.stamp.sec"), strings are left out
    (they are the same in every row: ``frame`` has the first header's frame_id). None when
    the rows do not share one layout. ``fielddefs``: a rosbags typestore's ``fielddefs``."""
    b = _row_layout(rows, msgtype, fielddefs, ros1)
    if b is None:
        return None
    out = b.lay.decode(rows)
    if out is None:
        return None
    if "header.frame_id" in b.strings:
        out["frame"] = b.strings["header.frame_id"]
    return out


def stamp_ns(cols: dict[str, np.ndarray], prefix: str = "header.stamp.") -> np.ndarray:
    """The header stamps (int64 ns) of decoded columns (``sec``/``nanosec``, ROS 1 ``nsec``)."""
    sec = cols[prefix + "sec"].astype(np.int64)
    ns = cols.get(prefix + "nanosec", cols.get(prefix + "nsec"))
    return sec * 1_000_000_000 + ns.astype(np.int64)


def ros1_to_cdr_rows(rows: np.ndarray, msgtype: str, fielddefs, first_cdr: bytes):
    """ROS 1 payloads (n, width) of one topic as CDR payloads (n, width'), whole topic: the
    CDR layout of ``first_cdr`` (the first message converted by rosbags' ``ros1_to_cdr``: it
    fixes the strings and sequence lengths every row shares) filled with the ROS 1 rows'
    field bytes, copied as runs of bytes contiguous in both layouts (an IMU message: its
    stamp, and its 37 float64 as one run) rather than field by field. ``fielddefs``: ROS 2
    definitions (a Header without seq). None when the rows do not share one layout, or when
    the first converted row differs from ``first_cdr`` (then the caller converts message by
    message)."""
    src = _row_layout(rows, msgtype, fielddefs, ros1=True)
    first = np.frombuffer(first_cdr, np.uint8)
    if src is None or len(first) < 4 or first[1] != 1:  # little-endian CDR only
        return None
    b = _Builder(fielddefs, first[4:], False, False)
    try:
        b.message(msgtype)
    except (_Unsupported, KeyError):
        return None
    if b.lay.pos != len(first) - 4:
        return None
    at = {name: off for name, off, _ in src.lay.parts if name != "<const>"}
    runs: list[list[int]] = []  # [CDR offset, ROS 1 offset, length]
    for name, off, p in b.lay.parts:
        if name == "<const>":
            continue
        if name not in at:
            return None
        dtype, count = p
        size = np.dtype(dtype).itemsize * count
        if runs and runs[-1][0] + runs[-1][2] == off and runs[-1][1] + runs[-1][2] == at[name]:
            runs[-1][2] += size
        elif size:
            runs.append([off, at[name], size])
    out = np.zeros((len(rows), 4 + b.lay.pos), np.uint8)
    out[:, 1] = 1  # CDR little endian (as ``_Layout.encode``)
    body = out[:, 4:]
    for name, off, p in b.lay.parts:
        if name == "<const>":
            body[:, off : off + len(p)] = p
    for dst, s0, size in runs:
        body[:, dst : dst + size] = rows[:, s0 : s0 + size]
    return out if np.array_equal(out[0], first) else None
