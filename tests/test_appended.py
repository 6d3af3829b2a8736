"""States appended to the INS filter outside the compiled propagation (estimation/appended.py): the three
kept blocks must equal the full augmented filter's covariance after a time step, a clone and a joint
update; the UKF's statistical linearisation must give back a linear model exactly; gnss.carrier's
one-line errors."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.estimation.appended import AppendedStates
from insgnss_cli.estimation.ekf import Innovation, apply_update


def _spd(rng, n):
    A = rng.normal(size=(n, n))
    return A @ A.T + n * np.eye(n)


def _with_states(rng, n, m):
    P_full = _spd(rng, n + m)
    st = AppendedStates(n, m + 2)  # two inactive states: never in the joint covariance
    st.active[:m] = True
    st.P_xb[:, :m], st.P_bb[:m, :m] = P_full[:n, n:], P_full[n:, n:]
    st.q[:m] = rng.uniform(0.1, 1.0, m)
    return P_full, st


def test_time_step_equals_the_augmented_transition():
    rng = np.random.default_rng(1)
    n, m, dt = 5, 3, 0.7
    P_full, st = _with_states(rng, n, m)
    phi, Q = np.eye(n) + 0.1 * rng.normal(size=(n, n)), 0.01 * _spd(rng, n)
    P = P_full[:n, :n].copy()
    P[:, :] = phi @ P @ phi.T + Q  # the kernels' step of the INS block
    st.propagate(phi, dt)
    F = np.eye(n + m)
    F[:n, :n] = phi
    Qf = np.zeros((n + m, n + m))
    Qf[:n, :n], Qf[n:, n:] = Q, np.diag(st.q[:m] ** 2 * dt)
    want = F @ P_full @ F.T + Qf
    got, cols = st.joint(P)
    assert list(cols) == [0, 1, 2]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_joint_update_and_store_equal_the_augmented_update():
    rng = np.random.default_rng(2)
    n, m = 4, 3
    P_full, st = _with_states(rng, n, m)
    P = P_full[:n, :n].copy()
    H, R, z = rng.normal(size=(2, n + m)), np.diag([0.3, 0.2]), rng.normal(size=2)
    want = P_full.copy()
    res_want = apply_update(want, Innovation.linear(want, z, H, R, ["a", "b"]), None)
    Pj, c = st.joint(P)
    res = apply_update(Pj, Innovation.linear(Pj, z, H, R, ["a", "b"]), None)
    st.store(Pj, c, P)
    x_before = st.x.copy()
    st.feedback(res.dx[n:], c)
    np.testing.assert_allclose(st.joint(P)[0], want, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(x_before[:m] - st.x[:m], res_want.dx[n:], rtol=1e-12)


def test_clone_has_the_covariance_of_the_linear_function_it_copies():
    rng = np.random.default_rng(3)
    n, m = 6, 2
    P_full, st = _with_states(rng, n, m)
    P = P_full[:n, :n]
    J = rng.normal(size=(2, n))
    st.clone([m, m + 1], np.array([5.0, -3.0]), J, P)  # the two so far inactive states := J δx
    T = np.zeros((n + m + 2, n + m))
    T[: n + m, : n + m] = np.eye(n + m)
    T[n + m :, :n] = J
    got, cols = st.joint(P)
    assert list(cols) == [0, 1, 2, 3]
    np.testing.assert_allclose(got, T @ P_full @ T.T, rtol=1e-12, atol=1e-12)
    assert np.all(st.x[m:] == [5.0, -3.0]) and np.all(st.q[m:] == 0.0)


def test_restart_and_drop_clear_the_correlations():
    rng = np.random.default_rng(4)
    P_full, st = _with_states(rng, 4, 3)
    st.reset([1], 2.5, 3.0, 0.2)
    Pj, _ = st.joint(P_full[:4, :4])
    assert np.all(Pj[5, np.arange(7) != 5] == 0.0) and Pj[5, 5] == 9.0 and st.x[1] == 2.5
    st.drop([0])
    assert list(st.cols()) == [1, 2] and np.all(st.P_xb[:, 0] == 0.0)
    assert np.all(np.linalg.eigvalsh(st.joint(P_full[:4, :4])[0]) > 0)


def test_unscented_innovation_of_a_linear_model_becomes_that_model():
    """For z = H_x δx + H_b δb the UKF's Pxz is −P H_xᵀ and its S is H_x P H_xᵀ + R: the joint form
    must give back H_x, R and the augmented S exactly."""
    rng = np.random.default_rng(5)
    n, m = 5, 2
    P_full, st = _with_states(rng, n, m)
    P = P_full[:n, :n]
    H_x, H_b, R = rng.normal(size=(3, n)), rng.normal(size=(3, m)), np.diag([0.1, 0.2, 0.3])
    inn = Innovation(np.ones(3), H_x @ P @ H_x.T + R, R, ["x"] * 3, Pxz=-P @ H_x.T, H_b=H_b)
    Pj, _ = st.joint(P)
    lin = inn.joint(P, Pj)
    np.testing.assert_allclose(lin.H, np.hstack((H_x, H_b)), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(lin.R, R, atol=1e-10)
    H = np.hstack((H_x, H_b))
    np.testing.assert_allclose(lin.S, H @ P_full @ H.T + R, rtol=1e-10)


@pytest.mark.parametrize("sets, needle", [
    (["filter.coupling=lc", "gnss.carrier=rtk"], "gnss.carrier: rtk needs filter.coupling: tc"),
    (["filter.coupling=tc", "gnss.carrier=rtk", "filter.states=17"], "trial has no /base/obs"),
])  # fmt: skip
def test_carrier_bad_settings_end_in_one_line(sets, needle, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    cmd = [sys.executable, "-m", "insgnss_cli", "process", str(root / "configs" / "demo.yaml"),
           "--set", f"output.dir={tmp_path / 'out'}", "--set", "output.plots=false"]
    for s in sets:
        cmd += ["--set", s]
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=root)
    assert p.returncode == 2, p.stderr
    assert needle in p.stderr and "Traceback" not in p.stderr, p.stderr
    errors = [line for line in p.stderr.splitlines() if not line.startswith("note:")]  # (a cold numba cache says so)
    assert len(errors) == 1 and errors[0].startswith("insgnss: error: gnss.carrier"), p.stderr
    assert not (tmp_path / "out").exists()
