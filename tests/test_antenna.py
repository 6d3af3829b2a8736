"""The compiled antenna model (estimation/measurements/antenna.py): its prediction and Jacobian
against the numpy formulation it replaced (to 1e-12) and against central differences of the
prediction, for LC and TC layouts with and without the estimated lever arm and time offset; the
batch of candidates against one state at a time."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.estimation.ekf import feedback
from insgnss_cli.estimation.measurements.antenna import antenna_jacobian, antenna_states
from insgnss_cli.estimation.states import PAR_DT, PAR_LEVER, SENS_PARAMS, StateLayout, layout
from insgnss_cli.nav.earth import OMEGA_IE_E, geodetic_to_ecef, gravity_ecef
from insgnss_cli.nav.frames import cross, euler_to_q_b_e, quat_to_dcm, skew

F_B = np.array([0.8, 1.5, 9.9])  # compensated specific force [m/s²]
W_B = np.array([0.02, -0.01, 0.3])  # body rate [rad/s]
LEVER = np.array([0.3, -0.5, 1.2])  # configured lever arm [m]
LAYOUTS = {
    "lc15": layout(15, "lc"),
    "lc27": layout(27, "lc"),
    "lc15-consider": layout(15, "lc", consider_scale_factors=True),
    "lc27-lever-dt": layout(27, "lc", estimate=("lever_arm", "time_offset")),
    "lc15-lever": layout(15, "lc", estimate=("lever_arm",)),
    "tc29-lever-dt-isb": layout(29, "tc", isb_systems=(3,), estimate=("lever_arm", "time_offset", "mounting")),
    "tc17-dt": layout(17, "tc", estimate=("time_offset",)),
}


def _nav(heading_deg: float = 40.0) -> np.ndarray:
    lat, lon = np.radians(45.0), np.radians(7.6)
    q = euler_to_q_b_e(np.radians(2.0), np.radians(-3.0), np.radians(heading_deg), lat, lon)
    v = quat_to_dcm(q) @ np.array([0.4, 12.0, 0.3])
    return np.concatenate((geodetic_to_ecef(lat, lon, 250.0), v, q))


def _sens(L: StateLayout, tau: float = -0.08) -> np.ndarray:
    sens = np.zeros(L.sens_width())
    sens[0:3], sens[3:6] = [0.02, -0.01, 0.03], [1e-4, -2e-4, 5e-5]
    if L.sens_width() >= SENS_PARAMS:
        sens[PAR_LEVER : PAR_LEVER + 3] = [0.1, -0.2, 0.05]
        sens[PAR_DT] = tau if "dt_imu" in L else 0.0
    return sens


def _old_formulation(nav: np.ndarray, w: np.ndarray, lever_b: np.ndarray, sens: np.ndarray, f: np.ndarray,
                     L: StateLayout) -> tuple[np.ndarray, np.ndarray]:
    """The numpy model the kernel replaced (antenna, antenna_jacobians of the former antenna.py), with
    the scale-factor columns of the time-offset shift it lacked: ([r̂_a, v̂_a], H (6, n))."""
    Om = skew(OMEGA_IE_E)
    tau = None
    if len(sens) >= SENS_PARAMS:
        lever_b, tau = lever_b + sens[PAR_LEVER : PAR_LEVER + 3], sens[PAR_DT]
    C = quat_to_dcm(nav[6:10])
    Cl = (C @ lever_b[:, None])[:, 0]
    wl = cross(w, lever_b)
    a = (C @ wl[:, None])[:, 0]
    v = nav[3:6] + a - cross(OMEGA_IE_E, Cl)
    r = nav[0:3] + Cl
    Cl_x, l_x = skew(Cl), skew(lever_b)
    H_pos, H_vel = np.zeros((3, L.n)), np.zeros((3, L.n))
    H_pos[:, L["pos"]], H_pos[:, L["att"]] = np.eye(3), -Cl_x
    H_vel[:, L["vel"]], H_vel[:, L["att"]] = np.eye(3), -skew(a) + Om @ Cl_x
    gyro = -C @ l_x
    H_vel[:, L["bg"]] = gyro
    if "bg_ton" in L:
        H_vel[:, L["bg_ton"]] = gyro
    if "sg" in L:
        H_vel[:, L["sg"]] = gyro * w
    if "lever" in L:
        H_pos[:, L["lever"]] = C
        H_vel[:, L["lever"]] = C @ skew(w) - Om @ C
    if tau is not None:
        f_acc = f + cross(w, wl)
        acc = ((C @ f_acc[:, None])[:, 0] + gravity_ecef(nav[0:3]) - 2.0 * cross(OMEGA_IE_E, nav[3:6])
               - 2.0 * cross(OMEGA_IE_E, a) + cross(OMEGA_IE_E, cross(OMEGA_IE_E, Cl)))
        if tau != 0.0:
            W = skew(w)
            J_acc = np.zeros((3, L.n))
            J_acc[:, L["vel"]], J_acc[:, L["att"]] = -2.0 * Om, -skew(C @ f_acc)
            J_w = C @ (-skew(wl) - W @ l_x) + 2.0 * Om @ C @ l_x
            for block, J in (("ba", C), ("ba_ton", C), ("bg", J_w), ("bg_ton", J_w)):
                if block in L:
                    J_acc[:, L[block]] = J
            if "lever" in L:
                J_acc[:, L["lever"]] = C @ W @ W - 2.0 * Om @ C @ W + Om @ Om @ C
            if "sa" in L:  # δs_a scales f̂ (+ g_b for consider states), δs_g scales ω̂, as in F
                g_b = np.zeros(3) if "ba_ton" in L else C.T @ gravity_ecef(nav[0:3])
                J_acc[:, L["sa"]], J_acc[:, L["sg"]] = C * (f + g_b), J_w * w
            H_pos, H_vel = H_pos - tau * H_vel, H_vel - tau * J_acc
        if "dt_imu" in L:
            H_pos[:, L["dt_imu"].start], H_vel[:, L["dt_imu"].start] = -v, -acc
        r, v = r - v * tau, v - acc * tau
    return np.concatenate((r, v)), np.vstack((H_pos, H_vel))


@pytest.mark.parametrize("name", LAYOUTS)
def test_kernel_equals_the_numpy_formulation(name):
    L = LAYOUTS[name]
    for heading in (40.0, -130.0):
        nav, sens = _nav(heading), _sens(L)
        x_a, H = antenna_jacobian(nav, W_B, LEVER, sens, F_B, L)
        x_old, H_old = _old_formulation(nav, W_B, LEVER, sens, F_B, L)
        np.testing.assert_allclose(x_a, x_old, rtol=1e-12, atol=0)
        np.testing.assert_allclose(H, H_old, rtol=1e-12, atol=1e-12 * np.abs(H_old).max())
    x_none, H_none = antenna_jacobian(nav, W_B, LEVER, None, None, L)  # no parameter vector at all
    x_old, H_old = _old_formulation(nav, W_B, LEVER, np.zeros(0), F_B, L)
    np.testing.assert_allclose(x_none, x_old, rtol=1e-12, atol=0)
    np.testing.assert_allclose(H_none, H_old, rtol=1e-12, atol=1e-12 * np.abs(H_old).max())


def _perturbed(nav: np.ndarray, sens: np.ndarray, dx: np.ndarray, L: StateLayout) -> np.ndarray:
    """[r_a, v_a] of the state an error δx (estimate − truth) points to, with its compensated
    rates: the residual gyro/accelerometer errors leave ω̂ − δb_g − δb_g,ton − diag(ω̂)δs_g and
    f̂ − δb_a − δb_a,ton − diag(f̂)δs_a in the truth's compensated output."""
    nav_t, sens_t = nav.copy(), sens.copy()
    feedback(nav_t, sens_t, dx, L)
    w_t, f_t = W_B - dx[L["bg"]], F_B - dx[L["ba"]]
    if "bg_ton" in L:
        w_t, f_t = w_t - dx[L["bg_ton"]], f_t - dx[L["ba_ton"]]
    if "sg" in L:
        w_t, f_t = w_t - W_B * dx[L["sg"]], f_t - F_B * dx[L["sa"]]
    return antenna_states(nav_t[None, :], w_t, LEVER, sens_t[None, :], f_t)[0]


