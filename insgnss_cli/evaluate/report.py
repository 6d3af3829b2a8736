"""report.json / report.md of one run, comparison tables of many (docs/conventions.md).

The report.json keys of DESIGN §5 are a contract: ``filter``, ``rms``, ``max``, ``outages``,
``outage_horizontal_drift_rms_m``, ``timing`` and their fields are never renamed; other keys are
added beside them. Numbers are in report units (m, m/s, deg, s); NaN becomes JSON ``null``.
The Markdown table follows the thesis Table 5.3 row layout (East/North position, East/North
velocity, roll, pitch, heading), with Up position, Up velocity and 3D position added.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path

import numpy as np
from rich.table import Table

from insgnss_cli.evaluate.metrics import (
    ErrorSeries,
    OutageDrift,
    innovation_stats,
    max_abs,
    nees_summary,
    norm_3d,
    outage_drift_rms,
    p95_abs,
    rms,
)
from insgnss_cli.evaluate.reasons import null_reason
from insgnss_cli.store import atomic_path

# Components of the 3-vector report quantities, for metric keys like "rms.position_enu_m.east".
COMPONENTS = {
    "position_enu_m": ("east", "north", "up"),
    "velocity_enu_m_s": ("east", "north", "up"),
    "attitude_deg": ("roll", "pitch", "heading"),
}

# Report quantity -> its values (N,) or (N, 3) in report units.
QUANTITIES: dict[str, Callable[[ErrorSeries], np.ndarray]] = {
    "position_enu_m": lambda e: e.pos_enu,
    "velocity_enu_m_s": lambda e: e.vel_enu,
    "attitude_deg": lambda e: np.degrees(e.att),
    "position_horizontal_m": lambda e: e.horizontal,
    "position_3d_m": lambda e: norm_3d(e.pos_enu),
    "velocity_3d_m_s": lambda e: norm_3d(e.vel_enu),
}
STATISTICS = {"rms": rms, "max": max_abs, "p95": p95_abs}

# Thesis Table 5.3 rows, then the added ones: (label, quantity path under a statistic).
TABLE_ROWS = (
    ("East position (m)", "position_enu_m.east"),
    ("North position (m)", "position_enu_m.north"),
    ("East velocity (m/s)", "velocity_enu_m_s.east"),
    ("North velocity (m/s)", "velocity_enu_m_s.north"),
    ("Roll (deg)", "attitude_deg.roll"),
    ("Pitch (deg)", "attitude_deg.pitch"),
    ("Heading (deg)", "attitude_deg.heading"),
    ("Up position (m)", "position_enu_m.up"),
    ("Up velocity (m/s)", "velocity_enu_m_s.up"),
    ("3D position (m)", "position_3d_m"),
)
TABLE_COLUMNS = (("RMS", "rms"), ("Max", "max"), ("95th percentile", "p95"))

# Rows of compare / sweep-alpha tables (thesis Tables 5.3-5.5 plus Up, outage drift, wall time).
COMPARISON_METRICS = (
    ("rms.position_enu_m.east", "East position RMS (m)"),
    ("rms.position_enu_m.north", "North position RMS (m)"),
    ("rms.position_enu_m.up", "Up position RMS (m)"),
    ("rms.velocity_enu_m_s.east", "East velocity RMS (m/s)"),
    ("rms.velocity_enu_m_s.north", "North velocity RMS (m/s)"),
    ("rms.velocity_enu_m_s.up", "Up velocity RMS (m/s)"),
    ("rms.attitude_deg.roll", "Roll RMS (deg)"),
    ("rms.attitude_deg.pitch", "Pitch RMS (deg)"),
    ("rms.attitude_deg.heading", "Heading RMS (deg)"),
    ("outage_horizontal_drift_rms_m", "Outage horizontal drift RMS (m)"),
    ("timing.wall_s", "Wall time (s)"),
)

FILTER_KEYS = ("kind", "coupling", "states")


# ---------------------------------------------------------------------------------------------
# JSON helpers


# the best column of a sweep or comparison (sweep-alpha names it, its plot stars it)
TIE_M = 1e-4  # horizontal RMS values closer than this (the table's 4 decimals) are a tie
CRITERION = (
    "smallest horizontal position RMS √(East² + North²); "
    f"within {TIE_M * 1e3:g} mm of each other, the smallest heading RMS"
)


def to_json_safe(obj: object) -> object:
    """Plain JSON types: numpy scalars and arrays converted, NaN/inf -> None, tuples -> lists."""
    if isinstance(obj, Mapping):
        return {str(k): to_json_safe(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray | list | tuple):
        return [to_json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, bytes):
        return obj.decode("ascii", "replace")
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def report_value(report: Mapping, key: str) -> float | None:
    """Value of a dotted metric key, e.g. ``rms.position_enu_m.east`` or ``timing.wall_s``."""
    node: object = report
    parts = key.split(".")
    for i, part in enumerate(parts):
        if isinstance(node, list):
            node = node[COMPONENTS[parts[i - 1]].index(part)]
        elif isinstance(node, Mapping) and part in node:
            node = node[part]
        else:
            return None
    return node  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
# building the report


def _filter_block(filter_info: Mapping) -> dict:
    missing = [k for k in FILTER_KEYS if k not in filter_info]
    if missing:
        raise ValueError(f"filter_info lacks {missing}")
    return {
        **filter_info,
        "kind": str(filter_info["kind"]).lower(),
        "coupling": str(filter_info["coupling"]).lower(),
        "states": int(filter_info["states"]),
    }


def _timing_block(timing: Mapping) -> dict:
    """data_s, wall_s and realtime_factor = data_s / wall_s (computed when not given)."""
    data_s, wall_s = float(timing.get("data_s", np.nan)), float(timing.get("wall_s", np.nan))
    factor = data_s / wall_s if wall_s > 0 else np.nan
    return {**timing, "data_s": data_s, "wall_s": wall_s, "realtime_factor": timing.get("realtime_factor", factor)}


def _error_statistics(errors: ErrorSeries) -> dict[str, dict[str, np.ndarray]]:
    """rms / max / p95 of every report quantity."""
    return {stat: {q: fn(get(errors)) for q, get in QUANTITIES.items()} for stat, fn in STATISTICS.items()}


def _outage_entry(drift: OutageDrift, t0: float) -> dict:
    entry = {
        "start_s": drift.start - t0,
        "end_s": drift.end - t0,
        "max_horizontal_drift_m": drift.max_horizontal_m,
        "max_vertical_drift_m": drift.max_vertical_m,
        "samples": drift.samples,
    }
    if drift.note:
        entry["note"] = drift.note
    return entry


def _gating(stats: Mapping[str, Mapping]) -> dict:
    tested = sum(s["count"] for s in stats.values())
    accepted = sum(s["accepted"] for s in stats.values())
    return {"tested": tested, "accepted": accepted, "rejected": tested - accepted}


def build_report(
    filter_info: Mapping,
    errors: ErrorSeries | None,
    outages: Sequence[OutageDrift],
    timing: Mapping,
    extra: Mapping | None = None,
    *,
    t0: float,
    skip_s: float = 0.0,
    innovations: Mapping[str, np.ndarray] | None = None,
) -> dict:
    """The report.json content (JSON-safe) of one run.

    ``errors`` is None when there is no reference (all error statistics become null); ``outages``
    come from :func:`metrics.outage_drift` and are written relative to ``t0``, the trial's first
    IMU epoch. Error, NEES and innovation statistics leave out the first ``skip_s`` seconds of the
    solution (convergence); outage drift does not. ``extra`` (alignment info, config echo, ...)
    adds top-level keys and may not replace the ones built here.
    """
    errors = ErrorSeries.empty() if errors is None else errors
    used = errors.after(skip_s)
    report: dict = {
        "filter": _filter_block(filter_info),
        **_error_statistics(used),
        "outages": [_outage_entry(o, t0) for o in outages],
        "outage_horizontal_drift_rms_m": outage_drift_rms(outages),
        "timing": _timing_block(timing),
        "nees": {block: asdict(s) for block, s in nees_summary(used).items()},
        "evaluation": {"skip_s": skip_s, "epochs": len(used), "epochs_total": len(errors), "t0": t0},
    }
    if innovations is not None:
        stats = innovation_stats(innovations, skip_s, errors.t_start if len(errors) else None)
        report["innovations"] = stats
        report["gating"] = _gating(stats)
    skipped_all = skip_past_end(errors, used, skip_s)
    if skipped_all:
        report["reasons"] = {key: skipped_all for key in ("rms", "max", "p95", "nees")}
    return complete_report(report, timing, extra)


def skip_past_end(errors: ErrorSeries, used: ErrorSeries, skip_s: float) -> str | None:
    """The reason every statistic is null when ``output.skip_s`` leaves no compared epoch (None
    when something was evaluated, or when there was nothing to compare in the first place)."""
    if not len(errors) or len(used) or skip_s <= 0:
        return None
    span = float(np.max(errors.t) - errors.t_start)
    return (f"nothing evaluated: output.skip_s = {skip_s:g} s exceeds the run "
            f"({span:.1f} s of solution compared with the reference)")


def complete_report(report: dict, timing: Mapping, extra: Mapping | None = None) -> dict:
    """Set a report's ``timing`` block and add the ``extra`` top-level keys (which may not replace
    the ones :func:`build_report` made): a run reports its timing once everything is done."""
    clash = sorted(set(report) & set(extra or {}))
    if clash:
        raise ValueError(f"extra would replace report keys {clash}")
    report["timing"] = _timing_block(timing)
    report.update(extra or {})
    return to_json_safe(report)  # type: ignore[return-value]


# ---------------------------------------------------------------------------------------------
# writing


def _fmt(value: object, digits: int = 4) -> str:
    if value is None:
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" + "---:|" * (len(header) - 1)]
    lines += ["| " + " | ".join(_fmt(v) for v in row) + " |" for row in rows]
    return lines


def why_null(report: Mapping, path: str) -> str:
    """Why the value at dotted ``path`` is null: no reference, no reference attitude, no GNSS
    outages, ... — the reason the HTML report gives (:func:`reasons.null_reason`)."""
    if not report:
        return "run failed"
    return null_reason(report, path)


def missing(report: Mapping, path: str) -> str:
    """The text of a null cell in report.md, the console and table.md: "— (why)"."""
    return f"— ({why_null(report, path)})"


def _or_why(report: Mapping, path: str) -> object:
    value = report_value(report, path)
    return missing(report, path) if value is None else value


def _error_rows(report: Mapping) -> list[list[object]]:
    stats = [stat for _, stat in TABLE_COLUMNS]
    return [[label, *(_or_why(report, f"{stat}.{path}") for stat in stats)] for label, path in TABLE_ROWS]


def _outage_rows(report: Mapping) -> list[list[object]]:
    keys = ("start_s", "end_s", "max_horizontal_drift_m", "max_vertical_drift_m", "note")
    return [[i + 1] + [o.get(k, "") for k in keys] for i, o in enumerate(report["outages"])]


def _title(report: Mapping) -> str:
    f = report["filter"]
    return f"{f['kind'].upper()} {f['coupling'].upper()}, {f['states']} states"


def _nees_section(report: Mapping) -> list[str]:
    if not report.get("nees"):
        return []
    header = ["Block", "dof", "Epochs", "Mean NEES", "95% bounds of mean", "Fraction in 95% interval"]
    def why(s: Mapping, v: object) -> object:
        return v if v is not None else f"— ({s.get('reason') or why_null(report, 'nees')})"

    rows = [
        [b, s["dof"], s["epochs"], why(s, s["mean"]),
         "–".join(_fmt(v) for v in s["mean_bounds"]) if s["mean"] is not None else why(s, None),
         why(s, s["fraction_within"])]
        for b, s in report["nees"].items()
    ]
    return ["", "## Consistency (NEES)", "", *_markdown_table(header, rows)]


def _innovation_section(report: Mapping) -> list[str]:
    if not report.get("innovations"):
        return []
    keys = ("count", "accepted_fraction", "mean_normalized", "rms_normalized")
    rows = [[kind, *(s[k] for k in keys)] for kind, s in report["innovations"].items()]
    header = ["Kind", "Count", "Accepted fraction", "Mean normalized", "RMS normalized"]
    return ["", "## Innovations", "", *_markdown_table(header, rows)]


def _outage_section(report: Mapping) -> list[str]:
    header = ["#", "Start (s)", "End (s)", "Max horizontal drift (m)", "Max vertical drift (m)", "Note"]
    table = _markdown_table(header, _outage_rows(report)) if report["outages"] else ["No outages."]
    value = report["outage_horizontal_drift_rms_m"]
    drift = (f"Outage horizontal drift RMS: {_fmt(value)} m" if value is not None else
             f"Outage horizontal drift RMS: {missing(report, 'outage_horizontal_drift_rms_m')}")
    return ["", "## GNSS outages", "", *table, "", drift]


def smoothed_view(report: Mapping) -> dict | None:
    """The report with the smoothed run's fields in place of the forward ones (None if not smoothed)."""
    return {**report, **report["smoothed"]} if report.get("smoothed") else None


