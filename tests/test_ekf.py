"""Loosely coupled EKF: Jacobians against finite differences, feedback, configuration errors,
and the filter on simulated (known truth) and real data."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, shared_file

from insgnss_cli.config import load_config
from insgnss_cli.errors import FilterDivergence, InputError
from insgnss_cli.estimation.ekf import Innovation, apply_update, check_health, feedback
from insgnss_cli.estimation.kernels import _compensate
from insgnss_cli.estimation.measurements.lc import LcMeasurement, lc_epochs, lc_model, lc_prediction
from insgnss_cli.estimation.measurements.nhc import nhc_model
from insgnss_cli.estimation.measurements.zupt import standstill, zupt_model
from insgnss_cli.estimation.process import ProcessNoise, discretize, process_matrices
from insgnss_cli.estimation.states import layout
from insgnss_cli.nav.earth import geodetic_to_ecef
from insgnss_cli.nav.frames import euler_to_q_b_e, quat_multiply, quat_to_dcm, quat_to_rotvec, rotvec_to_quat
from insgnss_cli.nav.strapdown import strapdown_step
from insgnss_cli.pipeline import run
from insgnss_cli.store import Trial

DT = 0.005
F_B = np.array([0.3, 1.2, 9.9])  # body specific force [m/s²]
W_B = np.array([0.01, -0.02, 0.15])  # body rate [rad/s]
NOISE = ProcessNoise(vrw=1e-3, arw=1e-4, ba_sigma=1e-3, ba_tau_s=300, bg_sigma=1e-5, bg_tau_s=300,
                     sa_sigma=1e-3, sg_sigma=1e-3)


def _nav0() -> np.ndarray:
    lat, lon = np.radians(45.0), np.radians(7.6)
    r = geodetic_to_ecef(lat, lon, 250.0)
    q = euler_to_q_b_e(np.radians(2.0), np.radians(-3.0), np.radians(40.0), lat, lon)
    v = quat_to_dcm(q) @ np.array([0.0, 12.0, 0.3])
    return np.concatenate((r, v, q))


def _mechanize(nav: np.ndarray, sens: np.ndarray, steps: int) -> np.ndarray:
    """Nonlinear propagation with sensor errors ``sens`` left in the compensated output."""
    nav = nav.copy()
    prev = np.zeros(6)
    for _ in range(steps):
        # true increments corrupted by the residual sensor errors: x̃ = (1 + s)x + b dt
        dth = (1.0 + sens[15:18]) * W_B * DT + (sens[3:6] + sens[9:12]) * DT
        dv = (1.0 + sens[12:15]) * F_B * DT + (sens[0:3] + sens[6:9]) * DT
        dth_c, dv_c = _compensate(dth, dv, DT, np.zeros(18))
        r, v, q = strapdown_step(nav[0:3], nav[3:6], nav[6:10], prev[0:3], prev[3:6], dth_c, dv_c, DT)
        nav = np.concatenate((r, v, q))
        prev = np.concatenate((dth_c, dv_c))
    return nav


def _perturb(nav: np.ndarray, dx: np.ndarray, L) -> tuple[np.ndarray, np.ndarray]:
    """Apply an error δx (estimate − truth) to a true state: the 'estimate' and its sensor residuals."""
    est = nav.copy()
    est[0:3] += dx[L["pos"]]
    est[3:6] += dx[L["vel"]]
    est[6:10] = quat_multiply(rotvec_to_quat(dx[L["att"]]), nav[6:10])  # Ĉ = (I + [ψ×])C
    sens = np.zeros(18)
    for block, i in (("ba", 0), ("bg", 3), ("ba_ton", 6), ("bg_ton", 9), ("sa", 12), ("sg", 15)):
        if block in L:
            sens[i : i + 3] = dx[L[block]]
    return est, sens


def _error(est: np.ndarray, nav: np.ndarray) -> np.ndarray:
    q_err = quat_multiply(est[6:10], np.array([nav[6], -nav[7], -nav[8], -nav[9]]))
    return np.concatenate((est[0:3] - nav[0:3], est[3:6] - nav[3:6], quat_to_rotvec(q_err)))


@pytest.mark.parametrize("states", [15, 27])
def test_phi_matches_finite_differences_of_the_mechanization(states):
    L = layout(states, "lc")
    nav = _nav0()
    steps = 200  # 1 s
    rng = np.random.default_rng(1)
    scale = {"pos": 0.5, "vel": 0.05, "att": 2e-3, "ba": 0.01, "bg": 1e-4, "ba_ton": 0.01, "bg_ton": 1e-4,
             "sa": 1e-3, "sg": 1e-3}
    # Φ over 1 s as the filter builds it: products of 0.05 s steps, F at the end of each step
    Phi, truth = np.eye(L.n), nav
    for _ in range(steps // 10):
        truth = _mechanize(truth, np.zeros(18), 10)
        F, Qc = process_matrices(L, NOISE, truth[0:3], quat_to_dcm(truth[6:10]), F_B, W_B)
        Phi = discretize(F, Qc, 10 * DT)[0] @ Phi
    for block in scale:
        if block not in L:
            continue
        dx = np.zeros(L.n)
        dx[L[block]] = scale[block] * rng.standard_normal(3)
        est, sens = _perturb(nav, dx, L)
        propagated = _mechanize(est, sens, steps)
        measured = _error(propagated, truth)
        predicted = (Phi @ dx)[:9]
        err = np.abs(measured - predicted)
        tol = 0.03 * np.abs(predicted) + np.array([2e-3] * 3 + [2e-4] * 3 + [2e-6] * 3)
        assert np.all(err < tol), (block, measured, predicted)


@pytest.mark.parametrize("states", [15, 27])
def test_lc_H_matches_finite_differences(states):
    L = layout(states, "lc")
    nav, lever, omega = _nav0(), np.array([0.3, -0.5, 1.2]), np.array([0.02, -0.01, 0.3])
    meas = LcMeasurement(0.0, np.zeros(3), np.zeros(3), np.eye(3), np.eye(3))
    _, H, _, kinds = lc_model(nav, omega, L, lever, meas)
    r0, v0 = lc_prediction(nav, omega, lever)
    rng = np.random.default_rng(2)
    for block, eps in (("pos", 0.1), ("vel", 0.01), ("att", 1e-4), ("bg", 1e-5)):
        dx = np.zeros(L.n)
        dx[L[block]] = eps * rng.standard_normal(3)
        est, sens = _perturb(nav, dx, L)
        omega_est = omega + sens[3:6]  # the gyro residual shows in the compensated rate
        r1, v1 = lc_prediction(est, omega_est, lever)
        np.testing.assert_allclose(np.concatenate((r1 - r0, v1 - v0)), H @ dx, atol=1e-3 * eps + 1e-9)


def test_nhc_H_matches_finite_differences():
    L = layout(15, "lc")
    nav = _nav0()
    z0, H, _, _ = nhc_model(nav, L, 0.1, 1.0)
    rng = np.random.default_rng(3)
    for block, eps in (("vel", 0.01), ("att", 1e-4)):
        dx = np.zeros(L.n)
        dx[L[block]] = eps * rng.standard_normal(3)
        est, _ = _perturb(nav, dx, L)
        z1 = nhc_model(est, L, 0.1, 1.0)[0]
        np.testing.assert_allclose(z1 - z0, H @ dx, atol=1e-3 * eps * 12)


@pytest.mark.parametrize("consider", [False, True])
def test_update_equals_the_textbook_joseph_and_ukf_forms(consider):
    """The compiled update (products of the rank-m K H first) against the explicit formulas:
    Joseph (I − KH) P (I − KH)ᵀ + K R Kᵀ with K = P Hᵀ S⁻¹, and the UKF's P + K Pxzᵀ + Pxz Kᵀ + K S Kᵀ
    with K = −Pxz S⁻¹; consider states' gain rows zeroed (Schmidt–Kalman)."""
    rng = np.random.default_rng(3)
    n, m = 27, 6
    A = rng.normal(size=(n, n))
    P0 = A @ A.T + n * np.eye(n)
    H = np.zeros((m, n))
    H[:, :9], H[:, 12:15] = rng.normal(size=(m, 9)), rng.normal(size=(m, 3))
    R, z = np.diag(rng.uniform(0.5, 2.0, m)), rng.normal(size=m)
    mask = np.zeros(n, bool)
    mask[21:] = consider
    S = H @ P0 @ H.T + R
    K = P0 @ H.T @ np.linalg.inv(S)
    K[mask] = 0.0
    I_KH = np.eye(n) - K @ H
    P = P0.copy()
    res = apply_update(P, Innovation.linear(P, z, H, R, ["pos"] * m), None, mask)
    assert res.accepted and np.isclose(res.nis, z @ np.linalg.solve(S, z), rtol=1e-12)
    np.testing.assert_allclose(res.dx, K @ z, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(P, I_KH @ P0 @ I_KH.T + K @ R @ K.T, rtol=1e-11, atol=1e-12)
    assert np.array_equal(P, P.T)
    Pxz = -P0 @ H.T  # the UKF form with the linear model's cross-covariance
    P = P0.copy()
    res = apply_update(P, Innovation(z, S, R, ["pos"] * m, Pxz=Pxz), None, mask)
    K = -Pxz @ np.linalg.inv(S)
    K[mask] = 0.0
    np.testing.assert_allclose(P, P0 + K @ Pxz.T + Pxz @ K.T + K @ S @ K.T, rtol=1e-11, atol=1e-12)
    np.testing.assert_allclose(res.dx, K @ z, rtol=1e-11, atol=1e-13)
    gated = apply_update(P0.copy(), Innovation.linear(P0, z, H, R, ["pos"] * m), 0.5 * res.nis)
    assert not gated.accepted and not gated.dx.any()


def test_epochs_that_share_a_time_are_all_processed(tmp_path):
    """NHC at 1 Hz falls on the 1 Hz GNSS epochs: both updates run (none is dropped as 'already
    there'), and the alignment epoch's fix, which set the initial state, is not used again."""
    cfg, _ = load_config(ROOT / "configs" / "demo.yaml", [
        "constraints.nhc.enabled=true", "constraints.nhc.rate_hz=1", "constraints.nhc.min_speed_m_s=0",
        "gnss.outages=[]", f"output.dir={tmp_path}", "output.plots=false"])
    r = run(cfg).report
    pos = Trial(next((tmp_path / ".cache").glob("trial-*.h5")))["gnss/pos"]
    t_start = r["alignment"]["start_t"]
    after_start = int(((pos["t"] > t_start) & (pos["sol_status"] == 0)).sum())
    counts = r["innovations"]
    assert counts["pos_n"]["count"] == after_start
    assert counts["nhc_x"]["count"] >= after_start  # every second from the start, GNSS or not
    assert r["update_counts"]["tested"] == counts["pos_n"]["count"] + counts["nhc_x"]["count"]


def test_nhc_rows_take_their_own_sigma():
    L = layout(15, "lc")
    _, _, R, _ = nhc_model(_nav0(), L, (0.05, 0.2), 1.0)
    np.testing.assert_allclose(np.diag(R), [0.05**2, 0.2**2])
    assert nhc_model(_nav0(), L, 0.1, 1.0)[2][1, 1] == pytest.approx(0.01)


@pytest.mark.parametrize("states", [15, 27])
def test_zupt_zaru_H_matches_finite_differences(states):
    L = layout(states, "lc")
    nav, omega = _nav0(), np.array([0.002, -0.001, 0.003])
    nav[3:6] = [0.01, -0.02, 0.005]  # (nearly) at rest
    z0, H, R, kinds = zupt_model(nav, omega, L, 0.02, np.full(3, 1e-3))
    assert kinds == ["zupt"] * 3 + ["zaru"] * 3 and R.shape == (6, 6)
    rng = np.random.default_rng(4)
    for block, eps in (("vel", 0.01), ("att", 1e-3), ("bg", 1e-5)):
        dx = np.zeros(L.n)
        dx[L[block]] = eps * rng.standard_normal(3)
        est, sens = _perturb(nav, dx, L)
        z1 = zupt_model(est, omega + sens[3:6], L, 0.02, np.full(3, 1e-3))[0]
        np.testing.assert_allclose(z1 - z0, H @ dx, atol=1e-3 * eps + 1e-12)
    assert zupt_model(nav, omega, L, 0.02, None)[1].shape == (3, L.n)  # ZUPT alone


def test_standstill_detector_is_causal_and_separates_rest_from_driving():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 20.0, 0.01)
    f = np.tile([0.0, 0.0, 9.8], (len(t), 1)) + 0.03 * rng.standard_normal((len(t), 3))
    w = 0.002 * rng.standard_normal((len(t), 3))
    moving = (t >= 8.0) & (t < 12.0)
    f[moving] += 0.5 * rng.standard_normal((moving.sum(), 3))  # road vibration
    still, s_w = standstill(t, w * 0.01, f * 0.01, 2.0, 0.15, np.radians(2.0))
    assert not still[t < 2.0].any()  # no full window yet
    assert still[(t >= 2.0) & (t < 8.0)].all()
    assert not still[(t >= 8.3) & (t < 12.0)].any()  # flagged moving within a few samples of vibration
    assert not still[(t >= 12.0) & (t < 13.5)].any()  # the trailing window still holds vibration
    assert still[t >= 14.0].all() and s_w.shape == (len(t), 3)


