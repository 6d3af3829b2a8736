"""Estimated parameters (``filter.estimate``: lever arm, IMU time offset, mounting): H columns
against finite differences of the nonlinear models, the layout and feedback maps, and a
simulated drive with a known lever arm and IMU time offset that the filter is not told
(configs/scenarios/lever-offset-drive.yaml, IMU tags shifted by +0.1 s)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import ROOT

from insgnss_cli.errors import InputError
from insgnss_cli.estimation.ekf import error_between, feedback
from insgnss_cli.estimation.measurements.lc import LcMeasurement, lc_model
from insgnss_cli.estimation.measurements.nhc import nhc_model
from insgnss_cli.estimation.measurements.tc import tc_model
from insgnss_cli.estimation.states import PAR_DT, PAR_LEVER, PAR_MOUNT, SENS_PARAMS, layout
from insgnss_cli.estimation.ukf import candidate_errors, candidates
from insgnss_cli.nav.earth import geodetic_to_ecef
from insgnss_cli.nav.frames import euler_to_q_b_e, quat_to_dcm

F_B = np.array([0.8, 1.5, 9.9])  # compensated specific force [m/s²]: a manoeuvre on top of gravity
W_B = np.array([0.02, -0.01, 0.3])  # body rate [rad/s]
LEVER = np.array([0.3, -0.5, 1.2])  # configured lever arm [m]


def _nav0() -> np.ndarray:
    lat, lon = np.radians(45.0), np.radians(7.6)
    q = euler_to_q_b_e(np.radians(2.0), np.radians(-3.0), np.radians(40.0), lat, lon)
    v = quat_to_dcm(q) @ np.array([0.4, 12.0, 0.3])
    return np.concatenate((geodetic_to_ecef(lat, lon, 250.0), v, q))


def _sens(L) -> np.ndarray:
    sens = np.zeros(L.sens_width())
    sens[0:3], sens[3:6] = [0.02, -0.01, 0.03], [1e-4, -2e-4, 5e-5]
    sens[PAR_LEVER : PAR_LEVER + 3] = [0.1, -0.2, 0.05]
    sens[PAR_DT] = -0.08
    sens[PAR_MOUNT : PAR_MOUNT + 3] = np.radians([0.5, -0.3, 0.8])
    return sens


def _truth(nav, sens, dx, L):
    """The state an error δx (estimate − truth) points to, with its compensated rates: the
    residual bias errors δb leave ω̂ − δb_g, f̂ − δb_a in the truth's compensated output."""
    nav_t, sens_t = nav.copy(), sens.copy()
    feedback(nav_t, sens_t, dx, L)
    return nav_t, sens_t, W_B - dx[L["bg"]], F_B - dx[L["ba"]]


def test_layout_and_parameter_slots():
    L = layout(15, "lc", estimate=("lever_arm", "time_offset", "mounting"))
    assert L.n == 22 and L["lever"] == slice(15, 18) and L["dt_imu"] == slice(18, 19) and L["mount"] == slice(19, 22)
    assert L.sens_width() == SENS_PARAMS and L.estimates() == ("lever", "dt_imu", "mount")
    T = layout(29, "tc", consider_misalignment=True, isb_systems=(3,), estimate=("time_offset",))
    assert T["dt_imu"].stop == T["clk"].start and T["isb"].stop == T.n  # before the clock; isb stays last
    assert layout(15, "lc").sens_width() == 18  # nothing estimated: the vectors keep their width
    with pytest.raises(InputError, match="unknown estimated parameter"):
        layout(15, "lc", estimate=("scale",))


def test_feedback_and_error_are_inverse_for_the_parameters():
    L = layout(27, "lc", estimate=("lever_arm", "time_offset", "mounting"))
    nav, sens = _nav0(), _sens(L)
    dx = np.zeros(L.n)
    dx[L["lever"]], dx[L["dt_imu"]], dx[L["mount"]] = [0.2, -0.1, 0.3], [0.05], [1e-3, -2e-3, 3e-3]
    nav_t, sens_t = nav.copy(), sens.copy()
    feedback(nav_t, sens_t, dx, L)
    np.testing.assert_allclose(sens_t[PAR_LEVER : PAR_LEVER + 3], sens[PAR_LEVER : PAR_LEVER + 3] - dx[L["lever"]])
    np.testing.assert_allclose(error_between(nav, sens, nav_t, sens_t, L), dx, atol=1e-12)
    X = np.vstack([np.zeros(L.n), dx])  # the UKF's candidates carry their own parameter values
    navs, senss, clocks = candidates(nav, sens, np.zeros(2), X, L)
    np.testing.assert_allclose(senss[1], sens_t)
    np.testing.assert_allclose(candidate_errors(navs, senss, clocks, L)[1], dx, atol=1e-12)


