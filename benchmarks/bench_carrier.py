"""Benchmark: the whole ``insgnss process`` command with carrier phase inside the filter (issue 24).

The drive is ``configs/scenarios/rtk-drive.yaml``: one hour at 200 Hz (ADIS16488), a base station
10 km away, GPS + Galileo + BeiDou + GLONASS on two frequencies at 1 Hz, multipath and slips;
simulated once into the benchmark cache. Timed: ``insgnss process`` in its own process (start-up,
reading the trial, SPP, alignment, the filter with double-differenced phase and code and ambiguity
resolution, the smoother, evaluation, report; plots off) on one core (``NUMBA_NUM_THREADS=1``), for
the EKF TC 17 and the UKF TC 17 with ``gnss.carrier: rtk``, after a short run that fills numba's
cache. Prints data seconds, wall seconds and the real-time factor beside the issue's targets
(EKF ≥ 300×, UKF ≥ 60×).

``INSGNSS_BENCH_CARRIER_S=300`` runs a 5-minute variant of the drive (60 s standing, then its laps)
for a quick try; ``INSGNSS_BENCH_CARRIER_KINDS=ekf`` times one filter only.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml
from common import bench_cache, made  # this folder is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "configs" / "scenarios" / "rtk-drive.yaml"
DURATION_S = float(os.environ.get("INSGNSS_BENCH_CARRIER_S", "3600"))
KINDS = os.environ.get("INSGNSS_BENCH_CARRIER_KINDS", "ekf,ukf").split(",")
TARGETS = {"ekf": 300.0, "ukf": 60.0}  # real-time factors of issue 24, whole command, one core
WARM_S = 120.0  # the warm-up run processes this much of the trial (numba's cache; the timed run compiles nothing)


def scenario(duration_s: float) -> dict:
    """rtk-drive.yaml; shorter than its hour: 60 s standing and its laps up to ``duration_s``, only the
    slips and base gaps inside."""
    sc = yaml.safe_load(SCENARIO.read_text())
    if duration_s >= sum(seg["duration_s"] for seg in sc["motion"]):
        return sc
    motion, t = [{"kind": "static", "duration_s": 60}], 60.0
    for seg in sc["motion"][1:]:
        if t >= duration_s:
            break
        motion.append(seg)
        t += seg["duration_s"]
    sc["motion"] = motion
    sc["gnss"]["slips"] = [s for s in sc["gnss"]["slips"] if s["t_s"] < t]
    sc["base"]["slips"] = [s for s in sc["base"]["slips"] if s["t_s"] < t]
    sc["base"]["gaps"] = [g for g in sc["base"]["gaps"] if g[1] < t]
    return sc


def simulate(folder: Path) -> None:
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario
    from insgnss_cli.yamlio import parse_model

    run_scenario(parse_model(Scenario, scenario(DURATION_S), "bench-carrier"), folder)


def config(trial: Path, cache: Path) -> Path:
    """EKF TC 17 + gnss.carrier: rtk on the trial (the simulated receiver's σ's: code 0.3 m noise + 0.5 m
    multipath at zenith), static alignment on the standing start, reference = the truth."""
    sc = scenario(DURATION_S)
    data = {"trial": str(trial), "reference": "trial", "filter": {"kind": "ekf", "coupling": "tc", "states": 17},
            "imu": {"preset": "adis16488"},
            "gnss": {"source": "spp", "carrier": "rtk", "lever_arm_m": sc["gnss"]["lever_arm_m"],
                     "elevation_mask_deg": sc["gnss"]["mask_deg"], "sigma_zenith_m": 0.6, "doppler_sigma_m_s": 0.05},
            "alignment": {"mode": "static", "static_span_s": 50.0, "heading_deg": sc["start"]["heading_deg"]},
            "output": {"dir": str(cache / "carrier_out"), "rate_hz": 10, "plots": False}}
    path = cache / "bench_carrier.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def process(cfg: Path, kind: str, *extra: str) -> tuple[dict, float]:
    """``insgnss process CFG --set filter.kind=KIND ...`` on one core: (report.json, whole-command wall s)."""
    out = cfg.parent / f"carrier_out_{kind}"
    cmd = [sys.executable, "-m", "insgnss_cli", "process", str(cfg), "--set", f"filter.kind={kind}",
           "--set", f"output.dir={out}", *extra]
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    tic = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - tic
    if res.returncode not in (0, 3):  # 3: diverged, still timed (and said)
        sys.exit(f"process failed ({res.returncode}): {res.stderr.strip()}")
    return json.loads((out / "report.json").read_text()), wall


def main() -> None:
    cache = bench_cache()
    sim = cache / f"carrier_rtk_drive_{DURATION_S:.0f}s"
    trial = made(sim / "trial.h5", lambda _: simulate(sim), "simulated drive with a base (rtk-drive.yaml)")
    cfg = config(trial, cache)
    for kind in KINDS:
        process(cfg, kind, "--set", f"processing.end_s={min(WARM_S, DURATION_S)}")  # warm-up: numba cache
        report, wall = process(cfg, kind)
        data_s = report["timing"]["data_s"]
        c = report.get("carrier", {})
        print(f"{kind.upper()} TC 17 + carrier rtk (one core, smoother on, plots off): data seconds {data_s:.1f}, "
              f"wall seconds {wall:.2f}, real-time factor {data_s / wall:.0f}x (target {TARGETS[kind]:.0f}x); "
              f"filter loop {report['timing'].get('loop_s', float('nan')):.2f} s, smoother "
              f"{report['timing'].get('smoother_s', float('nan')):.2f} s; fixed fraction "
              f"{c.get('fixed_fraction', float('nan')):.3f}, health {report['health']['verdict']}", flush=True)


if __name__ == "__main__":
    main()
