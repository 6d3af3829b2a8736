"""Non-holonomic constraint (NHC) as a measurement (beyond the thesis).

NHC. A land vehicle does not slide sideways nor jump: in the body frame (x right, y forward,
z up) the velocity is v_b = (0, v, 0). With Ĉ_b^e = (I + [ψ×]) C_b^e, v̂_b = Ĉ_e^b v̂_e gives

    v̂_b ≈ v_b + C_e^b δv + C_e^b [v̂_e×] ψ,

so the x and z rows of (C_e^b, C_e^b[v̂_e×]) are H for z = v̂_b,{x,z} − 0. Applied only above a
minimum speed. It assumes the body frame is the vehicle frame (mounting configured), unless the
mounting is estimated (``filter.estimate: [mounting]``, states.py): then the constraint holds in
the vehicle frame, v̂_v = (I − [μ̂×]) v̂_b, and the rows gain the columns ∂z/∂μ̂ = [v̂_b×] (μ̂ from
the state's parameter slots PAR_MOUNT; the lateral row sees μ_z, the vertical row μ_x). The two
rows get their own σ: suspension pitch (braking, bumps) breaks the vertical row far more than
side slip breaks the lateral one.
"""

from __future__ import annotations

import numpy as np

from insgnss_cli.estimation.measurements.epoch import Epoch
from insgnss_cli.estimation.states import PAR_MOUNT, StateLayout
from insgnss_cli.nav.frames import quat_to_dcm, skew


def nhc_model(nav: np.ndarray, layout: StateLayout, sigma_m_s: float | tuple[float, float], min_speed_m_s: float,
              sens: np.ndarray | None = None):
    """(z, H, R, kinds) of the non-holonomic constraint, or None below the minimum speed.

    ``sigma_m_s``: one σ for both rows, or (lateral, vertical); ``sens``: the state's
    sensor/parameter vector (the estimated mounting, when the layout has the ``mount`` block)."""
    C_e_b = quat_to_dcm(nav[6:10]).T
    v_e = nav[3:6]
    v_b = C_e_b @ v_e
    C_v_b = np.eye(3)
    if "mount" in layout and sens is not None:
        C_v_b = C_v_b - skew(np.asarray(sens)[PAR_MOUNT : PAR_MOUNT + 3])  # v_v = (I − [μ×]) v_b
    v_v = C_v_b @ v_b
    if abs(v_v[1]) < min_speed_m_s:
        return None
    rows = [0, 2]
    H = np.zeros((2, layout.n))
    C_e_v = C_v_b @ C_e_b
    H[:, layout["vel"]] = C_e_v[rows]
    H[:, layout["att"]] = (C_e_v @ skew(v_e))[rows]
    if "mount" in layout:
        H[:, layout["mount"]] = skew(v_b)[rows]  # ∂(−μ×v_b)/∂μ = [v_b×]
    R = np.diag(np.broadcast_to(np.asarray(sigma_m_s, dtype=float) ** 2, (2,)))
    return v_v[rows], H, R, ["nhc_x", "nhc_z"]


# ------------------------------------------------------------------ epochs
def nhc_epochs(t_start: float, t_end: float, rate_hz: float, layout: StateLayout, sigma_m_s: tuple[float, float],
               min_speed_m_s: float) -> list[Epoch]:
    """NHC epochs at ``rate_hz`` from ``t_start`` (exclusive) to ``t_end``; ``sigma_m_s`` (lateral, vertical)."""
    model = _nhc_closure(layout, sigma_m_s, min_speed_m_s)
    return [Epoch(float(tc), model, -1) for tc in np.arange(t_start, t_end, 1.0 / rate_hz)[1:]]


def _nhc_closure(layout, sigma: tuple[float, float], min_speed: float):
    return lambda nav, omega_b, clock, sens=None, f_b=None: nhc_model(nav, layout, sigma, min_speed, sens)
