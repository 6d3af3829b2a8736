"""The compiled hot loop: compensate increments, mechanize, propagate the covariance.

Plain-array interfaces (numba). Packed arrays:

* ``nav`` (10): r_e (3), v_e (3), q_b_e (4) — the navigation state at the cursor time;
* ``prev`` (6): the previous compensated increments (dθ, dv) for coning/sculling;
* ``sens`` (18, 30 with misalignment, 37 with estimated parameters): sensor-error estimates ba,
  bg, ba_ton, bg_ton, sa, sg (zeros when not estimated), then the off-diagonal misalignments M_a,
  M_g, then the estimated parameters lever arm, time offset, mounting (the layout is written out
  once, at ``states.SENS_PARAMS``); the compensation uses the first 30 and ignores the parameters;
* ``cur`` (float, 6): sample index k of the next increment, fraction of sample k already used,
  time at the cursor, time since the last covariance step, and the output row counter;
* ``acc`` (6): body-frame Σdθ, Σdv since the last covariance step (mean rates for F).

Sample k of the increments covers (t[k−1], t[k]]. A stop time inside a sample consumes the
matching fraction of its increments (linear in time) and leaves the rest for the next call, so
measurements are processed at their own times, not snapped to IMU epochs.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from insgnss_cli.estimation.process import error_dynamics, transition_offset_into
from insgnss_cli.estimation.states import MIS_COL, MIS_ROW
from insgnss_cli.nav.frames import quat_to_dcm_into
from insgnss_cli.nav.strapdown import strapdown_into

C_K, C_FRAC, C_T, C_COV_DT, C_OUT = 0, 1, 2, 3, 4
N_CUR = 6
N_OUT_NAV = 10  # r, v, q
N_SENS = 18
ROWS_PER_BLOCK = 8  # sigma points a thread mechanizes side by side (propagate_points_parallel)


@njit(cache=True)
def _compensate_into(dtheta: np.ndarray, dvel: np.ndarray, k: int, share: float, dt: float, sens: np.ndarray,
                     out: np.ndarray) -> None:
    """``share`` of the measured increments of sample ``k`` → compensated, into ``out`` = (dθ, dv) (6):
    (x̃ − (b + b_ton)Δt) / (1 + s) per axis, then, with the long sensor vector, the misalignment
    removed to first order: x ← x − M̂ x (x̃ = (I + M) x). Indexed, not sliced (see
    :func:`strapdown_into` on array views in the hot loop)."""
    for i in range(3):
        out[3 + i] = (dvel[k, i] * share - (sens[i] + sens[6 + i]) * dt) / (1.0 + sens[12 + i])
        out[i] = (dtheta[k, i] * share - (sens[3 + i] + sens[9 + i]) * dt) / (1.0 + sens[15 + i])
    if sens.shape[0] > 18:
        dth_m, dv_m = (out[0], out[1], out[2]), (out[3], out[4], out[5])  # x before the correction
        for m in range(6):
            i, j = MIS_ROW[m], MIS_COL[m]
            out[3 + i] -= sens[18 + m] * dv_m[j]
            out[i] -= sens[24 + m] * dth_m[j]


@njit(cache=True)
def _compensate(dth: np.ndarray, dv: np.ndarray, dt: float, sens: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_compensate_into` of one whole sample (dθ, dv of shape (3,)), as new arrays (dθ, dv)."""
    out = np.empty(6)
    _compensate_into(dth.reshape(1, 3), dv.reshape(1, 3), 0, 1.0, dt, sens, out)
    return out[0:3], out[3:6]


@njit(cache=True)
def _advance(dtheta: np.ndarray, dvel: np.ndarray, k: int, share: float, step: float, nav: np.ndarray,
             prev: np.ndarray, sens: np.ndarray, work: np.ndarray) -> None:
    """Mechanize over ``share`` of sample ``k`` (``step`` seconds): compensate (into the scratch
    ``work``, 6), strapdown, keep the compensated increments in ``prev`` for the next step's
    coning/sculling."""
    _compensate_into(dtheta, dvel, k, share, step, sens, work)
    strapdown_into(nav, prev, work, step, nav)
    for i in range(6):
        prev[i] = work[i]


@njit(cache=True)
def _propagate_rows(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, t_from: float, t_stop: float,
                    k_next: int, navs: np.ndarray, prevs: np.ndarray, senss: np.ndarray, j0: int, j1: int) -> None:
    """Advance the state candidates j0 ≤ j < j1 from ``t_from`` to ``t_stop`` with the sample
    splitting of :func:`propagate`, sample by sample, all candidates at each sample: their
    mechanizations are independent chains, which the processor overlaps."""
    n_samples = t.shape[0]
    work = np.empty(6)
    k, t_cur = k_next, t_from
    while k < n_samples and t_cur < t_stop:
        t_to = min(t[k], t_stop)
        if t_to > t_cur:
            share, step = (t_to - t_cur) / (t[k] - t[k - 1]), t_to - t_cur
            for j in range(j0, j1):
                _advance(dtheta, dvel, k, share, step, navs[j], prevs[j], senss[j], work)
            t_cur = t_to
        if t_to < t[k]:
            break
        k += 1


