"""``report.html``: one self-contained page per run folder (docs/conventions.md).

:func:`write_html_report` renders, with jinja2 (``templates/report.html.j2``):

* ``kind="process"`` — a ``process`` run folder (:mod:`htmlrun`): first the summary a reader
  wants after a drive (what ran, the health verdict in words, the headline figures), then the
  trajectory and the error-versus-time plots (interactive, from ``plotdata.json``), then tables
  with human labels; raw figures, the config and the provenance (input files with SHA-256,
  versions) in collapsed sections.
* ``kind="table"`` — a ``compare`` / ``sweep-alpha`` folder (``table.json``) or a ``score``
  folder (``scorecard.json``) (:mod:`htmltables`).
* ``kind="auto"`` — whichever of the above the folder holds.

Everything is inline: CSS and the script in the page, uPlot (templates/vendor, MIT) for the time
plots, the plot data as JSON; no font, no image, no remote URL (the static PNGs of ``plots/``
are linked, not loaded). A cell whose value is ``null`` says why (:mod:`reasons`). A page built
in a temporary folder (``.<name>.part-<pid>``) names the folder it becomes.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path

from insgnss_cli import __version__
from insgnss_cli.errors import InputError
from insgnss_cli.evaluate import htmlrun, htmltables
from insgnss_cli.evaluate.htmlparts import TableData, cell, text_cell
from insgnss_cli.evaluate.plotdata import read_plot_data
from insgnss_cli.rundir import final_folder
from insgnss_cli.store import atomic_path, sha256_file

TEMPLATE = "report.html.j2"
TEMPLATES = Path(__file__).with_name("templates")
ASSETS = ("vendor/uPlot.min.css", "vendor/uPlot.iife.min.js", "report.js")


# ---------------------------------------------------------------------------------------------
# provenance, config, plots


def _h5_attrs(path: Path) -> dict:
    """Root attributes of an insgnss HDF5 file (empty when unreadable)."""
    import h5py

    from insgnss_cli.store import _read_attrs

    try:
        with h5py.File(path, "r") as f:
            return _read_attrs(f)
    except (OSError, ValueError):
        return {}


def provenance(run_dir: Path, report: Mapping) -> tuple[list[TableData], str | None, list[str]]:
    """(tables, config text, notes): input files with SHA-256, versions, the run's config."""
    notes: list[str] = []
    sol = run_dir / "solution.h5"
    sol_attrs = _h5_attrs(sol) if sol.is_file() else {}
    versions = [[text_cell("report.html written by"), text_cell(f"insgnss {__version__}")]]
    if sol_attrs.get("created_by"):
        versions.append([text_cell("solution.h5 written by"), text_cell(str(sol_attrs["created_by"]))])
    if sol.is_file():
        versions.append([text_cell("solution.h5 SHA-256"), text_cell(sha256_file(sol), "mono")])
    if sol_attrs.get("smoothed") is not None:
        versions.append([text_cell("smoothed"), cell(bool(sol_attrs["smoothed"]))])
    inputs = sol_attrs.get("inputs") if isinstance(sol_attrs.get("inputs"), list) else None
    trial = report.get("trial")
    if trial:
        versions.append([text_cell("trial"), text_cell(str(trial), "mono")])
        tpath = Path(str(trial))
        tpath = tpath if tpath.is_absolute() else run_dir / tpath
        if tpath.is_file():
            tattrs = _h5_attrs(tpath)
            if tattrs.get("created_by"):
                versions.append([text_cell("trial written by"), text_cell(str(tattrs["created_by"]))])
            if tattrs.get("schema_version") is not None:
                versions.append([text_cell("trial schema_version"), cell(tattrs["schema_version"])])
            inputs = inputs or (tattrs.get("inputs") if isinstance(tattrs.get("inputs"), list) else None)
        else:
            notes.append(f"trial file {trial} is no longer there: input hashes not shown")
    tables = [TableData(["Item", "Value"], versions, "Versions and files")]
    if inputs:
        rows = [[text_cell(str(i.get("name", "?"))), cell(i.get("size")), text_cell(str(i.get("sha256", "—")), "mono")]
                for i in inputs if isinstance(i, Mapping)]
        tables.append(TableData(["Input file", "Size (bytes)", "SHA-256"], rows, "Inputs of the trial"))
    else:
        notes.append("input file hashes: not available (no inputs recorded in the solution or trial file)")
    config = None
    for name in ("config.yaml", "config.used.yaml"):
        if (run_dir / name).is_file():
            config = (run_dir / name).readtext_cell(encoding="utf-8", errors="replace")
            break
    if config is None and isinstance(sol_attrs.get("config"), str):
        config = sol_attrs["config"]
    return tables, config, notes


def png_links(run_dir: Path) -> list[str]:
    """Every ``plots/**/*.png`` (relative paths, sorted): linked from the page, never loaded by it."""
    folder = run_dir / "plots"
    return [p.relative_to(run_dir).as_posix() for p in sorted(folder.rglob("*.png"))] if folder.is_dir() else []


