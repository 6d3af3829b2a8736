"""Benchmark: the whole ``insgnss rtk`` command on one hour of simulated 1 Hz data.

A rover driving a 1 km circle and a base 10 km away, GPS + Galileo + BeiDou + GLONASS (float-only)
on two frequencies (~30 satellites, ~25 above 10°), multipath, residual ionosphere and 12 cycle slips
(``tests/rtk_trials.simulated_pair``), written once as a trial into the benchmark cache. Timed: the
command in its own process (start-up, reading the trial, SPP, the RTK filter, writing /gnss/rtk and
a .pos file), after one run that fills numba's cache. Prints data seconds, wall seconds and the
real-time factor.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from common import bench_cache, made  # this folder is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.rtk_trials import simulated_pair, write_sim_trial  # noqa: E402

DURATION_S = float(os.environ.get("INSGNSS_BENCH_RTK_S", "3600"))


def main() -> None:
    trial = made(bench_cache() / f"rtk_sim_{DURATION_S:.0f}s.h5",
                 lambda p: write_sim_trial(simulated_pair(DURATION_S), p), "simulated rover+base trial")
    out, pos = bench_cache() / "rtk_out.h5", bench_cache() / "rtk_out.pos"
    cmd = [sys.executable, "-m", "insgnss_cli", "rtk", str(trial), "-o", str(out), "--pos", str(pos),
           "--set", "rtk.systems=[GPS, GALILEO, BEIDOU, GLONASS]"]
    subprocess.run(cmd, check=True, capture_output=True)  # warm-up: numba cache
    tic = time.perf_counter()
    p = subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - tic
    print(p.stdout.strip())
    print(f"data seconds {DURATION_S:.1f}, wall seconds {wall:.2f}, real-time factor {DURATION_S / wall:.0f}")


if __name__ == "__main__":
    main()
