"""Simulated base station, carrier phase for ambiguity resolution, cycle slips (RTK/PPK, issue 23).

The phases are checked against a model built here from the project's orbit code at the truth
positions and clocks: rover − base single differences minus that model are integers (the
between-receiver ambiguity) plus noise at the configured σ (χ²); the injected slips change
exactly those integers, by their size, at their epoch, and nothing else changes; the double-
differenced ionosphere grows with the baseline; the written files (trial.h5 /base, base.obs,
base.gps, truth.h5) carry the same data, gaps and flags.
"""

from __future__ import annotations

import copy

import h5py
import numpy as np
import pytest

from insgnss_cli.convert import Sources, decode_sources
from insgnss_cli.decode.rinex import read_rinex
from insgnss_cli.gnss import glonass
from insgnss_cli.gnss.ephemeris import C_LIGHT, light_time_geometry, select_ephemeris
from insgnss_cli.gnss.signals import carrier_frequencies_hz
from insgnss_cli.schema import SYSTEMS
from insgnss_cli.simulate.run import antenna_track, run_scenario, simulate
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.store import Trial
from insgnss_cli.yamlio import parse_model

GPS, GLO, GAL, BDS = (SYSTEMS[k] for k in ("GPS", "GLONASS", "GALILEO", "BEIDOU"))
SIGNALS = {"GPS": ["C1C", "C2S"], "GALILEO": ["C1C", "C5Q"], "BEIDOU": ["C2I", "C7I"], "GLONASS": ["C1C", "C2C"]}
ISB = {"GALILEO": 3.0, "BEIDOU": -5.0, "GLONASS": 12.0}
SCENARIO = {
    "seed": 11,
    "start": {"lat_deg": 45.07, "lon_deg": 7.69, "h_m": 240.0, "heading_deg": 15.0, "sow_s": 345600.0},
    "motion": [{"kind": "static", "duration_s": 20}, {"kind": "accelerate", "to_speed_m_s": 10, "duration_s": 10},
               {"kind": "turn", "rate_deg_s": 6, "duration_s": 15}, {"kind": "cruise", "duration_s": 135}],
    "imu": {"rate_hz": 20},
    "gnss": {"systems": ["GPS", "GALILEO", "BEIDOU", "GLONASS"], "signals": SIGNALS, "isb_m": ISB,
             "lever_arm_m": [0.0, 0.4, 1.3], "errors": {"phase_multipath_alpha": 0.0}},
    "base": {"offset_enu_km": [8.0, 6.0, 0.0], "errors": {"phase_multipath_alpha": 0.0}},
    "outputs": {"adis": False},
}  # fmt: skip


def _scenario(d: dict) -> Scenario:
    return parse_model(Scenario, d, "test")


def _with(**changes) -> dict:
    d = copy.deepcopy(SCENARIO)
    for path, value in changes.items():
        node = d
        keys = path.split("__")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return d


def _carrier_model_cycles(sim, g, antenna_at, isb: dict[int, float]) -> tuple[np.ndarray, np.ndarray]:
    """L (= −ADR) minus the carrier model at the truth (ρ − c·dt_SV + c·dt_r + ISB − I + T, in cycles),
    per row: the ambiguity + noise + multipath (+ the signal's satellite group delay, common to both
    receivers). Also λ per row."""
    o = g.obs
    ep = o["epoch"]
    t_true = g.t_true[ep]
    r, _ = antenna_at(t_true)
    rho, clk = np.empty(len(ep)), np.empty(len(ep))
    glo = o["system"] == GLO
    k = np.flatnonzero(~glo)
    idx, _ = select_ephemeris(sim.eph, o["system"][k], o["prn"][k], t_true[k], margin_s=np.inf)
    geo = light_time_geometry(sim.eph, idx, t_true[k], r[k])
    rho[k], clk[k] = geo.rho, geo.clock_bias_s
    k = np.flatnonzero(glo)
    idx, _ = glonass.select_glonass(sim.glonass_eph, o["prn"][k], g.epochs["t"][ep[k]], margin_s=np.inf)
    geo = glonass.light_time_geometry(sim.glonass_eph, idx, t_true[k], r[k])
    rho[k], clk[k] = geo.rho, geo.clock_bias_s
    lam = C_LIGHT / carrier_frequencies_hz(o["system"], o["signal"], o["glo_freq"])
    isb_row = np.array([isb.get(int(s), 0.0) for s in o["system"]])
    model_m = rho - C_LIGHT * clk + g.clock_bias_m[ep] + isb_row - g.extras["iono_m"] + g.extras["tropo_m"]
    return -o["adr"] - model_m / lam, lam


