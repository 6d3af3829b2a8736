"""``gnss.source: rtk``: the loosely coupled filter on the carrier-phase solution of a simulated drive
with a base station 2 km away (known truth): the report counts the fixed and float epochs it used,
and the solution is an order of magnitude closer to the truth than the same filter on this
project's single-point solution of the same observations."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from insgnss_cli.commands.rtk import rtk_config, write_rtk
from insgnss_cli.config import load_config
from insgnss_cli.nav.earth import geodetic_to_ecef
from insgnss_cli.pipeline import run
from insgnss_cli.pipeline.rtk import run_trial
from insgnss_cli.simulate.run import run_scenario
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.store import Trial
from insgnss_cli.yamlio import parse_model
from tests.carrier_trials import antenna_truth_e, drive_with_base

SCENARIO = drive_with_base(5, 60, (60, 40))
RTK_SET: list[str] = []  # the defaults: every frequency (L1 + L2C, E1 + E5a)


@pytest.fixture(scope="module")
def trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rtklc")
    run_scenario(parse_model(Scenario, SCENARIO, "test"), out / "sim")
    cfg = rtk_config(RTK_SET)
    path = out / "sim" / "trial.h5"
    write_rtk(path, run_trial(Trial(path), cfg, "kinematic"), cfg, "kinematic")
    return path


def _run(trial: Path, folder: Path, source: str) -> dict:
    data = {"trial": str(trial), "reference": "trial", "filter": {"kind": "ekf", "coupling": "lc", "states": 15},
            "imu": {"preset": "adis16488"}, "gnss": {"source": source, "lever_arm_m": [0.0, 0.4, 1.3]},
            "alignment": {"mode": "static", "static_span_s": 50.0, "heading_deg": 15.0},
            "output": {"dir": str(folder / source), "rate_hz": 10, "plots": False}}
    path = folder / f"{source}.yaml"
    path.write_text(yaml.safe_dump(data))
    cfg, raw = load_config(path)
    return run(cfg, yaml.safe_dump(raw)).report


def test_lc_on_the_rtk_solution_counts_its_fixes_and_beats_spp(trial, tmp_path):
    rtk = Trial(trial)["gnss/rtk"]
    status = np.asarray(rtk["status"])
    rep = _run(trial, tmp_path, "rtk")
    g = rep["gnss"]
    assert g["source"] == "rtk" and g["rtk"] == "trial /gnss/rtk"  # the stored solution of the same settings
    assert g["rtk_fixed"] == int((status == 1).sum()) and g["rtk_float"] == int((status == 2).sum())
    assert g["rtk_fixed"] > 0.8 * g["rtk_epochs"]
    hor_rtk = float(np.hypot(*rep["smoothed"]["rms"]["position_enu_m"][:2]))
    hor_spp = float(np.hypot(*_run(trial, tmp_path, "spp")["smoothed"]["rms"]["position_enu_m"][:2]))
    assert hor_rtk < 0.05 and hor_rtk < 0.1 * hor_spp, (hor_rtk, hor_spp)
    assert rep["health"]["verdict"] != "diverged"


def test_dual_frequency_fix_holds_while_driving_and_is_right(trial):
    """L1 + L2C / E1 + E5a on the moving rover: the fix made standing is kept once the car drives (the
    wrong-fix guard's floor, rtk.fix_guard_floor_cycles: without it 56 of 199 epochs were fixed), and
    every fixed epoch is within 5 cm of the true antenna at its reception time."""
    g = Trial(trial)["gnss/rtk"]
    status, t_tag = np.asarray(g["status"]), np.asarray(g["t"])
    antenna = antenna_truth_e(trial.parent / "truth.h5", t_tag, SCENARIO["gnss"]["lever_arm_m"])
    err = np.linalg.norm(geodetic_to_ecef(np.asarray(g["lat"]), np.asarray(g["lon"]), np.asarray(g["h"])) - antenna,
                         axis=1)
    fixed = status == 1
    assert fixed.mean() >= 0.95, status
    assert np.all(err[fixed] < 0.05), float(np.max(err[fixed]))