@pytest.mark.parametrize("states", [15, 27])
def test_lc_H_with_lever_arm_and_time_offset_matches_finite_differences(states):
    """z = h(x̂) − y of LC position and velocity with the estimated lever arm and time offset:
    z(x̂) − z(truth) against H δx for every block the shifted antenna depends on."""
    L = layout(states, "lc", estimate=("lever_arm", "time_offset"))
    nav, sens = _nav0(), _sens(L)
    meas = LcMeasurement(0.0, np.zeros(3), np.zeros(3), np.eye(3), np.eye(3))
    z0, H, _, kinds = lc_model(nav, W_B, L, LEVER, meas, sens, F_B)
    assert kinds == ["pos"] * 3 + ["vel"] * 3
    rng = np.random.default_rng(7)
    for block, eps in (("pos", 0.1), ("vel", 0.01), ("att", 1e-4), ("ba", 1e-3), ("bg", 1e-5), ("lever", 0.05),
                       ("dt_imu", 1e-3)):
        dx = np.zeros(L.n)
        dx[L[block]] = eps * rng.standard_normal(L[block].stop - L[block].start)
        nav_t, sens_t, w_t, f_t = _truth(nav, sens, dx, L)
        z1 = lc_model(nav_t, w_t, L, LEVER, meas, sens_t, f_t)[0]
        lin = H @ dx
        np.testing.assert_allclose(z0 - z1, lin, atol=2e-3 * np.abs(lin).max() + 1e-9, err_msg=block)
    # the time-offset column is the antenna velocity (position rows) and acceleration (velocity rows)
    assert np.linalg.norm(H[0:3, L["dt_imu"].start]) == pytest.approx(np.linalg.norm(nav[3:6]), rel=0.05)


def test_lc_time_offset_sign_follows_imu_time_offset():
    """τ > 0 (IMU time = tag + τ: the INS the loop holds at t is the truth at t + τ): the GNSS
    antenna at t is where the INS was τ earlier, r̂_a − v̂_a τ."""
    L = layout(15, "lc", estimate=("time_offset",))
    nav = _nav0()
    sens = np.zeros(L.sens_width())
    meas = LcMeasurement(0.0, np.zeros(3), None, np.eye(3), None)
    z0 = lc_model(nav, np.zeros(3), L, np.zeros(3), meas, sens, F_B)[0]
    sens[PAR_DT] = 0.1
    z1 = lc_model(nav, np.zeros(3), L, np.zeros(3), meas, sens, F_B)[0]
    np.testing.assert_allclose(z1 - z0, -0.1 * nav[3:6], atol=1e-12)


def test_nhc_H_with_mounting_matches_finite_differences():
    L = layout(15, "lc", estimate=("mounting",))
    nav, sens = _nav0(), _sens(L)
    z0, H, _, _ = nhc_model(nav, L, 0.1, 1.0, sens)
    rng = np.random.default_rng(8)
    for block, eps in (("vel", 0.01), ("att", 1e-4), ("mount", 1e-3)):
        dx = np.zeros(L.n)
        dx[L[block]] = eps * rng.standard_normal(3)
        nav_t, sens_t, _, _ = _truth(nav, sens, dx, L)
        z1 = nhc_model(nav_t, L, 0.1, 1.0, sens_t)[0]
        lin = H @ dx
        np.testing.assert_allclose(z0 - z1, lin, atol=2e-3 * np.abs(lin).max() + 1e-12, err_msg=block)
    # the lateral row sees μ_z, the vertical row μ_x; μ_y (about the forward axis) is unobservable
    v_fwd = np.linalg.norm(nav[3:6])
    m = H[:, L["mount"]]
    assert abs(m[0, 2]) > 0.9 * v_fwd and abs(m[1, 0]) > 0.9 * v_fwd and np.abs(m[:, 1]).max() < 0.05 * v_fwd


