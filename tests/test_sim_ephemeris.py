"""Broadcast ephemerides of the simulator as receivers log them (issue 25, defect 3).

Before: one set per satellite with t_oe in the middle of the drive, so RTKLIB (which refuses a
Galileo set whose t_oe is after the epoch) had no Galileo for the first half. Now: a new set every
2 h (GPS), 10 min (Galileo), 1 h (BeiDou, BDT grid), 30 min (GLONASS t_b), each issued no later
than the first epoch it serves, and consecutive sets describe the same orbit (bounded at their
switch time), so the observations do not depend on which set a receiver picks.
"""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.convert import Sources, decode_sources
from insgnss_cli.decode.rinex import read_rinex
from insgnss_cli.gnss import glonass
from insgnss_cli.gnss.ephemeris import C_LIGHT, sat_state
from insgnss_cli.gnss.timesys import BDT_MINUS_GPS_S
from insgnss_cli.schema import SYSTEMS
from insgnss_cli.simulate.run import run_scenario, simulate
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.yamlio import parse_model

GPS, GLO, GAL, BDS = (SYSTEMS[k] for k in ("GPS", "GLONASS", "GALILEO", "BEIDOU"))
CADENCE = {GPS: 7200.0, GAL: 600.0, BDS: 3600.0}
# 22 minutes across a GPS 2 h boundary (sow 352800), a BDT hour (352786 GPS) and a GLONASS t_b (352818)
SCENARIO = {
    "seed": 4,
    "start": {"lat_deg": 30.59, "lon_deg": 114.31, "h_m": 30.0, "sow_s": 352200.0},
    "motion": [{"kind": "static", "duration_s": 1320}],
    "imu": {"rate_hz": 10},
    "gnss": {"systems": ["GPS", "GALILEO", "BEIDOU", "GLONASS"], "rate_hz": 0.2},
    "outputs": {"adis": False},
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    sc = parse_model(Scenario, SCENARIO, "test")
    out = tmp_path_factory.mktemp("eph") / "run"
    run_scenario(sc, out)
    return sc, out, simulate(sc)


def test_every_observation_has_a_set_issued_before_it(run):
    """RTKLIB's rule (Galileo t_oe < t, |t − t_oe| within the cadence): fails with the former mid-drive set."""
    _, _, sim = run
    o, eph = sim.gnss.obs, sim.eph
    t = sim.gnss.epochs["t"][o["epoch"]]
    kep = np.flatnonzero(o["system"] != GLO)
    assert set(np.unique(o["system"][kep])) == {GPS, GAL, BDS}
    for i in kep:
        rows = (eph["system"] == o["system"][i]) & (eph["prn"] == o["prn"][i])
        age = t[i] - eph["t_oe"][rows]
        assert np.any((age > 0) & (age <= CADENCE[int(o["system"][i])] + 1.0)), (o["system"][i], o["prn"][i], t[i])
    g = sim.glonass_eph
    glo = np.flatnonzero(o["system"] == GLO)
    for i in glo:
        age = t[i] - g["t_b"][g["prn"] == o["prn"][i]]
        assert np.any((age >= 0) & (age <= 1800.0))


def test_cadence_and_grid(run):
    _, _, sim = run
    eph = sim.eph
    t0 = float(sim.gnss.epochs["t"][0])
    for sysc, n_sets in ((GPS, 2), (GAL, 3), (BDS, 2)):  # first epoch 352205, last 353520
        m = eph["system"] == sysc
        t_oe = np.unique(eph["t_oe"][m])
        assert len(t_oe) == n_sets
        np.testing.assert_allclose(np.diff(t_oe), CADENCE[sysc])
        shift = BDT_MINUS_GPS_S if sysc == BDS else 0.0
        np.testing.assert_allclose(np.mod(t_oe + shift, CADENCE[sysc]), 0.0, atol=1e-6)
        assert t_oe[0] <= t0 - 1.0 < t_oe[0] + CADENCE[sysc]
        # every set has every satellite, a new issue of data, toe = toc
        n_sat = len(np.unique(eph["prn"][m]))
        for t in t_oe:
            assert np.count_nonzero(m & (eph["t_oe"] == t)) == n_sat
        np.testing.assert_array_equal(eph["toe"][m], eph["toc"][m])
        for p in np.unique(eph["prn"][m]):
            assert len(np.unique(eph["iode"][m & (eph["prn"] == p)])) == n_sets
    t_b = np.unique(sim.glonass_eph["t_b"])
    assert t_b[0] <= t0 < t_b[0] + 1800.0 and len(t_b) == 2


def test_consecutive_sets_agree_at_their_switch_time(run):
    """Bound of the orbit and clock difference between a set and the next at the next one's t_oe."""
    _, _, sim = run
    eph = sim.eph
    worst = 0.0
    for sysc in (GPS, GAL, BDS):
        m = eph["system"] == sysc
        for p in np.unique(eph["prn"][m]):
            rows = np.flatnonzero(m & (eph["prn"] == p))
            rows = rows[np.argsort(eph["t_oe"][rows])]
            for a, b in zip(rows[:-1], rows[1:], strict=True):
                t = np.array([eph["t_oe"][b]])
                sa, sb = sat_state(eph, np.array([a]), t), sat_state(eph, np.array([b]), t)
                worst = max(worst, float(np.linalg.norm(sa.r_e - sb.r_e)),
                            float(abs(sa.clock_bias_s - sb.clock_bias_s)[0] * C_LIGHT),
                            float(np.linalg.norm(sa.v_e - sb.v_e)) * 1e3)
    assert worst < 1e-3  # m (and mm/s): the same orbit and clock
    g = sim.glonass_eph
    for p in np.unique(g["prn"]):
        rows = np.flatnonzero(g["prn"] == p)
        t_mid = np.array([0.5 * (g["t_b"][rows[0]] + g["t_b"][rows[1]])])
        ra = glonass.sat_state(g, rows[:1], t_mid).r_e
        rb = glonass.sat_state(g, rows[1:2], t_mid).r_e
        assert np.linalg.norm(ra - rb) < 1e-3


def test_logs_carry_every_set(run):
    _, out, sim = run
    eph = sim.eph
    nav = read_rinex(out / "receiver.nav")[0]
    got = nav["gnss/ephemeris"].columns
    assert len(got["prn"]) == len(eph["prn"])
    np.testing.assert_allclose(np.sort(got["t_oe"]), np.sort(eph["t_oe"]), atol=1e-3)
    assert len(nav["gnss/glonass_ephemeris"].columns["prn"]) == len(sim.glonass_eph["prn"])
    decoded = decode_sources(Sources(novatel=[out / "receiver.gps"])).groups["gnss/ephemeris"].columns
    gps = eph["system"] == GPS
    np.testing.assert_allclose(np.sort(decoded["t_oe"]), np.sort(eph["t_oe"][gps]), atol=1e-3)


def test_the_sets_reproduce_the_simulated_orbits(run):
    """The observations are computed from one reference row per satellite; every broadcast set gives the
    same satellite position and clock over the span it serves (and beyond)."""
    _, _, sim = run
    eph, ref = sim.eph, sim.eph_reference
    t = np.linspace(sim.gnss.epochs["t"][0], sim.gnss.epochs["t"][-1], 7)
    worst = 0.0
    for i in range(len(eph["prn"])):
        j = np.flatnonzero((ref["system"] == eph["system"][i]) & (ref["prn"] == eph["prn"][i]))[0]
        a, b = sat_state(eph, np.full(len(t), i), t), sat_state(ref, np.full(len(t), j), t)
        worst = max(worst, float(np.abs(a.r_e - b.r_e).max()), float(np.abs(a.clock_bias_s - b.clock_bias_s).max())
                    * C_LIGHT)
    assert worst < 1e-4  # m; BeiDou GEO included (a fixed ellipse in its tilted frame)
