"""Damaged data in a valid trial file (written by another tool, or edited): absurd reference
positions (a wrong unit), a reference time column in milliseconds, non-finite IMU increments. The
run works, says what it dropped or could not compare and keeps the rest, or refuses in one line."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest
import yaml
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


def _nan_imu(sample_trial, path, rows: slice):
    shutil.copy(sample_trial, path)
    with h5py.File(path, "a") as f:
        d = f["imu/dtheta"][()]
        d[rows] = np.nan
        f["imu/dtheta"][...] = d
    return path


def test_a_non_finite_imu_sample_is_dropped_with_a_warning(sample_trial, tmp_path):
    code, err, report = _process(_nan_imu(sample_trial, tmp_path / "n1.h5", slice(20000, 20001)), tmp_path / "out")
    assert code == 0
    assert "warning: imu: 1 samples with a non-finite increment dropped (first at t = 200.000 s)" in err
    assert report["imu"]["bridged_gaps"] >= 1 and report["health"]["verdict"] == "ok"


def test_non_finite_imu_samples_leaving_a_long_gap_are_refused_with_the_reason(sample_trial, tmp_path):
    code, err, _ = _process(_nan_imu(sample_trial, tmp_path / "n20.h5", slice(20000, 20020)), tmp_path / "out")
    assert code == 2 and err.count("\n") == 1
    assert "IMU gap of 0.210 s (left by 20 samples with a non-finite increment)" in err


def test_an_imu_increment_beyond_any_imus_range_is_dropped_with_a_warning(sample_trial, tmp_path):
    """A valid but absurd value (1e300 rad in one increment; a wrong unit gives the same) is dropped
    and said, not fed to the filter (before: "diverged: covariance lost positive definiteness")."""
    trial = tmp_path / "absurd.h5"
    shutil.copy(sample_trial, trial)
    with h5py.File(trial, "a") as f:
        d = f["imu/dtheta"][()]
        d[20000, 0] = 1e300
        f["imu/dtheta"][...] = d
    code, err, report = _process(trial, tmp_path / "out")
    assert code == 0 and report["health"]["verdict"] == "ok"
    assert "warning: imu: 1 samples with an increment beyond any IMU's range" in err
    assert "dropped (first at t = 200.000 s)" in err and report["imu"]["bridged_gaps"] >= 1


def test_what_decoding_text_sources_dropped_is_said_by_process_also_from_the_cache(sample_trial, tmp_path):
    """A run that converts its text sources itself carries convert's warning (a NaN line skipped),
    and again when the converted trial comes from the run folder's cache; a trial file carries none."""
    from insgnss_cli.config import load_config
    from insgnss_cli.pipeline.inputs import load_trial, source_warnings
    from insgnss_cli.simulate.kf_gins_writer import write_kf_gins_gnss, write_kf_gins_imu

    with h5py.File(sample_trial, "r") as f:
        imu, pos = ({k: v[()] for k, v in f[g].items()} for g in ("imu", "gnss/pos"))
    keep = imu["t"] < imu["t"][0] + 30.0
    write_kf_gins_imu(tmp_path / "imu.txt", imu["t"][keep], imu["dtheta"][keep], imu["dvel"][keep])
    lines = (tmp_path / "imu.txt").read_text().splitlines(True)
    fields = lines[1000].split()
    lines[1000] = " ".join([fields[0], "nan", *fields[2:]]) + "\n"
    (tmp_path / "imu.txt").write_text("".join(lines))
    write_kf_gins_gnss(tmp_path / "gnss.txt", pos["t"], pos["lat"], pos["lon"], pos["h"], pos["sigma_enu"])
    week = int(imu["t"][0] // 604800)
    cfg_path = tmp_path / "text.yaml"
    sources = {"imu_text": {"path": str(tmp_path / "imu.txt"), "format": "kf-gins"},
               "gnss_text": {"path": str(tmp_path / "gnss.txt"), "format": "kf-gins"}, "gps_week": week}
    cfg_path.write_text(yaml.safe_dump({"trial": sources, "output": {"dir": str(tmp_path / "out")}}))
    cfg, _ = load_config(cfg_path)
    for _ in range(2):  # converted, then from the cache
        said = source_warnings(cfg, load_trial(cfg))
        assert len(said) == 1 and "imu.txt: skipped non-finite value 1" in said[0]
    assert source_warnings(load_config(cfg_path, [f"trial={sample_trial}"])[0], load_trial(cfg)) == []
