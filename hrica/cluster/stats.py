r"""Exact binomial confidence bounds for contact rates (Clopper–Pearson).

A soak of n independent scenarios with k contacts estimates the contact probability p by k/n;
what a risk assessment needs is a bound that holds with stated confidence. The
Clopper–Pearson ("exact") interval inverts the binomial test:

    p_lo = B⁻¹(α/2; k, n − k + 1),    p_hi = B⁻¹(1 − α/2; k + 1, n − k)

with B⁻¹ the quantile of the beta distribution and 1 − α the confidence (p_lo = 0 for k = 0,
p_hi = 1 for k = n). It never undercovers. For k = 0 the upper bound is 1 − (α/2)^{1/n}
(≈ 3.7/n at 95 %): 100 contact-free scenarios bound the contact rate by 3.6 %.
"""

from __future__ import annotations

from typing import NamedTuple

from scipy.stats import beta

from ..exceptions import InvalidParameterError

__all__ = ["RateBound", "clopper_pearson"]


class RateBound(NamedTuple):
    """A rate k/n with its two-sided Clopper–Pearson interval.

    Attributes:
        k: Number of events (scenarios with contact). n: Number of trials (scenarios).
        rate: k/n. lower: Lower bound. upper: Upper bound (the figure to quote).
        confidence: 1 − α of the two-sided interval.
    """

    k: int
    n: int
    rate: float
    lower: float
    upper: float
    confidence: float


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> RateBound:
    """The two-sided Clopper–Pearson interval of ``k`` events in ``n`` trials.

    Args:
        k: Events, 0 ≤ k ≤ n.
        n: Trials, n ≥ 1.
        confidence: 1 − α, in (0, 1).

    Raises:
        InvalidParameterError: k, n or confidence out of range.
    """
    if int(n) != n or int(k) != k:
        raise InvalidParameterError(f"k and n must be whole numbers, got k={k!r}, n={n!r}")
    k, n = int(k), int(n)
    if n < 1 or not 0 <= k <= n:
        raise InvalidParameterError(f"need n ≥ 1 and 0 ≤ k ≤ n, got k={k}, n={n}")
    if not 0.0 < confidence < 1.0:
        raise InvalidParameterError(f"confidence must be in (0, 1), got {confidence!r}")
    a = 1.0 - confidence
    lower = 0.0 if k == 0 else float(beta.ppf(a / 2, k, n - k + 1))
    upper = 1.0 if k == n else float(beta.ppf(1 - a / 2, k + 1, n - k))
    return RateBound(k, n, k / n, lower, upper, confidence)
