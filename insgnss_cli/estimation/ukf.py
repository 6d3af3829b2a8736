"""Scaled unscented Kalman filter on the error state (thesis §3.3.3, eqs 3.21–3.40).

Sigma points are drawn on the error state δx ~ N(0, P) and applied to the full state with the
closed-loop feedback map (:func:`ekf.feedback`: position/velocity subtracted, attitude composed
as a rotation, sensor errors into the compensation), so every sigma point is a complete
candidate state. Prediction mechanizes every candidate through the same increments
(compiled, :func:`kernels.propagate_points`); the spread of their errors about the propagated
nominal, plus the linearly accumulated process noise Q over the interval, is the predicted P
(eqs 3.31–3.34); the mean error is fed back into the nominal. Update: each candidate goes through
the nonlinear measurement model (LC antenna through its own attitude, TC pseudorange/range
rate), z̄ = Σ Wm z_i, S = Σ Wc (z_i − z̄)(z_i − z̄)ᵀ + R, Pxz = Σ Wc (δx_i − δx̄)(z_i − z̄)ᵀ
(eqs 3.35–3.40).

Scaled UT (eqs 3.24–3.26): λ = α²(n + κ) − n, points 0, ±√(n + λ)·columns of chol(P);
Wm0 = λ/(n + λ), Wc0 = Wm0 + 1 − α² + β, Wi = 1/(2(n + λ)). States with zero variance (a zero
prior σ and no process noise: known constants) get no spread; any other Cholesky failure is
repaired by clipping the eigenvalues of the unit-diagonal P to a small positive floor (counted in
the report).

Attitude reach: a sigma point's attitude error is a rotation vector, applied as a rotation. The
spread √(n + λ)·σ = α√n·σ grows with the state count (27 states, α = 0.5: 2.6σ), so a large
heading σ puts points near or past ±180°: past π the rotation vector comes back wrapped (the
round trip through feedback/error_between no longer returns the point, and the sample covariance
shrinks), and beyond π/2 a point's rotation turns the specific force and lever arm past the
perpendicular, so the statistical linearization of the error dynamics drops to sin(ψ)/ψ of the
local one (0.15 at 156°) and the update overshoots. Such a draw is narrowed to the scaled UT with
α' = s·α, s = ψ_max/(largest attitude error of a point), ψ_max = π/2 (eqs 3.24–3.26 with α'):
mean and covariance stay exact to second order, only the sampling is kept local (counted).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from insgnss_cli.errors import FilterDivergence
from insgnss_cli.estimation.ekf import Innovation, error_into, feedback_into
from insgnss_cli.estimation.states import (
    I_BA,
    I_BA_TON,
    I_CLK,
    I_CLK_DRIFT,
    I_ISB,
    I_MA,
    I_SA,
    MIS_COL,
    MIS_ROW,
    StateLayout,
)
from insgnss_cli.nav.earth import gravity_ecef
from insgnss_cli.nav.frames import quat_to_dcm

ATT_REACH_MAX = math.pi / 2  # rad: largest attitude error a sigma point may carry (module docstring)


@dataclass(frozen=True)
class Weights:
    lam: float
    wm: np.ndarray
    wc: np.ndarray
    alpha: float
    beta: float
    kappa: float


def ukf_weights(n: int, alpha: float, beta: float, kappa: float) -> Weights:
    """Scaled UT weights (eqs 3.25–3.26); their sum is checked once (eq. 3.21)."""
    lam = alpha**2 * (n + kappa) - n
    if n + lam <= 0:
        raise ValueError(f"UKF parameters give n + λ = {n + lam:g} ≤ 0 (α={alpha}, κ={kappa})")
    wm = np.full(2 * n + 1, 1.0 / (2.0 * (n + lam)))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = wm[0] + 1.0 - alpha**2 + beta
    if not np.isclose(wm.sum(), 1.0, rtol=0, atol=1e-9):  # eq. 3.21
        raise ValueError(f"UKF mean weights sum to {wm.sum()!r}, not 1")
    return Weights(lam, wm, wc, alpha, beta, kappa)


class SigmaPoints:
    """Draws sigma-point errors from P (with a documented repair when P is not positive definite).

    ``att`` is the attitude block of the error state: draws whose attitude errors would exceed
    :data:`ATT_REACH_MAX` are narrowed (module docstring). ``w`` are the weights of the last draw.
    """

    def __init__(self, weights: Weights, att: slice | None = None) -> None:
        self.base = self.w = weights
        self.att = att
        self.repairs = 0
        self.narrowed = 0

    def draw(self, P: np.ndarray) -> np.ndarray:
        n = P.shape[0]
        self.w = self.base
        A = (n + self.w.lam) * 0.5 * (P + P.T)
        try:
            L = np.linalg.cholesky(A)
        except np.linalg.LinAlgError:
            L = self._factor_singular(A)
        if self.att is not None:
            reach = float(np.sqrt((L[self.att] ** 2).sum(axis=0)).max())  # largest |ψ_i| of the points
            if reach > ATT_REACH_MAX:  # scaled UT with α' = s·α: √(n + λ') = s·√(n + λ) (eqs 3.24–3.26)
                s = ATT_REACH_MAX / reach
                try:
                    self.w = ukf_weights(n, s * self.base.alpha, self.base.beta, self.base.kappa)
                except ValueError:  # α' so small that the weights cancel out in double precision
                    raise FilterDivergence(f"attitude σ ran away: the sigma points reach {reach:.3g} rad, beyond "
                                           f"what the unscented transform can narrow to π/2 (block att)") from None
                L = s * L
                self.narrowed += 1
        X = np.empty((2 * n + 1, n))  # eq. 3.24: 0, then the columns of L, then their negatives
        X[0], X[1 : n + 1], X[n + 1 :] = 0.0, L.T, -L.T
        return X

    def _factor_singular(self, A: np.ndarray) -> np.ndarray:
        """L with L Lᵀ = A for a positive semi-definite A that Cholesky refused. States with zero
        variance are known constants (zero prior σ, no process noise): their rows of L are zero, so
        no sigma point moves them (exact, not a repair). The rest is factored by Cholesky, or, when
        that fails too, its eigenvalues — of the unit-diagonal scaling, so that units do not decide
        what is small — are clipped to a floor of 1e-12 × the largest (a repair, counted)."""
        n = A.shape[0]
        L = np.zeros((n, n))
        live = np.flatnonzero(np.diagonal(A) > 0.0)
        if not len(live):
            return L
        A_l = A[np.ix_(live, live)]
        try:
            L[np.ix_(live, live)] = np.linalg.cholesky(A_l)
        except np.linalg.LinAlgError:
            self.repairs += 1
            s = np.sqrt(np.diagonal(A_l))
            vals, vecs = np.linalg.eigh(A_l / s[:, None] / s[None, :])
            vals = np.maximum(vals, 1e-12 * max(vals.max(), 1e-30))
            L[np.ix_(live, live)] = s[:, None] * (vecs * np.sqrt(vals))
        return L

    def mean_cov(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        mean = self.w.wm @ e
        d = e - mean
        return mean, (self.w.wc[:, None] * d).T @ d


def candidates(nav: np.ndarray, sens: np.ndarray, clock: np.ndarray, X: np.ndarray,
               layout: StateLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full-state candidates x_i = feedback(x̂, X_i) for every sigma-point error row of X."""
    navs, senss, clocks = (np.repeat(x[None, :], len(X), axis=0) for x in (nav, sens, clock))
    _candidates_into(navs, senss, clocks, X, layout.offsets())
    return navs, senss, clocks


