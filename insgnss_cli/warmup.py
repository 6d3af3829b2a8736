"""Compile the numba kernels once per install (``python -m insgnss_cli.warmup``; ``make venv`` runs it).

The kernels go to a cache folder keyed by the package sources (numba_cache.py), so after an update
the first run (or this step) compiles afresh instead of running stale code.

numba compiles each kernel on its first call and keeps the machine code in its on-disk cache;
without this step the first ``insgnss process`` after an install spends most of its time
compiling. The warm-up runs the real commands in a temporary folder, so every kernel is compiled
with the argument types the commands use (a kernel called with other types would compile again):
on a 40 s simulated drive simulate (NovAtel and RINEX writers, a base station), convert of the
RINEX, SPP, RTK and ``process`` tightly coupled as EKF and UKF; on 40 s of KF-GINS text of an IMU
at rest ``process`` loosely coupled as EKF and UKF, with the smoother. The two halves share no
input, so with two cores they run in two processes (the filters' half compiles the kernels the
tightly coupled runs share with it, which wait for it). The GNSS antenna model
(estimation/measurements/antenna.py) has one signature for every variant, LC and TC, EKF and UKF,
carrier phase: the first ``process`` compiles it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

SCENARIO = {
    "seed": 1,
    "start": {"lat_deg": 45.07, "lon_deg": 7.69, "h_m": 240.0, "heading_deg": 15.0},
    "motion": [{"kind": "static", "duration_s": 20}, {"kind": "accelerate", "to_speed_m_s": 8, "duration_s": 6},
               {"kind": "turn", "rate_deg_s": 9, "duration_s": 6}, {"kind": "cruise", "duration_s": 8}],
    "imu": {"rate_hz": 100, "preset": "adis16488"},
    "gnss": {"rate_hz": 1, "lever_arm_m": [0.0, 0.4, 1.3]},
    "base": {"offset_enu_km": [1.0, 1.0, 0.0]},  # for the RTK engine's LAMBDA kernels
    "outputs": {"adis": True, "rawimusx": False, "trial": True, "rinex": True},
}  # fmt: skip

FILTERS = (("ekf", 15), ("ukf", 15))  # loosely coupled, from text sources
COUPLED = (("ekf", 17), ("ukf", 17))  # tightly coupled, on the simulated trial
REST_S, IMU_HZ, LAT_DEG, H_M = 40.0, 100, 45.07, 240.0  # the filters' drive: a level IMU at rest
SOW0, GPS_WEEK = 345600.0, 2300
DONE = "warm-up.txt"  # written into the cache folder when the warm-up has finished


def write_rest_text(folder: Path) -> tuple[Path, Path]:
    """KF-GINS IMU and GNSS text (simulate/kf_gins_writer.py) of a level IMU at rest facing north:
    the increments of the specific force (0, 0, g) and of the Earth's rate ω (0, cos φ, sin φ) in
    the body frame (x right, y forward, z up), with a little noise, and a fix at the same place
    every second."""
    import numpy as np

    from insgnss_cli import GPS_WEEK_S
    from insgnss_cli.nav.earth import OMEGA_IE, normal_gravity
    from insgnss_cli.simulate.kf_gins_writer import write_kf_gins_gnss, write_kf_gins_imu

    lat = np.radians(LAT_DEG)
    dt = 1.0 / IMU_HZ
    n = int(REST_S * IMU_HZ)
    rng = np.random.default_rng(1)
    w_b = OMEGA_IE * np.array([0.0, np.cos(lat), np.sin(lat)])
    f_b = np.array([0.0, 0.0, float(normal_gravity(lat, H_M))])
    t0 = GPS_WEEK * GPS_WEEK_S + SOW0
    imu, gnss = folder / "rest_imu.txt", folder / "rest_gnss.txt"
    write_kf_gins_imu(imu, t0 + dt * np.arange(n), w_b * dt + rng.normal(0.0, 2e-6, (n, 3)),
                      f_b * dt + rng.normal(0.0, 2e-4, (n, 3)))
    t_fix = t0 + np.arange(1.0, REST_S)
    k = t_fix.size
    write_kf_gins_gnss(gnss, t_fix, np.full(k, lat), np.full(k, np.radians(7.69)), np.full(k, H_M),
                       np.full((k, 3), 0.02))
    return imu, gnss


def warm_filters(folder: Path) -> list[str]:
    """The filters' kernels: ``process`` as EKF and UKF, loosely coupled, from KF-GINS text sources
    (:func:`write_rest_text`; the text tables' reader too). Needs no simulator, so it runs beside
    :func:`warm_gnss`."""
    import yaml

    folder.mkdir(parents=True, exist_ok=True)
    imu, gnss = write_rest_text(folder)
    config = folder / "rest.yaml"
    config.write_text(yaml.safe_dump({
        "trial": {"imu_text": {"path": str(imu), "format": "kf-gins"},
                  "gnss_text": {"path": str(gnss), "format": "kf-gins"}, "gps_week": GPS_WEEK},
        "gnss": {"source": "text"}, "reference": "none",
        "alignment": {"mode": "static", "heading_deg": 0.0, "static_span_s": 15.0}, "output": {"plots": False}}))
    return _process(config, "lc", FILTERS, folder)


def _process(config: Path, coupling: str, variants: tuple, folder: Path) -> list[str]:
    """``process`` of ``config`` with ``coupling`` for each (kind, states) of ``variants``."""
    from insgnss_cli.config import load_config
    from insgnss_cli.pipeline import run

    steps = []
    for kind, states in variants:
        cfg, _ = load_config(config, [f"filter.kind={kind}", f"filter.coupling={coupling}", f"filter.states={states}",
                                      f"output.dir={folder / f'{kind}_{coupling}'}"])
        run(cfg)
        steps.append(f"process {kind} {coupling}")
    return steps


def warm_gnss(folder: Path, filters_done: Callable[[], list[str]]) -> list[str]:
    """The GNSS side: simulate (NovAtel and RINEX writers, a base station), convert of the RINEX,
    SPP, RTK; then, once ``filters_done`` returns (their shared kernels are in the cache),
    ``process`` tightly coupled as EKF and UKF on the simulated trial."""
    import yaml

    from insgnss_cli.commands.rtk import rtk_config
    from insgnss_cli.commands.spp import run_spp
    from insgnss_cli.convert import Sources, convert
    from insgnss_cli.pipeline.rtk import run_trial
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario
    from insgnss_cli.store import Trial
    from insgnss_cli.yamlio import parse_model

    sim = folder / "sim"
    run_scenario(parse_model(Scenario, SCENARIO, "warm-up scenario"), sim)
    steps = ["simulate"]
    if (sim / "receiver.obs").exists():
        convert(Sources(novatel=[sim / "receiver.obs", sim / "receiver.nav"], adis=sim / "imu.adis"),
                folder / "rinex.h5")
        steps.append("convert RINEX")
    run_spp(Trial(sim / "trial.h5"))
    steps.append("spp")
    run_trial(Trial(sim / "trial.h5"), rtk_config([]), "kinematic")
    steps.append("rtk")
    steps += filters_done()
    config = folder / "warm.yaml"
    config.write_text(yaml.safe_dump({"trial": str(sim / "trial.h5"), "alignment": {"static_span_s": 15.0},
                                      "output": {"plots": False}}))
    return steps + _process(config, "tc", COUPLED, folder)


def warm(folder: Path, cores: int = 1) -> list[str]:
    """Run every compiled path once in ``folder``; the steps done. With two cores or more the
    filters (:func:`warm_filters`) compile in a second process beside the GNSS side
    (:func:`warm_gnss`), when numba's cache files can be written under a lock
    (numba_cache.lock_cache_files); else both in this one."""
    from insgnss_cli.numba_cache import lock_cache_files

    if cores < 2 or not lock_cache_files():  # without the lock (no fcntl) one process writes the cache
        return warm_gnss(folder, lambda: warm_filters(folder / "filters"))
    log = folder / "filters.log"  # a file, not a pipe: the child never waits for this process to read
    with open(log, "w") as err:
        child = subprocess.Popen([sys.executable, "-m", "insgnss_cli.warmup", "--filters", str(folder / "filters")],
                                 stdout=subprocess.PIPE, stderr=err, text=True)

    def filters_done() -> list[str]:
        out, _ = child.communicate()
        if child.returncode != 0:
            raise RuntimeError(f"the warm-up of the filters failed (exit {child.returncode}):\n"
                               f"{log.read_text().strip()}")
        return out.strip().splitlines()[-1].split(", ")

    try:
        return warm_gnss(folder, filters_done)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def main() -> None:
    if sys.argv[1:2] == ["--filters"]:  # the second process of warm()
        from insgnss_cli.numba_cache import lock_cache_files

        lock_cache_files()
        print(", ".join(warm_filters(Path(sys.argv[2]))), flush=True)
        return
    t0 = time.perf_counter()
    print("compiling kernels, once per install ...", flush=True)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    os.environ.setdefault("NUMBA_NUM_THREADS", str(min(2, cores)))
    with tempfile.TemporaryDirectory(prefix="insgnss-warmup-") as tmp:
        steps = warm(Path(tmp), cores)
    done = f"compiled in {time.perf_counter() - t0:.0f} s ({', '.join(steps)})"
    print(done, flush=True)
    from insgnss_cli.numba_cache import OWNED, prune

    for folder in OWNED:  # kernels of other source versions are never used again
        (folder / DONE).write_text(done + "\n")
        for old in prune(folder):
            print(f"removed the kernels of another source version: {old}", flush=True)


if __name__ == "__main__":
    main()