def _single_differences(sim, sc: Scenario):
    """Rover − base rows at the same time tag, satellite and signal: (rover rows, base rows, SD residual)."""
    rover = _carrier_model_cycles(sim, sim.gnss, antenna_track(sim.truth, np.asarray(sc.gnss.lever_arm_m)),
                                  {SYSTEMS[k]: v for k, v in sc.gnss.isb_m.items()})[0]
    r_b = sim.base.r_e
    base = _carrier_model_cycles(sim, sim.base.gnss, lambda t: (np.tile(r_b, (len(t), 1)), None), {})[0]

    def keys(g):
        o = g.obs
        return list(zip(np.round(g.epochs["t"][o["epoch"]] * 100).astype(np.int64).tolist(), o["system"].tolist(),
                        o["prn"].tolist(), o["signal"].tolist(), strict=True))

    at_base = {k: i for i, k in enumerate(keys(sim.base.gnss))}
    pairs = np.array([(i, at_base[k]) for i, k in enumerate(keys(sim.gnss)) if k in at_base])
    ir, ib = pairs[:, 0], pairs[:, 1]
    return ir, ib, rover[ir] - base[ib]


@pytest.fixture(scope="module")
def clean():
    """The scenario without slips or phase multipath (noise only)."""
    sc = _scenario(SCENARIO)
    return sc, simulate(sc)


def test_single_differences_are_integers_plus_noise_of_the_configured_sigma(clean):
    sc, sim = clean
    ir, ib, sd = _single_differences(sim, sc)
    assert len(sd) > 8000  # ~180 epochs x ~50 signals seen by both
    frac = sd - np.round(sd)
    # σ of L: adr_sigma_cycles / sin(el) per receiver (rover 0.01, base 0.005 cycles)
    s_r = sc.gnss.errors.adr_sigma_cycles / np.sin(np.maximum(sim.gnss.extras["el"][ir], np.deg2rad(1)))
    s_b = sc.base.errors.adr_sigma_cycles / np.sin(np.maximum(sim.base.gnss.extras["el"][ib], np.deg2rad(1)))
    chi2 = frac**2 / (s_r**2 + s_b**2)
    n = len(chi2)
    assert abs(chi2.mean() - 1.0) < 5 * np.sqrt(2.0 / n)  # χ²/n of n normal draws
    assert np.abs(frac).max() < 0.3  # never near a half cycle: the integer is unambiguous
    # the integer is constant along each arc (no slip was requested): one value per satellite-signal
    o = sim.gnss.obs
    key = o["system"][ir].astype(np.int64) * 10**6 + o["prn"][ir].astype(np.int64) * 10 + \
        (o["signal"][ir] == o["signal"][ir][0])  # fmt: skip
    n_int = np.round(sd)
    for k in np.unique(key):
        m = key == k
        arcs = np.unique(n_int[m])
        assert len(arcs) <= 2, (k, arcs)  # at most one re-acquisition on either receiver in 3 min


