"""The carrier-phase measurement models of the INS filter on a simulated rover + base (known antenna
positions): the DD model of many UKF sigma points at once equals the model of each; TDCP rows at the
true antenna positions are at the phase noise level, and their H is the derivative of the model."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.estimation.measurements.tdcp import CLONE, TdcpCarrier, TdcpSettings
from insgnss_cli.estimation.states import layout as state_layout
from insgnss_cli.gnss.rtk import arcs
from insgnss_cli.gnss.rtk import dd as ddm
from insgnss_cli.gnss.rtk.engine import DdEpochModel, RtkSettings
from insgnss_cli.gnss.rtk.observations import N_SLOTS
from tests.rtk_trials import simulated_pair


@pytest.fixture(scope="module")
def pair():
    return simulated_pair(duration_s=40.0, n_slips=0, seed=11, baseline_m=2000.0)


def test_dd_model_of_many_positions_equals_the_model_of_each(pair):
    cfg = RtkSettings()
    inp = arcs.prepare(pair.rover_obs, pair.rover_epochs, pair.base_obs, pair.base_epochs, pair.r_base_e, pair.eph,
                       pair.glo_eph, cfg)
    k = 10
    b = int(inp.bidx[k])
    code_ok, phase_ok = arcs.usable(inp, k, b, cfg.elevation_mask_rad)
    el = inp.zb.el[b]
    var = 2.0 * ddm.sd_variance(el, cfg.sigma_phase_m, cfg.sigma_phase_el_m)
    dd = ddm.build_dd(inp.plan.system, var, code_ok, phase_ok, ddm.pick_references(inp.plan.system, el, phase_ok,
                      inp.slots), ddm.pick_references(inp.plan.system, el, code_ok, inp.slots), cfg.code_phase_ratio)
    n_s = len(inp.plan.sats)
    used = np.flatnonzero(phase_ok.ravel())
    col = np.full(n_s * N_SLOTS, -1)
    col[used] = 3 + np.arange(len(used))
    col_iono = np.full(n_s, -1)
    iono_sats = np.flatnonzero(code_ok.any(axis=1))
    col_iono[iono_sats] = 3 + len(used) + np.arange(len(iono_sats))
    em = DdEpochModel(inp.rov.sat_r[k], inp.rov.cdt[k], inp.omega, inp.rov.psr[k], inp.rov.phase[k], inp.lam,
                      inp.zb.code[b], inp.zb.phase[b], dd, col, col_iono, inp.iono_scale)
    rng = np.random.default_rng(2)
    xs = np.concatenate((pair.r_true_e[k] + rng.normal(0, 0.5, 3), rng.normal(0, 20, len(used)),
                         rng.normal(0, 0.05, len(iono_sats))))
    r = xs[:3] + rng.normal(0, 2.0, (7, 3))
    batch = em.residuals_batch(r, xs)
    for i in range(len(r)):
        one = em.residuals(np.concatenate((r[i], xs[3:])))[0]
        np.testing.assert_allclose(batch[i], one, atol=1e-7)


def test_tdcp_rows_at_the_true_antenna_are_phase_noise_and_h_is_their_derivative(pair):
    L = state_layout(17, "tc")
    s = TdcpSettings(np.deg2rad(10.0), 0.01, 6.0, RtkSettings())
    tdcp = TdcpCarrier(pair.rover_obs, pair.rover_epochs, pair.eph, pair.glo_eph, L, np.zeros(3), s)
    Hp = np.zeros((3, L.n))
    Hp[:, L["pos"]] = np.eye(3)
    worst = 0.0
    for k in range(5, 35):
        tdcp.states.x[CLONE] = pair.r_true_e[k - 1]
        tdcp.cloned_k = k - 1
        sats = tdcp._pairs(k)
        assert len(sats) >= 8
        z, H, R, kinds = tdcp._rows(k, sats, 0, pair.r_true_e[k], Hp)
        assert len(z) == len(sats) - 1 and all(x.startswith("tdcp:") for x in kinds)
        # noise: two epochs of phase noise and multipath change, both differenced; a few mm
        worst = max(worst, float(np.max(np.abs(z))))
        d = np.array([0.3, -0.2, 0.4])
        z2 = tdcp._rows(k, sats, 0, pair.r_true_e[k] + d, Hp)[0]
        # to 0.2 mm: H leaves out the troposphere's change with the antenna height (~0.1 mm for 0.4 m)
        np.testing.assert_allclose(z2 - z, H[:, L["pos"]] @ d, atol=2e-4)
        tdcp.states.x[CLONE] = pair.r_true_e[k - 1] + d
        z3 = tdcp._rows(k, sats, 0, pair.r_true_e[k], Hp)[0]
        np.testing.assert_allclose(z3 - z, H[:, L.n :] @ d, atol=2e-4)
    assert worst < 0.05, worst
    # a one-cycle slip the receiver did not flag: the INS test (position and clone known to 1 cm) finds it
    P = np.eye(L.n) * 1e-4
    tdcp.states.P_ins = P
    tdcp.states.clone(CLONE, pair.r_true_e[k - 1], Hp, P)
    z, H, R, _ = tdcp._rows(k, sats, 0, pair.r_true_e[k], Hp)
    assert tdcp._jumped(z, H, R).tolist() == []
    assert tdcp._jumped(np.r_[z[:-1], z[-1] + 0.19], H, R).tolist() == [len(z) - 1]
