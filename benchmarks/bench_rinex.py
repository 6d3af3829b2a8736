"""Benchmark: reading a large RINEX 3 multi-GNSS observation file (plain and gzip).

The file (~80 MB; 1 Hz, GPS 10 × 3 signals, Galileo 8 × 3, GLONASS 7 × 2, BeiDou 8 × 2 satellites
with C/L/D/S each) is written once by the project's RINEX writer into a cache folder; the timed
part is ``read_rinex`` (decompression, header, body scan, trial groups). Prints MB/s (best of 3).
"""

from __future__ import annotations

import gzip
import os
import time
from pathlib import Path

import numpy as np
from common import bench_cache, made  # this folder is on sys.path when run as a script

from insgnss_cli.decode.rinex import read_rinex
from insgnss_cli.encode.rinex import write_rinex_obs
from insgnss_cli.schema import SYSTEMS

EPOCHS = int(os.environ.get("INSGNSS_BENCH_RINEX_EPOCHS", "14000"))
CONSTELLATION = [  # system, satellites, signals
    (SYSTEMS["GPS"], 10, [b"C1C", b"C2W", b"C5Q"]),
    (SYSTEMS["GALILEO"], 8, [b"C1C", b"C5Q", b"C7Q"]),
    (SYSTEMS["GLONASS"], 7, [b"C1C", b"C2C"]),
    (SYSTEMS["BEIDOU"], 8, [b"C2I", b"C7I"]),
]


def make_file(path: Path) -> None:
    rng = np.random.default_rng(3)
    t0 = 2300 * 604800.0 + 100000.0
    chunk = 2000
    parts = []
    for k0 in range(0, EPOCHS, chunk):
        k = np.arange(k0, min(EPOCHS, k0 + chunk))
        rows = []
        for system, n_sat, sigs in CONSTELLATION:
            for s in range(1, n_sat + 1):
                for q, sig in enumerate(sigs):
                    rows.append((system, s, sig, q))
        n_per = len(rows)
        sys_ = np.tile([r[0] for r in rows], len(k))
        prn = np.tile([r[1] for r in rows], len(k))
        sig = np.tile(np.array([r[2] for r in rows], dtype="S8"), len(k))
        q = np.tile([r[3] for r in rows], len(k))
        tt = np.repeat(k, n_per).astype(float)
        psr = 2.0e7 + 1e5 * prn + 500.0 * tt + q + rng.normal(0, 1, len(tt))
        cn0 = np.round(40 + 5 * rng.random(len(tt)), 3)
        parts.append(dict(system=sys_, prn=prn, signal=sig, psr=psr, adr=-psr / (0.19 + 0.03 * q),
                          doppler=-100.0 * prn + rng.normal(0, 0.1, len(tt)), cn0=cn0,
                          glo_freq=np.where(sys_ == SYSTEMS["GLONASS"], prn - 4, 0), n=len(k), n_per=n_per))
    names = ("system", "prn", "signal", "psr", "adr", "doppler", "cn0", "glo_freq")
    cols = {c: np.concatenate([p[c] for p in parts]) for c in names}
    n_per = parts[0]["n_per"]
    epochs = {"t": t0 + np.arange(EPOCHS, dtype=float), "offset": np.arange(EPOCHS) * n_per,
              "count": np.full(EPOCHS, n_per)}  # fmt: skip
    cols["phase_lock"] = np.ones(len(cols["prn"]), bool)
    cols["parity_known"] = np.ones(len(cols["prn"]), bool)
    write_rinex_obs(path, cols, epochs, {"marker_name": "BENCH", "approx_position_xyz_m": (4e6, 1e6, 4.8e6)})


def _best_of_3(path: Path) -> tuple[float, list[float], dict]:
    walls = []
    for _ in range(3):
        t = time.perf_counter()
        groups, report = read_rinex(path)
        walls.append(time.perf_counter() - t)
    return min(walls), walls, report


def main() -> None:
    cache = bench_cache()
    obs = cache / f"rinex3_{EPOCHS}.obs"
    made(obs, make_file, "benchmark RINEX")
    gz = obs.with_suffix(".obs.gz")
    if not gz.exists():
        gz.write_bytes(gzip.compress(obs.read_bytes(), compresslevel=6))
    read_rinex(obs)  # compile/load the numba scan outside the timing
    size_mb = obs.stat().st_size / 1e6
    for label, path in (("plain", obs), ("gzip", gz)):
        wall, walls, rep = _best_of_3(path)
        rows = rep["observations"]["rows"]
        print(f"read_rinex {label}: {size_mb:.1f} MB of RINEX 3 ({path.stat().st_size / 1e6:.1f} MB on disk), "
              f"{rep['epochs']['count']} epochs, {rows} rows, wall {wall:.2f} s (best of 3, all: "
              f"{', '.join(f'{w:.2f}' for w in walls)}), {size_mb / wall:.1f} MB/s, {rows / wall:,.0f} rows/s")


if __name__ == "__main__":
    main()
