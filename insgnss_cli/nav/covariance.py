"""Reported uncertainty: the filter's ECEF position/velocity/attitude-error covariance blocks
turned into ENU 1σ values and correlation coefficients, and roll/pitch/heading ones (compiled:
it runs once per output row)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

PAIRS = ((0, 1), (0, 2), (1, 2))  # the order of the correlation coefficients ρ01, ρ02, ρ12
_HUGE = np.finfo(np.float64).max


@njit(cache=True)
def _sandwich(J: np.ndarray, P: np.ndarray, out: np.ndarray) -> None:
    """out = J P Jᵀ (3×3)."""
    for i in range(3):
        for k in range(3):
            s = 0.0
            for a in range(3):
                for b in range(3):
                    s += J[i, a] * P[a, b] * J[k, b]
            out[i, k] = s


@njit(cache=True)
def _sigma_corr_into(P: np.ndarray, sig: np.ndarray, corr: np.ndarray) -> None:
    """1σ and (ρ01, ρ02, ρ12) of one 3×3 covariance; ρ = 0 where σ_i σ_j = 0 and P_ij = 0."""
    for i in range(3):
        sig[i] = math.sqrt(max(P[i, i], 0.0))
    for k in range(3):
        i, j = (0, 0, 1)[k], (1, 2, 2)[k]
        den = sig[i] * sig[j]
        if den != 0.0:
            corr[k] = P[i, j] / den
        else:
            corr[k] = 0.0 if P[i, j] == 0.0 else math.copysign(_HUGE, P[i, j])


@njit(cache=True)
def enu_sigmas_into(blk: np.ndarray, lat: np.ndarray, lon: np.ndarray, heading: np.ndarray, pitch: np.ndarray,
                    sig: np.ndarray, corr: np.ndarray) -> None:
    """Per row: ``blk`` (N, 3, 3, 3) the ECEF covariance blocks of position, velocity and attitude
    error ψ → ``sig``/``corr`` (3, N, 3): 1σ and correlations of ENU position (C P Cᵀ, C = C_e_l,
    eq. 2.18), ENU velocity, and roll/pitch/heading. For the attitude, ψ in the heading-aligned
    level frame h (x right, y forward, z up) is ψ_h = R_l_h C ψ_e; with C_b_l = R_z(−heading)
    R_x(pitch) R_y(roll) and Ĉ = (I + [ψ×]) C the Euler errors are d_roll = ψ_y / cos(pitch),
    d_pitch = ψ_x, d_heading = −ψ_z + tan(pitch) ψ_y (any roll): J = E R_l_h C."""
    C, J, T, P, out = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    for n in range(blk.shape[0]):
        sl, cl, so, co = math.sin(lat[n]), math.cos(lat[n]), math.sin(lon[n]), math.cos(lon[n])
        C[0, 0], C[0, 1], C[0, 2] = -so, co, 0.0
        C[1, 0], C[1, 1], C[1, 2] = -sl * co, -sl * so, cl
        C[2, 0], C[2, 1], C[2, 2] = cl * co, cl * so, sl
        ch, sh = math.cos(heading[n]), math.sin(heading[n])
        sec, tan = 1.0 / math.cos(pitch[n]), math.tan(pitch[n])
        for j in range(3):  # T = R_l_h C, J = E T
            T[0, j] = ch * C[0, j] - sh * C[1, j]
            T[1, j] = sh * C[0, j] + ch * C[1, j]
            T[2, j] = C[2, j]
            J[0, j] = sec * T[1, j]
            J[1, j] = T[0, j]
            J[2, j] = tan * T[1, j] - T[2, j]
        for b in range(3):
            for i in range(3):
                for j in range(3):
                    P[i, j] = blk[n, b, i, j]
            _sandwich(C if b < 2 else J, P, out)
            _sigma_corr_into(out, sig[b, n], corr[b, n])
