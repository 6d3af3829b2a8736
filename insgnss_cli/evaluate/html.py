"""``report.html``: one self-contained page per run folder (docs/conventions.md).

:func:`write_html_report` renders, with jinja2 (``templates/report.html.j2``):

* ``kind="process"`` — a ``process`` run folder: the tables of ``report.json`` (filter, error
  statistics of the forward run and, when present, of ``smoothed``; outages; NEES; innovations
  and gating; update counts; timing; ``health``; ``visibility_windows``; alignment/GNSS/IMU
  details; any other key generically), every ``plots/**/*.png``, the config the run used and the
  provenance (input files with SHA-256, insgnss versions).
* ``kind="table"`` — a ``compare`` / ``sweep-alpha`` folder (``table.json``) or a ``score``
  folder (``scorecard.json``): the metric table (best sweep point marked), failures, links to the
  runs' own ``report.html`` and the plots.
* ``kind="auto"`` — whichever of the above the folder holds.

Everything is inline: CSS in a ``<style>`` element, images as ``data:image/png;base64`` URIs, no
script, no font, no remote URL. A cell whose value is ``null`` says why: a reason from
report.json when it has one (a ``reasons`` mapping of dotted keys, a ``<key>_reason`` sibling or
a ``reason`` field in the same object), else an inferred one ("no reference", "no reference
attitude", ...), else "not available".
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from insgnss_cli import __version__
from insgnss_cli.errors import InputError
from insgnss_cli.evaluate.reasons import NOT_AVAILABLE, null_reason, reason_for
from insgnss_cli.evaluate.report import COMPONENTS, TABLE_COLUMNS, TABLE_ROWS, report_value
from insgnss_cli.store import atomic_path, sha256_file

TEMPLATE = "report.html.j2"
TEMPLATES = Path(__file__).with_name("templates")
MAX_PLOT_BYTES = 20 * 1024 * 1024  # a larger PNG is listed, not embedded

# Rows of the error table: the report.md rows plus horizontal position and 3D velocity.
ERROR_ROWS = (*TABLE_ROWS, ("Horizontal position (m)", "position_horizontal_m"),
              ("3D velocity (m/s)", "velocity_3d_m_s"))
# Top-level report.json keys with their own section (the rest go to "Other fields").
HANDLED = {
    "filter", "rms", "max", "p95", "outages", "outage_horizontal_drift_rms_m", "timing", "nees", "evaluation",
    "innovations", "gating", "update_counts", "updates", "alignment", "gnss", "imu", "trial",
    "reference_available", "smoothed", "health", "visibility_windows", "warnings", "reasons", "null_reasons",
}


# ---------------------------------------------------------------------------------------------
# cells and tables


@dataclass
class Cell:
    text: str
    missing: bool = False  # a null value; ``text`` says why
    cls: str = ""  # extra CSS class: "num", "ok", "bad", "best"
    href: str | None = None


@dataclass
class TableData:
    header: list[str]
    rows: list[list[Cell]]
    caption: str = ""


@dataclass
class Section:
    id: str
    title: str
    tables: list[TableData] = field(default_factory=list)
    paragraphs: list[str] = field(default_factory=list)
    items: list[str] = field(default_factory=list)  # bullet list (warnings)
    pre: str | None = None  # preformatted text (config)
    verdict: str | None = None  # health badge


def fmt_number(value: Any, digits: int = 4) -> str:
    """Numbers as report.md writes them (4 decimals; large/small ones in 4 significant digits)."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if abs(value) >= 1e6:  # GPS times, sizes: all integer digits, ms
            return f"{value:.3f}"
        if value != 0.0 and abs(value) < 10 ** -digits:
            return f"{value:.{digits}g}"
        return f"{value:.{digits}f}"
    if isinstance(value, list | tuple):
        if not value:
            return "(none)"
        return ", ".join(fmt_number(v, digits) for v in value)
    if isinstance(value, Mapping):
        return json.dumps(value, sort_keys=True, default=str)
    return str(value)