def test_velocity_latency_splits_the_lc_epoch():
    L = layout(15, "lc")
    nav, lever, omega = _nav0(), np.array([0.3, -0.5, 1.2]), np.array([0.02, -0.01, 0.3])
    m = LcMeasurement(10.0, np.zeros(3), np.zeros(3), np.eye(3), 2.0 * np.eye(3), 9)
    z, H, R, _ = lc_model(nav, omega, L, lever, m)
    eps = lc_epochs([m], L, lever, 0.125)
    zv, Hv, Rv, kinds = eps[0].model(nav, omega, None)  # the velocity, at its validity time
    np.testing.assert_allclose(zv, z[3:])
    np.testing.assert_allclose(Hv, H[3:])
    assert kinds == ["vel"] * 3 and np.all(Rv == 2.0 * np.eye(3))
    assert [e.t for e in eps] == [9.875, 10.0] and [e.n_sats for e in eps] == [9, 9]
    assert eps[1].model(nav, omega, None)[3] == ["pos"] * 3
    assert [e.t for e in lc_epochs([m], L, lever, 0.0)] == [10.0]


def test_feedback_and_reset_leave_the_total_state_unchanged():
    L = layout(27, "lc")
    nav = _nav0()
    dx = np.zeros(L.n)
    dx[L["pos"]], dx[L["vel"]], dx[L["att"]] = [1.0, -2.0, 0.5], [0.1, 0.0, -0.2], [1e-3, -2e-3, 5e-3]
    est, _ = _perturb(nav, dx, L)  # an estimate that is off by dx
    sens = np.zeros(18)
    feedback(est, sens, dx, L)  # correcting by the estimated error recovers the truth
    np.testing.assert_allclose(est[0:6], nav[0:6], atol=1e-9)
    np.testing.assert_allclose(np.abs(quat_multiply(est[6:10], nav[6:10] * [1, -1, -1, -1])), [1, 0, 0, 0],
                               atol=1e-12)


