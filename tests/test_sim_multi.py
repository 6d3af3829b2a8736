"""Multi-GNSS simulation (GPS + Galileo + BeiDou MEO/IGSO/GEO + GLONASS): the written NovAtel and
RINEX outputs decode to the simulated values, SPP of the RINEX round trip equals SPP of the
simulation's own tables, and error-free observations give the truth and the receiver's
inter-system biases to < 1 mm. (The committed GPS-only sample is checked in test_simulate.py.)"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from insgnss_cli.decode.channel_status import decode_channel_status
from insgnss_cli.decode.rinex import read_rinex
from insgnss_cli.errors import InputError
from insgnss_cli.gnss import glonass
from insgnss_cli.gnss.ephemeris import is_beidou_geo
from insgnss_cli.gnss.spp import STATUS_OK, SppConfig, has_fix, spp_batch
from insgnss_cli.gnss.spp_inputs import ISB_SYSTEMS
from insgnss_cli.schema import SYSTEMS
from insgnss_cli.simulate.run import antenna_track, run_scenario, satellites_per_epoch, simulate
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.store import Trial
from insgnss_cli.yamlio import load_model, parse_model

GPS, GLO, GAL, BDS = (SYSTEMS[k] for k in ("GPS", "GLONASS", "GALILEO", "BEIDOU"))
ISB = {"GALILEO": 3.0, "BEIDOU": -5.0, "GLONASS": 12.0}
ROOT = Path(__file__).resolve().parents[1]
# Wuhan (BeiDou GEOs and IGSOs in view); the GLONASS t_b changes 30 s into the drive (t_b + 15 min)
BASE = {
    "seed": 5,
    "start": {"lat_deg": 30.59, "lon_deg": 114.31, "h_m": 30.0, "heading_deg": 60.0, "sow_s": 405888.0},
    "motion": [
        {"kind": "static", "duration_s": 15},
        {"kind": "accelerate", "to_speed_m_s": 12, "duration_s": 8},
        {"kind": "turn", "rate_deg_s": 9, "duration_s": 10},
        {"kind": "cruise", "duration_s": 27},
    ],
    "imu": {"rate_hz": 50},
    "gnss": {"systems": ["GPS", "GALILEO", "BEIDOU", "GLONASS"], "isb_m": ISB, "lever_arm_m": [0.3, -0.5, 1.2],
             "canyons": [{"start_s": 40, "end_s": 50, "mask_deg": 45}],
             "clock": {"ms_steps": True, "bias0_m": 140000.0, "drift0_m_s": 200.0}},
}
ERROR_FREE = {"errors": {"iono": True, "tropo": True, "psr_sigma_m": 0, "doppler_sigma_m_s": 0, "adr_sigma_cycles": 0,
                         "multipath_sigma_m": 0},
              "clock": {"bias_noise_m_rt_s": 0, "drift_noise_m_s_rt_s": 0, "ms_steps": True, "bias0_m": 140000.0,
                        "drift0_m_s": 200.0}}


def _scenario(**gnss) -> Scenario:
    return parse_model(Scenario, {**BASE, "gnss": {**BASE["gnss"], **gnss}}, "test")


def _spp(obs, epochs, eph, geph, alpha, beta, **cfg):
    return spp_batch(obs, epochs, eph, alpha, beta, config=SppConfig(**cfg), glonass_eph=geph)


def _rounded(obs):
    """The observations at RINEX resolution (F14.3: 1 mm, 1e-3 Hz)."""
    return {**obs, "psr": np.round(obs["psr"], 3), "doppler": np.round(obs["doppler"], 3)}


def _read(run: Path):
    o, _ = read_rinex(run / "receiver.obs")
    n, _ = read_rinex(run / "receiver.nav")
    iono = n["gnss/iono"].attrs
    geph = n["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in n else None
    return (o["gnss/obs"].columns, o["gnss/epochs"].columns, n["gnss/ephemeris"].columns, geph,
            np.asarray(iono["alpha"]), np.asarray(iono["beta"]))


@pytest.fixture(scope="module")
def multi(tmp_path_factory):
    out = tmp_path_factory.mktemp("multi") / "run"
    sc = _scenario()
    summary = run_scenario(sc, out)
    return sc, out, summary, simulate(sc)  # deterministic: the same draws as the run


def test_outputs_and_novatel_round_trip(multi):
    sc, out, summary, sim = multi
    for name in ("receiver.gps", "receiver.obs", "receiver.nav", "span.gps", "imu.adis", "truth.h5", "trial.h5"):
        assert (out / name).stat().st_size > 0
    trial = Trial(out / "trial.h5")
    rep = trial.decode_report
    assert rep["novatel"]["rejected_frames"] == 0 and rep["novatel"]["unknown_bytes"] == 0
    assert "GPSEPHEM carries GPS only" in rep["simulated_ephemerides"]
    obs, mine = trial["gnss/obs"], sim.gnss.obs
    for col in ("system", "prn", "signal", "glo_freq", "psr"):  # RANGE: system/signal bits, GLONASS PRN − 37, k + 7
        np.testing.assert_array_equal(obs[col], mine[col], err_msg=col)
    np.testing.assert_allclose(obs["doppler"], mine["doppler"], rtol=1e-7)  # float32 field
    # BeiDou GEO rows are tracked as the D2 signal types (NovAtel B1I D2 = 4), decoded as C2I like D1
    geo = is_beidou_geo(obs["system"], obs["prn"])
    assert geo.any() and set(np.unique(obs["prn"][geo])) == {59, 60, 61}
    assert np.all((obs["status"][geo] >> 21) & 31 == 4)
    assert np.all(decode_channel_status(obs["status"][geo])["signal"] == b"C2I")
    # ephemerides: GPS from GPSEPHEM, Galileo/BeiDou and GLONASS (two t_b) written directly
    eph, geph = trial["gnss/ephemeris"], trial["gnss/glonass_ephemeris"]
    assert {int(s): int(n) for s, n in zip(*np.unique(eph["system"], return_counts=True), strict=True)} == \
        {GPS: 30, GAL: 24, BDS: 30}  # fmt: skip
    assert len(np.unique(geph["t_b"])) == 2 and len(geph["prn"]) == 48
    # every system in view at every epoch, GEO satellites nearly fixed in the sky
    n_ep = len(sim.gnss.epochs["t"])
    for s in (GPS, GAL, BDS, GLO):
        assert satellites_per_epoch(mine, n_ep, s).min() >= 1
    el = sim.gnss.extras["el"]
    for p in (59, 60, 61):
        rows = (mine["system"] == BDS) & (mine["prn"] == p)
        if rows.any():
            assert np.ptp(np.rad2deg(el[rows])) < 0.01
    assert set(summary["per_system"]) == {"GPS", "GALILEO", "BEIDOU", "GLONASS"}
    # trial SPP (NovAtel path + direct tables) = SPP of the simulation's own tables
    a, b = trial["gnss/iono"].attrs["alpha"], trial["gnss/iono"].attrs["beta"]
    r_trial = _spp(obs.columns, trial["gnss/epochs"].columns, eph.columns, geph.columns, a, b)
    r_sim = _spp(mine, sim.gnss.epochs, sim.eph, sim.glonass_eph, sim.alpha, sim.beta)
    assert np.abs(r_trial.r_e - r_sim.r_e).max() < 1e-4


def test_canyon_mask_hides_every_system_alike(multi):
    sc, _, _, sim = multi
    o, t_rel = sim.gnss.obs, sim.gnss.t_true - sim.truth.t[0]
    canyon = (t_rel >= 40) & (t_rel < 50)
    el = np.rad2deg(sim.gnss.extras["el"])
    assert el[canyon[o["epoch"]]].min() >= 45.0 and el[~canyon[o["epoch"]]].min() < 45.0
    n = len(t_rel)
    gps, all_ = satellites_per_epoch(o, n, GPS), satellites_per_epoch(o, n)
    assert gps[canyon].max() <= 4 and all_[canyon].min() >= 8


def test_rinex_round_trip_spp_equals_the_simulated_tables(multi):
    """Simulated drive → RINEX 3.04 writer → read_rinex → SPP = SPP of the trial's own tables."""
    sc, out, _, sim = multi
    obs, epochs, eph, geph, alpha, beta = _read(out)
    np.testing.assert_array_equal(obs["glo_freq"], sim.gnss.obs["glo_freq"])
    np.testing.assert_allclose(alpha, sim.alpha) and np.testing.assert_allclose(beta, sim.beta)
    r_rx = _spp(obs, epochs, eph, geph, alpha, beta)
    r_sim = _spp(sim.gnss.obs, sim.gnss.epochs, sim.eph, sim.glonass_eph, sim.alpha, sim.beta)
    r_res = _spp(_rounded(sim.gnss.obs), sim.gnss.epochs, sim.eph, sim.glonass_eph, sim.alpha, sim.beta)
    assert np.all(has_fix(r_rx.columns["status"]))
    np.testing.assert_array_equal(r_rx.columns["status"], r_res.columns["status"])
    d_res = np.abs(r_rx.r_e - r_res.r_e).max()  # same observations at RINEX resolution: nav D19.12 only
    d_isb_res = np.nanmax(np.abs(r_rx.isb_m - r_res.isb_m))
    d_v = np.abs(r_rx.v_e - r_res.v_e).max()
    # against the unrounded tables: + the ≤ 0.5 mm F14.3 rounding of every pseudorange, times the DOP
    e_raw = np.linalg.norm(r_rx.r_e - r_sim.r_e, axis=1)
    rms_raw, max_raw = np.sqrt(np.mean(e_raw**2)), e_raw.max()
    print(f"RINEX round trip: |dr| {d_res * 1e3:.4f} mm, |dISB| {d_isb_res * 1e3:.4f} mm, |dv| {d_v * 1e3:.5f} mm/s "
          f"(vs the tables at RINEX resolution); vs the unrounded tables 3D RMS {rms_raw * 1e3:.3f} mm, "
          f"max {max_raw * 1e3:.3f} mm")
    assert d_res < 1e-4 and d_isb_res < 1e-4 and d_v < 1e-5
    assert rms_raw < 1e-3 and max_raw < 5e-3


