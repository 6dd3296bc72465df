"""χ² quantiles without importing ``scipy.stats`` (about 1 s of start-up per process):
``ppf(p, k) = 2 · P⁻¹(k/2, p)`` with the inverse regularized lower incomplete gamma function
(Abramowitz & Stegun 26.4.19), equal to ``scipy.stats.chi2.ppf`` to the last digit; and the
two-sided 95 % band test of NIS/NEES values (Bar-Shalom et al., *Estimation with Applications
to Tracking and Navigation*, §5.4)."""

from __future__ import annotations

import numpy as np
from scipy.special import gammaincinv

TAIL_LIMIT = 0.10  # a tail holding 4× the 2.5 % it should: not consistent


def ppf(p, dof):
    """Quantile of the χ² distribution with ``dof`` degrees of freedom at probability ``p``."""
    return 2.0 * gammaincinv(0.5 * dof, p)


def band_test(values: np.ndarray, dof: int) -> dict:
    """χ² two-sided 95 % band test of NIS/NEES values (not normalized by dof)."""
    lo, hi = float(ppf(0.025, dof)), float(ppf(0.975, dof))
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    below, above = float(np.mean(v < lo)), float(np.mean(v > hi))
    verdict = (
        "overconfident"
        if above > TAIL_LIMIT
        else "pessimistic"
        if below > TAIL_LIMIT
        else "consistent"
    )
    return {
        "n": int(len(v)),
        "dof": dof,
        "expected_mean": float(dof),
        "mean": float(np.mean(v)),
        "band_95": [lo, hi],
        "in_band_fraction": float(1.0 - below - above),
        "above_fraction": above,
        "below_fraction": below,
        "verdict": verdict,
    }
