"""report.html of ``compare`` / ``sweep-alpha`` (``table.json``) and ``score`` (``scorecard.json``) folders.

The thesis layout is kept where it is the point (metric rows × run columns, Tables 5.3 and 5.5);
the runs are also listed one row each in a sortable table with their headline figures, and the
runs' horizontal position errors (their ``plotdata.json``) are overlaid on one zoomable plot.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path

from insgnss_cli.evaluate.htmlparts import Cell, Section, TableData, cell, fmt_number
from insgnss_cli.evaluate.htmlrun import ERROR_ROWS
from insgnss_cli.evaluate.plotdata import read_plot_data
from insgnss_cli.evaluate.reasons import NOT_AVAILABLE
from insgnss_cli.evaluate.report import COMPARISON_METRICS, COMPONENTS
from insgnss_cli.evaluate.thresholds import split_threshold


def _run_link(run_dir: Path, rel: str | None) -> str | None:
    """Relative href of a run's report.html when it exists (a file link, never fetched on load)."""
    if not rel:
        return None
    target = run_dir / rel / "report.html"
    return f"{Path(rel).as_posix()}/report.html" if target.is_file() else None


def _metric_cell(table: Mapping, key: str, column: str) -> Cell:
    """A metric of a run; null says why (run failed, no reference, not available)."""
    errors = table.get("errors") or {}
    v = ((table.get("metrics") or {}).get(key) or {}).get("values", {}).get(column)
    reason = f"run failed: {errors[column]}" if column in errors else None
    if v is None and reason is None:
        reason = "no reference" if key.startswith(("rms.", "max.", "p95.")) else NOT_AVAILABLE
    return cell(v, reason)


PARAMETER_NAMES = {"alpha": "α", "beta": "β", "kappa": "κ"}


def _params_text(params: object) -> str:
    """{'alpha': 0.5, 'beta': 2.0} -> 'α 0.5, β 2'."""
    if not isinstance(params, Mapping):
        return fmt_number(params) if params else ""
    return ", ".join(f"{PARAMETER_NAMES.get(str(k), k)} {v:g}" if isinstance(v, int | float) else f"{k} {v}"
                     for k, v in params.items())


def _filter_text(f: object) -> str:
    if not isinstance(f, Mapping) or not f:
        return "—"
    return f"{str(f.get('kind', '?')).upper()} {str(f.get('coupling', '?')).upper()} {f.get('states', '?')}"


def _overlays(run_dir: Path, table: Mapping, kind: str) -> dict | None:
    """Plot data of the page: the runs' horizontal position errors over time (their plotdata.json)
    and, for a sweep, the metrics against α."""
    columns = [str(c) for c in table.get("columns") or []]
    dirs = table.get("output_dirs") or {}
    series, outages = [], None
    for c in columns:
        data = read_plot_data(run_dir / str(dirs[c]))[0] if dirs.get(c) else None
        h = (data or {}).get("forward_horizontal") or (data or {}).get("horizontal")  # the filter's own, as the table
        if isinstance(h, Mapping) and isinstance(h.get("t"), list) and isinstance(h.get("h"), list) \
                and len(h["t"]) == len(h["h"]):
            series.append({"label": c, "x": h["t"], "y": h["h"]})
            outages = outages if outages is not None else data.get("outages")
    overlays = []
    if series:
        overlays.append({"name": "horizontal", "title": "Horizontal position error of each run (forward filter)",
                         "unit": "m",
                         "xlabel": "s since the start of the run", "series": series})
    params = table.get("parameters") or {}
    alphas = [(params.get(c) or {}).get("alpha") for c in columns]
    if kind == "sweep-alpha" and columns and all(isinstance(a, int | float) for a in alphas) \
            and len(set(alphas)) == len(alphas):
        order = sorted(range(len(columns)), key=lambda i: alphas[i])
        x = [alphas[i] for i in order]
        metrics = table.get("metrics") or {}
        lines = [{"label": str(m.get("label", k)), "x": x,
                  "y": [(m.get("values") or {}).get(columns[i]) for i in order]}
                 for k, m in metrics.items() if isinstance(m, Mapping) and str(k).startswith("rms.")]
        if lines:
            overlays.append({"name": "sweep", "title": "RMS errors against α", "unit": "m, m/s or deg", "xlabel": "α",
                             "time": False, "points": True, "series": lines})
    return {"overlays": overlays, "outages": outages or [], "visibility": []} if overlays else None


