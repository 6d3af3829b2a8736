"""The GNSS antenna predicted from the INS state (thesis eqs 4.1, 4.2) and its Jacobians: the part of
every GNSS measurement model (loose and tight coupling, and carrier phase) that moves the IMU's
navigation state to the antenna.

    r̂_a = r̂ + Ĉ_b^e l,      v̂_a = v̂ + Ĉ_b^e (ω̂_ib × l) − Ω_ie Ĉ_b^e l

With Ĉ = (I + [ψ×])C the attitude columns are −[(Ĉl)×] for position and −[a×] + Ω_ie[(Ĉl)×] for
velocity, a = Ĉ(ω̂×l); the gyro-error columns of velocity are −Ĉ[l×] (eq. 4.4 with the lever arm known).

Estimated parameters (``filter.estimate``, states.py; their values in the ``sens`` slots
PAR_LEVER, PAR_DT of each candidate state):

* lever arm: l = ``gnss.lever_arm_m`` + l̂; columns ∂r̂_a/∂l̂ = Ĉ, ∂v̂_a/∂l̂ = Ĉ[ω̂×] − Ω_ie Ĉ;
* IMU time offset τ (sign of ``imu.time_offset_s``): the measurement at t sees the INS at t − τ,
  r̂_a ← r̂_a − v̂_a τ̂ and v̂_a ← v̂_a − â_a τ̂ (first order), with the antenna acceleration
  â_a = Ĉ f̂ + g − 2Ω_ie v̂ + Ĉ(ω̂×(ω̂×l)) − 2Ω_ie Ĉ(ω̂×l) + Ω_ieΩ_ie Ĉl (the derivative of eq. 4.2
  without the angular-acceleration term); columns −v̂_a (position) and −â_a (velocity).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from insgnss_cli.estimation.states import PAR_DT, PAR_LEVER, SENS_PARAMS, StateLayout
from insgnss_cli.nav.earth import OMEGA_IE_E, gravity_ecef
from insgnss_cli.nav.frames import cross, quat_to_dcm, skew

I3 = np.eye(3)
OMEGA_IE_SKEW = skew(OMEGA_IE_E)  # [Ω_ie×]: Ω_ie x = ω_ie × x


@dataclass(frozen=True)
class Antenna:
    """Antenna position/velocity predicted from INS state(s) (eqs 4.1, 4.2), with the terms the
    Jacobians need; arrays carry the candidates' leading axis when several states are given."""

    r_e: np.ndarray
    v_e: np.ndarray
    C: np.ndarray  # Ĉ_b^e
    Cl: np.ndarray  # Ĉ l
    a: np.ndarray  # Ĉ (ω̂ × l)
    lever: np.ndarray | None = None  # the lever arm used (configured + estimated), body
    v_a: np.ndarray | None = None  # antenna velocity before the time-offset shift
    acc: np.ndarray | None = None  # antenna acceleration (with a time offset only)
    tau: np.ndarray | None = None  # the time offset applied (with a time offset only)
    f_acc: np.ndarray | None = None  # f̂ + ω̂×(ω̂×l), body (with a time offset only)


def _rotate(C: np.ndarray, x: np.ndarray) -> np.ndarray:
    """C x over the last axes: one DCM (3, 3) or one per state (M, 3, 3), one vector (3,) or one per state."""
    return (C @ x[..., None])[..., 0]


