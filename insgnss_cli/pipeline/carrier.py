"""Stage 2c — carrier-phase updates inside the filter (``gnss.carrier``, tight coupling only): the RTK
updates against the trial's base (``estimation.measurements.rtk``) or the rover's time-differenced
phase (``estimation.measurements.tdcp``), their loop epochs at the TC epochs' true reception times,
and the states they append to the filter.

Takes: the trial, the config, the layout, the TC stage's observations, clock and windows. Returns: the
carrier (its epochs, appended states and log) or None for ``gnss.carrier: none``.
"""

from __future__ import annotations

import numpy as np

from insgnss_cli.config import Config
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.ephemeris import C_LIGHT
from insgnss_cli.store import Trial


def check_carrier(cfg: Config) -> None:
    """gnss.carrier needs tight coupling (the phase is a raw observation, like the pseudorange)."""
    if cfg.gnss.carrier != "none" and cfg.filter.coupling != "tc":
        raise InputError(f"{cfg.gnss.carrier} needs filter.coupling: tc (carrier phase is a raw observation; with "
                         "lc use gnss.source: rtk)", "gnss.carrier")


def carrier_setup(trial: Trial, cfg: Config, layout, lever: np.ndarray, obs, signals: dict[int, bytes],
                  epoch_t: np.ndarray, clock_at_tag_m: np.ndarray, t_start: float, windows: list[tuple[float, float]],
                  imu_dt_s: float):
    """The carrier updates of ``gnss.carrier`` rtk or tdcp (module docstring; :func:`check_carrier` first):
    ``obs`` the carrier observations (``observations.carrier_observations``), ``signals`` the TC signal of
    each system, ``clock_at_tag_m`` the SPP receiver clock at each trial epoch ``epoch_t``, ``imu_dt_s`` the
    IMU interval."""
    g = cfg.gnss
    t_true = np.asarray(epoch_t, dtype=float) - np.asarray(clock_at_tag_m, dtype=float) / C_LIGHT
    if g.carrier == "rtk":
        from insgnss_cli.estimation.measurements.rtk import RtkCarrier
        from insgnss_cli.gnss.rtk.arcs import prepare
        from insgnss_cli.gnss.rtk.engine import check_base_position
        from insgnss_cli.pipeline.rtk import pair_arguments

        base_obs, base_epochs, r_base, eph, glo, alpha, beta = pair_arguments(trial, "gnss.carrier: rtk")
        settings = cfg.rtk.settings()
        check_base_position(base_obs, base_epochs, eph, glo, r_base, settings.base_check_m, alpha, beta)
        inp = prepare(obs, trial["gnss/epochs"].columns, base_obs, base_epochs, r_base, eph, glo, settings)
        carrier = RtkCarrier(inp, settings, layout, lever, g.carrier_slip_sigma, g.carrier_fix_max_sigma_m)
    else:
        from insgnss_cli.estimation.measurements.tdcp import TdcpCarrier, TdcpSettings

        eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
        glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
        settings = cfg.rtk.settings()
        carrier = TdcpCarrier(obs, trial["gnss/epochs"].columns, eph, glo, layout, lever,
                              TdcpSettings(g.elevation_mask_deg * np.pi / 180.0, g.tdcp_sigma_m, g.carrier_slip_sigma,
                                           settings), signals)
    carrier.loop_epochs = carrier.epochs(t_true, t_start, windows, imu_dt_s)
    return carrier


def carrier_rows(t_rows: np.ndarray, log) -> np.ndarray:
    """carrier_status per output row: that of the carrier epoch at or before the row, 0 when none lies
    within one epoch interval before it (outages), as ``loop.satellites_per_row`` holds satellites."""
    from insgnss_cli.estimation.loop import satellites_per_row

    return satellites_per_row(t_rows, np.asarray(log.t, dtype=float), np.asarray(log.status, dtype=int))