def estimate_rows(report: Mapping) -> list[list[str]]:
    """filter.estimate parameters and the TC inter-system biases: [name, value ± 1σ, unit] rows
    (report.md and report.html)."""
    rows = []
    est = report.get("estimated") or {}
    for name in ("lever_arm", "imu_time_offset", "mounting"):
        e = est.get(name)
        if e:
            vals = e["value"] if isinstance(e["value"], list) else [e["value"]]
            sigs = e["sigma"] if isinstance(e["sigma"], list) else [e["sigma"]]
            obs = e["observable"] if isinstance(e["observable"], list) else [e["observable"]]
            cell = ", ".join(f"{v:.4g} ± {s:.2g}" + ("" if o else " (not observable)")
                             for v, s, o in zip(vals, sigs, obs, strict=True))
            rows.append([name, cell, e["unit"]])
    for system, e in ((report.get("gnss") or {}).get("isb_estimated_m") or {}).items():
        rows.append([f"inter-system bias {system}", f"{e['value']:.3f} ± {e['sigma']:.2g}", "m"])
    return rows


def _estimates_section(report: Mapping) -> list[str]:
    """filter.estimate parameters and the TC inter-system biases, value ± 1σ."""
    rows = estimate_rows(report)
    if not rows:
        return []
    lines = ["", "## Estimated parameters", "", *_markdown_table(["Parameter", "Value ± 1σ", "Unit"], rows)]
    return lines + [f"- {n}" for n in (report.get("estimated") or {}).get("notes", [])]


