"""``insgnss rtk``: carrier-phase RTK/PPK of a trial's rover against its base (/base/...), written
into /gnss/rtk of the trial (or a copy), optionally an RTKLIB .pos file; and the LC measurements
of ``gnss.source: rtk``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import h5py
import numpy as np

from insgnss_cli import GPS_WEEK_S, __version__
from insgnss_cli.commands.export import calendar_strings, ned_block, write_pos_lines
from insgnss_cli.config import RtkCfg, apply_overrides
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.rtk.engine import RtkResult, run_rtk
from insgnss_cli.schema import make_group
from insgnss_cli.store import Trial, atomic_path, write_groups
from insgnss_cli.yamlio import parse_model

STATUS_NAMES = {1: "fixed", 2: "float", 4: "dgps", 5: "single"}


def rtk_config(overrides: list[str] | None) -> RtkCfg:
    """The rtk: section from ``--set rtk.KEY=VALUE`` overrides (defaults otherwise)."""
    data = apply_overrides({}, overrides or [])
    other = sorted(set(data) - {"rtk"})
    if other:
        raise InputError(f"insgnss rtk takes only rtk.* keys in --set, got {', '.join(other)}", "--set")
    return parse_model(RtkCfg, data.get("rtk") or {}, "--set rtk")


def run_trial(trial: Trial, cfg: RtkCfg, mode: str | None = None) -> RtkResult:
    """RTK of the trial's /gnss/obs against /base/obs at /base/position."""
    for name in ("gnss/obs", "gnss/epochs", "base/obs", "base/epochs", "base/position"):
        if name not in trial:
            hint = " (insgnss convert ROVER --base BASE ...)" if name.startswith("base") else ""
            raise InputError(f"trial has no /{name}: RTK needs rover and base observations{hint}", str(trial.path))
    if "gnss/ephemeris" not in trial and "gnss/glonass_ephemeris" not in trial:
        raise InputError("trial has no /gnss/ephemeris: RTK needs broadcast ephemerides", str(trial.path))
    pos = trial["base/position"].columns
    if len(pos["r_e"]) != 1 or not np.all(np.isfinite(pos["r_e"])):
        raise InputError("/base/position must hold one finite ECEF position", str(trial.path))
    iono = trial.groups.get("gnss/iono")
    alpha = np.asarray(iono.attrs["alpha"]) if iono is not None and "alpha" in iono.attrs else None
    beta = np.asarray(iono.attrs["beta"]) if iono is not None and "beta" in iono.attrs else None
    eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
    glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
    return run_rtk(trial["gnss/obs"].columns, trial["gnss/epochs"].columns, trial["base/obs"].columns,
                   trial["base/epochs"].columns, np.asarray(pos["r_e"][0], dtype=float), eph, glo,
                   cfg.settings(mode), alpha, beta)


def write_rtk(trial_path: Path, result: RtkResult, cfg: RtkCfg, mode: str, out: Path | None = None) -> Path:
    """Add /gnss/rtk (replacing an older one) to the trial or to a copy at ``out``, atomically."""
    dest = Path(out) if out is not None else Path(trial_path)
    group = make_group("gnss/rtk", {"mode": mode, "settings": cfg.model_dump_json(),
                                    "slips": str(result.slips)}, **result.columns)
    with atomic_path(dest) as tmp:
        shutil.copyfile(trial_path, tmp)
        with h5py.File(tmp, "a") as f:
            if "gnss/rtk" in f:
                del f["gnss/rtk"]
            write_groups(f, {"gnss/rtk": group})
    return dest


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


def lc_columns(rtk: dict[str, np.ndarray], statuses: tuple[int, ...] = (1, 2, 4, 5)) -> dict[str, np.ndarray]:
    """/gnss/rtk as loosely coupled position measurements, the columns ``pipeline.gnss_measurements``
    takes from a source: t, lat, lon, h, sigma_enu (m), v_enu and sigma_v_enu (NaN: the engine
    estimates no velocity, so the LC update is position-only), n_used, status. Epochs without a
    position or with another status are left out (the caller counts them)."""
    st = np.asarray(rtk["status"])
    ok = np.isfinite(rtk["lat"]) & np.isin(st, statuses)
    n = int(ok.sum())
    return {"t": np.asarray(rtk["t"])[ok], "lat": np.asarray(rtk["lat"])[ok], "lon": np.asarray(rtk["lon"])[ok],
            "h": np.asarray(rtk["h"])[ok], "sigma_enu": np.asarray(rtk["sigma_enu"], dtype=float)[ok],
            "v_enu": np.full((n, 3), np.nan), "sigma_v_enu": np.full((n, 3), np.nan),
            "n_used": np.asarray(rtk["ns"])[ok].astype(np.int64), "status": st[ok]}


def rtk_lc_columns(trial: Trial, cfg: RtkCfg) -> tuple[dict[str, np.ndarray], dict]:
    """``gnss.source: rtk``: the trial's /gnss/rtk when it was made with these rtk settings, else the
    engine run here (not stored); the LC columns (:func:`lc_columns`) and what was used (report.gnss)."""
    g = trial.groups.get("gnss/rtk")
    stored = g.attrs.get("settings") if g is not None else None  # JSON, parsed when the trial is read
    if isinstance(stored, str):
        stored = json.loads(stored)
    if stored == json.loads(cfg.model_dump_json()):
        cols, info = {k: np.asarray(v) for k, v in g.columns.items()}, {"rtk": "trial /gnss/rtk"}
    else:
        cols = run_trial(trial, cfg).columns
        info = {"rtk": "computed in process (rtk: settings)"}
    out = lc_columns(cols)
    st = np.asarray(cols["status"])
    info.update({"rtk_epochs": int(len(st)), "rtk_fixed": int((st == 1).sum()), "rtk_float": int((st == 2).sum()),
                 "rtk_dgps": int((st == 4).sum()), "rtk_single": int((st == 5).sum()),
                 "rtk_without_position": int(len(st) - len(out["t"]))})
    return out, info
