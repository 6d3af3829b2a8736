"""Errors against a reference, statistics, outage drift, NEES and innovation statistics."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.errors import InputError
from insgnss_cli.evaluate import metrics
from insgnss_cli.evaluate.metrics import ErrorSeries
from insgnss_cli.nav import earth

ORIGIN = (np.radians(45.0), np.radians(7.0), 300.0)
T0 = 1.4e9  # GPS seconds: large values exercise float64 time handling
RNG = np.random.default_rng(20240611)


def _geodetic(enu: np.ndarray, origin: tuple = ORIGIN) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodetic coordinates of points given in the tangent ENU frame at ``origin`` (independent of metrics)."""
    lat0, lon0, h0 = origin
    r_e = earth.geodetic_to_ecef(lat0, lon0, h0) + np.atleast_2d(enu) @ earth.C_e_l(lat0, lon0)
    return earth.ecef_to_geodetic(r_e)


def _local_velocity(lat: np.ndarray, lon: np.ndarray, v_tangent: np.ndarray) -> np.ndarray:
    """ENU velocity at each point of a velocity given in the tangent frame at ORIGIN."""
    v_e = np.atleast_2d(v_tangent) @ earth.C_e_l(ORIGIN[0], ORIGIN[1])
    return np.einsum("nij,nj->ni", earth.C_e_l(lat, lon), np.broadcast_to(v_e, (len(lat), 3)))


def _track(t: np.ndarray, enu: np.ndarray, v_tangent: np.ndarray, rph: np.ndarray, **extra: np.ndarray) -> dict:
    lat, lon, h = _geodetic(enu)
    cols = {"t": t, "lat": lat, "lon": lon, "h": h, "v_enu": _local_velocity(lat, lon, v_tangent)}
    cols.update(roll=rph[:, 0], pitch=rph[:, 1], heading=rph[:, 2])
    cols.update(extra)
    return cols


