"""The compiled hot loop against dense / textbook references: the structured covariance step
(products over the nonzeros of Φ − I) equals Φ P Φᵀ + Qd computed with dense matrices for every
state layout, the whole IMU-rate kernel equals a plain numpy re-implementation, and the
trigonometry-free gravity and geodetic conversion equal the formulas written with angles."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.estimation import kernels
from insgnss_cli.estimation.process import (
    ProcessNoise,
    discretize,
    process_matrices,
    sparsity_pattern,
    structural_pattern,
)
from insgnss_cli.estimation.states import MISALIGNMENT_PAIRS, layout
from insgnss_cli.nav import earth, strapdown
from insgnss_cli.nav.frames import euler_to_q_b_e, quat_to_dcm
from insgnss_cli.nav.strapdown import strapdown_step

NOISE = ProcessNoise(vrw=1e-3, arw=1e-4, ba_sigma=1e-3, ba_tau_s=300, bg_sigma=1e-5, bg_tau_s=300,
                     sa_sigma=1e-3, sg_sigma=1e-3, clock_bias_psd=0.1, clock_drift_psd=0.01, isb_psd=1e-3)
# the variants of states.layout: (states, coupling, keyword arguments) → n
LAYOUTS = [
    (15, "lc", {}),  # 15
    (15, "lc", {"consider_scale_factors": True}),  # 21
    (27, "lc", {}),  # 27
    (17, "tc", {}),  # 17
    (29, "tc", {}),  # 29
    (29, "tc", {"isb_systems": (2, 3)}),  # 31
    (15, "lc", {"consider_scale_factors": True, "consider_misalignment": True}),  # 33
    (29, "tc", {"consider_misalignment": True, "isb_systems": (2,),
                "estimate": ("lever_arm", "time_offset", "mounting")}),  # 49
]
DT_IMU = 0.005
COV_DT = 0.02


def _ids(cases):
    return [f"{s}{c}-n{layout(s, c, **kw).n}" for s, c, kw in cases]


def _nav(rng: np.random.Generator) -> np.ndarray:
    lat, lon = rng.uniform(-1.2, 1.2), rng.uniform(-np.pi, np.pi)
    q = euler_to_q_b_e(*rng.uniform(-0.5, 0.5, 2), rng.uniform(0, 2 * np.pi), lat, lon)
    r = earth.geodetic_to_ecef(lat, lon, rng.uniform(-100.0, 3000.0))
    return np.concatenate((r, quat_to_dcm(q) @ rng.normal(0.0, 10.0, 3), q))


def _covariance(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random covariance with the spread of scales of a filter's P (m², rad², (m/s²)², ...)."""
    sigma = 10.0 ** rng.uniform(-5.0, 1.5, n)
    A = rng.standard_normal((n, n))
    corr = A @ A.T + n * np.eye(n)
    d = 1.0 / np.sqrt(np.diag(corr))
    return (corr * d[:, None] * d[None, :]) * sigma[:, None] * sigma[None, :]


def _dense_step(P: np.ndarray, Phi_acc: np.ndarray, L, nav: np.ndarray, acc: np.ndarray, dt: float):
    """The covariance step with dense matrices: Φ = I + FΔt + (FΔt)²/2, Qd = (Φ Q_c Φᵀ + Q_c)Δt/2."""
    F, Qc = process_matrices(L, NOISE, nav[0:3], quat_to_dcm(nav[6:10]), acc[3:6] / dt, acc[0:3] / dt)
    Fdt = F * dt
    Phi = np.eye(L.n) + Fdt + 0.5 * (Fdt @ Fdt)
    Qd = 0.5 * dt * (Phi @ Qc @ Phi.T + Qc)
    Pn = Phi @ P @ Phi.T + Qd
    return 0.5 * (Pn + Pn.T), Phi @ Phi_acc, Phi, Qd


