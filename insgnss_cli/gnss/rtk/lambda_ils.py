"""Integer least squares by the LAMBDA method: min (â − a)ᵀ Q⁻¹ (â − a) over integer a.

1. Q = Lᵀ D L (L unit lower triangular, factorised from the last row up: de Jonge & Tiberius 1996,
   LGR-12 §3.3), so that the search runs over the last component first with the smallest
   conditional variances.
2. Z-transformation (decorrelation, de Jonge & Tiberius §3.4; Teunissen 1995 §3): integer Gauss
   transformations make |L_ij| ≤ ½, and neighbouring components are swapped while that lowers
   D_j+1 (the "reduction" of Chang, Yang & Zhou 2005 MLAMBDA, Alg. 2.1). Z is unimodular:
   z = Zᵀ a, Q_z = Zᵀ Q Z = Lᵀ D L with the reduced L, D.
3. Search with a shrinking ellipsoid (Chang et al. 2005 Alg. 3.1, the Schnorr–Euchner
   enumeration): depth-first from the last component, each step taking the integers nearest the
   conditional estimate in zig-zag order; once m candidates are held, the radius is the largest
   of their squared norms and a better candidate replaces the worst.
4. Back-transformation a = Z⁻ᵀ z (Z is integer and unimodular, so a is integer).

Also the bootstrapped success rate P_s = Π (2Φ(1/(2√d_i)) − 1) of the decorrelated D (Teunissen
1998, "Success probability of integer GPS ambiguity rounding and bootstrapping"), a lower bound
of the ILS success rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.special import erf


@dataclass(frozen=True)
class IlsResult:
    """``candidates`` (m, n) integer vectors best first; ``sqnorm`` (m,) their (â − a)ᵀQ⁻¹(â − a);
    ``Z`` the decorrelating transformation (z = Zᵀa); ``L``, ``D`` of Q_z = Lᵀ diag(D) L."""

    candidates: np.ndarray
    sqnorm: np.ndarray
    Z: np.ndarray
    L: np.ndarray
    D: np.ndarray

    @property
    def ratio(self) -> float:
        """Second-best over best squared norm (≥ 1; inf when the best fits exactly)."""
        if len(self.sqnorm) < 2:
            return math.nan
        return float(self.sqnorm[1] / self.sqnorm[0]) if self.sqnorm[0] > 0 else math.inf


@njit(cache=True)
def _round(x: float) -> float:
    return math.floor(x + 0.5)


@njit(cache=True)
def _ltdl(Q: np.ndarray, L: np.ndarray, D: np.ndarray) -> bool:
    """Q = Lᵀ diag(D) L with L unit lower triangular (de Jonge & Tiberius 1996 §3.3); False when
    Q is not positive definite."""
    A = Q.copy()
    n = A.shape[0]
    for i in range(n - 1, -1, -1):
        D[i] = A[i, i]
        if not D[i] > 0.0:
            return False
        sd = math.sqrt(D[i])
        for c in range(i + 1):
            L[i, c] = A[i, c] / sd
        for j in range(i):
            for c in range(j + 1):
                A[j, c] -= L[i, c] * L[i, j]
        lii = L[i, i]
        for c in range(i + 1):
            L[i, c] /= lii
    return True


@njit(cache=True)
def _gauss(L: np.ndarray, Z: np.ndarray, i: int, j: int) -> None:
    """Integer Gauss transformation making |L[i, j]| ≤ ½ (column j minus μ × column i)."""
    mu = _round(L[i, j])
    if mu != 0.0:
        n = L.shape[0]
        for k in range(i, n):
            L[k, j] -= mu * L[k, i]
        for k in range(n):
            Z[k, j] -= mu * Z[k, i]


@njit(cache=True)
def _permute(L: np.ndarray, D: np.ndarray, j: int, delta: float, Z: np.ndarray) -> None:
    """Swap components j and j+1 and update L, D (de Jonge & Tiberius 1996 eq. 3.19–3.21)."""
    n = L.shape[0]
    eta = D[j] / delta
    lam = D[j + 1] * L[j + 1, j] / delta
    D[j] = eta * D[j + 1]
    D[j + 1] = delta
    for k in range(j):
        a0 = L[j, k]
        a1 = L[j + 1, k]
        L[j, k] = -L[j + 1, j] * a0 + a1
        L[j + 1, k] = eta * a0 + lam * a1
    L[j + 1, j] = lam
    for k in range(j + 2, n):
        L[k, j], L[k, j + 1] = L[k, j + 1], L[k, j]
    for k in range(n):
        Z[k, j], Z[k, j + 1] = Z[k, j + 1], Z[k, j]


@njit(cache=True)
def _reduce(L: np.ndarray, D: np.ndarray, Z: np.ndarray) -> None:
    """Decorrelation in place (MLAMBDA reduction, Chang et al. 2005 Alg. 2.1)."""
    n = D.shape[0]
    j = n - 2
    k = n - 2
    while j >= 0:
        if j <= k:
            for i in range(j + 1, n):
                _gauss(L, Z, i, j)
        delta = D[j] + L[j + 1, j] ** 2 * D[j + 1]
        if delta + 1e-6 < D[j + 1]:
            _permute(L, D, j, delta, Z)
            k = j
            j = n - 2
        else:
            j -= 1


def ltdl(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Q = Lᵀ diag(D) L with L unit lower triangular (de Jonge & Tiberius 1996 §3.3)."""
    Q = np.ascontiguousarray(Q, dtype=float)
    L, D = np.zeros(Q.shape), np.zeros(len(Q))
    if not _ltdl(Q, L, D):
        raise np.linalg.LinAlgError("ambiguity covariance not positive definite")
    return L, D


