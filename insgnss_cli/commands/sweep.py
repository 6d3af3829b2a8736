"""``insgnss sweep-alpha``: the UKF run over a grid of sigma-point parameters α × β × κ.

Every grid point is the config with ``filter.kind`` forced to ``ukf`` and ``filter.ukf`` set to
the point, run into ``output.dir/alpha_<a>_beta_<b>_kappa_<k>``. ``output.dir`` then gets
``table.md`` / ``table.json`` in the thesis Table 5.5 layout (rows: East/North position RMS,
East/North velocity RMS, roll, pitch and heading RMS; one column per point, named ``α=0.5`` and
``β=…``/``κ=…`` when those vary too), the best point by :data:`evaluate.report.CRITERION`, each
failed point with its error, and ``plots/sweep_alpha.png`` (each metric against α; one plot per (β, κ) pair when
those vary, in ``plots/beta_<b>_kappa_<k>/``). A trial given as sources is converted once (into
``output.dir/.cache``) and read by every point.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console

from insgnss_cli.commands.batch import Job, Outcome, run_jobs, with_values
from insgnss_cli.config import Config
from insgnss_cli.errors import InputError
from insgnss_cli.evaluate.report import CRITERION, best_column, comparison_table, write_table

# Rows of Table 5.5 (thesis): dotted report.json metric keys, in the thesis order.
TABLE_5_5 = (
    "rms.position_enu_m.east",
    "rms.position_enu_m.north",
    "rms.velocity_enu_m_s.east",
    "rms.velocity_enu_m_s.north",
    "rms.attitude_deg.roll",
    "rms.attitude_deg.pitch",
    "rms.attitude_deg.heading",
)


@dataclass(frozen=True)
class Point:
    """One UKF parameter set."""

    alpha: float
    beta: float
    kappa: float

    @property
    def dirname(self) -> str:
        return f"alpha_{self.alpha:g}_beta_{self.beta:g}_kappa_{self.kappa:g}"

    def as_dict(self) -> dict[str, float]:
        return {"alpha": self.alpha, "beta": self.beta, "kappa": self.kappa}


@dataclass(frozen=True)
class SweepResult:
    out_dir: Path
    markdown: str
    table: dict
    outcomes: list[Outcome]
    files: list[Path]


def parse_values(text: str, option: str) -> list[float]:
    """``"1,0.75,0.5"`` → [1.0, 0.75, 0.5]; bad or repeated numbers are an InputError naming ``option``."""
    items = [s.strip() for s in text.split(",")]
    try:
        values = [float(s) for s in items]
    except ValueError:
        raise InputError(f"expected comma-separated numbers, got {text!r}", option) from None
    if not values or not all(math.isfinite(v) for v in values):
        raise InputError(f"expected finite numbers, got {text!r}", option)
    if len(set(values)) != len(values):
        raise InputError(f"repeated value in {text!r}", option)
    return values


def check_points(points: list[Point], cfg: Config) -> None:
    """Refuse unusable UKF parameters before any run: α ∉ (0, 1], β < 0, κ with n + λ ≤ 0."""
    from insgnss_cli.config import filter_state_count, kappa_problem

    f = cfg.filter
    n = filter_state_count(f.states, f.coupling, f.consider_scale_factors, f.consider_misalignment)
    for p in points:
        if not 0.0 < p.alpha <= 1.0:
            raise InputError(f"α = {p.alpha:g} is outside (0, 1]", "--alpha")
        if p.beta < 0.0:
            raise InputError(f"β = {p.beta:g} is negative", "--beta")
        why = kappa_problem(p.alpha, p.kappa, n)
        if why:
            raise InputError(why, "--kappa")


def grid(alphas: list[float], betas: list[float], kappas: list[float]) -> list[Point]:
    """All combinations, α varying slowest (the order given on the command line)."""
    return [Point(a, b, k) for a, b, k in itertools.product(alphas, betas, kappas)]


def column_name(point: Point, vary_beta: bool, vary_kappa: bool) -> str:
    """``α=0.5``, with ``β=2`` / ``κ=0`` added when those vary across the sweep."""
    parts = [f"α={point.alpha:g}"]
    parts += [f"β={point.beta:g}"] if vary_beta else []
    parts += [f"κ={point.kappa:g}"] if vary_kappa else []
    return " ".join(parts)


def sweep_jobs(data: dict, out_dir: Path, folder: Path, points: list[Point]) -> list[Job]:
    """One job per point: the config mapping with filter.kind=ukf, the point's α, β, κ and output dir."""
    vary_b, vary_k = len({p.beta for p in points}) > 1, len({p.kappa for p in points}) > 1
    jobs = []
    for p in points:
        values = {"filter.kind": "ukf", **{f"filter.ukf.{k}": v for k, v in p.as_dict().items()},
                  "output.dir": str(out_dir / p.dirname)}
        jobs.append(Job(column_name(p, vary_b, vary_k), with_values(data, values), str(folder)))
    return jobs


def shared_trial(data: dict, cfg: Config) -> dict:
    """A trial given as sources is converted once (cached in output.dir/.cache) and every point reads that file."""
    if isinstance(cfg.trial, Path):
        return data
    from insgnss_cli.pipeline.inputs import load_trial

    return with_values(data, {"trial": str(load_trial(cfg).path)})


