"""Stage 3 — the reference trajectory the run is scored against (``reference``): from the trial, a
text file or another trial, thinned to the output rate, screened for impossible positions, then the
quality selection, MSL → ellipsoidal height and the datum offset.

Takes: the trial and the config. Returns: the reference columns and the warnings of its screening.
"""

from __future__ import annotations

import math

import numpy as np

from insgnss_cli.config import Config, ReferenceCfg
from insgnss_cli.errors import InputError
from insgnss_cli.nav.earth import C_e_l, geodetic_to_ecef
from insgnss_cli.pipeline.observations import gnss_choice, spp_config_for, spp_of
from insgnss_cli.store import Trial


def reference_datum_offset(trial: Trial, cfg: Config, t0: float) -> np.ndarray:
    """The reference's constant ENU datum offset (``reference.datum_offset_enu_m``): given, or
    ``spp``: mean(SPP − reference) over every reference epoch kept, SPP of every satellite of the
    configured systems/signals (no visibility reduction) — a calibration on the same data set."""
    ref_cfg = cfg.reference
    if ref_cfg.datum_offset_enu_m != "spp":
        return np.asarray(ref_cfg.datum_offset_enu_m, dtype=float)
    key = ("datum", cfg.model_dump_json(include={"gnss", "reference"}))
    if key in trial.derived:
        return trial.derived[key]
    systems, signals, _ = gnss_choice(trial, cfg)
    obs = dict(trial["gnss/obs"].columns)
    spp = spp_of(trial, obs, spp_config_for(cfg, systems, signals)).columns
    ref, _ = _reference_columns(cfg, trial, with_offset=False)  # its warnings come with the run's reference
    fix = spp["status"] < 4
    ts = spp["t"][fix]
    k = np.clip(np.searchsorted(ref["t"], ts), 1, len(ref["t"]) - 1)
    k = np.where(np.abs(ref["t"][k - 1] - ts) < np.abs(ref["t"][k] - ts), k - 1, k)
    near = np.abs(ref["t"][k] - ts) < 0.06
    lat0, lon0 = float(np.median(ref["lat"])), float(np.median(ref["lon"]))
    d = geodetic_to_ecef(spp["lat"][fix][near], spp["lon"][fix][near], spp["h"][fix][near]) - geodetic_to_ecef(
        ref["lat"][k[near]], ref["lon"][k[near]], ref["h"][k[near]])
    off = C_e_l(lat0, lon0) @ np.mean(d, axis=0)
    trial.derived[key] = off
    return off


# what the alignment (mode reference), the evaluation and the plots take of a reference
REFERENCE_COLUMNS = ["t", "lat", "lon", "h", "v_enu", "roll", "pitch", "heading", "status"]


def _reference_columns(cfg: Config, trial: Trial, with_offset: bool = True, rate_hz: float | None = None,
                       t0: float | None = None) -> tuple[dict | None, list[str]]:
    """The reference's columns and warnings: from the trial, a text file or another trial
    (``reference``), at no more than ``rate_hz`` (:func:`reference_step`; a trial's reference is
    read thinned), screened (:func:`screen_reference`), then the quality selection, MSL →
    ellipsoidal height and the datum offset of ``reference``."""
    ref = cfg.reference
    path = ref.path if isinstance(ref, ReferenceCfg) else ref
    if path == "none":
        return None, []
    if path == "trial":
        if "reference" not in trial:
            return None, []
        cols = trial.read("reference", REFERENCE_COLUMNS, reference_step(trial["reference"]["t"], rate_hz))
    else:
        fmt = ref.format if isinstance(ref, ReferenceCfg) else getattr(ref, "format", None)
        if fmt is not None:
            from insgnss_cli.decode import text

            cols = dict(text.read_reference_text(ref.path, fmt)[0].columns)
        else:
            other = Trial(path)
            cols = other.read("reference", REFERENCE_COLUMNS, reference_step(other["reference"]["t"], rate_hz))
        step = reference_step(cols["t"], rate_hz)
        cols = {k: np.ascontiguousarray(v[::step]) for k, v in cols.items() if k in REFERENCE_COLUMNS}
    cols, warnings = screen_reference(cols)
    if not isinstance(ref, ReferenceCfg):
        return cols, warnings
    if ref.quality is not None:
        keep = np.isin(np.asarray(cols["status"]), ref.quality)
        if not keep.any():
            raise InputError(f"no reference epoch with quality {ref.quality}", "reference.quality")
        cols = {k: np.asarray(v)[keep] for k, v in cols.items()}
    if ref.height == "msl":
        cols["h"] = np.asarray(cols["h"], dtype=float) + geoid_undulation(trial, ref, cols)
    if with_offset and ref.datum_offset_enu_m is not None:
        off = reference_datum_offset(trial, cfg, float(trial["imu"]["t"][0]) if t0 is None else t0)
        C = C_e_l(float(np.median(cols["lat"])), float(np.median(cols["lon"])))
        r = geodetic_to_ecef(cols["lat"], cols["lon"], cols["h"]) + C.T @ off
        from insgnss_cli.nav.earth import ecef_to_geodetic

        cols["lat"], cols["lon"], cols["h"] = ecef_to_geodetic(r)
    return cols, warnings


