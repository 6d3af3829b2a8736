"""The sequence of one ``process`` run (docs/architecture.md): inputs → GNSS measurements →
alignment → epochs → filter loop → solution, evaluation and report."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from insgnss_cli.config import Config, ImuErrorsSI, imu_errors_si
from insgnss_cli.estimation.initialize import initialize, parameter_prior
from insgnss_cli.estimation.loop import LoopSettings, run_filter
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.estimation.states import layout as state_layout
from insgnss_cli.numba_cache import start_numba
from insgnss_cli.output import Results
from insgnss_cli.pipeline.carrier import carrier_rows
from insgnss_cli.pipeline.epochs import run_epochs
from insgnss_cli.pipeline.gnss import gnss_measurements, tc_isb_systems
from insgnss_cli.pipeline.inputs import imu_in_body, load_trial, source_warnings
from insgnss_cli.pipeline.reference import reference_for
from insgnss_cli.pipeline.results import RunContext, isb_report, publish, run_outputs
from insgnss_cli.pipeline.solution import row_columns
from insgnss_cli.rundir import no_leftovers
from insgnss_cli.store import Trial

DEG = math.pi / 180.0


def run(cfg: Config, config_text: str = "", progress: Callable[[float, float, int], None] | None = None,
        config_path: Path | None = None) -> Results:
    """Run one configuration end to end and write its outputs (a failed run leaves no folder it made);
    ``config_path``: the config file, named in the outputs."""
    with no_leftovers(cfg.output.dir):
        return _run(cfg, config_text, progress, config_path)


def _run(cfg: Config, config_text: str, progress: Callable[[float, float, int], None] | None,
         config_path: Path | None) -> Results:
    wall0 = time.perf_counter()
    start_numba()  # before the first compiled call (numba_cache.py)
    trial = load_trial(cfg)
    t, dth, dv, imu_info = imu_in_body(trial, cfg)
    decoded = source_warnings(cfg, trial)  # the inputs stage's warnings: decoding, then the IMU samples
    if decoded:
        imu_info["warnings"] = decoded + imu_info.get("warnings", [])
    t0 = imu_info.get("trial_t0", float(t[0]))  # the trial's first IMU sample, also with a processing window
    span = float(t[-1] - t0)
    errors = imu_errors_si(cfg.imu, cfg.gnss)
    layout = filter_layout(trial, cfg, errors)
    lever = np.asarray(cfg.gnss.lever_arm_m, dtype=float)
    # TC aligns on single-point fixes of the same observations; LC on its configured source
    meas, gnss_info = gnss_measurements(trial, cfg, t0, span, "spp" if cfg.filter.coupling == "tc" else None)
    rate = cfg.output.rate_hz or imu_info["rate_hz"]
    # the reference is read after the filter loop (memory: the IMU samples are gone by then),
    # before it only when the alignment takes the initial state from it
    reference, ref_warnings = (reference_for(cfg, trial, rate, t0) if cfg.alignment.mode == "reference"
                               else (None, []))
    trial.release("imu")  # the run keeps the body-frame copies
    init = initialize(t, dth, dv, meas, reference, cfg.alignment, errors, layout, lever,
                      np.asarray(cfg.output.reference_lever_arm_m, dtype=float), t0)
    es = cfg.filter.estimate_sigma  # estimated parameters (filter.estimate, estimation/states.py)
    parameter_prior(init, layout, es.lever_arm_m, es.time_offset_s, es.mounting_deg * DEG)
    epochs, clock0, tc_model, carrier = run_epochs(trial, cfg, layout, lever, meas, (t, dth, dv), t0, span,
                                                   t[init.k_start], imu_info, gnss_info)
    settings = LoopSettings(cfg.filter.covariance_dt_s, cfg.filter.gate_probability, cfg.filter.gate_max_rejections,
                            cfg.filter.max_position_sigma_m, max(1, round(imu_info["rate_hz"] / rate)))
    u = cfg.filter.ukf
    configured = {"lever": lever, "dt_imu": cfg.imu.time_offset_s}
    with run_outputs(cfg, config_text, t0, gnss_info["outage_windows_s"], layout, config_path) as out:
        # forward only: the rows go to solution.h5 as the filter makes them (memory); the smoother needs them all
        rows = None if cfg.smoother.enabled else (
            lambda *block: out.append_forward(row_columns(*block, layout, configured)))
        t_loop = time.perf_counter()
        loop = run_filter(t, dth, dv, init, epochs, layout, errors.noise.params(), settings, t0, clock0,
                          (u.alpha, u.beta, u.kappa) if cfg.filter.kind == "ukf" else None,
                          smooth=cfg.smoother.enabled, progress=progress, rows=rows,
                          appended=None if carrier is None else carrier.states)
        loop_s = time.perf_counter() - t_loop
        fixes = [m for m in meas if m.r_e is not None] if cfg.filter.coupling == "lc" else []
        fixes = (np.array([m.t for m in fixes]), np.array([m.r_e for m in fixes]).reshape(-1, 3))
        del t, dth, dv, epochs, meas  # the IMU samples and the measurement models are done with (memory)
        if tc_model is not None:
            gnss_info["clock_steps_absorbed"] = tc_model.steps
        carrier_report = None
        if carrier is not None:  # per output row: the status of the carrier epoch held until the next
            loop.carrier_status = carrier_rows(loop.t, carrier.log)
            carrier_report = carrier.summary([(t0 + a, t0 + b) for a, b in gnss_info["outage_windows_s"]], t0)
        if layout.isb_systems and len(loop.clock):
            gnss_info["isb_estimated_m"] = isb_report(layout, loop)
        context = RunContext(trial, layout, init, t0, rate, configured, gnss_info, imu_info, reference, ref_warnings,
                             fixes, carrier_report)
        return publish(cfg, out, context, loop, wall0, loop_s)


def filter_layout(trial: Trial, cfg: Config, errors: ImuErrorsSI) -> StateLayout:
    """The run's state layout (states.py): ``filter.states`` and coupling, the scale factors as consider
    states for 15/17 states, one ISB state per extra GNSS (TC), consider misalignment, estimated parameters."""
    consider = cfg.filter.consider_scale_factors and (errors.noise.sa_sigma > 0 or errors.noise.sg_sigma > 0)
    isb = tc_isb_systems(trial, cfg) if cfg.filter.coupling == "tc" else ()
    return state_layout(cfg.filter.states, cfg.filter.coupling, consider_scale_factors=consider, isb_systems=isb,
                        consider_misalignment=cfg.filter.consider_misalignment, estimate=tuple(cfg.filter.estimate))
