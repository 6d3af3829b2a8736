"""The per-epoch fast paths give the values of the general array paths."""

import numpy as np

from insgnss_cli.estimation.ekf import _solve_lower
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss.ephemeris import SatState, range_rate, signal_geometry
from insgnss_cli.nav.earth import C_e_l, ecef_to_geodetic, geodetic_to_ecef


def test_C_e_l_of_python_floats_equals_the_array_path():
    rng = np.random.default_rng(3)
    lat, lon = rng.uniform(-1.5, 1.5, 20), rng.uniform(-3.1, 3.1, 20)
    batch = C_e_l(lat, lon)
    for i in range(20):
        one = C_e_l(float(lat[i]), float(lon[i]))
        assert one.shape == (3, 3)
        np.testing.assert_allclose(one, batch[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(C_e_l(lat[i : i + 1], lon[i : i + 1])[0], one, rtol=0, atol=1e-12)
    assert C_e_l(lat[:, None], lon[None, :3]).shape == (20, 3, 3, 3)


def _sky(m: int = 4, n: int = 9):
    rng = np.random.default_rng(5)
    rx = geodetic_to_ecef(0.7 + 1e-4 * rng.normal(size=m), 0.2 + 1e-4 * rng.normal(size=m), 50.0 + rng.normal(size=m))
    sat = rng.normal(size=(n, 3))
    sat = 2.6e7 * sat / np.linalg.norm(sat, axis=1, keepdims=True)
    return rx, sat, rng


def test_elevation_azimuth_of_many_receivers_equals_one_receiver_at_a_time():
    rx, sat, _ = _sky()
    lat, lon, _ = ecef_to_geodetic(rx)
    el, az = corr.elevation_azimuth(rx[:, None, :], sat, (lat[:, None], lon[:, None]))
    el2, az2 = corr.elevation_azimuth(rx[:, None, :], sat)
    assert el.shape == (4, 9)
    for i in range(len(rx)):
        e1, a1 = corr.elevation_azimuth(rx[i], sat)
        er, ar = corr.elevation_azimuth(np.repeat(rx[i : i + 1], len(sat), axis=0), sat)  # one receiver per row
        for e, a in ((el[i], az[i]), (el2[i], az2[i]), (er, ar)):
            np.testing.assert_allclose(e, e1, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a, a1, rtol=0, atol=1e-12)


def test_geometry_of_many_receivers_equals_the_tiled_rows():
    rx, sat_r, rng = _sky()
    m, n = len(rx), len(sat_r)
    sat = SatState(sat_r, rng.normal(size=(n, 3)) * 3e3, rng.normal(size=n) * 1e-4, rng.normal(size=n) * 1e-11)
    t_tx, system = np.full(n, 1e5), np.where(np.arange(n) % 2, 1, 3)
    geo = signal_geometry(t_tx, sat, system, rx[:, None, :])
    v_rx = rng.normal(size=(m, 3))
    rate, d_dv = range_rate(geo.r_sat_e, geo.v_sat_e, rx[:, None, :], v_rx[:, None, :], geo.omega_e)
    tiled = SatState(np.tile(sat.r_e, (m, 1)), np.tile(sat.v_e, (m, 1)), np.tile(sat.clock_bias_s, m),
                     np.tile(sat.clock_drift_s_s, m))
    r_rows = np.repeat(rx, n, axis=0)
    ref = signal_geometry(np.tile(t_tx, m), tiled, np.tile(system, m), r_rows)
    rate_ref, d_dv_ref = range_rate(ref.r_sat_e, ref.v_sat_e, r_rows, np.repeat(v_rx, n, axis=0), ref.omega_e)
    for got, want in ((geo.rho, ref.rho), (geo.r_sat_e, ref.r_sat_e), (geo.v_sat_e, ref.v_sat_e),
                      (geo.los_e, ref.los_e), (rate, rate_ref), (d_dv, d_dv_ref)):
        got = got.reshape(want.shape)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_triangular_solve_equals_the_general_solve():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(12, 12))
    L = np.linalg.cholesky(A @ A.T + 12 * np.eye(12))
    B = rng.normal(size=(12, 5))
    np.testing.assert_allclose(_solve_lower(L, B, False), np.linalg.solve(L, B), rtol=0, atol=1e-12)
    np.testing.assert_allclose(_solve_lower(L, B[:, 1:], transposed=True), np.linalg.solve(L.T, B[:, 1:]),
                               rtol=0, atol=1e-12)


def test_spd_solve_equals_lu_on_positive_definite_matrices():
    from insgnss_cli.estimation.ekf import spd_solve

    rng = np.random.default_rng(8)
    for m in (1, 6, 15, 21, 29):
        A = rng.normal(size=(m, m))
        A = A @ A.T + m * np.eye(m)
        B = rng.normal(size=(m, 7))
        np.testing.assert_allclose(spd_solve(A, B), np.linalg.solve(A, B), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(spd_solve(A, B[:, 0]), np.linalg.solve(A, B[:, 0]), rtol=1e-10, atol=1e-12)


def test_spd_solve_known_constants_and_rank_deficient_covariances():
    """A zero row/column (a state known exactly) is dropped: the other rows are the solve without it,
    its row is zero. A rank-deficient covariance with B in its range gives a solution of A X = B
    (the minimum-norm one of the unit-diagonal scaling); an indefinite one a finite answer."""
    from insgnss_cli.estimation.ekf import spd_solve

    rng = np.random.default_rng(9)
    m = 15
    A = rng.normal(size=(m, m))
    A = A @ A.T + m * np.eye(m)
    A = A * np.logspace(-6, 2, m)[:, None] * np.logspace(-6, 2, m)[None, :]  # mixed units
    frozen = np.array([3, 4, 11])
    A[frozen, :] = A[:, frozen] = 0.0
    B = rng.normal(size=(m, 4))
    live = np.setdiff1d(np.arange(m), frozen)
    X = spd_solve(A, B)
    np.testing.assert_array_equal(X[frozen], 0.0)
    np.testing.assert_allclose(X[live], np.linalg.solve(A[np.ix_(live, live)], B[live]), rtol=1e-9)
    V = rng.normal(size=(m, 9)) * np.logspace(-4, 1, m)[:, None]
    A2 = V @ V.T  # rank 9 of 15
    B2 = A2 @ rng.normal(size=(m, 3))
    X2 = spd_solve(A2, B2)
    np.testing.assert_allclose(A2 @ X2, B2, rtol=0, atol=1e-9 * np.abs(B2).max())
    assert np.isfinite(spd_solve(np.diag([2.0, -1.0, 3.0]), np.array([1.0, 2.0, 3.0]))).all()
