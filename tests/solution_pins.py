"""Fingerprints of every filter variant's solution on the sample drive (tests/test_solution_pins.py).

Each variant (EKF/UKF × LC 15/27 × TC 17/29, smoother on, one 20 s outage, plots off) is run in-process
on the sample logs; its fingerprint is the SHA-256 of every dataset of solution.h5 (``/solution``,
``/forward``, the innovations) and of report.json's figures (everything but timing and paths), plus a
few sums that a machine with another floating-point path can be compared on within a tolerance.

``python -m tests.solution_pins`` rewrites tests/data/solution_pins.json — only after a change that is
meant to change results, said in its commit.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
from pathlib import Path

import h5py
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
PINS = ROOT / "tests" / "data" / "solution_pins.json"
VARIANTS = [(kind, coupling, states) for kind in ("ekf", "ukf") for coupling, states in
            (("lc", 15), ("lc", 27), ("tc", 17), ("tc", 29))]
OUTAGE = [150.0, 170.0]
END_S = 250.0  # the first 250 s (static alignment, a canyon, the outage): a third of the suite's time
# report fields that depend on the run's time, place or host, not on its figures
VOLATILE = {"timing", "output_dir", "config_file", "created", "files", "trial", "run_hash", "version"}


def cpu_signature() -> str:
    """The CPU model and flags: numba compiles for the host, so bit-identity holds on one kind of CPU."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor()
    lines = [ln for ln in info.splitlines() if ln.startswith(("model name", "flags"))][:2]
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()[:16]


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def fingerprint(run_dir: Path) -> dict:
    """Hashes of solution.h5's datasets and report.json's figures, and sums for a tolerance check."""
    hashes, sums = {}, {}
    with h5py.File(run_dir / "solution.h5", "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                a = np.ascontiguousarray(obj[()])
                hashes[name] = hashlib.sha256(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes()).hexdigest()
                if a.dtype.kind == "f":
                    sums[name] = float(np.nansum(a.astype(np.float64)))
        f.visititems(visit)
    report = _strip(json.loads((run_dir / "report.json").read_text()))
    hashes["report.json"] = hashlib.sha256(json.dumps(report, sort_keys=True).encode()).hexdigest()
    return {"hashes": hashes, "sums": sums}


def sample_trial(folder: Path) -> Path:
    """The sample logs converted once into ``folder``/trial.h5."""
    from insgnss_cli.convert import Sources, convert

    logs = ROOT / "sample_logs"
    trial = folder / "trial.h5"
    convert(Sources(novatel=[logs / "receiver.gps", logs / "span.gps"], adis=logs / "imu.adis"), trial)
    return trial


def run_variant(trial: Path, kind: str, coupling: str, states: int, out: Path) -> Path:
    """One variant of configs/demo.yaml on the first 250 s of the sample drive, in-process, into ``out``."""
    from insgnss_cli.config import load_config
    from insgnss_cli.pipeline import run

    data = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
    data["trial"] = str(trial)
    data["processing"] = {"end_s": END_S}
    data["filter"].update(kind=kind, coupling=coupling, states=states)
    data["gnss"]["outages"] = [OUTAGE]
    data["smoother"] = {"enabled": True}
    data["output"] = {"dir": str(out), "rate_hz": 50, "plots": False}
    cfg_path = out.parent / f"{out.name}.yaml"
    cfg_path.write_text(yaml.safe_dump(data, sort_keys=False))
    cfg, raw = load_config(cfg_path)
    run(cfg, yaml.safe_dump(raw))
    return out


def main() -> None:
    import tempfile

    pins = {"cpu": cpu_signature(), "python": sys.version.split()[0], "variants": {}}
    with tempfile.TemporaryDirectory() as tmp:
        trial = sample_trial(Path(tmp))
        for kind, coupling, states in VARIANTS:
            name = f"{kind}-{coupling}-{states}"
            pins["variants"][name] = fingerprint(run_variant(trial, kind, coupling, states, Path(tmp) / name))
            print(name, pins["variants"][name]["hashes"]["report.json"][:12])
    PINS.write_text(json.dumps(pins, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