def _solution_rows(path: Path) -> tuple[tuple[float, float] | None, dict]:
    """(first and last epoch, the last row of the bias columns) of solution.h5 (read sliced)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            g = f["solution"]
            t = g["t"]
            span = (float(t[0]), float(t[-1])) if len(t) else None
            last = {k: g[k][-1:] for k in ("accel_bias", "gyro_bias") if k in g and len(g[k])}
            return span, last
    except (OSError, KeyError, ValueError):
        return None, {}


def _script_json(data: object) -> str:
    """JSON safe inside <script>: no '</' can close the element."""
    return json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")


def _asset(name: str) -> str:
    return (TEMPLATES / name).read_text(encoding="utf-8")


def _load_json(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg} at line {exc.lineno})", str(path)) from None
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), str(path)) from None
    if not isinstance(data, dict):
        raise InputError("expected a JSON object", str(path))
    return data


def _environment():
    """The templates' environment; their compiled code is kept in the user's cache (jinja checks
    each entry against the template's source), so a run does not compile them again."""
    import jinja2

    from insgnss_cli.numba_cache import cache_root

    folder = cache_root("templates")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        compiled = jinja2.FileSystemBytecodeCache(str(folder)) if os.access(folder, os.W_OK) else None
    except OSError:
        compiled = None
    return jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=True,
                              undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True,
                              bytecode_cache=compiled)


def detect_kind(run_dir: Path) -> str:
    if (run_dir / "report.json").is_file():
        return "process"
    if (run_dir / "table.json").is_file() or (run_dir / "scorecard.json").is_file():
        return "table"
    raise InputError("not a run folder (no report.json, table.json or scorecard.json)", str(run_dir))


def _process_context(run_dir: Path) -> dict:
    path = run_dir / "report.json"
    if not path.is_file():
        raise InputError("not a process run folder (no report.json)", str(run_dir))
    report = _load_json(path)
    prov, config, notes = provenance(run_dir, report)
    sol = run_dir / "solution.h5"
    span, last = _solution_rows(sol) if sol.is_file() else (None, {})
    sol_attrs = _h5_attrs(sol) if sol.is_file() else {}
    plot, problem = read_plot_data(run_dir)
    if problem:
        notes.append(f"{problem}: no interactive plots")
    summary = htmlrun.summary(report, span, htmlrun.trial_label(report, config),
                              str(sol_attrs["config_path"]) if sol_attrs.get("config_path") else None)
    return {"title": htmlrun.filter_title(report), "summary": summary,
            "sections": htmlrun.sections(report, last or None), "warnings": htmlrun.collect_warnings(report) + notes,
            "plot_data": plot, "has_errors": bool(plot and plot.get("pos")), "provenance": prov, "config": config,
            "plotted": {"smoothed": "the smoothed solution", "forward": "the forward filter"}.get(
                str((plot or {}).get("solution")), "the solution")}


def _table_context(run_dir: Path, where: Path) -> dict:
    if (run_dir / "table.json").is_file():
        tkind, secs, warnings, plot = htmltables.table_sections(where, _load_json(run_dir / "table.json"))
        return {"title": f"{tkind} — {where.name}", "table_kind": tkind, "sections": secs, "warnings": warnings,
                "plot_data": plot}
    if (run_dir / "scorecard.json").is_file():
        card = _load_json(run_dir / "scorecard.json")
        secs, warnings = htmltables.scorecard_sections(where, card)
        return {"title": f"scorecard — {'PASSED' if card.get('passed') else 'FAILED'}", "table_kind": "score",
                "sections": secs, "warnings": warnings, "plot_data": None}
    raise InputError("not a compare/sweep-alpha/score folder (no table.json or scorecard.json)", str(run_dir))


def build_context(run_dir: Path, kind: str = "process") -> dict:
    """The template's variables for ``run_dir`` (see the module docstring)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError("no such run folder", str(run_dir))
    if kind == "auto":
        kind = detect_kind(run_dir)
    folder = final_folder(run_dir.resolve())
    if kind == "process":
        ctx = {"summary": None, "provenance": [], "config": None, "has_errors": False, "plotted": "",
               **_process_context(run_dir)}
    elif kind == "table":
        # links to the runs resolve in the folder the page is published to
        ctx = {"summary": None, "provenance": [], "config": None, "has_errors": False, "plotted": "",
               **_table_context(run_dir, folder)}
    else:
        raise InputError(f"unknown report kind {kind!r} (known: process, table, auto)")
    plot = ctx.pop("plot_data")
    return {**ctx, "kind": kind, "folder": str(folder), "folder_name": folder.name, "version": __version__,
            "pngs": png_links(run_dir), "plot_json": _script_json(plot) if plot else None,
            "assets": {name: _asset(name) for name in ASSETS}}


def render_html(run_dir: Path, kind: str = "process") -> str:
    """The report.html text of ``run_dir``."""
    return _environment().get_template(TEMPLATE).render(**build_context(Path(run_dir), kind))


def write_html_report(run_dir: Path, kind: str = "process") -> Path:
    """Render ``run_dir/report.html`` (atomically) and return its path.

    ``kind``: ``process`` (a run folder with report.json), ``table`` (table.json of compare /
    sweep-alpha, or scorecard.json of score) or ``auto``.
    """
    run_dir = Path(run_dir)
    text = render_html(run_dir, kind)
    out = run_dir / "report.html"
    with atomic_path(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return out