def carrier_rows(report: Mapping) -> list[list[str]]:
    """report.json carrier as [what, value] rows (report.md and report.html): epoch fractions, slips,
    re-fix after each outage, ratio statistics."""
    c = report.get("carrier")
    if not c:
        return []
    rows = [["mode", str(c.get("mode"))]]
    if "epochs" in c:
        rows.append(["carrier epochs", str(c["epochs"])])
    fractions = [c.get(k) for k in ("fixed_fraction", "float_fraction", "none_fraction")]
    rows.append(["fixed / float / no carrier update", " / ".join("—" if f is None else f"{f:.1%}" for f in fractions)])
    if "slips" in c:
        rows.append(["slips found", ", ".join(f"{k} {v}" for k, v in c["slips"].items() if v) or "none"])
    if "ambiguity_resets" in c:
        rows.append(["ambiguity restarts", str(c["ambiguity_resets"])])
    for (a, b), s, e in zip(c.get("outage_windows_s", []), c.get("refix_s", []), c.get("refix_epochs", []),
                            strict=False):
        rows.append([f"re-fix after the outage {a:.0f}–{b:.0f} s",
                     "never" if s is None else f"{s:.1f} s ({e} epoch{'s' if e != 1 else ''})"])
    r = c.get("ratio") or {}
    if r:
        rows.append(["AR ratio median (min–max)", f"{r['median']:.1f} ({r['min']:.1f}–{r['max']:.1f})"])
    return rows


