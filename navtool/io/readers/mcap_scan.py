"""The record scan of a decompressed MCAP chunk without message indexes (compiled with
numba; ``mcap_fast`` uses the indexes when a chunk has them, and imports this module only
when it has not, so a reader of navtool's own files never sets up numba)."""

from __future__ import annotations

import numpy as np

from navtool.jit import njit


def scan(data: bytes):
    """(buffer, channel ids, log times, publish times, payload offsets, lengths) of one
    decompressed chunk (``chunk_data``)."""
    buf = np.frombuffer(data, np.uint8)
    return (buf, *_scan(buf))


@njit(cache=True)
def _u64(b, i):
    v = np.uint64(0)
    for k in range(7, -1, -1):
        v = (v << np.uint64(8)) | np.uint64(b[i + k])
    return v


@njit(cache=True)
def _scan(buf):
    """Message records of one decompressed chunk: (channel id, log time ns, publish time ns,
    payload offset, payload length). Record = opcode u8, length u64, then for a message
    channel_id u16, sequence u32, log_time u64, publish_time u64, data (MCAP spec)."""
    n = len(buf)
    cap = n // 31 + 1
    cid = np.empty(cap, np.int64)
    lt = np.empty(cap, np.int64)
    pt = np.empty(cap, np.int64)
    off = np.empty(cap, np.int64)
    ln = np.empty(cap, np.int64)
    pos = 0
    k = 0
    while pos + 9 <= n:
        size = np.int64(_u64(buf, pos + 1))
        if size < 0 or pos + 9 + size > n:
            raise ValueError("record runs past the chunk")
        if buf[pos] == 0x05 and size >= 22:
            cid[k] = np.int64(buf[pos + 9]) | (np.int64(buf[pos + 10]) << 8)
            lt[k] = np.int64(_u64(buf, pos + 15))
            pt[k] = np.int64(_u64(buf, pos + 23))
            off[k] = pos + 31
            ln[k] = size - 22
            k += 1
        pos += 9 + size
    return cid[:k], lt[:k], pt[:k], off[:k], ln[:k]
