"""The RTS smoother's backward pass on two cores (Rauch, Tung & Striebel 1965).

Why: the backward pass was ~60 % of a smoothed fuse's filter time, on one core while the other
waited. Most of each step's work depends on the forward pass alone — re-predicting x⁻_{j+1}
and P⁻_{j+1}, factorizing P⁻_{j+1}, the gain C_j = P⁺_j F_jᵀ (P⁻_{j+1})⁻¹ — so blocks of
steps are prepared ahead on worker threads (``kernels.rts_prepare``, compiled without the
GIL) while this thread runs the recursion proper, block by block from the end
(``kernels.rts_recurse``): the same operations on the same operands as one sequential loop,
so the same bits on one core or two.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from navtool.nav import kernels

BLOCK = 256  # steps per block: 4 × 256 × 31² doubles (8 MB) per buffer set (512: ~10 % faster,
# but +24 MB at the 8 h log's peak, which is 2.4 of its 2.5 GB)
AHEAD = 2  # blocks prepared ahead of the recursion (one per worker)


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def rts(
    x_post: np.ndarray,
    P_post: np.ndarray,
    prop: tuple,
    Qadd: np.ndarray,
    gm_tau: float,
    with_cov: bool,
    workers: int | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Smoothed packed states (M+1, ns), written over ``x_post`` in place (x⁺_j is last needed
    at step j: an 8 h log, 100 MB less at the fuse's peak), and, with ``with_cov``,
    covariances (packed lower triangles, ``navtool.nav.packed``, over ``P_post`` alike; else
    ``P_post`` is left as it is and None returned). ``prop`` is the forward pass's
    propagation operands (``FilterRun.prop``: interval lengths T (M,), preintegrated
    increments, Jacobians, linearization points, gravity, Earth rate, Q templates);
    ``Qadd`` (M+1, 9) the extra diagonal process noise per step, ``gm_tau`` s the GNSS error
    states' correlation time (0: not modelled). ``workers``: preparing threads (default
    ``AHEAD`` with more than one core: the recursion waits on them less; 0 prepares on this
    thread)."""
    m = len(prop[0])
    ns = x_post.shape[1]
    nx = int((np.sqrt(8 * P_post.shape[1] + 1) - 1) / 2 + 0.5)
    xs = x_post  # smoothed in place, row j once step j has read it
    Pn = np.empty((nx, nx))  # the smoothed covariance of the step above the current block
    kernels.unpack_tril(P_post[m], Pn)
    blocks = [(max(j1 - BLOCK, 0), j1) for j1 in range(m, 0, -BLOCK)]
    if workers is None:
        workers = AHEAD if _cores() > 1 else 0
    # a ring of buffer sets, reused: fresh memory per block would cost its first touch
    b = min(BLOCK, m)
    cov = (b, nx, nx) if with_cov else (1, 1, 1)  # C_jᵀ and P⁺_j: with covariances only
    ring = [
        tuple(np.empty(s) for s in ((b, ns), (b, nx, nx), cov, (b, nx, nx), cov))
        for _ in range(AHEAD + 1 if workers else 1)
    ]

    def prepare(i: int):
        j0, j1 = blocks[i]
        bufs = ring[i % len(ring)]
        kernels.rts_prepare(
            j0, j1, x_post, P_post, *prop, Qadd, gm_tau, with_cov, *bufs
        )  # fmt: skip
        return bufs

    def recurse(i: int, bufs) -> None:
        j0, j1 = blocks[i]
        kernels.rts_recurse(j0, j1, x_post, xs, P_post, *bufs, Pn, with_cov)

    if not workers or len(blocks) < 2:
        for i in range(len(blocks)):
            recurse(i, prepare(i))
        return xs, P_post if with_cov else None
    # block i + AHEAD is prepared (into the buffers block i − 1 used) while block i recurses;
    # preparing reads x⁺ and P⁺ only below the blocks the recursion has overwritten
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="rts") as pool:
        jobs = [pool.submit(prepare, i) for i in range(min(AHEAD, len(blocks)))]
        try:
            for i in range(len(blocks)):
                bufs = jobs[i].result()
                if i + AHEAD < len(blocks):
                    jobs.append(pool.submit(prepare, i + AHEAD))
                recurse(i, bufs)
        finally:
            for j in jobs:
                j.cancel()
    return xs, P_post if with_cov else None