def test_double_differences_are_integers_plus_noise_and_the_atmosphere_left(clean):
    """DD (against each epoch's highest satellite of the system and signal; CDMA systems) of L minus the
    DD geometry, clocks removed by the differencing alone: an integer × λ plus the DD noise and the DD
    atmosphere the 10 km baseline leaves, to their predicted RMS."""
    sc, sim = clean
    ir, ib, sd = _single_differences(sim, sc)  # truth atmosphere removed
    o, r, b = sim.gnss.obs, sim.gnss.extras, sim.base.gnss.extras
    lam = C_LIGHT / carrier_frequencies_hz(o["system"][ir], o["signal"][ir], o["glo_freq"][ir])
    atm = (-(r["iono_m"][ir] - b["iono_m"][ib]) + (r["tropo_m"][ir] - b["tropo_m"][ib])) / lam
    var = (sc.gnss.errors.adr_sigma_cycles / np.sin(r["el"][ir])) ** 2 + \
        (sc.base.errors.adr_sigma_cycles / np.sin(b["el"][ib])) ** 2  # fmt: skip
    ep, sysc, sig, el = o["epoch"][ir], o["system"][ir], o["signal"][ir], r["el"][ir]
    frac_dd, atm_dd, var_dd, lam_dd = [], [], [], []
    cdma = sysc != GLO
    for key in np.unique(np.stack((ep[cdma], sysc[cdma], (sig[cdma] == sig[cdma][0]).astype(int)), axis=1), axis=0):
        m = np.flatnonzero((ep == key[0]) & (sysc == key[1]) & ((sig == sig[cdma][0]) == bool(key[2])))
        if len(m) < 2:
            continue
        ref, oth = m[np.argmax(el[m])], m[m != m[np.argmax(el[m])]]
        dd_raw = (sd[oth] + atm[oth]) - (sd[ref] + atm[ref])  # what a user's DD minus geometry gives
        frac_dd.append(dd_raw - np.round(dd_raw - (atm[oth] - atm[ref])))
        atm_dd.append(atm[oth] - atm[ref])
        var_dd.append(var[oth] + var[ref])
        lam_dd.append(lam[oth])
    frac_dd, atm_dd, var_dd, lam_dd = (np.concatenate(x) for x in (frac_dd, atm_dd, var_dd, lam_dd))
    assert len(frac_dd) > 4000
    noise = frac_dd - atm_dd  # integer removed: the DD noise alone
    chi2 = noise**2 / var_dd
    assert abs(chi2.mean() - 1.0) < 0.1  # DD rows share their reference: correlated, a looser bound
    rms_m = np.sqrt(np.mean((frac_dd * lam_dd) ** 2))
    predicted = np.sqrt(np.mean(var_dd * lam_dd**2) + np.mean((atm_dd * lam_dd) ** 2))
    assert rms_m == pytest.approx(predicted, rel=0.1)
    assert 0.005 < np.sqrt(np.mean((atm_dd * lam_dd) ** 2)) < 0.08  # the 10 km atmosphere: cm


def test_glonass_wavelengths_are_the_fdma_channels(clean):
    _, sim = clean
    o = sim.gnss.obs
    glo = np.flatnonzero(o["system"] == GLO)
    k = o["glo_freq"][glo].astype(float)
    lam = C_LIGHT / carrier_frequencies_hz(o["system"][glo], o["signal"][glo], o["glo_freq"][glo])
    f_expected = np.where(o["signal"][glo] == b"C1C", 1602e6 + 0.5625e6 * k, 1246e6 + 0.4375e6 * k)
    np.testing.assert_allclose(lam, C_LIGHT / f_expected, rtol=1e-12)
    assert len(np.unique(k)) >= 4  # several channels in view, so the check means something


def _dd_iono_rms_l1(sim) -> float:
    """RMS over epochs and satellites of the double-differenced L1 (C1C / B1I C2I) ionosphere of the
    truth, against the highest satellite of each system (GLONASS scaled to 1602 MHz)."""
    r, b = sim.gnss, sim.base.gnss
    out = []
    for g in (r, b):
        o = g.obs
        g.key = {(int(round(g.epochs["t"][e] * 100)), int(s), int(p)): i for i, (e, s, p, sig) in
                 enumerate(zip(o["epoch"], o["system"], o["prn"], o["signal"], strict=True))
                 if sig in (b"C1C", b"C2I")}  # fmt: skip
    common = sorted(set(r.key) & set(b.key))
    ir = np.array([r.key[k] for k in common])
    ib = np.array([b.key[k] for k in common])
    f = carrier_frequencies_hz(r.obs["system"][ir], r.obs["signal"][ir], r.obs["glo_freq"][ir])
    f_ref = np.where(r.obs["system"][ir] == GLO, 1602e6, f)
    sd = (r.extras["iono_m"][ir] - b.extras["iono_m"][ib]) * (f / f_ref) ** 2
    el = r.extras["el"][ir]
    t = np.array([k[0] for k in common])
    sysc = r.obs["system"][ir]
    for key in np.unique(t * 10 + sysc):
        m = np.flatnonzero(t * 10 + sysc == key)
        if len(m) < 2:
            continue
        ref = m[np.argmax(el[m])]
        out.extend(sd[m[m != ref]] - sd[ref])
    return float(np.sqrt(np.mean(np.square(out))))