def cell(value: Any, reason: str | None = None, digits: int = 4) -> Cell:
    """A table cell; ``None`` becomes "— (reason)"."""
    if value is None or (isinstance(value, list | tuple) and value and all(v is None for v in value)):
        return Cell(f"— ({reason or NOT_AVAILABLE})", missing=True)
    numeric = isinstance(value, int | float) and not isinstance(value, bool)
    return Cell(fmt_number(value, digits), cls="num" if numeric else "")


def _text(text: str, cls: str = "") -> Cell:
    return Cell(text, cls=cls)


def _flatten(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, leaf value) of nested mappings; lists of numbers stay one value."""
    if isinstance(obj, Mapping):
        out: list[tuple[str, Any]] = []
        for k in sorted(obj, key=str):
            out += _flatten(obj[k], f"{prefix}.{k}" if prefix else str(k))
        return out
    if isinstance(obj, list) and obj and all(isinstance(v, Mapping) for v in obj):
        return [(f"{prefix}[{i}]", json.dumps(v, sort_keys=True, default=str)) for i, v in enumerate(obj)]
    return [(prefix, obj)]


def kv_table(obj: Mapping | None, caption: str = "", reasons: Mapping | None = None) -> TableData | None:
    """Two-column table of a mapping's leaves."""
    if not obj:
        return None
    rows = []
    for key, value in _flatten(obj):
        if key.endswith("_reason"):
            continue
        rows.append([_text(key), cell(value, reason_for(obj, key, reasons))])
    return TableData(["Field", "Value"], rows, caption)


def dict_rows_table(entries: Sequence[Mapping], caption: str = "", first: Sequence[str] = ()) -> TableData | None:
    """A table of a list of objects, one row each: columns ``first`` then any other keys seen."""
    if not entries:
        return None
    keys = list(first) + sorted({k for e in entries for k in e} - set(first))
    keys = [k for k in keys if any(k in e for e in entries) and not k.endswith("_reason")]
    rows = [[Cell(str(i + 1), cls="num")] + [_entry_cell(e, k) for k in keys] for i, e in enumerate(entries)]
    return TableData(["#", *keys], rows, caption)


def _entry_cell(entry: Mapping, key: str) -> Cell:
    if key not in entry:
        return Cell("")
    return cell(entry[key], entry.get(f"{key}_reason") or entry.get("reason") or entry.get("note"))


# ---------------------------------------------------------------------------------------------
# process run sections


def _title(report: Mapping) -> str:
    f = report.get("filter") or {}
    try:
        return f"{str(f['kind']).upper()} {str(f['coupling']).upper()}, {f['states']} states"
    except KeyError:
        return "insgnss run"


def _error_section(report: Mapping) -> Section:
    smoothed = report.get("smoothed") if isinstance(report.get("smoothed"), Mapping) else None
    runs: list[tuple[str, Mapping]] = [("Forward", report)] + ([("Smoothed", smoothed)] if smoothed else [])
    header = ["Error"] + [f"{name} {col}" if smoothed else col for name, _ in runs for col, _ in TABLE_COLUMNS]
    rows = []
    for label, path in ERROR_ROWS:
        row = [_text(label)]
        for _, rep in runs:
            for _, stat in TABLE_COLUMNS:
                key = f"{stat}.{path}"
                v = report_value(rep, key)
                row.append(cell(v, null_reason(rep, key, report if rep is not report else None)))
        rows.append(row)
    ev = report.get("evaluation") or {}
    paras = []
    if ev:
        paras.append(f"Epochs compared with the reference: {ev.get('epochs', '—')} of {ev.get('epochs_total', '—')} "
                     f"(first {fmt_number(ev.get('skip_s', 0.0), 1)} s skipped).")
    if report.get("reference_available") is False:
        paras.append("No reference trajectory: the error statistics are not available.")
    caption = "Thesis Table 5.3 rows, then Up, 3D and horizontal; forward run" + (" and smoothed" if smoothed else "")
    return Section("errors", "Errors against the reference", [TableData(header, rows, caption)], paras)


