"""The RTK engine on a trial (rover /gnss/obs against /base/obs at /base/position), and its solution
as the loosely coupled position source of ``gnss.source: rtk`` (the trial's /gnss/rtk when it was
made with the same ``rtk:`` settings, else computed in the run)."""

from __future__ import annotations

import json

import numpy as np

from insgnss_cli.config import RtkCfg
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.rtk.engine import RtkResult, run_rtk
from insgnss_cli.store import Trial


def run_trial(trial: Trial, cfg: RtkCfg, mode: str | None = None, where: str | None = None) -> RtkResult:
    """RTK of the trial's /gnss/obs against /base/obs at /base/position."""
    base_obs, base_epochs, r_base, eph, glo, alpha, beta = pair_arguments(trial, where)
    return run_rtk(trial["gnss/obs"].columns, trial["gnss/epochs"].columns, base_obs, base_epochs, r_base, eph, glo,
                   cfg.settings(mode), alpha, beta)


def pair_arguments(trial: Trial, where: str | None = None):
    """(base obs, base epochs, base ECEF position, ephemerides, GLONASS ephemerides, Klobuchar α, β) of a
    trial with a base; one-line errors naming what is missing (``where``: the config key, else the trial)."""
    for name in ("gnss/obs", "gnss/epochs", "base/obs", "base/epochs", "base/position"):
        if name not in trial:
            hint = " (insgnss convert ROVER --base BASE ...)" if name.startswith("base") else ""
            raise InputError(f"trial has no /{name}: RTK needs rover and base observations{hint}",
                             where or str(trial.path))
    if "gnss/ephemeris" not in trial and "gnss/glonass_ephemeris" not in trial:
        raise InputError("trial has no /gnss/ephemeris: RTK needs broadcast ephemerides", where or str(trial.path))
    pos = trial["base/position"].columns
    if len(pos["r_e"]) != 1 or not np.all(np.isfinite(pos["r_e"])):
        raise InputError("/base/position must hold one finite ECEF position", where or str(trial.path))
    iono = trial.groups.get("gnss/iono")
    alpha = np.asarray(iono.attrs["alpha"]) if iono is not None and "alpha" in iono.attrs else None
    beta = np.asarray(iono.attrs["beta"]) if iono is not None and "beta" in iono.attrs else None
    eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
    glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
    return (trial["base/obs"].columns, trial["base/epochs"].columns, np.asarray(pos["r_e"][0], dtype=float), eph, glo,
            alpha, beta)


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
        cols = run_trial(trial, cfg, where="gnss.source: rtk").columns  # not the cached trial's name
        info = {"rtk": "computed in process (rtk: settings)"}
    out = lc_columns(cols)
    st = np.asarray(cols["status"])
    info.update({"rtk_epochs": int(len(st)), "rtk_fixed": int((st == 1).sum()), "rtk_float": int((st == 2).sum()),
                 "rtk_dgps": int((st == 4).sum()), "rtk_single": int((st == 5).sum()),
                 "rtk_without_position": int(len(st) - len(out["t"]))})
    return out, info
