"""Tightly coupled EKF: H rows against finite differences, single-satellite geometry, clock steps,
TC versus LC-from-SPP on simulated drives with 2–3 satellite stretches, real OEMV pseudoranges."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, shared_file

from insgnss_cli.commands.spp import run_spp
from insgnss_cli.config import load_config
from insgnss_cli.convert import Sources, convert
from insgnss_cli.estimation.ekf import kalman_update
from insgnss_cli.estimation.measurements.tc import TcSettings, tc_epochs, tc_model
from insgnss_cli.estimation.states import layout
from insgnss_cli.evaluate.metrics import errors_vs_reference, outage_drift, rms
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss.ephemeris import nominal_gps_ephemeris
from insgnss_cli.gnss.spp import has_fix
from insgnss_cli.nav.earth import C_e_l, geodetic_to_ecef
from insgnss_cli.nav.frames import euler_to_q_b_e, quat_multiply, quat_to_dcm, rotvec_to_quat
from insgnss_cli.pipeline import run
from insgnss_cli.simulate.gnss import observations
from insgnss_cli.simulate.run import run_scenario
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.store import Trial
from insgnss_cli.yamlio import parse_model

T0 = 2300 * 604800.0 + 345600.0
SETTINGS = TcSettings(np.radians(5.0), 2.0, 0.1, False, 45.0, True, corr.KLOBUCHAR_DEFAULT_ALPHA,
                      corr.KLOBUCHAR_DEFAULT_BETA)


def _state():
    lat, lon = np.radians(45.0), np.radians(7.6)
    r = geodetic_to_ecef(lat, lon, 250.0)
    q = euler_to_q_b_e(np.radians(1.0), np.radians(-2.0), np.radians(30.0), lat, lon)
    v = quat_to_dcm(q) @ np.array([0.0, 12.0, 0.2])
    return np.concatenate((r, v, q))


def _epoch(nav):
    eph = nominal_gps_ephemeris(T0, 6, 5)
    sim = observations(eph, np.array([T0]), nav[None, 0:3], nav[None, 3:6], np.array([3000.0]), np.array([20.0]))
    return tc_epochs(sim.obs, sim.epochs, eph)[0]


@pytest.mark.parametrize("states", [17, 29])
def test_tc_H_rows_match_finite_differences(states):
    L = layout(states, "tc")
    nav, lever, omega = _state(), np.array([0.2, 0.4, 1.3]), np.array([0.01, -0.02, 0.2])
    ep = _epoch(nav)
    clock = np.array([3000.0, 20.0])
    z0, H, _, kinds = tc_model(nav, omega, clock, L, lever, ep, SETTINGS)
    assert sum(k.startswith("psr") for k in kinds) >= 6 and sum(k.startswith("dopp") for k in kinds) >= 6
    rng = np.random.default_rng(4)
    for block, eps in (("pos", 0.5), ("vel", 0.05), ("att", 2e-4), ("clk", 5.0), ("clk_drift", 0.5)):
        dx = np.zeros(L.n)
        dx[L[block]] = eps * rng.standard_normal(L[block].stop - L[block].start)
        est, clk = nav.copy(), clock.copy()
        est[0:3] += dx[L["pos"]]
        est[3:6] += dx[L["vel"]]
        est[6:10] = quat_multiply(rotvec_to_quat(dx[L["att"]]), nav[6:10])
        clk += dx[[L.offset("clk"), L.offset("clk_drift")]]
        z1 = tc_model(est, omega, clk, L, lever, ep, SETTINGS)[0]
        np.testing.assert_allclose(z1 - z0, H @ dx, atol=2e-3 * eps + 1e-6, err_msg=block)


def test_a_single_satellite_moves_the_position_only_along_its_line_of_sight():
    L = layout(17, "tc")
    nav = _state()
    ep = _epoch(nav)
    clock = np.array([3000.0, 20.0])
    z, H, R, kinds = tc_model(nav, np.zeros(3), clock, L, np.zeros(3), ep, SETTINGS)
    i = kinds.index(next(k for k in kinds if k.startswith("psr")))
    P = np.diag(np.r_[np.full(3, 25.0), np.full(3, 1.0), np.full(9, 1e-4), 100.0, 1.0])
    res = kalman_update(P, z[i : i + 1] + 10.0, H[i : i + 1], R[i : i + 1, i : i + 1], None)
    los = -H[i, L["pos"]]
    dpos = res.dx[L["pos"]]
    assert np.linalg.norm(np.cross(dpos, los)) < 1e-9 * np.linalg.norm(dpos) + 1e-12
    assert np.linalg.norm(dpos) > 0.1


# ---------------------------------------------------------------- simulated drives
CANYONS_SAMPLE = [(255, 275), (300, 320)]  # 2 and 3 satellites (sample_logs/scenario.yaml)
TC_SIGMAS = ["gnss.sigma_zenith_m=0.7", "gnss.doppler_sigma_m_s=0.05"]  # the simulated receiver's noise


def _run(config: Path, sets: list[str], out: Path):
    cfg, _ = load_config(config, sets + [f"output.dir={out}", "output.plots=false"])
    res = run(cfg)
    return res


def _window_errors(res, reference: dict, windows_rel: list[tuple[float, float]], t0: float):
    err = errors_vs_reference(res.solution, reference)
    inside = np.zeros(len(err.t), dtype=bool)
    for a, b in windows_rel:
        inside |= (err.t >= t0 + a) & (err.t < t0 + b)
    horiz = np.hypot(err.pos_enu[:, 0], err.pos_enu[:, 1])
    return float(np.sqrt(np.mean(horiz[inside] ** 2))), outage_drift(err, [(t0 + a, t0 + b) for a, b in windows_rel])


@pytest.fixture(scope="module")
def sample_tc_lc(tmp_path_factory):
    base = tmp_path_factory.mktemp("tc")
    demo = ROOT / "configs" / "demo.yaml"
    lc = _run(demo, ["filter.states=15", "gnss.source=spp", *TC_SIGMAS], base / "lc")
    tc = _run(demo, ["filter.coupling=tc", "filter.states=17", *TC_SIGMAS], base / "tc")
    tc29 = _run(demo, ["filter.coupling=tc", "filter.states=29", *TC_SIGMAS], base / "tc29")
    return lc, tc, tc29


def test_tc_beats_lc_from_spp_on_the_sample_overall_and_in_the_canyons(sample_tc_lc):
    lc, tc, _ = sample_tc_lc
    assert tc.report["rms"]["position_horizontal_m"] < lc.report["rms"]["position_horizontal_m"]
    trial = Trial(next((lc.out_dir / ".cache").glob("trial-*.h5")))
    ref, t0 = dict(trial["reference"].columns), float(trial["imu"]["t"][0])
    lc_canyon, _ = _window_errors(lc, ref, CANYONS_SAMPLE, t0)
    tc_canyon, _ = _window_errors(tc, ref, CANYONS_SAMPLE, t0)
    assert tc_canyon < lc_canyon, (tc_canyon, lc_canyon)


def test_tc_updates_through_two_and_three_satellites(sample_tc_lc):
    _, tc, _ = sample_tc_lc
    used = tc.solution["n_sats"]  # satellites in the last update before each output row
    assert set(np.unique(used[(used > 0) & (used < 4)]).tolist()) >= {2, 3}


def test_tc_absorbs_receiver_clock_steps(sample_tc_lc):
    _, tc, _ = sample_tc_lc
    assert tc.report["gnss"]["clock_steps_absorbed"] >= 1  # the sample's receiver steps its clock by 1 ms
    assert tc.report["update_counts"]["rejected"] == 0
    assert tc.report["rms"]["position_horizontal_m"] < 1.0


@pytest.mark.parametrize("block", ["position", "velocity", "attitude"])
def test_tc_29_states_is_consistent_on_the_sample(sample_tc_lc, block):
    _, _, tc29 = sample_tc_lc
    assert tc29.report["nees"][block]["fraction_within"] >= 0.9, tc29.report["nees"][block]


URBAN = {
    "seed": 31,
    "start": {"lat_deg": 45.07, "lon_deg": 7.69, "h_m": 240.0, "heading_deg": 80.0},
    "motion": [{"kind": "static", "duration_s": 60}] + [
        {"kind": "accelerate", "to_speed_m_s": 11, "duration_s": 8}, {"kind": "cruise", "duration_s": 25},
        {"kind": "turn", "rate_deg_s": 9, "duration_s": 10}, {"kind": "cruise", "duration_s": 25},
        {"kind": "turn", "rate_deg_s": -9, "duration_s": 10}, {"kind": "cruise", "duration_s": 15},
        {"kind": "stop", "duration_s": 5}, {"kind": "static", "duration_s": 5},
    ] * 6,
    "imu": {"rate_hz": 100, "preset": "adis16488"},
    "gnss": {"lever_arm_m": [0.0, 0.4, 1.3], "clock": {"ms_steps": True, "bias0_m": 140000.0},
             "errors": {"psr_sigma_m": 0.5, "multipath_sigma_m": 0.5, "multipath_tau_s": 1.0},
             "canyons": [{"start_s": s, "end_s": s + 25, "max_sats": n}
                         for s, n in ((150, 2), (260, 3), (380, 2), (500, 3), (620, 3), (700, 2))]},
}


def test_tc_beats_lc_on_a_longer_urban_drive(tmp_path):
    sc = parse_model(Scenario, URBAN, "urban")
    run_scenario(sc, tmp_path / "urban")
    trial = tmp_path / "urban" / "trial.h5"
    demo = ROOT / "configs" / "demo.yaml"
    lc = _run(demo, [f"trial={trial}", "filter.states=27", "gnss.source=spp", *TC_SIGMAS], tmp_path / "lc")
    tc = _run(demo, [f"trial={trial}", "filter.coupling=tc", "filter.states=29", *TC_SIGMAS], tmp_path / "tc")
    t = Trial(trial)
    ref, t0 = dict(t["reference"].columns), float(t["imu"]["t"][0])
    windows = [(c.start_s, c.end_s) for c in sc.gnss.canyons]
    lc_c, _ = _window_errors(lc, ref, windows, t0)
    tc_c, _ = _window_errors(tc, ref, windows, t0)
    assert tc_c < lc_c, (tc_c, lc_c)
    assert tc.report["rms"]["position_horizontal_m"] < lc.report["rms"]["position_horizontal_m"]
    assert tc.report["nees"]["position"]["fraction_within"] >= 0.9


# ---------------------------------------------------------------- real pseudoranges
def test_tc_on_real_oemv_pseudoranges_with_a_simulated_static_imu(tmp_path):
    """RANGECMP + RAWEPHEM of the static OEMV log, a simulated ADIS16488 at its BESTPOS and times."""
    log = shared_file("rtklib-novatel-raw/oemv_200911218.gps")
    sc = parse_model(Scenario, {
        "seed": 5, "start": {"lat_deg": 35.87299418486539, "lon_deg": 138.38966169772877, "h_m": 1003.89,
                             "gps_week": 1562, "sow_s": 515205.0},
        "motion": [{"kind": "static", "duration_s": 65}], "imu": {"rate_hz": 200},
        "outputs": {"adis": True, "trial": False}}, "oemv-static")
    run_scenario(sc, tmp_path / "sim")
    convert(Sources(novatel=[log], adis=tmp_path / "sim" / "imu.adis"), tmp_path / "trial.h5")
    cfg, _ = load_config(ROOT / "configs" / "demo.yaml", [
        f"trial={tmp_path / 'trial.h5'}", "reference=none", "filter.coupling=tc", "filter.states=17",
        "gnss.lever_arm_m=[0, 0, 0]", "alignment.static_span_s=10", "alignment.heading_deg=0",
        f"output.dir={tmp_path / 'out'}", "output.plots=false", "output.rate_hz=10"])
    sol = run(cfg).solution
    trial = Trial(tmp_path / "trial.h5")
    pos = trial["gnss/pos"]
    k = np.clip(np.searchsorted(sol["t"], pos["t"]), 0, len(sol["t"]) - 1)
    ok = np.abs(sol["t"][k] - pos["t"]) < 0.06
    d = geodetic_to_ecef(sol["lat"][k[ok]], sol["lon"][k[ok]], sol["h"][k[ok]]) - \
        geodetic_to_ecef(pos["lat"][ok], pos["lon"][ok], pos["h"][ok])
    enu = np.einsum("nij,nj->ni", C_e_l(pos["lat"][ok], pos["lon"][ok]), d)
    horiz_rms = float(np.sqrt(np.mean(enu[:, 0] ** 2 + enu[:, 1] ** 2)))
    assert ok.sum() > 30 and horiz_rms < 5.0, horiz_rms
    spp = run_spp(trial).columns
    fix = has_fix(spp["status"])
    j = np.clip(np.searchsorted(sol["t"], spp["t"][fix]), 0, len(sol["t"]) - 1)
    clock_diff = sol["clock_bias"][j] - spp["clock_bias_m"][fix]
    assert float(rms(clock_diff[:, None])[0]) < 5.0


def test_batched_prediction_equals_one_state_at_a_time():
    from insgnss_cli.estimation.measurements.tc import tc_innovations_batch

    L = layout(29, "tc")
    nav, lever, omega = _state(), np.array([0.2, 0.4, 1.3]), np.array([0.01, -0.02, 0.2])
    ep = _epoch(nav)
    rng = np.random.default_rng(8)
    navs = np.tile(nav, (5, 1))
    navs[1:, 0:6] += rng.normal(0, [3, 3, 3, 0.3, 0.3, 0.3], (4, 6))
    clocks = np.tile([3000.0, 20.0], (5, 1)) + rng.normal(0, [5, 0.5], (5, 2))
    Z = tc_innovations_batch(navs, omega, clocks, lever, ep, SETTINGS)
    for i in range(5):
        np.testing.assert_allclose(Z[i], tc_model(navs[i], omega, clocks[i], L, lever, ep, SETTINGS)[0], atol=1e-9)
