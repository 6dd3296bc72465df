"""Compiled inner loop of the clock-offset search (``navtool.nav.timesync``).

Why: the search fits a speed signal's rate of change to the accelerometer's regressors at
~140 candidate lags (coarse ±max lag, then fine about the peak); in numpy each lag built and
centred an (N, k) design matrix: ~0.25 s per stream on a 1 h log, on the main thread before
the filter can start. Here each lag is two passes over the samples with no temporaries, and
the 5 × 5 solves stay in numpy.
"""

from __future__ import annotations

import numpy as np

from navtool.jit import njit


@njit(cache=True, nogil=True)
def lag_moments(tq, y, t0, step, h, lags):
    """Centred second moments of the regressors ``h`` (rows on the regular grid
    ``t0 + i·step`` s, linearly interpolated) sampled at ``tq + lag`` against ``y``, per lag:
    (count, Σ x̃x̃ᵀ (L, k, k), Σ x̃ỹ (L, k), Σ ỹ² (L,)), x̃ and ỹ centred over the samples whose
    every regressor is finite and inside the grid (the others are left out, as NaN rows were
    by the numpy version)."""
    n_t, k = h.shape
    n_q, n_l = len(tq), len(lags)
    cnt = np.zeros(n_l, np.int64)
    cxx = np.zeros((n_l, k, k))
    cxy = np.zeros((n_l, k))
    cyy = np.zeros(n_l)
    x = np.empty((n_q, k))
    ok = np.empty(n_q, np.bool_)
    mx = np.empty(k)
    for li in range(n_l):
        lag = lags[li]
        m = 0
        my = 0.0
        mx[:] = 0.0
        for j in range(n_q):
            u = (tq[j] + lag - t0) / step
            fl = np.floor(u)
            ok[j] = False
            if not (fl >= 0.0 and fl < n_t - 1):
                continue
            i0 = int(fl)
            f = u - i0
            good = True
            for c in range(k):
                v = h[i0, c] * (1.0 - f) + h[i0 + 1, c] * f
                x[j, c] = v
                if not np.isfinite(v):
                    good = False
            if good:
                ok[j] = True
                m += 1
                my += y[j]
                for c in range(k):
                    mx[c] += x[j, c]
        cnt[li] = m
        if m == 0:
            continue
        my /= m
        for c in range(k):
            mx[c] /= m
        for j in range(n_q):
            if not ok[j]:
                continue
            yc = y[j] - my
            cyy[li] += yc * yc
            for a in range(k):
                xa = x[j, a] - mx[a]
                cxy[li, a] += xa * yc
                for b in range(a + 1):
                    cxx[li, a, b] += xa * (x[j, b] - mx[b])
        for a in range(k):
            for b in range(a):
                cxx[li, b, a] = cxx[li, a, b]
    return cnt, cxx, cxy, cyy
