"""`insgnss calibrate` (insgnss_cli/calibrate/run.py): estimates from the data, with σ and observability.

The real-drive test reproduces a calibration that was done by hand on the same drive
(docs/real-data-lc.md: -0.25 s, 0.125 s, mounting [-6.79, 0, 94.6]): starting from the dataset's
nominal values only (configs/rtklibexplorer-drive-nominal.yaml) the command must land there.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml

from insgnss_cli.calibrate.mounting import C_of_rpy
from insgnss_cli.calibrate.run import run_calibration
from insgnss_cli.calibrate.summary import summary_lines
from insgnss_cli.config import Config, load_config
from tests.conftest import ROOT, assert_no_internals, shared_file

DRIVE = "rtklibexplorer-gnss-imu/drive_0708/imu_1934.csv"
OUTAGES_30 = "gnss.outages={first_s: 60, every_s: 60, length_s: 30}"


def _forward_axis(rpy):
    """Pitch and yaw [deg] of the body forward axis seen in the IMU frame (roll-free comparison)."""
    f = C_of_rpy(rpy).T @ np.array([0.0, 1.0, 0.0])
    return math.degrees(math.asin(f[2])), math.degrees(math.atan2(f[0], f[1]))


@pytest.fixture(scope="module")
def drive_calibration(tmp_path_factory):
    shared_file(DRIVE)
    out = tmp_path_factory.mktemp("drive") / "cal"
    cfg, data = load_config(ROOT / "configs" / "rtklibexplorer-drive-nominal.yaml", [f"output.dir={out}"])
    res = run_calibration(cfg, data)
    return res, out


def test_real_drive_reproduces_hand_calibration(drive_calibration):
    res, out = drive_calibration
    assert json.loads((out / "calibration.json").read_text()) == res
    est = res["estimates"]
    off, lat, mount = est["imu.time_offset_s"], est["gnss.velocity_latency_s"], est["imu.mounting_rpy_deg"]
    assert off["observable"] and abs(off["value"] - (-0.25)) <= 0.03 and 0 < off["sigma"] < 0.03
    assert off["config_value"] == 0.0
    assert lat["observable"] and abs(lat["value"] - 0.125) <= 0.03 and 0 < lat["sigma"] < 0.03
    assert mount["observable"]
    assert abs(mount["value"][0] - (-6.79)) <= 0.5 and abs(mount["value"][2] - 94.6) <= 0.5
    # the same physically: the forward axis of both mountings within 0.5 deg
    p, y = _forward_axis(mount["value"])
    ph, yh = _forward_axis([-6.79, 0.0, 94.6])
    assert abs(p - ph) <= 0.5 and abs(y - yh) <= 0.5
    assert mount["gross"]["config_agrees"] and not res["warnings"]
    for key in ("imu.arw_deg_rt_h", "imu.vrw_m_s_rt_h"):
        assert est[key]["observable"] and est[key]["value"] > 0
    for e in est.values():
        assert {"value", "sigma", "unit", "method", "observable", "config_value"} <= set(e)
    cal = yaml.safe_load((out / "calibrated.yaml").read_text())
    assert list(cal) == ["trial", "reference", "filter", "imu", "gnss", "alignment", "constraints", "output"]
    assert cal["imu"]["time_offset_s"] == res["written"]["imu.time_offset_s"]


def test_real_drive_messages_without_internals(drive_calibration):
    """Issue 28 item 6 on the car: the console lines and calibration.json name no source file,
    print no "± None" and no unit after "not observable"."""
    res, out = drive_calibration
    assert res["platform"] == "vehicle" and res["moving_speed_m_s"] == 3.0
    assert_no_internals("\n".join(summary_lines(res) + res["warnings"]))
    assert_no_internals((out / "calibration.json").read_text())


def test_real_drive_calibrated_config_outage_drift(drive_calibration, tmp_path):
    """Forward outage drift (30 s every 60 s) of the calibrated config vs the hand-tuned one:
    not worse than 10 % (it is in fact better, see docs/calibration.md)."""
    from insgnss_cli.pipeline import run

    _, out = drive_calibration
    drift = {}
    hand = ROOT / "configs" / "rtklibexplorer-drive.yaml"
    for name, path in (("calibrated", out / "calibrated.yaml"), ("hand", hand)):
        cfg, _ = load_config(path, [OUTAGES_30, f"output.dir={tmp_path / name}", "output.plots=false"])
        drift[name] = run(cfg, "").report["outage_horizontal_drift_rms_m"]
    assert drift["calibrated"] <= 1.10 * drift["hand"], drift


@pytest.fixture(scope="module")
def simulated_lever_drive(tmp_path_factory):
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario
    from insgnss_cli.yamlio import load_model

    out = tmp_path_factory.mktemp("sim") / "drive"
    sc = load_model(Scenario, ROOT / "configs" / "scenarios" / "lever-offset-drive.yaml")
    run_scenario(sc, out, ROOT / "configs" / "scenarios")
    with h5py.File(out / "trial.h5", "r+") as f:  # IMU tags 0.1 s late: the simulator has no IMU latency
        f["imu/t"][...] = f["imu/t"][()] + 0.1
    return out / "trial.h5", sc


def _sim_config(trial: Path, out: Path) -> tuple[Config, dict]:
    data = {"trial": str(trial), "reference": "trial", "filter": {"kind": "ekf", "coupling": "lc", "states": 15},
            "imu": {"preset": "adis16488"}, "gnss": {"source": "bestpos", "lever_arm_m": [0.0, 0.0, 0.0]},
            "alignment": {"mode": "static", "static_span_s": 25.0},
            "output": {"dir": str(out), "plots": False}}
    return Config.model_validate(data), data


def test_simulated_lever_arm_and_time_offset(simulated_lever_drive, tmp_path):
    trial, sc = simulated_lever_drive
    cfg, data = _sim_config(trial, tmp_path / "cal")
    res = run_calibration(cfg, data)
    est = res["estimates"]
    off = est["imu.time_offset_s"]
    assert off["observable"] and 0 < off["sigma"] < 0.05
    assert abs(off["value"] - (-0.1)) <= 3 * off["sigma"], off  # tags +0.1 s late → offset −0.1 s
    lev = est["gnss.lever_arm_m"]
    truth = np.array(sc.gnss.lever_arm_m)
    sig = np.array([s if s is not None else math.inf for s in lev["sigma"]])
    assert np.all(np.isfinite(sig[:2])) and np.all(sig > 0)
    assert np.all(np.abs(np.array(lev["value"]) - truth) <= 3 * sig), lev
    assert lev["observable"][0]  # turns both ways: the lateral axis is well determined
    assert not lev["observable"][2]  # a car hardly pitches or rolls: z is not
    mount = est["imu.mounting_rpy_deg"]
    assert mount["gross"]["mounting_rpy_deg"] == [0.0, 0.0, 0.0]  # the simulated IMU axes are the body axes
    assert est["gnss.velocity_latency_s"]["value"] <= 3 * est["gnss.velocity_latency_s"]["sigma"]


def test_no_motion_is_not_observable(tmp_path):
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario

    sc = Scenario.model_validate({
        "seed": 3, "start": {"lat_deg": 45.07, "lon_deg": 7.69, "h_m": 240.0, "heading_deg": 30.0},
        "motion": [{"kind": "static", "duration_s": 60}],
        "imu": {"rate_hz": 100}, "gnss": {"rate_hz": 1, "lever_arm_m": [0.5, 1.2, 0.8]},
        "outputs": {"adis": True, "trial": True, "rinex": False}})
    run_scenario(sc, tmp_path / "static")
    cfg, data = _sim_config(tmp_path / "static" / "trial.h5", tmp_path / "cal")
    res = run_calibration(cfg, data)
    est = res["estimates"]
    assert res["platform"] == "static"
    assert_no_internals("\n".join(summary_lines(res)))
    for key in ("imu.mounting_rpy_deg", "gnss.lever_arm_m", "imu.time_offset_s"):
        assert "not observable" in est[key]["note"], est[key]
        assert est[key]["value"] is None or key == "gnss.lever_arm_m"
    assert est["imu.mounting_rpy_deg"]["observable"] is False
    assert est["gnss.lever_arm_m"]["observable"] == [False, False, False]
    assert not est["imu.mounting_rpy_deg"]["gross"]["yaw_observable"]
    assert "gnss.lever_arm_m" not in res["written"] and "imu.mounting_rpy_deg" not in res["written"]
    cal = yaml.safe_load((tmp_path / "cal" / "calibrated.yaml").read_text())
    assert cal["gnss"]["lever_arm_m"] == [0.0, 0.0, 0.0]
