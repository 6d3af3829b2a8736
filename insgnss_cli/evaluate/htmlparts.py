"""Building blocks of report.html: cells, tables and sections (rendered by templates/report.html.j2).

Numbers are written as report.md writes them (:func:`fmt_number`); a ``null`` cell says why
("— (no reference)"). A numeric cell keeps its value (``sort``) for the page's sortable tables.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from insgnss_cli.evaluate.reasons import NOT_AVAILABLE, reason_for


@dataclass
class Cell:
    text: str
    missing: bool = False  # a null value; ``text`` says why
    cls: str = ""  # extra CSS class: "num", "ok", "bad", "best"
    href: str | None = None
    sort: float | None = None  # the number a sortable table orders by


@dataclass
class TableData:
    header: list[str]
    rows: list[list[Cell]]
    caption: str = ""
    sortable: bool = False


@dataclass
class Section:
    id: str
    title: str
    tables: list[TableData] = field(default_factory=list)
    paragraphs: list[str] = field(default_factory=list)
    items: list[str] = field(default_factory=list)  # bullet list (warnings)
    pre: str | None = None  # preformatted text (config)
    verdict: str | None = None  # health badge
    collapsed: bool = False  # raw figures: a closed <details> the reader opens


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
    if numeric:
        return Cell(fmt_number(value, digits), cls="num", sort=float(value) if math.isfinite(value) else None)
    return Cell(fmt_number(value, digits))


def text_cell(text: str, cls: str = "") -> Cell:
    return Cell(text, cls=cls)


def flatten(obj: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """(dotted key, leaf value) of nested mappings; lists of numbers stay one value."""
    if isinstance(obj, Mapping):
        out: list[tuple[str, Any]] = []
        for k in sorted(obj, key=str):
            out += flatten(obj[k], f"{prefix}.{k}" if prefix else str(k))
        return out
    if isinstance(obj, list) and obj and all(isinstance(v, Mapping) for v in obj):
        return [(f"{prefix}[{i}]", json.dumps(v, sort_keys=True, default=str)) for i, v in enumerate(obj)]
    return [(prefix, obj)]


def kv_table(obj: Mapping | None, caption: str = "", reasons: Mapping | None = None) -> TableData | None:
    """Two-column table of a mapping's leaves."""
    if not obj:
        return None
    rows = []
    for key, value in flatten(obj):
        if key.endswith("_reason"):
            continue
        rows.append([text_cell(key), cell(value, reason_for(obj, key, reasons))])
    return TableData(["Field", "Value"], rows, caption)


def _entry_cell(entry: Mapping, key: str) -> Cell:
    if key not in entry:
        return Cell("")
    return cell(entry[key], entry.get(f"{key}_reason") or entry.get("reason") or entry.get("note"))


def columns_table(entries: Sequence[Mapping], columns: Sequence[tuple[str, str]], caption: str = "",
                  numbered: bool = True) -> TableData | None:
    """A table of a list of objects with chosen ``columns`` (key, human header); a null cell says
    the reason its object gives (``<key>_reason``, ``reason`` or ``note``)."""
    if not entries:
        return None
    cols = [(k, h) for k, h in columns if any(k in e for e in entries)]
    rows = [([Cell(str(i + 1), cls="num", sort=i + 1)] if numbered else []) + [_entry_cell(e, k) for k, _ in cols]
            for i, e in enumerate(entries)]
    return TableData((["#"] if numbered else []) + [h for _, h in cols], rows, caption)