def table_sections(run_dir: Path, table: Mapping) -> tuple[str, list[Section], list[str], dict | None]:
    """(kind, sections, warnings, plot data) of a compare / sweep-alpha ``table.json``; ``run_dir``
    is the folder the page is published in (the runs' folders are relative to it)."""
    columns = [str(c) for c in table.get("columns") or []]
    metrics = table.get("metrics") or {}
    best = (table.get("best") or {}).get("column") if isinstance(table.get("best"), Mapping) else None
    errors = table.get("errors") or {}
    dirs = table.get("output_dirs") or {}
    keys = [k for k in table.get("rows") or list(metrics) if isinstance(metrics.get(k), Mapping)]
    kind = "sweep-alpha" if "parameters" in table or "criterion" in table else "compare"
    header = ["Metric"] + [f"{c} (best)" if c == best else c for c in columns]
    rows = []
    for key in keys:
        row = [Cell(str(metrics[key].get("label", key)))]
        for c in columns:
            x = _metric_cell(table, key, c)
            if c == best:
                x.cls = (x.cls + " best").strip()
            row.append(x)
        rows.append(row)
    layout = "Thesis Table 5.5 layout" if kind == "sweep-alpha" else "Thesis Table 5.3 layout"
    sections = [Section("table", "Results", [TableData(header, rows, f"{layout}: one column per run")])]
    if best:
        sections[0].paragraphs.append(f"Best: {best} — criterion: {table.get('criterion', '—')}.")
    elif kind == "sweep-alpha":
        sections[0].paragraphs.append("Best: none (no point ran).")
    filters = table.get("filters") or {}
    params = table.get("parameters") or {}
    run_rows = []
    for c in columns:
        p = params.get(c)
        status = Cell(f"failed: {errors[c]}", cls="bad") if c in errors else Cell("ok", cls="ok")
        name = Cell(f"{c} (best)" if c == best else c, cls="best" if c == best else "")
        run_rows.append([name, Cell(_filter_text(filters.get(c))), *([Cell(_params_text(p))] if params else []),
                         status, *[_metric_cell(table, k, c) for k in keys],
                         Cell(str(dirs.get(c, "—")), href=_run_link(run_dir, dirs.get(c)))])
    if run_rows:
        head = ["Run", "Filter", *(["Parameters"] if params else []), "Status",
                *[str(metrics[k].get("label", k)) for k in keys], "Output folder"]
        sec = Section("runs", "Runs", [TableData(head, run_rows, "One row per run; click a header to sort",
                                                 sortable=True)])
        if table.get("reused"):
            sec.paragraphs.append("Reused (unchanged since their last run): " + ", ".join(table["reused"]) + ".")
        sections.append(sec)
    warnings = [f"{name}: {err}" for name, err in errors.items()]
    return kind, sections, warnings, _overlays(run_dir, table, kind)


STATISTICS = {"rms": "RMS", "max": "max", "p95": "95th percentile"}
OPERATOR_SIGNS = {"<=": "≤", ">=": "≥", "<": "<", ">": ">"}


def threshold_label(text: str) -> str:
    """'rms.position_enu_m[0] <= 1.0' -> 'East position RMS ≤ 1 m' (the text itself when not a
    known metric)."""
    try:
        path, index, op, limit = split_threshold(text)
    except ValueError:
        return text
    suffix = ""
    if path.startswith("smoothed."):
        path, suffix = path[len("smoothed."):], " (smoothed)"
    stat, _, quantity = path.partition(".")
    if index is not None and quantity in COMPONENTS and index < len(COMPONENTS[quantity]):
        quantity = f"{quantity}.{COMPONENTS[quantity][index]}"
    rows = {k: label for label, k in ERROR_ROWS}
    if stat in STATISTICS and quantity in rows:
        name, unit = _unit(rows[quantity])
        name = f"{name} {STATISTICS[stat]}"
    elif path in dict(COMPARISON_METRICS):
        name, unit = _unit(dict(COMPARISON_METRICS)[path])
    else:
        return text
    return f"{name}{suffix} {OPERATOR_SIGNS[op]} {limit:g} {unit}".strip()


def _unit(label: str) -> tuple[str, str]:
    """'East position (m)' -> ('East position', 'm')."""
    m = re.fullmatch(r"(.*) \((.*)\)", label)
    return (m[1], m[2]) if m else (label, "")


def scorecard_sections(run_dir: Path, card: Mapping) -> tuple[list[Section], list[str]]:
    """Sections of a ``score`` ``scorecard.json``."""
    thresholds = [str(t) for t in card.get("thresholds") or []]
    s = card.get("summary") or {}
    summary = Section("summary", "Summary", verdict="ok" if card.get("passed") else "failed")
    summary.paragraphs.append(
        f"{'PASSED' if card.get('passed') else 'FAILED'}: {s.get('cases', '—')} cases, {s.get('passed', '—')} passed, "
        f"{s.get('failed', '—')} failed; {s.get('runs', '—')} runs, {s.get('runs_failed', '—')} of them failed; "
        f"wall {fmt_number(card.get('wall_s'), 1)} s.")
    rows = []
    warnings = []
    for r in card.get("runs") or []:
        checks = r.get("checks") or []
        link = _run_link(run_dir, r.get("output_dir"))
        row = [Cell(str(r.get("trial", "?"))), Cell(str(r.get("config", "?")), href=link),
               Cell(str(r.get("status", "?")), cls="ok" if r.get("status") == "ok" else "bad")]
        for c in checks:
            if c.get("value") is None:
                row.append(Cell(f"✗ — ({c.get('message') or NOT_AVAILABLE})", missing=True, cls="bad"))
            else:
                row.append(Cell(f"{fmt_number(c['value'])} {'✓' if c.get('passed') else '✗'}", sort=c["value"],
                                cls="num " + ("ok" if c.get("passed") else "bad")))
        rows.append(row)
        if r.get("error"):
            warnings.append(f"{r.get('trial')} / {r.get('config')}: {r['error']}")
        warnings += [f"{r.get('trial')} / {r.get('config')}: {c['message']}" for c in checks
                     if not c.get("passed") and c.get("message")]
    table = TableData(["Trial", "Config", "Status", *[threshold_label(t) for t in thresholds]], rows,
                      "One row per run, one column per threshold; click a header to sort", sortable=True)
    written = Section("thresholds", "Thresholds as written in the batch file", items=thresholds, collapsed=True)
    return [summary, Section("scorecard", "Scorecard", [table]), written], list(dict.fromkeys(warnings))
