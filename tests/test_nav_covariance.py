"""ENU / Euler σ's and correlations of the reported solution (insgnss_cli/nav/covariance.py, nav/rows.py)."""

from __future__ import annotations

import numpy as np

from insgnss_cli.nav.covariance import PAIRS
from insgnss_cli.nav.earth import C_e_l, geodetic_to_ecef
from insgnss_cli.nav.frames import euler_to_C_b_l, euler_to_q_b_e
from insgnss_cli.nav.rows import report_rows


def test_attitude_sigmas_equal_finite_differences_of_the_euler_angles():
    """For ψ along each ECEF axis, the Euler error the kernel's J predicts equals the change of the
    Euler angles of Ĉ = (I + [ψ×]) C (numerically), so J P Jᵀ propagates σ_ψ correctly; and the
    position block equals C P Cᵀ from the array form of C_e_l."""
    rng = np.random.default_rng(2)
    n = 50
    lat, lon = rng.uniform(-1.2, 1.2, n), rng.uniform(-3.0, 3.0, n)
    roll, pitch, heading = rng.uniform(-0.5, 0.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(0, 2 * np.pi, n)
    A = rng.normal(size=(n, 3, 3, 3))
    blk = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(3)
    sig, corr = np.empty((3, n, 3)), np.empty((3, n, 3))
    nav = np.hstack([geodetic_to_ecef(lat, lon, 100.0), np.zeros((n, 3)),
                     euler_to_q_b_e(roll, pitch, heading, lat, lon)])
    out = report_rows(nav, blk, sig, corr)
    lat, lon, roll, pitch, heading = out["lat"], out["lon"], out["roll"], out["pitch"], out["heading"]
    C = C_e_l(lat, lon)
    P_pos = C @ blk[:, 0] @ np.swapaxes(C, 1, 2)
    np.testing.assert_allclose(sig[0], np.sqrt(np.diagonal(P_pos, axis1=1, axis2=2)), rtol=1e-12)
    for k, (i, j) in enumerate(PAIRS):
        np.testing.assert_allclose(corr[0][:, k], P_pos[:, i, j] / (sig[0][:, i] * sig[0][:, j]), rtol=1e-11)
    eps = 1e-7
    for r in range(n):
        C_b_l = euler_to_C_b_l(roll[r], pitch[r], heading[r])
        C_b_e = C[r].T @ C_b_l
        J = np.empty((3, 3))
        for axis in range(3):
            psi = np.zeros(3)
            psi[axis] = eps
            skew = np.array([[0, -psi[2], psi[1]], [psi[2], 0, -psi[0]], [-psi[1], psi[0], 0]])
            C_b_l_hat = C[r] @ (np.eye(3) + skew) @ C_b_e
            # Euler angles of C_b_l = R_z(−heading) R_x(pitch) R_y(roll): pitch = asin(C[2,1])
            p_hat = np.arcsin(C_b_l_hat[2, 1])
            r_hat = np.arctan2(-C_b_l_hat[2, 0], C_b_l_hat[2, 2])
            h_hat = np.arctan2(C_b_l_hat[0, 1], C_b_l_hat[1, 1])
            d = np.array([r_hat - roll[r], p_hat - pitch[r], np.angle(np.exp(1j * (h_hat - heading[r])))])
            J[:, axis] = d / eps
        P_rph = J @ blk[r, 2] @ J.T
        np.testing.assert_allclose(sig[2, r], np.sqrt(np.diag(P_rph)), rtol=2e-5)


def test_float32_blocks_read_as_they_are_give_the_float64_copy_s_sigmas():
    """The float32 covariance blocks of the loop's rows read directly equal their float64 copy's σ's and
    correlations (the same products), into float32 outputs as /solution stores them."""
    rng = np.random.default_rng(4)
    n = 200
    lat, lon = rng.uniform(-1.2, 1.2, n), rng.uniform(-3.0, 3.0, n)
    nav = np.hstack([geodetic_to_ecef(lat, lon, 50.0), np.zeros((n, 3)),
                     euler_to_q_b_e(*rng.uniform(-0.5, 0.5, (2, n)), rng.uniform(0, 6, n), lat, lon)])
    A = rng.normal(size=(n, 3, 3, 3))
    blk = (A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(3)).astype(np.float32)
    results = []
    for b in (blk, blk.astype(float)):
        sig, corr = np.empty((3, n, 3), np.float32), np.empty((3, n, 3), np.float32)
        report_rows(nav, b, sig, corr)
        results.append((sig, corr))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