def _outage_section(report: Mapping) -> Section:
    sec = Section("outages", "GNSS outages")
    blocks: list[tuple[str, Mapping]] = [("Forward", report)]
    if isinstance(report.get("smoothed"), Mapping):
        blocks.append(("Smoothed", report["smoothed"]))
    for name, rep in blocks:
        outages = rep.get("outages") or []
        t = dict_rows_table(outages, f"{name} run",
                            ("start_s", "end_s", "max_horizontal_drift_m", "max_vertical_drift_m", "samples", "note"))
        if t:
            sec.tables.append(t)
        key = "outage_horizontal_drift_rms_m"
        if key in rep or outages:
            c = cell(rep.get(key), null_reason(rep, key, report if rep is not report else None))
            sec.paragraphs.append(f"{name}: outage horizontal drift RMS {c.text}{'' if c.missing else ' m'}.")
    if not report.get("outages"):
        sec.paragraphs.insert(0, "No GNSS outages configured.")
    return sec


def _nees_table(nees: Mapping | None, caption: str) -> TableData | None:
    if not nees:
        return None
    header = ["Block", "dof", "Epochs", "Mean NEES", "95% bounds of mean", "Fraction in 95% interval", "Interval"]
    rows = []
    for block, s in nees.items():
        if not isinstance(s, Mapping):
            rows.append([_text(str(block)), cell(s)] + [Cell("")] * 5)
            continue
        reason = s.get("reason") or ("no reference or no covariance" if not s.get("epochs") else None)
        rows.append([_text(str(block)), cell(s.get("dof")), cell(s.get("epochs")), cell(s.get("mean"), reason),
                     cell(s.get("mean_bounds"), reason), cell(s.get("fraction_within"), reason),
                     cell(s.get("interval"), reason)])
    return TableData(header, rows, caption)


def _consistency_section(report: Mapping) -> Section:
    sec = Section("consistency", "Consistency (NEES) and innovations")
    for t in (_nees_table(report.get("nees"), "NEES, forward run"),
              _nees_table((report.get("smoothed") or {}).get("nees") if isinstance(report.get("smoothed"), Mapping)
                          else None, "NEES, smoothed")):
        if t:
            sec.tables.append(t)
    inn = report.get("innovations")
    if isinstance(inn, Mapping) and inn:
        keys = ("count", "accepted", "rejected", "accepted_fraction", "mean_normalized", "rms_normalized",
                "rms_normalized_accepted")
        rows = [[_text(str(kind))] + [cell(s.get(k)) if isinstance(s, Mapping) else Cell("") for k in keys]
                for kind, s in inn.items()]
        sec.tables.append(TableData(["Kind", *keys], rows, "Innovations (normalized = value / σ)"))
    if not sec.tables:
        sec.paragraphs.append("— (not available: no NEES or innovation statistics in report.json)")
    return sec


def _updates_section(report: Mapping) -> Section:
    sec = Section("updates", "Updates and gating")
    counts = dict(report.get("update_counts") or {})
    if "updates" in report:
        counts = {"updates": report["updates"], **counts}
    for obj, caption in ((counts, "Update counts"), (report.get("gating"), "Chi-square gating (all innovations)")):
        t = kv_table(obj, caption)
        if t:
            sec.tables.append(t)
    if not sec.tables:
        sec.paragraphs.append("— (not available)")
    return sec


def _timing_section(report: Mapping) -> Section:
    timing = report.get("timing") or {}
    rows = [[_text(k), cell(v, null_reason(report, f"timing.{k}"))] for k, v in _flatten(timing)]
    sm = report.get("smoothed")
    if isinstance(sm, Mapping) and isinstance(sm.get("timing"), Mapping):
        rows += [[_text(f"smoothed.{k}"), cell(v)] for k, v in _flatten(sm["timing"])]
    return Section("timing", "Timing", [TableData(["Field", "Value"], rows)] if rows else [],
                   [] if rows else ["— (not available)"])


