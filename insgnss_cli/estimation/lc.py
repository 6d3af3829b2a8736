"""Loosely coupled measurement model: GNSS antenna position and velocity (thesis eq. 4.18, 4.1–4.4).

Predicted antenna position and velocity from the INS (eqs 4.1, 4.2):

    r̂_a = r̂ + Ĉ_b^e l,      v̂_a = v̂ + Ĉ_b^e (ω̂_ib × l) − Ω_ie Ĉ_b^e l

Innovation z = ŷ − y (prediction minus GNSS), ≈ H δx with δx = estimate − truth. With
Ĉ = (I + [ψ×])C the attitude columns are −[(Ĉl)×] for position and −[a×] + Ω_ie[(Ĉl)×] for
velocity, a = Ĉ(ω̂×l); the gyro-error columns of velocity are −Ĉ[l×] (eq. 4.4 with the lever
arm known). R is the GNSS solution's ENU covariance rotated into ECEF, with σ floors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.nav.earth import OMEGA_IE_E, C_e_l
from insgnss_cli.nav.frames import cross, quat_to_dcm, skew


@dataclass(frozen=True)
class LcMeasurement:
    """One GNSS solution epoch (ECEF), with its ENU σ's."""

    t: float
    r_e: np.ndarray | None  # None: a velocity-only epoch (velocity reported with a latency)
    v_e: np.ndarray | None  # None when the epoch has no velocity
    R_pos: np.ndarray | None  # 3×3 ECEF
    R_vel: np.ndarray | None
    n_sats: int = 0  # satellites in the GNSS solution (for the report)


def enu_cov_to_ecef(lat: float, lon: float, sigma_enu: np.ndarray) -> np.ndarray:
    """diag(σ_E², σ_N², σ_U²) in ENU → ECEF covariance Cᵀ D C with C = C_e_l."""
    C = C_e_l(lat, lon)
    return C.T @ np.diag(np.asarray(sigma_enu, float) ** 2) @ C


@dataclass(frozen=True)
class Antenna:
    """Antenna position/velocity predicted from INS state(s) (eqs 4.1, 4.2), with the terms the
    Jacobians need; arrays carry the candidates' leading axis when several states are given."""

    r_e: np.ndarray
    v_e: np.ndarray
    C: np.ndarray  # Ĉ_b^e
    Cl: np.ndarray  # Ĉ l
    a: np.ndarray  # Ĉ (ω̂ × l)


def antenna(navs: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray) -> Antenna:
    """r̂_a = r̂ + Ĉl, v̂_a = v̂ + Ĉ(ω̂×l) − Ω_ie Ĉl for one state (10,) or many (M, 10)."""
    C = quat_to_dcm(navs[..., 6:10])
    Cl = C @ lever_b
    a = C @ cross(omega_ib_b, lever_b)
    v = navs[..., 3:6] + a - cross(np.broadcast_to(OMEGA_IE_E, Cl.shape), Cl)
    return Antenna(navs[..., 0:3] + Cl, v, C, Cl, a)


def antenna_jacobians(ant: Antenna, omega_ib_b: np.ndarray, lever_b: np.ndarray,
                      layout: StateLayout) -> tuple[np.ndarray, np.ndarray]:
    """∂r̂_a/∂δx and ∂v̂_a/∂δx (3 × n) of one state (see the module docstring)."""
    H_pos = np.zeros((3, layout.n))
    H_pos[:, layout["pos"]] = np.eye(3)
    H_pos[:, layout["att"]] = -skew(ant.Cl)
    H_vel = np.zeros((3, layout.n))
    H_vel[:, layout["vel"]] = np.eye(3)
    H_vel[:, layout["att"]] = -skew(ant.a) + skew(OMEGA_IE_E) @ skew(ant.Cl)
    gyro = -ant.C @ skew(lever_b)
    H_vel[:, layout["bg"]] = gyro
    if "bg_ton" in layout:
        H_vel[:, layout["bg_ton"]] = gyro
    if "sg" in layout:
        H_vel[:, layout["sg"]] = gyro @ np.diag(omega_ib_b)
    return H_pos, H_vel


def lc_model(nav: np.ndarray, omega_ib_b: np.ndarray, layout: StateLayout, lever_b: np.ndarray,
             meas: LcMeasurement) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """(z, H, R, kinds) for the position and/or velocity of one GNSS epoch (whichever it holds)."""
    ant = antenna(nav, omega_ib_b, lever_b)
    H_pos, H_vel = antenna_jacobians(ant, omega_ib_b, lever_b, layout)
    rows = [(H_pos, meas.R_pos, "pos", meas.r_e), (H_vel, meas.R_vel, "vel", meas.v_e)]
    rows = [(H, R_block, kind) for H, R_block, kind, measured in rows if measured is not None]
    R = np.zeros((3 * len(rows), 3 * len(rows)))
    for i, (_, R_block, _) in enumerate(rows):
        R[3 * i : 3 * i + 3, 3 * i : 3 * i + 3] = R_block
    kinds = [kind for _, _, kind in rows for _ in range(3)]
    return _residuals(ant, meas), np.vstack([H for H, _, _ in rows]), R, kinds


def lc_residuals_batch(navs: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray,
                       meas: LcMeasurement) -> np.ndarray:
    """z = h(x_i) − y (M, 3 or 6) of many candidate states at once (the UKF's sigma points), in
    the row order of :func:`lc_model`."""
    return _residuals(antenna(navs, omega_ib_b, lever_b), meas)


def _residuals(ant: Antenna, meas: LcMeasurement) -> np.ndarray:
    """Predicted minus measured antenna position and/or velocity (whichever was measured): eq. 4.18."""
    parts = [pred - y for pred, y in ((ant.r_e, meas.r_e), (ant.v_e, meas.v_e)) if y is not None]
    return np.concatenate(parts, axis=-1)


def lc_prediction(nav: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """h(x̂): predicted antenna position and velocity (eqs 4.1, 4.2)."""
    ant = antenna(nav, omega_ib_b, lever_b)
    return ant.r_e, ant.v_e