def _assert_cov_close(P: np.ndarray, ref: np.ndarray, rtol: float) -> None:
    """|ΔP_ij| ≤ rtol √(P_ii P_jj): relative to the scale of each entry (exact where that is 0)."""
    scale = np.sqrt(np.outer(np.diag(ref), np.diag(ref)))
    err = np.abs(P - ref) / np.where(scale > 0.0, scale, 1e-300)
    assert err.max() <= rtol, (err.max(), np.unravel_index(err.argmax(), err.shape))


@pytest.mark.parametrize(("states", "coupling", "kw"), LAYOUTS, ids=_ids(LAYOUTS))
def test_discretize_matches_the_dense_taylor_series(states, coupling, kw):
    L = layout(states, coupling, **kw)
    rng = np.random.default_rng(states + L.n)
    nav = _nav(rng)
    dt = 0.02
    acc = np.concatenate((rng.normal(0.0, 0.3, 3), rng.normal(0.0, 3.0, 3) + [0.0, 0.0, 9.8])) * dt
    _, _, Phi_ref, Qd_ref = _dense_step(np.eye(L.n), np.eye(L.n), L, nav, acc, dt)
    F, Qc = process_matrices(L, NOISE, nav[0:3], quat_to_dcm(nav[6:10]), acc[3:6] / dt, acc[0:3] / dt)
    Phi, Qd = discretize(F, Qc, dt)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=0, atol=1e-15)
    _assert_cov_close(Qd, Qd_ref, 1e-13)


def _entries(pattern: np.ndarray, which: int) -> set[tuple[int, int]]:
    return {(i, int(j)) for i in range(pattern.shape[1]) for j in pattern[which, i, 1 : 1 + pattern[which, i, 0]]}


@pytest.mark.parametrize(("states", "coupling", "kw"), LAYOUTS, ids=_ids(LAYOUTS))
def test_structural_pattern_holds_every_nonzero_of_F_and_Phi(states, coupling, kw):
    """The layout's structural pattern (NaN state) covers the nonzeros of F and of Φ − I for random
    states and for a degenerate one (level, heading 0, at rest on the equator: zeros by chance),
    and is no wider than the generic state's: the products skip nothing and add little."""
    L = layout(states, coupling, **kw)
    rng = np.random.default_rng(11 * L.n)
    off, proc = L.offsets(), NOISE.params()
    structural = structural_pattern(off, proc, L.n)
    q_level = euler_to_q_b_e(0.0, 0.0, 0.0, 0.0, 0.0)
    level = np.concatenate((earth.geodetic_to_ecef(0.0, 0.0, 0.0), np.zeros(3), q_level))
    cases = [(_nav(rng), rng.normal(0.0, 2.0, 3), rng.normal(0.0, 0.3, 3)) for _ in range(3)]
    cases.append((level, np.array([0.0, 0.0, 9.8]), np.zeros(3)))
    patterns = []
    for nav, f_b, w_b in cases:
        F, _ = process_matrices(L, NOISE, nav[0:3], quat_to_dcm(nav[6:10]), f_b, w_b)
        Phi, _ = discretize(F, np.zeros((L.n, L.n)), COV_DT)
        nonzero_M = {(int(i), int(j)) for i, j in zip(*np.nonzero(Phi - np.eye(L.n)), strict=True)}
        patterns.append(sparsity_pattern(F))
        assert _entries(patterns[-1], 0) <= _entries(structural, 0)
        assert nonzero_M <= _entries(structural, 1)
    assert _entries(structural, 1) == _entries(patterns[0], 1)  # a random state: every entry nonzero


