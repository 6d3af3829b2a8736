"""χ² quantiles (gates, NEES intervals, FDE thresholds), computed here.

x with P(χ²(k) > x) = p is 2y with Q(k/2, y) = p, Q the regularized upper incomplete gamma
function. P(a, y) and Q(a, y) come from the power series (y < a + 1) or the continued fraction
by the modified Lentz method (DLMF 8.7.1 and 8.9.2; Numerical Recipes §6.2); Newton's method on
the logarithm of the smaller tail, from the Wilson–Hilferty approximation, finds y. A run needs a
few dozen quantiles: importing ``scipy.special`` for them cost 150 ms and 14 MB of resident
memory (``scipy.stats`` 60 MB).
"""

from __future__ import annotations

import math

import numpy as np

_EPS = 1e-16
_TINY = 1e-300
_MAX_TERMS = 1_000_000


def _log_prefactor(a: float, y: float) -> float:
    """log(y^a e^−y / Γ(a)), the common factor of both expansions."""
    return a * math.log(y) - y - math.lgamma(a)


def _series_sum(a: float, y: float) -> float:
    """Σₙ yⁿ / ((a+1)…(a+n)), n ≥ 0, the series of P(a, y) (DLMF 8.7.1): term by term for small a,
    in blocks of log-cumulated terms (numpy) for large a, where it needs O(√a) terms."""
    if a < 50.0:
        term = total = 1.0
        ap = a
        for _ in range(_MAX_TERMS):
            ap += 1.0
            term *= y / ap
            total += term
            if term < total * _EPS:
                break
        return total
    total, log_term, n0, block = 1.0, 0.0, 0, 4096
    while n0 < _MAX_TERMS:
        logs = log_term + np.cumsum(math.log(y) - np.log(a + np.arange(n0 + 1, n0 + block + 1)))
        terms = np.exp(logs)
        total += float(terms.sum())
        log_term, n0 = float(logs[-1]), n0 + block
        if y < a + n0 and terms[-1] < total * _EPS:  # past the largest term and below rounding
            break
    return total


def gamma_tails(a: float, y: float) -> tuple[float, float]:
    """(P(a, y), Q(a, y)), the regularized lower and upper incomplete gamma functions, a > 0."""
    if y <= 0.0:
        return 0.0, 1.0
    if y < a + 1.0 or a >= 50.0:  # the series; for large a also above the mean, unless Q is tiny
        p = _series_sum(a, y) / a * math.exp(_log_prefactor(a, y))
        if y < a + 1.0 or 1.0 - p > 1e-3:
            return p, 1.0 - p
    b = y + 1.0 - a  # continued fraction for Q (modified Lentz)
    c, d = 1.0 / _TINY, 1.0 / b
    h = d
    for i in range(1, _MAX_TERMS):
        an = -i * (i - a)
        b += 2.0
        d = an * d + b
        d = _TINY if abs(d) < _TINY else d
        c = b + an / c
        c = _TINY if abs(c) < _TINY else c
        d = 1.0 / d
        delta = d * c
        h *= delta
        if abs(delta - 1.0) < _EPS:
            break
    q = math.exp(_log_prefactor(a, y)) * h
    return 1.0 - q, q


def _normal_quantile(p: float) -> float:
    """z with Φ(z) = p (Acklam's rational approximation, |relative error| < 1.2e-9): a start value."""
    a = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02, 1.383577518672690e02,
         -3.066479806614716e01, 2.506628277459239e00)
    b = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02, 6.680131188771972e01,
         -1.328068155288572e01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00, -2.549732539343734e00,
         4.374664141464968e00, 2.938163982698783e00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)  # fmt: skip
    if p < 0.02425 or p > 1.0 - 0.02425:
        s = math.sqrt(-2.0 * math.log(min(p, 1.0 - p)))
        z = (((((c[0] * s + c[1]) * s + c[2]) * s + c[3]) * s + c[4]) * s + c[5]) / (
            (((d[0] * s + d[1]) * s + d[2]) * s + d[3]) * s + 1.0)
        return z if p < 0.5 else -z
    r = p - 0.5
    s = r * r
    return (((((a[0] * s + a[1]) * s + a[2]) * s + a[3]) * s + a[4]) * s + a[5]) * r / (
        ((((b[0] * s + b[1]) * s + b[2]) * s + b[3]) * s + b[4]) * s + 1.0)


def _quantile(upper: float, k: float) -> float:
    """x with P(χ²(k) > x) = ``upper``."""
    if not (k > 0.0 and 0.0 <= upper <= 1.0):
        return math.nan
    if upper == 0.0:
        return math.inf
    if upper == 1.0:
        return 0.0
    a, use_upper = 0.5 * k, upper < 0.5
    target = math.log(upper if use_upper else 1.0 - upper)
    z = _normal_quantile(1.0 - upper)  # Wilson–Hilferty: χ²/k ≈ (1 − 2/(9k) + z √(2/(9k)))³
    v = 2.0 / (9.0 * k)
    y = 0.5 * k * (1.0 - v + z * math.sqrt(v)) ** 3
    if not y > 0.0:  # far lower tail: P(a, y) ≈ y^a / Γ(a + 1)
        y = math.exp((math.log(1.0 - upper) + math.lgamma(a + 1.0)) / a)
    for _ in range(200):  # Newton on log(tail): d log Q / dy = −f / Q, d log P / dy = f / P
        p, q = gamma_tails(a, y)
        tail = q if use_upper else p
        if tail <= 0.0:
            y = 0.5 * y if not use_upper else 2.0 * y
            continue
        density = math.exp((a - 1.0) * math.log(y) - y - math.lgamma(a))
        slope = (-density if use_upper else density) / tail
        step = (math.log(tail) - target) / slope
        y_new = min(max(y - step, 0.1 * y), 10.0 * y)
        if abs(y_new - y) <= 1e-15 * y:
            y = y_new
            break
        y = y_new
    return 2.0 * y


_quantiles = np.vectorize(_quantile, otypes=[float])


def chi2_isf(p: float | np.ndarray, dof: float | np.ndarray) -> np.ndarray:
    """x with P(χ²(dof) > x) = p."""
    return _quantiles(np.asarray(p, dtype=float), np.asarray(dof, dtype=float))


def chi2_ppf(q: float | np.ndarray, dof: float | np.ndarray) -> np.ndarray:
    """x with P(χ²(dof) ≤ x) = q."""
    return chi2_isf(1.0 - np.asarray(q, dtype=float), dof)