def test_double_differenced_ionosphere_grows_with_the_baseline(clean):
    _, sim10 = clean
    sim1 = simulate(_scenario(_with(base__offset_enu_km=[0.8, 0.6, 0.0])))
    rms10, rms1 = _dd_iono_rms_l1(sim10), _dd_iono_rms_l1(sim1)
    assert 0.01 < rms10 < 0.06  # "a few cm" on L1 at 10 km
    assert rms1 < 0.006  # a few mm at 1 km
    assert 5 < rms10 / rms1 < 20  # roughly linear in the baseline


@pytest.fixture(scope="module")
def slipped(clean):
    """The same scenario with slips on four satellites (one per system), a half-cycle slip among them,
    and one slip on the base; phase multipath on."""
    sc0, sim0 = clean
    o = sim0.gnss.obs
    t0 = float(sim0.truth.t[0])
    chosen = {}
    for sysc, name in ((GPS, "GPS"), (GAL, "GALILEO"), (BDS, "BEIDOU"), (GLO, "GLONASS")):
        prns, counts = np.unique(o["prn"][o["system"] == sysc], return_counts=True)
        chosen[name] = int(prns[np.argmax(counts)])  # tracked all along
    slips = [{"t_s": 40.0, "system": "GPS", "prn": chosen["GPS"], "signal": "C1C", "cycles": 7},
             {"t_s": 41.0, "system": "GPS", "prn": chosen["GPS"], "signal": "C2S", "cycles": -3},
             {"t_s": 60.0, "system": "GALILEO", "prn": chosen["GALILEO"], "signal": "C5Q", "cycles": 2.5,
              "parity_unknown_s": 6},
             {"t_s": 80.5, "system": "BEIDOU", "prn": chosen["BEIDOU"], "signal": "C2I", "cycles": -1},
             {"t_s": 100.0, "system": "GLONASS", "prn": chosen["GLONASS"], "signal": "C2C", "cycles": 12}]
    base_slips = [{"t_s": 120.0, "system": "GPS", "prn": chosen["GPS"], "signal": "C1C", "cycles": 4}]
    d = _with(gnss__slips=slips, base__slips=base_slips, gnss__errors={"phase_multipath_alpha": 0.05},
              base__errors={"phase_multipath_alpha": 0.05})
    sc = _scenario(d)
    return sc, simulate(sc), sc0, sim0, t0