def _select_rows(markdown: str, table: dict, keys: tuple[str, ...]) -> tuple[str, dict]:
    """The rows ``keys`` (in that order) of a :func:`comparison_table` result."""
    metrics = {k: table["metrics"][k] for k in keys}
    lines = markdown.splitlines()
    rows = {line.split("|")[1].strip(): line for line in lines[2:]}
    body = [rows[m["label"]] for m in metrics.values()]
    return "\n".join([*lines[:2], *body]) + "\n", {**table, "rows": list(keys), "metrics": metrics}


# a lead of the best point below max(this, 1 % of its horizontal RMS) is not a distinct best: an RMS over
# one drive varies by about that much with the noise realisation (several hundred correlated epochs)
NOISE_FLOOR_M = 1e-3


def best_margin(table: dict, best: str | None) -> tuple[float, float] | None:
    """(the best point's horizontal-RMS lead over the next point, the smallest lead that counts), m;
    None with fewer than two scored points."""
    if best is None:
        return None
    m = table["metrics"]
    hor = {c: math.hypot(e, n) for c in table["columns"]
           if (e := m["rms.position_enu_m.east"]["values"][c]) is not None
           and (n := m["rms.position_enu_m.north"]["values"][c]) is not None}
    others = [v for c, v in hor.items() if c != best]
    if best not in hor or not others:
        return None
    return max(0.0, min(others) - hor[best]), max(NOISE_FLOOR_M, 0.01 * hor[best])


def sweep_table(points: list[Point], outcomes: list[Outcome]) -> tuple[str, dict]:
    """Table 5.5 markdown and JSON of a sweep: values, parameters, errors and the best point."""
    reports = {o.name: o.report or {} for o in outcomes}
    markdown, table = _select_rows(*comparison_table(reports), TABLE_5_5)
    best = best_column(table)
    by_name = {o.name: p for o, p in zip(outcomes, points, strict=True)}
    errors = {o.name: o.error for o in outcomes if not o.ok}
    table.update({
        "parameters": {o.name: p.as_dict() for o, p in zip(outcomes, points, strict=True)},
        "output_dirs": {o.name: p.dirname for o, p in zip(outcomes, points, strict=True)},
        "errors": errors,
        "criterion": CRITERION,
        "best": None if best is None else {"column": best, **by_name[best].as_dict()},
        "solution": "forward",
    })  # fmt: skip
    margin = best_margin(table, best)
    if margin is not None:
        table["best"]["margin_m"], table["best"]["distinct"] = margin[0], margin[0] >= margin[1]
    verdict = f"Best: **{best}** — criterion: {CRITERION}." if best else "Best: none (no point ran)."
    if margin is not None and margin[0] < margin[1]:
        verdict += (f" Its horizontal RMS is only {margin[0] * 1e3:.2f} mm below the next point's, less than "
                    f"{margin[1] * 1e3:.1f} mm (1 % of the RMS, {NOISE_FLOOR_M * 1e3:g} mm at least): a difference "
                    "another noise realisation of the same drive could reverse, so no α is clearly better here.")
    lines = ["Forward (filter) solution of every point; each run's report.json has its smoothed figures too.", "",
             markdown.rstrip(), "", verdict]
    lines += ["", "Failed:", *(f"- {name}: {err}" for name, err in errors.items())] if errors else []
    return "\n".join(lines) + "\n", table


def _plots(points: list[Point], table: dict, out_dir: Path) -> list[Path]:
    """plot_sweep per (β, κ) pair: each metric against α."""
    from insgnss_cli.evaluate.plots import plot_sweep

    pairs = sorted({(p.beta, p.kappa) for p in points})
    files = []
    for beta, kappa in pairs:
        cols = [(c, p.alpha) for c, p in zip(table["columns"], points, strict=True)
                if (p.beta, p.kappa) == (beta, kappa)]
        sub = {**table, "columns": [c for c, _ in cols]}
        folder = out_dir / "plots" if len(pairs) == 1 else out_dir / "plots" / f"beta_{beta:g}_kappa_{kappa:g}"
        files += plot_sweep([a for _, a in cols], sub, folder)
    return files


def sweep_alpha(
    cfg: Config,
    data: dict,
    folder: Path,
    points: list[Point],
    workers: int | None = None,
    scheduler: str | None = None,
    console: Console | None = None,
) -> SweepResult:
    """Run the sweep of a config (``cfg`` validated from the mapping ``data``, :func:`config.load_config`):
    points into output.dir/<point>/, table and plots into output.dir.

    ``folder`` is the config's folder (relative paths); ``console`` shows a progress bar."""
    if not points:
        raise InputError("no grid points", "--alpha")
    out_dir = cfg.output.dir
    jobs = sweep_jobs(shared_trial(data, cfg), out_dir, folder, points)
    outcomes = run_jobs(jobs, workers, scheduler, console)
    markdown, table = sweep_table(points, outcomes)
    from insgnss_cli.evaluate.html import write_html_report
    from insgnss_cli.rundir import final_paths, published_files

    with published_files(out_dir, "table.json", "output.dir") as tmp:
        files = list(write_table(markdown, table, tmp))
        if any(o.ok for o in outcomes):
            files += _plots(points, table, tmp)
        files.append(write_html_report(tmp, "table"))
    return SweepResult(out_dir, markdown, table, outcomes, final_paths(files, tmp, out_dir))