@njit(cache=True)
def propagate_points(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, t_from: float, t_stop: float,
                     k_next: int, navs: np.ndarray, prevs: np.ndarray, senss: np.ndarray) -> None:
    """Advance many state candidates (sigma points; rows of navs/prevs/senss) through the same increments."""
    _propagate_rows(t, dtheta, dvel, t_from, t_stop, k_next, navs, prevs, senss, 0, navs.shape[0])


@njit(cache=True, parallel=True)
def propagate_points_parallel(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, t_from: float, t_stop: float,
                              k_next: int, navs: np.ndarray, prevs: np.ndarray, senss: np.ndarray) -> None:
    """:func:`propagate_points` with the candidates shared among numba's threads (they are independent),
    in blocks of :data:`ROWS_PER_BLOCK` rows."""
    m = navs.shape[0]
    for b in prange((m + ROWS_PER_BLOCK - 1) // ROWS_PER_BLOCK):
        j0 = b * ROWS_PER_BLOCK
        _propagate_rows(t, dtheta, dvel, t_from, t_stop, k_next, navs, prevs, senss, j0, min(j0 + ROWS_PER_BLOCK, m))


@njit(cache=True)
def _cov_scratch(n: int, pattern: np.ndarray) -> tuple:
    """Work arrays of :func:`_propagate_cov` for n states: F, Q_c, M = Φ − I, a product (n×n),
    where F and M can be nonzero in this layout (``pattern``: process.structural_pattern), and r_e, C_b_e
    and the mean rates ω_b, f_b of the step (arrays of their own: views of ``nav`` and ``acc``
    would cost a reference count each). F, Q_c and M start zeroed: entries outside the pattern
    stay zero."""
    return (np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n)),
            pattern, np.zeros(3), np.zeros((3, 3)), np.zeros(3), np.zeros(3))


@njit(cache=True)
def _phi_times_into(out: np.ndarray, M: np.ndarray, pattern: np.ndarray, X: np.ndarray) -> None:
    """out = Φ X = X + M X (Φ = I + M), over the entries of M in ``pattern[1]``."""
    for i in range(X.shape[0]):
        for j in range(X.shape[1]):
            out[i, j] = X[i, j]
        for t in range(pattern[1, i, 0]):
            k = pattern[1, i, 1 + t]
            m = M[i, k]
            for j in range(X.shape[1]):
                out[i, j] += m * X[k, j]