def _circle(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w, r = 0.05, 200.0
    enu = np.column_stack([r * np.sin(w * t), r * np.cos(w * t), 5.0 * np.sin(0.1 * t)])
    vel = np.column_stack([r * w * np.cos(w * t), -r * w * np.sin(w * t), 0.5 * np.cos(0.1 * t)])
    return enu, vel


def test_constant_offsets_and_heading_wrap_recovered():
    t = np.arange(0.0, 121.0)
    enu, vel = _circle(t)
    rph_ref = np.column_stack([0.02 * np.sin(t), 0.01 * np.cos(t), np.mod(np.radians(359.5) + 0.002 * t, 2 * np.pi)])
    ref = _track(T0 + t, enu, vel, rph_ref, status=np.zeros(len(t)))
    offset = np.array([1.0, 2.0, 0.5])  # in the ENU frame of each reference point
    dv = np.array([0.1, -0.2, 0.05])
    datt = np.array([0.01, -0.02, np.radians(0.3)])
    C_l_e = np.swapaxes(earth.C_e_l(ref["lat"], ref["lon"]), -1, -2)
    r_sol = earth.geodetic_to_ecef(ref["lat"], ref["lon"], ref["h"]) + C_l_e @ offset
    lat, lon, h = earth.ecef_to_geodetic(r_sol)
    v_sol_e = np.einsum("nij,nj->ni", C_l_e, ref["v_enu"] + dv)  # expressed in the solution's own ENU frame
    sol = {
        "t": ref["t"],
        "lat": lat,
        "lon": lon,
        "h": h,
        "v_enu": np.einsum("nij,nj->ni", earth.C_e_l(lat, lon), v_sol_e),
    }
    sol.update(roll=rph_ref[:, 0] + datt[0], pitch=rph_ref[:, 1] + datt[1])
    sol["heading"] = np.mod(rph_ref[:, 2] + datt[2], 2 * np.pi)
    sol = {k: v[:101] for k, v in sol.items()}  # solution ends before the reference

    err = metrics.errors_vs_reference(sol, ref)
    assert len(err) == 101 and err.t[-1] == T0 + 100.0  # no extrapolation
    assert np.max(np.abs(err.pos_enu - offset)) < 1e-3
    assert np.max(np.abs(err.vel_enu - dv)) < 1e-9
    assert np.max(np.abs(err.att - datt)) < 1e-6  # heading wraps across 360/0 deg in both series
    assert np.all(np.isnan(err.sigma_pos_enu))  # the solution has no sigmas here


def test_interpolation_at_non_sample_times_exact_for_linear_motion():
    t_sol = (T0 + np.arange(0.0, 60.0, 0.1)) - T0  # truth from the times as stored (GPS-time rounding)
    v = np.array([12.0, -7.0, 0.3])
    p0 = np.array([-300.0, 150.0, 2.0])
    rph = lambda tt: np.column_stack([0.01 * tt - 0.2, -0.004 * tt, np.mod(2 * np.pi - 0.088 + 0.05 * tt, 2 * np.pi)])  # noqa: E731
    sigma = lambda tt: np.column_stack([1 + 0.01 * tt, 2 + 0.02 * tt, 3 + 0.03 * tt])  # noqa: E731
    sol = _track(T0 + t_sol, p0 + np.outer(t_sol, v), v, rph(t_sol), sigma_pos_enu=sigma(t_sol))
    t_ref = (T0 + 0.037 + 0.25 * np.arange(240)) - T0
    ref = _track(T0 + t_ref, p0 + np.outer(t_ref, v), v, rph(t_ref))

    err = metrics.errors_vs_reference(sol, ref)
    inside = t_ref <= t_sol[-1]
    assert len(err) == inside.sum()
    assert np.max(np.abs(err.pos_enu)) < 1e-6
    assert np.max(np.abs(err.vel_enu)) < 1e-9
    assert np.max(np.abs(err.att)) < 1e-9  # heading crosses 2 pi at t = 1.76 s, between samples
    np.testing.assert_allclose(err.sigma_pos_enu, sigma(t_ref[inside]), rtol=1e-12)


@pytest.mark.parametrize(
    ("rph_deg", "lever", "shift_enu"),
    [
        ((0.0, 0.0, 90.0), (1.0, 2.0, 0.5), (2.0, -1.0, 0.5)),  # facing east: forward = east, right = south
        ((90.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),  # rolled right side down: right = down
        ((0.0, 90.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),  # nose up: forward = up
    ],
)
def test_lever_arm_applied_through_attitude(rph_deg, lever, shift_enu):
    t = np.array([0.0, 1.0])
    rph = np.tile(np.radians(rph_deg), (2, 1))
    zero = np.zeros((2, 3))
    sol = _track(T0 + t, zero, np.zeros(3), rph)
    ref = _track(T0 + t, np.tile(shift_enu, (2, 1)), np.zeros(3), rph)
    assert np.max(np.abs(metrics.errors_vs_reference(sol, ref, lever_arm_b=lever).pos_enu)) < 1e-6
    without = metrics.errors_vs_reference(sol, ref).pos_enu  # solution minus reference
    np.testing.assert_allclose(without, -np.tile(shift_enu, (2, 1)), atol=1e-6)


def test_lever_arm_velocity_of_rotating_body():
    t = np.arange(0.0, 20.0, 0.01)
    rate, arm = 0.5, 2.0  # heading rate [rad/s], forward lever arm [m]
    psi = np.mod(rate * t, 2 * np.pi)
    rph = np.column_stack([np.zeros_like(t), np.zeros_like(t), psi])
    sol = _track(T0 + t, np.zeros((len(t), 3)), np.zeros(3), rph)
    enu = arm * np.column_stack([np.sin(psi), np.cos(psi), np.zeros_like(t)])
    ref = _track(T0 + t, enu, np.zeros(3), rph)
    ref["v_enu"] = arm * rate * np.column_stack([np.cos(psi), -np.sin(psi), np.zeros_like(t)])
    err = metrics.errors_vs_reference(sol, ref, lever_arm_b=[0.0, arm, 0.0]).select(slice(1, -1))
    assert np.max(np.abs(err.pos_enu)) < 1e-6
    assert np.max(np.abs(err.vel_enu)) < 1e-4  # central differences: O((rate dt)^2)


def test_reference_outside_solution_span_is_a_user_error():
    t = np.arange(3.0)
    track = _track(T0 + t, np.zeros((3, 3)), np.zeros(3), np.zeros((3, 3)))
    later = dict(track, t=track["t"] + 100.0)
    with pytest.raises(InputError, match="reference"):
        metrics.errors_vs_reference(track, later)


def test_max_gap_drops_reference_epochs_inside_solution_gaps():
    t_sol = np.concatenate([np.arange(0.0, 10.0), np.arange(20.0, 30.0)])
    sol = _track(T0 + t_sol, np.zeros((20, 3)), np.zeros(3), np.zeros((20, 3)))
    t_ref = np.arange(0.5, 29.0, 1.0)
    ref = _track(T0 + t_ref, np.zeros((len(t_ref), 3)), np.zeros(3), np.zeros((len(t_ref), 3)))
    err = metrics.errors_vs_reference(sol, ref, max_gap_s=1.5)
    assert not np.any((err.t > T0 + 9.0) & (err.t < T0 + 20.0))
    assert len(err) == 9 + 9


def test_component_statistics():
    x = np.array([[3.0, np.nan, -1.0], [-4.0, np.nan, 1.0]])
    np.testing.assert_allclose(metrics.rms(x)[[0, 2]], [np.sqrt(12.5), 1.0])
    assert np.isnan(metrics.rms(x)[1])
    np.testing.assert_allclose(metrics.max_abs(x)[[0, 2]], [4.0, 1.0])
    y = np.arange(1.0, 101.0)
    assert metrics.p95_abs(-y) == pytest.approx(np.percentile(y, 95))
    e = RNG.normal(size=(1000, 3))
    assert metrics.rms(metrics.norm_3d(e)) == pytest.approx(np.sqrt(np.sum(metrics.rms(e) ** 2)))
    assert metrics.wrap_pi(np.radians(359.0)) == pytest.approx(np.radians(-1.0))
    assert metrics.wrap_pi(np.pi) == pytest.approx(-np.pi)


def _series(t: np.ndarray, pos: np.ndarray, sigma: np.ndarray | None = None) -> ErrorSeries:
    z = np.zeros_like(pos)
    s = np.full_like(pos, np.nan) if sigma is None else sigma
    return ErrorSeries(t, pos, z, z, s, s, s, float(t[0]))


def test_outage_drift_on_ramps_gives_the_analytic_maximum():
    t = T0 + np.arange(0.0, 200.0, 0.5)
    tau = t - T0
    pos = np.zeros((len(t), 3))
    a = (tau >= 100) & (tau <= 110)
    pos[a] = np.outer(tau[a] - 100.0, [0.3, 0.4, -0.05])  # horizontal slope 0.5 m/s, vertical -0.05 m/s
    b = (tau >= 150) & (tau <= 155)
    pos[b, 1] = 0.2 * (tau[b] - 150.0)
    drifts = metrics.outage_drift(_series(t, pos), [(T0 + 100, T0 + 110), (T0 + 150, T0 + 155), (T0 + 300, T0 + 310)])
    assert drifts[0].max_horizontal_m == pytest.approx(5.0) and drifts[0].max_vertical_m == pytest.approx(0.5)
    assert drifts[1].max_horizontal_m == pytest.approx(1.0) and drifts[1].max_vertical_m == 0.0
    assert drifts[0].samples == 21 and drifts[1].samples == 11
    assert drifts[2].samples == 0 and np.isnan(drifts[2].max_horizontal_m) and drifts[2].note
    assert metrics.outage_drift_rms(drifts) == pytest.approx(np.sqrt((25.0 + 1.0) / 2.0))
    assert np.isnan(metrics.outage_drift_rms([]))


def test_nees_of_gaussian_errors_is_consistent_and_overconfidence_is_caught():
    n = 20000
    sigma = RNG.uniform(0.5, 3.0, size=(n, 3))
    err = sigma * RNG.normal(size=(n, 3))
    good = metrics.nees_consistency(metrics.nees_from_sigma(err, sigma), dof=3)
    assert good.epochs == n and abs(good.fraction_within - 0.95) < 0.02
    assert good.mean_bounds[0] <= good.mean <= good.mean_bounds[1]
    assert good.mean_bounds[0] == pytest.approx(3.0, abs=0.05) and good.mean_bounds[1] > 3.0
    bad = metrics.nees_consistency(metrics.nees_from_sigma(1.5 * err, sigma), dof=3)
    assert bad.fraction_within < 0.85 and bad.mean > bad.mean_bounds[1]


def test_nees_with_full_covariance_equals_whitened_norm():
    n = 500
    A = RNG.normal(size=(n, 3, 3))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    z = RNG.normal(size=(n, 3))
    err = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), z)
    np.testing.assert_allclose(metrics.nees(err, cov), np.sum(z * z, axis=1), rtol=1e-8)
    err[0, 1] = np.nan
    assert np.isnan(metrics.nees(err, cov)[0]) and np.isfinite(metrics.nees(err, cov)[1:]).all()


def test_nees_singular_covariance_is_nan_and_the_rest_exact():
    """A block with a zero row (known exactly) has no NEES: NaN there, the other epochs unchanged."""
    n = 50
    A = RNG.normal(size=(n, 3, 3))
    cov = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(3)
    z = RNG.normal(size=(n, 3))
    err = np.einsum("nij,nj->ni", np.linalg.cholesky(cov), z)
    cov[7, 2, :] = cov[7, :, 2] = 0.0
    out = metrics.nees(err, cov)
    assert np.isnan(out[7])
    np.testing.assert_allclose(np.delete(out, 7), np.delete(np.sum(z * z, axis=1), 7), rtol=1e-8)


def test_nees_summary_blocks_and_missing_attitude():
    t = T0 + np.arange(100.0)
    s = np.ones((100, 3))
    e = ErrorSeries(t, s, s, np.full((100, 3), np.nan), s, 2 * s, s, float(t[0]))
    summary = metrics.nees_summary(e)
    assert summary["position"].mean == pytest.approx(3.0) and summary["velocity"].mean == pytest.approx(0.75)
    assert summary["attitude"].epochs == 0 and np.isnan(summary["attitude"].mean)


def test_skip_s_drops_the_convergence_period():
    t = T0 + np.arange(100.0)
    pos = np.zeros((100, 3))
    pos[:10, 0] = 100.0
    e = _series(t, pos)
    assert metrics.rms(e.pos_enu)[0] > 10.0
    assert len(e.after(10.0)) == 90 and metrics.rms(e.after(10.0).pos_enu)[0] == 0.0


def test_innovation_stats_per_kind_and_prn():
    innov = {
        "t": T0 + np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        "kind": np.array([b"psr", b"psr", b"psr", b"psr", b"pos_e", b"pos_e", b"psr"], dtype="S8"),
        "prn": np.array([3, 5, 3, 5, -1, -1, 3]),
        "value": np.zeros(7),
        "sigma": np.ones(7),
        "normalized": np.array([9.0, 1.0, -1.0, 3.0, 2.0, -2.0, 1.0]),
        "accepted": np.array([False, True, True, True, True, True, True]),
    }
    stats = metrics.innovation_stats(innov)
    assert stats["psr"]["count"] == 5 and stats["psr"]["accepted_fraction"] == pytest.approx(0.8)
    assert stats["psr"]["per_prn"]["3"]["count"] == 3
    assert stats["psr"]["per_prn"]["3"]["rms_normalized"] == pytest.approx(np.sqrt(83.0 / 3.0))
    assert stats["psr"]["per_prn"]["3"]["rms_normalized_accepted"] == pytest.approx(1.0)
    assert stats["pos_e"]["mean_normalized"] == 0.0 and "per_prn" not in stats["pos_e"]
    skipped = metrics.innovation_stats(innov, skip_s=1.0)
    assert skipped["psr"]["count"] == 4 and skipped["psr"]["accepted_fraction"] == 1.0
    assert metrics.innovation_stats({k: v[:0] for k, v in innov.items()}) == {}


def test_blockwise_evaluation_equals_one_block(monkeypatch):
    """errors_vs_reference in blocks of 7 reference epochs (solution rows shared at the block
    edges, lever-arm rate by central differences) = the same in one block, to rounding."""
    t_sol = np.arange(0.0, 60.0, 0.1)
    enu, vel = _circle(t_sol)
    rph = np.column_stack([0.02 * np.sin(t_sol), 0.01 * np.cos(t_sol), np.mod(0.3 * t_sol, 2 * np.pi)])
    sig = np.column_stack([1.0 + 0.01 * t_sol, 2.0 + 0.0 * t_sol, 3.0 - 0.01 * t_sol]).astype(np.float32)
    corr = np.tile(np.array([0.1, -0.2, 0.3], np.float32), (len(t_sol), 1))
    sol = _track(T0 + t_sol, enu, vel, rph, sigma_pos_enu=sig, sigma_v_enu=sig, sigma_rph=sig,
                 corr_pos_enu=corr, corr_v_enu=corr, corr_rph=corr)
    t_ref = np.arange(0.013, 60.0, 0.25)
    enu_r, vel_r = _circle(t_ref)
    ref = _track(T0 + t_ref, enu_r + 0.3, vel_r, rph[:1].repeat(len(t_ref), axis=0))
    monkeypatch.setattr(metrics, "EVAL_CHUNK", 10**9)
    whole = metrics.errors_vs_reference(sol, ref, [0.5, 1.2, 0.8])
    monkeypatch.setattr(metrics, "EVAL_CHUNK", 7)
    blocks = metrics.errors_vs_reference(sol, ref, [0.5, 1.2, 0.8])
    assert len(whole) == len(blocks) == len(t_ref)
    for name in ("pos_enu", "vel_enu", "att"):
        np.testing.assert_allclose(getattr(blocks, name), getattr(whole, name), rtol=0, atol=1e-9)
    for name in ("sigma_pos_enu", "corr_rph"):  # float32 σ's stay float32, equal exactly
        assert getattr(blocks, name).dtype == np.float32
        np.testing.assert_array_equal(getattr(blocks, name), getattr(whole, name))
