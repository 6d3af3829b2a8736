"""Shared fixtures: the real logs under ../shared/data, or $INSGNSS_SHARED_DATA (a git worktree elsewhere);
tests skip with a reason when absent."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# INSGNSS_SHARED_DATA: the folder when the checkout is not beside ../shared (a git worktree elsewhere)
SHARED_DATA = Path(os.environ.get("INSGNSS_SHARED_DATA") or (ROOT / ".." / "shared" / "data")).resolve()


def shared_file(rel: str) -> Path:
    """Path of a real log under ../shared/data, or skip the test when the folder is absent."""
    p = SHARED_DATA / rel
    if not p.exists():
        pytest.skip(f"real data not available: {p} (../shared/data is absent)")
    return p


def demo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The demo config's run folder (forward only), made once per test session and shared by the
    export and HTML report tests."""
    import subprocess
    import sys

    out = tmp_path_factory.getbasetemp() / "demo_run"
    if not (out / "report.json").is_file():
        cmd = [sys.executable, "-m", "insgnss_cli", "process", str(ROOT / "configs" / "demo.yaml"),
               "--set", f"output.dir={out}", "--set", "smoother.enabled=false"]
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        assert res.returncode in (0, 3), res.stderr
    return out


# what user-facing text (console, calibration.json) must not carry: a σ printed as None, a unit
# after "not observable", source-file or module names, car-only words (issue 28 item 6)
INTERNALS = (r"\bNone\b", r"not observable (s|deg|m)\b", r"\w\.py\b", r"pipeline", r"engine", r"lc_epochs")


def assert_no_internals(text: str) -> None:
    import re

    for leak in INTERNALS:
        m = re.search(leak, text)
        assert m is None, f"{leak!r} in: ...{text[max(0, m.start() - 200):m.end() + 100]}..."
    twice = [line for line in text.splitlines() if line.count("not observable") > 1]
    assert not twice, f"'not observable' twice in one line: {twice[0]}"


def write_config(path: Path, data: dict, sections: dict) -> Path:
    """``data`` with each of ``sections`` merged into its section (a mapping updated key by key, any
    other value replacing it), written as YAML to ``path``."""
    import yaml

    for key, value in sections.items():
        old = data.get(key)
        data[key] = {**old, **value} if isinstance(value, dict) and isinstance(old, dict) else value
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path

