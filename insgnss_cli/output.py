"""Outputs of one run in ``output.dir``: solution.h5, report.json, report.md, plots/*.png."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from insgnss_cli import __version__
from insgnss_cli.config import Config
from insgnss_cli.errors import InputError
from insgnss_cli.estimation.loop import LoopOutput
from insgnss_cli.evaluate.metrics import errors_vs_reference, outage_drift
from insgnss_cli.evaluate.report import build_report, write_report
from insgnss_cli.schema import make_group
from insgnss_cli.store import Trial, atomic_path, write_groups


@dataclass
class Results:
    report: dict
    out_dir: Path
    solution: dict[str, np.ndarray]
    files: list[Path] = field(default_factory=list)


def write_solution(path: Path, solution: dict, innovations: dict, config_text: str, attrs: dict) -> None:
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["kind"] = "solution"
        f.attrs["created_by"] = f"insgnss {__version__}"
        f.attrs["config"] = config_text
        for k, v in attrs.items():
            f.attrs[k] = json.dumps(v, default=str) if isinstance(v, (dict, list)) else v
        groups = {"solution": make_group("solution", {}, **solution)}
        if len(innovations.get("t", [])):
            inn = dict(innovations)
            inn["kind"] = np.asarray(inn["kind"], dtype="S8")
            groups["solution/innovations"] = make_group("solution/innovations", {}, **inn)
        write_groups(f, groups)


def write_outputs(cfg: Config, config_text: str, trial: Trial, solution: dict, loop: LoopOutput,
                  reference: dict | None, alignment: dict, gnss_info: dict, imu_info: dict, timing: dict,
                  t0: float, layout) -> Results:
    out = cfg.output.dir
    out.mkdir(parents=True, exist_ok=True)
    errors = None
    if reference is not None:
        try:
            errors = errors_vs_reference(solution, reference, cfg.output.reference_lever_arm_m)
        except InputError:
            errors = None
    windows_abs = [(t0 + a, t0 + b) for a, b in gnss_info["outage_windows_s"]]
    drifts = outage_drift(errors, windows_abs) if errors is not None else []
    timing = {**timing, "realtime_factor": timing["data_s"] / timing["wall_s"] if timing["wall_s"] > 0 else None,
              "threads": loop.threads}
    filter_info = {"kind": cfg.filter.kind, "coupling": cfg.filter.coupling, "states": cfg.filter.states}
    if cfg.filter.kind == "ukf":
        filter_info["ukf"] = cfg.filter.ukf.model_dump()
    if layout.consider:  # Schmidt-Kalman consider blocks carried in P (estimation/states.py)
        filter_info["consider_states"] = sorted(layout.consider)
    extra = {"alignment": alignment, "gnss": gnss_info, "imu": imu_info, "update_counts": loop.gating,
             "updates": loop.updates, "trial": str(trial.path),
             "reference_available": errors is not None}
    report = build_report(filter_info, errors, drifts, timing, extra, t0=t0, skip_s=cfg.output.skip_s,
                          innovations=loop.innovations if len(loop.innovations.get("t", [])) else None)
    files = []
    sol_path = out / "solution.h5"
    write_solution(sol_path, solution, loop.innovations, config_text,
                   {"report_filter": filter_info, "layout": {k: [v.start, v.stop] for k, v in layout.blocks.items()}})
    files.append(sol_path)
    files += list(write_report(report, out))
    if cfg.output.plots:
        from insgnss_cli.evaluate.plots import plot_run

        files += plot_run(solution, reference, errors, loop.innovations, windows_abs, out / "plots", t0=t0)
    return Results(report, out, solution, [Path(f) for f in files])


def load_report(out_dir: Path) -> dict:
    with open(Path(out_dir) / "report.json") as f:
        return json.load(f)

