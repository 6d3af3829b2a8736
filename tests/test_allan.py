"""``insgnss allan``: overlapping ADEV against allantools and the white-noise law, noise-figure
recovery on a simulated static ADIS16488, static-span checks and the output folder.

How the simulator's parameters map to the Allan figures (insgnss_cli/simulate/imu.py): white
noise of density N per sample gives σ(τ) = N/√τ exactly, so ARW/VRW compare directly with the
preset's ``arw_deg_rt_h`` / ``vrw_m_s_rt_h``. The preset's ``bias_instability_*`` is *not* an
Allan figure there: it is the stationary σ of a first-order Gauss–Markov in-run bias with
correlation time T (``bias_tau_s``). Its Allan variance (IEEE Std 952-1997 Annex C.1.6,
"correlated noise"; El-Sheimy, Hou & Niu, IEEE TIM 57(1), 2008, eq. 14; driving noise
q² = 2σ²/T) is

    σ²_GM(τ) = (σT/τ)² [2τ/T − 3 + 4e^{−τ/T} − e^{−2τ/T}],

≈ q² τ/3 for τ ≪ T and peaking at 0.618 σ near τ = 1.89 T (there is no flat flicker floor; the
"0.437 q sqrt(T)" of the literature is the same peak, 0.437·sqrt(2) = 0.618). The Allan
bias-instability figure B = min σ(τ) / 0.664 of the *total* curve therefore depends on the white
noise too: the expected B is the minimum of sqrt(N²/τ + σ²_GM(τ)) over the analysed τ range,
divided by 0.664 (:func:`theoretical_adev`). For the ADIS16488 preset (N = 0.26 deg/√h,
σ = 5.1 deg/h, T = 500 s; VRW 0.029 m/s/√h, 0.1 mg, 500 s) that is B ≈ 3.5 deg/h at τ ≈ 97 s
(0.69 σ) and B ≈ 0.028 mg at τ ≈ 14 s (0.28 σ).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from insgnss_cli.calibrate import allan, allan_run
from insgnss_cli.errors import InputError
from insgnss_cli.schema import Group
from insgnss_cli.simulate import imu as sim_imu
from insgnss_cli.store import write_trial

T0 = 2300 * 604800.0 + 345600.0
OMEGA_IE = 7.292115e-5


def _static_increments(n: int, rate_hz: float, seed: int, model=None):
    """Static IMU in memory: constant true increments (Earth rate, gravity; their ADEV is 0) with
    the simulator's own error model (:func:`insgnss_cli.simulate.imu.apply_errors`)."""
    t = T0 + np.arange(n) / rate_hz
    dt = 1.0 / rate_hz
    w = np.array([0.0, OMEGA_IE * math.cos(0.79), OMEGA_IE * math.sin(0.79)])
    f = np.array([0.0, 0.0, sim_imu.G0])
    dth, dv = np.tile(w * dt, (n, 1)), np.tile(f * dt, (n, 1))
    model = model or sim_imu.preset("adis16488")
    dtheta, dvel, _ = sim_imu.apply_errors(t, dth, dv, model, np.random.default_rng(seed))
    return t, dtheta, dvel


def _write_trial(path, t, dtheta, dvel):
    imu = Group("imu", {"t": t, "dtheta": dtheta, "dvel": dvel}, {"sensor": "ADIS16488", "rate_hz": 100.0})
    write_trial(path, {"imu": imu}, {}, [])
    return path


def test_overlapping_avar_matches_allantools():
    allantools = pytest.importorskip("allantools")
    rng = np.random.default_rng(3)
    n, rate = 20000, 100.0
    y = 1e-3 * rng.standard_normal(n) + 1e-5 * np.cumsum(rng.standard_normal(n)) + 0.3  # white + RW + offset
    ms = allan.tau_lags(n)
    ours = np.sqrt(allan.overlapping_avar(y / rate, 1.0 / rate, ms)[:, 0])
    taus, dev, _, _ = allantools.oadev(y, rate=rate, data_type="freq", taus=ms / rate)
    assert np.allclose(taus, ms / rate)
    np.testing.assert_allclose(ours, dev, rtol=1e-10, atol=0)


def test_white_noise_gives_analytic_adev_within_ci():
    rng = np.random.default_rng(11)
    n, rate, density = 400_000, 100.0, 2e-3  # rate noise density [unit/√s]
    inc = density * math.sqrt(1.0 / rate) * rng.standard_normal((n, 1))
    ms = allan.tau_lags(n)
    tau = ms / rate
    adev = np.sqrt(allan.overlapping_avar(inc, 1.0 / rate, ms)[:, 0])
    u = allan.relative_uncertainty(n, ms)
    expected = density / np.sqrt(tau)
    assert np.all(np.abs(adev / expected - 1.0) < 3.0 * u)  # 3σ of each point
    fit = allan.fit_axis(tau, adev, u)
    assert fit.white == pytest.approx(density, rel=3 * fit.white_sigma / density)
    assert fit.white == pytest.approx(density, rel=0.01)


def test_gauss_markov_avar_limits():
    tau = np.array([1e-6, 1e-4, 0.9e-3, 1.1e-3, 1.89, 1e4])
    a = allan.gauss_markov_avar(tau, 1.0, 1.0)
    np.testing.assert_allclose(a[:2], 2.0 * tau[:2] / 3.0, rtol=1e-3)  # q² τ / 3, q² = 2σ²/T
    assert a[2] == pytest.approx(a[3] * 0.9 / 1.1, rel=1e-3)  # series and closed form agree
    assert math.sqrt(a[4]) == pytest.approx(0.6174, abs=1e-3)  # peak 0.618 σ at 1.89 T
    assert a[5] == pytest.approx(2.0 / tau[5], rel=1e-3)  # q² T² / τ


