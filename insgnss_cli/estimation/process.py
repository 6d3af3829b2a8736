"""Error-state process model: F, the noise spectral densities, and Φ, Qd (thesis §3.2, §4.3.1).

Continuous model ẋ = F x + G w with (thesis eqs 4.6, 4.11, 4.15–4.17; φ-angle errors in ECEF):

* δṙ = δv
* δv̇ = N δr − 2Ω_ie δv − [f^e×] ψ + Ĉ_b^e (ba + ba_ton + diag(f̂^b) sa) + Ĉ_b^e η_a
* ψ̇  = −Ω_ie ψ + Ĉ_b^e (bg + bg_ton + diag(ω̂^b_ib) sg) + Ĉ_b^e η_g
* misalignment (consider states, states.py): δv̇ += Ĉ_b^e M_a (f̂ + g_b), ψ̇ += Ĉ_b^e M_g ω̂ with
  M the off-diagonal matrix of the block's 6 states; ṁ = 0 (random constants). As for the
  consider scale factors, the gravity part M_a(−g_b) is a constant bias while the attitude holds,
  which ba takes;
* ḃ = −b/τ + η_b (Gauss–Markov, eq. 4.9, PSD 2σ²/τ from eq. 4.10); ḃ_ton = 0 (eq. 4.14);
  ṡ = −s/τ_s + η_s (eq. 4.13)
* clock: ċ = c_drift + η_c, ċ_drift = η_d; inter-system biases (TC, several GNSS): ḃ_isb = η_isb
  (random walk, PSD ``isb_psd`` m²/s, from ``gnss.isb_psd_m2_s``)

N = GM/|r|³ (3 r̂r̂ᵀ − I) − Ω_ieΩ_ie is the gradient of gravity (gravitation + centrifugal).
The turn-on and scale-factor couplings into δv̇ and ψ̇ are written out here; the thesis' eq. 4.16
prints those entries as zero, which would leave the states unobservable.

15/17 states with scale-factor consider states (``states``): ba holds the whole accelerometer
bias, and with f̂ ≈ −g_b + a_b the part diag(−g_b)·sa is a constant bias as long as the attitude
holds — ba estimates it (the 15-state bias tracks b + s_z·g). The consider coupling is therefore
diag(f̂ + g_b)·sa, the manoeuvre part only; coupling the full f̂ would make the filter attribute
the vertical bias to an unestimated state and stop estimating it.

Discretization over Δt: Φ = I + FΔt + (FΔt)²/2 (eq. 3.7, second-order Taylor) and
Qd = (Φ Q_c Φᵀ + Q_c) Δt / 2 (trapezoidal form of eq. 3.9), with Q_c = G Q Gᵀ.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from insgnss_cli.estimation.states import (
    I_ATT,
    I_BA,
    I_BA_TON,
    I_BG,
    I_BG_TON,
    I_CLK,
    I_CLK_DRIFT,
    I_ISB,
    I_MA,
    I_MG,
    I_POS,
    I_SA,
    I_SG,
    I_VEL,
    MIS_COL,
    MIS_ROW,
    StateLayout,
)
from insgnss_cli.nav.earth import GM, OMEGA_IE, gravity_ecef_xyz

# Entries of the process-parameter vector used by the compiled code.
(P_TAU_BA, P_TAU_BG, P_TAU_SA, P_TAU_SG, P_Q_VRW, P_Q_ARW, P_Q_BA, P_Q_BG, P_Q_SA, P_Q_SG, P_Q_CLK,
 P_Q_DRIFT, P_Q_ISB) = range(13)
N_PARAMS = 13


@dataclass(frozen=True)
class ProcessNoise:
    """Sensor and clock error model in SI (the filter's view; thesis Table of IMU errors)."""

    vrw: float  # accelerometer white noise density [m/s/√s]
    arw: float  # gyro white noise density [rad/√s]
    ba_sigma: float  # in-run bias σ [m/s²]
    ba_tau_s: float
    bg_sigma: float  # [rad/s]
    bg_tau_s: float
    sa_sigma: float = 0.0  # scale-factor σ [1]
    sa_tau_s: float = 36000.0  # thesis: 10 h
    sg_sigma: float = 0.0
    sg_tau_s: float = 36000.0
    clock_bias_psd: float = 0.0  # [m²/s]
    clock_drift_psd: float = 0.0  # [m²/s³]
    isb_psd: float = 0.0  # inter-system bias random walk [m²/s]

    def params(self) -> np.ndarray:
        p = np.zeros(N_PARAMS)
        p[P_TAU_BA], p[P_TAU_BG], p[P_TAU_SA], p[P_TAU_SG] = self.ba_tau_s, self.bg_tau_s, self.sa_tau_s, self.sg_tau_s
        p[P_Q_VRW], p[P_Q_ARW] = self.vrw**2, self.arw**2
        p[P_Q_BA] = 2.0 * self.ba_sigma**2 / self.ba_tau_s  # eq. 4.10
        p[P_Q_BG] = 2.0 * self.bg_sigma**2 / self.bg_tau_s
        p[P_Q_SA] = 2.0 * self.sa_sigma**2 / self.sa_tau_s
        p[P_Q_SG] = 2.0 * self.sg_sigma**2 / self.sg_tau_s
        p[P_Q_CLK], p[P_Q_DRIFT] = self.clock_bias_psd, self.clock_drift_psd
        p[P_Q_ISB] = self.isb_psd
        return p


@njit(cache=True)
def _skew_into(M: np.ndarray, r0: int, c0: int, v: np.ndarray, sign: float) -> None:
    M[r0, c0 + 1] = -sign * v[2]
    M[r0, c0 + 2] = sign * v[1]
    M[r0 + 1, c0] = sign * v[2]
    M[r0 + 1, c0 + 2] = -sign * v[0]
    M[r0 + 2, c0] = -sign * v[1]
    M[r0 + 2, c0 + 1] = sign * v[0]


@njit(cache=True)
def _block_into(M: np.ndarray, r0: int, c0: int, B: np.ndarray) -> None:
    for i in range(3):
        for j in range(3):
            M[r0 + i, c0 + j] = B[i, j]


@njit(cache=True)
def _row_dot(C: np.ndarray, i: int, x: np.ndarray) -> float:
    """(C x)_i for a 3×3 C."""
    return C[i, 0] * x[0] + C[i, 1] * x[1] + C[i, 2] * x[2]


@njit(cache=True)
def gravity_body(C_b_e: np.ndarray, r_e: np.ndarray) -> tuple[float, float, float]:
    """g_b = Ĉ_b^eᵀ g_e(r_e): gravity in the body frame."""
    gx, gy, gz = gravity_ecef_xyz(r_e[0], r_e[1], r_e[2])
    return (C_b_e[0, 0] * gx + C_b_e[1, 0] * gy + C_b_e[2, 0] * gz,
            C_b_e[0, 1] * gx + C_b_e[1, 1] * gy + C_b_e[2, 1] * gz,
            C_b_e[0, 2] * gx + C_b_e[1, 2] * gy + C_b_e[2, 2] * gz)


@njit(cache=True)
def error_dynamics(F: np.ndarray, Qc: np.ndarray, off: np.ndarray, r_e: np.ndarray, C_b_e: np.ndarray,
                   f_b: np.ndarray, w_b: np.ndarray, p: np.ndarray) -> None:
    """Fill F and Q_c = G Q Gᵀ (n×n) for the state at (r_e, C_b_e) with specific force f_b and
    angular rate w_b (body frame, compensated). Every entry is assigned, none accumulated, and
    which entries are written depends on the layout (``off``) alone: the caller zeroes F and Q_c
    once, and the entries never written stay zero (the covariance step runs every 20 ms)."""
    ip, iv, ia = off[I_POS], off[I_VEL], off[I_ATT]
    r = np.sqrt(r_e[0] ** 2 + r_e[1] ** 2 + r_e[2] ** 2)
    k = GM / r**3
    for i in range(3):
        F[ip + i, iv + i] = 1.0
        for j in range(3):
            F[iv + i, ip + j] = k * (3.0 * (r_e[i] / r) * (r_e[j] / r) - (1.0 if i == j else 0.0))
    # − Ω_ie Ω_ie (centrifugal gradient): diag(ω², ω², 0)
    F[iv + 0, ip + 0] += OMEGA_IE**2
    F[iv + 1, ip + 1] += OMEGA_IE**2
    # −2Ω_ie δv and −Ω_ie ψ, Ω_ie = [ω_ie×] with ω_ie = (0, 0, ω)
    F[iv + 0, iv + 1] = 2.0 * OMEGA_IE
    F[iv + 1, iv + 0] = -2.0 * OMEGA_IE
    F[ia + 0, ia + 1] = OMEGA_IE
    F[ia + 1, ia + 0] = -OMEGA_IE
    f_e = (_row_dot(C_b_e, 0, f_b), _row_dot(C_b_e, 1, f_b), _row_dot(C_b_e, 2, f_b))
    _skew_into(F, iv, ia, f_e, -1.0)  # −[f^e×] ψ
    _block_into(F, iv, off[I_BA], C_b_e)
    _block_into(F, ia, off[I_BG], C_b_e)
    if off[I_BA_TON] >= 0:
        _block_into(F, iv, off[I_BA_TON], C_b_e)
        _block_into(F, ia, off[I_BG_TON], C_b_e)
    if off[I_MA] >= 0:  # misalignment consider states: the manoeuvre part f + g_b, and ω
        g_b = gravity_body(C_b_e, r_e)
        for k in range(6):
            i, j = MIS_ROW[k], MIS_COL[k]
            for r in range(3):
                F[iv + r, off[I_MA] + k] = C_b_e[r, i] * (f_b[j] + g_b[j])
                F[ia + r, off[I_MG] + k] = C_b_e[r, i] * w_b[j]
    if off[I_SA] >= 0:  # estimated (27/29) or consider states (15/17)
        # consider: diag(g_b)·sa is a constant bias that ba absorbs; f − (−g_b): the manoeuvre part of f
        g_b = gravity_body(C_b_e, r_e) if off[I_BA_TON] < 0 else (0.0, 0.0, 0.0)
        for i in range(3):
            for j in range(3):
                F[iv + i, off[I_SA] + j] = C_b_e[i, j] * (f_b[j] + g_b[j])
                F[ia + i, off[I_SG] + j] = C_b_e[i, j] * w_b[j]
    for i in range(3):
        F[off[I_BA] + i, off[I_BA] + i] = -1.0 / p[P_TAU_BA]
        F[off[I_BG] + i, off[I_BG] + i] = -1.0 / p[P_TAU_BG]
        Qc[iv + i, iv + i] = p[P_Q_VRW]  # C q I Cᵀ = q I for isotropic white noise
        Qc[ia + i, ia + i] = p[P_Q_ARW]
        Qc[off[I_BA] + i, off[I_BA] + i] = p[P_Q_BA]
        Qc[off[I_BG] + i, off[I_BG] + i] = p[P_Q_BG]
        if off[I_SA] >= 0:
            F[off[I_SA] + i, off[I_SA] + i] = -1.0 / p[P_TAU_SA]
            F[off[I_SG] + i, off[I_SG] + i] = -1.0 / p[P_TAU_SG]
            Qc[off[I_SA] + i, off[I_SA] + i] = p[P_Q_SA]
            Qc[off[I_SG] + i, off[I_SG] + i] = p[P_Q_SG]
    if off[I_CLK] >= 0:
        F[off[I_CLK], off[I_CLK_DRIFT]] = 1.0
        Qc[off[I_CLK], off[I_CLK]] = p[P_Q_CLK]
        Qc[off[I_CLK_DRIFT], off[I_CLK_DRIFT]] = p[P_Q_DRIFT]
    if off[I_ISB] >= 0:  # the isb block runs to the end of the state (states.py)
        for i in range(off[I_ISB], F.shape[0]):
            Qc[i, i] = p[P_Q_ISB]


@njit(cache=True)
def sparsity_pattern(F: np.ndarray) -> np.ndarray:
    """Where F and M = FΔt + (FΔt)²/2 can be nonzero, from the nonzeros of F: (2, n, n + 1), row i of
    F in ``pattern[0, i]`` and of M in ``pattern[1, i]`` as (count, ascending columns…)."""
    n = F.shape[0]
    pattern = np.zeros((2, n, n + 1), np.int64)
    for i in range(n):
        c = 0
        for j in range(n):
            if F[i, j] != 0.0:  # (NaN ≠ 0: an entry :func:`structural_pattern` marks)
                c += 1
                pattern[0, i, c] = j
        pattern[0, i, 0] = c
    reach = np.zeros(n, np.bool_)
    for i in range(n):  # M_ij ≠ 0 only where F_ij ≠ 0 or F_ik F_kj ≠ 0 for some k
        reach[:] = False
        for t in range(pattern[0, i, 0]):
            k = pattern[0, i, 1 + t]
            reach[k] = True
            for u in range(pattern[0, k, 0]):
                reach[pattern[0, k, 1 + u]] = True
        c = 0
        for j in range(n):
            if reach[j]:
                c += 1
                pattern[1, i, c] = j
        pattern[1, i, 0] = c
    return pattern


@njit(cache=True)
def structural_pattern(off: np.ndarray, p: np.ndarray, n: int) -> np.ndarray:
    """:func:`sparsity_pattern` of every F the layout ``off`` can have with the process parameters
    ``p``: :func:`error_dynamics` of a NaN state, so every entry it computes from the state is NaN
    (never a zero by chance: a heading of exactly 0 at the start, a level IMU), and the entries it
    sets from constants and ``p`` alone are what they are in every step."""
    F, Qc = np.zeros((n, n)), np.zeros((n, n))
    nan3 = np.full(3, np.nan)
    error_dynamics(F, Qc, off, nan3, np.full((3, 3), np.nan), nan3, nan3, p)
    return sparsity_pattern(F)


@njit(cache=True)
def transition_offset_into(M: np.ndarray, F: np.ndarray, dt: float, pattern: np.ndarray) -> None:
    """M = Φ − I = FΔt + (FΔt)²/2 (eq. 3.7) into M (n×n) over the entries ``pattern`` allows
    (:func:`sparsity_pattern`); M's other entries are left as they are (zero: M starts zeroed)."""
    n = F.shape[0]
    for i in range(n):
        for t in range(pattern[1, i, 0]):
            j = pattern[1, i, 1 + t]
            M[i, j] = F[i, j] * dt
    for i in range(n):
        for t in range(pattern[0, i, 0]):
            k = pattern[0, i, 1 + t]
            c = 0.5 * (F[i, k] * dt) * dt  # (FΔt)²/2 = Σ_k ½ F_ik Δt · F_kj Δt
            for u in range(pattern[0, k, 0]):
                j = pattern[0, k, 1 + u]
                M[i, j] += c * F[k, j]


@njit(cache=True)
def discretize(F: np.ndarray, Qc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Φ = I + FΔt + (FΔt)²/2 (eq. 3.7) and Qd = (Φ Q_c Φᵀ + Q_c)Δt/2 (eq. 3.9, trapezoidal)."""
    n = F.shape[0]
    Phi = np.zeros((n, n))
    transition_offset_into(Phi, F, dt, sparsity_pattern(F))
    for i in range(n):
        Phi[i, i] += 1.0
    # Q_c is diagonal (error_dynamics fills only the diagonal): Φ Q_c Φᵀ = (Φ · diag q) Φᵀ
    q = np.diag(Qc).copy()
    Qd = 0.5 * dt * ((Phi * q) @ Phi.T + Qc)
    return Phi, Qd


def process_matrices(layout: StateLayout, noise: ProcessNoise, r_e: np.ndarray, C_b_e: np.ndarray,
                     f_b: np.ndarray, w_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F and Q_c as numpy arrays (for tests and the UKF)."""
    F, Qc = np.zeros((layout.n, layout.n)), np.zeros((layout.n, layout.n))
    error_dynamics(F, Qc, layout.offsets(), np.asarray(r_e, float), np.ascontiguousarray(C_b_e, dtype=float),
                   np.asarray(f_b, float), np.asarray(w_b, float), noise.params())
    return F, Qc
