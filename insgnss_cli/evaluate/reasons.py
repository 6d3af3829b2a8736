"""Why a value of report.json is ``null``: the reason the report gives, else an inferred one.

Shared by report.md (:func:`insgnss_cli.evaluate.report.why_null`) and report.html, so both say the
same ("— (no reference)", "— (no reference attitude)", ...; docs/conventions.md).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

NOT_AVAILABLE = "not available"


def reason_for(report: Mapping, path: str, reasons: Mapping | None = None) -> str | None:
    """The reason report.json gives for the null at dotted ``path`` (longest matching prefix)."""
    table = dict(reasons or {})
    for key in ("reasons", "null_reasons"):
        if isinstance(report.get(key), Mapping):
            table.update(report[key])
    parts = path.split(".")
    for n in range(len(parts), 0, -1):
        hit = table.get(".".join(parts[:n]))
        if isinstance(hit, str):
            return hit
    node: Any = report
    for part in parts:
        if not isinstance(node, Mapping):
            break
        if isinstance(node.get(f"{part}_reason"), str):
            return node[f"{part}_reason"]
        if isinstance(node.get("reason"), str) and part not in node:
            return node["reason"]
        node = node.get(part)
    return None


def null_reason(report: Mapping, path: str, parent: Mapping | None = None) -> str:
    """Why ``path`` of ``report`` is null: its own reason, else an inferred one."""
    given = reason_for(report, path) or (reason_for(parent, path) if parent else None)
    if given:
        return given
    ref = report.get("reference_available", (parent or {}).get("reference_available"))
    head = path.split(".")[0]
    if head in ("rms", "max", "p95", "nees"):
        if ref is False:
            return "no reference"
        if "attitude" in path:
            return "no reference attitude"
        if "velocity" in path:
            return "no reference velocity"
        if head == "nees":
            return "no reference or no covariance"
    if path == "outage_horizontal_drift_rms_m":
        if not report.get("outages"):
            return "no GNSS outages in the run"
        return "no reference during the outages" if ref is not False else "no reference"
    if path.startswith("timing.realtime_factor"):
        return "wall time not measured"
    return NOT_AVAILABLE