def test_recovers_adis16488_preset_on_2h_static():
    """2 h at 200 Hz of the simulator's ADIS16488 (in memory, the same error model as
    ``insgnss simulate configs/scenarios/static-2h.yaml``)."""
    model = sim_imu.preset("adis16488")
    t, dtheta, dvel = _static_increments(7200 * 200 + 1, 200.0, seed=20261216, model=model)
    res = allan.analyse(t, dtheta, dvel)
    g, a = model.gyro, model.accel
    tau = np.geomspace(res.tau[0], res.tau[-1], 20001)
    b_gyro = allan.theoretical_adev(tau, g.noise_density, g.bias_instability, g.bias_tau_s).min() / allan.FLICKER
    b_accel = allan.theoretical_adev(tau, a.noise_density, a.bias_instability, a.bias_tau_s).min() / allan.FLICKER
    for f in res.gyro:
        assert f.white == pytest.approx(g.noise_density, rel=0.15)
        assert f.bias_instability == pytest.approx(b_gyro, rel=0.30)
        assert not f.bias_upper_bound
    for f in res.accel:
        assert f.white == pytest.approx(a.noise_density, rel=0.15)
        assert f.bias_instability == pytest.approx(b_accel, rel=0.30)
    # the imu: block parses with the filter config's own model
    from insgnss_cli.config import ImuCfg

    cfg = ImuCfg(**yaml.safe_load(allan_run.imu_yaml_block(res, "ADIS16488", (0.0, 7200.0), "mem"))["imu"])
    assert cfg.arw_deg_rt_h == pytest.approx(0.26, rel=0.15)
    assert cfg.vrw_m_s_rt_h == pytest.approx(0.029, rel=0.15)


@pytest.fixture(scope="module")
def static_trial(tmp_path_factory):
    t, dtheta, dvel = _static_increments(1200 * 100 + 1, 100.0, seed=5)
    return _write_trial(tmp_path_factory.mktemp("allan") / "static.h5", t, dtheta, dvel)


def test_run_allan_writes_the_folder(static_trial, tmp_path):
    out = allan_run.run_allan(static_trial, None, None, tmp_path / "allan")
    d = tmp_path / "allan"
    assert sorted(p.name for p in d.iterdir()) == ["allan.json", "allan.png", "imu.yaml"]
    assert [p.name for p in tmp_path.iterdir()] == ["allan"]  # no temporary sibling left
    j = json.loads((d / "allan.json").read_text())
    assert j == json.loads(json.dumps(out))
    assert j["span"]["detected"] and j["span"]["duration_s"] > 1190
    assert j["sample_rate_hz"] == pytest.approx(100.0)
    for key in ("arw_deg_rt_h", "arw_deg_rt_h_sigma", "bias_instability_deg_h", "rrw_deg_h_rt_h"):
        assert len(j["gyro"][key]) == 3
    for key in ("vrw_m_s_rt_h", "vrw_m_s_rt_h_sigma", "bias_instability_mg", "rrw_m_s2_rt_s"):
        assert len(j["accel"][key]) == 3
    assert len(j["curves"]["gyro_adev_deg_h"][2]) == len(j["curves"]["tau_s"])
    assert (d / "imu.yaml").read_text() == j["imu_yaml"]
    from insgnss_cli.config import ImuCfg

    ImuCfg(**yaml.safe_load(j["imu_yaml"])["imu"])
    # a given static span
    out2 = allan_run.run_allan(static_trial, 100.0, 900.0, tmp_path / "allan")
    assert out2["span"]["start_s"] == pytest.approx(100.0) and out2["span"]["end_s"] == pytest.approx(900.0)


def test_too_short_span_is_an_input_error(static_trial, tmp_path):
    with pytest.raises(InputError, match=r"at least 500 s"):
        allan_run.run_allan(static_trial, 0.0, 300.0, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_moving_span_is_an_input_error(tmp_path):
    t, dtheta, dvel = _static_increments(1200 * 100 + 1, 100.0, seed=6)
    k = (t - t[0] > 700.0) & (t - t[0] < 705.0)
    dtheta[k, 2] += math.radians(30.0) * np.sin(np.arange(k.sum()) / 10.0) / 100.0  # a swing of ±30 deg/s
    trial = _write_trial(tmp_path / "moving.h5", t, dtheta, dvel)
    with pytest.raises(InputError, match=r"not static: the IMU moves at 70[0-9]\.[0-9] s"):
        allan_run.run_allan(trial, 0.0, 1200.0, tmp_path / "x")
    out = allan_run.run_allan(trial, None, None, tmp_path / "y")  # detected: the longest still part
    assert out["span"]["end_s"] < 700.0 and out["span"]["duration_s"] > 690.0


def test_no_long_enough_static_span_is_an_input_error(tmp_path):
    t, dtheta, dvel = _static_increments(1200 * 100 + 1, 100.0, seed=7)
    k = ((t - t[0]) % 300.0) < 5.0
    dvel[k, 0] += 2.0 / 100.0 * np.sin(np.arange(k.sum()) / 20.0)  # ±2 m/s^2 for 5 s every 300 s
    trial = _write_trial(tmp_path / "stops.h5", t, dtheta, dvel)
    with pytest.raises(InputError, match=r"longest static span found .* at least 500 s"):
        allan_run.run_allan(trial, None, None, tmp_path / "x")