def test_gps_only_rinex_path_equals_the_novatel_path(tmp_path):
    sc = _scenario(systems=["GPS"], isb_m={})
    run_scenario(sc, tmp_path / "gps")
    trial = Trial(tmp_path / "gps" / "trial.h5")
    assert "gnss/glonass_ephemeris" not in trial
    obs, epochs, eph, geph, alpha, beta = _read(tmp_path / "gps")
    assert geph is None and set(np.unique(obs["system"])) == {GPS}
    r_rx = _spp(obs, epochs, eph, None, alpha, beta)
    t_obs = trial["gnss/obs"].columns
    r_nov = _spp(t_obs, trial["gnss/epochs"].columns, trial["gnss/ephemeris"].columns, None, alpha, beta)
    r_res = _spp(_rounded(t_obs), trial["gnss/epochs"].columns, trial["gnss/ephemeris"].columns, None, alpha, beta)
    fix = has_fix(r_nov.columns["status"])
    np.testing.assert_array_equal(has_fix(r_rx.columns["status"]), fix)
    d_res = np.abs(r_rx.r_e[fix] - r_res.r_e[fix]).max()
    e_raw = np.linalg.norm(r_rx.r_e[fix] - r_nov.r_e[fix], axis=1)
    rms_raw, max_raw = np.sqrt(np.mean(e_raw**2)), e_raw.max()
    print(f"GPS only, RINEX vs NovAtel: |dr| {d_res * 1e3:.4f} mm at RINEX resolution; raw 3D RMS "
          f"{rms_raw * 1e3:.3f} mm, max {max_raw * 1e3:.3f} mm")
    assert d_res < 1e-4
    assert rms_raw < 1e-3 and max_raw < 5e-3