def test_every_slip_is_in_the_data_with_its_size_and_nothing_else_changes(slipped):
    sc, sim, sc0, sim0, t0 = slipped
    s = sim.gnss.slips
    assert len(s["t"]) == 5 and not sim.gnss.slips_not_injected
    np.testing.assert_array_equal(s["cycles"], [7, -3, 2.5, -1, 12])
    np.testing.assert_array_equal(s["half_cycle"], [False, False, True, False, False])
    # slip epochs: the first epoch at or after t_s (1 Hz epochs at whole seconds after t0)
    np.testing.assert_allclose(s["t"] - t0, [40, 41, 60, 81, 100])
    np.testing.assert_allclose(s["t_parity_known"][2] - t0, 66.0)
    o, o0 = sim.gnss.obs, sim0.gnss.obs
    for k in ("psr", "doppler", "epoch", "prn", "system"):
        np.testing.assert_array_equal(o[k], o0[k])
    # phase: the clean run's ADR minus the slips' steps, plus the (bounded) phase multipath
    expected_step = np.zeros(len(o["adr"]))
    t_row = sim.gnss.epochs["t"][o["epoch"]]
    for i in range(5):
        rows = (o["system"] == s["system"][i]) & (o["prn"] == s["prn"][i]) & (o["signal"] == s["signal"][i])
        expected_step[rows & (t_row >= s["t"][i])] -= s["cycles"][i]
        if s["half_cycle"][i]:
            expected_step[rows & (t_row >= s["t_parity_known"][i])] -= 0.5
            unknown = rows & (t_row >= s["t"][i]) & (t_row < s["t_parity_known"][i])
            assert not o["parity_known"][unknown].any() and o["parity_known"][rows & ~unknown].all()
            assert o["half_cycle_added"][rows].sum() == (rows & (t_row >= s["t_parity_known"][i])).sum()
            assert np.all((o["status"][unknown] >> 11) & 1 == 0) and np.all((o["status"][rows] >> 28)[~unknown[rows]]
                                                                            [t_row[rows][~unknown[rows]] > s["t"][i]]
                                                                            & 1 == 1)
        # lock time restarts at the slip epoch
        first = np.flatnonzero(rows & (t_row == s["t"][i]))
        assert len(first) == 1 and o["locktime"][first[0]] == 0.0
    mp = o0["adr"] + expected_step - o["adr"]  # = the phase multipath (cycles of L)
    lam = C_LIGHT / carrier_frequencies_hz(o["system"], o["signal"], o["glo_freq"])
    sin_el = np.sin(np.maximum(sim.gnss.extras["el"], np.deg2rad(1)))
    bound = np.arcsin(np.minimum(0.05 / sin_el, 0.9)) / (2 * np.pi)
    assert np.all(np.abs(mp) <= bound + 1e-7)  # ADR ~1e8 cycles: float64 resolution ~1e-8
    assert np.all(np.abs(mp) * lam < lam / 4)
    assert 0.001 < np.sqrt(np.mean((mp * lam) ** 2)) < 0.01  # mm-level phase multipath
    assert not o["half_cycle_added"][~np.isin(o["prn"], s["prn"][2]) | (o["system"] != GAL)].any()
    # the base's slip
    b = sim.base.gnss.slips
    assert len(b["t"]) == 1 and b["cycles"][0] == 4 and b["t"][0] - t0 == 120.0


def test_random_slips_are_recorded_as_injected():
    d = _with(gnss__random_slips={"rate_per_h": 60.0, "half_cycle_fraction": 0.3, "max_cycles": 5})
    d["motion"] = [{"kind": "static", "duration_s": 60}]
    d["gnss"]["systems"], d["gnss"]["signals"] = ["GPS"], ["C1C"]
    d["gnss"]["isb_m"] = {}
    d.pop("base")
    sc = _scenario(d)
    sim = simulate(sc)
    s = sim.gnss.slips
    n_sats = len(np.unique(sim.gnss.obs["prn"]))
    assert 1 <= len(s["t"]) <= 4 * n_sats  # Poisson: 60/h over 1 min ≈ 1 per satellite
    assert np.all(np.abs(s["cycles"]) <= 5) and np.all(s["cycles"] != 0)
    np.testing.assert_array_equal(s["half_cycle"], (2 * s["cycles"]) % 2 == 1)
    o = sim.gnss.obs
    t_row = sim.gnss.epochs["t"][o["epoch"]]
    for t, p in zip(s["t"], s["prn"], strict=True):
        row = np.flatnonzero((o["prn"] == p) & (t_row == t))
        assert len(row) == 1 and o["locktime"][row[0]] == 0.0


@pytest.fixture(scope="module")
def written(slipped, tmp_path_factory):
    sc, sim, *_ = slipped
    d = sc.model_dump(mode="json")
    d["base"]["gaps"] = [[90.0, 100.0]]
    sc = _scenario(d)
    out = tmp_path_factory.mktemp("base") / "run"
    summary = run_scenario(sc, out)
    return sc, out, summary, simulate(sc)