# a reference position outside these is a wrong unit or damaged data, not a place (rad, rad, m)
REFERENCE_LIMITS = {"lat": math.pi / 2, "lon": 2 * math.pi, "h": (-1.0e3, 1.0e5)}


def screen_reference(cols: dict) -> tuple[dict, list[str]]:
    """Drop the reference epochs whose position is finite but outside :data:`REFERENCE_LIMITS`
    (|lat| > 90°, |lon| > 360°, height outside −1 km … 100 km: degrees read as radians, a damaged
    file), with a warning that counts them; NaN positions are the reference's own gaps and stay
    (the evaluation leaves them out)."""
    lat, lon, h = (np.asarray(cols[k], dtype=float) for k in ("lat", "lon", "h"))
    lo, hi = REFERENCE_LIMITS["h"]
    with np.errstate(invalid="ignore"):
        bad = (np.abs(lat) > REFERENCE_LIMITS["lat"]) | (np.abs(lon) > REFERENCE_LIMITS["lon"]) | (h < lo) | (h > hi)
    if not bad.any():
        return cols, []
    note = (f"reference: {int(bad.sum())} of {len(bad)} epochs with a position outside the physical range "
            f"(|lat| ≤ 90°, |lon| ≤ 360°, height −1 … 100 km) dropped")
    return {k: np.asarray(v)[~bad] for k, v in cols.items()}, [note]


def reference_step(t: np.ndarray, rate_hz: float | None) -> int:
    """Every how many rows a reference at times ``t`` is kept for an output at ``rate_hz`` (None:
    every row). The evaluation compares the solution with the reference at the reference epochs,
    so rows between output epochs add memory, not information (report.evaluation says the rate
    used)."""
    if rate_hz is None or len(t) < 3:
        return 1
    dt_ref = float(np.median(np.diff(t)))
    return max(1, int(np.floor((1.0 / rate_hz) / dt_ref + 1e-6))) if dt_ref > 0 else 1


def geoid_undulation(trial: Trial, ref, cols: dict) -> float:
    """N = ellipsoidal − MSL height: ``reference.geoid_undulation_m``, else the trial's NAV-PVT
    ellipsoidal height (/gnss/pos) minus the reference height at the same epochs (median)."""
    if ref.geoid_undulation_m is not None:
        return float(ref.geoid_undulation_m)
    if "gnss/pos" not in trial or "NAV-PVT" not in str(trial["gnss/pos"].attrs.get("source", "")):
        raise InputError("reference.height is msl: give reference.geoid_undulation_m (the trial has no NAV-PVT "
                         "ellipsoidal height to take it from)", "reference.geoid_undulation_m")
    pos = trial["gnss/pos"]
    k = np.clip(np.searchsorted(pos["t"], cols["t"]), 0, len(pos["t"]) - 1)
    same = np.abs(pos["t"][k] - cols["t"]) < 0.01
    if not same.any():
        raise InputError("reference.height is msl: no NAV-PVT epoch at a reference epoch; give "
                         "reference.geoid_undulation_m", "reference.geoid_undulation_m")
    return float(np.median(pos["h"][k[same]] - np.asarray(cols["h"])[same]))


def reference_for(cfg: Config, trial: Trial, rate_hz: float | None = None,
                  t0: float | None = None) -> tuple[dict | None, list[str]]:
    """The run's reference (``reference``) at no more than ``rate_hz``, and the warnings of its
    screening; ``t0``: the trial's first IMU time (default: read from the trial)."""
    return _reference_columns(cfg, trial, rate_hz=rate_hz, t0=t0)


def reference_is_input(reference: dict | None, fix_t: np.ndarray, fix_r_e: np.ndarray) -> str | None:
    """A warning when the reference is the filter's own GNSS input (the same positions at the same
    epochs: median difference under 1 mm over at least 10 common epochs, e.g. one .pos file given as
    both ``trial.gnss_text`` and ``trial.reference_file``); None otherwise."""
    if reference is None or len(fix_t) < 10 or len(reference["t"]) < 10:
        return None
    t_ref = np.asarray(reference["t"], dtype=float)
    k = np.clip(np.searchsorted(t_ref, fix_t), 0, len(t_ref) - 1)
    same_t = np.abs(t_ref[k] - fix_t) < 1e-3
    if same_t.sum() < 10:
        return None
    kk = k[same_t]
    r_ref = geodetic_to_ecef(np.asarray(reference["lat"])[kk], np.asarray(reference["lon"])[kk],
                             np.asarray(reference["h"])[kk])
    d = np.linalg.norm(r_ref - fix_r_e[same_t], axis=1)
    if not np.nanmedian(d) < 1e-3:
        return None
    return (f"reference: it is the filter's own GNSS input (the same positions at {int(same_t.sum())} common "
            f"epochs, median difference {np.nanmedian(d) * 1e3:.2f} mm): the errors show how closely the filter "
            "follows its input, not its accuracy; only the outage figures (gnss.outages) measure the INS")