def _health_section(report: Mapping) -> Section | None:
    health = report.get("health")
    if health is None:
        return None
    if not isinstance(health, Mapping):
        return Section("health", "Health", paragraphs=[fmt_number(health)])
    verdict = str(health.get("verdict", "unknown"))
    figures = {k: v for k, v in health.items() if k not in ("verdict", "warnings")}
    sec = Section("health", "Health", verdict=verdict)
    t = kv_table(figures, "Figures")
    if t:
        sec.tables.append(t)
    sec.items = [fmt_number(w) for w in health.get("warnings") or []]
    return sec


def _visibility_section(report: Mapping) -> Section | None:
    windows = report.get("visibility_windows")
    if not windows:
        return None
    if not isinstance(windows, list):
        return Section("visibility", "Visibility windows", paragraphs=[fmt_number(windows)])
    t = dict_rows_table([w for w in windows if isinstance(w, Mapping)], "Satellite-limited windows",
                        ("start_s", "end_s", "max_satellites", "horizontal_rms_m"))
    return Section("visibility", "Visibility windows", [t] if t else [])


def _details_section(report: Mapping) -> Section:
    sec = Section("details", "Run details")
    for key, caption in (("filter", "Filter"), ("alignment", "Alignment"), ("gnss", "GNSS"), ("imu", "IMU"),
                         ("evaluation", "Evaluation")):
        t = kv_table(report.get(key), caption)
        if t:
            sec.tables.append(t)
    other = {k: v for k, v in report.items() if k not in HANDLED}
    t = kv_table(other, "Other fields of report.json")
    if t:
        sec.tables.append(t)
    return sec


def collect_warnings(report: Mapping) -> list[str]:
    """Warnings of a run: report/health warnings, outage notes, missing reference, smoothed warnings."""
    out: list[str] = []
    for src in (report, report.get("health") if isinstance(report.get("health"), Mapping) else {},
                report.get("smoothed") if isinstance(report.get("smoothed"), Mapping) else {}):
        w = src.get("warnings")
        if isinstance(w, str):
            out.append(w)
        elif isinstance(w, list):
            out += [fmt_number(x) for x in w]
    if report.get("reference_available") is False:
        out.append("No reference trajectory: error statistics, NEES and outage drift are not available.")
    for i, o in enumerate(report.get("outages") or []):
        if isinstance(o, Mapping) and o.get("note"):
            out.append(f"Outage {i + 1}: {o['note']}")
    health = report.get("health")
    if isinstance(health, Mapping) and health.get("verdict") not in (None, "ok"):
        out.insert(0, f"Health verdict: {health.get('verdict')}")
    return list(dict.fromkeys(out))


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
    versions = [[_text("report.html written by"), _text(f"insgnss {__version__}")]]
    if sol_attrs.get("created_by"):
        versions.append([_text("solution.h5 written by"), _text(str(sol_attrs["created_by"]))])
    if sol.is_file():
        versions.append([_text("solution.h5 SHA-256"), _text(sha256_file(sol), "mono")])
    if sol_attrs.get("smoothed") is not None:
        versions.append([_text("smoothed"), cell(bool(sol_attrs["smoothed"]))])
    inputs = sol_attrs.get("inputs") if isinstance(sol_attrs.get("inputs"), list) else None
    trial = report.get("trial")
    if trial:
        versions.append([_text("trial"), _text(str(trial), "mono")])
        tpath = Path(str(trial))
        tpath = tpath if tpath.is_absolute() else run_dir / tpath
        if tpath.is_file():
            tattrs = _h5_attrs(tpath)
            if tattrs.get("created_by"):
                versions.append([_text("trial written by"), _text(str(tattrs["created_by"]))])
            if tattrs.get("schema_version") is not None:
                versions.append([_text("trial schema_version"), cell(tattrs["schema_version"])])
            inputs = inputs or (tattrs.get("inputs") if isinstance(tattrs.get("inputs"), list) else None)
        else:
            notes.append(f"trial file {trial} is no longer there: input hashes not shown")
    tables = [TableData(["Item", "Value"], versions, "Versions and files")]
    if inputs:
        rows = [[_text(str(i.get("name", "?"))), cell(i.get("size")), _text(str(i.get("sha256", "—")), "mono")]
                for i in inputs if isinstance(i, Mapping)]
        tables.append(TableData(["Input file", "Size (bytes)", "SHA-256"], rows, "Inputs of the trial"))
    else:
        notes.append("input file hashes: not available (no inputs recorded in the solution or trial file)")
    config = None
    for name in ("config.yaml", "config.used.yaml"):
        if (run_dir / name).is_file():
            config = (run_dir / name).read_text(encoding="utf-8", errors="replace")
            break
    if config is None and isinstance(sol_attrs.get("config"), str):
        config = sol_attrs["config"]
    return tables, config, notes


