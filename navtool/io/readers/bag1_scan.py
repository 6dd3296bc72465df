"""The record scan of a decompressed ROS 1 bag chunk (compiled with numba). ``bag1_fast`` finds
a chunk's messages through the index-data records that follow it and imports this module only
for a chunk whose index is missing or does not fit its records, so reading a closed bag never
sets up numba."""

from __future__ import annotations

import numpy as np

from navtool.jit import njit


@njit(cache=True)
def _u32(b, i):
    return (
        np.int64(b[i])
        | (np.int64(b[i + 1]) << 8)
        | (np.int64(b[i + 2]) << 16)
        | (np.int64(b[i + 3]) << 24)
    )


@njit(cache=True)
def _scan(buf):
    """The records of one decompressed chunk: message data as (conn, time ns, data offset,
    data length), and the connection records' (header offset, header length) for Python to
    parse (a few per chunk)."""
    n = len(buf)
    cap = n // 30 + 1
    conn = np.empty(cap, np.int64)
    t = np.empty(cap, np.int64)
    off = np.empty(cap, np.int64)
    ln = np.empty(cap, np.int64)
    ccap = n // 200 + 1
    conns = np.empty((ccap, 2), np.int64)
    k = 0
    kc = 0
    pos = 0
    while pos + 8 <= n:
        hl = _u32(buf, pos)
        h0 = pos + 4
        h1 = h0 + hl
        if h1 + 4 > n:
            raise ValueError("record header runs past the chunk")
        dl = _u32(buf, h1)
        d0 = h1 + 4
        if d0 + dl > n:
            raise ValueError("record runs past the chunk")
        op = -1
        c = -1
        tt = np.int64(0)
        i = h0
        while i + 4 <= h1:
            fl = _u32(buf, i)
            f0 = i + 4
            f1 = min(f0 + fl, h1)
            e = f0
            while e < f1 and buf[e] != 61:  # '='
                e += 1
            nl = e - f0
            v = e + 1
            if nl == 2 and buf[f0] == 111 and buf[f0 + 1] == 112 and v < f1:  # op
                op = np.int64(buf[v])
            elif nl == 4 and v + 4 <= f1 and buf[f0] == 99 and buf[f0 + 1] == 111:  # conn
                c = _u32(buf, v)
            elif nl == 4 and v + 8 <= f1 and buf[f0] == 116 and buf[f0 + 1] == 105:  # time
                tt = _u32(buf, v) * 1_000_000_000 + _u32(buf, v + 4)
            i = f0 + fl
        if op == 2 and k < cap:
            conn[k] = c
            t[k] = tt
            off[k] = d0
            ln[k] = dl
            k += 1
        elif op == 7:
            if kc == len(conns):
                grown = np.empty((2 * kc, 2), np.int64)
                grown[:kc] = conns
                conns = grown
            conns[kc, 0] = h0
            conns[kc, 1] = hl
            kc += 1
        pos = d0 + dl
    return conn[:k], t[:k], off[:k], ln[:k], conns[:kc]


def warm_up() -> None:
    """Compile (or load) the scan: `python -m navtool.jit build` ships it."""
    _scan(np.frombuffer(bytes(64), np.uint8))  # read-only, as a decompressed chunk is
