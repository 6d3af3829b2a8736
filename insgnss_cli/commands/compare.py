"""``insgnss compare``: several configs, or the ``compare:`` matrix of one, in one table and one set of plots.

A config's ``compare:`` mapping (dotted key → list of values) expands to every combination, each
run into ``output.dir/<column slug>``; when a combination changes ``filter.coupling`` and the
config's ``filter.states`` do not fit, 15 ↔ 17 and 27 ↔ 29 are swapped. Columns are named after
the filter (``EKF LC 15``) plus the other matrix keys that vary; clashing names get the config's
file name added.

A run whose ``output.dir`` holds a report.json and a matching :func:`runhash.run_hash` (config
content + input file hashes) is not run again. ``table.md`` / ``table.json`` (thesis Table 5.3
layout, with outage drift and wall time: :func:`report.comparison_table`) go to the common parent
folder of the runs' output dirs unless another folder is given, the overlay plots
(:func:`plots.plot_comparison`) into its ``plots/``.
"""

from __future__ import annotations

import itertools
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
from rich.console import Console

from insgnss_cli.commands.batch import Job, Outcome, config_from_mapping, run_jobs, with_values
from insgnss_cli.config import Config
from insgnss_cli.errors import InputError
from insgnss_cli.estimation.states import ALLOWED
from insgnss_cli.evaluate.report import comparison_table, write_table
from insgnss_cli.runhash import current_report, file_hashes, trial_files
from insgnss_cli.store import read_groups

FILTER_KEYS = ("filter.kind", "filter.coupling", "filter.states")
PAIRED_STATES = {15: 17, 17: 15, 27: 29, 29: 27}  # the same model with / without the receiver clock


@dataclass(frozen=True)
class Run:
    """One column: its job, and its validated config (None with ``error`` when it does not validate)."""

    job: Job
    source: Path
    cfg: Config | None = None
    error: str | None = None


@dataclass
class CompareResult:
    out_dir: Path
    markdown: str
    table: dict
    outcomes: list[Outcome]
    reused: list[str] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------------------------
# expanding configs into runs


def filter_name(mapping: dict[str, Any]) -> str:
    """``EKF LC 15`` from a config mapping's filter block (config defaults where unset)."""
    f = mapping.get("filter") or {}
    return f"{str(f.get('kind', 'ekf')).upper()} {str(f.get('coupling', 'lc')).upper()} {f.get('states', 15)}"


def fit_states(mapping: dict[str, Any]) -> dict[str, Any]:
    """Swap 15 ↔ 17 or 27 ↔ 29 when ``filter.states`` does not fit ``filter.coupling``."""
    f = mapping.get("filter") or {}
    allowed = ALLOWED.get(f.get("coupling", "lc"), ())
    states = f.get("states", 15)
    if states in allowed or PAIRED_STATES.get(states) not in allowed:
        return mapping
    return with_values(mapping, {"filter.states": PAIRED_STATES[states]})


def slug(name: str) -> str:
    """Folder name of a column: ``EKF LC 15, gnss.x=1`` → ``ekf_lc_15_gnss.x_1``."""
    return re.sub(r"[^a-z0-9.+-]+", "_", name.lower()).strip("_") or "run"


def matrix(base: dict[str, Any], grid: dict[str, list]) -> list[tuple[str, dict[str, Any]]]:
    """(column name, mapping) of every combination of the ``compare:`` grid."""
    keys = list(grid)
    out = []
    for values in itertools.product(*grid.values()):
        setting = dict(zip(keys, values, strict=True))
        mapping = with_values(base, setting)
        mapping = mapping if "filter.states" in setting else fit_states(mapping)
        extra = [f"{k}={v}" for k, v in setting.items() if k not in FILTER_KEYS and len(grid[k]) > 1]
        out.append((", ".join([filter_name(mapping), *extra]), mapping))
    return out


