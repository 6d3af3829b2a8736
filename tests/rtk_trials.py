"""Rover + base trials for the RTK tests, until ``insgnss convert --base`` lands: the two RINEX
files read with our reader, the base's observations under /base/..., its position under /base/position."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from insgnss_cli.decode.rinex import read_rinex
from insgnss_cli.schema import make_group
from insgnss_cli.store import write_trial


def rover_base_trial(dest: Path, rover: list[Path], base: Path, r_base_e, nav: list[Path] = ()) -> Path:
    """Write a trial: rover obs (+ nav files) as /gnss/..., base obs as /base/..., base position given."""
    groups: dict = {}
    for p in [*rover, *nav]:
        g, _ = read_rinex(p)
        groups.update(g)
    gb, _ = read_rinex(base)
    for name in ("obs", "epochs"):
        groups[f"base/{name}"] = replace(gb[f"gnss/{name}"], name=f"base/{name}")
    groups["base/position"] = make_group("base/position", {"source": "given"},
                                         r_e=np.asarray(r_base_e, dtype=float).reshape(1, 3), sigma_m=np.zeros(1))
    write_trial(dest, groups, {}, [])
    return dest
