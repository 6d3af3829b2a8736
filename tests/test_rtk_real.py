"""The RTK engine on real rover–base pairs: GEONET 0759/3040 (3.3 km, L1+L2, 30 s) and the goGPS
yamatogawa u-blox rover (26 m, L1, 1 Hz); and the `insgnss rtk` command's bad-input handling."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from insgnss_cli.commands.rtk import rtk_config
from insgnss_cli.nav import earth
from insgnss_cli.pipeline.rtk import lc_columns, rtk_lc_columns, run_trial
from insgnss_cli.store import Trial
from tests.conftest import shared_file
from tests.rtk_trials import R_BASE_3040, R_STATIC_0759, rover_base_trial

R_MASTER_YAMATOGAWA = np.array([-3749943.5172, 3683398.2394, 3600629.5295])  # its RINEX header


def _geonet(dest: Path, edit_base=None, r_base=R_BASE_3040) -> Path:
    return rover_base_trial(dest, [shared_file("rinex-samples/geonet-0759/07590920.05o")],
                            shared_file("rinex-samples/geonet-3040/30400920.05o"), r_base,
                            [shared_file("rinex-samples/geonet-0759/07590920.05n")], edit_base)


@pytest.fixture(scope="module")
def geonet(tmp_path_factory) -> Path:
    return _geonet(tmp_path_factory.mktemp("rtk") / "geonet.h5")


def _enu_mm(r_e: np.ndarray, ref: np.ndarray) -> np.ndarray:
    lat, lon, _ = earth.ecef_to_geodetic(ref[None])
    return (r_e - ref) @ earth.C_e_l(lat, lon)[0].T * 1000.0


@pytest.fixture(scope="module")
def geonet_l1l2(geonet):
    return run_trial(Trial(geonet), rtk_config([]), "kinematic")


def test_geonet_kinematic_l1_l2(geonet_l1l2):
    res = geonet_l1l2
    st = res.columns["status"]
    fixed = st == 1
    assert fixed.sum() >= 119  # of 120: RTKLIB outputs 115 (it drops the 5 epochs with tags > 5 ms apart)
    rms = np.sqrt(np.mean(_enu_mm(res.r_e[fixed], R_STATIC_0759) ** 2, axis=0))
    assert rms[1] <= 5.0 and rms[2] <= 11.0, rms
    assert rms[0] <= 3.5, rms  # the 3 mm east target: the strict xfail test below (3.05 mm)
    # tags up to 9 ms apart: each receiver is modelled at its own tag; the epochs RTKLIB drops (> 5 ms) are fixed
    age = res.columns["age_s"]
    assert np.all(age < 0.011) and (age > 0.005).sum() >= 5 and np.all(st[age > 0.005] == 1)
    assert np.all(res.columns["ratio"][fixed] >= 3.0)
    # the σ's of a fixed epoch are mm-level and the errors are consistent with them (3D χ², 99.9 %)
    d = _enu_mm(res.r_e[fixed], R_STATIC_0759) / 1000.0
    sig = res.columns["sigma_enu"][fixed].astype(float)
    assert np.all(sig < 0.05)
    assert np.mean(np.sum((d / sig) ** 2, axis=1)) < 16.27


@pytest.mark.xfail(strict=True, reason="GEONET kinematic L1+L2 east RMS 3.05 mm against the 3 mm target "
                   "(RTKLIB 2.4.2 p13 on the same data and mask: 3.10 mm over its 114 fixed epochs)")
def test_geonet_kinematic_east_rms_target(geonet_l1l2):
    fixed = geonet_l1l2.columns["status"] == 1
    rms = np.sqrt(np.mean(_enu_mm(geonet_l1l2.r_e[fixed], R_STATIC_0759) ** 2, axis=0))
    assert rms[0] <= 3.0, rms


def test_geonet_kinematic_l1_only(geonet):
    res = run_trial(Trial(geonet), rtk_config(["rtk.frequencies=l1"]), "kinematic")
    fixed = res.columns["status"] == 1
    assert fixed.sum() >= 110
    rms = np.sqrt(np.mean(_enu_mm(res.r_e[fixed], R_STATIC_0759) ** 2, axis=0))
    assert np.all(rms <= [3.5, 5.5, 11.0]), rms  # no target given for L1; L1+L2's bounds, 0.5 mm slack
    assert np.all(res.columns["status"][~fixed] == 2)


def test_geonet_static(geonet):
    res = run_trial(Trial(geonet), rtk_config([]), "static")
    err = np.linalg.norm(_enu_mm(res.r_e[-1:], R_STATIC_0759))
    assert err <= 5.0, err  # within 5 mm of RTKLIB's static solution
    assert res.columns["status"][-1] == 1


def test_lc_columns_from_rtk(geonet, geonet_l1l2, tmp_path):
    m = lc_columns(geonet_l1l2.columns)
    assert len(m["t"]) == len(geonet_l1l2.columns["t"])
    r_e = np.asarray(earth.geodetic_to_ecef(m["lat"], m["lon"], m["h"])).reshape(-1, 3)
    np.testing.assert_allclose(r_e, geonet_l1l2.r_e, atol=1e-6)  # lat/lon/h → ECEF round trip
    assert np.all(np.isnan(m["v_enu"])) and m["sigma_enu"].shape == (len(m["t"]), 3)
    only_fixed = lc_columns(geonet_l1l2.columns, (1,))
    assert len(only_fixed["t"]) == 119
    # process with gnss.source: rtk reuses a stored /gnss/rtk of the same settings, else computes it
    cfg = rtk_config([])
    _, info = rtk_lc_columns(Trial(geonet), cfg)
    assert info["rtk"].startswith("computed") and info["rtk_fixed"] == 119
    out = tmp_path / "with_rtk.h5"
    assert _cli(geonet, "-o", out).returncode == 0
    cols, info = rtk_lc_columns(Trial(out), cfg)
    assert info["rtk"] == "trial /gnss/rtk"
    np.testing.assert_array_equal(cols["t"], m["t"])


def test_yamatogawa_fixed_agree_with_their_float():
    tr = rover_base_trial(Path(pytest.importorskip("tempfile").mkdtemp()) / "y.h5",
                          [shared_file("rinex-samples/gogps-yamatogawa/yamatogawa_rover.obs")],
                          shared_file("rinex-samples/gogps-yamatogawa/yamatogawa_master.obs"), R_MASTER_YAMATOGAWA,
                          [shared_file("rinex-samples/gogps-yamatogawa/yamatogawa_rover.nav")])
    res = run_trial(Trial(tr), rtk_config(["rtk.frequencies=l1"]), "kinematic")
    st = res.columns["status"]
    fixed = st == 1
    assert fixed.sum() + (st == 2).sum() == len(st) == 203
    assert fixed.any()
    d = res.r_e[fixed] - res.r_float_e[fixed]
    m2 = np.einsum("ei,eij,ej->e", d, np.linalg.inv(res.P_float_e[fixed]), d)
    assert np.all(m2 <= 14.16)  # no fixed epoch beyond 3σ (χ² 3 dof, 99.73 %) of its own float solution
    assert np.max(np.linalg.norm(d, axis=1)) < 0.5


# --- the command and its bad inputs ------------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "insgnss_cli", "rtk", *map(str, args)], capture_output=True,
                          text=True, timeout=120)


def _one_line_error(p: subprocess.CompletedProcess, *words: str) -> None:
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_cli_writes_group_pos_and_summary(geonet, tmp_path):
    out, pos = tmp_path / "o.h5", tmp_path / "o.pos"
    p = _cli(geonet, "-o", out, "--pos", pos)
    assert p.returncode == 0, p.stderr
    assert "fixed 119 (99.2%)" in p.stdout and "median ratio" in p.stdout and "slips found" in p.stdout
    with h5py.File(out) as f:
        st = f["gnss/rtk/status"][()]
        lat = f["gnss/rtk/lat"][()]
    lines = [x for x in pos.read_text().splitlines() if not x.startswith("%")]
    assert len(lines) == 120
    q = np.array([int(x.split()[5]) for x in lines])
    np.testing.assert_array_equal(q, st)
    np.testing.assert_allclose([float(x.split()[2]) for x in lines], np.degrees(lat), atol=1e-9)


def test_cli_unknown_key_and_mode(geonet):
    _one_line_error(_cli(geonet, "--set", "rtk.ratio=2"), "ratio")
    _one_line_error(_cli(geonet, "--mode", "fast"), "--mode")
    _one_line_error(_cli(geonet, "--set", "gnss.source=rtk"), "rtk.*")


def test_no_common_epoch(tmp_path):
    tr = _geonet(tmp_path / "t.h5", lambda o, e: ({**o, "t": o["t"] + 86400.0}, {**e, "t": e["t"] + 86400.0}))
    _one_line_error(_cli(tr, "-o", tmp_path / "o.h5"), "no common epoch", "base/epochs")


def test_base_position_100_m_off(tmp_path):
    tr = _geonet(tmp_path / "t.h5", r_base=R_BASE_3040 + np.array([60.0, -60.0, 57.0]))
    _one_line_error(_cli(tr, "-o", tmp_path / "o.h5"), "base position", "m from the base's own single-point")


def test_base_gap_beyond_age_limit(tmp_path):
    def gap(o, e):  # base epochs 40–59 (10 min) removed
        keep_ep = np.r_[0:40, 60:len(e["t"])]
        new_index = np.full(len(e["t"]), -1)
        new_index[keep_ep] = np.arange(len(keep_ep))
        rows = np.isin(o["epoch"], keep_ep)
        o = {k: v[rows] for k, v in o.items()}
        o["epoch"] = new_index[o["epoch"]].astype(o["epoch"].dtype)
        counts = np.bincount(o["epoch"], minlength=len(keep_ep))
        e = {"t": e["t"][keep_ep], "offset": np.concatenate(([0], np.cumsum(counts)[:-1])).astype(e["offset"].dtype),
             "count": counts.astype(e["count"].dtype)}
        return o, e

    tr = _geonet(tmp_path / "t.h5", gap)
    out = tmp_path / "o.h5"
    p = _cli(tr, "-o", out)
    assert p.returncode == 0, p.stderr
    assert "rover epochs without base observations within rtk.max_age_s" in p.stderr
    with h5py.File(out) as f:
        st = f["gnss/rtk/status"][()]
        t_r, t_b = f["gnss/epochs/t"][()], f["base/epochs/t"][()]
    # rover epochs farther than 30 s from every base epoch (40–58 or so: tags differ by ms): single, counted
    far = np.min(np.abs(t_r[:, None] - t_b[None, :]), axis=1) > 30.0
    assert 18 <= far.sum() <= 20
    np.testing.assert_array_equal(st == 5, far)
    assert f"single {far.sum()}" in p.stdout and f"{far.sum()} rover epochs without base" in p.stderr
    assert (st == 1).sum() >= 95


def test_signals_differ_between_rover_and_base(tmp_path):
    def l2c(o, e):
        o = dict(o)
        o["signal"] = np.where(o["signal"] == b"C2W", b"C2L", o["signal"]).astype(o["signal"].dtype)
        return o, e

    tr = _geonet(tmp_path / "t.h5", l2c)
    out = tmp_path / "o.h5"
    p = _cli(tr, "-o", out)
    assert p.returncode == 0, p.stderr
    assert "rover tracks C2W, base C2L" in p.stderr and "quarter" in p.stderr


def test_geonet_figures_are_the_same_from_our_rinex_export(geonet, geonet_l1l2, tmp_path):
    """`insgnss export --format rinex` of the trial, converted back with --base: the same fixes and
    positions (RINEX resolution: 1 mm code, 1e-3 cycle phase) as from GEONET's own files."""
    from insgnss_cli.commands.export_rinex import export_trial_rinex

    export_trial_rinex(geonet, tmp_path / "rnx")
    again = rover_base_trial(tmp_path / "again.h5", [tmp_path / "rnx" / "rover.obs"], tmp_path / "rnx" / "base.obs",
                             R_BASE_3040, [tmp_path / "rnx" / "nav.rnx"])
    res = run_trial(Trial(again), rtk_config([]), "kinematic")
    a, b = geonet_l1l2.columns, res.columns
    assert np.array_equal(a["status"], b["status"]) and int((b["status"] == 1).sum()) >= 119
    fixed = b["status"] == 1
    r_a = earth.geodetic_to_ecef(a["lat"][fixed], a["lon"][fixed], a["h"][fixed])
    r_b = earth.geodetic_to_ecef(b["lat"][fixed], b["lon"][fixed], b["h"][fixed])
    assert np.max(np.abs(r_a - r_b)) < 1e-3
