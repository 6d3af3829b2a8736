"""States appended to the INS error state outside the compiled propagation: carrier-phase ambiguities,
single-differenced ionosphere, a cloned antenna position (``estimation.measurements.rtk``, ``tdcp``).

The joint error state is [δx (n, the INS layout), δb (m)], δb = b̂ − b like every other error state.
The appended states are constants with an optional random walk, so the joint transition is
blockdiag(Φ, I) and only three blocks are kept: P (the INS block, propagated by the kernels as
before), P_xb = Cov(δx, δb) (n, m) and P_bb (m, m). A time step maps

    P_xb ← Φ P_xb,        P_bb ← P_bb + diag(q²) Δt

with Φ the INS transition of the step (EKF: the kernels' Φ; UKF: its statistical linearisation
Φ̃ = Dᵀ P⁻¹, D the sigma-point cross-covariance of the step, Lefebvre et al. 2002 — the same D as
the UKF smoother's, Särkkä 2008 eq. 14). A state not *active* has no row or column in the joint
covariance (:meth:`joint`); (re)starting one clears its correlations (a new ambiguity arc); a
*clone* copies a linear function J δx of the INS error with its full correlations (stochastic
cloning, Roumeliotis & Burdick 2002).
"""

from __future__ import annotations

import numpy as np


class AppendedStates:
    def __init__(self, n_ins: int, m: int) -> None:
        self.n = n_ins
        self.x = np.zeros(m)  # nominal values b̂
        self.P_xb = np.zeros((n_ins, m))
        self.P_bb = np.zeros((m, m))
        self.q = np.zeros(m)  # random-walk σ per √s
        self.active = np.zeros(m, bool)
        self.P_ins: np.ndarray | None = None  # the loop's INS covariance (attached by run_filter, updated in place)

    def cols(self) -> np.ndarray:
        """The active states in joint order (after the n INS states)."""
        return np.flatnonzero(self.active)

    def reset(self, idx, value, sigma: float, q: float = 0.0) -> None:
        """(Re)start states ``idx`` at ``value`` with σ, uncorrelated with everything else."""
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        self.x[idx] = value
        self.P_xb[:, idx] = 0.0
        self.P_bb[idx, :] = 0.0
        self.P_bb[:, idx] = 0.0
        self.P_bb[idx, idx] = sigma**2
        self.q[idx] = q
        self.active[idx] = True

    def clone(self, idx, value: np.ndarray, J: np.ndarray, P: np.ndarray) -> None:
        """States ``idx`` := J δx (J (k, n)) at ``value``: Cov = J P Jᵀ, with the INS J P and with the
        other appended states J P_xb (stochastic cloning)."""
        idx = np.asarray(idx, dtype=np.int64)
        self.active[idx] = False
        others = self.cols()
        self.x[idx] = value
        self.P_xb[:, idx] = P @ J.T
        self.P_bb[np.ix_(idx, idx)] = J @ P @ J.T
        cross = J @ self.P_xb[:, others]
        self.P_bb[np.ix_(idx, others)] = cross
        self.P_bb[np.ix_(others, idx)] = cross.T
        self.q[idx] = 0.0
        self.active[idx] = True

    def drop(self, idx) -> None:
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        self.P_xb[:, idx] = 0.0
        self.P_bb[idx, :] = 0.0
        self.P_bb[:, idx] = 0.0
        self.active[idx] = False

    def propagate(self, phi: np.ndarray, dt: float) -> None:
        """One time step (module docstring): P_xb ← Φ P_xb, P_bb += diag(q²)Δt on the active states."""
        c = self.cols()
        if not len(c) or dt <= 0.0:
            return
        self.P_xb[:, c] = phi @ self.P_xb[:, c]
        self.P_bb[c, c] += self.q[c] ** 2 * dt

    def joint(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The joint covariance [[P, P_xb], [P_bxᵀ, P_bb]] over the INS and the active states, and
        those states' indices."""
        c = self.cols()
        Pj = np.empty((self.n + len(c), self.n + len(c)))
        Pj[: self.n, : self.n] = P
        Pj[: self.n, self.n :] = self.P_xb[:, c]
        Pj[self.n :, : self.n] = self.P_xb[:, c].T
        Pj[self.n :, self.n :] = self.P_bb[np.ix_(c, c)]
        return Pj, c

    def store(self, Pj: np.ndarray, c: np.ndarray, P: np.ndarray) -> None:
        """Write an updated joint covariance (of :meth:`joint`'s states ``c``) back: P in place."""
        P[:, :] = Pj[: self.n, : self.n]
        self.P_xb[:, c] = Pj[: self.n, self.n :]
        self.P_bb[np.ix_(c, c)] = Pj[self.n :, self.n :]

    def feedback(self, dx_b: np.ndarray, c: np.ndarray) -> None:
        """Closed loop: b̂ ← b̂ − δb (the error state is then zero)."""
        self.x[c] -= dx_b
