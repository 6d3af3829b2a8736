"""A forward-only run writes its solution as the filter makes the rows (estimation/loop.py ``rows``,
kernels.propagate returning when its rows are full): the same bits as the rows kept whole."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
import yaml

from insgnss_cli.estimation import loop
from insgnss_cli.schema import GROUPS, make_group
from insgnss_cli.store import GroupAppender, write_groups
from tests.solution_pins import ROOT, sample_trial

END_S = 120.0  # static alignment and the first manoeuvres of the sample drive: 2800 rows at 50 Hz


def _run(trial, out, kind: str, coupling: str, smooth: bool):
    from insgnss_cli.config import load_config
    from insgnss_cli.pipeline import run

    data = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
    data.update(trial=str(trial), processing={"end_s": END_S}, smoother={"enabled": smooth},
                output={"dir": str(out), "rate_hz": 50, "plots": False})
    data["filter"].update(kind=kind, coupling=coupling, states=15 if coupling == "lc" else 17)
    data["gnss"]["outages"] = [[80.0, 95.0]]
    path = out.parent / f"{out.name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    cfg, raw = load_config(path)
    return run(cfg, yaml.safe_dump(raw))


def _group(path, name):
    with h5py.File(path, "r") as f:
        return {k: (v[()], v.attrs.get("units")) for k, v in f[name].items() if isinstance(v, h5py.Dataset)}


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    return sample_trial(tmp_path_factory.mktemp("blocks"))


def _same(got: dict, want: dict) -> None:
    assert set(got) == set(want)
    for name, (a, units) in want.items():
        assert got[name][0].dtype == a.dtype and got[name][1] == units, name
        np.testing.assert_array_equal(got[name][0], a, err_msg=name)


@pytest.mark.parametrize("kind,coupling", [("ekf", "lc"), ("ukf", "tc")])
def test_rows_in_blocks_give_the_rows_in_one_block(trial, tmp_path, monkeypatch, kind, coupling):
    """/solution of a forward-only run in blocks of 97 rows (the kernel returns mid-step at each
    block boundary: inside GNSS intervals, the outage, the last stretch) equals bit for bit the same
    run with all rows in one block; the returned solution is the file's."""
    monkeypatch.setattr(loop, "ROW_BLOCK", 10**9)
    one = _run(trial, tmp_path / "one", kind, coupling, smooth=False)
    monkeypatch.setattr(loop, "ROW_BLOCK", 97)
    blocks = _run(trial, tmp_path / "blocks", kind, coupling, smooth=False)
    got = _group(blocks.out_dir / "solution.h5", "solution")
    assert len(got["t"][0]) > 20 * 97
    _same(got, _group(one.out_dir / "solution.h5", "solution"))
    assert set(blocks.solution) == set(got)
    for name, (a, _) in got.items():
        np.testing.assert_array_equal(blocks.solution[name], a, err_msg=name)


def test_rows_in_blocks_give_the_rows_kept_whole(trial, tmp_path, monkeypatch):
    """EKF LC (whose forward pass does not depend on the smoother being on): the forward-only
    /solution in blocks equals /forward of the smoothed run, converted from the rows kept whole."""
    whole = _run(trial, tmp_path / "whole", "ekf", "lc", smooth=True)
    monkeypatch.setattr(loop, "ROW_BLOCK", 97)
    blocks = _run(trial, tmp_path / "blocks", "ekf", "lc", smooth=False)
    _same(_group(blocks.out_dir / "solution.h5", "solution"), _group(whole.out_dir / "solution.h5", "forward"))


def test_appended_columns_equal_the_group_written_whole(tmp_path):
    rng = np.random.default_rng(1)
    n = 10_000
    cols = {"t": np.arange(n) * 0.02, "lat": rng.normal(size=n), "lon": rng.normal(size=n), "h": rng.normal(size=n),
            "v_enu": rng.normal(size=(n, 3)), "roll": rng.normal(size=n), "pitch": rng.normal(size=n),
            "heading": rng.normal(size=n), **{f"sigma_{b}": rng.random((n, 3)) for b in ("pos_enu", "v_enu", "rph")},
            "gyro_bias": rng.normal(size=(n, 3)), "accel_bias": rng.normal(size=(n, 3)),
            "accel_scale": rng.normal(size=(n, 6)).astype(np.float32)[:, 3:6],  # a strided view, as of the rows
            "n_sats": rng.integers(0, 12, n), "gnss_available": rng.random(n) > 0.1}
    with h5py.File(tmp_path / "whole.h5", "w") as f:
        write_groups(f, {"solution": make_group("solution", {}, **cols)})
    with h5py.File(tmp_path / "blocks.h5", "w") as f:
        rows = [k for k in cols if k not in ("n_sats", "gnss_available")]
        appender = GroupAppender(f, "solution")
        for a in range(0, n, 3000):
            appender.append({k: cols[k][a:a + 3000] for k in rows})
        with pytest.raises(KeyError, match="n_sats"):
            appender.close()
        appender.append({k: cols[k] for k in ("n_sats", "gnss_available")})
        assert appender.close() == n
        assert {len(ds) for ds in f["solution"].values()} == {n}  # grown by doubling, trimmed to the rows
        appender.append({"t": cols["t"][:5]})
        with pytest.raises(ValueError, match="different lengths"):
            appender.close()
    want, got = _group(tmp_path / "whole.h5", "solution"), _group(tmp_path / "blocks.h5", "solution")
    assert set(got) == set(want)
    for name, (a, units) in want.items():
        b = got[name][0][:n]  # t has 5 rows more
        assert b.dtype == a.dtype == np.dtype(GROUPS["solution"][name].dtype) and got[name][1] == units, name
        np.testing.assert_array_equal(b, a, err_msg=name)