@njit(cache=True)
def _times_phi_t_into(P: np.ndarray, A: np.ndarray, M: np.ndarray, pattern: np.ndarray) -> None:
    """P = A Φᵀ = A + A Mᵀ for A = Φ X with X symmetric: the upper triangle, mirrored (the result is
    symmetric in exact arithmetic)."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i, n):
            s = A[i, j]
            for t in range(pattern[1, j, 0]):
                k = pattern[1, j, 1 + t]
                s += A[i, k] * M[j, k]
            P[i, j] = s
            P[j, i] = s


@njit(cache=True)
def _sandwich(X: np.ndarray, A: np.ndarray, M: np.ndarray, pattern: np.ndarray, Qc: np.ndarray, dt: float) -> None:
    """X ← Φ X Φᵀ + Qd in place. Qd = (Φ Q_c Φᵀ + Q_c)Δt/2 (eq. 3.9) with Q_c diagonal, so
    Φ X Φᵀ + Qd = Φ (X + Q_cΔt/2) Φᵀ + Q_cΔt/2 (``A``: work array)."""
    n = X.shape[0]
    for i in range(n):
        X[i, i] += 0.5 * dt * Qc[i, i]
    _phi_times_into(A, M, pattern, X)
    _times_phi_t_into(X, A, M, pattern)
    for i in range(n):
        X[i, i] += 0.5 * dt * Qc[i, i]


@njit(cache=True)
def _propagate_cov(P: np.ndarray, scratch: tuple, off: np.ndarray, nav: np.ndarray, acc: np.ndarray, dt: float,
                   proc: np.ndarray, phi_acc: np.ndarray, q_acc: np.ndarray) -> None:
    """P ← Φ P Φᵀ + Qd over one covariance step (eqs. 3.7, 3.9; :func:`process.discretize`) with the
    products over the entries of M = Φ − I the layout can make nonzero (the same sums as over its
    nonzeros: the others add exact zeros). When n×n (else 0×0 arrays): Φ also accumulated into
    ``phi_acc`` (the smoother's transition between nodes) and ``q_acc`` ← Φ q_acc Φᵀ + Qd, the
    process noise accumulated since it was zero (the UKF's step noise), on the same Φ and Qd.
    ``scratch``: :func:`_cov_scratch`."""
    F, Qc, M, A, pattern, r_e, C_b_e, w_b, f_b = scratch
    n = P.shape[0]
    for i in range(3):
        r_e[i], w_b[i], f_b[i] = nav[i], acc[i] / dt, acc[3 + i] / dt
    quat_to_dcm_into(C_b_e, nav, 6)
    error_dynamics(F, Qc, off, r_e, C_b_e, f_b, w_b, proc)
    transition_offset_into(M, F, dt, pattern)
    _sandwich(P, A, M, pattern, Qc, dt)
    if q_acc.shape[0] == n:
        _sandwich(q_acc, A, M, pattern, Qc, dt)
    if phi_acc.shape[0] == n:
        _phi_times_into(A, M, pattern, phi_acc)
        for i in range(n):  # element by element: see ekf.feedback_into
            for j in range(n):
                phi_acc[i, j] = A[i, j]
    acc[:] = 0.0


@njit(cache=True)
def propagate(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, t_stop: float, nav: np.ndarray,
              prev: np.ndarray, sens: np.ndarray, P: np.ndarray, off: np.ndarray, proc: np.ndarray,
              pattern: np.ndarray, cov_dt: float, cur: np.ndarray, acc: np.ndarray, out_every: int, out_t: np.ndarray,
              out_nav: np.ndarray, out_pdiag: np.ndarray, out_pblk: np.ndarray, out_sens: np.ndarray,
              phi_acc: np.ndarray, q_acc: np.ndarray) -> None:
    """Advance the INS and P from the cursor to ``t_stop`` (or the last sample), writing an output
    row at every ``out_every``-th IMU sample (state, diag(P), the pos/vel/att 3×3 blocks of P);
    ``pattern``: ``process.structural_pattern`` of ``off`` and ``proc`` (made once per run);
    Φ accumulates into ``phi_acc`` and the step's process noise into ``q_acc`` (see
    :func:`_propagate_cov`; 0×0 arrays when not wanted). When the row that fills ``out_t`` is
    written it returns at once, before ``t_stop`` (``cur[C_OUT]`` = the row count): the caller takes
    the rows, sets ``cur[C_OUT]`` to 0 and calls again with the same ``t_stop`` — the same result as
    one call (the pending covariance step waits in ``cur[C_COV_DT]`` and ``acc``)."""
    n = P.shape[0]
    scratch = _cov_scratch(n, pattern)
    work = np.empty(6)
    k = int(cur[C_K])
    n_samples = t.shape[0]
    while k < n_samples:
        dt_k = t[k] - t[k - 1]
        t_from = cur[C_T]
        t_to = t[k]
        partial = t_stop < t_to
        if partial:
            t_to = t_stop
        step = t_to - t_from
        if step > 0.0:
            _advance(dtheta, dvel, k, step / dt_k, step, nav, prev, sens, work)
            for i in range(6):
                acc[i] += prev[i]
            cur[C_COV_DT] += step
            cur[C_T] = t_to
        if partial:
            cur[C_FRAC] = (t_to - t[k - 1]) / dt_k
            break
        cur[C_FRAC] = 0.0
        if cur[C_COV_DT] >= cov_dt:
            _propagate_cov(P, scratch, off, nav, acc, cur[C_COV_DT], proc, phi_acc, q_acc)
            cur[C_COV_DT] = 0.0
        if k % out_every == 0:
            row = int(cur[C_OUT])
            if row < out_t.shape[0]:
                out_t[row] = t[k]
                out_nav[row] = nav
                for i in range(out_pdiag.shape[1]):  # width n, or 0 when no solution column takes it
                    out_pdiag[row, i] = P[i, i]
                for b in range(3):  # pos, vel, att are the first three blocks (states.py)
                    for i in range(3):
                        for j in range(3):
                            out_pblk[row, b, i, j] = P[3 * b + i, 3 * b + j]
                for i in range(out_sens.shape[1]):
                    out_sens[row, i] = sens[i]
                cur[C_OUT] = row + 1
                if row + 1 == out_t.shape[0]:  # rows full: back to the caller, which empties them and
                    cur[C_K] = k + 1  # calls again with the same t_stop (the loop goes on from k + 1)
                    return
        k += 1
    cur[C_K] = k
    if cur[C_COV_DT] > 0.0:  # bring P to the stop time: a measurement update (or the end) follows
        _propagate_cov(P, scratch, off, nav, acc, cur[C_COV_DT], proc, phi_acc, q_acc)
        cur[C_COV_DT] = 0.0