def decorrelate(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Z, L, D with Zᵀ Q Z = Lᵀ diag(D) L reduced (MLAMBDA reduction, Chang et al. 2005 Alg. 2.1)."""
    L, D = ltdl(Q)
    Z = np.eye(len(D))
    _reduce(L, D, Z)
    return Z, L, D


@njit(cache=True)
def _search(L: np.ndarray, D: np.ndarray, zs: np.ndarray, m: int, max_loop: int):
    n = D.shape[0]
    nn, imax = 0, 0
    chi2 = np.inf
    S = np.zeros((n, n))
    dist = np.zeros(n)
    zb = np.zeros(n)
    z = np.zeros(n)
    step = np.zeros(n)
    zn = np.zeros((m, n))
    s = np.zeros(m)
    k = n - 1
    zb[k] = zs[k]
    z[k] = _round(zb[k])
    y = zb[k] - z[k]
    step[k] = 1.0 if y > 0 else -1.0
    done = False
    for _ in range(max_loop):
        newdist = dist[k] + y * y / D[k]
        if newdist < chi2:
            if k != 0:  # down one level: the conditional estimate of component k − 1
                k -= 1
                dist[k] = newdist
                for i in range(k + 1):
                    S[k, i] = S[k + 1, i] + (z[k + 1] - zb[k + 1]) * L[k + 1, i]
                zb[k] = zs[k] + S[k, k]
                z[k] = _round(zb[k])
                y = zb[k] - z[k]
                step[k] = 1.0 if y > 0 else -1.0
            else:  # a candidate: keep the m best, shrink the ellipsoid to the worst kept
                if nn < m:
                    if nn == 0 or newdist > s[imax]:
                        imax = nn
                    zn[nn] = z
                    s[nn] = newdist
                    nn += 1
                else:
                    if newdist < s[imax]:
                        zn[imax] = z
                        s[imax] = newdist
                        imax = int(np.argmax(s))
                    chi2 = s[imax]
                z[0] += step[0]  # next integer of the first component, zig-zag
                y = zb[0] - z[0]
                step[0] = -step[0] - (1.0 if step[0] > 0 else -1.0)
        else:
            if k == n - 1:
                done = True
                break
            k += 1  # up one level: next integer there
            z[k] += step[k]
            y = zb[k] - z[k]
            step[k] = -step[k] - (1.0 if step[k] > 0 else -1.0)
    return zn[:nn], s[:nn], done


def search(L: np.ndarray, D: np.ndarray, zs: np.ndarray, m: int = 2, max_loop: int = 100000
           ) -> tuple[np.ndarray, np.ndarray]:
    """The m integer vectors nearest zs in the metric (Lᵀ D L)⁻¹, best first (Chang et al. 2005
    Alg. 3.1, shrinking ellipsoid). Returns (candidates (m, n), squared norms (m,))."""
    zn, s, done = _search(np.ascontiguousarray(L), np.ascontiguousarray(D), np.ascontiguousarray(zs, dtype=float),
                          m, max_loop)
    if not done:
        raise RuntimeError("LAMBDA search did not finish")
    order = np.argsort(s, kind="stable")
    return zn[order], s[order]


def lambda_ils(a_float: np.ndarray, Q: np.ndarray, m: int = 2) -> IlsResult:
    """The m best integer solutions of min (â − a)ᵀ Q⁻¹ (â − a) (LAMBDA: decorrelation + search)."""
    a = np.asarray(a_float, dtype=float)
    Z, L, D = decorrelate(np.asarray(Q, dtype=float))
    # integer parts of â removed first: the search works on the small fractional part (exact, as Z is integer)
    a0 = np.round(a)
    z_float = Z.T @ (a - a0)
    cand_z, sq = search(L, D, z_float, m)
    cand = np.linalg.solve(Z.T, cand_z.T).T
    return IlsResult(np.round(cand) + a0, sq, Z, L, D)


def bootstrap_success_rate(D: np.ndarray) -> float:
    """Π (2Φ(1/(2√d_i)) − 1) over the conditional variances of the decorrelated ambiguities
    (Teunissen 1998), Φ the standard normal CDF: 2Φ(x) − 1 = erf(x/√2)."""
    return float(np.prod(erf(1.0 / (2.0 * np.sqrt(np.asarray(D, dtype=float))) / math.sqrt(2.0))))