def expand(config: Path, overrides: list[str] | None = None) -> list[Run]:
    """The runs of one config file: itself, or every combination of its ``compare:`` matrix."""
    from insgnss_cli.config import load_config

    cfg, data = load_config(config, overrides)
    base = {k: v for k, v in data.items() if k != "compare"}
    folder = str(config.resolve().parent)
    if not cfg.compare:
        return [Run(Job(filter_name(base), base, folder), config, cfg)]
    if any(not isinstance(v, list) or not v for v in cfg.compare.values()):
        raise InputError("every compare: key needs a non-empty list of values", str(config))
    runs = []
    for name, mapping in matrix(base, cfg.compare):
        mapping = with_values(mapping, {"output.dir": str(cfg.output.dir / slug(name))})
        runs.append(_validated(Job(name, mapping, folder), config))
    unknown = [k for k in cfg.compare if all(r.error and f"{k}: unknown key" in r.error for r in runs)]
    if unknown:
        raise InputError(f"compare: unknown key {unknown[0]!r}", str(config))
    return runs


def _validated(job: Job, source: Path) -> Run:
    try:
        return Run(job, source, config_from_mapping(job.config, job.folder, str(source)))
    except InputError as exc:
        return Run(job, source, error=str(exc))


def _renamed(run: Run, name: str) -> Run:
    return Run(Job(name, run.job.config, run.job.folder), run.source, run.cfg, run.error)


def unique_names(runs: list[Run]) -> list[Run]:
    """Clashing column names get the config file's name, then a counter."""
    counts: dict[str, int] = {}
    for r in runs:
        counts[r.job.name] = counts.get(r.job.name, 0) + 1
    runs = [_renamed(r, f"{r.job.name} ({r.source.stem})") if counts[r.job.name] > 1 else r for r in runs]
    seen: dict[str, int] = {}
    out = []
    for r in runs:
        seen[r.job.name] = seen.get(r.job.name, 0) + 1
        out.append(_renamed(r, f"{r.job.name} #{seen[r.job.name]}") if seen[r.job.name] > 1 else r)
    return out


def _check_output_dirs(runs: list[Run]) -> None:
    owner: dict[Path, str] = {}
    for r in runs:
        if r.cfg is None:
            continue
        d = r.cfg.output.dir.resolve()
        if d in owner:
            raise InputError(f"{owner[d]} and {r.job.name} both write to output.dir {d}", str(r.source))
        owner[d] = r.job.name


def plan(configs: list[Path], overrides: list[str] | None = None) -> list[Run]:
    """Every run of the configs, with unique names and output dirs (an InputError otherwise)."""
    if not configs:
        raise InputError("give at least one CONFIG.yaml")
    runs = unique_names([r for c in configs for r in expand(c, overrides)])
    _check_output_dirs(runs)
    return runs


# ---------------------------------------------------------------------------------------------
# running, table and plots


def _outcomes(runs: list[Run], force: bool, workers: int | None, scheduler: str | None,
              console: Console | None) -> tuple[list[Outcome], list[str]]:
    """Outcomes in run order: reused reports, validation errors, and the runs made now."""
    known: dict[int, Outcome] = {}
    for i, r in enumerate(runs):
        report = None if force or r.cfg is None else current_report(r.cfg)
        if report is not None or r.error is not None:
            known[i] = Outcome(r.job.name, report, r.error, 0.0)
    todo = [i for i in range(len(runs)) if i not in known]
    fresh = dict(zip(todo, run_jobs([runs[i].job for i in todo], workers, scheduler, console), strict=True))
    reused = [known[i].name for i in known if known[i].ok]
    return [known.get(i) or fresh[i] for i in range(len(runs))], reused