def test_error_free_multi_gnss_gives_truth_and_isbs_to_1mm():
    """Klobuchar (f1/f)², Saastamoinen, group delays per signal, ISBs and 1 ms clock steps all
    modelled the same way as the SPP: every signal of every system gives the truth."""
    sigs = {"GPS": ["C1C", "C2W"], "GALILEO": ["C1C", "C5Q", "C7Q"], "BEIDOU": ["C2I", "C7I", "C6I"],
            "GLONASS": ["C1C", "C2C"]}
    sc = _scenario(signals=sigs, **ERROR_FREE)
    sim = simulate(sc)
    r_true, v_true = antenna_track(sim.truth, np.array(sc.gnss.lever_arm_m))(sim.gnss.t_true)
    isb_true = np.array([ISB.get(name, np.nan) for name in ("GLONASS", "GALILEO", "BEIDOU", "QZSS")])
    assert [SYSTEMS[k] for k in ("GLONASS", "GALILEO", "BEIDOU", "QZSS")] == list(ISB_SYSTEMS)
    worst = {}
    for k in range(3):  # the first, second, third signal of each system (systems with fewer: their last)
        choice = {SYSTEMS[s]: v[min(k, len(v) - 1)].encode() for s, v in sigs.items()}
        res = _spp(sim.gnss.obs, sim.gnss.epochs, sim.eph, sim.glonass_eph, sim.alpha, sim.beta, signals=choice)
        assert np.all(res.columns["status"] == STATUS_OK) and res.reference_system == GPS
        d_r = np.abs(res.r_e - r_true).max()
        d_isb = np.nanmax(np.abs(res.isb_m - isb_true)[:, :3])
        d_v = np.abs(res.v_e - v_true).max()
        d_clk = np.abs(res.columns["clock_bias_m"] - sim.gnss.clock_bias_m).max()
        worst[b"/".join(choice.values()).decode()] = (d_r, d_isb, d_v)
        assert d_r < 1e-3 and d_isb < 1e-3 and d_v < 1e-3 and d_clk < 1e-3, (choice, d_r, d_isb, d_v, d_clk)
        assert np.all(np.isfinite(res.isb_m[:, :3])) and np.all(np.isnan(res.isb_m[:, 3]))
    print("error-free SPP |dr| / |dISB| mm, |dv| mm/s: " + "; ".join(
        f"{k}: {a * 1e3:.3f} / {b * 1e3:.3f}, {c * 1e3:.4f}" for k, (a, b, c) in worst.items()))


