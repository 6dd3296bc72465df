"""Per-epoch covariances stored as packed lower triangles (the filter's and smoother's
``P``: (M+1, n (n + 1) / 2), element (i, c), c ≤ i, at i (i + 1) / 2 + c — see
``navtool.nav.kernels.pack_tril``). Half the memory of (M+1, n, n); these helpers give the
square blocks, diagonals and single matrices that the results need."""

from __future__ import annotations

import numpy as np


def size(Pk: np.ndarray) -> int:
    """n of packed covariances with n (n + 1) / 2 columns."""
    return int(round((np.sqrt(8 * Pk.shape[-1] + 1) - 1) / 2))


def _index(idx: np.ndarray) -> np.ndarray:
    i, c = np.meshgrid(idx, idx, indexing="ij")
    hi, lo = np.maximum(i, c), np.minimum(i, c)
    return hi * (hi + 1) // 2 + lo


def _states(Pk: np.ndarray, idx) -> np.ndarray:
    return np.arange(size(Pk))[idx] if isinstance(idx, slice) else np.asarray(idx)


def block(Pk: np.ndarray, idx) -> np.ndarray:
    """The square blocks of the states ``idx`` (a slice or index list): (M+1, k, k), or (k, k)
    for one packed row."""
    return Pk[..., _index(_states(Pk, idx))]


def diag(Pk: np.ndarray, idx) -> np.ndarray:
    """Variances of the states ``idx``: (M+1, k) (or (M+1,) for one integer index)."""
    ii = _states(Pk, idx)
    return Pk[..., ii * (ii + 1) // 2 + ii]


def full(Pk: np.ndarray) -> np.ndarray:
    """The whole square matrix (or matrices)."""
    return block(Pk, slice(None))