def test_trial_base_groups_and_gaps(written):
    sc, out, summary, sim = written
    t0 = float(sim.truth.t[0])
    trial = Trial(out / "trial.h5")
    b_obs, b_ep = trial["base/obs"], trial["base/epochs"]
    g = sim.base.gnss
    np.testing.assert_allclose(b_ep["t"], g.epochs["t"], atol=1e-6)
    np.testing.assert_allclose(b_obs["psr"], g.obs["psr"], atol=1e-3)
    np.testing.assert_allclose(b_obs["adr"], g.obs["adr"], atol=1 / 256)
    np.testing.assert_array_equal(b_obs["prn"], g.obs["prn"])
    pos = trial["base/position"]
    np.testing.assert_allclose(pos["r_e"][0], sim.base.r_e, atol=1e-6)
    assert pos["sigma_m"][0] == 0.0 and pos.attrs["source"] == "given"
    assert summary["base"]["baseline_km"] == pytest.approx(10.0, abs=1e-6)
    # the gap: no base epochs inside, every satellite re-acquired after it
    rel = b_ep["t"] - t0
    assert not np.any((rel >= 90.0 - 1e-3) & (rel < 100.0 - 1e-3))
    assert np.any(np.isclose(rel, 89.0, atol=1e-3)) and np.any(np.isclose(rel, 100.0, atol=1e-3))
    after = np.flatnonzero(np.isclose(rel, 100.0, atol=1e-3))[0]
    rows = slice(b_ep["offset"][after], b_ep["offset"][after] + b_ep["count"][after])
    assert np.all(b_obs["locktime"][rows] == 0.0)
    with h5py.File(out / "truth.h5") as f:
        np.testing.assert_allclose(f["truth/base_position/r_e"][0], sim.base.r_e)
        slips = {k: f["truth/slips"][k][()] for k in f["truth/slips"]}
    assert list(slips["receiver"]) == [b"rover"] * 5 + [b"base"]
    np.testing.assert_array_equal(slips["cycles"], [7, -3, 2.5, -1, 12, 4])
    # the rover's trial decodes the half-cycle flags from RANGE
    r_obs = trial["gnss/obs"]
    np.testing.assert_array_equal(r_obs["parity_known"], sim.gnss.obs["parity_known"])
    np.testing.assert_array_equal(r_obs["half_cycle_added"], sim.gnss.obs["half_cycle_added"])


def test_rinex_lli_marks_slips_and_half_cycles(written):
    sc, out, summary, sim = written
    for name, g in (("receiver.obs", sim.gnss), ("base.obs", sim.base.gnss)):
        obs = read_rinex(out / name)[0]["gnss/obs"].columns
        ep = read_rinex(out / name)[0]["gnss/epochs"].columns
        t_row = ep["t"][obs["epoch"]]
        slip_rows = np.zeros(len(obs["prn"]), dtype=bool)
        for t, sy, p, sig in zip(g.slips["t"], g.slips["system"], g.slips["prn"], g.slips["signal"], strict=True):
            hit = (obs["system"] == sy) & (obs["prn"] == p) & (obs["signal"] == sig) & (np.abs(t_row - t) < 1e-6)
            assert hit.sum() == 1
            slip_rows |= hit
        # LLI bit 0 (read back as phase_lock False) at every slip and at re-acquisitions, nowhere else
        o = g.obs
        lock_restart = o["locktime"] == 0.0
        first_of_file = np.zeros(len(o["prn"]), dtype=bool)
        seen = set()
        for i, k in enumerate(zip(o["system"], o["prn"], o["signal"], strict=True)):
            first_of_file[i] = k not in seen
            seen.add(k)
        np.testing.assert_array_equal(~obs["phase_lock"], lock_restart & ~first_of_file)
        assert np.all(~obs["phase_lock"][slip_rows])
        np.testing.assert_array_equal(obs["parity_known"], o["parity_known"])  # LLI bit 1
    assert (~read_rinex(out / "receiver.obs")[0]["gnss/obs"].columns["parity_known"]).sum() == 6  # 6 s unknown


def test_base_log_decodes_like_the_rover_log(written):
    sc, out, summary, sim = written
    groups = decode_sources(Sources(novatel=[out / "base.gps"])).groups
    assert "gnss/ephemeris" in groups and len(groups["gnss/obs"]) == len(sim.base.gnss.obs["prn"])


