"""Benchmark: `insgnss process` (no plots) on a simulated 1-hour 200 Hz ADIS16488 trial with 1 Hz GNSS.

The trial is simulated once into a cache folder (a city loop repeated for an hour). Each filter
variant runs in its own process so that numba compilation (cached on disk after the first run)
and peak memory are measured per variant; the first, compiling run is discarded. Prints data
seconds, wall seconds, real-time factor and peak RSS; each figure is the median of
``INSGNSS_BENCH_REPEAT`` (3) runs. One core: ``NUMBA_NUM_THREADS=1``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from common import bench_cache  # noqa: F401  (bench_sweep imports it from here too)

HOURS = float(os.environ.get("INSGNSS_BENCH_HOURS", "1"))
VARIANTS = [("ekf", "lc", 15), ("ekf", "lc", 27), ("ekf", "tc", 17), ("ekf", "tc", 29),
            ("ukf", "lc", 15), ("ukf", "tc", 29)]

LAP = [
    {"kind": "accelerate", "to_speed_m_s": 12, "duration_s": 8}, {"kind": "cruise", "duration_s": 30},
    {"kind": "turn", "rate_deg_s": 9, "duration_s": 10}, {"kind": "cruise", "duration_s": 30},
    {"kind": "turn", "rate_deg_s": -9, "duration_s": 10}, {"kind": "cruise", "duration_s": 20},
    {"kind": "stop", "duration_s": 6}, {"kind": "static", "duration_s": 6},
]


def scenario(path: Path, reference_hz: float = 10.0) -> None:
    import yaml

    lap_s = sum(s["duration_s"] for s in LAP)
    laps = int((HOURS * 3600 - 60) // lap_s)
    sc = {"seed": 7, "start": {"lat_deg": 45.07, "lon_deg": 7.69, "h_m": 240.0},
          "motion": [{"kind": "static", "duration_s": 60}] + LAP * laps,
          "imu": {"rate_hz": 200, "preset": "adis16488"},
          "gnss": {"rate_hz": 1, "lever_arm_m": [0.0, 0.4, 1.3]},
          "reference": {"rate_hz": reference_hz},
          "outputs": {"adis": True, "rawimusx": False, "trial": True, "rinex": False}}  # fmt: skip
    path.write_text(yaml.safe_dump(sc))


def run_variant(trial: Path, kind: str, coupling: str, states: int, out: Path, threads: int = 1,
                smoother: bool = True) -> dict:
    """One ``process`` run in its own process; ``threads`` = NUMBA_NUM_THREADS (the UKF's sigma-point
    loop). ``command_s`` is that whole process's wall time (start-up, imports, loading included)."""
    code = f"""
import json, time
from pathlib import Path
from insgnss_cli.timing import peak_rss_mb
from insgnss_cli.config import load_config
from insgnss_cli.pipeline import run
cfg, _ = load_config(Path({str(CONFIG)!r}), ["trial={trial}", "filter.kind={kind}", "filter.coupling={coupling}",
                     "filter.states={states}", "output.dir={out}", "output.plots=false",
                     "smoother.enabled={str(smoother).lower()}"])
r = run(cfg).report
r["peak_rss_mb"] = peak_rss_mb()
print(json.dumps({{k: r[k] for k in ("timing", "peak_rss_mb")}}))
"""
    env = {**os.environ, "NUMBA_NUM_THREADS": str(threads)}
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env)
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["command_s"] = time.perf_counter() - t0
    return out


CONFIG = Path(__file__).resolve().parents[1] / "configs" / "demo.yaml"


def bench_trial(cache: Path, reference_hz: float = 10.0) -> Path:
    """The simulated benchmark trial (simulated on first use, then kept in the cache folder); with
    ``reference_hz`` 200 its reference (INSPVAX truth) comes at the IMU rate."""
    sim = cache / (f"process_{HOURS:g}h" + (f"_ref{reference_hz:g}" if reference_hz != 10.0 else ""))
    if not (sim / "trial.h5").exists():
        from insgnss_cli.simulate.run import run_scenario
        from insgnss_cli.simulate.scenario import Scenario
        from insgnss_cli.yamlio import load_model

        scenario(cache / "process_scenario.yaml", reference_hz)
        t = time.perf_counter()
        run_scenario(load_model(Scenario, cache / "process_scenario.yaml"), sim)
        print(f"simulated the benchmark trial in {time.perf_counter() - t:.0f} s: {sim / 'trial.h5'}")
    return sim / "trial.h5"


