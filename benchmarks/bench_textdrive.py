"""Benchmark: text in → solution out on a 1-hour 200 Hz ADIS16488 drive in KF-GINS's own text format,
against KF-GINS (C++) on the same files (issue 27).

The drive is the process benchmark's city loop (bench_process.LAP) simulated once with
``outputs.kf_gins`` into the cache folder. Rows printed:

* text reader MB/s per format (KF-GINS IMU / GNSS / nav, rtklibexplorer _sf.csv, RTKLIB .pos; the
  last four written at 200 Hz from the drive's truth and IMU so that the files are tens of MB);
* ``convert`` (IMU + GNSS text, no reference): wall and peak memory;
* ``process`` (EKF LC 27 states, forward only, plots off, one core) on the converted trial;
* ``process`` straight from the text sources in the config (fresh cache each run);
* KF-GINS on the same two files (set ``KF_GINS`` to its executable; else the issue's 13.3 s). It
  builds from github.com/i2Nav-WHU/KF-GINS with its bundled Eigen 3.3.9, yaml-cpp and abseil:
  ``cmake -B build -DCMAKE_BUILD_TYPE=Release && make -C build KF-GINS`` → ``bin/KF-GINS``; its
  initial position, velocity and attitude are the truth 1 s into the static start (insgnss levels
  on that start itself, with the heading given: the 7-column GNSS text has no velocity).

Whole commands are timed (interpreter start-up and imports included); each command's row gives the
data seconds, wall and CPU (user + system) seconds, the real-time factor (data / wall) and the peak
memory (maximum resident set), all from ``/usr/bin/time``; the last line the ratio to KF-GINS by
wall and by CPU time (the issue's "one core": CPU seconds vary less on a shared machine). Each
figure is the best of ``INSGNSS_BENCH_REPEAT`` (3), the peak the largest.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from bench_process import HOURS, LAP  # this folder is on sys.path when run as a script
from common import bench_cache, made

from insgnss_cli import GPS_WEEK_S

REPEAT = int(os.environ.get("INSGNSS_BENCH_REPEAT", "3"))
ISSUE_KF_GINS_S = 13.3  # the issue's KF-GINS time on the same kind of drive when no executable is given
LEVER_RFU_M = [0.0, 0.4, 1.3]  # antenna in the body frame (x right, y forward, z up)
TIME = "/usr/bin/time"  # GNU time: a command's own CPU seconds and maximum resident set


def drive(cache: Path) -> Path:
    """The simulated drive folder with kf_gins_imu.txt, kf_gins_gnss.txt, truth.h5."""
    sim = cache / f"textdrive_{HOURS:g}h"
    if not (sim / "kf_gins_imu.txt").exists():
        from insgnss_cli.simulate.run import run_scenario
        from insgnss_cli.simulate.scenario import Scenario
        from insgnss_cli.yamlio import parse_model

        lap_s = sum(s["duration_s"] for s in LAP)
        sc = {"seed": 7, "start": {"lat_deg": 30.5, "lon_deg": 114.3, "h_m": 20.0},
              "motion": [{"kind": "static", "duration_s": 60}] + LAP * int((HOURS * 3600 - 60) // lap_s),
              "imu": {"rate_hz": 200, "preset": "adis16488"},
              "gnss": {"rate_hz": 1, "lever_arm_m": LEVER_RFU_M},
              "outputs": {"adis": False, "rawimusx": False, "trial": False, "rinex": False, "kf_gins": True}}
        t = time.perf_counter()
        run_scenario(parse_model(Scenario, sc, "bench"), sim)
        print(f"simulated the text drive in {time.perf_counter() - t:.0f} s: {sim}")
    return sim


def _truth(sim: Path) -> dict[str, np.ndarray]:
    import h5py

    with h5py.File(sim / "truth.h5", "r") as f:
        return {k: f["truth"][k][()] for k in ("t", "lat", "lon", "h", "v_enu", "roll", "pitch", "heading")}


def _rates_from_imu(sim: Path, week: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    from insgnss_cli.decode.text import read_kf_gins_imu

    imu, _ = read_kf_gins_imu(sim / "kf_gins_imu.txt", week)
    dt = np.diff(imu["t"], prepend=imu["t"][0] - 0.005)[:, None]
    return imu["t"], imu["dtheta"] / dt, imu["dvel"] / dt


def format_inputs(sim: Path, week: int) -> dict[str, tuple[Path, str, str]]:
    """Files of every text format, written once: {label: (path, kind, format)}."""
    from insgnss_cli.simulate import kf_gins_writer as kf

    tr = None

    def truth() -> dict[str, np.ndarray]:
        nonlocal tr
        tr = tr or _truth(sim)
        return tr

    deg = 180.0 / np.pi

    def gnss200(p: Path) -> None:
        s = truth()
        kf.write_kf_gins_gnss(p, s["t"], s["lat"], s["lon"], s["h"], np.tile([0.5, 0.6, 1.2], (len(s["t"]), 1)))

    def nav200(p: Path) -> None:
        s = truth()
        kf.write_kf_gins_nav(p, s["t"], s["lat"], s["lon"], s["h"], s["v_enu"], s["roll"], s["pitch"], s["heading"])

    def pos200(p: Path) -> None:  # RTKLIB .pos, calendar GPST, lat/lon/h, Q ns, σ's, age, ratio
        s = truth()
        stamp = np.datetime64("1980-01-06T00:00:00", "ms") + np.round(s["t"] * 1000).astype("timedelta64[ms]")
        day = np.datetime_as_string(stamp, unit="ms")
        n = len(day)
        cols = np.column_stack((s["lat"] * deg, s["lon"] * deg, s["h"], np.ones(n), np.full(n, 12), np.full(n, 0.01),
                                np.full(n, 0.01), np.full(n, 0.02), np.zeros((n, 3)), np.zeros(n), np.full(n, 99.9)))
        with open(p, "w") as f:
            f.write("%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   "
                    "sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n")
            fmt = "%s %14.9f %14.9f %10.4f %3d %3d %8.4f %8.4f %8.4f %8.4f %8.4f %8.4f %6.2f %6.1f\n"
            for k in range(0, n, 50_000):
                f.write("".join(fmt % (d.replace("-", "/").replace("T", " "), *r)
                                for d, r in zip(day[k:k + 50_000], cols[k:k + 50_000].tolist(), strict=True)))

    def csv200(p: Path) -> None:  # rtklibexplorer _sf.csv: GPST s since 1970, acc [g], gyro [rad/s], 4 unused
        t, w, f_b = _rates_from_imu(sim, week)
        rows = np.column_stack((t + 315964800.0, f_b / 9.80665, w, np.zeros((len(t), 4))))
        np.savetxt(p, rows, fmt=["%.4f"] + ["%.7f"] * 6 + ["%d"] * 4, delimiter=",")

    files = {"KF-GINS IMU": (sim / "kf_gins_imu.txt", "imu", "kf-gins")}
    for label, name, make, kind, fmt in (
            ("KF-GINS GNSS (200 Hz)", "gnss200.txt", gnss200, "gnss", "kf-gins"),
            ("KF-GINS nav (200 Hz)", "truth200.nav", nav200, "reference", "kf-gins-nav"),
            ("RTKLIB .pos (200 Hz)", "sol200.pos", pos200, "gnss", "rtklib-pos"),
            ("rtklibexplorer _sf.csv (200 Hz)", "imu200_sf.csv", csv200, "imu", "rtklibexplorer")):
        files[label] = (made(sim / name, make, label), kind, fmt)
    return files


def reader_rates(files: dict[str, tuple[Path, str, str]], week: int) -> None:
    import numba  # noqa: F401  (loaded as in `process`: the text readers then use the compiled table reader)

    from insgnss_cli.decode import text

    read = {"imu": lambda p, f: text.read_imu_text(p, f, week), "gnss": lambda p, f: text.read_gnss_text(p, f, week),
            "reference": lambda p, f: text.read_reference_text(p, f)}
    for label, (path, kind, fmt) in files.items():
        walls, cpus = [], []
        for _ in range(REPEAT):
            c, w = time.process_time(), time.perf_counter()
            read[kind](path, fmt)
            cpus.append(time.process_time() - c)
            walls.append(time.perf_counter() - w)
        mb = path.stat().st_size / 1e6
        print(f"text reader {label}: {mb:.0f} MB, best wall {min(walls):.2f} s = {mb / min(walls):.0f} MB/s "
              f"(CPU {mb / min(cpus):.0f} MB/s)", flush=True)


def timed(cmd: list[str], env: dict | None = None, cwd: Path | None = None) -> tuple[float, float, float]:
    """(wall s, CPU s, peak RSS MB) of one command, via /usr/bin/time (the child's own CPU time and
    maximum resident set: on a shared machine CPU seconds vary less than wall seconds)."""
    if not Path(TIME).exists():  # not getrusage here: Linux carries a parent's peak over into its children
        raise SystemExit(f"bench_textdrive needs {TIME} for the commands' peak memory (apt-get install time)")
    with tempfile.NamedTemporaryFile("r", suffix=".time") as out:
        t = time.perf_counter()
        res = subprocess.run([TIME, "-f", "%U %S %M", "-o", out.name, *cmd], capture_output=True, text=True,
                             env=env, cwd=cwd)
        wall = time.perf_counter() - t
        if res.returncode != 0:
            raise RuntimeError(f"{cmd[:4]} failed ({res.returncode}): {res.stderr[-2000:]}")
        user, sys_s, rss_kb = (float(v) for v in out.read().split()[-3:])
        return wall, user + sys_s, rss_kb / 1024.0


def best(cmd: list[str], before=None, **kw) -> tuple[float, float, float]:
    """Best wall and best CPU seconds of REPEAT runs, and the largest peak RSS."""
    runs = []
    for _ in range(REPEAT):
        if before is not None:
            before()
        runs.append(timed(cmd, **kw))
    return min(r[0] for r in runs), min(r[1] for r in runs), max(r[2] for r in runs)


def _row(label: str, data_s: float, wall_s: float, cpu_s: float, peak_mb: float) -> None:
    print(f"{label}: data {data_s:.0f} s, best wall {wall_s:.2f} s, best CPU {cpu_s:.2f} s, "
          f"{data_s / wall_s:.0f}x real time, peak RSS {peak_mb:.0f} MB", flush=True)


def _data_s(out: Path) -> float:
    """Data seconds of a run of ``process`` (its report's timing)."""
    return float(json.loads((out / "report.json").read_text())["timing"]["data_s"])


def kf_gins_config(sim: Path, out: Path, week: int) -> Path:
    """KF-GINS's YAML for the drive: initial state from the truth at the first IMU epoch after 1 s."""
    tr = _truth(sim)
    k = 200  # start 1 s in (KF-GINS needs a GNSS epoch after its start time)
    deg = 180.0 / np.pi
    t0 = float(tr["t"][k] - week * GPS_WEEK_S)
    v = tr["v_enu"][k]
    cfg = {"imupath": str(sim / "kf_gins_imu.txt"), "gnsspath": str(sim / "kf_gins_gnss.txt"),
           "outputpath": str(out), "imudatalen": 7, "imudatarate": 200, "starttime": t0, "endtime": -1,
           "initpos": [float(tr["lat"][k] * deg), float(tr["lon"][k] * deg), float(tr["h"][k])],
           "initvel": [float(v[1]), float(v[0]), float(-v[2])],
           "initatt": [float(tr["roll"][k] * deg), float(tr["pitch"][k] * deg), float(tr["heading"][k] * deg)],
           "initgyrbias": [0, 0, 0], "initaccbias": [0, 0, 0], "initgyrscale": [0, 0, 0], "initaccscale": [0, 0, 0],
           "initposstd": [0.1, 0.1, 0.2], "initvelstd": [0.05, 0.05, 0.05], "initattstd": [0.5, 0.5, 1.0],
           "imunoise": {"arw": [0.3] * 3, "vrw": [0.03] * 3, "gbstd": [10.0] * 3, "abstd": [500.0] * 3,
                        "gsstd": [1000.0] * 3, "asstd": [1000.0] * 3, "corrtime": 1.0},
           # antenna in IMU forward-right-down axes (the body frame's y, x, −z)
           "antlever": [LEVER_RFU_M[1], LEVER_RFU_M[0], -LEVER_RFU_M[2]]}
    path = out / "kf-gins.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def main() -> None:
    cache = bench_cache()
    sim = drive(cache)
    week = int(_truth(sim)["t"][0] // GPS_WEEK_S)
    reader_rates(format_inputs(sim, week), week)

    py = [sys.executable, "-m", "insgnss_cli"]
    env = {**os.environ, "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # an installed package runs from .pyc files: no recompiling per command
    work = cache / "textdrive_runs"
    work.mkdir(exist_ok=True)
    imu_mb = (sim / "kf_gins_imu.txt").stat().st_size / 1e6
    trial = work / "trial.h5"
    conv = [*py, "convert", "--imu-text", str(sim / "kf_gins_imu.txt"), "--imu-format", "kf-gins",
            "--gnss-text", str(sim / "kf_gins_gnss.txt"), "--gnss-format", "kf-gins", "--gps-week", str(week),
            "-o", str(trial)]
    conv_s, conv_cpu, conv_mb = best(conv, env=env)

    base = {"reference": "none", "filter": {"kind": "ekf", "coupling": "lc", "states": 27},
            "imu": {"preset": "adis16488"}, "gnss": {"source": "text", "lever_arm_m": LEVER_RFU_M},
            # KF-GINS's 7-column GNSS text has no velocity: the static start's heading is given (as KF-GINS's is)
            "alignment": {"mode": "static", "heading_deg": float(np.degrees(_truth(sim)["heading"][0]))},
            "smoother": {"enabled": False},
            "output": {"dir": str(work / "out"), "rate_hz": 50, "plots": False}}
    on_trial = work / "on_trial.yaml"
    on_trial.write_text(yaml.safe_dump({**base, "trial": str(trial)}))
    from_text = work / "from_text.yaml"
    from_text.write_text(yaml.safe_dump({**base, "output": {**base["output"], "dir": str(work / "out_text")},
                                         "trial": {"imu_text": {"path": str(sim / "kf_gins_imu.txt"),
                                                                "format": "kf-gins"},
                                                   "gnss_text": {"path": str(sim / "kf_gins_gnss.txt"),
                                                                 "format": "kf-gins"},
                                                   "gps_week": week}}))
    timed([*py, "process", str(on_trial)], env=env)  # numba's cache warm
    proc_s, proc_cpu, proc_mb = best([*py, "process", str(on_trial)], env=env)
    data_s = _data_s(work / "out")
    _row(f"convert (KF-GINS IMU {imu_mb:.0f} MB + GNSS text, no reference)", data_s, conv_s, conv_cpu, conv_mb)
    _row("process on the converted trial (EKF LC 27, forward only, plots off, one core)", data_s, proc_s, proc_cpu,
         proc_mb)
    txt_s, txt_cpu, txt_mb = best([*py, "process", str(from_text)], env=env,
                                  before=lambda: shutil.rmtree(work / "out_text", ignore_errors=True))
    _row("process from text sources (converted in the run, fresh cache)", data_s, txt_s, txt_cpu, txt_mb)
    _row("convert + process", data_s, conv_s + proc_s, conv_cpu + proc_cpu, max(conv_mb, proc_mb))

    exe = os.environ.get("KF_GINS")
    if exe:
        kout = work / "kf_gins_out"
        kout.mkdir(exist_ok=True)
        kf_s, kf_cpu, kf_mb = best([exe, str(kf_gins_config(sim, kout, week))], env=env)
        _row("KF-GINS (C++) on the same files", data_s, kf_s, kf_cpu, kf_mb)
    else:
        kf_s = kf_cpu = ISSUE_KF_GINS_S
        print(f"KF-GINS: set KF_GINS=<executable> to run it; using the issue's {kf_s} s (wall and CPU)")
    both, both_cpu = conv_s + proc_s, conv_cpu + proc_cpu
    print(f"text in -> solution out vs KF-GINS (target >= 5x): process from text {kf_s / txt_s:.1f}x by wall, "
          f"{kf_cpu / txt_cpu:.1f}x by CPU; convert + process {kf_s / both:.1f}x by wall, {kf_cpu / both_cpu:.1f}x "
          "by CPU")


if __name__ == "__main__":
    main()