def antenna_parameters(sens: np.ndarray | None, lever_b: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """(lever arm, time offset τ̂ or None) of one state's or many states' parameter vector: the
    configured lever arm plus the estimated correction (states.PAR_LEVER, PAR_DT; zeros when a
    parameter is not estimated). A short vector (no estimated parameters) gives (lever_b, None)."""
    if sens is None or np.shape(sens)[-1] < SENS_PARAMS:
        return np.asarray(lever_b, dtype=float), None
    sens = np.asarray(sens, dtype=float)
    return np.asarray(lever_b, dtype=float) + sens[..., PAR_LEVER : PAR_LEVER + 3], sens[..., PAR_DT]


def antenna(navs: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray, tau: np.ndarray | float | None = None,
            f_ib_b: np.ndarray | None = None) -> Antenna:
    """r̂_a = r̂ + Ĉl, v̂_a = v̂ + Ĉ(ω̂×l) − Ω_ie Ĉl for one state (10,) or many (M, 10); ``lever_b``
    (3,) or one per state (M, 3). With a time offset ``tau`` (scalar or (M,)) and the compensated
    specific force ``f_ib_b`` both are moved back by τ (module docstring)."""
    C = quat_to_dcm(navs[..., 6:10])
    lever_b = np.asarray(lever_b, dtype=float)
    Cl = _rotate(C, lever_b)
    wl = cross(omega_ib_b, lever_b)
    a = _rotate(C, wl)
    om = OMEGA_IE_E
    v = navs[..., 3:6] + a - cross(om, Cl)
    r = navs[..., 0:3] + Cl
    if tau is None:
        return Antenna(r, v, C, Cl, a, lever_b, v)
    if f_ib_b is None:
        raise ValueError("a time offset needs the specific force")
    v_ins = navs[..., 3:6]
    f_acc = f_ib_b + cross(omega_ib_b, wl)
    acc = (_rotate(C, f_acc) + gravity_ecef(navs[..., 0:3]) - 2.0 * cross(om, v_ins)
           - 2.0 * cross(om, a) + cross(om, cross(om, Cl)))
    tau = np.asarray(tau, dtype=float)
    return Antenna(r - v * tau[..., None], v - acc * tau[..., None], C, Cl, a, lever_b, v, acc, tau, f_acc)


def antenna_jacobians(ant: Antenna, omega_ib_b: np.ndarray, lever_b: np.ndarray,
                      layout: StateLayout) -> tuple[np.ndarray, np.ndarray]:
    """∂r̂_a/∂δx and ∂v̂_a/∂δx (3 × n) of one state (see the module docstring). ``lever_b``: the
    lever arm used (configured + estimated)."""
    Om, Cl_x, l_x = OMEGA_IE_SKEW, skew(ant.Cl), skew(lever_b)
    H_pos = np.zeros((3, layout.n))
    H_pos[:, layout["pos"]] = I3
    H_pos[:, layout["att"]] = -Cl_x
    H_vel = np.zeros((3, layout.n))
    H_vel[:, layout["vel"]] = I3
    H_vel[:, layout["att"]] = -skew(ant.a) + Om @ Cl_x
    gyro = -ant.C @ l_x
    H_vel[:, layout["bg"]] = gyro
    if "bg_ton" in layout:
        H_vel[:, layout["bg_ton"]] = gyro
    if "sg" in layout:
        H_vel[:, layout["sg"]] = gyro * omega_ib_b  # gyro @ diag(ω̂)
    if "lever" in layout:  # l = configured + l̂: ∂r_a/∂l̂ = Ĉ, ∂v_a/∂l̂ = Ĉ[ω×] − Ω_ie Ĉ
        H_pos[:, layout["lever"]] = ant.C
        H_vel[:, layout["lever"]] = ant.C @ skew(omega_ib_b) - Om @ ant.C
    if ant.acc is not None:  # the time-offset shift r_a − v_a τ̂, v_a − a_a τ̂ (module docstring)
        tau = float(ant.tau)
        if tau != 0.0:  # its dependence on the other states, scaled by τ̂ (attitude: τ̂[(Ĉ f_acc)×])
            W = skew(omega_ib_b)
            J_acc = np.zeros((3, layout.n))
            J_acc[:, layout["vel"]] = -2.0 * Om
            J_acc[:, layout["att"]] = -skew(ant.C @ ant.f_acc)
            lev = np.asarray(lever_b, dtype=float)
            # ∂/∂ω of Ĉ(ω×(ω×l)) − 2Ω_ie Ĉ(ω×l): Ĉ(−[(ω×l)×] − [ω×][l×]) + 2Ω_ie Ĉ[l×]
            J_w = ant.C @ (-skew(cross(omega_ib_b, lev)) - W @ l_x) + 2.0 * Om @ ant.C @ l_x
            for block, J in (("ba", ant.C), ("ba_ton", ant.C), ("bg", J_w), ("bg_ton", J_w)):
                if block in layout:
                    J_acc[:, layout[block]] = J
            if "lever" in layout:
                J_acc[:, layout["lever"]] = ant.C @ W @ W - 2.0 * Om @ ant.C @ W + Om @ Om @ ant.C
            H_pos = H_pos - tau * H_vel
            H_vel = H_vel - tau * J_acc
        if "dt_imu" in layout:
            H_pos[:, layout["dt_imu"].start] = -ant.v_a
            H_vel[:, layout["dt_imu"].start] = -ant.acc
    return H_pos, H_vel


def antenna_position(nav: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray, sens: np.ndarray | None,
                     f_ib_b: np.ndarray | None, layout: StateLayout) -> tuple[np.ndarray, np.ndarray]:
    """(r̂_a, ∂r̂_a/∂δx (3, n)) of one INS state with its estimated lever arm and time offset."""
    lever, tau = antenna_parameters(sens, lever_b)
    ant = antenna(nav, omega_ib_b, lever, tau, f_ib_b)
    return ant.r_e, antenna_jacobians(ant, omega_ib_b, lever, layout)[0]