@pytest.mark.parametrize(("states", "coupling", "kw"), LAYOUTS, ids=_ids(LAYOUTS))
def test_structured_covariance_step_equals_the_dense_products(states, coupling, kw):
    """One call of the compiled step against Φ P Φᵀ + Qd and Φ Φ_acc with dense matrices, for
    random states, rates and covariances; then 500 steps in a row (the P the filter sees)."""
    L = layout(states, coupling, **kw)
    rng = np.random.default_rng(7 * L.n)
    off, proc = L.offsets(), NOISE.params()
    scratch = kernels._cov_scratch(L.n, structural_pattern(off, proc, L.n))
    for _ in range(5):
        nav, dt = _nav(rng), rng.uniform(0.005, 0.05)
        acc = np.concatenate((rng.normal(0.0, 0.5, 3), rng.normal(0.0, 3.0, 3) + [0.0, 0.0, 9.8])) * dt
        P, Phi_acc = _covariance(rng, L.n), rng.standard_normal((L.n, L.n))
        P_ref, Phi_acc_ref, _, _ = _dense_step(P, Phi_acc, L, nav, acc, dt)
        kernels._propagate_cov(P, scratch, off, nav, acc, dt, proc, Phi_acc, np.zeros((0, 0)))
        _assert_cov_close(P, P_ref, 1e-13)
        assert np.array_equal(P, P.T)
        np.testing.assert_allclose(Phi_acc, Phi_acc_ref, rtol=0, atol=1e-13 * np.abs(Phi_acc_ref).max())
        assert not acc.any()  # the step consumes the accumulated increments
    P = P_ref = _covariance(rng, L.n)
    nav = _nav(rng)
    for _ in range(500):
        acc = np.concatenate((rng.normal(0.0, 0.5, 3), rng.normal(0.0, 3.0, 3) + [0.0, 0.0, 9.8])) * COV_DT
        P_ref, _, _, _ = _dense_step(P_ref, np.eye(L.n), L, nav, acc, COV_DT)
        kernels._propagate_cov(P, scratch, off, nav, acc, COV_DT, proc, np.zeros((0, 0)), np.zeros((0, 0)))
    _assert_cov_close(P, P_ref, 1e-11)


def _compensated(dth: np.ndarray, dv: np.ndarray, share: float, dt: float, sens: np.ndarray):
    """(x̃ − (b + b_ton)Δt) / (1 + s), then x ← x − M̂ x (the misalignment, to first order)."""
    dth_c = (dth * share - (sens[3:6] + sens[9:12]) * dt) / (1.0 + sens[15:18])
    dv_c = (dv * share - (sens[0:3] + sens[6:9]) * dt) / (1.0 + sens[12:15])
    if len(sens) > 18:
        Ma, Mg = np.zeros((3, 3)), np.zeros((3, 3))
        for k, (i, j) in enumerate(MISALIGNMENT_PAIRS):
            Ma[i, j], Mg[i, j] = sens[18 + k], sens[24 + k]
        dth_c, dv_c = dth_c - Mg @ dth_c, dv_c - Ma @ dv_c
    return dth_c, dv_c


@pytest.mark.parametrize(("states", "coupling", "kw"), [LAYOUTS[1], LAYOUTS[4], LAYOUTS[6]],
                         ids=_ids([LAYOUTS[1], LAYOUTS[4], LAYOUTS[6]]))