@pytest.mark.parametrize("name", LAYOUTS)
def test_jacobian_equals_central_differences_of_the_prediction(name):
    """H e_j ≈ (h(x(−ε e_j)) − h(x(+ε e_j))) / 2ε, x(δx) the state of error δx; column by column."""
    L = LAYOUTS[name]
    nav, sens = _nav(), _sens(L)
    _, H = antenna_jacobian(nav, W_B, LEVER, sens, F_B, L)
    scale = np.abs(H).max(axis=1)
    # steps large enough that rounding of the ECEF position (~1e-9 m) stays below 1e-6 of a column
    eps = {"pos": 1.0, "vel": 1e-2, "att": 1e-3, "ba": 1e-2, "bg": 1e-4, "ba_ton": 1e-2, "bg_ton": 1e-4,
           "sa": 1e-3, "sg": 1e-3, "lever": 1e-2, "dt_imu": 1e-3, "mount": 1e-3, "clk": 1.0, "clk_drift": 0.1,
           "isb": 1.0}
    for block, sl in L.blocks.items():
        for j in range(sl.start, sl.stop):
            dx = np.zeros(L.n)
            dx[j] = eps[block]
            numeric = (_perturbed(nav, sens, -dx, L) - _perturbed(nav, sens, dx, L)) / (2.0 * eps[block])
            tol = 1e-5 * np.abs(numeric) + 1e-6 * scale  # per row: position and velocity rows differ in size
            assert np.all(np.abs(H[:, j] - numeric) <= tol), (block, j, H[:, j], numeric)


