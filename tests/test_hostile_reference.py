"""A damaged reference in a valid trial file: absurd positions (a wrong unit) and a time column in
milliseconds. The run works, says what it dropped or could not compare, and keeps the rest."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import ROOT, demo_run


@pytest.fixture(scope="module")
def sample_trial(tmp_path_factory) -> object:
    return next((demo_run(tmp_path_factory) / ".cache").glob("trial-*.h5"))


def _process(trial, out) -> tuple[int, str, dict]:
    cmd = [sys.executable, "-m", "insgnss_cli", "process", str(ROOT / "configs" / "demo.yaml"), "--set",
           f"trial={trial}", "--set", f"output.dir={out}", "--set", "output.plots=false",
           "--set", "smoother.enabled=false"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    assert "Traceback" not in res.stderr
    report = json.loads((out / "report.json").read_text()) if (out / "report.json").exists() else {}
    return res.returncode, res.stderr, report


def test_reference_positions_outside_the_physical_range_are_dropped_and_counted(sample_trial, tmp_path):
    trial = tmp_path / "lat.h5"
    shutil.copy(sample_trial, trial)
    with h5py.File(trial, "a") as f:
        lat = f["reference/lat"][()]
        n, bad = len(lat), np.arange(len(lat)) % 3 == 0
        lat[bad] = np.degrees(lat[bad])  # degrees where radians belong
        f["reference/lat"][...] = lat
    code, err, report = _process(trial, tmp_path / "out")
    assert code == 0
    line = f"{int(bad.sum())} of {n} epochs with a position outside the physical range"
    assert f"warning: reference: {line}" in err and any(line in w for w in report["warnings"])
    assert report["reference_available"] and report["evaluation"]["epochs_total"] <= n - int(bad.sum())
    assert report["rms"]["position_horizontal_m"] < 5.0  # the kept epochs are compared, the absurd ones are not


def test_reference_times_in_the_wrong_unit_are_said_not_silently_ignored(sample_trial, tmp_path):
    trial = tmp_path / "ms.h5"
    shutil.copy(sample_trial, trial)
    with h5py.File(trial, "a") as f:
        t = f["reference/t"][()]
        del f["reference/t"]
        f["reference/t"] = t * 1000.0  # milliseconds
    code, err, report = _process(trial, tmp_path / "out")
    assert code == 0 and not report["reference_available"]
    assert "warning: reference: no reference epoch inside the solution time span (reference 1" in err
    assert any("no error statistics" in w for w in report["warnings"])