def _carrier_section(report: Mapping) -> list[str]:
    rows = carrier_rows(report)
    return ["", "## Carrier phase", "", *_markdown_table(["", "Value"], rows)] if rows else []


def _health_section(report: Mapping) -> list[str]:
    h = report.get("health")
    if not h:
        return []
    lines = ["", "## Health", "", f"Verdict: **{h['verdict']}** (rejected fraction {_fmt(h.get('rejected_fraction'))}, "
             f"largest horizontal σ with GNSS {_fmt(h.get('max_position_sigma_m'), 3)} m)."]
    return lines + [f"- {m}" for m in h.get("messages", [])]


def render_markdown(report: Mapping) -> str:
    """report.md: thesis Table 5.3 layout (forward and, when smoothed, smoothed), outage drift,
    NEES, health, innovations and timing."""
    ev, timing = report.get("evaluation", {}), report["timing"]
    lines = [f"# insgnss report — {_title(report)}", ""]
    lines += [f"Epochs compared with the reference: {ev.get('epochs')} (first {ev.get('skip_s')} s skipped).", ""]
    if not report.get("reference_available", True):
        lines += ["No reference overlaps the solution: error cells are — (no reference).", ""]
    sm = smoothed_view(report)
    header = ["Error", *(name for name, _ in TABLE_COLUMNS)]
    if sm is not None:
        lines += ["## Forward solution", ""]
    lines += _markdown_table(header, _error_rows(report))
    lines += _outage_section(report) + _nees_section(report)
    if sm is not None:
        lines += ["", "## Smoothed solution (forward–backward)", "", *_markdown_table(header, _error_rows(sm))]
        lines += _outage_section(sm) + _nees_section(sm)
    lines += _carrier_section(report) + _estimates_section(report) + _health_section(report)
    lines += _innovation_section(report)
    lines += ["", "## Timing", ""]
    lines += [timing_sentence(timing) + ".", ""]
    return "\n".join(lines)