@pytest.mark.parametrize("override, fragment", [
    ("filter.kind=kalman", "filter.kind"),
    ("filter.states=17", "states 17 does not fit coupling 'lc'"),
    ("gnss.outages={first_s: 60, every_s: 10, length_s: 30}", "length_s"),
    ("gnss.lever_arm=[0,0,1]", "gnss.lever_arm: unknown key"),
    ("imu.arw_deg_rt_h=-1", "imu.arw_deg_rt_h"),
])
def test_invalid_config_values_name_key_and_value(override, fragment):
    with pytest.raises(InputError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        load_config(ROOT / "configs" / "demo.yaml", [override])


def test_process_cli_bad_yaml_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("filter: {kind: ekf\n  states: [15\n")
    r = subprocess.run([sys.executable, "-m", "insgnss_cli", "process", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "bad.yaml:" in r.stderr


def test_print_schema_is_json():
    r = subprocess.run([sys.executable, "-m", "insgnss_cli", "process", "--print-schema"],
                       capture_output=True, text=True, check=True)
    schema = json.loads(r.stdout)
    assert "filter" in schema["properties"] and schema["additionalProperties"] is False


# ---------------------------------------------------------------- runs on data
SAMPLE_OUTAGES = "gnss.outages=[[255, 275], [300, 320], [333, 363]]"  # the sample's own GNSS gaps


@pytest.fixture(scope="module")
def sample_runs(tmp_path_factory):
    out = {}
    for states in (15, 27):
        d = tmp_path_factory.mktemp(f"ekf{states}")
        cfg, _ = load_config(ROOT / "configs" / "demo.yaml", [f"filter.states={states}", f"output.dir={d}",
                                                              "output.plots=false", SAMPLE_OUTAGES,
                                                              "output.skip_s=30"])  # after convergence
        out[states] = run(cfg).report
    return out


def test_sample_drive_27_states_beat_15_when_scale_factors_are_wrong(sample_runs):
    r15, r27 = sample_runs[15], sample_runs[27]
    assert r27["rms"]["position_horizontal_m"] < r15["rms"]["position_horizontal_m"]
    assert r27["rms"]["attitude_deg"][2] < r15["rms"]["attitude_deg"][2]  # heading
    assert r27["outage_horizontal_drift_rms_m"] < r15["outage_horizontal_drift_rms_m"]
    assert r27["rms"]["position_horizontal_m"] < 1.0 and r27["rms"]["attitude_deg"][2] < 0.3


@pytest.mark.parametrize("states", [15, 27])
@pytest.mark.parametrize("block", ["position", "velocity", "attitude"])
def test_sample_drive_filters_are_consistent(sample_runs, states, block):
    """NEES within the two-sided 95 % χ²(3) interval over ≥ 90 % of epochs after convergence
    (15 states: the scale factors are consider states, see estimation/states.py)."""
    nees = sample_runs[states]["nees"][block]
    assert nees["fraction_within"] >= 0.9, nees


def test_plain_15_state_filter_is_overconfident_in_attitude(tmp_path):
    """Without the consider states the 15-state filter ignores the scale factors the simulated IMU
    has: its attitude NEES leaves the interval (too high) far more often than 10 % of the epochs."""
    cfg, _ = load_config(ROOT / "configs" / "demo.yaml", ["filter.consider_scale_factors=false", SAMPLE_OUTAGES,
                                                          f"output.dir={tmp_path}", "output.plots=false",
                                                          "output.skip_s=30"])
    nees = run(cfg).report["nees"]["attitude"]
    assert nees["fraction_within"] < 0.8, nees


def test_report_json_has_the_contract_fields(sample_runs):
    r = sample_runs[15]
    contract = {k: r["filter"][k] for k in ("kind", "coupling", "states")}
    assert contract == {"kind": "ekf", "coupling": "lc", "states": 15}
    assert r["filter"]["consider_states"] == ["sa", "sg"]  # beyond the contract's "at least"
    assert len(r["rms"]["position_enu_m"]) == 3 and len(r["rms"]["attitude_deg"]) == 3
    assert len(r["max"]["position_enu_m"]) == 3
    assert [o["start_s"] for o in r["outages"]] == [255.0, 300.0, 333.0]
    assert r["timing"]["data_s"] > 300 and r["timing"]["realtime_factor"] > 0


REAL = "rtklibexplorer-gnss-imu/drive_0708/imu_1934.csv"
AUTHOR_DRIFT = {10: 2.05, 30: 19.0}  # the dataset author's own forward LC filter (issue text)
TARGET_DRIFT = {10: 1.5, 30: 12.0}


def _real_drift(length: int, tmp_path: Path) -> float:
    shared_file(REAL)
    cfg, _ = load_config(ROOT / "configs" / "rtklibexplorer-drive.yaml", [
        f"gnss.outages={{first_s: 60, every_s: 60, length_s: {length}}}", f"output.dir={tmp_path}",
        "output.plots=false"])
    return run(cfg).report["outage_horizontal_drift_rms_m"]


@pytest.mark.parametrize("length", [10, 30])
def test_real_drive_outage_drift_beats_the_dataset_authors_filter(length, tmp_path):
    assert _real_drift(length, tmp_path) < AUTHOR_DRIFT[length]


@pytest.mark.parametrize("length", [10, 30])
def test_real_drive_outage_drift_meets_the_issue_target(length, tmp_path):
    """1.29 m and 7.74 m measured (docs/real-data-lc.md)."""
    assert _real_drift(length, tmp_path) <= TARGET_DRIFT[length]


@pytest.mark.parametrize("config", sorted((ROOT / "configs").glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_config_validates(config):
    """Process configs validate as such; batch files (with `trials:`) as score batches."""
    import yaml

    from insgnss_cli.commands.score import Batch
    from insgnss_cli.yamlio import load_model

    if "trials" in yaml.safe_load(config.read_text()):
        assert load_model(Batch, config).configs
        return
    cfg, _ = load_config(config)
    assert cfg.filter.states in (15, 17, 27, 29)


def test_check_health_names_the_first_bad_block_and_the_runaway_position():
    """Healthy passes; a NaN or negative variance names its block (the first one), a NaN state and a
    position σ beyond the limit say so, each with the epoch."""
    L = layout(27, "lc")
    P, nav = np.eye(L.n) * 4.0, np.r_[geodetic_to_ecef(0.5, 0.1, 10.0), np.zeros(3), 1.0, 0.0, 0.0, 0.0]
    check_health(P, nav, L, 1.0, 3.0)  # σ = 2 m ≤ 3 m
    with pytest.raises(FilterDivergence, match=r"position σ ran away to 2 m"):
        check_health(P, nav, L, 1.0, 1.5)
    for index, block in ((L["bg"].start + 1, "bg"), (L["att"].start, "att")):
        bad = P.copy()
        bad[index, index] = np.nan if block == "bg" else -1e-9
        bad[L["sa"].start, L["sa"].start] = np.inf  # a later bad block is not the one named
        with pytest.raises(FilterDivergence, match=f"block {block}") as info:
            check_health(bad, nav, L, 12.5, 1e9)
        assert info.value.where == "t = 12.500 s"
    broken = nav.copy()
    broken[4] = np.nan
    with pytest.raises(FilterDivergence, match="not finite"):
        check_health(P, broken, L, 1.0, 1e9)
