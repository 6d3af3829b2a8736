"""Summary of a trial file: spans, rates, counts, gaps, satellites per epoch, reference coverage."""

from __future__ import annotations

import numpy as np

from insgnss_cli.schema import SYSTEM_NAMES
from insgnss_cli.store import Trial
from insgnss_cli.timing import monotonic_mask, week_seconds


def _span(t: np.ndarray) -> dict:
    if len(t) == 0:
        return {"n": 0}
    w, s = week_seconds(t[0])
    return {
        "n": int(len(t)),
        "start_gps_s": float(t[0]),
        "end_gps_s": float(t[-1]),
        "duration_s": float(t[-1] - t[0]),
        "start_week": int(w),
        "start_sow": float(s),
    }


def _intervals(t: np.ndarray) -> dict:
    if len(t) < 2:
        return {}
    dt = np.diff(t)
    _, check = monotonic_mask(t)
    return {
        "rate_hz": float(1.0 / np.median(dt)),
        "dt_median_s": float(np.median(dt)),
        "dt_min_s": float(dt.min()),
        "dt_max_s": float(dt.max()),
        "dt_std_s": float(dt.std()),
        "gaps": len(check.gaps),
        "largest_gap_s": float(max((b - a for a, b in check.gaps), default=0.0)),
    }


def _counts(system: np.ndarray, signal: np.ndarray) -> dict[tuple[int, bytes], int]:
    """Rows per (system, signal)."""
    keys, n = np.unique(np.rec.fromarrays([np.asarray(system), np.asarray(signal, dtype="S8")]), return_counts=True)
    return {(int(k[0]), bytes(k[1])): int(c) for k, c in zip(keys, n, strict=True)}


def trial_summary(trial: Trial) -> dict:
    """Everything ``insgnss info`` shows, as plain JSON-able values."""
    g = trial.groups
    out: dict = {
        "file": str(trial.path),
        "schema_version": trial.attrs.get("schema_version"),
        "created_by": trial.attrs.get("created_by"),
        "inputs": trial.inputs,
        "groups": {},
    }
    for name in ("imu", "imu_corrected", "gnss/pos", "gnss/vel", "gnss/epochs", "base/epochs", "reference"):
        if name in g:
            t = g[name]["t"]
            out["groups"][name] = {**_span(t), **_intervals(t), "source": g[name].attrs.get("source")}
    if "imu" in g:
        out["groups"]["imu"]["sensor"] = g["imu"].attrs.get("sensor")
    if "gnss/obs" in g:
        obs = g["gnss/obs"]
        sats_per_epoch = _satellites_per_epoch(obs["epoch"], obs["system"], obs["prn"])
        out["groups"]["gnss/obs"] = {
            "n": len(obs),
            "systems": sorted({SYSTEM_NAMES.get(int(s), str(s)) for s in np.unique(obs["system"])}),
            "signals": sorted({s.decode() for s in np.unique(obs["signal"])}),
            "satellites_per_epoch": {
                "min": int(sats_per_epoch.min()),
                "median": float(np.median(sats_per_epoch)),
                "max": int(sats_per_epoch.max()),
            }
            if len(sats_per_epoch)
            else {},
            "satellites_per_epoch_by_system": {
                SYSTEM_NAMES.get(int(code), str(code)): float(np.median(
                    _satellites_per_epoch(obs["epoch"][obs["system"] == code], obs["system"][obs["system"] == code],
                                          obs["prn"][obs["system"] == code])))
                for code in np.unique(obs["system"])
            },
            "rows_by_signal": {f"{SYSTEM_NAMES.get(int(sy), str(sy))} {sig.decode()}": int(n) for (sy, sig), n in
                               _counts(obs["system"], obs["signal"]).items()},
        }
    if "gnss/spp" in g:
        spp = g["gnss/spp"]
        st = spp["status"]
        codes, counts = np.unique(st, return_counts=True)
        out["groups"]["gnss/spp"] = {
            **_span(spp["t"]),
            "fixes": int((st < 4).sum()),
            "status_counts": {str(k): int(v) for k, v in zip(codes, counts, strict=True)},
            "satellites_used_median": {name[len("n_used_"):].upper(): float(np.median(spp[name][st < 4]))
                                       for name in spp.columns if name.startswith("n_used_") and (st < 4).any()
                                       and np.median(spp[name][st < 4]) > 0},
        }
    if "gnss/ephemeris" in g:
        eph = g["gnss/ephemeris"]
        out["groups"]["gnss/ephemeris"] = {"n": len(eph), "prns": sorted(int(p) for p in np.unique(eph["prn"]))}
    if "gnss/iono" in g:
        out["groups"]["gnss/iono"] = {k: g["gnss/iono"].attrs.get(k) for k in ("alpha", "beta")}
    if "base/obs" in g or "base/position" in g:
        out["base"] = _base_summary(g)
    out["reference_coverage"] = _reference_coverage(g)
    out["decode_report"] = trial.decode_report
    return out


def _base_summary(g: dict) -> dict:
    """The base station of an RTK/PPK trial: its epochs and signals, and its position with the source."""
    from insgnss_cli.basestation import common_epochs
    from insgnss_cli.nav.earth import ecef_to_geodetic

    out: dict = {}
    if "base/obs" in g and "base/epochs" in g:
        obs, t = g["base/obs"], np.asarray(g["base/epochs"]["t"])
        spe = _satellites_per_epoch(obs["epoch"], obs["system"], obs["prn"])
        out.update({**_span(t), "rows": len(obs),
                    "systems": sorted({SYSTEM_NAMES.get(int(s), str(s)) for s in np.unique(obs["system"])}),
                    "signals": sorted({s.decode() for s in np.unique(obs["signal"])}),
                    "satellites_per_epoch_median": float(np.median(spe)) if len(spe) else 0.0})
        if "gnss/epochs" in g and len(t):
            out["common_epochs_with_rover"] = common_epochs(np.asarray(g["gnss/epochs"]["t"]), t)
    if "base/position" in g and len(g["base/position"]):
        pos = g["base/position"]
        r_e = np.asarray(pos["r_e"][0], dtype=float)
        lat, lon, h = ecef_to_geodetic(r_e)
        out["position"] = {"r_e": [float(v) for v in r_e], "lat_deg": float(np.degrees(lat)),
                           "lon_deg": float(np.degrees(lon)), "h_m": float(h), "sigma_m": float(pos["sigma_m"][0]),
                           **{k: v for k, v in pos.attrs.items() if k != "_units"}}
    return out


def _satellites_per_epoch(epoch: np.ndarray, system: np.ndarray, prn: np.ndarray) -> np.ndarray:
    if len(epoch) == 0:
        return np.zeros(0, dtype=int)
    key = np.unique(np.stack([epoch.astype(np.int64), system.astype(np.int64), prn.astype(np.int64)]), axis=1)
    return np.bincount(key[0])


def _reference_coverage(g: dict) -> dict:
    """Fraction of the IMU span covered by reference samples (no gap > 1.9× their median interval)."""
    if "reference" not in g or "imu" not in g or len(g["imu"]["t"]) < 2:
        return {}
    ti, tr = g["imu"]["t"], g["reference"]["t"]
    lo, hi = max(ti[0], tr[0]), min(ti[-1], tr[-1])
    if hi <= lo:
        return {"fraction_of_imu_span": 0.0}
    _, check = monotonic_mask(tr)
    gap_s = sum(max(0.0, min(b, hi) - max(a, lo)) for a, b in check.gaps)
    return {"fraction_of_imu_span": float((hi - lo - gap_s) / (ti[-1] - ti[0]))}
