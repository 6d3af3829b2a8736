"""Reported uncertainty: the filter's ECEF position/velocity/attitude-error covariance blocks
turned into ENU 1σ values and correlation coefficients, and roll/pitch/heading ones (compiled:
it runs once per output row, in nav/rows.py's loop)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PAIRS = ((0, 1), (0, 2), (1, 2))  # the order of the correlation coefficients ρ01, ρ02, ρ12
_HUGE = np.finfo(np.float64).max


@njit(cache=True)
def attitude_jacobian(C: tuple, heading: float, pitch: float) -> tuple:
    """The Jacobian J of (roll, pitch, heading) by the ECEF attitude error ψ (9 entries, row by row), with
    C = C_e_l (9 entries, row by row; eq. 2.18). ψ in the heading-aligned level frame h (x right,
    y forward, z up) is ψ_h = R_l_h C ψ_e; with C_b_l = R_z(−heading) R_x(pitch) R_y(roll) and
    Ĉ = (I + [ψ×]) C the Euler errors are d_roll = ψ_y / cos(pitch), d_pitch = ψ_x,
    d_heading = −ψ_z + tan(pitch) ψ_y (any roll): J = E R_l_h C."""
    c00, c01, c02, c10, c11, c12, c20, c21, c22 = C
    ch, sh = math.cos(heading), math.sin(heading)
    sec, tan = 1.0 / math.cos(pitch), math.tan(pitch)
    t00, t01, t02 = ch * c00 - sh * c10, ch * c01 - sh * c11, ch * c02 - sh * c12  # T = R_l_h C
    t10, t11, t12 = sh * c00 + ch * c10, sh * c01 + ch * c11, sh * c02 + ch * c12
    return (sec * t10, sec * t11, sec * t12, t00, t01, t02, tan * t10 - c20, tan * t11 - c21, tan * t12 - c22)


@njit(cache=True)
def _sandwich_entry(M: tuple, P: tuple, i: int, k: int) -> float:
    s = 0.0
    for a in range(3):
        for b in range(3):
            s += M[3 * i + a] * P[3 * a + b] * M[3 * k + b]
    return s


@njit(cache=True)
def sandwich_upper(M: tuple, P: tuple) -> tuple[float, float, float, float, float, float]:
    """(S00, S11, S22, S01, S02, S12) of S = M P Mᵀ, M and P (3×3) as 9 entries row by row: the variances
    and the covariances of :data:`PAIRS` (each entry summed over P's entries in row order)."""
    return (_sandwich_entry(M, P, 0, 0), _sandwich_entry(M, P, 1, 1), _sandwich_entry(M, P, 2, 2),
            _sandwich_entry(M, P, 0, 1), _sandwich_entry(M, P, 0, 2), _sandwich_entry(M, P, 1, 2))


@njit(cache=True)
def correlation(p_ij: float, sigma_product: float) -> float:
    """ρ = P_ij / (σ_i σ_j); 0 where σ_i σ_j = 0 and P_ij = 0 (±the largest float where only σ_i σ_j is 0)."""
    if sigma_product != 0.0:
        return p_ij / sigma_product
    return 0.0 if p_ij == 0.0 else math.copysign(_HUGE, p_ij)
