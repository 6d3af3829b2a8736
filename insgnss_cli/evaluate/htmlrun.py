"""The page of a ``process`` run folder, in the order a navigation engineer reads it.

1. :func:`summary` — the first screen: what ran (filter, coupling, states, carrier mode, trial, its
   span in UTC and GPS week/seconds, config), the health verdict in words with its reasons, and
   the headline figures with units (horizontal/vertical RMS forward and smoothed, outage drift,
   NEES fractions, fix rate).
2. The interactive plots (templates/report.js, data from plotdata.json).
3. :func:`sections` — tables with human labels, grouped as errors (thesis Table 5.3 layout),
   consistency, measurements and sensor estimates; then the raw figures of report.json in
   collapsed sections (health figures, counters, timing, every other field).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from insgnss_cli.evaluate.htmlparts import (
    Cell,
    Section,
    TableData,
    cell,
    columns_table,
    fmt_number,
    kv_table,
    text_cell,
)
from insgnss_cli.evaluate.reasons import null_reason
from insgnss_cli.evaluate.report import TABLE_COLUMNS, TABLE_ROWS, carrier_rows, estimate_rows, report_value

# Rows of the error table: the report.md rows plus horizontal position and 3D velocity.
ERROR_ROWS = (*TABLE_ROWS, ("Horizontal position (m)", "position_horizontal_m"),
              ("3D velocity (m/s)", "velocity_3d_m_s"))
COUPLING = {"lc": "loosely coupled", "tc": "tightly coupled"}
INNOVATION_KINDS = {"pos_e": "GNSS position east", "pos_n": "GNSS position north", "pos_u": "GNSS position up",
                    "vel_e": "GNSS velocity east", "vel_n": "GNSS velocity north", "vel_u": "GNSS velocity up",
                    "psr": "Pseudorange", "dopp": "Doppler", "adr": "Carrier phase", "zupt": "Zero velocity",
                    "ddphase": "Double-differenced phase", "ddcode": "Double-differenced code",
                    "tdcp": "Time-differenced phase",
                    "nhc": "Non-holonomic"}
VERDICT_WORDS = {"ok": "Healthy", "degraded": "Degraded", "diverged": "Diverged: the solution cannot be trusted"}
UPDATE_LABELS = {"updates": "GNSS epochs with an update", "tested": "Epochs tested by the χ² gate",
                 "rejected": "Epochs rejected", "rows_rejected": "Measurement rows rejected",
                 "forced_after_streak": "Updates forced after a streak of rejections",
                 "ukf_cholesky_repairs": "UKF covariance repairs (Cholesky)",
                 "ukf_narrowed_draws": "UKF sigma-point sets narrowed"}
TIMING_LABELS = {"data_s": ("Data span", "s"), "wall_s": ("Run time", "s"), "loop_s": ("Filter loop", "s"),
                 "smoother_s": ("Smoother", "s"), "command_s": ("Whole command", "s"),
                 "realtime_factor": ("Real-time factor (run)", "×"),
                 "command_realtime_factor": ("Real-time factor (whole command)", "×"),
                 "threads": ("Threads", "")}
# top-level report.json keys a labelled section shows (the rest go to the collapsed "every other field")
SHOWN = {"filter", "rms", "max", "p95", "outages", "outage_horizontal_drift_rms_m", "timing", "nees", "evaluation",
         "innovations", "gating", "update_counts", "updates", "alignment", "gnss", "imu", "trial", "carrier",
         "reference_available", "smoothed", "health", "visibility_windows", "warnings", "reasons", "null_reasons",
         "estimated"}
RAD_S_TO_DEG_H = np.degrees(1.0) * 3600.0
MS2_TO_MG = 1.0 / 9.80665e-3


def _mapping(obj: Any) -> Mapping:
    return obj if isinstance(obj, Mapping) else {}


def filter_title(report: Mapping) -> str:
    """'EKF, loosely coupled, 15 states' (+ UKF parameters)."""
    f = _mapping(report.get("filter"))
    if not f:
        return "insgnss run"
    text = (f"{str(f.get('kind', '?')).upper()}, {COUPLING.get(str(f.get('coupling')), str(f.get('coupling')))}, "
            f"{f.get('states', '?')} states")
    ukf = _mapping(f.get("ukf"))
    if ukf:
        text += " (" + ", ".join(f"{k} {fmt_number(v, 3)}" for k, v in ukf.items()) + ")"
    return text


# ---------------------------------------------------------------------------------------------
# the first screen


@dataclass
class Figure:
    """A headline figure: ``label``, its value(s) with unit, and a note."""

    label: str
    values: list[tuple[str, str]]  # (which run, text)
    note: str = ""
    probe: str = ""
    compact: bool = False  # several numbers per line: a smaller type


@dataclass
class Summary:
    what: list[tuple[str, str]] = field(default_factory=list)  # (label, text)
    verdict: str = "unknown"  # ok | degraded | diverged | unknown
    verdict_text: str = ""
    reasons: list[str] = field(default_factory=list)
    figures: list[Figure] = field(default_factory=list)


def describe_time(t_gps: float) -> tuple[str, str]:
    """(UTC text, GPS week/seconds text) of a GPS time."""
    from insgnss_cli.timing import utc_of, week_seconds

    week, sow = week_seconds(float(t_gps))
    return f"{utc_of(t_gps):%Y-%m-%d %H:%M:%S} UTC", f"GPS week {int(week)}, {float(sow):.1f} s"


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 3600} h {s % 3600 // 60:02d} min" if s >= 3600 else f"{s // 60} min {s % 60:02d} s"


def _value(rep: Mapping | None, key: str, unit: str, digits: int = 3, parent: Mapping | None = None) -> str:
    if rep is None:
        return ""
    v = report_value(rep, key)
    if v is None:
        return f"— ({null_reason(rep, key, parent)})"
    return f"{v:.{digits}f} {unit}".rstrip()


def _runs(report: Mapping) -> list[tuple[str, Mapping, Mapping | None]]:
    """(name, report part, parent for reasons): the forward run, then the smoothed one when present."""
    sm = report.get("smoothed")
    return [("forward", report, None)] + ([("smoothed", sm, report)] if isinstance(sm, Mapping) else [])


def summary(report: Mapping, span: tuple[float, float] | None, trial: str | None, config: str | None) -> Summary:
    """The first screen of a process run (see the module docstring). ``span``: first and last
    epoch (GPS s); ``trial``: what the config names as the trial; ``config``: the config file."""
    s = Summary()
    f = _mapping(report.get("filter"))
    s.what.append(("Filter", filter_title(report)))
    consider = f.get("consider_states")
    if consider:
        s.what.append(("Consider states", ", ".join(map(str, consider)) + f" ({f.get('state_count', '?')} in P)"))
    carrier = _mapping(report.get("carrier"))
    if carrier.get("mode"):
        s.what.append(("Carrier phase", str(carrier["mode"])))
    gnss = _mapping(report.get("gnss"))
    if gnss.get("source"):
        s.what.append(("GNSS", f"{gnss['source']}: {gnss.get('used', '?')} of {gnss.get('epochs', '?')} epochs used"))
    if trial:
        s.what.append(("Trial", trial))
    if span is not None:
        (u0, g0), (u1, g1) = describe_time(span[0]), describe_time(span[1])
        s.what.append(("Span", f"{u0} → {u1[11:] if u0[:10] == u1[:10] else u1} ({_duration(span[1] - span[0])})"))
        s.what.append(("GPS time", f"{g0} → {g1.split(', ', 1)[1] if g0.split(',')[0] == g1.split(',')[0] else g1}"))
    s.what.append(("Config", config or "— (the file's path is not recorded in the run; its text is under "
                                        "'Config and provenance')"))
    timing = _mapping(report.get("timing"))
    if timing.get("data_s") and timing.get("wall_s"):
        rt = timing.get("realtime_factor")
        s.what.append(("Processing", f"{timing['data_s']:.0f} s of data in {timing['wall_s']:.1f} s"
                                     + (f" ({rt:.0f}× real time)" if rt else "")))
    health = _mapping(report.get("health"))
    s.verdict = str(health.get("verdict", "unknown"))
    s.verdict_text = VERDICT_WORDS.get(s.verdict, "No health verdict in report.json")
    s.reasons = [str(m) for m in health.get("messages") or []]
    if health and not s.reasons:
        s.reasons = _health_in_words(health)
    if report.get("reference_available") is False:
        s.reasons.append("No reference trajectory: error figures are not available.")
    s.figures = _figures(report)
    return s


def _health_in_words(health: Mapping) -> list[str]:
    """What an ``ok`` verdict rests on, in words."""
    out = []
    kinds = _mapping(health.get("kinds"))
    rms = [k["rms_normalized"] for k in kinds.values()
           if isinstance(k, Mapping) and k.get("rms_normalized") is not None]
    if rms:
        out.append(f"Innovations are {min(rms):.2f}–{max(rms):.2f} × their predicted σ (RMS, {len(rms)} kinds; "
                   f"1 is consistent).")
    rf, rows = health.get("rejected_fraction"), health.get("rows_tested")
    if rf is not None:
        out.append(f"{100 * rf:.1f} % of {rows} measurement rows rejected by the χ² gate.")
    sig = health.get("max_position_sigma_m")
    if sig is not None:
        out.append(f"Horizontal 1σ stayed below {sig:.2f} m while GNSS was available (99th percentile).")
    return out


def _figures(report: Mapping) -> list[Figure]:
    runs = _runs(report)
    figs = [
        Figure("Horizontal position RMS", [(n, _value(r, "rms.position_horizontal_m", "m", parent=p))
                                           for n, r, p in runs], probe="fig-horizontal"),
        Figure("Vertical position RMS", [(n, _value(r, "rms.position_enu_m.up", "m", parent=p)) for n, r, p in runs],
               probe="fig-vertical"),
        Figure("Heading RMS", [(n, _value(r, "rms.attitude_deg.heading", "deg", parent=p)) for n, r, p in runs]),
    ]
    outages = report.get("outages") or []
    if outages:
        worst = [o.get("max_horizontal_drift_m") for o in outages if isinstance(o, Mapping)]
        worst = [w for w in worst if w is not None]
        plural = "s" if len(outages) != 1 else ""
        note = f"RMS over {len(outages)} outage{plural}" + (f"; worst {max(worst):.2f} m" if worst else "")
        figs.append(Figure("Outage horizontal drift", [(n, _value(r, "outage_horizontal_drift_rms_m", "m", parent=p))
                                                       for n, r, p in runs], note, probe="fig-outage"))
    else:
        figs.append(Figure("Outage horizontal drift", [("", "no GNSS outages in the run")], probe="fig-outage"))
    nees = []
    for n, r, _ in runs:
        blocks = _mapping(r.get("nees"))
        parts = [f"{b[:3]} {100 * v['fraction_within']:.0f} %" for b in ("position", "velocity", "attitude")
                 if isinstance(v := blocks.get(b), Mapping) and v.get("fraction_within") is not None]
        nees.append((n, " · ".join(parts) if parts else "— (no reference or no covariance)"))
    figs.append(Figure("NEES within its 95 % interval", nees, "epochs inside the χ² interval; 95 % is consistent",
                       probe="fig-nees", compact=True))
    carrier = _mapping(report.get("carrier"))
    if carrier.get("mode"):
        fixed, flt = carrier.get("fixed_fraction"), carrier.get("float_fraction")
        text = f"{100 * fixed:.1f} % fixed" if fixed is not None else "— (not available)"
        if flt is not None:
            text += f", {100 * flt:.1f} % float"
        figs.append(Figure("Fix rate", [("", text)], probe="fig-fix"))
    return figs


# ---------------------------------------------------------------------------------------------
# the tables


def _error_section(report: Mapping) -> Section:
    runs = _runs(report)
    smoothed = len(runs) > 1
    header = ["Error"] + [f"{name.capitalize()} {col}" if smoothed else col for name, _, _ in runs
                          for col, _ in TABLE_COLUMNS]
    rows = []
    for label, path in ERROR_ROWS:
        row = [text_cell(label)]
        for _, rep, parent in runs:
            for _, stat in TABLE_COLUMNS:
                key = f"{stat}.{path}"
                row.append(cell(report_value(rep, key), null_reason(rep, key, parent)))
        rows.append(row)
    ev = _mapping(report.get("evaluation"))
    paras = []
    if ev:
        paras.append(f"Epochs compared with the reference: {ev.get('epochs', '—')} of {ev.get('epochs_total', '—')} "
                     f"(first {fmt_number(ev.get('skip_s', 0.0), 1)} s skipped).")
    if report.get("reference_available") is False:
        paras.append("No reference trajectory: the error statistics are not available.")
    caption = "Thesis Table 5.3 rows, then Up, 3D and horizontal; forward run" + (" and smoothed" if smoothed else "")
    sec = Section("errors", "Errors against the reference", [TableData(header, rows, caption)], paras)
    for name, rep, parent in runs:
        t = columns_table([o for o in rep.get("outages") or [] if isinstance(o, Mapping)],
                          (("start_s", "Start (s)"), ("end_s", "End (s)"),
                           ("max_horizontal_drift_m", "Max horizontal drift (m)"),
                           ("max_vertical_drift_m", "Max vertical drift (m)"), ("samples", "Reference epochs"),
                           ("note", "Note")), f"GNSS outages, {name} run")
        if t:
            sec.tables.append(t)
            key = "outage_horizontal_drift_rms_m"
            c = cell(rep.get(key), null_reason(rep, key, parent))
            sec.paragraphs.append(f"{name.capitalize()} run: outage horizontal drift RMS {c.text}"
                                  f"{'' if c.missing else ' m'}.")
    if not report.get("outages"):
        sec.paragraphs.append("No GNSS outages in the run.")
    return sec


def _nees_table(nees: Mapping | None, caption: str) -> TableData | None:
    if not nees:
        return None
    header = ["Block", "Degrees of freedom", "Epochs", "Mean NEES", "95 % bounds of the mean",
              "Fraction in the 95 % interval", "95 % interval"]
    rows = []
    for block, s in nees.items():
        if not isinstance(s, Mapping):
            continue
        reason = s.get("reason") or ("no reference or no covariance" if not s.get("epochs") else None)
        rows.append([text_cell(str(block).capitalize()), cell(s.get("dof")), cell(s.get("epochs")),
                     cell(s.get("mean"), reason), cell(s.get("mean_bounds"), reason),
                     cell(s.get("fraction_within"), reason), cell(s.get("interval"), reason)])
    return TableData(header, rows, caption) if rows else None


def _consistency_section(report: Mapping) -> Section:
    sec = Section("consistency", "Consistency")
    for name, rep, _ in _runs(report):
        t = _nees_table(_mapping(rep.get("nees")), f"NEES of the errors against the reference, {name} run")
        if t:
            sec.tables.append(t)
    inn = _mapping(report.get("innovations"))
    cols = (("count", "Rows"), ("accepted", "Accepted"), ("rejected", "Rejected"),
            ("accepted_fraction", "Accepted fraction"), ("mean_normalized", "Mean (σ)"),
            ("rms_normalized", "RMS (σ)"), ("rms_normalized_accepted", "RMS of accepted (σ)"))
    rows = [[text_cell(INNOVATION_KINDS.get(str(k), str(k)))] + [cell(s.get(c)) for c, _ in cols]
            for k, s in inn.items() if isinstance(s, Mapping)]
    if rows:
        sec.tables.append(TableData(["Measurement", *[h for _, h in cols]], rows, "Innovations, normalized by "
                                    "their predicted σ (≈ 0 mean and ≈ 1 RMS when consistent)"))
    if not sec.tables:
        sec.paragraphs.append("— (not available: no NEES or innovation statistics in report.json)")
    return sec


def _measurement_section(report: Mapping) -> Section:
    sec = Section("measurements", "Measurements")
    gnss = _mapping(report.get("gnss"))
    rows = []
    if gnss:
        for key, label in (("source", "Source"), ("epochs", "GNSS epochs in the trial"), ("used", "Epochs used"),
                           ("removed_by_outages", "Epochs removed by configured outages")):
            if key in gnss:
                rows.append([text_cell(label), cell(gnss[key])])
    counts = {**({"updates": report["updates"]} if "updates" in report else {}),
              **_mapping(report.get("update_counts"))}
    rows += [[text_cell(label), cell(counts[k])] for k, label in UPDATE_LABELS.items() if k in counts]
    imu = _mapping(report.get("imu"))
    if "rate_hz" in imu:
        rows.append([text_cell("IMU rate (Hz)"), cell(imu["rate_hz"], digits=2)])
    if "bridged_gaps" in imu:
        rows.append([text_cell("IMU gaps bridged"), cell(imu["bridged_gaps"])])
    if rows:
        sec.tables.append(TableData(["Item", "Value"], rows, "GNSS and IMU data used"))
    windows = [w for w in report.get("visibility_windows") or [] if isinstance(w, Mapping)]
    t = columns_table(windows, (("start_s", "Start (s)"), ("end_s", "End (s)"), ("max_satellites", "Max satellites"),
                                ("horizontal_rms_m", "Horizontal RMS (m)"),
                                ("horizontal_rms_smoothed_m", "Horizontal RMS, smoothed (m)")),
                      "Visibility cuts (satellites limited)")
    if t:
        sec.tables.append(t)
    if not sec.tables:
        sec.paragraphs.append("— (not available)")
    return sec


def _final_biases(solution: Mapping[str, np.ndarray] | None) -> list[list[Cell]]:
    rows = []
    for key, label, scale, unit in (("accel_bias", "Accelerometer bias at the end", MS2_TO_MG, "mg"),
                                    ("gyro_bias", "Gyro bias at the end", RAD_S_TO_DEG_H, "deg/h")):
        if solution is not None and key in solution and len(solution[key]):
            v = np.asarray(solution[key][-1], dtype=float) * scale
            rows.append([text_cell(f"{label} (x, y, z)"), text_cell(", ".join(f"{x:.3f}" for x in v), "num"),
                         text_cell(unit)])
    return rows


def _estimates_section(report: Mapping, solution: Mapping[str, np.ndarray] | None) -> Section:
    sec = Section("estimates", "Sensor and alignment estimates")
    al = _mapping(report.get("alignment"))
    rows = []
    for key, label, unit in (("mode", "Alignment", ""), ("roll_deg", "Initial roll", "deg"),
                             ("pitch_deg", "Initial pitch", "deg"), ("heading_deg", "Initial heading", "deg"),
                             ("heading_from", "Heading from", ""), ("static_span_s", "Static span used", "s")):
        if key in al:
            rows.append([text_cell(label), cell(al[key], digits=3), text_cell(unit)])
    if isinstance(al.get("gyro_bias_deg_h"), list):
        rows.append([text_cell("Gyro bias from the static span (x, y, z)"), cell(al["gyro_bias_deg_h"], digits=2),
                     text_cell("deg/h")])
    rows += _final_biases(solution)
    rows += [[text_cell(n), text_cell(v, "num"), text_cell(u)] for n, v, u in estimate_rows(report)]
    if rows:
        sec.tables.append(TableData(["Estimate", "Value", "Unit"], rows, "Alignment, IMU errors, estimated parameters"))
    for note in _mapping(report.get("estimated")).get("notes") or []:
        sec.paragraphs.append(str(note))
    if not sec.tables:
        sec.paragraphs.append("— (not available)")
    return sec


def _raw_sections(report: Mapping) -> list[Section]:
    """Every figure of report.json under its own key, in collapsed sections."""
    out = []
    health = _mapping(report.get("health"))
    if health:
        t = kv_table({k: v for k, v in health.items() if k not in ("verdict", "messages", "warnings")},
                     "Health figures and their limits (degraded, diverged)")
        out.append(Section("raw-health", "Health figures", [t] if t else [], collapsed=True))
    sec = Section("raw-counters", "Update and gating counters", collapsed=True)
    for key, caption in (("update_counts", "Update counts"), ("gating", "χ² gating, all innovation rows")):
        t = kv_table(_mapping(report.get(key)), caption)
        if t:
            sec.tables.append(t)
    if sec.tables:
        out.append(sec)
    timing = _mapping(report.get("timing"))
    rows = [[text_cell(TIMING_LABELS.get(k, (k, ""))[0]), cell(v, null_reason(report, f"timing.{k}")),
             text_cell(TIMING_LABELS.get(k, (k, ""))[1])] for k, v in timing.items()]
    sm = _mapping(report.get("smoothed"))
    if isinstance(sm.get("timing"), Mapping):
        rows += [[text_cell(f"smoothed.{k}"), cell(v), text_cell("")] for k, v in sm["timing"].items()]
    if rows:
        out.append(Section("timing", "Timing", [TableData(["Item", "Value", "Unit"], rows)], collapsed=True))
    details = Section("details", "Run details (report.json fields)", collapsed=True)
    for key, caption in (("filter", "filter"), ("alignment", "alignment"), ("gnss", "gnss"), ("imu", "imu"),
                         ("evaluation", "evaluation"), ("carrier", "carrier")):
        t = kv_table(_mapping(report.get(key)), caption)
        if t:
            details.tables.append(t)
    other = {k: v for k, v in report.items() if k not in SHOWN}
    t = kv_table(other, "Other fields of report.json")
    if t:
        details.tables.append(t)
    out.append(details)
    return out


def _carrier_section(report: Mapping) -> list[Section]:
    """gnss.carrier: fix rate, slips, re-fix after each outage, AR ratios (report.md's rows)."""
    rows = [[text_cell(k), text_cell(v)] for k, v in carrier_rows(report)]
    return [Section("carrier", "Carrier phase", [TableData(["", "Value"], rows)])] if rows else []


def sections(report: Mapping, solution: Mapping[str, np.ndarray] | None) -> list[Section]:
    """The tables after the plots (see the module docstring)."""
    return [_error_section(report), _consistency_section(report), _measurement_section(report),
            *_carrier_section(report), _estimates_section(report, solution), *_raw_sections(report)]


def collect_warnings(report: Mapping) -> list[str]:
    """Warnings of a run: report/health warnings, outage notes, missing reference, smoothed warnings."""
    out: list[str] = []
    for src in (report, _mapping(report.get("health")), _mapping(report.get("smoothed"))):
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
    return list(dict.fromkeys(out))


def trial_label(report: Mapping, config_text: str | None) -> str | None:
    """What the run's config names as its trial (a file, or the logs it was converted from), else
    the trial file the run read."""
    import yaml

    try:
        cfg = yaml.safe_load(config_text) if config_text else None
    except yaml.YAMLError:
        cfg = None
    trial = cfg.get("trial") if isinstance(cfg, Mapping) else None
    if isinstance(trial, str):
        return trial
    if isinstance(trial, Mapping):
        files = []
        for v in trial.values():
            if isinstance(v, str):
                files.append(v)
            elif isinstance(v, list):
                files += [str(x) for x in v]
            elif isinstance(v, Mapping) and v.get("path"):
                files.append(str(v["path"]))
        if files:
            return "converted from " + ", ".join(Path(f).name for f in files)
    return Path(str(report["trial"])).name if report.get("trial") else None
