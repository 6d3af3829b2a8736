"""Integer ambiguity resolution on the float RTK state: DD ambiguities, LAMBDA, validation.

1. DD ambiguities a = T N: in each (system, slot) the highest candidate is the pivot and every
   other candidate gives N_i − N_pivot (integer for CDMA signals; GLONASS is never fixed).
2. ILS by LAMBDA (``lambda_ils``), accepted when the ratio test s₂/s₁ ≥ ``ratio_threshold``
   (Euler & Schaffrin 1991), the bootstrapped success rate of the decorrelated ambiguities is at
   least ``min_success_rate`` (Teunissen 1998), and the wrong-fix guard passes: the ambiguity
   residual s₁ = (â − ǎ)ᵀQ⁻¹(â − ǎ) is within the χ² bound of n dof at ``guard_p`` (the jump
   of the fix from its own float solution, in the float's own metric), and every fixed DD phase
   residual is within ``guard_sigma`` σ.
3. Partial AR when the full set fails: first the largest block of decorrelated ambiguities
   z_j.. (z = Zᵀa; the search's last components, of the smallest conditional variances) whose
   bootstrapped success rate reaches the bound (Teunissen et al. 1999; the LAMBDA 3 toolbox's
   PAR), then sets without the lowest-elevation satellites, down to ``min_ambiguities``.
4. Fixed baseline: r̆ = r̂ − Q_râ Q_â⁻¹ (â − ǎ),  Q_r̆ = Q_r̂ − Q_râ Q_â⁻¹ Q_âr (Teunissen 1995 eq. 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import erf

from insgnss_cli.chi2 import chi2_isf
from insgnss_cli.gnss.rtk.lambda_ils import IlsResult, bootstrap_success_rate, lambda_ils, search


@dataclass(frozen=True)
class ArSettings:
    ratio_threshold: float = 3.0
    min_success_rate: float = 0.99
    min_ambiguities: int = 4
    partial: bool = True
    max_drops: int = 8
    guard_p: float = 1e-10
    guard_sigma: float = 4.0
    guard_floor_cycles: float = 0.0  # σ added to every ambiguity in the jump test (see _validate)


@dataclass
class Fix:
    r_e: np.ndarray
    P_r: np.ndarray
    T: np.ndarray  # (n, n_state_sub) DD ambiguity rows on the state subset
    a_int: np.ndarray
    ratio: float
    success_rate: float
    n: int


@dataclass
class ArOutcome:
    fix: Fix | None
    ratio: float  # of the last set tried (0 when none)
    refused: str  # why the last attempt failed ('' when fixed)


@lru_cache(maxsize=256)
def _chi2_bound(p: float, dof: int) -> float:
    return float(chi2_isf(p, dof))


def dd_transform(cand: np.ndarray, groups: np.ndarray, el: np.ndarray) -> np.ndarray | None:
    """Rows N_i − N_pivot per group (pivot: highest); ``cand`` state columns, (K,) group ids."""
    if len(cand) < 2:
        return None
    order = np.lexsort((-el, groups))  # by group, highest first
    g = groups[order]
    first = np.r_[True, g[1:] != g[:-1]]
    pivot = order[first][np.cumsum(first) - 1]  # each member's group pivot
    member = ~first
    if not member.any():
        return None
    rows = np.zeros((int(member.sum()), len(cand)))
    k = np.arange(len(rows))
    rows[k, order[member]] = 1.0
    rows[k, pivot[member]] = -1.0
    return rows


def _validate(x, P, T, res, cfg: ArSettings, fixed_residuals, ps: float) -> tuple[Fix | None, str]:
    """Ratio, success rate and wrong-fix guard of the ILS result ``res`` of the ambiguities T x;
    the fixed solution when they pass (Teunissen 1995 eq. 2)."""
    a = T @ x
    ratio = res.ratio
    if not ratio >= cfg.ratio_threshold:
        return None, f"ratio {ratio:.2f} below the threshold"
    if ps < cfg.min_success_rate:
        return None, f"success rate {ps:.4f} below the bound"
    a_int = res.candidates[0]
    Qa = T @ P @ T.T
    # the jump test (â − ǎ)ᵀ(Q_â + s²I)⁻¹(â − ǎ): the floor s keeps a float that held ambiguities have made
    # confident to a few thousandths of a cycle from refusing its own integers over mm of unmodelled
    # multipath (its χ² grew without bound along a drive); a one-cycle error still gives ≥ 1/s² per ambiguity
    jump = res.sqnorm[0] if cfg.guard_floor_cycles <= 0 else float(
        (a - a_int) @ np.linalg.solve(Qa + cfg.guard_floor_cycles**2 * np.eye(len(a)), a - a_int))
    if jump > _chi2_bound(cfg.guard_p, len(a)):
        return None, f"fix {jump:.1f} (χ², {len(a)} dof) from its float solution"
    Qra = P[:3] @ T.T
    d = np.linalg.solve(Qa, a - a_int)
    r_fix = x[:3] - Qra @ d
    P_fix = P[:3, :3] - Qra @ np.linalg.solve(Qa, Qra.T)
    w = fixed_residuals(x - P @ T.T @ d)
    if len(w) and np.max(np.abs(w)) > cfg.guard_sigma:
        return None, f"fixed phase residual {np.max(np.abs(w)):.1f} σ"
    return Fix(r_fix, 0.5 * (P_fix + P_fix.T), T, a_int, ratio, ps, len(a)), ""


def _success_rates(D: np.ndarray) -> np.ndarray:
    """Bootstrapped success rate of the trailing decorrelated ambiguities j.. n−1, for each j."""
    p = erf(1.0 / (2.0 * np.sqrt(D)) / np.sqrt(2.0))  # per component, as in bootstrap_success_rate
    return np.cumprod(p[::-1])[::-1]


def _subset_par(x, P, T, res, cfg: ArSettings, fixed_residuals) -> tuple[Fix | None, str]:
    """Partial AR in the decorrelated space (Teunissen, de Jonge & Tiberius 1999 / LAMBDA 3 'PAR'):
    the largest trailing block z_j.. of z = Zᵀa whose bootstrapped success rate reaches the bound
    is searched alone (its factors are the trailing blocks of L and D) and validated like a full set."""
    cum = _success_rates(res.D)
    ok = np.flatnonzero(cum >= cfg.min_success_rate)
    if not len(ok):
        return None, "no subset reaches the success-rate bound"
    j = int(ok[0])
    k = len(res.D) - j
    if j == 0 or k < cfg.min_ambiguities:
        return None, f"{k} ambiguities reach the success-rate bound (fewer than rtk.min_fix_ambiguities)"
    T_sub = res.Z[:, j:].T @ T  # integer combinations of the DD ambiguities
    z = T_sub @ x
    z0 = np.round(z)
    cand, sq = search(res.L[j:, j:], res.D[j:], z - z0, 2)
    sub = IlsResult(cand + z0, sq, np.eye(k), res.L[j:, j:], res.D[j:])
    return _validate(x, P, T_sub, sub, cfg, fixed_residuals, float(cum[j]))


def resolve(x: np.ndarray, P: np.ndarray, cand: np.ndarray, groups: np.ndarray, el: np.ndarray,
            fixed_residuals, cfg: ArSettings) -> ArOutcome:
    """Try the full set of candidate ambiguities (columns ``cand`` of the state subset x, P;
    position = columns 0..2); then, with partial AR, the decorrelated subset that reaches the
    success-rate bound, then sets without the lowest satellites. ``fixed_residuals(x_fixed)``
    returns the normalised DD phase residuals at a fixed state (the guard)."""
    keep = np.ones(len(cand), bool)
    order = np.argsort(el)  # lowest first: the drop order of partial AR
    last_ratio, why = 0.0, "fewer ambiguities than rtk.min_fix_ambiguities"
    for n_drop in range(cfg.max_drops + 1 if cfg.partial else 1):
        if n_drop:
            live = order[keep[order]]
            if not len(live):
                break
            keep[live[0]] = False
        c = cand[keep]
        T_c = dd_transform(c, groups[keep], el[keep])
        if T_c is None or len(T_c) < cfg.min_ambiguities:
            break
        T = np.zeros((len(T_c), len(x)))
        T[:, c] = T_c
        try:
            res = lambda_ils(T @ x, T @ P @ T.T, 2)
        except (np.linalg.LinAlgError, RuntimeError):
            why = "ambiguity covariance not positive definite"
            continue
        last_ratio = res.ratio
        fix, why = _validate(x, P, T, res, cfg, fixed_residuals, bootstrap_success_rate(res.D))
        if fix is None and cfg.partial and n_drop == 0:
            fix, why_sub = _subset_par(x, P, T, res, cfg, fixed_residuals)
            why = why if fix is None else why_sub
        if fix is not None:
            return ArOutcome(fix, fix.ratio, "")
    return ArOutcome(None, last_ratio, why)
