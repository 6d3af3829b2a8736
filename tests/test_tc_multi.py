"""Tightly coupled model with several GNSS: the range rate at the true state on error-free
simulated GPS + GLONASS + Galileo + BeiDou + QZSS observations (built in tests/test_gnss_multi.py
from synthetic ephemerides, independently of ``simulate/``), inter-system-bias states in the
layout and in H, the visibility selection (N highest satellites kept), and the real walk
(rtklibexplorer walk_0827: u-blox GPS/Galileo/BeiDou) with its figures (docs/real-data-tc-walk.md)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, shared_file
from test_gnss_multi import BDS, GAL, GLO, GPS, ISB_TRUE, QZS, SIGNALS, _simulate

from insgnss_cli.estimation.measurements.tc import TcSettings, isb_systems_for, tc_epochs, tc_model, visibility_keep
from insgnss_cli.estimation.states import layout
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss import ephemeris as E
from insgnss_cli.nav import earth
from insgnss_cli.nav.frames import euler_to_q_b_e

SETTINGS = TcSettings(np.radians(5.0), 2.0, 0.1, False, 45.0, True, corr.KLOBUCHAR_DEFAULT_ALPHA,
                      corr.KLOBUCHAR_DEFAULT_BETA)


@pytest.fixture(scope="module")
def sim():
    return _simulate(n_ep=4)


def _true_state(r_e, v_e):
    lat, lon, _ = earth.ecef_to_geodetic(r_e)
    return np.concatenate((r_e, v_e, euler_to_q_b_e(0.0, 0.0, np.radians(40.0), float(lat), float(lon))))


def test_range_rate_and_pseudorange_at_the_true_state(sim) -> None:
    obs, epochs, eph, geph, r_e, v_e, bias, drift = sim
    isb = isb_systems_for([GPS, GLO, GAL, BDS, QZS])
    assert isb == (GLO, GAL, BDS, QZS)  # GPS is the reference clock
    L = layout(17, "tc", isb_systems=isb)
    eps = tc_epochs(obs, epochs, eph, SIGNALS, None, geph, isb)
    assert len(eps) == 4 and set(np.unique(eps[0].system)) == {GPS, GLO, GAL, BDS, QZS}
    worst_rate = worst_psr = 0.0
    for e, ep in enumerate(eps):
        nav = _true_state(r_e[e], v_e[e])
        clock = np.array([bias[e], drift[e], *(ISB_TRUE[x] for x in isb)])
        z, H, R, kinds = tc_model(nav, np.zeros(3), clock, L, np.zeros(3), ep, SETTINGS)
        n_psr = sum(k.startswith("psr") for k in kinds)
        assert n_psr == sum(k.startswith("dopp") for k in kinds) >= 20
        worst_rate = max(worst_rate, np.abs(z[n_psr:]).max())
        # the simulation has no atmosphere: the pseudorange innovation is the model's iono + tropo
        geo_el, geo_az = corr.elevation_azimuth(np.tile(r_e[e], (len(ep.prn), 1)), ep.sat.r_e)
        up = geo_el >= SETTINGS.mask_rad
        lat, lon, h = earth.ecef_to_geodetic(r_e[e])
        n = int(up.sum())
        atm = (corr.klobuchar_delay(np.full(n, lat), np.full(n, lon), geo_el[up], geo_az[up], np.full(n, ep.t_tag),
                                    SETTINGS.iono_alpha, SETTINGS.iono_beta) * ep.iono_scale[up]
               + corr.tropo_delay(np.full(n, lat), np.full(n, h), geo_el[up]))
        worst_psr = max(worst_psr, np.abs(z[:n_psr] - atm).max())
    assert worst_rate < 1e-4  # m/s: the 0.1 mm/s
    assert worst_psr < 0.02  # m (elevation of the unrotated satellite in the check: mm-level tropo)


def test_isb_states_in_the_layout_and_in_H(sim) -> None:
    assert layout(17, "tc").n == 17 and layout(29, "tc").n == 29
    assert layout(17, "tc", isb_systems=(GAL, BDS)).n == 19 and layout(29, "tc", isb_systems=(GAL,)).n == 30
    L = layout(17, "tc", consider_scale_factors=True, isb_systems=(GAL, BDS))
    assert L.n == 25 and L["isb"] == slice(23, 25) and L.isb_systems == (GAL, BDS)
    np.testing.assert_array_equal(L.clock_indices(), [21, 22, 23, 24])
    with pytest.raises(Exception, match="tightly coupled"):
        layout(15, "lc", isb_systems=(GAL,))
    obs, epochs, eph, geph, r_e, v_e, bias, drift = sim
    keep = np.isin(obs["system"], [GPS, GAL, BDS])
    ep = tc_epochs({k: v[keep] for k, v in obs.items()}, epochs, eph, SIGNALS, None, geph, (GAL, BDS))[0]
    nav = _true_state(r_e[0], v_e[0])
    clock = np.array([bias[0], drift[0], ISB_TRUE[GAL], ISB_TRUE[BDS]])
    z0, H, _, kinds = tc_model(nav, np.zeros(3), clock, L, np.zeros(3), ep, SETTINGS)
    ids = np.array([int(k.split(":")[1]) for k in kinds])
    psr = np.array([k.startswith("psr") for k in kinds])
    system_of_row = ids // 100
    for j, x in enumerate((GAL, BDS)):
        col = H[:, L["isb"].start + j]
        np.testing.assert_array_equal(col[psr], (system_of_row[psr] == x).astype(float))
        assert not col[~psr].any()  # one drift for all systems: range rates do not see the ISB
        d = np.zeros(4)
        d[2 + j] = 3.0
        z1 = tc_model(nav, np.zeros(3), clock + d, L, np.zeros(3), ep, SETTINGS)[0]
        np.testing.assert_allclose(z1 - z0, 3.0 * col, atol=1e-6)


def test_visibility_keeps_the_n_highest_satellites(sim) -> None:
    obs, epochs, eph, geph, r_e, v_e, bias, drift = sim
    cand = np.ones(len(obs["psr"]), dtype=bool)
    t = np.asarray(epochs["t"])
    keep, info = visibility_keep(obs, epochs, eph, geph, cand, r_e, [(t[1] - 0.01, t[2] + 0.01, 3)])
    assert info[0]["epochs"] == 2 and info[0]["satellites_kept_median"] == 3
    for e in range(4):
        rows = np.flatnonzero(obs["epoch"] == e)
        if e in (0, 3):
            assert keep[rows].all()
            continue
        # elevations computed independently: light-time geometry at the true reception time
        el = np.empty(len(rows))
        for i, r in enumerate(rows):
            x, p = int(obs["system"][r]), int(obs["prn"][r])
            if x == GLO:
                from insgnss_cli.gnss import glonass as G

                t_true = np.array([t[e] - bias[e] / E.C_LIGHT])
                g = G.light_time_geometry(geph, np.flatnonzero(geph["prn"] == p), t_true, r_e[e])
            else:
                g = E.light_time_geometry(eph, np.flatnonzero((eph["system"] == x) & (eph["prn"] == p)),
                                          np.array([t[e] - bias[e] / E.C_LIGHT]), r_e[e], signal=SIGNALS[x])
            el[i] = corr.elevation_azimuth(r_e[e][None], g.r_sat_e)[0][0]
        top = set(rows[np.argsort(-el)[:3]].tolist())
        assert set(rows[keep[rows]].tolist()) == top


# ---------------------------------------------------------------- the real walk
WALK_CFG = ROOT / "configs" / "rtklibexplorer-walk-tc.yaml"
DATUM = "reference.datum_offset_enu_m=spp"  # mean(SPP − RTK) over the walk, SPP of the run's systems
DATUM_GPS_GAL = "reference.datum_offset_enu_m=[6.21,5.34,2.65]"  # the same from the GPS+Galileo SPP


def _walk(tmp_path, name: str, sets: list[str]):
    from insgnss_cli.config import load_config
    from insgnss_cli.pipeline import run

    shared_file("rtklibexplorer-gnss-imu/walk_0827/gnss_1730.ubx")
    cfg, _ = load_config(WALK_CFG, sets + [f"output.dir={tmp_path / name}", "output.plots=false"])
    return run(cfg).report


def _h(report, smoothed: bool = False) -> float:
    return (report["smoothed"] if smoothed else report)["rms"]["position_horizontal_m"]


@pytest.fixture(scope="module")
def walk(tmp_path_factory):
    base = tmp_path_factory.mktemp("walk")
    out = {"tc": _walk(base, "tc", []), "tc_datum": _walk(base, "tcd", [DATUM]),
           "tc_datum_gg": _walk(base, "tcg", [DATUM_GPS_GAL])}
    vis = "gnss.visibility=[{start_s: 60, end_s: 80, max_satellites: %d}]"
    for n in (3, 2):
        out[f"tc{n}"] = _walk(base, f"tc{n}", [vis % n, DATUM])
        out[f"lc{n}"] = _walk(base, f"lc{n}", [vis % n, DATUM, "filter.coupling=lc", "filter.states=15"])
    return out


def test_walk_tc_uses_every_system_with_an_isb_each_and_b3i_for_beidou(walk) -> None:
    r = walk["tc"]
    assert r["filter"]["states"] == 17 and r["filter"]["isb_systems"] == ["GALILEO", "BEIDOU"]
    assert r["filter"]["state_count"] == 17 + 6 + 2  # + consider scale factors + 2 ISBs
    assert r["gnss"]["signals"] == {"GPS": "C1C", "GALILEO": "C1C", "BEIDOU": "C6I"}
    assert any("C6I" in n for n in r["gnss"]["signal_notes"])
    assert r["health"]["verdict"] == "ok"


def test_walk_tc_horizontal_rms_against_rtk_fixed_epochs_after_the_datum_offset(walk) -> None:
    assert _h(walk["tc_datum"]) <= 1.0  # m, issue bound (measured 0.45 m: docs/real-data-tc-walk.md)
    assert walk["tc_datum"]["gnss"]["reference_datum_offset_enu_m"][0] == pytest.approx(5.87, abs=0.05)


@pytest.mark.xfail(strict=True, reason="with the datum offset of the GPS+Galileo SPP (E 6.21, N 5.34, U 2.65 m, "
                   "the lead's figure) TC with BeiDou B3I is 1.38 m (N 1.36 m): the BeiDou C6I ranges pull the "
                   "solution ~1.1 m north (BeiDou-only SPP sits at N 7.99 m); GPS+Galileo TC: 0.45 m")
def test_walk_tc_horizontal_rms_after_the_gps_galileo_datum_offset(walk) -> None:
    assert _h(walk["tc_datum_gg"]) <= 1.0


@pytest.mark.xfail(strict=True, reason="against the raw RTK track the reference's datum offset of the base "
                   "(E 6.2, N 5.3, U 2.6 m) dominates: measured 9.0 m forward (docs/real-data-tc-walk.md)")
def test_walk_tc_horizontal_rms_against_the_raw_rtk_track(walk) -> None:
    assert _h(walk["tc"]) <= 1.0


def test_walk_three_satellite_window_tc_beats_lc(walk) -> None:
    tc, lc = walk["tc3"]["visibility_windows"][0], walk["lc3"]["visibility_windows"][0]
    assert tc["max_satellites"] == 3 and tc["horizontal_rms_m"] is not None
    assert tc["horizontal_rms_m"] <= 0.5 * lc["horizontal_rms_m"]


def test_walk_two_satellite_window_tc_keeps_running(walk) -> None:
    r = walk["tc2"]
    assert r["health"]["verdict"] in ("ok", "degraded")
    assert r["visibility_windows"][0]["horizontal_rms_m"] is not None
    assert r["visibility_windows"][0]["horizontal_rms_m"] < 10.0  # m: no divergence
