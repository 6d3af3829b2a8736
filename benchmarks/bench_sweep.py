"""Benchmark: a 5-point UKF α sweep (LC, 15 states) on the 1-hour 200 Hz benchmark trial, on 2
worker processes vs the same 5 points in sequence.

Each sweep is a fresh ``insgnss sweep-alpha configs/demo.yaml --set trial=<1 h trial> --alpha
1,0.75,0.5,0.25,0.1`` process (no plots), timed from the outside as a user sees it:

* in sequence: ``--workers 1`` on one core (``NUMBA_NUM_THREADS=1``), the points one after
  another, as the one-core speed figures of ``bench_process.py``;
* on 2 workers: ``--workers 2``, a local process pool on the 2 cores; the workers divide the cores
  among the running points (``insgnss_cli.threads``), so the fifth point runs its sigma-point loop
  on both cores once the fourth has finished.

Also printed: the sequential sweep when each point may use every core (the default for one run).
Job-level parallelism alone is bounded by the point count: 5 points on 2 workers take at least
⌈5/2⌉ = 3 point-times, a ratio of 0.6 before any overhead. A warm-up sweep on the sample drive
loads the numba caches of both kernels first (the benchmark trial comes from bench_process.py).
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from pathlib import Path

from bench_process import bench_cache, bench_trial  # this folder is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "demo.yaml"
ALPHAS = "1,0.75,0.5,0.25,0.1"
WORKERS = 2


def sweep(out: Path, workers: int, threads: int | None, trial: Path | None) -> float:
    """Wall time of one sweep-alpha command (``threads`` = NUMBA_NUM_THREADS, None = numba's default)."""
    cmd = [sys.executable, "-m", "insgnss_cli", "sweep-alpha", str(CONFIG), "--alpha", ALPHAS,
           "--workers", str(workers), "--set", f"output.dir={out}", "--set", "output.plots=false"]
    cmd += ["--set", f"trial={trial}"] if trial is not None else []
    env = {**os.environ, **({"NUMBA_NUM_THREADS": str(threads)} if threads else {})}
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
    return time.perf_counter() - t


def main() -> None:
    cache = bench_cache()
    trial = bench_trial(cache)
    sweep(cache / "sweep_warmup", WORKERS, None, None)  # numba caches (serial and threaded kernels)
    out = cache / "sweep"
    sequential = sweep(out, 1, 1, trial)
    parallel = sweep(out, WORKERS, None, trial)
    sequential_threads = sweep(out, 1, None, trial)
    n = len(ALPHAS.split(","))
    bound = math.ceil(n / WORKERS) / n
    print(f"sweep-alpha, {n} UKF LC 15 points on the 1-hour benchmark trial ({os.cpu_count()} CPUs): "
          f"in sequence on one core {sequential:.1f} s, on {WORKERS} workers {parallel:.1f} s, "
          f"ratio {parallel / sequential:.2f} (target <= 0.6; job-level bound {bound:.2f})")
    print(f"  in sequence with every core for each point's sigma-point loop: {sequential_threads:.1f} s "
          f"(ratio of the {WORKERS}-worker sweep to it: {parallel / sequential_threads:.2f})")


if __name__ == "__main__":
    main()
