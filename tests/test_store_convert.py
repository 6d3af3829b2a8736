"""Trial store: exact round trip, deterministic conversion, atomic writes, provenance."""

from __future__ import annotations

import subprocess
import sys

import h5py
import numpy as np
import pytest
from conftest import shared_file

from insgnss_cli.commands.info import trial_summary
from insgnss_cli.convert import Sources, convert
from insgnss_cli.errors import InputError
from insgnss_cli.store import Trial, sha256_file, write_trial

OEMV = "rtklib-novatel-raw/oemv_200911218.gps"
BESTPOS = "novatel-oem7-driver-logs/bestpos.gps"


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda n, o: out.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset) else None)
    return out


def test_trial_round_trip_equals_written_groups(tmp_path):
    res = convert(Sources(novatel=[shared_file(OEMV), shared_file(BESTPOS)]), tmp_path / "t.h5")
    trial = Trial(tmp_path / "t.h5")
    assert set(trial.groups) == set(res.groups)
    for name, g in res.groups.items():
        assert trial[name].attrs == pytest.approx(g.attrs) or trial[name].attrs == g.attrs
        for col, arr in g.columns.items():
            np.testing.assert_array_equal(trial[name][col], arr, err_msg=f"{name}/{col}")
    assert trial.decode_report["novatel"]["messages"]["RANGECMP"]["decoded"] == 46
    with h5py.File(tmp_path / "t.h5", "r") as f:
        assert f["gnss/obs/psr"].attrs["units"] == "m"
        assert f["reference/v_enu"].attrs["frame"] == "enu"
        assert f.attrs["schema_version"] == 1


def test_conversion_is_deterministic_and_records_inputs(tmp_path):
    src = Sources(novatel=[shared_file(OEMV)])
    convert(src, tmp_path / "a.h5")
    convert(src, tmp_path / "b.h5")
    a, b = _datasets(tmp_path / "a.h5"), _datasets(tmp_path / "b.h5")
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    inputs = Trial(tmp_path / "a.h5").inputs
    assert inputs == [{"name": "oemv_200911218.gps", "size": 262144, "sha256": sha256_file(shared_file(OEMV))}]


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    import insgnss_cli.store as store

    def boom(f, groups):
        f.create_dataset("half", data=[1, 2, 3])
        raise RuntimeError("disk full")

    monkeypatch.setattr(store, "write_groups", boom)
    with pytest.raises(RuntimeError):
        write_trial(tmp_path / "t.h5", {}, {}, [])
    assert list(tmp_path.iterdir()) == []


def test_info_json_summary(tmp_path):
    convert(Sources(novatel=[shared_file(OEMV)]), tmp_path / "t.h5")
    s = trial_summary(Trial(tmp_path / "t.h5"))
    obs = s["groups"]["gnss/obs"]
    assert obs["n"] == 1380 and obs["satellites_per_epoch"] == {"min": 16, "median": 16.0, "max": 16}
    assert s["groups"]["gnss/epochs"]["rate_hz"] == pytest.approx(1.0)
    assert s["groups"]["gnss/pos"]["duration_s"] == pytest.approx(45.0)
    r = subprocess.run([sys.executable, "-m", "insgnss_cli", "info", str(tmp_path / "t.h5"), "--json"],
                       capture_output=True, text=True, check=True)
    assert '"satellites_per_epoch"' in r.stdout


@pytest.mark.parametrize("make", ["missing", "dir", "not_h5", "other_h5"])
def test_reading_a_bad_trial_is_an_input_error(tmp_path, make):
    p = tmp_path / "x.h5"
    if make == "dir":
        p.mkdir()
    elif make == "not_h5":
        p.write_bytes(b"not hdf5")
    elif make == "other_h5":
        with h5py.File(p, "w") as f:
            f["a"] = 1
    with pytest.raises(InputError):
        Trial(p)


def test_trial_reads_columns_on_use_and_a_thinned_group_row_for_row(tmp_path):
    """Opening a trial reads no column data (the checks' time columns are dropped again); a column
    is read when used; Trial.read(name, columns, step) gives exactly every step-th row."""
    convert(Sources(novatel=[shared_file(OEMV), shared_file(BESTPOS)]), tmp_path / "t.h5")
    full = _datasets(tmp_path / "t.h5")
    trial = Trial(tmp_path / "t.h5")
    pos = trial.groups["gnss/pos"]
    assert not pos._loaded and len(pos) == len(full["gnss/pos/t"])
    np.testing.assert_array_equal(pos["lat"], full["gnss/pos/lat"])
    assert set(pos._loaded) == {"lat"}
    for step in (1, 3):
        part = trial.read("gnss/pos", ["t", "sigma_enu", "no such column"], step)
        assert set(part) == {"t", "sigma_enu"}
        np.testing.assert_array_equal(part["sigma_enu"], full["gnss/pos/sigma_enu"][::step])
        np.testing.assert_array_equal(part["t"], full["gnss/pos/t"][::step])
