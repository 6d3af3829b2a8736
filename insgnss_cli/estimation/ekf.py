"""Kalman measurement update (Joseph form, χ² gating) and closed-loop feedback (thesis §3.2, §4.1.3)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np
from numba import njit

from insgnss_cli.chi2 import chi2_ppf
from insgnss_cli.errors import FilterDivergence
from insgnss_cli.estimation.states import (
    I_ATT,
    I_BA,
    I_BA_TON,
    I_BG,
    I_BG_TON,
    I_DT,
    I_LEVER,
    I_MA,
    I_MG,
    I_MOUNT,
    I_POS,
    I_SA,
    I_SG,
    I_VEL,
    PAR_DT,
    PAR_LEVER,
    PAR_MOUNT,
    StateLayout,
)
from insgnss_cli.nav.frames import quat_conjugate, quat_multiply, quat_normalize, quat_to_rotvec, rotvec_to_quat


@dataclass
class UpdateResult:
    dx: np.ndarray  # state correction (zeros when rejected)
    accepted: bool
    nis: float  # normalized innovation squared zᵀ S⁻¹ z
    S: np.ndarray  # innovation covariance H P Hᵀ + R


@cache  # called at every epoch with the same few (dof, probability) pairs
def gate_threshold(dof: int, probability: float) -> float:
    """χ² gate: the ``probability`` quantile of χ²(dof)."""
    return float(chi2_ppf(probability, dof))


@dataclass
class Innovation:
    """One epoch's innovation z = h(x̂) − y with its covariance S and what builds the gain.

    EKF: ``H`` (z ≈ H δx). UKF: ``Pxz``, the cross-covariance of the sigma-point errors and
    innovations (≈ −P Hᵀ for a linear model). Rows can be dropped (per-satellite gating).
    """

    z: np.ndarray
    S: np.ndarray
    R: np.ndarray
    kinds: list[str]
    H: np.ndarray | None = None
    Pxz: np.ndarray | None = None
    H_b: np.ndarray | None = None  # UKF: the rows' columns on appended states (linear in them; estimation.appended)
    G: np.ndarray | None = None  # EKF: H P of the P the innovation was made of (:meth:`linear`; the gain's G)

    @classmethod
    def linear(cls, P: np.ndarray, z: np.ndarray, H: np.ndarray, R: np.ndarray, kinds: list[str]) -> Innovation:
        """z with S = H P Hᵀ + R (symmetrized) and G = H P, which :func:`apply_update` of the same P
        uses (P must not change in between)."""
        H = np.ascontiguousarray(H, dtype=np.float64)
        R = np.ascontiguousarray(R, dtype=np.float64)
        G, S = _project(np.ascontiguousarray(P, dtype=np.float64), H, R)
        return cls(z, S, R, kinds, H=H, G=G)

    def subset(self, rows: np.ndarray) -> Innovation:
        kinds = [k for k, keep in zip(self.kinds, rows, strict=True) if keep]
        return Innovation(self.z[rows], self.S[np.ix_(rows, rows)], self.R[np.ix_(rows, rows)], kinds,
                          None if self.H is None else self.H[rows], None if self.Pxz is None else self.Pxz[:, rows],
                          None if self.H_b is None else self.H_b[rows], None if self.G is None else self.G[rows])

    def joint(self, P: np.ndarray, P_joint: np.ndarray) -> Innovation:
        """This unscented innovation (of the INS states' covariance P) as a linear one on the joint
        state with appended states (covariance ``P_joint``): the statistical linearisation
        H̃ = −(P⁻¹ Pxz)ᵀ (Pxz ≈ −P H̃ᵀ), the spread it leaves, S − H̃ P H̃ᵀ, counted as noise
        (so that with no appended state S is the UKF's own), and the appended columns ``H_b``
        (Lefebvre et al. 2002: the measurement is linear in those states)."""
        H_x = -spd_solve(P, self.Pxz).T
        R = self.S - H_x @ P @ H_x.T
        return Innovation.linear(P_joint, self.z, np.hstack((H_x, self.H_b)), 0.5 * (R + R.T), self.kinds)


@njit(cache=True)
def _solve_lower(L: np.ndarray, B: np.ndarray, transposed: bool) -> np.ndarray:
    """L⁻¹ B, or L⁻ᵀ B when ``transposed``, for a Cholesky factor L (m, m; lower, positive
    diagonal) and B (m, k): forward or back substitution, no second factorization."""
    m = L.shape[0]
    X = np.empty((m, B.shape[1]))
    for step in range(m):
        i = m - 1 - step if transposed else step
        row = B[i].copy()
        for k in range(i + 1, m) if transposed else range(i):
            lik = L[k, i] if transposed else L[i, k]
            for j in range(row.size):
                row[j] -= lik * X[k, j]
        X[i] = row / L[i, i]
    return X


@njit(cache=True)
def _cholesky(A: np.ndarray) -> tuple[np.ndarray, bool]:
    """(L, True) with L Lᵀ = A, L lower with a positive diagonal, for a symmetric positive-definite
    A (m, m); (partial L, False) when a pivot is not positive (A not numerically positive definite)."""
    m = A.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return L, False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, m):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    return L, True


@njit(cache=True)
def _cholesky_solve(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, bool]:
    """(A⁻¹ B, True) by the Cholesky factor of a symmetric positive-definite A (m, m), or
    (B, False) when a pivot is not positive (A not numerically positive definite)."""
    L, ok = _cholesky(A)
    if not ok:
        return B, False
    return _solve_lower(L, _solve_lower(L, B, False), True), True


@njit(cache=True)
def _project(P: np.ndarray, H: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G, S): G = H P and S = ½(X + Xᵀ) for X = G Hᵀ + R (eq. 3.10)."""
    G = H @ P
    X = G @ H.T + R
    return G, 0.5 * (X + X.T)


@njit(cache=True)
def _update_core(P: np.ndarray, S: np.ndarray, z: np.ndarray, G: np.ndarray, H: np.ndarray, Y: np.ndarray,
                 gate: float, consider: np.ndarray) -> tuple[int, float, np.ndarray]:
    """The update of :func:`apply_update` with P changed in place: (status, NIS, δx) with status
    0 (S not positive definite), 1 (gated: NIS > ``gate`` ≥ 0), 2 (applied). EKF: ``H`` (m, n) and
    Y = R; UKF: ``H`` 0×0, G = −Pxzᵀ and Y = S. ``consider``: n flags, or none (length 0).
    The products are BLAS's (numba's @): the joint updates with carrier-phase ambiguities are
    ~100 states × 30 rows."""
    m, n = G.shape
    L, ok = _cholesky(S)
    if not ok:
        return 0, math.inf, np.zeros(n)
    W = np.empty((m, n + 1))  # L⁻¹ [z | G]: the NIS and the gain from one solve
    for r in range(m):
        W[r, 0] = z[r]
        for j in range(n):
            W[r, 1 + j] = G[r, j]
    W = _solve_lower(L, W, False)
    nis = 0.0
    for r in range(m):
        nis += W[r, 0] * W[r, 0]
    if gate >= 0.0 and nis > gate:
        return 1, nis, np.zeros(n)
    Kt = np.ascontiguousarray(_solve_lower(L, W, True)[:, 1:])  # Kᵀ = S⁻¹ G (m, n); columns solved apart
    if consider.shape[0]:
        for j in range(n):
            if consider[j]:
                Kt[:, j] = 0.0
    K = np.ascontiguousarray(Kt.T)
    B = P - K @ G  # B = P − K G
    C = (B @ H.T if H.shape[0] else np.ascontiguousarray(G.T)) - K @ Y  # EKF: B Hᵀ − K R; UKF: Gᵀ − K S
    B -= C @ Kt  # P = B − C Kᵀ, symmetrized
    for i in range(n):
        for j in range(n):
            P[i, j] = 0.5 * (B[i, j] + B[j, i])
    return 2, nis, K @ z


PINV_RCOND = 1e-12  # eigenvalues of the unit-diagonal covariance below this × the largest count as zero


def spd_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A⁻¹ B for a symmetric positive semi-definite A (a covariance: the smoother's gains, the
    consider split) by a compiled Cholesky solve. B (m,) or (m, k).

    A singular or near-singular A has a defined answer, the minimum-norm solution A⁺ B
    (:func:`psd_pinv_solve`): a zero prior σ with no process noise makes a state a known constant
    with a zero row and column in P, and the RTS gain C (P⁻)⁺ is the one of the smoother without
    that state (its gain columns are zero; range(Cᵀ) ⊆ range(P⁻) since C = P⁺Φᵀ and
    P⁻ = ΦP⁺Φᵀ + Q; Särkkä 2013 §8.1 with the pseudo-inverse)."""
    A = np.ascontiguousarray(A, dtype=np.float64)
    B2 = np.ascontiguousarray(np.reshape(B, (A.shape[0], -1)), dtype=np.float64)
    X, ok = _cholesky_solve(A, B2)
    if not ok:
        X = psd_pinv_solve(A, B2)
    return X.reshape(np.shape(B))


def psd_pinv_solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A⁺ B for a symmetric positive semi-definite A (m, m) and B (m, k).

    States with zero variance (known constants) are dropped: their rows of the result are zero.
    The rest is scaled to unit diagonal, D⁻½ A D⁻½ (so that m², rad² and (m/s²)² compare fairly),
    and solved by Cholesky; when that still fails (states the data tie together, or rounding made
    A slightly indefinite), by its eigen-decomposition with eigenvalues below
    :data:`PINV_RCOND` × the largest taken as zero (the pseudo-inverse in the scaled metric)."""
    X = np.zeros_like(B)
    d = np.diagonal(A).copy()
    live = np.flatnonzero(d > 0.0)
    if not len(live):
        return X
    s = 1.0 / np.sqrt(d[live])
    A_s = np.ascontiguousarray(A[np.ix_(live, live)] * s[:, None] * s[None, :])
    B_s = np.ascontiguousarray(B[live] * s[:, None])
    Y, ok = _cholesky_solve(A_s, B_s)
    if not ok:
        vals, vecs = np.linalg.eigh(0.5 * (A_s + A_s.T))
        keep = vals > PINV_RCOND * max(vals.max(), 0.0)
        Y = (vecs[:, keep] / vals[keep]) @ (vecs[:, keep].T @ B_s)
    X[live] = Y * s[:, None]
    return X


_NO_H = np.zeros((0, 0))  # the UKF form of :func:`_update_core`
_NO_CONSIDER = np.zeros(0, np.bool_)


def apply_update(P: np.ndarray, inn: Innovation, gate: float | None,
                 consider: np.ndarray | None = None) -> UpdateResult:
    """Kalman update (eqs 3.10–3.12; UKF eqs 3.37–3.40): gate on zᵀS⁻¹z, then P in place.

    With G = H P (EKF) or −Pxzᵀ (UKF) the gain is K = Gᵀ S⁻¹ in both, and one Cholesky factor L
    of S gives the NIS |L⁻¹z|² and Kᵀ = L⁻ᵀ L⁻¹ G. With B = P − K G = (I − KH) P:

    * EKF: Joseph form (I − KH) P (I − KH)ᵀ + K R Kᵀ = B − (B Hᵀ − K R) Kᵀ, the same congruence
      with the products of the rank-m K H taken first: O(n²m), not O(n³);
    * UKF: P + K Pxzᵀ + Pxz Kᵀ + K S Kᵀ = B − (Gᵀ − K S) Kᵀ (= P − K S Kᵀ for this K).

    The result, symmetric in exact arithmetic, is symmetrized. ``consider`` (bool mask, n) marks
    consider states (Schmidt–Kalman): their gain rows are set to zero; both forms hold for any gain.
    """
    S = np.ascontiguousarray(inn.S, dtype=np.float64)
    if inn.H is not None:
        H = np.ascontiguousarray(inn.H, dtype=np.float64)
        G = inn.G if inn.G is not None else H @ P
        Y = np.ascontiguousarray(inn.R, dtype=np.float64)
    else:
        H, G, Y = _NO_H, np.ascontiguousarray(-inn.Pxz.T), S
    z = np.ascontiguousarray(inn.z, dtype=np.float64)
    status, nis, dx = _update_core(P, S, z, G, H, Y, -1.0 if gate is None else float(gate),
                                   _NO_CONSIDER if consider is None else consider)
    return UpdateResult(dx, status == 2, nis, inn.S)


def kalman_update(P: np.ndarray, z: np.ndarray, H: np.ndarray, R: np.ndarray, gate: float | None) -> UpdateResult:
    """EKF update with z = h(x̂) − y ≈ H δx (see :func:`apply_update`)."""
    return apply_update(P, Innovation.linear(P, z, H, R, []), gate)


def screen_rows(inn: Innovation, gate_1dof: float) -> np.ndarray:
    """Rows whose own normalized innovation z_i²/S_ii passes the 1-dof χ² gate (per satellite)."""
    return inn.z**2 <= gate_1dof * np.diag(inn.S)


@njit(cache=True)
def feedback_into(nav: np.ndarray, sens: np.ndarray, dx: np.ndarray, off: np.ndarray) -> None:
    """Apply an error-state correction to the navigation state and the sensor estimates (closed
    loop, thesis §4.1.3); the error state is then zero. Errors are estimate − truth; sensor
    states are the errors left in the compensated output (see ``states``). ``off`` =
    :meth:`StateLayout.offsets` (compiled: the UKF applies it to every sigma point)."""
    p, v, a = off[I_POS], off[I_VEL], off[I_ATT]
    # element by element here and in error_into: a slice assignment would compile numba's
    # shape-mismatch message (string formatting) into the kernel, ~1 s of the install's compilation
    for t in range(3):
        nav[t] -= dx[p + t]
        nav[3 + t] -= dx[v + t]
    # Ĉ = (I + [ψ×]) C  →  C = (I − [ψ×]) Ĉ: rotate the e-frame side by −ψ
    q = quat_normalize(quat_multiply(rotvec_to_quat(-dx[a : a + 3]), nav[6:10]))
    for t in range(4):
        nav[6 + t] = q[t]
    # f̂ = (f̃ − b̂Δt)/(1 + ŝ): removing a residual x_b from f̂ means b̂ += x_b (1 + ŝ)
    for block, i, s in ((I_BA, 0, 12), (I_BG, 3, 15), (I_BA_TON, 6, 12), (I_BG_TON, 9, 15)):
        o = off[block]
        if o >= 0:
            for t in range(3):
                sens[i + t] += dx[o + t] * (1.0 + sens[s + t])
    for block, i in ((I_SA, 12), (I_SG, 15)):
        o = off[block]
        if o >= 0:
            for t in range(3):
                sens[i + t] = (1.0 + sens[i + t]) * (1.0 + dx[o + t]) - 1.0
    for block, i in ((I_MA, 18), (I_MG, 24)):  # f̂ = x − M̂x: a residual M_r leaves (M − M̂) = M_r
        o = off[block]
        if o >= 0:
            for t in range(6):
                sens[i + t] += dx[o + t]
    for block, i, k in ((I_LEVER, PAR_LEVER, 3), (I_DT, PAR_DT, 1), (I_MOUNT, PAR_MOUNT, 3)):
        o = off[block]  # estimated parameters (states.py): p̂ ← p̂ − δp
        if o >= 0:
            for t in range(k):
                sens[i + t] -= dx[o + t]


def feedback(nav: np.ndarray, sens: np.ndarray, dx: np.ndarray, layout: StateLayout) -> None:
    """:func:`feedback_into` with the offsets of ``layout``."""
    feedback_into(nav, sens, dx, layout.offsets())


@njit(cache=True)
def error_into(nav: np.ndarray, sens: np.ndarray, nav_true: np.ndarray, sens_true: np.ndarray, off: np.ndarray,
               dx: np.ndarray) -> None:
    """The error state δx with ``feedback_into(nav, sens, δx)`` = (nav_true, sens_true): the inverse
    of :func:`feedback_into` (used to express sigma points relative to the nominal state); written
    into the blocks of ``dx`` that ``off`` names."""
    p, v, a = off[I_POS], off[I_VEL], off[I_ATT]
    psi = quat_to_rotvec(quat_multiply(nav_true[6:10], quat_conjugate(nav[6:10])))
    for t in range(3):
        dx[p + t] = nav[t] - nav_true[t]
        dx[v + t] = nav[3 + t] - nav_true[3 + t]
        dx[a + t] = -psi[t]
    for block, i, s in ((I_BA, 0, 12), (I_BG, 3, 15), (I_BA_TON, 6, 12), (I_BG_TON, 9, 15)):
        o = off[block]
        if o >= 0:
            for t in range(3):
                dx[o + t] = (sens_true[i + t] - sens[i + t]) / (1.0 + sens[s + t])
    for block, i in ((I_SA, 12), (I_SG, 15)):
        o = off[block]
        if o >= 0:
            for t in range(3):
                dx[o + t] = (1.0 + sens_true[i + t]) / (1.0 + sens[i + t]) - 1.0
    for block, i in ((I_MA, 18), (I_MG, 24)):
        o = off[block]
        if o >= 0:
            for t in range(6):
                dx[o + t] = sens_true[i + t] - sens[i + t]
    for block, i, k in ((I_LEVER, PAR_LEVER, 3), (I_DT, PAR_DT, 1), (I_MOUNT, PAR_MOUNT, 3)):
        o = off[block]
        if o >= 0:
            for t in range(k):
                dx[o + t] = sens[i + t] - sens_true[i + t]


def error_between(nav: np.ndarray, sens: np.ndarray, nav_true: np.ndarray, sens_true: np.ndarray,
                  layout: StateLayout) -> np.ndarray:
    """:func:`error_into` as a new array of ``layout``'s size."""
    dx = np.zeros(layout.n)
    error_into(nav, sens, nav_true, sens_true, layout.offsets(), dx)
    return dx


@njit(cache=True)
def _first_problem(P: np.ndarray, nav: np.ndarray, i_pos: int) -> tuple[int, float]:
    """(code, value) of :func:`check_health`: (0, largest position variance) when healthy, (1, index)
    for the first variance that is negative, infinite or NaN, (2, 0) for a non-finite state."""
    worst = 0.0
    for i in range(P.shape[0]):
        d = P[i, i]
        if not (d >= 0.0 and d < math.inf):
            return 1, float(i)
        if i_pos <= i < i_pos + 3 and d > worst:
            worst = d
    for i in range(nav.shape[0]):
        if not math.isfinite(nav[i]):
            return 2, 0.0
    return 0, worst


def check_health(P: np.ndarray, nav: np.ndarray, layout: StateLayout, t_rel: float, max_pos_sigma_m: float) -> None:
    """Stop with one line naming the epoch and block when the filter has diverged."""
    code, value = _first_problem(P, nav, layout.offset("pos"))
    if code == 1:
        raise FilterDivergence(f"covariance lost positive definiteness in block {layout.block_of(int(value))}",
                               f"t = {t_rel:.3f} s")
    if code == 2:
        raise FilterDivergence("navigation state is not finite (NaN)", f"t = {t_rel:.3f} s")
    sig = math.sqrt(value)
    if sig > max_pos_sigma_m:
        raise FilterDivergence(f"position σ ran away to {sig:.3g} m (block pos)", f"t = {t_rel:.3f} s")