@njit(cache=True)
def _consider_gravity_b(nav: np.ndarray, off: np.ndarray) -> np.ndarray:
    """g_b = Ĉ_b^eᵀ g_e when sa is a consider block (15/17 states) or the misalignment blocks are
    present, else zeros.

    As in ``process.error_dynamics``, a consider accelerometer scale or misalignment error acts on
    the manoeuvre part of the specific force only, f + g_b: its gravity part (diag(−g_b)·sa,
    −M_a g_b) is a constant bias that ba holds. A sigma point's perturbation therefore comes with
    the accelerometer bias shift X_sa ⊙ g_b + M(X_ma) g_b (:func:`_gravity_shift`; its compensated
    f then changes by −(diag(X_sa) + M(X_ma))(f + g_b)), removed again when the candidate's error
    is taken (:func:`_errors_into`)."""
    if (off[I_SA] < 0 or off[I_BA_TON] >= 0) and off[I_MA] < 0:
        return np.zeros(3)
    return quat_to_dcm(nav[6:10]).T @ gravity_ecef(nav[0:3])


@njit(cache=True)
def _gravity_shift(x: np.ndarray, off: np.ndarray, g_b: np.ndarray) -> np.ndarray:
    """The accelerometer-bias shift that goes with the error row ``x`` (see :func:`_consider_gravity_b`)."""
    shift = np.zeros(3)
    sa, ma = off[I_SA], off[I_MA]
    if sa >= 0 and off[I_BA_TON] < 0:
        shift += x[sa : sa + 3] * g_b
    if ma >= 0:
        for k in range(6):
            shift[MIS_ROW[k]] += x[ma + k] * g_b[MIS_COL[k]]
    return shift


