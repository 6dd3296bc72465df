"""χ² quantiles without importing ``scipy.stats`` (about 1 s of start-up per process):
``ppf(p, k) = 2 · P⁻¹(k/2, p)`` with the inverse regularized lower incomplete gamma function
(Abramowitz & Stegun 26.4.19), equal to ``scipy.stats.chi2.ppf`` to the last digit."""

from __future__ import annotations

from scipy.special import gammaincinv


def ppf(p, dof):
    """Quantile of the χ² distribution with ``dof`` degrees of freedom at probability ``p``."""
    return 2.0 * gammaincinv(0.5 * dof, p)
