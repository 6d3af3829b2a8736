"""Static alignment's gyro bias (estimation/initialize.py): the mean rate at rest minus the Earth
rate — all of it when the heading at rest is given, its vertical part otherwise — and the P0 block
that goes with it (static_gyro_bias_cov)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from insgnss_cli.config import AlignmentCfg, ImuCfg, imu_errors_si
from insgnss_cli.estimation.initialize import initialize
from insgnss_cli.estimation.measurements.lc import LcMeasurement
from insgnss_cli.estimation.states import layout as state_layout
from insgnss_cli.nav import earth
from insgnss_cli.nav.frames import euler_to_C_b_l

LAT, LON, H = math.radians(45.0), math.radians(7.0), 200.0
HEADING = math.radians(30.0)  # the true heading at rest
BIAS_B = np.radians([3.0, -2.0, 1.5]) / 3600.0  # rad/s, body


def _rest(noise_rad: float = 0.0, seed: int = 0):
    """20 s at 100 Hz of a level IMU at rest facing HEADING: increments of the Earth rate plus
    BIAS_B (with white noise) and of the specific force; two GNSS fixes after the static span."""
    dt = 0.01
    t = 1.0e9 + np.arange(0.0, 20.0, dt)
    C_b_l = euler_to_C_b_l(0.0, 0.0, HEADING)
    w_b = C_b_l.T @ (earth.OMEGA_IE * np.array([0.0, math.cos(LAT), math.sin(LAT)])) + BIAS_B
    f_b = C_b_l.T @ np.array([0.0, 0.0, float(earth.normal_gravity(LAT, H))])
    rng = np.random.default_rng(seed)
    dth = np.tile(w_b * dt, (t.size, 1)) + rng.normal(0.0, noise_rad, (t.size, 3))
    dv = np.tile(f_b * dt, (t.size, 1))
    r = earth.geodetic_to_ecef(LAT, LON, H)
    meas = [LcMeasurement(float(t[0] + s), r, np.zeros(3), np.eye(3), 0.01 * np.eye(3), 8) for s in (16.0, 17.0)]
    return t, dth, dv, meas


def _bias(init) -> np.ndarray:
    return init.sens[3:6]  # 15 states: the one gyro bias holds the static estimate


def test_given_heading_takes_the_whole_earth_rate_out():
    from insgnss_cli.estimation.initialize import _static_gyro_bias, static_gyro_bias_cov
    from insgnss_cli.nav.alignment import level

    t, dth, dv, meas = _rest()
    lay = state_layout(15, "lc", consider_scale_factors=False)
    errors = imu_errors_si(ImuCfg())
    cfg = AlignmentCfg(mode="static", static_span_s=15.0, heading_deg=math.degrees(HEADING))
    given = initialize(t, dth, dv, meas, None, cfg, errors, lay, np.zeros(3))
    np.testing.assert_allclose(_bias(given), BIAS_B, rtol=0, atol=1e-10)  # noise-free: the bias itself
    assert given.info["gyro_bias_deg_h"] == pytest.approx(list(np.degrees(BIAS_B) * 3600), abs=1e-6)
    # without the heading the horizontal Earth rate ω cos φ stays in the level axes (documented)
    lev = level(t, dth, dv, span_s=15.0)
    left = _static_gyro_bias(t, dth, lev, meas, None) - BIAS_B
    assert np.hypot(left[0], left[1]) == pytest.approx(earth.OMEGA_IE * math.cos(LAT), rel=1e-6)
    assert abs(left[2]) < 1e-10
    # P0: with the heading given (σ 5°) the level axes no longer carry the horizontal Earth rate's
    # variance (ω cos φ)²/2 each; the vertical is the same
    n = errors.noise
    var_given = np.diag(given.P[lay["bg"], lay["bg"]])
    var_unknown = np.diag(static_gyro_bias_cov(lev.f_b, LAT, 15.0, n.arw, n.bg_sigma, n.bg_tau_s))
    removed = var_unknown - var_given
    assert removed[:2] == pytest.approx([0.5 * (earth.OMEGA_IE * math.cos(LAT)) ** 2] * 2, rel=0.1)
    assert removed[2] == pytest.approx(0.0, abs=1e-3 * var_given[2])


def test_a_wrong_given_heading_leaves_its_error_along_east_within_p0():
    """A given heading 3° off (heading_error_deg, the filter's belief): the bias estimate is off by
    ω cos φ · δψ along the body's east axis, inside 3σ of the P0 block (heading σ 5°), and a χ²
    of the noise-only estimates over seeds matches P0's white part."""
    lay = state_layout(15, "lc", consider_scale_factors=False)
    errors = imu_errors_si(ImuCfg())
    cfg = AlignmentCfg(mode="static", static_span_s=15.0, heading_deg=math.degrees(HEADING), heading_error_deg=3.0)
    t, dth, dv, meas = _rest()
    init = initialize(t, dth, dv, meas, None, cfg, errors, lay, np.zeros(3))
    err = _bias(init) - BIAS_B
    east_b = euler_to_C_b_l(0.0, 0.0, HEADING + math.radians(3.0))[0]
    assert np.linalg.norm(err) == pytest.approx(earth.OMEGA_IE * math.cos(LAT) * 2 * math.sin(math.radians(1.5)),
                                                rel=1e-3)
    assert abs(err @ east_b) / np.linalg.norm(err) > 0.99  # along east (to first order in δψ)
    P = init.P[lay["bg"], lay["bg"]]
    assert float(err @ np.linalg.solve(P, err)) < 9.0  # inside 3σ
    arw = errors.noise.arw
    noise = arw * math.sqrt(0.01)  # per-increment σ of white rate noise over 10 ms, rad
    chi2 = []
    for seed in range(40):
        t, dth, dv, meas = _rest(noise, seed)
        ok = initialize(t, dth, dv, meas, None, cfg.model_copy(update={"heading_error_deg": 0.0}), errors, lay,
                        np.zeros(3))
        e = _bias(ok) - BIAS_B
        chi2.append(float(e @ np.linalg.solve(ok.P[lay["bg"], lay["bg"]], e)))
    # P0 also carries the in-run drift and the heading term, so the noise-only χ² (3 dof) is at most 3
    assert 0.3 < np.mean(chi2) < 3.5