def test_propagate_equals_a_dense_numpy_reimplementation(states, coupling, kw):
    """kernels.propagate over 2 s of random 200 Hz increments, stopping inside a sample and
    resuming: navigation state, previous increments, P and Φ against numpy (compensation,
    strapdown_step, dense covariance step) to rounding."""
    L = layout(states, coupling, **kw)
    rng = np.random.default_rng(11)
    n_samples = 401
    t = np.arange(n_samples) * DT_IMU
    dth = (rng.normal(0.0, 0.3, (n_samples, 3)) + [0.0, 0.0, 0.2]) * DT_IMU
    dv = (rng.normal(0.0, 2.0, (n_samples, 3)) + [0.0, 0.0, 9.8]) * DT_IMU
    sens = np.zeros(L.sens_width())
    sens[:30 if len(sens) > 18 else 18] = rng.normal(0.0, 1e-3, 30 if len(sens) > 18 else 18)
    nav0, P0 = _nav(rng), _covariance(rng, L.n)
    off, proc = L.offsets(), NOISE.params()
    t_stops = (0.9123, t[-1])  # a stop inside sample 183, then the end

    nav, prev, P, phi = nav0.copy(), np.zeros(6), P0.copy(), np.eye(L.n)
    cur, acc, pattern = np.zeros(kernels.N_CUR), np.zeros(6), structural_pattern(off, proc, L.n)
    cur[kernels.C_K], cur[kernels.C_T] = 1, t[0]
    outs = (np.zeros(1), np.zeros((1, 10)), np.zeros((1, L.n), np.float32), np.zeros((1, 3, 3, 3), np.float32),
            np.zeros((1, 18), np.float32))
    for t_stop in t_stops:
        kernels.propagate(t, dth, dv, t_stop, nav, prev, sens, P, off, proc, pattern, COV_DT, cur, acc, 1 << 62,
                          *outs, phi, np.zeros((0, 0)))

    r_nav, r_prev, r_P, r_phi, r_acc = nav0.copy(), np.zeros(6), P0.copy(), np.eye(L.n), np.zeros(6)
    t_cur, cov_dt, k = t[0], 0.0, 1
    for t_stop in t_stops:
        while k < n_samples:
            t_to = min(t[k], t_stop)
            step = t_to - t_cur
            if step > 0.0:
                dth_c, dv_c = _compensated(dth[k], dv[k], step / (t[k] - t[k - 1]), step, sens)
                r, v, q = strapdown_step(r_nav[0:3], r_nav[3:6], r_nav[6:10], r_prev[0:3], r_prev[3:6], dth_c, dv_c,
                                         step)
                r_nav, r_prev = np.concatenate((r, v, q)), np.concatenate((dth_c, dv_c))
                r_acc += r_prev
                cov_dt += step
                t_cur = t_to
            if t_to < t[k]:
                break
            if cov_dt >= COV_DT:
                r_P, r_phi, _, _ = _dense_step(r_P, r_phi, L, r_nav, r_acc, cov_dt)
                r_acc[:], cov_dt = 0.0, 0.0
            k += 1
        if cov_dt > 0.0:
            r_P, r_phi, _, _ = _dense_step(r_P, r_phi, L, r_nav, r_acc, cov_dt)
            r_acc[:], cov_dt = 0.0, 0.0

    assert int(cur[kernels.C_K]) == k == n_samples
    np.testing.assert_allclose(nav, r_nav, rtol=1e-14, atol=0)
    np.testing.assert_allclose(prev, r_prev, rtol=1e-12, atol=1e-18)
    _assert_cov_close(P, r_P, 1e-12)
    np.testing.assert_allclose(phi, r_phi, rtol=0, atol=1e-12 * np.abs(r_phi).max())


def test_process_noise_accumulated_in_the_same_pass_equals_its_own_propagation():
    """The UKF's step noise: ``q_acc`` propagated beside P (one mechanization) equals a zero
    covariance propagated on its own along a copy of the trajectory (the former second pass),
    bit for bit; P is the same with or without it."""
    L = layout(29, "tc")
    rng = np.random.default_rng(3)
    t = np.arange(301) * DT_IMU
    dth = rng.normal(0.0, 0.3, (301, 3)) * DT_IMU
    dv = (rng.normal(0.0, 2.0, (301, 3)) + [0.0, 0.0, 9.8]) * DT_IMU
    sens, off, proc = np.zeros(18), L.offsets(), NOISE.params()
    nav0, P0 = _nav(rng), _covariance(rng, L.n)
    outs = (np.zeros(1), np.zeros((1, 10)), np.zeros((1, L.n), np.float32), np.zeros((1, 3, 3, 3), np.float32),
            np.zeros((1, 18), np.float32))
    none = np.zeros((0, 0))

    pattern = structural_pattern(off, proc, L.n)

    def run(P, q_acc):
        nav, prev, cur, acc = nav0.copy(), np.zeros(6), np.zeros(kernels.N_CUR), np.zeros(6)
        cur[kernels.C_K], cur[kernels.C_T] = 1, t[0]
        for t_stop in (0.7777, t[-1]):
            kernels.propagate(t, dth, dv, t_stop, nav, prev, sens, P, off, proc, pattern, COV_DT, cur, acc,
                              1 << 62, *outs, none, q_acc)
        return nav

    P_with, Q_with = P0.copy(), np.zeros((L.n, L.n))
    run(P_with, Q_with)
    P_alone, Q_alone = P0.copy(), np.zeros((L.n, L.n))
    run(P_alone, none)
    run(Q_alone, none)
    np.testing.assert_array_equal(P_with, P_alone)
    np.testing.assert_array_equal(Q_with, Q_alone)
    assert np.all(np.diag(Q_with)[L["vel"]] > 0)