@pytest.mark.parametrize("bad, fragment", [
    ({"base": {"offset_enu_km": [1, 2, 0], "lat_deg": 45.0, "lon_deg": 7.0, "h_m": 0.0}}, "exactly one of"),
    ({"base": {"lat_deg": 45.0}}, "go together"),
    ({"base": {"offset_enu_km": [1, 2, 0], "gaps": [[20, 10]]}}, "ends before it starts"),
    ({"gnss": {"slips": [{"t_s": 5, "prn": 3, "cycles": 0.3}]}}, "half number of cycles"),
    ({"gnss": {"slips": [{"t_s": 5, "prn": 3, "signal": "C5Q", "cycles": 1}]}}, "not simulated"),
    ({"gnss": {"slips": [{"t_s": 5, "system": "GALILEO", "prn": 3, "cycles": 1}]}}, "not in gnss.systems"),
])  # fmt: skip
def test_bad_base_and_slip_keys_name_the_problem(bad, fragment):
    from insgnss_cli.errors import InputError

    d = {"start": SCENARIO["start"], "motion": SCENARIO["motion"], **bad}
    with pytest.raises(InputError, match=fragment):
        parse_model(Scenario, d, "test")


def _load(name: str) -> Scenario:
    from pathlib import Path

    from insgnss_cli.yamlio import load_model

    return load_model(Scenario, Path(__file__).resolve().parents[1] / "configs" / "scenarios" / name)


def _common_rtk_checks(sc: Scenario) -> None:
    assert sc.gnss.systems == ["GPS", "GALILEO", "BEIDOU", "GLONASS"]
    assert all(len(sc.gnss.signal_codes(s)) == 2 for s in sc.gnss.systems)
    assert sc.imu.rate_hz == 200 and sc.gnss.rate_hz >= 1
    assert np.linalg.norm(sc.base.offset_enu_km) == pytest.approx(10.0)
    assert sc.gnss.errors.phase_multipath_alpha > 0 and sc.base.errors.phase_multipath_alpha > 0
    assert any(s.cycles % 1 for s in sc.gnss.slips) and any(s.cycles % 1 == 0 for s in sc.gnss.slips)


def test_rtk_drive_scenario():
    """configs/scenarios/rtk-drive.yaml: 1 h, four systems on two frequencies, base 10 km, slips (the hour is
    simulated by hand, not here: see the report)."""
    sc = _load("rtk-drive.yaml")
    _common_rtk_checks(sc)
    assert 3590 <= sum(s["duration_s"] for s in sc.motion) <= 3610


def test_urban_rtk_drive_scenario():
    """configs/scenarios/urban-rtk-drive.yaml: canyons of 2-4 satellites for 20 s, three 10 s outages, and every
    explicit slip injected (its first 560 s simulated, at a low IMU rate)."""
    sc = _load("urban-rtk-drive.yaml")
    _common_rtk_checks(sc)
    assert sum(s["duration_s"] for s in sc.motion) >= 1200
    few = [c for c in sc.gnss.canyons if c.max_sats is not None]
    assert len(few) >= 3 and all(2 <= c.max_sats <= 4 and c.end_s - c.start_s == 20 for c in few)
    assert len(sc.gnss.outages) == 3 and all(b - a == 10 for a, b in sc.gnss.outages)
    d = sc.model_dump(mode="json")
    d["imu"]["rate_hz"] = 10
    d["gnss"]["random_slips"]["rate_per_h"] = 0.0
    t, motion = 0.0, []
    for seg in d["motion"]:
        motion.append(seg)
        t += seg["duration_s"]
        if t >= 560 and seg["kind"] == "static":
            break
    d["motion"] = motion
    short = _scenario(d)
    sim = simulate(short)
    o = sim.gnss.obs
    t_rel = sim.gnss.t_true - sim.truth.t[0]  # canyons and outages are in true time
    n_sats = np.array([len(set(zip(o["system"][o["epoch"] == e].tolist(), o["prn"][o["epoch"] == e].tolist(),
                                   strict=True))) for e in range(len(t_rel))])  # fmt: skip
    for c in few:
        if c.end_s <= t_rel[-1]:
            inside = (t_rel >= c.start_s) & (t_rel < c.end_s)
            assert inside.sum() == 20 and np.all(n_sats[inside] == c.max_sats)
    for a, b in sc.gnss.outages:
        if b <= t_rel[-1]:
            assert np.all(n_sats[(t_rel >= a) & (t_rel < b)] == 0)
    explicit = [s for s in sc.gnss.slips if s.t_s < t_rel[-1]]
    assert len(explicit) >= 2 and len(sim.gnss.slips["t"]) == len(explicit)
    assert all(s.t_tag - sim.truth.t[0] > t_rel[-1] for s in sim.gnss.slips_not_injected)  # after the cut only
