"""``insgnss export TRIAL.h5 --format rinex -o DIR``: RINEX 3.04 rover.obs, base.obs, nav.rnx.

Round trips are exact at RINEX resolution (F14.3: values compared as integer thousandths; D19.12
navigation to 12 digits), and two independent readers (georinex, gnss_lib_py) read our files
back to the trial's values.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_file
from test_hostile_inputs import check_stderr, run

from insgnss_cli.convert import Sources, convert
from insgnss_cli.decode.rinex import PRN_OFFSET, SYSTEM_TO_LETTER, read_rinex
from insgnss_cli.encode.rinex import write_rinex_obs
from insgnss_cli.schema import SYSTEMS, make_group
from insgnss_cli.store import Trial, write_trial

ROVER = "rinex-samples/geonet-0759/07590920.05"
BASE = "rinex-samples/geonet-3040/30400920.05"
BASE_XYZ = (-3978241.958, 3382840.234, 3649900.853)
TWTF = "rinex-samples/gnss-lib-py/TWTF00TWN_R_20232490000_01D_30S_MO.rnx"
VALUES = ("psr", "adr", "doppler", "cn0")


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Trial, Path]:
    d = tmp_path_factory.mktemp("rinex")
    convert(Sources(novatel=[shared_file(ROVER + "o"), shared_file(ROVER + "n")], base=[shared_file(BASE + "o")],
                    base_position=",".join(map(str, BASE_XYZ))), d / "rb.h5")
    from insgnss_cli.commands.export_rinex import export_trial_rinex

    summary = export_trial_rinex(d / "rb.h5", d / "out")
    assert summary["warnings"] == []
    return Trial(d / "rb.h5"), d / "out"


def _sorted(cols) -> dict[str, np.ndarray]:
    order = np.lexsort((cols["signal"], cols["prn"], cols["system"], cols["epoch"]))
    return {k: np.asarray(cols[k])[order] for k in ("epoch", "t", "system", "prn", "signal", "glo_freq", *VALUES,
                                                    "phase_lock", "parity_known")}


def _thousandths(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return np.where(np.isfinite(v), np.rint(np.nan_to_num(v) * 1000.0), np.nan)


def assert_same_at_rinex_resolution(trial_obs, read_obs) -> None:
    a, b = _sorted(trial_obs), _sorted(read_obs)
    assert len(a["prn"]) == len(b["prn"])
    for k in ("epoch", "system", "prn", "signal", "glo_freq"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_allclose(a["t"], b["t"], rtol=0, atol=1e-7)  # F11.7 seconds
    for k in VALUES:
        np.testing.assert_array_equal(_thousandths(a[k]), _thousandths(b[k]), err_msg=k)
    phase = np.isfinite(a["adr"])
    for k in ("phase_lock", "parity_known"):
        np.testing.assert_array_equal(a[k][phase], b[k][phase], err_msg=k)


@pytest.mark.parametrize(("group", "name"), [("gnss", "rover.obs"), ("base", "base.obs")])
def test_rinex_round_trip_rover_and_base(exported, group, name):
    trial, out = exported
    parts, rep = read_rinex(out / name)
    assert rep["version"] == 3.04 and rep.get("skipped", {}) == {}
    assert_same_at_rinex_resolution(trial[f"{group}/obs"], parts["gnss/obs"])
    np.testing.assert_array_equal(parts["gnss/epochs"]["count"], trial[f"{group}/epochs"]["count"])
    if group == "base":  # the header carries /base/position
        assert parts["gnss/epochs"].attrs["approx_position_xyz_m"] == list(BASE_XYZ)


def test_nav_round_trip(exported):
    trial, out = exported
    parts, rep = read_rinex(out / "nav.rnx")
    a, b = trial["gnss/ephemeris"], parts["gnss/ephemeris"]
    assert len(a) == len(b) == 162
    for k in ("prn", "iode", "iodc", "health", "week"):
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    for k in ("t_oe", "t_oc", "af0", "af1", "sqrt_a", "e", "m0", "omega0", "i0", "omega", "omega_dot", "idot",
              "delta_n", "crs", "crc", "cus", "cuc", "cis", "cic", "tgd"):
        np.testing.assert_allclose(b[k], a[k], rtol=1e-12, atol=1e-300, err_msg=k)
    assert parts["gnss/iono"].attrs["alpha"] == trial["gnss/iono"].attrs["alpha"]


def test_multi_gnss_round_trip(tmp_path):
    """TWTF (RINEX 3.04, GPS/GLONASS/Galileo/BeiDou/QZSS/SBAS, many signals): trial → RINEX → trial, exact."""
    convert(Sources(novatel=[shared_file(TWTF)]), tmp_path / "t.h5")
    trial = Trial(tmp_path / "t.h5")
    from insgnss_cli.commands.export_rinex import export_trial_rinex

    s = export_trial_rinex(tmp_path / "t.h5", tmp_path / "out")
    assert set(s["files"]) == {"rover.obs"}  # no navigation in the trial: no nav.rnx
    parts, _ = read_rinex(tmp_path / "out" / "rover.obs")
    assert len(np.unique(trial["gnss/obs"]["system"])) >= 5
    assert_same_at_rinex_resolution(trial["gnss/obs"], parts["gnss/obs"])


def test_ubx_trial_round_trip(tmp_path):
    """A u-blox RXM-RAWX trial (GPS, Galileo, BeiDou, SBAS; values not on the RINEX grid, lock and
    half-cycle flags) → RINEX → trial: every row, the values at RINEX resolution, the flags exact."""
    convert(Sources(novatel=[shared_file("rtklibexplorer-gnss-imu/walk_0827/gnss_1730.ubx")]), tmp_path / "u.h5")
    trial = Trial(tmp_path / "u.h5")
    from insgnss_cli.commands.export_rinex import export_trial_rinex

    s = export_trial_rinex(tmp_path / "u.h5", tmp_path / "out")
    assert s["warnings"] == [] and set(s["files"]) == {"rover.obs", "nav.rnx"}
    parts, _ = read_rinex(tmp_path / "out" / "rover.obs")
    assert len(parts["gnss/obs"]) == len(trial["gnss/obs"]) > 30_000
    assert_same_at_rinex_resolution(trial["gnss/obs"], parts["gnss/obs"])


def _sv(system: int, prn: int) -> str:
    c = SYSTEM_TO_LETTER[int(system)]
    return f"{c}{int(prn) - PRN_OFFSET.get(c, 0):02d}"


def test_georinex_reads_our_files(exported):
    gr = pytest.importorskip("georinex")
    trial, out = exported
    for group, name in (("gnss", "rover.obs"), ("base", "base.obs")):
        ds = gr.load(out / name)
        obs, ep = trial[f"{group}/obs"], trial[f"{group}/epochs"]
        assert ds.sizes["time"] == len(ep)
        n_checked = 0
        for sig, phase_type in ((b"C1C", "L1C"), (b"C2W", "L2W")):
            sel = np.asarray(obs["signal"]) == sig
            sv = [_sv(s, p) for s, p in zip(obs["system"][sel], obs["prn"][sel], strict=True)]
            e = np.asarray(obs["epoch"])[sel]
            code = ds[sig.decode()].values
            phase = ds[phase_type].values
            svs = list(ds.sv.values)
            j = np.array([svs.index(x) for x in sv])
            np.testing.assert_array_equal(_thousandths(code[e, j]), _thousandths(obs["psr"][sel]))
            np.testing.assert_array_equal(_thousandths(phase[e, j]), _thousandths(-np.asarray(obs["adr"])[sel]))
            n_checked += int(sel.sum())
        assert n_checked == len(obs)
        if group == "base":
            np.testing.assert_array_equal(ds.attrs["position"], BASE_XYZ)
    nav = gr.load(out / "nav.rnx")
    eph = trial["gnss/ephemeris"]
    for i in range(len(eph)):
        row = nav.sel(sv=_sv(eph["system"][i], eph["prn"][i]))
        k = int(np.flatnonzero(row["Toe"].values == eph["toe"][i])[0])
        for ours, theirs in (("sqrt_a", "sqrtA"), ("e", "Eccentricity"), ("m0", "M0"), ("af0", "SVclockBias")):
            assert row[theirs].values[k] == pytest.approx(eph[ours][i], rel=1e-12), (i, ours)


def test_gnss_lib_py_reads_our_files(exported):
    glp = pytest.importorskip("gnss_lib_py")
    trial, out = exported
    nd = glp.RinexObs(str(out / "base.obs"))
    obs = trial["base/obs"]
    ours = sorted(zip((np.asarray(obs["t"]) * 1000.0).round(0).tolist(),
                      [_sv(s, p) for s, p in zip(obs["system"], obs["prn"], strict=True)],
                      [bytes(s).decode()[1:] for s in obs["signal"]], _thousandths(obs["psr"]).tolist(),
                      strict=True))
    # gnss_lib_py converts RINEX epochs as UTC (TIME OF FIRST OBS says GPS): its times are ours + GPS−UTC (13 s)
    gps_ms = (np.asarray(nd["gps_millis"], dtype=float) - 13_000.0).round(0).tolist()
    theirs = sorted(zip(gps_ms, [str(x) for x in nd["gnss_sv_id"]], [str(x) for x in nd["observation_code"]],
                        _thousandths(nd["raw_pr_m"]).tolist(), strict=True))
    assert len(theirs) == len(ours)
    assert theirs == ours
    nav = glp.RinexNav(str(out / "nav.rnx"))
    assert len(nav) == len(trial["gnss/ephemeris"])


def test_long_header_comments_are_wrapped_not_cut(tmp_path):
    """Issue 25 defect 5: a COMMENT longer than 60 columns lost its end ("... GALILEO BEIDOU" without
    "GLONASS"); now it continues on further COMMENT lines."""
    text = "insgnss simulate, seed 123456, systems GPS QZSS SBAS GALILEO BEIDOU GLONASS (every signal)"
    obs = make_group("gnss/obs", {}, epoch=[0], t=[2250 * 604800.0], system=[SYSTEMS["GPS"]], prn=[3],
                     glo_freq=[0], signal=[b"C1C"], psr=[2.2e7], psr_std=[1.0], doppler=[math.nan],
                     adr=[math.nan], adr_std=[math.nan], cn0=[45.0], locktime=[1.0], status=[0],
                     phase_lock=[False], code_lock=[True], parity_known=[True], half_cycle_added=[False])
    ep = make_group("gnss/epochs", {}, t=[2250 * 604800.0], offset=[0], count=[1])
    write_rinex_obs(tmp_path / "x.obs", obs.columns, ep.columns, {"comments": [text, "short"]})
    lines = (tmp_path / "x.obs").read_text().splitlines()
    comments = [ln for ln in lines if ln[60:].strip() == "COMMENT"]
    assert all(len(ln[:60].rstrip()) <= 60 for ln in comments)
    assert " ".join(ln[:60].strip() for ln in comments) == text + " short"
    parts, _ = read_rinex(tmp_path / "x.obs")
    assert len(parts["gnss/obs"]) == 1


def test_bad_export_combinations(capsys, tmp_path, exported):
    trial, _ = exported
    code, _, err = run(capsys, "export", trial.path, "--format", "kml", "-o", tmp_path / "x.kml")
    assert code == 2 and "--format kml does not apply to a trial" in err
    check_stderr(err, code)
    from test_export import _columns, write_solution_file

    sol = write_solution_file(tmp_path / "run" / "solution.h5", _columns(5))
    code, _, err = run(capsys, "export", sol, "--format", "rinex", "-o", tmp_path / "r")
    assert code == 2 and "--format rinex does not apply to a solution" in err
    code, _, err = run(capsys, "export", sol.parent, "--format", "rinex", "-o", tmp_path / "r")
    assert code == 2 and "does not apply to a solution" in err
    (tmp_path / "file").write_text("x")
    code, _, err = run(capsys, "export", trial.path, "-o", tmp_path / "file")
    assert code == 2 and "not a directory" in err
    code, _, err = run(capsys, "export", trial.path, "--solution", "forward", "-o", tmp_path / "d")
    assert code == 2 and "--solution" in err
    imu_only = tmp_path / "imu.h5"
    imu = make_group("imu", {}, t=[1.0, 2.0], dtheta=np.zeros((2, 3)), dvel=np.zeros((2, 3)))
    write_trial(imu_only, {"imu": imu}, {}, [])
    code, _, err = run(capsys, "export", imu_only, "-o", tmp_path / "d2")
    assert code == 2 and "no GNSS observations" in err
    check_stderr(err, code)
    assert not (tmp_path / "d2").exists()


def test_export_cli_prints_files(capsys, tmp_path, exported):
    trial, _ = exported
    code, out, err = run(capsys, "export", trial.path, "-o", tmp_path / "d")
    assert code == 0, err
    assert "rover.obs (120 epochs" in out and "base.obs (120 epochs" in out and "nav.rnx (162 ephemerides)" in out
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["base.obs", "nav.rnx", "rover.obs"]
