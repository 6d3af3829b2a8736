"""The RTK extended Kalman filter: rover ECEF position (3) + single-differenced ambiguities
(+ single-differenced slant ionosphere per satellite on longer baselines).

State x = [r_e (m), N_(s,f) (cycles) for every satellite s and slot f of the run, I_s (m at the
satellite's slot-0 carrier)]; a state that is not *active* has no row in the update. Time update:
static — nothing; kinematic — the position moves by the velocity of the last two filter
positions times Δt (engine.py; when known) with a random walk of ``q_pos_m_rt_s`` (σ² += q²Δt per
axis); active ambiguities get a random walk of ``q_amb``, ionosphere states one of ``q_iono``.
Measurement update: iterated EKF (Bell & Cathey 1993) on the DD residuals, relinearised while the
step exceeds 1 m, Joseph form (docs/conventions.md).
"""

from __future__ import annotations

import numpy as np

POS = slice(0, 3)
# A position step below this leaves the DD model linear to < 1e-7 m (second-order term |δr|²/ρ with
# ρ ≈ 2·10⁷ m), so the design is rebuilt only after larger steps (the first epochs).
RELINEARIZE_M = 1.0


class RtkFilter:
    def __init__(self, n_sats: int, n_slots: int):
        self.n_f = n_slots
        self.n_s = n_sats
        n = 3 + n_sats * n_slots + n_sats
        self.x = np.zeros(n)
        self.P = np.zeros((n, n))
        self.active = np.zeros(n, bool)
        self.pos_init = False

    def amb(self, s: np.ndarray | int, f: np.ndarray | int) -> np.ndarray | int:
        """State index of the ambiguity of satellite s, slot f."""
        return 3 + np.asarray(s) * self.n_f + np.asarray(f)

    def iono(self, s: np.ndarray | int) -> np.ndarray | int:
        """State index of the single-differenced slant ionosphere of satellite s (m, at its slot-0 carrier)."""
        return 3 + self.n_s * self.n_f + np.asarray(s)

    def init_position(self, r_e: np.ndarray, sigma_m: float) -> None:
        self.x[POS] = r_e
        self.P[POS, :] = 0.0
        self.P[:, POS] = 0.0
        self.P[POS, POS] = np.eye(3) * sigma_m**2
        self.active[POS] = True
        self.pos_init = True

    def reset_amb(self, idx: np.ndarray, value: np.ndarray | float, sigma: float) -> None:
        """(Re)start states idx (ambiguities or ionosphere) at value with σ, uncorrelated."""
        self.x[idx] = value
        self.P[idx, :] = 0.0
        self.P[:, idx] = 0.0
        self.P[idx, idx] = sigma**2
        self.active[idx] = True

    def drop(self, idx: np.ndarray) -> None:
        self.P[idx, :] = 0.0
        self.P[:, idx] = 0.0
        self.active[idx] = False

    def predict(self, dt: float, v_e: np.ndarray | None, q_pos: float, q_amb: float, q_iono: float = 0.0) -> None:
        if v_e is not None and np.all(np.isfinite(v_e)):
            self.x[POS] += v_e * dt
        self.P[POS, POS] += np.eye(3) * q_pos**2 * dt
        n_amb = self.n_s * self.n_f
        amb = np.flatnonzero(self.active[3:3 + n_amb]) + 3
        self.P[amb, amb] += q_amb**2 * dt
        ion = np.flatnonzero(self.active[3 + n_amb:]) + 3 + n_amb
        self.P[ion, ion] += q_iono**2 * dt

    def update(self, idx: np.ndarray, residual_fn, n_iter: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Iterated EKF on the states ``idx`` (position first). ``residual_fn(x_sub)`` returns
        (z − h(x_sub), H, R) at x_sub. Returns the prior innovations, their covariance and H."""
        x0 = self.x[idx].copy()
        P0 = self.P[np.ix_(idx, idx)]
        xi = x0.copy()
        v0 = S0 = H0 = None
        for it in range(n_iter):
            v, H, R = residual_fn(xi)
            if it == 0:
                v0, H0 = v, H
                S0 = H @ P0 @ H.T + R
            # IEKF: x_{i+1} = x0 + K (z − h(x_i) − H (x0 − x_i))
            S = H @ P0 @ H.T + R
            K = np.linalg.solve(S, H @ P0).T
            xn = x0 + K @ (v - H @ (x0 - xi))
            step = np.max(np.abs(xn[:3] - xi[:3]))
            xi = xn
            if step < RELINEARIZE_M:
                break
        ikh = np.eye(len(idx)) - K @ H
        Pn = ikh @ P0 @ ikh.T + K @ R @ K.T
        self.x[idx] = xi
        self.P[np.ix_(idx, idx)] = 0.5 * (Pn + Pn.T)
        return v0, S0, H0