@dataclass
class Plot:
    name: str
    data_uri: str | None
    note: str = ""


def embed_plots(run_dir: Path) -> list[Plot]:
    """Every ``plots/**/*.png`` as a base64 data URI (sorted by path)."""
    out = []
    folder = run_dir / "plots"
    for p in sorted(folder.rglob("*.png")) if folder.is_dir() else []:
        rel = p.relative_to(folder).as_posix()
        size = p.stat().st_size
        if size > MAX_PLOT_BYTES:
            out.append(Plot(rel, None, f"not embedded: {size / 1e6:.1f} MB"))
            continue
        data = p.read_bytes()
        if not data.startswith(b"\x89PNG"):
            out.append(Plot(rel, None, "not embedded: not a PNG file"))
            continue
        out.append(Plot(rel, "data:image/png;base64," + base64.b64encode(data).decode("ascii")))
    return out


# ---------------------------------------------------------------------------------------------
# table folders (compare, sweep-alpha, score)


def _run_link(run_dir: Path, rel: str | None) -> str | None:
    """Relative href of a run's report.html when it exists (a file link, never fetched on load)."""
    if not rel:
        return None
    target = run_dir / rel / "report.html"
    return f"{Path(rel).as_posix()}/report.html" if target.is_file() else None


def table_sections(run_dir: Path, table: Mapping) -> tuple[str, list[Section], list[str]]:
    """Sections of a compare / sweep-alpha ``table.json``."""
    columns = [str(c) for c in table.get("columns") or []]
    metrics = table.get("metrics") or {}
    best = (table.get("best") or {}).get("column") if isinstance(table.get("best"), Mapping) else None
    errors = table.get("errors") or {}
    dirs = table.get("output_dirs") or {}
    header = ["Metric"] + [f"{c} (best)" if c == best else c for c in columns]
    rows = []
    for key in table.get("rows") or list(metrics):
        m = metrics.get(key)
        if not isinstance(m, Mapping):
            continue
        row = [Cell(str(m.get("label", key)))]
        for c in columns:
            v = (m.get("values") or {}).get(c)
            reason = f"run failed: {errors[c]}" if c in errors else None
            if v is None and reason is None:
                reason = "no reference" if key.startswith(("rms.", "max.", "p95.")) else NOT_AVAILABLE
            x = cell(v, reason)
            if c == best:
                x.cls = (x.cls + " best").strip()
            row.append(x)
        rows.append(row)
    kind = "sweep-alpha" if "parameters" in table or "criterion" in table else "compare"
    sections = [Section("table", "Results", [TableData(header, rows, "One column per run")])]
    if best:
        sections[0].paragraphs.append(f"Best: {best} — criterion: {table.get('criterion', '—')}.")
    elif kind == "sweep-alpha":
        sections[0].paragraphs.append("Best: none (no point ran).")
    run_rows = []
    filters = table.get("filters") or {}
    params = table.get("parameters") or {}
    for c in columns:
        f = filters.get(c) or {}
        desc = (f"{str(f.get('kind', '?')).upper()} {str(f.get('coupling', '?')).upper()} {f.get('states', '?')}"
                if isinstance(f, Mapping) and f else "—")
        p = params.get(c)
        link = _run_link(run_dir, dirs.get(c))
        run_rows.append([Cell(c), Cell(desc), Cell(fmt_number(p) if p else ""),
                         Cell(str(dirs.get(c, "—")), href=link),
                         Cell(f"failed: {errors[c]}", cls="bad") if c in errors else Cell("ok", cls="ok")])
    if run_rows:
        sections.append(Section("runs", "Runs", [TableData(["Run", "Filter", "Parameters", "Output folder", "Status"],
                                                           run_rows)]))
    warnings = [f"{name}: {err}" for name, err in errors.items()]
    if table.get("reused"):
        sections[-1].paragraphs.append("Reused (unchanged since their last run): " + ", ".join(table["reused"]) + ".")
    return kind, sections, warnings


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
                row.append(Cell(f"{fmt_number(c['value'])} {'✓' if c.get('passed') else '✗'}",
                                cls="num " + ("ok" if c.get("passed") else "bad")))
        rows.append(row)
        if r.get("error"):
            warnings.append(f"{r.get('trial')} / {r.get('config')}: {r['error']}")
        warnings += [f"{r.get('trial')} / {r.get('config')}: {c['message']}" for c in checks
                     if not c.get("passed") and c.get("message")]
    table = TableData(["Trial", "Config", "Status", *thresholds], rows, "One row per run, one column per threshold")
    return [summary, Section("scorecard", "Scorecard", [table])], list(dict.fromkeys(warnings))