def timing_sentence(timing: Mapping) -> str:
    """The run's timing in one sentence, the same on the console and in report.md: the run (trial
    loaded to report written: ``timing.wall_s``, ``realtime_factor``) and the whole command with its
    start-up (``timing.command_s``, when known)."""
    text = (f"{_fmt(timing['data_s'], 1)} s of data; the run {_fmt(timing['wall_s'], 2)} s "
            f"({_fmt(timing['realtime_factor'], 0)}× real time; filter loop {_fmt(timing.get('loop_s'), 2)} s)")
    if timing.get("command_s"):
        text += (f", the whole command with start-up {_fmt(timing['command_s'], 2)} s "
                 f"({_fmt(timing['data_s'] / timing['command_s'], 0)}×)")
    return text


def _write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file + os.replace)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_report(report: Mapping, out_dir: str | Path) -> tuple[Path, Path]:
    """Write report.json (sorted keys, indent 2, no NaN) and report.md into ``out_dir``."""
    out = Path(out_dir)
    json_path, md_path = out / "report.json", out / "report.md"
    _write_text(json_path, json.dumps(to_json_safe(report), sort_keys=True, indent=2, allow_nan=False) + "\n")
    _write_text(md_path, render_markdown(report))
    return json_path, md_path


# ---------------------------------------------------------------------------------------------
# many runs


def comparison_table(reports: Mapping[str, Mapping]) -> tuple[str, dict]:
    """Table of :data:`COMPARISON_METRICS`, one column per run name (compare, sweep-alpha).

    The JSON object is ``{"columns": [names], "filters": {name: filter block},
    "metrics": {metric key: {"label": str, "values": {name: value}}}}``; metric keys are the dotted
    report.json paths (:func:`report_value`).
    """
    names = list(reports)
    metrics = {
        key: {"label": label, "values": {n: report_value(reports[n], key) for n in names}}
        for key, label in COMPARISON_METRICS
    }
    table = {"columns": names, "filters": {n: reports[n].get("filter") for n in names}, "metrics": metrics}
    rows = [[m["label"], *(missing(reports[n], key) if m["values"][n] is None else m["values"][n] for n in names)]
            for key, m in metrics.items()]
    markdown = "\n".join(_markdown_table(["Metric", *names], rows)) + "\n"
    return markdown, to_json_safe(table)  # type: ignore[return-value]


def write_table(markdown: str, table: Mapping, out_dir: str | Path) -> tuple[Path, Path]:
    """Write table.md and table.json (the output of :func:`comparison_table`) into ``out_dir``."""
    out = Path(out_dir)
    _write_text(out / "table.json", json.dumps(table, sort_keys=True, indent=2, allow_nan=False) + "\n")
    _write_text(out / "table.md", markdown)
    return out / "table.md", out / "table.json"


def rich_table(report: Mapping, which: str = "") -> Table:
    """Console table of the error statistics (same rows as report.md); ``which`` names the run."""
    table = Table(title=f"{_title(report)}{' ' + which if which else ''} vs reference")
    table.add_column("Error")
    for name, _ in TABLE_COLUMNS:
        table.add_column(name, justify="right")
    for row in _error_rows(report):
        table.add_row(*(_fmt(v) for v in row))
    drift = report.get("outage_horizontal_drift_rms_m")
    if report.get("outages"):
        shown = f"{_fmt(drift)} m" if drift is not None else missing(report, "outage_horizontal_drift_rms_m")
        table.caption = f"outage horizontal drift RMS {shown} over {len(report['outages'])} outages"
    else:
        table.caption = "outage horizontal drift RMS — (no outages)"
    return table


def best_column(table: dict) -> str | None:
    """The column that wins by :data:`CRITERION` (None when no column has the values)."""
    m = table["metrics"]
    scored = []
    for i, c in enumerate(table["columns"]):
        e, n = m["rms.position_enu_m.east"]["values"][c], m["rms.position_enu_m.north"]["values"][c]
        heading = m["rms.attitude_deg.heading"]["values"][c]
        if e is not None and n is not None:
            scored.append((math.hypot(e, n), math.inf if heading is None else heading, i, c))
    if not scored:
        return None
    h_min = min(s[0] for s in scored)
    return min((s for s in scored if s[0] - h_min <= TIE_M), key=lambda s: (s[1], s[2]))[3]