def bench_trial_multi(cache: Path) -> Path:
    """The same drive with GPS, Galileo, BeiDou and GLONASS (~22 satellites per epoch), simulated once."""
    sim = cache / f"process_multi_{HOURS:g}h"
    if not (sim / "trial.h5").exists():
        from insgnss_cli.simulate.bench import multi_gnss_bench_scenario
        from insgnss_cli.simulate.run import run_scenario
        from insgnss_cli.simulate.scenario import Scenario
        from insgnss_cli.yamlio import parse_model

        t = time.perf_counter()
        run_scenario(parse_model(Scenario, multi_gnss_bench_scenario(HOURS), "bench"), sim)
        print(f"simulated the multi-GNSS benchmark trial in {time.perf_counter() - t:.0f} s: {sim / 'trial.h5'}")
    return sim / "trial.h5"


REPEAT = int(os.environ.get("INSGNSS_BENCH_REPEAT", "3"))


def measured(*args, **kw) -> dict:
    """:func:`run_variant` ``REPEAT`` times: the run of median whole-command time, with the range
    (a shared 2-core machine varies by ±15 % from run to run)."""
    runs = sorted((run_variant(*args, **kw) for _ in range(REPEAT)), key=lambda r: r["command_s"])
    mid = dict(runs[len(runs) // 2])
    mid["command_range_s"] = (runs[0]["command_s"], runs[-1]["command_s"])
    mid["peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs)
    return mid


def _print(label: str, r: dict) -> None:
    t = r["timing"]
    lo, hi = r.get("command_range_s", (r["command_s"], r["command_s"]))
    print(f"process {label}: data {t['data_s']:.0f} s, filter loop {t['loop_s']:.2f} s, smoother "
          f"{t['smoother_s']:.2f} s, run {t['wall_s']:.2f} s, whole command {r['command_s']:.2f} s "
          f"(median of {REPEAT}, {lo:.2f}-{hi:.2f}) = {t['data_s'] / r['command_s']:.0f}x real time, "
          f"peak RSS {r['peak_rss_mb']:.0f} MB", flush=True)


def main() -> None:
    cache = bench_cache()
    trial = bench_trial(cache)
    multi = bench_trial_multi(cache)
    out = cache / "out_ekf_tc_17_multi"
    run_variant(multi, "ekf", "tc", 17, out)  # warm
    for smoother in (False, True):
        _print(f"EKF TC 17 states on 4 GNSS (+3 ISB, ~22 satellites/epoch; one core, "
               f"{'with smoother' if smoother else 'forward only'})", measured(multi, "ekf", "tc", 17, out, 1,
                                                                              smoother))
    ref200 = bench_trial(cache, 200.0)
    out = cache / "out_ekf_lc_15_ref200"
    run_variant(ref200, "ekf", "lc", 15, out)  # warm
    for smoother in (False, True):
        _print(f"EKF LC 15 states, 200 Hz reference (one core, {'with smoother' if smoother else 'forward only'})",
               measured(ref200, "ekf", "lc", 15, out, 1, smoother))
    for kind, coupling, states in VARIANTS:
        out = cache / f"out_{kind}_{coupling}_{states}"
        cores = os.cpu_count() or 1
        for threads in (1, cores) if kind == "ukf" and cores > 1 else (1,):
            run_variant(trial, kind, coupling, states, out, threads)  # compile / warm the numba cache
            on = "one core" if threads == 1 else f"{threads} threads"
            fwd = measured(trial, kind, coupling, states, out, threads, smoother=False)
            sm = measured(trial, kind, coupling, states, out, threads, smoother=True)
            for label, r in (("forward only", fwd), ("with smoother", sm)):
                _print(f"{kind.upper()} {coupling.upper()} {states} states ({on}, {label})", r)
            added = sm["timing"]["wall_s"] / fwd["timing"]["wall_s"] - 1.0
            print(f"  smoothing adds {100 * added:.0f} % to the forward run")


if __name__ == "__main__":
    main()