def _geodetic_with_angles(r: np.ndarray):
    """Bowring's iteration written with angles (the textbook form) — the reference."""
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    p = np.hypot(x, y)
    beta = np.arctan2(z * earth.A, p * earth.B)
    for _ in range(3):
        lat = np.arctan2(z + earth.EP2 * earth.B * np.sin(beta) ** 3, p - earth.E2 * earth.A * np.cos(beta) ** 3)
        beta = np.arctan2((1.0 - earth.F) * np.sin(lat), np.cos(lat))
    h = p * np.cos(lat) + z * np.sin(lat) - earth.A * np.sqrt(1.0 - earth.E2 * np.sin(lat) ** 2)
    return lat, np.arctan2(y, x), h


def test_trigonometry_free_gravity_and_geodetic_equal_the_angle_formulas():
    rng = np.random.default_rng(5)
    lat, lon = rng.uniform(-np.pi / 2, np.pi / 2, 5000), rng.uniform(-np.pi, np.pi, 5000)
    r = earth.geodetic_to_ecef(lat, lon, rng.uniform(-1e4, 3e7, 5000))
    r[:2] = [[0.0, 0.0, 6.4e6], [0.0, 0.0, -6.3e6]]  # the poles (lon = atan2(0, 0) = 0)
    lat_r, lon_r, h_r = _geodetic_with_angles(r)
    lat_n, lon_n, h_n = earth.ecef_to_geodetic(r)
    assert np.abs(lat_n - lat_r).max() < 1e-15 and np.abs(lon_n - lon_r).max() < 1e-15
    assert np.abs(h_n - h_r).max() < 1e-15 * np.linalg.norm(r, axis=1).max()
    g_down, g_north = earth.normal_gravity(lat_r, h_r), -8.08e-9 * h_r * np.sin(2.0 * lat_r)
    sl, cl, so, co = np.sin(lat_r), np.cos(lat_r), np.sin(lon_r), np.cos(lon_r)
    g_ref = np.stack((-g_down * cl * co - g_north * sl * co, -g_down * cl * so - g_north * sl * so,
                      -g_down * sl + g_north * cl), axis=-1)
    g = earth.gravity_ecef(r)
    assert g.shape == r.shape
    assert (np.linalg.norm(g - g_ref, axis=1) / np.linalg.norm(g_ref, axis=1)).max() < 1e-14
    np.testing.assert_array_equal(np.array([earth.gravity_ecef(ri) for ri in r[:50]]), g[:50])
    np.testing.assert_array_equal(np.array([earth.gravity_ecef_xyz(*ri) for ri in r[:50]]), g[:50])
    np.testing.assert_array_equal(earth.gravity_ecef(r.reshape(100, 50, 3)), g.reshape(100, 50, 3))


def test_small_angle_cos_sinc_equals_the_library_functions():
    """The half-angle series of the strapdown quaternions against cos x and sin(x)/x (1 ulp)."""
    x = np.concatenate((np.linspace(-0.1, 0.1, 20000), np.geomspace(1e-12, 0.1, 1000), [0.1000001, -0.7, 2.0]))
    c, s = np.array([strapdown._cos_sinc(v) for v in x]).T
    np.testing.assert_allclose(c, np.cos(x), rtol=2.3e-16, atol=0)
    np.testing.assert_allclose(s, np.sin(x) / x, rtol=2.3e-16, atol=0)
    assert strapdown._cos_sinc(0.0) == (1.0, 1.0)