def test_tc_H_with_lever_arm_and_time_offset_matches_finite_differences():
    """The TC pseudorange and range-rate rows project the same shifted antenna (tc._predict)."""
    from test_gnss_multi import GPS, SIGNALS, _simulate
    from test_tc_multi import SETTINGS, _true_state

    from insgnss_cli.estimation.measurements.tc import tc_epochs

    obs, epochs, eph, geph, r_e, v_e, bias, drift = _simulate(n_ep=1)
    keep = np.asarray(obs["system"]) == GPS
    ep = tc_epochs({k: v[keep] for k, v in obs.items()}, epochs, eph, SIGNALS, None, geph, ())[0]
    L = layout(17, "tc", estimate=("lever_arm", "time_offset"))
    nav = _true_state(r_e[0], v_e[0])
    sens = _sens(L)
    clock = np.array([bias[0], drift[0]])
    z0, H, _, _ = tc_model(nav, W_B, clock, L, LEVER, ep, SETTINGS, sens, F_B)
    rng = np.random.default_rng(9)
    for block, eps in (("lever", 0.05), ("dt_imu", 1e-3), ("att", 1e-4)):
        dx = np.zeros(L.n)
        dx[L[block]] = eps * rng.standard_normal(L[block].stop - L[block].start)
        nav_t, sens_t, w_t, f_t = _truth(nav, sens, dx, L)
        z1 = tc_model(nav_t, w_t, clock, L, LEVER, ep, SETTINGS, sens_t, f_t)[0]
        lin = H @ dx
        np.testing.assert_allclose(z0 - z1, lin, atol=5e-3 * np.abs(lin).max() + 1e-7, err_msg=block)


# ------------------------------------------------------------------ simulated drive
TRUE_LEVER = np.array([0.5, 1.2, 0.8])  # configs/scenarios/lever-offset-drive.yaml
TRUE_OFFSET = -0.1  # IMU tags shifted +0.1 s: imu.time_offset_s should be −0.1 (IMU time = tag + offset)


@pytest.fixture(scope="module")
def lever_drive(tmp_path_factory) -> Path:
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario
    from insgnss_cli.yamlio import load_model

    out = tmp_path_factory.mktemp("lever") / "drive"
    sc = load_model(Scenario, ROOT / "configs" / "scenarios" / "lever-offset-drive.yaml")
    assert np.allclose(sc.gnss.lever_arm_m, TRUE_LEVER)
    run_scenario(sc, out, ROOT / "configs" / "scenarios")
    with h5py.File(out / "trial.h5", "r+") as f:  # the simulator has no IMU latency of its own
        f["imu/t"][...] = f["imu/t"][()] + 0.1
    return out / "trial.h5"


def _process(trial: Path, out: Path, kind: str, *extra: str) -> tuple[dict, Path]:
    from insgnss_cli.config import Config
    from insgnss_cli.pipeline import run

    data = {"trial": str(trial), "reference": "trial",
            "filter": {"kind": kind, "coupling": "lc", "states": 15, "estimate": ["lever_arm", "time_offset"]},
            "imu": {"preset": "adis16488"}, "gnss": {"source": "bestpos", "lever_arm_m": [0.0, 0.0, 0.0]},
            "alignment": {"mode": "static", "static_span_s": 25.0},
            "output": {"dir": str(out), "plots": False}}
    for item in extra:
        key, value = item.split("=", 1)
        node = data
        *path, last = key.split(".")
        for p in path:
            node = node.setdefault(p, {})
        node[last] = json.loads(value)
    run(Config.model_validate(data))
    return json.loads((out / "report.json").read_text()), out / "solution.h5"


