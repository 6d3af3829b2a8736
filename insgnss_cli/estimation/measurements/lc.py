"""Loosely coupled measurement model: GNSS antenna position and velocity (thesis eq. 4.18, 4.1–4.4).

Predicted antenna position and velocity from the INS (eqs 4.1, 4.2):

    r̂_a = r̂ + Ĉ_b^e l,      v̂_a = v̂ + Ĉ_b^e (ω̂_ib × l) − Ω_ie Ĉ_b^e l

Innovation z = ŷ − y (prediction minus GNSS), ≈ H δx with δx = estimate − truth. With
Ĉ = (I + [ψ×])C the attitude columns are −[(Ĉl)×] for position and −[a×] + Ω_ie[(Ĉl)×] for
velocity, a = Ĉ(ω̂×l); the gyro-error columns of velocity are −Ĉ[l×] (eq. 4.4 with the lever
arm known). R is the GNSS solution's ENU covariance rotated into ECEF, with σ floors.

The antenna prediction and its Jacobians, with the estimated lever arm and IMU time offset, are
in :mod:`antenna` (shared with tight coupling).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from insgnss_cli.estimation.measurements.antenna import antenna_jacobian, antenna_states
from insgnss_cli.estimation.measurements.epoch import Epoch
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.nav.earth import C_e_l


@dataclass(frozen=True)
class LcMeasurement:
    """One GNSS solution epoch (ECEF), with its ENU σ's."""

    t: float
    r_e: np.ndarray | None  # None: a velocity-only epoch (velocity reported with a latency)
    v_e: np.ndarray | None  # None when the epoch has no velocity
    R_pos: np.ndarray | None  # 3×3 ECEF
    R_vel: np.ndarray | None
    n_sats: int = 0  # satellites in the GNSS solution (for the report)


def enu_cov_to_ecef(lat: np.ndarray | float, lon: np.ndarray | float, sigma_enu: np.ndarray,
                    C: np.ndarray | None = None) -> np.ndarray:
    """diag(σ_E², σ_N², σ_U²) in ENU → ECEF covariance Cᵀ D C with C = C_e_l (given, or computed),
    of one position or of many at once (lat, lon (N,), sigma_enu (N, 3) → (N, 3, 3))."""
    C = C_e_l(lat, lon) if C is None else C
    C_T = np.swapaxes(C, -1, -2)
    return (C_T * np.asarray(sigma_enu, float)[..., None, :] ** 2) @ C  # Cᵀ D: column k of Cᵀ scaled by σ_k²


def lc_model(nav: np.ndarray, omega_ib_b: np.ndarray, layout: StateLayout, lever_b: np.ndarray,
             meas: LcMeasurement, sens: np.ndarray | None = None,
             f_ib_b: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """(z, H, R, kinds) for the position and/or velocity of one GNSS epoch (whichever it holds):
    z = ŷ − y (eq. 4.18), H the antenna Jacobian's rows, R the measurement's blocks.
    ``sens``: the state's sensor/parameter vector (estimated lever arm and time offset, states.py);
    ``f_ib_b``: compensated specific force (needed with a time offset)."""
    z, H = antenna_jacobian(nav, omega_ib_b, lever_b, sens, f_ib_b, layout)
    if meas.v_e is None:
        return z[0:3] - meas.r_e, H[0:3], meas.R_pos, ["pos"] * 3
    if meas.r_e is None:
        return z[3:6] - meas.v_e, H[3:6], meas.R_vel, ["vel"] * 3
    z[0:3] -= meas.r_e
    z[3:6] -= meas.v_e
    R = np.zeros((6, 6))
    R[0:3, 0:3], R[3:6, 3:6] = meas.R_pos, meas.R_vel
    return z, H, R, ["pos", "pos", "pos", "vel", "vel", "vel"]


def lc_residuals_batch(navs: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray,
                       meas: LcMeasurement, senss: np.ndarray | None = None,
                       f_ib_b: np.ndarray | None = None) -> np.ndarray:
    """z = h(x_i) − y (M, 3 or 6) of many candidate states at once (the UKF's sigma points), in
    the row order of :func:`lc_model`; ``senss`` (M, ·): each candidate's parameters."""
    x_a = antenna_states(navs, omega_ib_b, lever_b, senss, f_ib_b)
    if meas.v_e is None:
        return x_a[:, 0:3] - meas.r_e
    if meas.r_e is None:
        return x_a[:, 3:6] - meas.v_e
    x_a[:, 0:3] -= meas.r_e
    x_a[:, 3:6] -= meas.v_e
    return x_a


def lc_prediction(nav: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray, sens: np.ndarray | None = None,
                  f_ib_b: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """h(x̂): predicted antenna position and velocity (eqs 4.1, 4.2; parameters as :func:`lc_model`)."""
    x_a = antenna_states(nav.reshape(1, 10), omega_ib_b, lever_b, None if sens is None else sens.reshape(1, -1),
                         f_ib_b)[0]
    return x_a[0:3], x_a[3:6]


# ------------------------------------------------------------------ epochs
def _lc_closure(layout, lever, m: LcMeasurement):
    def model(nav, omega_b, clock, sens=None, f_b=None):
        return lc_model(nav, omega_b, layout, lever, m, sens, f_b)

    def batch(navs, omega_b, clocks, senss=None, f_b=None):  # UKF sigma points
        return lc_residuals_batch(navs, omega_b, lever, m, senss, f_b)

    model.batch = batch
    return model


def lc_epochs(meas: list[LcMeasurement], layout, lever: np.ndarray, velocity_latency_s: float) -> list[Epoch]:
    """One LC epoch per GNSS solution; with a velocity latency (``gnss.velocity_latency_s``) the
    velocity becomes its own epoch at t − latency, its validity time, and the position stays at t."""
    if velocity_latency_s <= 0.0:
        return [Epoch(m.t, _lc_closure(layout, lever, m), m.n_sats) for m in meas]
    epochs = []
    for m in meas:
        epochs.append(Epoch(m.t, _lc_closure(layout, lever, replace(m, v_e=None, R_vel=None)), m.n_sats))
        if m.v_e is not None:
            velocity = replace(m, t=m.t - velocity_latency_s, r_e=None, R_pos=None)
            epochs.append(Epoch(velocity.t, _lc_closure(layout, lever, velocity), m.n_sats))
    return sorted(epochs, key=lambda e: e.t)
