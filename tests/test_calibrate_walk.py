"""Issue 28 items 5 and 6: ``insgnss calibrate`` on a pedestrian, and messages without internals.

Item 5: a new user's config for the u-blox walk (rtklibexplorer walk_0827) has the default mounting
[0, 0, 0]; the dataset's walk_config.py gives a 180° yaw (configs/rtklibexplorer-walk-tc.yaml). At
walking speed (1–2 m/s) calibrate must find the gross yaw and the fine value, say the exact
``imu.mounting_rpy_deg`` to write and carry it in calibrated.yaml; processing with it must not
be worse than the hand-set config. Item 6: no "± None", no unit after "not observable", no source
or function names, no car-only words in calibrate's console and calibration.json; ``insgnss spp``
names every input that gives raw observations.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from insgnss_cli.calibrate.mounting import C_of_rpy, turned_mounting
from insgnss_cli.calibrate.run import run_calibration
from insgnss_cli.config import Config
from insgnss_cli.evaluate.health import assess
from tests.carrier_trials import walk_config
from tests.conftest import ROOT, assert_no_internals

SAMPLE = ROOT / "sample_logs"


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "insgnss_cli", *args], capture_output=True, text=True, cwd=ROOT)


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


# ------------------------------------------------------------------ simulated walk (no data needed)
@pytest.fixture(scope="module")
def simulated_walk(tmp_path_factory):
    """A 1.4/0.8 m/s walk with ±45°/s turns, 4 Hz GNSS with a Doppler σ of 0.1 m/s (u-blox-like)."""
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario

    turns = []
    for k in range(6):
        turns += [{"kind": "turn", "rate_deg_s": 45 * (-1) ** k, "duration_s": 4}, {"kind": "cruise", "duration_s": 3}]
    sc = Scenario.model_validate({
        "seed": 5, "start": {"lat_deg": 45.07, "lon_deg": 7.69, "h_m": 240.0, "heading_deg": 30.0},
        "motion": [{"kind": "static", "duration_s": 10}, {"kind": "accelerate", "to_speed_m_s": 1.4, "duration_s": 2}]
        + turns + [{"kind": "accelerate", "to_speed_m_s": 0.8, "duration_s": 2}] + turns
        + [{"kind": "stop", "duration_s": 2}],
        "imu": {"rate_hz": 100}, "gnss": {"rate_hz": 4, "errors": {"doppler_sigma_m_s": 0.1}},
        "outputs": {"adis": True, "trial": True, "rinex": False}})
    out = tmp_path_factory.mktemp("walk") / "sim"
    run_scenario(sc, out)
    return out / "trial.h5"


@pytest.mark.parametrize("yaw_deg", [150.0, -100.0])
def test_simulated_walk_mounting_yaw_from_the_acceleration_directions(simulated_walk, tmp_path, yaw_deg):
    trial = tmp_path / "trial.h5"
    trial.write_bytes(simulated_walk.read_bytes())
    C_imu_b = C_of_rpy([0.0, 0.0, yaw_deg])
    with h5py.File(trial, "r+") as f:  # the simulated body axes → IMU axes turned by yaw_deg: x_imu = C_imu_bᵀ x_b
        for k in ("imu/dtheta", "imu/dvel"):
            f[k][...] = f[k][()] @ C_imu_b
    data = {"trial": str(trial), "reference": "trial", "filter": {"kind": "ekf", "coupling": "lc", "states": 15},
            "imu": {"preset": "adis16488"}, "gnss": {"source": "bestpos", "lever_arm_m": [0.0, 0.0, 0.0]},
            "alignment": {"mode": "static", "static_span_s": 8.0},
            "output": {"dir": str(tmp_path / "cal"), "plots": False}}
    res = run_calibration(Config.model_validate(data), data)
    assert res["platform"] == "pedestrian" and res["moving_speed_m_s"] < 1.4
    m = res["estimates"]["imu.mounting_rpy_deg"]
    assert m["observable"] and m["gross"]["decided_by_directions"]
    sigma = m["sigma"][2]
    written = res["written"]["imu.mounting_rpy_deg"]
    assert 0 < sigma < 2.0 and abs(_wrap(written[2] - yaw_deg)) <= 3 * sigma, (written, sigma)
    assert written[:2] == [0.0, 0.0]
    off = res["estimates"]["imu.time_offset_s"]  # the simulator has none
    assert off["observable"] and abs(off["value"]) <= 3 * off["sigma"], off
    assert f"write imu.mounting_rpy_deg: {written}" in res["warnings"][0]


# ------------------------------------------------------------------ the real walk, default mounting
@pytest.fixture(scope="module")
def walk_calibration(tmp_path_factory):
    folder = tmp_path_factory.mktemp("walkcal")
    cfg = walk_config(folder)
    out = folder / "cal"
    res = cli("calibrate", str(cfg), "--set", "imu.mounting_rpy_deg=[0,0,0]", "--set", f"output.dir={out}")
    assert res.returncode == 0, res.stdout + res.stderr
    return res, out, cfg


def test_walk_calibrate_finds_the_yaw_and_says_what_to_write(walk_calibration):
    res, out, _ = walk_calibration
    cal = json.loads((out / "calibration.json").read_text())
    assert cal["platform"] == "pedestrian" and cal["moving_speed_m_s"] < 1.0  # from the Doppler σ, not 3 m/s
    m = cal["estimates"]["imu.mounting_rpy_deg"]
    assert m["observable"] and m["gross"]["yaw_observable"] and m["gross"]["mounting_rpy_deg"][2] in (180.0, -180.0)
    written = cal["written"]["imu.mounting_rpy_deg"]
    # the dataset's nominal 180°; the data say ~11° more (the hand's hold), checked by processing below
    assert written[:2] == [0.0, 0.0] and abs(_wrap(written[2] - 180.0)) <= 15.0, written
    assert 0 < m["sigma"][2] < 5.0
    # the triple to write, on the console and in the warning, and in calibrated.yaml
    assert f"  imu.mounting_rpy_deg: {json.dumps(written)}" in res.stdout.splitlines()
    assert f"write imu.mounting_rpy_deg: {written}" in res.stderr
    assert yaml.safe_load((out / "calibrated.yaml").read_text())["imu"]["mounting_rpy_deg"] == written
    assert_no_internals(res.stdout + res.stderr)
    assert_no_internals((out / "calibration.json").read_text())


def _process(cfg: Path, out: Path, *sets: str) -> dict:
    sets = ("reference.datum_offset_enu_m=spp", f"output.dir={out}", "output.plots=false", "smoother.enabled=false",
            *sets)
    res = cli("process", str(cfg), *(a for s in sets for a in ("--set", s)))
    assert res.returncode == 0, res.stdout + res.stderr
    return json.loads((out / "report.json").read_text())


def test_walk_processed_with_the_calibrated_mounting(walk_calibration, tmp_path):
    """TC with calibrated.yaml: not diverged, horizontal RMS as the hand-set config's (0.45 m,
    docs/real-data-tc-walk.md), and its forward axis closer to the course over ground."""
    _, out, cfg = walk_calibration
    cal = _process(out / "calibrated.yaml", tmp_path / "cal")
    hand = _process(cfg, tmp_path / "hand")
    assert cal["health"]["verdict"] == "ok"
    rms_cal, rms_hand = cal["rms"]["position_horizontal_m"], hand["rms"]["position_horizontal_m"]
    assert rms_cal <= 1.1 * rms_hand and rms_cal < 1.0, (rms_cal, rms_hand)
    c_cal, c_hand = cal["health"]["course_minus_heading_deg"], hand["health"]["course_minus_heading_deg"]
    assert abs(c_cal) < 6.0 and abs(c_cal) < abs(c_hand), (c_cal, c_hand)


@pytest.mark.parametrize("coupling,states,verdict", [("tc", 17, "ok"), ("lc", 15, "degraded")])
def test_walk_with_the_default_mounting_hints_the_value_to_write(tmp_path, coupling, states, verdict):
    """TC stays consistent with any yaw (its heading is then the IMU's y axis'), LC degrades: both
    say the mounting to try, composed with the configured one."""
    cfg = walk_config(tmp_path, filter={"kind": "ekf", "coupling": coupling, "states": states},
                       imu={"mounting_rpy_deg": [0.0, 0.0, 0.0]})
    data = yaml.safe_load(cfg.read_text())
    del data["alignment"]  # a new user's config: the default alignment
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    report = _process(cfg, tmp_path / coupling)
    h = report["health"]
    assert h["verdict"] == verdict and abs(_wrap(h["course_minus_heading_deg"] - 180.0)) < 45.0, h
    hint = next(m for m in h["messages"] if "course over ground" in m)
    triple = json.loads(re.search(r"try imu\.mounting_rpy_deg: (\[[^\]]*\])", hint).group(1))
    assert np.allclose(C_of_rpy(triple), C_of_rpy([0.0, 0.0, 180.0]), atol=1e-9), hint


# ------------------------------------------------------------------ the hint's arithmetic
@pytest.mark.parametrize("configured,course_minus_heading,expected", [
    ([0.0, 0.0, 90.0], 92.0, [0.0, 0.0, 0.0]),  # the nearest multiple of 90°
    ([0.0, 0.0, 90.0], -30.0, [0.0, 0.0, 120.0]),  # under 45°: the difference itself
    ([0.0, 0.0, 0.0], -170.0, [0.0, 0.0, 180.0]),
])
def test_health_hint_composes_with_the_configured_mounting(configured, course_minus_heading, expected):
    n = 200
    t = np.arange(n) * 0.1
    course = np.radians(40.0)
    sol = {"t": t, "v_enu": np.tile([1.2 * math.sin(course), 1.2 * math.cos(course), 0.0], (n, 1)),
           "heading": np.full(n, course - np.radians(course_minus_heading)),
           "sigma_v_enu": np.full((n, 3), 0.05), "sigma_pos_enu": np.full((n, 3), 0.5)}
    innov = {"vel_e": {"count": 100, "rejected": 0, "rms_normalized": 5.0, "mean_normalized": 0.0}}
    h = assess(innov, sol, {}, configured)
    assert h["verdict"] == "degraded" and abs(h["course_minus_heading_deg"] - course_minus_heading) < 1e-6
    triple = json.loads(re.search(r"try imu\.mounting_rpy_deg: (\[[^\]]*\])", h["messages"][-1]).group(1))
    assert np.allclose(C_of_rpy(triple), C_of_rpy(expected), atol=1e-6), h["messages"][-1]


def test_turned_mounting_puts_the_course_on_body_y():
    """Forward axis at c clockwise from body y (course − heading = c): the turned mounting maps it to y."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        rpy, c = list(rng.uniform(-180, 180, 3) * [0.5, 0.25, 1.0]), float(rng.uniform(-180, 180))
        fwd_b = np.array([math.sin(math.radians(c)), math.cos(math.radians(c)), 0.0])
        fwd_imu = C_of_rpy(rpy).T @ fwd_b
        assert np.allclose(C_of_rpy(turned_mounting(rpy, c)) @ fwd_imu, [0.0, 1.0, 0.0], atol=1e-9)


# ------------------------------------------------------------------ item 6: spp
def test_spp_without_raw_observations_names_every_input_that_gives_them(tmp_path):
    from insgnss_cli.convert import Sources, convert

    t = tmp_path / "ins_only.h5"
    convert(Sources(novatel=[SAMPLE / "span.gps"], adis=SAMPLE / "imu.adis"), t)
    res = cli("spp", str(t))
    msg = (res.stdout + res.stderr).strip()
    assert res.returncode == 2 and len(msg.splitlines()) == 1 and "Traceback" not in msg, msg
    for word in ("RANGE/RANGECMP", "RXM-RAWX", "RINEX observation", "RTCM 3 MSM", "RXM-SFRBX", "RINEX navigation"):
        assert word in msg, msg