@njit(cache=True)
def _candidates_into(navs: np.ndarray, senss: np.ndarray, clocks: np.ndarray, X: np.ndarray, off: np.ndarray) -> None:
    c, d = off[I_CLK], off[I_CLK_DRIFT]
    g_b = _consider_gravity_b(navs[0], off)
    for i in range(1, X.shape[0]):
        feedback_into(navs[i], senss[i], X[i], off)
        senss[i, 0:3] += _gravity_shift(X[i], off, g_b)
        if c >= 0:
            clocks[i, 0] -= X[i, c]
            clocks[i, 1] -= X[i, d]
        if off[I_ISB] >= 0:  # [c·dt, c·ḋt, ISB_1..ISB_K]: the isb block is the last (states.py)
            for j in range(clocks.shape[1] - 2):
                clocks[i, 2 + j] -= X[i, off[I_ISB] + j]


def candidate_errors(navs: np.ndarray, senss: np.ndarray, clocks: np.ndarray, layout: StateLayout) -> np.ndarray:
    """Errors of the nominal (row 0) with respect to every candidate: rows δx_i."""
    e = np.zeros((len(navs), layout.n))
    _errors_into(navs, senss, clocks, layout.offsets(), e)
    return e


@njit(cache=True)
def _errors_into(navs: np.ndarray, senss: np.ndarray, clocks: np.ndarray, off: np.ndarray, e: np.ndarray) -> None:
    c, d, ba = off[I_CLK], off[I_CLK_DRIFT], off[I_BA]
    g_b = _consider_gravity_b(navs[0], off)
    for i in range(1, navs.shape[0]):
        error_into(navs[0], senss[0], navs[i], senss[i], off, e[i])
        e[i, ba : ba + 3] -= _gravity_shift(e[i], off, g_b)
        if c >= 0:
            e[i, c] = clocks[0, 0] - clocks[i, 0]
            e[i, d] = clocks[0, 1] - clocks[i, 1]
        if off[I_ISB] >= 0:
            for j in range(clocks.shape[1] - 2):
                e[i, off[I_ISB] + j] = clocks[0, 2 + j] - clocks[i, 2 + j]


def ukf_innovation(P: np.ndarray, nav: np.ndarray, sens: np.ndarray, clock: np.ndarray, model, omega_b: np.ndarray,
                   layout: StateLayout, sigma: SigmaPoints, f_b: np.ndarray | None = None) -> Innovation | None:
    """The unscented innovation of one measurement model (eqs 3.35–3.38); every candidate carries
    its own sensor/parameter vector (estimated lever arm, time offset, mounting: states.py)."""
    built = model(nav, omega_b, clock, sens, f_b)  # the nominal first (it may absorb a receiver clock step)
    if built is None:
        return None
    z0, H0, R, kinds = built
    X = sigma.draw(P)
    navs, senss, clocks = candidates(nav, sens, clock, X, layout)
    if hasattr(model, "batch"):  # a model that evaluates many states at once (rows fixed by the nominal)
        Z = model.batch(navs, omega_b, clocks, senss, f_b)
    else:
        Z = np.empty((len(X), len(z0)))
        Z[0] = z0
        for i in range(1, len(X)):
            bi = model(navs[i], omega_b, clocks[i].copy(), senss[i], f_b)
            Z[i] = bi[0] if bi is not None and len(bi[0]) == len(z0) and bi[3] == kinds else z0
    z_mean, Szz = sigma.mean_cov(Z)
    dX = X - sigma.w.wm @ X
    dZ = Z - z_mean
    # X_i is the error of x̂ with respect to candidate i, so Pxz ≈ −P Hᵀ (see ekf.Innovation)
    Pxz = (sigma.w.wc[:, None] * dX).T @ dZ
    S = Szz + R
    H_b = H0[:, layout.n :] if H0 is not None and H0.shape[1] > layout.n else None  # appended states
    return Innovation(z_mean, 0.5 * (S + S.T), R, kinds, Pxz=Pxz, H_b=H_b)
