"""Compile the numba kernels once per install (``python -m insgnss_cli.warmup``; ``make venv`` runs it).

The kernels go to a cache folder keyed by the package sources (numba_cache.py), so after an update
the first run (or this step) compiles afresh instead of running stale code.

numba compiles each kernel on its first call and keeps the machine code in its on-disk cache;
without this step the first ``insgnss process`` after an install spends most of its time
compiling. The warm-up runs the real commands on a 40 s simulated drive in a temporary folder —
simulate (NovAtel and RINEX writers, a base station), convert of both, SPP, RTK, and ``process`` as EKF and UKF,
loosely and tightly coupled, with the smoother — so every kernel is compiled with the argument
types the commands use (a kernel called with other types would compile again). The GNSS antenna
model (estimation/measurements/antenna.py) has one signature for every variant, LC and TC, EKF
and UKF, carrier phase: the first ``process`` compiles it.
"""

from __future__ import annotations

import os
import tempfile
import time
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

VARIANTS = (("ekf", "lc", 15), ("ekf", "tc", 17), ("ukf", "lc", 15), ("ukf", "tc", 17))


def warm(folder: Path) -> list[str]:
    """Run every compiled path once in ``folder``; the steps done."""
    import yaml

    from insgnss_cli.commands.spp import run_spp
    from insgnss_cli.config import load_config
    from insgnss_cli.convert import Sources, convert
    from insgnss_cli.pipeline import run
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario
    from insgnss_cli.store import Trial
    from insgnss_cli.yamlio import parse_model

    sim = folder / "sim"
    run_scenario(parse_model(Scenario, SCENARIO, "warm-up scenario"), sim)
    steps = ["simulate"]
    from insgnss_cli.decode.text import read_imu_text

    imu_text = folder / "kf_gins_imu.txt"  # the text readers' compiled table reader (decode/fastfloat.py)
    imu_text.write_text("".join(f"{100.0 + 0.005 * k:.3f} 1e-5 2e-5 3e-5 0.01 0.02 0.049\n" for k in range(400)))
    read_imu_text(imu_text, "kf-gins", 2300)
    steps.append("text tables")
    if (sim / "receiver.obs").exists():
        convert(Sources(novatel=[sim / "receiver.obs", sim / "receiver.nav"], adis=sim / "imu.adis"),
                folder / "rinex.h5")
        steps.append("convert RINEX")
    run_spp(Trial(sim / "trial.h5"))
    steps.append("spp")
    from insgnss_cli.commands.rtk import rtk_config
    from insgnss_cli.pipeline.rtk import run_trial

    run_trial(Trial(sim / "trial.h5"), rtk_config([]), "kinematic")
    steps.append("rtk")
    config = folder / "warm.yaml"
    config.write_text(yaml.safe_dump({"trial": str(sim / "trial.h5"), "alignment": {"static_span_s": 15.0},
                                      "output": {"plots": False}}))
    for kind, coupling, states in VARIANTS:
        cfg, _ = load_config(config, [f"filter.kind={kind}", f"filter.coupling={coupling}",
                                      f"filter.states={states}", f"output.dir={folder / f'{kind}_{coupling}'}"])
        run(cfg)
        steps.append(f"process {kind} {coupling}")
    return steps


def main() -> None:
    t0 = time.perf_counter()
    print("compiling kernels, once per install ...", flush=True)
    os.environ.setdefault("NUMBA_NUM_THREADS", str(min(2, os.cpu_count() or 1)))
    with tempfile.TemporaryDirectory(prefix="insgnss-warmup-") as tmp:
        steps = warm(Path(tmp))
    print(f"compiled in {time.perf_counter() - t0:.0f} s ({', '.join(steps)})", flush=True)
    from insgnss_cli.numba_cache import OWNED, prune

    for folder in OWNED:  # kernels of other source versions are never used again
        for old in prune(folder):
            print(f"removed the kernels of another source version: {old}", flush=True)


if __name__ == "__main__":
    main()