@pytest.mark.parametrize("name", ["lc27", "lc27-lever-dt", "tc29-lever-dt-isb"])
def test_batch_equals_one_state_at_a_time(name):
    """The UKF's candidates (each with its own parameters) give the rows of one-state calls, bit for bit."""
    L = LAYOUTS[name]
    rng = np.random.default_rng(3)
    navs = np.repeat(_nav()[None, :], 7, axis=0)
    navs[:, 0:6] += rng.normal(0.0, [2, 2, 2, 0.2, 0.2, 0.2], (7, 6))
    senss = np.repeat(_sens(L)[None, :], 7, axis=0)
    if L.sens_width() >= SENS_PARAMS:
        senss[:, PAR_LEVER : PAR_LEVER + 4] += rng.normal(0.0, [0.05, 0.05, 0.05, 0.01], (7, 4))
    X = antenna_states(navs, W_B, LEVER, senss, F_B)
    for i in range(len(navs)):
        np.testing.assert_array_equal(X[i], antenna_jacobian(navs[i], W_B, LEVER, senss[i], F_B, L)[0])
        np.testing.assert_allclose(X[i], _old_formulation(navs[i], W_B, LEVER, senss[i], F_B, L)[0], rtol=1e-12)


def test_time_offset_without_specific_force_is_refused():
    L = LAYOUTS["lc27-lever-dt"]
    with pytest.raises(ValueError, match="specific force"):
        antenna_jacobian(_nav(), W_B, LEVER, _sens(L), None, L)


def test_lc_model_rows_are_the_antenna_rows_of_what_was_measured():
    """Position and/or velocity epochs: z = x_a − y, H and R of the rows measured, in that order."""
    from insgnss_cli.estimation.measurements.lc import LcMeasurement, lc_model, lc_residuals_batch

    L = LAYOUTS["lc27-lever-dt"]
    nav, sens = _nav(), _sens(L)
    x_a, H_a = antenna_jacobian(nav, W_B, LEVER, sens, F_B, L)
    y_r, y_v = nav[0:3] + 1.5, nav[3:6] - 0.2
    R_p, R_v = np.diag([1.0, 2.0, 3.0]), np.diag([0.1, 0.2, 0.3])
    both = LcMeasurement(0.0, y_r, y_v, R_p, R_v)
    for meas, rows, R in ((both, slice(0, 6), np.block([[R_p, np.zeros((3, 3))], [np.zeros((3, 3)), R_v]])),
                          (LcMeasurement(0.0, y_r, None, R_p, None), slice(0, 3), R_p),
                          (LcMeasurement(0.0, None, y_v, None, R_v), slice(3, 6), R_v)):
        z, H, R_got, kinds = lc_model(nav, W_B, L, LEVER, meas, sens, F_B)
        np.testing.assert_array_equal(z, x_a[rows] - np.concatenate((y_r, y_v))[rows])
        np.testing.assert_array_equal(H, H_a[rows])
        np.testing.assert_array_equal(R_got, R)
        assert kinds == ["pos", "pos", "pos", "vel", "vel", "vel"][rows]
        navs, senss = np.repeat(nav[None, :], 3, axis=0), np.repeat(sens[None, :], 3, axis=0)
        Z = lc_residuals_batch(navs, W_B, LEVER, meas, senss, F_B)
        np.testing.assert_array_equal(Z, np.repeat(z[None, :], 3, axis=0))
