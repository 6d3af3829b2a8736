"""Stage 6 — the run folder, open from before the filter loop: the forward solution written as soon
as it exists (forward only: block by block as the filter makes its rows), the smoothed one from the
backward pass, both evaluated against the reference once the filter rows are gone (memory), the
report, and the folder swapped into ``output.dir`` whole (rundir.py).

Takes: the config, the trial, the loop's output and what the earlier stages reported. Returns: the
run's :class:`Results`.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from insgnss_cli.config import Config
from insgnss_cli.estimation.initialize import Initial
from insgnss_cli.estimation.loop import LoopOutput
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.output import Results, RunOutputs
from insgnss_cli.pipeline.reference import reference_for, reference_is_input
from insgnss_cli.pipeline.solution import estimated_report, run_columns, smoothed_solution, solution_columns
from insgnss_cli.rundir import run_folder
from insgnss_cli.schema import SYSTEM_NAMES
from insgnss_cli.store import Trial


@dataclass
class RunContext:
    """What the stages before the loop hand to the outputs."""

    trial: Trial
    layout: StateLayout
    init: Initial
    t0: float  # the trial's first IMU sample (GPS s)
    rate_hz: float  # output rate
    configured: dict  # configured lever arm and IMU time offset (estimated corrections add to them)
    gnss_info: dict
    imu_info: dict
    reference: dict | None  # read before the loop only for a reference alignment
    ref_warnings: list[str]
    fixes: tuple[np.ndarray, np.ndarray]  # (t, r_e) of the GNSS positions the filter used (LC)
    carrier: dict | None = None  # report.json carrier (gnss.carrier)


@contextmanager
def run_outputs(cfg: Config, config_text: str, t0: float, windows_s: list, layout: StateLayout,
                config_path: Path | None = None) -> Iterator[RunOutputs]:
    """The run folder (rundir.run_folder: whole or absent) and its outputs, open from before the
    filter loop (a forward-only run writes its solution as the filter makes it) to the report."""
    with run_folder(cfg.output.dir) as folder:
        out = RunOutputs(cfg, config_text, folder, t0, windows_s, layout, cfg.smoother.enabled, config_path)
        try:
            yield out
        finally:
            out.file.close()


def publish(cfg: Config, out: RunOutputs, run: RunContext, loop: LoopOutput, wall0: float,
            loop_s: float) -> Results:
    """Write, evaluate and report the run into the run folder of ``out`` (:func:`run_outputs`; the
    returned Results name the files where they will be once it is in ``output.dir``)."""
    trial, layout, t0 = run.trial, run.layout, run.t0
    windows = run.gnss_info["outage_windows_s"]
    reference, ref_warnings = run.reference, run.ref_warnings
    smoother_s = 0.0
    # each solution written as soon as it exists, evaluated once the filter rows are gone (memory)
    if loop.nav is None:  # the rows went to the file as the filter made them
        out.end_forward(run_columns(loop, layout, windows, t0))
    else:
        out.write_forward(solution_columns(loop, layout, windows=windows, t0=t0, configured=run.configured))
    smoothed = None
    if loop.nodes is not None:
        t_smooth = time.perf_counter()
        smoothed = smoothed_solution(loop, layout, windows, t0, run.configured)
        smoother_s = time.perf_counter() - t_smooth
    data_s = float(loop.t[-1] - loop.t[0]) if len(loop.t) > 1 else 0.0
    loop.release_rows()
    if reference is None:
        reference, ref_warnings = reference_for(cfg, trial, run.rate_hz, t0)
    out.reference = reference
    out.warnings += run.imu_info.get("warnings", []) + run.init.info.pop("warnings", []) + ref_warnings
    same = reference_is_input(reference, *run.fixes)
    if same is not None:
        out.warnings.append(same)
    trial.release("reference")  # the run keeps the thinned copy
    if smoothed is not None:
        out.add_smoothed(smoothed)
        del smoothed
    out.add_forward(loop)
    # wall_s: this run (loading the trial to the solutions, evaluated and written); loop_s:
    # the filter loop alone; command_s (added with the report): the whole command since its
    # process started
    timing = {"data_s": data_s, "wall_s": time.perf_counter() - wall0, "loop_s": loop_s,
              "smoother_s": smoother_s}
    report, final, files = out.finish(trial, loop, run.init.info, run.gnss_info, run.imu_info, timing,
                                      lambda solution: estimated_report(solution, layout, cfg), run.carrier)
    return Results(report, cfg.output.dir, final, [cfg.output.dir / Path(f).relative_to(out.out) for f in files])


def isb_report(layout: StateLayout, loop: LoopOutput) -> dict:
    """report.gnss ``isb_estimated_m``: the forward run's last ISB estimate ± 1σ per system."""
    isb = layout["isb"]
    return {SYSTEM_NAMES[x]: {"value": float(loop.clock[-1, 3 + i]), "sigma": float(np.sqrt(loop.p_diag_end[isb][i]))}
            for i, x in enumerate(layout.isb_systems)}