def _table(runs: list[Run], outcomes: list[Outcome], reused: list[str], out_dir: Path) -> tuple[str, dict]:
    markdown, table = comparison_table({o.name: o.report or {} for o in outcomes})
    errors = {o.name: o.error for o in outcomes if not o.ok}
    dirs = {r.job.name: os.path.relpath(r.cfg.output.dir, out_dir) for r in runs if r.cfg is not None}
    table.update({"rows": list(table["metrics"]), "errors": errors, "reused": reused, "output_dirs": dirs})
    lines = [markdown.rstrip()]
    lines += ["", f"Reused (unchanged since their last run): {', '.join(reused)}."] if reused else []
    lines += ["", "Failed:", *(f"- {name}: {err}" for name, err in errors.items())] if errors else []
    return "\n".join(lines) + "\n", table


def load_solution(out_dir: Path) -> dict:
    """The /solution columns of ``out_dir/solution.h5``."""
    path = Path(out_dir) / "solution.h5"
    try:
        with h5py.File(path, "r") as f:
            return dict(read_groups(f)["solution"].columns)
    except (OSError, KeyError):
        raise InputError("no readable /solution group", str(path)) from None


def comparison_plots(runs: list[Run], outcomes: list[Outcome], out_dir: Path) -> tuple[list[Path], list[str]]:
    """Overlay plots of the successful runs when they share one trial; (files, notes)."""
    from insgnss_cli.evaluate.metrics import errors_vs_reference
    from insgnss_cli.evaluate.plots import plot_comparison
    from insgnss_cli.pipeline.inputs import load_trial
    from insgnss_cli.pipeline.reference import reference_for

    ok = [(r, o) for r, o in zip(runs, outcomes, strict=True) if o.ok and r.cfg is not None]
    if not ok:
        return [], ["no run succeeded: no comparison plots"]
    if len({tuple(file_hashes(trial_files(r.cfg))) for r, _ in ok}) > 1:
        return [], ["the runs use different trials: no comparison plots"]
    first, report = ok[0][0].cfg, ok[0][1].report
    try:
        reference, notes = reference_for(first, load_trial(first))
    except InputError as exc:
        return [], [f"no comparison plots: {exc}"]
    if reference is None:
        return [], ["no reference trajectory: no comparison plots"]
    series = {}
    for r, o in ok:
        try:
            solution = load_solution(r.cfg.output.dir)
            series[o.name] = (solution, errors_vs_reference(solution, reference, r.cfg.output.reference_lever_arm_m))
        except InputError as exc:
            notes.append(f"{o.name} left out of the plots: {exc}")
    t0 = report["evaluation"]["t0"]
    windows = [(t0 + a, t0 + b) for a, b in report.get("gnss", {}).get("outage_windows_s", [])]
    files = plot_comparison(series, reference, out_dir / "plots", outages=windows, t0=t0) if series else []
    return files, notes


def default_out_dir(runs: list[Run]) -> Path:
    """The common parent folder of the runs' output dirs."""
    dirs = [str(r.cfg.output.dir.resolve()) for r in runs if r.cfg is not None]
    if not dirs:
        first = next((r for r in runs if r.error), None)
        raise InputError("no configuration validates: nothing to compare"
                         + (f" ({first.job.name}: {first.error})" if first is not None else ""))
    return Path(os.path.commonpath(dirs))


def compare(
    configs: list[Path],
    overrides: list[str] | None = None,
    out_dir: Path | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    console: Console | None = None,
) -> CompareResult:
    """Run (or reuse) every configuration; write table.md, table.json and plots/comparison_*.png."""
    runs = plan(configs, overrides)
    out_dir = Path(out_dir) if out_dir is not None else default_out_dir(runs)
    outcomes, reused = _outcomes(runs, force, workers, scheduler, console)
    markdown, table = _table(runs, outcomes, reused, out_dir)
    from insgnss_cli.evaluate.html import write_html_report
    from insgnss_cli.rundir import final_paths, published_files

    with published_files(out_dir, "table.json") as tmp:
        files = list(write_table(markdown, table, tmp))
        plots, notes = comparison_plots(runs, outcomes, tmp)
        files += plots + [write_html_report(tmp, "table")]
    return CompareResult(out_dir, markdown, table, outcomes, reused, final_paths(files, tmp, out_dir), notes)