@pytest.mark.parametrize("kind", ["ekf", "ukf"])
def test_simulated_drive_recovers_lever_arm_and_time_offset(lever_drive, tmp_path, kind):
    """Neither the lever arm (0.5, 1.2, 0.8) m nor the IMU time offset (−0.1 s) is given: the
    filter recovers both within 3σ (report.json ``estimated``; the solution carries them)."""
    report, sol = _process(lever_drive, tmp_path / kind, kind, "smoother.enabled=true")
    est = report["estimated"]
    assert report["filter"]["estimate"] == ["lever_arm", "time_offset"]
    lev, off = est["lever_arm"], est["imu_time_offset"]
    value, sigma = np.array(lev["value"]), np.array(lev["sigma"])
    print(kind, "lever", value, "±", sigma, "offset", off["value"], "±", off["sigma"])
    assert np.all(np.abs(value - TRUE_LEVER) <= 3 * sigma), lev
    assert np.all(sigma[:2] < 0.15) and lev["observable"][:2] == [True, True]  # turns: x and y determined
    assert abs(off["value"] - TRUE_OFFSET) <= 3 * off["sigma"] and off["sigma"] < 0.02, off
    with h5py.File(sol) as f:
        g = f["solution"]
        assert g["lever_arm"].shape[1] == 3 and g["sigma_imu_time_offset"].shape == g["t"].shape
        assert math.isclose(float(g["imu_time_offset"][-1]), off["value"], rel_tol=1e-6)


def test_simulated_drive_tc_recovers_lever_arm_and_time_offset(lever_drive, tmp_path):
    """The same with the tightly coupled EKF (17 states): pseudoranges and range rates see the
    shifted antenna through the line of sight."""
    report, _ = _process(lever_drive, tmp_path / "tc", "ekf", 'filter.coupling="tc"', "filter.states=17",
                         "gnss.sigma_zenith_m=0.3")
    lev, off = report["estimated"]["lever_arm"], report["estimated"]["imu_time_offset"]
    print("tc lever", lev["value"], "±", lev["sigma"], "offset", off["value"], "±", off["sigma"])
    assert np.all(np.abs(np.array(lev["value"]) - TRUE_LEVER) <= 3 * np.array(lev["sigma"])), lev
    assert abs(off["value"] - TRUE_OFFSET) <= 3 * off["sigma"] and off["sigma"] < 0.02, off


def test_simulated_drive_recovers_mounting_with_nhc(lever_drive, tmp_path):
    """A configured mounting off by pitch 0.5°, yaw 1° (body = C·vehicle, C = I + [μ×]): with the
    NHC the filter finds μ_x and μ_z; μ_y (about the forward axis) stays at its prior."""
    from insgnss_cli.nav.frames import euler_to_C_b_l

    C = euler_to_C_b_l(0.0, math.radians(0.5), math.radians(1.0))
    mu = np.degrees([(C - C.T)[2, 1], (C - C.T)[0, 2], (C - C.T)[1, 0]]) / 2.0  # ≈ (0.5, 0, −1)°
    report, _ = _process(lever_drive, tmp_path / "mount", "ekf", 'filter.estimate=["mounting"]',
                         "imu.time_offset_s=-0.1", "gnss.lever_arm_m=[0.5, 1.2, 0.8]",
                         "imu.mounting_rpy_deg=[0, 0.5, 1.0]", "constraints.nhc.enabled=true")
    m = report["estimated"]["mounting"]
    value, sigma = np.array(m["value"]), np.array(m["sigma"])
    print("mounting", value, "±", sigma, "truth", mu)
    assert m["observable"] == [True, False, True] and np.all(sigma[[0, 2]] < 0.1)
    assert np.all(np.abs(value - mu)[[0, 2]] <= 3 * sigma[[0, 2]]), (value, sigma, mu)
    assert report["estimated"]["notes"] == ["mounting about the forward (y) axis is not observable from the NHC"]


def test_mounting_without_nhc_is_reported_not_observable(lever_drive, tmp_path):
    report, _ = _process(lever_drive, tmp_path / "nonhc", "ekf", 'filter.estimate=["mounting"]',
                         "imu.time_offset_s=-0.1", "smoother.enabled=false")
    est = report["estimated"]
    assert est["mounting"]["observable"] == [False, False, False] and est["source"] == "forward"
    assert "not observable without constraints.nhc" in est["notes"][0]


def test_estimate_config_is_checked():
    from pydantic import ValidationError

    from insgnss_cli.config import FilterCfg

    with pytest.raises(ValidationError, match="twice"):
        FilterCfg.model_validate({"estimate": ["lever_arm", "lever_arm"]})
    with pytest.raises(ValidationError, match="scale_factor"):
        FilterCfg.model_validate({"estimate": ["scale_factor"]})
    assert FilterCfg.model_validate({"kind": "ukf", "estimate": ["lever_arm", "time_offset", "mounting"]})
