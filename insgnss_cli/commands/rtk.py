"""``insgnss rtk``: carrier-phase RTK/PPK of a trial's rover against its base (/base/...), written
into /gnss/rtk of the trial (or a copy), optionally an RTKLIB .pos file (the engine run on a trial:
:mod:`insgnss_cli.pipeline.rtk`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from insgnss_cli import GPS_WEEK_S, __version__
from insgnss_cli.config import RtkCfg, apply_overrides
from insgnss_cli.encode.pos import ned_block, write_pos_lines
from insgnss_cli.encode.track import calendar_strings
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.rtk.engine import RtkResult
from insgnss_cli.schema import make_group
from insgnss_cli.store import replace_group
from insgnss_cli.yamlio import parse_model

STATUS_NAMES = {1: "fixed", 2: "float", 4: "dgps", 5: "single"}


def rtk_config(overrides: list[str] | None) -> RtkCfg:
    """The rtk: section from ``--set rtk.KEY=VALUE`` overrides (defaults otherwise)."""
    data = apply_overrides({}, overrides or [])
    other = sorted(set(data) - {"rtk"})
    if other:
        raise InputError(f"insgnss rtk takes only rtk.* keys in --set, got {', '.join(other)}", "--set")
    return parse_model(RtkCfg, data.get("rtk") or {}, "--set rtk")


def write_rtk(trial_path: Path, result: RtkResult, cfg: RtkCfg, mode: str, out: Path | None = None) -> Path:
    """Add /gnss/rtk (replacing an older one) to the trial or to a copy at ``out``, atomically."""
    dest = Path(out) if out is not None else Path(trial_path)
    group = make_group("gnss/rtk", {"mode": mode, "settings": cfg.model_dump_json(),
                                    "slips": str(result.slips)}, **result.columns)
    return replace_group(trial_path, dest, group)


def write_rtk_pos(result: RtkResult, out: Path, source: str, mode: str, frequencies: str) -> None:
    """The solution as an RTKLIB .pos file (Q = status, ratio and age columns filled)."""
    c = result.columns
    have = np.isfinite(c["lat"])
    t = c["t"][have]
    if not len(t):
        raise InputError("no epoch has a position: nothing to write", str(out))
    times = np.char.replace(np.char.replace(calendar_strings(t), "-", "/"), "T", " ")
    w0, w1 = int(t[0] // GPS_WEEK_S), int(t[-1] // GPS_WEEK_S)
    head = [f"% program   : insgnss {__version__} (insgnss rtk)", f"% inp file  : {source}",
            f"% obs start : {times[0]} GPST (week{w0:04d} {t[0] - w0 * GPS_WEEK_S:8.1f}s)",
            f"% obs end   : {times[-1]} GPST (week{w1:04d} {t[-1] - w1 * GPS_WEEK_S:8.1f}s)",
            f"% pos mode  : {mode}", f"% freqs     : {frequencies}", "%"]
    n = len(t)
    sig = np.asarray(c["sigma_enu"][have], dtype=float)
    zero3 = np.zeros((n, 3))  # no velocity estimated, no correlations kept: RTKLIB readers want numbers
    write_pos_lines(out, head, t, np.degrees(c["lat"][have]), np.degrees(c["lon"][have]), c["h"][have],
                    c["status"][have].astype(np.int64), c["ns"][have].astype(np.int64), ned_block(sig, zero3),
                    np.nan_to_num(c["age_s"][have], nan=0.0), c["ratio"][have], zero3, ned_block(zero3, zero3))


def summary(result: RtkResult) -> dict:
    """Epochs, fixed/float shares, median ratio of fixed epochs, slips (the command's printout)."""
    c = result.columns
    st = c["status"]
    n = len(st)
    fixed = st == 1
    return {"epochs": n, "fixed": int(fixed.sum()), "float": int((st == 2).sum()), "dgps": int((st == 4).sum()),
            "single": int((st == 5).sum()), "none": int((st == 0).sum()),
            "fixed_pct": 100.0 * fixed.sum() / max(n, 1), "float_pct": 100.0 * (st == 2).sum() / max(n, 1),
            "median_ratio": float(np.median(c["ratio"][fixed])) if fixed.any() else None,
            "slips": dict(result.slips), "base_too_old": result.counts.get("base_too_old", 0)}
