"""ECEF mechanization: exact round trip through the simulator, and free-inertial error growth."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.nav import earth, frames, strapdown
from insgnss_cli.nav.rows import report_rows
from insgnss_cli.simulate.imu import ideal_increments
from insgnss_cli.simulate.trajectory import from_motion_script

START = {"lat_deg": 30.53, "lon_deg": 114.36, "h_m": 25.0, "heading_deg": 20.0, "t0_s": 1.4e9}
LAP = [
    {"kind": "accelerate", "to_speed_m_s": 15, "duration_s": 10},
    {"kind": "cruise", "duration_s": 40},
    {"kind": "turn", "rate_deg_s": 9, "duration_s": 10},
    {"kind": "climb", "rate_m_s": 0.5, "duration_s": 20},
    {"kind": "turn", "rate_deg_s": -6, "duration_s": 15},
    {"kind": "cruise", "duration_s": 20},
    {"kind": "climb", "rate_m_s": -0.5, "duration_s": 20},
    {"kind": "accelerate", "to_speed_m_s": 8, "duration_s": 5},
    {"kind": "turn", "rate_deg_s": 15, "duration_s": 12},
    {"kind": "stop", "duration_s": 8},
    {"kind": "static", "duration_s": 10},
]  # 170 s


def _drive(duration_s: float) -> list[dict]:
    segments = [{"kind": "static", "duration_s": 30.0}] + LAP * int((duration_s - 30.0) // 170.0)
    return segments + [{"kind": "static", "duration_s": duration_s - sum(s["duration_s"] for s in segments)}]


def _attitude_error_deg(q_true: np.ndarray, q: np.ndarray) -> np.ndarray:
    dq = frames.quat_multiply(frames.quat_conjugate(q_true), q)
    return np.degrees(np.linalg.norm(frames.quat_to_rotvec(dq), axis=-1))


def _round_trip(truth) -> tuple[float, float, float]:
    dtheta, dvel = ideal_increments(truth)
    nav = strapdown.mechanize(truth.t, dtheta, dvel, truth.r_e[0], truth.v_e[0], truth.q_b_e[0])
    return (
        float(np.max(np.linalg.norm(nav.r_e - truth.r_e, axis=-1))),
        float(np.max(np.linalg.norm(nav.v_e - truth.v_e, axis=-1))),
        float(np.max(_attitude_error_deg(truth.q_b_e, nav.q_b_e))),
    )


def test_error_free_round_trip_30_min_200_hz():
    truth = from_motion_script(_drive(1800.0), START, rate_hz=200.0)
    assert truth.t.size == 360001 and np.ptp(np.unwrap(truth.heading)) > np.pi  # it really turns
    pos, vel, att = _round_trip(truth)
    print(f"30 min @ 200 Hz: max position error {pos:.2e} m, velocity {vel:.2e} m/s, attitude {att:.2e} deg")
    assert pos < 0.01
    assert att < 0.001
    assert vel < 1e-4


def test_error_free_round_trip_with_jittered_intervals():
    rng = np.random.default_rng(7)
    dt = 0.005 * (1.0 + rng.uniform(-0.4, 0.4, 60000))
    t_rel = np.concatenate([[0.0], np.cumsum(dt)])
    t_rel = t_rel[t_rel <= 300.0]
    truth = from_motion_script(_drive(300.0), START, t_rel=t_rel)
    pos, vel, att = _round_trip(truth)
    print(f"5 min, jittered dt: max position error {pos:.2e} m, velocity {vel:.2e} m/s, attitude {att:.2e} deg")
    assert pos < 1e-3 and att < 1e-6 and vel < 1e-5


def test_strapdown_step_matches_kernel():
    truth = from_motion_script(_drive(300.0)[:3], START, rate_hz=100.0)
    dtheta, dvel = ideal_increments(truth)
    dtheta[1:] += 1e-5  # off the truth, so that the comparison is not trivially exact
    nav = strapdown.mechanize(truth.t, dtheta, dvel, truth.r_e[0], truth.v_e[0], truth.q_b_e[0])
    r, v, q = truth.r_e[0], truth.v_e[0], truth.q_b_e[0]
    for k in range(1, 2001):
        r, v, q = strapdown.strapdown_step(r, v, q, dtheta[k - 1], dvel[k - 1], dtheta[k], dvel[k],
                                           truth.t[k] - truth.t[k - 1])  # fmt: skip
    np.testing.assert_allclose(r, nav.r_e[2000], rtol=0, atol=1e-9)
    np.testing.assert_allclose(q, nav.q_b_e[2000], rtol=0, atol=1e-14)
    assert np.linalg.norm(r - truth.r_e[2000]) > 1e-3


def _report(nav: np.ndarray) -> dict:
    """nav/rows.report_rows of (N, 10) rows with zero covariance blocks."""
    m = len(nav)
    return report_rows(np.ascontiguousarray(nav), np.zeros((m, 3, 3, 3), np.float32),
                       np.empty((3, m, 3), np.float32), np.empty((3, m, 3), np.float32))


def test_report_rows_report_truth():
    truth = from_motion_script(_drive(300.0), START, rate_hz=50.0)
    out = _report(np.hstack([truth.r_e, truth.v_e, truth.q_b_e]))
    np.testing.assert_allclose(out["lat"], truth.lat, atol=1e-12)
    np.testing.assert_allclose(out["h"], truth.h, atol=1e-6)
    np.testing.assert_allclose(out["v_enu"], truth.v_enu, atol=1e-9)
    np.testing.assert_allclose(out["pitch"], truth.pitch, atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (out["heading"] - truth.heading))), 0.0, atol=1e-9)


def test_report_rows_equal_the_array_forms():
    """The compiled per-row pass gives the bits of the array functions: geodetic position, C_e_l v_e (in
    einsum's order) and the Euler angles of C_e_l @ quat_to_dcm(q) (numpy's matmul: fused multiply-adds)."""
    rng = np.random.default_rng(7)
    n = 2000
    lat, lon, h = rng.uniform(-1.5, 1.5, n), rng.uniform(-3.1, 3.1, n), rng.uniform(-100.0, 9000.0, n)
    q = frames.quat_normalize(rng.normal(size=(n, 4)))
    nav = np.hstack([earth.geodetic_to_ecef(lat, lon, h), 30.0 * rng.normal(size=(n, 3)), q])
    out = _report(nav)
    lat_a, lon_a, h_a = earth.ecef_to_geodetic(nav[:, 0:3])
    for name, ref in (("lat", lat_a), ("lon", lon_a), ("h", h_a)):
        np.testing.assert_array_equal(out[name], ref)
    C = earth.C_e_l(lat_a, lon_a)
    np.testing.assert_array_equal(out["v_enu"], np.einsum("...ij,...j->...i", C, nav[:, 3:6]))
    for got, ref in zip((out["roll"], out["pitch"], out["heading"]),
                        frames.C_b_l_to_euler(C @ frames.quat_to_dcm(q)), strict=True):
        np.testing.assert_array_equal(got, ref)


# Free-inertial errors of a static, level, north-pointing INS at the equator (there the Earth rate
# is along north, so the north channel has no Coriolis/Foucault coupling). With the Schuler
# frequency w_s = sqrt(g / (R_M + h)) the linearized north error obeys
#   dN'' = -w_s^2 dN + a_err,
# * accelerometer bias b along north (body y):  a_err = b
#       dN(t) = b / w_s^2 (1 - cos(w_s t))     (-> b t^2 / 2 for w_s t << 1)
# * gyro bias b about east (body x): the tilt grows as b t and tilts the sensed gravity south,
#   a_err = -g b t, so
#       dN(t) = -g b / w_s^2 (t - sin(w_s t) / w_s)     (-> -g b t^3 / 6)
RATE = 100.0


@pytest.fixture(scope="module")
def static_equator():
    truth = from_motion_script([{"kind": "static", "duration_s": 1200.0}], {"lat_deg": 0.0, "lon_deg": 10.0},
                               rate_hz=RATE)  # fmt: skip
    dtheta, dvel = ideal_increments(truth)
    w_s = np.sqrt(earth.normal_gravity(0.0, 0.0) / earth.radii(0.0)[0])
    return truth, dtheta, dvel, w_s


def _north_error(truth, dtheta, dvel) -> np.ndarray:
    nav = strapdown.mechanize(truth.t, dtheta, dvel, truth.r_e[0], truth.v_e[0], truth.q_b_e[0])
    return ((nav.r_e - truth.r_e) @ earth.C_e_l(truth.lat[0], truth.lon[0]).T)[:, 1]


def test_static_accelerometer_bias_follows_schuler_formula(static_equator):
    truth, dtheta, dvel, w_s = static_equator
    b = 1e-3 * 9.80665  # 1 mg
    biased = dvel.copy()
    biased[1:, 1] += b / RATE
    d_north = _north_error(truth, dtheta, biased)
    for t in (60.0, 300.0, 600.0, 900.0, 1200.0):
        expected = b / w_s**2 * (1.0 - np.cos(w_s * t))
        assert d_north[int(t * RATE)] == pytest.approx(expected, rel=0.01), t
    assert d_north[int(60 * RATE)] == pytest.approx(0.5 * b * 60.0**2, rel=0.01)
    assert d_north[-1] < 0.85 * 0.5 * b * 1200.0**2  # Schuler-bounded, far below b t^2 / 2


def test_static_gyro_bias_follows_schuler_formula(static_equator):
    truth, dtheta, dvel, w_s = static_equator
    b = np.radians(1.0) / 3600.0  # 1 deg/h
    g = earth.normal_gravity(0.0, 0.0)
    biased = dtheta.copy()
    biased[1:, 0] += b / RATE
    d_north = _north_error(truth, biased, dvel)
    for t in (300.0, 600.0, 900.0, 1200.0):
        expected = -g * b / w_s**2 * (t - np.sin(w_s * t) / w_s)
        assert d_north[int(t * RATE)] == pytest.approx(expected, rel=0.01), t
