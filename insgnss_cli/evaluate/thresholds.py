"""The text form of a score threshold, ``metric.path[index] op number`` (``insgnss score``'s batch
file; report.html shows it in words): parsed without eval."""

from __future__ import annotations

import re

_THRESHOLD = re.compile(
    r"\s*(?P<path>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?:\[(?P<index>\d+)\])?"
    r"\s*(?P<op><=|>=|<|>)\s*(?P<limit>[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)\s*"
)


def split_threshold(text: str) -> tuple[str, int | None, str, float]:
    """(metric path, index or None, operator, limit); ValueError with the expected form otherwise."""
    m = _THRESHOLD.fullmatch(text)
    if m is None:
        raise ValueError(f"threshold {text!r} is not 'metric.path[index] <=|<|>=|> number'")
    return m["path"], int(m["index"]) if m["index"] is not None else None, m["op"], float(m["limit"])
