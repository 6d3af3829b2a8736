"""Stage 5 — the filter's output rows as a solution: the /solution columns (geodetic position, ENU
velocity, Euler angles, σ's, sensor errors, estimated parameters), the smoothed solution from the
backward pass, and report.json ``estimated``.

Takes: the loop's output and the state layout. Returns: solution columns, the estimated-parameter report.
"""

from __future__ import annotations

import math

import numpy as np

from insgnss_cli.config import Config
from insgnss_cli.estimation.loop import LoopOutput
from insgnss_cli.estimation.smoother import smooth, smooth_rows
from insgnss_cli.estimation.states import PAR_SLICE
from insgnss_cli.nav.rows import report_rows

DEG = math.pi / 180.0


def smoothed_solution(loop: LoopOutput, layout, windows: list, t0: float,
                      configured: dict | None = None) -> dict[str, np.ndarray]:
    """Backward pass over the loop's nodes, applied to its output rows in place (the forward
    solution has been taken from them already) → the smoothed /solution columns."""
    estimated = np.ones(layout.n, dtype=bool)
    mask = layout.consider_mask()
    if mask is not None:
        estimated[mask] = False
    clk = (layout.offset("clk"), layout.offset("clk_drift")) if "clk" in layout else None
    sm = smooth(loop.nodes, estimated, clk)
    smooth_rows(loop.t, loop.nav, loop.sens, loop.pdiag, loop.pblk, loop.nodes, sm, layout.offsets())
    loop.clock = sm.clock
    return solution_columns(loop, layout, windows=windows, t0=t0, configured=configured)


def solution_columns(loop: LoopOutput, layout, windows: list, t0: float,
                     configured: dict | None = None) -> dict[str, np.ndarray]:
    """Filter output rows → the /solution columns (geodetic, ENU, Euler, σ's, sensor errors, and
    the estimated parameters with their σ's: ``configured`` holds the configured lever arm and
    time offset the estimated corrections add to)."""
    return {**row_columns(loop.t, loop.nav, loop.pdiag, loop.pblk, loop.sens, layout, configured),
            **run_columns(loop, layout, windows, t0)}


def row_columns(t: np.ndarray, nav: np.ndarray, pdiag: np.ndarray, pblk: np.ndarray, sens: np.ndarray, layout,
                configured: dict | None = None) -> dict[str, np.ndarray]:
    """The /solution columns each output row makes on its own (all but :func:`run_columns`): of all
    the rows, or of a block of them as the filter hands them on (estimation/loop.py ``rows``)."""
    m = len(t)
    sig, corr = np.empty((3, m, 3), np.float32), np.empty((3, m, 3), np.float32)  # position, velocity, attitude
    cols = {"t": t, **report_rows(nav, pblk, sig, corr)}
    for b, block in enumerate(("pos_enu", "v_enu", "rph")):
        cols[f"sigma_{block}"], cols[f"corr_{block}"] = sig[b], corr[b]
    cols["gyro_bias"], cols["accel_bias"] = sens[:, 3:6] + sens[:, 9:12], sens[:, 0:3] + sens[:, 6:9]
    if layout.estimated("sa"):
        cols["accel_scale"], cols["gyro_scale"] = sens[:, 12:15], sens[:, 15:18]
    configured = configured or {}
    for block, name, base in (("lever", "lever_arm", configured.get("lever", 0.0)),
                              ("dt_imu", "imu_time_offset", configured.get("dt_imu", 0.0)), ("mount", "mounting", 0.0)):
        if block in layout:  # estimated parameters (filter.estimate): configured + estimated correction
            value = np.asarray(base, dtype=float) + sens[:, PAR_SLICE[block]]
            sigma = np.sqrt(np.maximum(pdiag[:, layout[block]].astype(float), 0.0))
            cols[name], cols[f"sigma_{name}"] = (value[:, 0], sigma[:, 0]) if block == "dt_imu" else (value, sigma)
    return cols


def run_columns(loop: LoopOutput, layout, windows: list, t0: float) -> dict[str, np.ndarray]:
    """The /solution columns that take the whole run: satellites used, GNSS availability (outage
    windows) and the receiver clock (held between updates)."""
    cols = {
        "n_sats": loop.n_sats.astype(np.int16),
        "gnss_available": ~np.any([(loop.t >= t0 + a) & (loop.t < t0 + b) for a, b in windows], axis=0)
        if windows else np.ones(len(loop.t), dtype=bool),
    }  # fmt: skip
    if loop.carrier_status is not None:  # gnss.carrier: 1 fixed, 2 float, 0 no carrier update
        cols["carrier_status"] = loop.carrier_status.astype(np.uint8)
    if "clk" in layout and len(loop.clock):  # clock after each update, held in between
        k = np.clip(np.searchsorted(loop.clock[:, 0], loop.t, side="right") - 1, 0, len(loop.clock) - 1)
        cols["clock_bias"], cols["clock_drift"] = loop.clock[k, 1], loop.clock[k, 2]
    return cols


def estimated_report(solution: dict[str, np.ndarray], layout, cfg: Config) -> dict | None:
    """report.json ``estimated``: the final value ± σ of each estimated parameter (filter.estimate)
    in report units (m, s, deg) — from the smoothed solution when there is one (its last row is the
    forward filter's: the estimate of a constant there uses every measurement) — and what is not
    observable (σ above half the prior)."""
    if not layout.estimates() or not len(solution["t"]):
        return None
    es = cfg.filter.estimate_sigma
    out: dict = {"source": "smoothed" if cfg.smoother.enabled else "forward"}
    for name, unit, scale, prior in (("lever_arm", "m", 1.0, es.lever_arm_m),
                                     ("imu_time_offset", "s", 1.0, es.time_offset_s),
                                     ("mounting", "deg", 1.0 / DEG, es.mounting_deg)):
        if name not in solution:
            continue
        v = np.asarray(solution[name], dtype=float)[-1] * scale
        s = np.asarray(solution[f"sigma_{name}"], dtype=float)[-1] * scale
        vector = np.ndim(v) > 0
        out[name] = {"value": v.tolist() if vector else float(v), "sigma": s.tolist() if vector else float(s),
                     "unit": unit, "prior_sigma": prior,
                     "observable": (s < 0.5 * prior).tolist() if vector else bool(s < 0.5 * prior)}
    notes = []
    if "lever_arm" in out:
        out["lever_arm"]["frame"] = "body (x right, y forward, z up); gnss.lever_arm_m + estimated correction"
    if "imu_time_offset" in out:
        out["imu_time_offset"]["convention"] = "imu.time_offset_s + estimated correction (IMU time = tag + offset)"
    if "mounting" in out:
        out["mounting"]["convention"] = "rotation vector μ in body axes, v_vehicle = (I − [μ×]) v_body"
        notes.append("mounting about the forward (y) axis is not observable from the NHC" if cfg.constraints.nhc.enabled
                     else "mounting is not observable without constraints.nhc (its σ stays at the prior)")
    if notes:
        out["notes"] = notes
    return out