# ---------------------------------------------------------------------------------------------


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
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(TEMPLATES)), autoescape=True,
                             undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)
    return env


def detect_kind(run_dir: Path) -> str:
    if (run_dir / "report.json").is_file():
        return "process"
    if (run_dir / "table.json").is_file() or (run_dir / "scorecard.json").is_file():
        return "table"
    raise InputError("not a run folder (no report.json, table.json or scorecard.json)", str(run_dir))


def build_context(run_dir: Path, kind: str = "process") -> dict:
    """The template's variables for ``run_dir`` (see the module docstring)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError("no such run folder", str(run_dir))
    if kind == "auto":
        kind = detect_kind(run_dir)
    sections: list[Section] = []
    warnings: list[str] = []
    if kind == "process":
        path = run_dir / "report.json"
        if not path.is_file():
            raise InputError("not a process run folder (no report.json)", str(run_dir))
        report = _load_json(path)
        title = f"insgnss report — {_title(report)}"
        subtitle = "smoothed and forward run" if isinstance(report.get("smoothed"), Mapping) else "forward run"
        health = _health_section(report)
        sections += [s for s in (health,) if s]
        sections += [_error_section(report), _outage_section(report)]
        vis = _visibility_section(report)
        sections += [s for s in (vis,) if s]
        sections += [_consistency_section(report), _updates_section(report), _timing_section(report),
                     _details_section(report)]
        warnings = collect_warnings(report)
        prov, config, notes = provenance(run_dir, report)
        warnings += notes
    elif kind == "table":
        if (run_dir / "table.json").is_file():
            tkind, secs, warnings = table_sections(run_dir, _load_json(run_dir / "table.json"))
            title, subtitle = f"insgnss {tkind} — {run_dir.name}", f"{tkind} table"
        elif (run_dir / "scorecard.json").is_file():
            card = _load_json(run_dir / "scorecard.json")
            secs, warnings = scorecard_sections(run_dir, card)
            title = f"insgnss scorecard — {'PASSED' if card.get('passed') else 'FAILED'}"
            subtitle = str(card.get("batch", run_dir.name))
        else:
            raise InputError("not a compare/sweep-alpha/score folder (no table.json or scorecard.json)", str(run_dir))
        sections += secs
        prov, config = [], None
    else:
        raise InputError(f"unknown report kind {kind!r} (known: process, table, auto)")
    plots = embed_plots(run_dir)
    return {"title": title, "subtitle": subtitle, "folder": run_dir.name, "kind": kind, "sections": sections,
            "warnings": warnings, "plots": plots, "provenance": prov, "config": config,
            "version": __version__, "components": COMPONENTS}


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
