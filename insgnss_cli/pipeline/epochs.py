"""Stage 4 — the epochs of the filter loop: the GNSS epochs (loose or tight coupling), the constraint
epochs (NHC, ZUPT/ZARU) and, when smoothing, the smoother's nodes inside long gaps, in time order.

Takes: the trial, the config, the state layout, the LC measurements and the body-frame IMU samples.
Returns: the epochs, the initial receiver clock vector (TC, else None) and the TC model (which counts
the clock steps it absorbed; None for LC).
"""

from __future__ import annotations

import math

import numpy as np

from insgnss_cli.config import Config
from insgnss_cli.estimation.measurements.epoch import merge
from insgnss_cli.estimation.measurements.lc import LcMeasurement, lc_epochs
from insgnss_cli.estimation.measurements.nhc import nhc_epochs
from insgnss_cli.estimation.measurements.nodes import grid_nodes
from insgnss_cli.estimation.measurements.zupt import ZuptSettings, zupt_epochs
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.pipeline.carrier import check_carrier
from insgnss_cli.pipeline.gnss import tc_setup
from insgnss_cli.store import Trial

DEG = math.pi / 180.0


def run_epochs(trial: Trial, cfg: Config, layout: StateLayout, lever: np.ndarray, meas: list[LcMeasurement],
               imu: tuple[np.ndarray, np.ndarray, np.ndarray], t0: float, span: float, t_start: float,
               imu_info: dict, gnss_info: dict):
    """Every epoch of the run after ``t_start`` (the alignment's end): (epochs, the initial receiver
    clock vector (TC, else None), the TC model (None for LC), the carrier updates (pipeline.carrier;
    None without)); adds the TC setup to ``gnss_info`` and the standstill time to ``imu_info``."""
    t, dth, dv = imu
    clock0, tc_model, carrier = None, None, None
    check_carrier(cfg)
    if cfg.filter.coupling == "tc":
        gnss, clock0, tc_model, carrier, tc_info = tc_setup(trial, cfg, layout, lever, t0, span, t_start)
        gnss_info.update(tc_info)
    else:
        gnss = lc_epochs(meas, layout, lever, cfg.gnss.velocity_latency_s)
    groups = [gnss]
    if carrier is not None:  # after the TC epochs of the same time: code and Doppler first, then the phase
        groups.append(carrier.loop_epochs)
    nhc = cfg.constraints.nhc
    if nhc.enabled:  # lateral and vertical row σ
        groups.append(nhc_epochs(t_start, t[-1], nhc.rate_hz, layout,
                                 (nhc.sigma_m_s, nhc.sigma_vertical_m_s or nhc.sigma_m_s), nhc.min_speed_m_s))
    z = cfg.constraints.zupt
    if z.enabled:
        settings = ZuptSettings(z.window_s, z.accel_std_m_s2, z.gyro_std_deg_s * DEG, z.rate_hz, z.sigma_m_s,
                                z.zaru_sigma_floor_deg_s * DEG if z.zaru else None)
        zupt, n_still = zupt_epochs(t, dth, dv, settings, layout, t_start)
        groups.append(zupt)
        imu_info["standstill_s"] = n_still / imu_info["rate_hz"]
    epochs = merge(*groups)
    if cfg.smoother.enabled:
        epochs = grid_nodes(epochs, t_start, cfg.smoother.node_interval_s)
    return epochs, clock0, tc_model if gnss else None, carrier