def test_glonass_broadcast_rows_continue_one_orbit():
    """Consecutive t_b rows lie on one RK4-integrated orbit and clock: at the midpoint both agree."""
    sim = simulate(_scenario(**ERROR_FREE))
    g = sim.glonass_eph
    t_b = np.unique(g["t_b"])
    assert len(t_b) == 2 and t_b[1] - t_b[0] == 1800.0 and (t_b[0] - 18.0) % 1800.0 == 0.0  # UTC half hours
    mid = np.full(24, t_b[0] + 900.0)
    a = glonass.sat_state(g, np.flatnonzero(g["t_b"] == t_b[0]), mid)
    b = glonass.sat_state(g, np.flatnonzero(g["t_b"] == t_b[1]), mid)
    assert np.abs(a.r_e - b.r_e).max() < 1e-3 and np.abs(a.v_e - b.v_e).max() < 1e-6
    assert np.abs(a.clock_bias_s - b.clock_bias_s).max() * 299792458.0 < 1e-6
    assert sorted(set(zip(g["prn"].tolist(), g["glo_freq"].tolist(), strict=True)))[:4] == \
        [(1, 1), (2, -4), (3, 5), (4, 6)]  # fmt: skip


def test_multi_gnss_drive_scenario(tmp_path):
    """configs/scenarios/multi-gnss-drive.yaml: ~10 min; in the canyons GPS has 2–3 satellites, all four 8+."""
    sc = load_model(Scenario, ROOT / "configs" / "scenarios" / "multi-gnss-drive.yaml")
    assert sc.gnss.systems == ["GPS", "GALILEO", "BEIDOU", "GLONASS"] and sc.imu.rate_hz == 100
    assert sc.gnss.isb_m == ISB and sc.outputs.rinex
    sc.imu.rate_hz = 10  # the GNSS part is what is checked here
    sim = simulate(sc)
    assert 580 <= sim.truth.t[-1] - sim.truth.t[0] <= 620
    o, t_rel = sim.gnss.obs, sim.gnss.t_true - sim.truth.t[0]
    n = len(t_rel)
    gps, all_ = satellites_per_epoch(o, n, GPS), satellites_per_epoch(o, n)
    canyon = np.zeros(n, bool)
    for c in sc.gnss.canyons:
        canyon |= (t_rel >= c.start_s) & (t_rel < c.end_s)
    assert canyon.sum() >= 90
    assert 2 <= gps[canyon].min() and gps[canyon].max() <= 3, np.unique(gps[canyon])
    assert all_[canyon].min() >= 8 and gps[~canyon].min() >= 5
    assert np.all(has_fix(sim.spp["status"]))  # the 4-system fix never drops
    gps_only = spp_batch(o, sim.gnss.epochs, sim.eph, sim.alpha, sim.beta, SppConfig(systems=(GPS,)),
                         glonass_eph=sim.glonass_eph)
    assert not has_fix(gps_only.columns["status"][canyon]).any()


@pytest.mark.parametrize("bad, fragment", [
    ({"systems": ["GPS", "QZSS"]}, "systems"),
    ({"systems": []}, "at least one system"),
    ({"signals": {"BEIDOU": ["C1C"]}}, "BEIDOU: unknown signal"),
    ({"systems": ["GPS"], "signals": {"GALILEO": ["C1C"]}}, "not in systems"),
    ({"systems": ["GPS", "GLONASS"]}, "isb_m given for"),
    ({"canyons": [{"start_s": 1, "end_s": 2}]}, "max_sats or mask_deg"),
    ({"isb_m": {"GPS": 1.0}}, "isb_m"),
])
def test_bad_multi_gnss_keys_name_the_problem(bad, fragment):
    with pytest.raises(InputError, match=fragment):
        _scenario(**bad)
