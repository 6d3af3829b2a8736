"""The RTK engine on a simulated drive with known truth: a base 10 km away, GPS + Galileo + BeiDou
(+ GLONASS, float-only) on two frequencies, multipath, residual ionosphere and injected cycle slips."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.gnss.rtk.engine import RtkSettings, run_rtk
from insgnss_cli.gnss.rtk.observations import SLOT_CODES
from insgnss_cli.schema import SYSTEMS
from tests.rtk_trials import simulated_pair

SYSTEMS_4 = (SYSTEMS["GPS"], SYSTEMS["GALILEO"], SYSTEMS["BEIDOU"], SYSTEMS["GLONASS"])


@pytest.fixture(scope="module")
def drive():
    pair = simulated_pair(duration_s=300.0, n_slips=12, seed=7)
    res = run_rtk(pair.rover_obs, pair.rover_epochs, pair.base_obs, pair.base_epochs, pair.r_base_e, pair.eph,
                  pair.glo_eph, RtkSettings(systems=SYSTEMS_4))
    return pair, res


def test_no_wrong_fix_and_fix_rate(drive):
    pair, res = drive
    fixed = res.columns["status"] == 1
    err = np.linalg.norm(res.r_e - pair.r_true_e, axis=1)
    assert np.sum(err[fixed] > 0.05) == 0  # no wrong fix (fixed epochs > 5 cm from truth)
    assert fixed.mean() >= 0.95
    assert np.argmax(fixed) <= 10  # time to first fix, epochs at 1 Hz
    assert np.all(err <= 1.0)  # float epochs too stay within a metre


def test_every_injected_slip_resets_its_ambiguity(drive):
    pair, res = drive
    t = pair.rover_epochs["t"]
    checked = 0
    for sysc, prn, sig, t_slip, _ in pair.slips:
        k = int(np.searchsorted(t, t_slip - 1e-6))
        s = int(np.searchsorted(res.sats, sysc * 1000 + prn))
        f = next(i for i, codes in enumerate(SLOT_CODES[sysc]) if sig in codes)
        assert res.sats[s] == sysc * 1000 + prn
        # reset at the first epoch from the slip on where that phase is used (below the mask: later)
        later = np.flatnonzero(res.used[k:, s, f])
        if not len(later):
            continue  # the satellite set below the mask before its slip: no ambiguity left to reset
        assert res.resets[k + later[0], s, f], (sysc, prn, sig, k, later[:3])
        checked += 1
    assert checked >= 8


def test_fixed_and_float_consistency(drive):
    """NEES of the float and fixed positions against the truth (3 dof, mean 3 when consistent). On this
    10 km baseline the ionosphere is estimated per satellite, and rtk.sigma_phase_baseline_m_per_10km adds
    white noise on top: the fixed σ's come out conservative (mean NEES ≈ 0.3), never overconfident."""
    pair, res = drive
    fixed = res.columns["status"] == 1
    d = res.r_float_e - pair.r_true_e
    ok = np.all(np.isfinite(d), axis=1)
    nees_float = np.einsum("ei,eij,ej->e", d[ok], np.linalg.inv(res.P_float_e[ok]), d[ok])
    d = res.r_e[fixed] - pair.r_true_e[fixed]
    nees_fixed = np.einsum("ei,eij,ej->e", d, np.linalg.inv(res.P_e[fixed]), d)
    print(f"NEES float {nees_float.mean():.2f}, fixed {nees_fixed.mean():.2f}")
    assert nees_float.mean() < 9.0, nees_float.mean()
    assert nees_fixed.mean() < 3.0, nees_fixed.mean()
    assert np.mean(nees_fixed > 11.34) < 0.01  # χ²(3) 99 % quantile: hardly any fixed epoch beyond it
    rms = np.sqrt(np.mean(d**2, axis=0))
    assert np.all(rms < 0.005), rms


def test_code_outlier_is_given_no_weight_and_said():
    pair = simulated_pair(duration_s=60.0, n_slips=0, seed=3)
    obs = pair.rover_obs
    row = int(np.flatnonzero((obs["epoch"] == 30) & (obs["system"] == SYSTEMS["GPS"]))[0])
    obs["psr"] = obs["psr"].copy()
    obs["psr"][row] += 300.0  # a 300 m pseudorange error
    res = run_rtk(obs, pair.rover_epochs, pair.base_obs, pair.base_epochs, pair.r_base_e, pair.eph, pair.glo_eph,
                  RtkSettings(systems=SYSTEMS_4))
    assert res.counts["code_outliers"] >= 1
    assert any("code measurements beyond rtk.reject_sigma" in w for w in res.warnings)
    err = np.linalg.norm(res.r_e - pair.r_true_e, axis=1)
    assert np.all(err[30:] < 0.05) and res.columns["status"][30] == 1
