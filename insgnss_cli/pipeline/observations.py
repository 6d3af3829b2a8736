"""Stage 2a — raw GNSS observations: which systems and signals a run uses (``gnss.systems``,
``gnss.signals``, the visibility reduction of ``gnss.visibility``) and the single-point solution of
exactly those (the trial's stored /gnss/spp when it was made with the same settings).

Takes: the trial and the config. Returns: the selected observation rows, the SPP settings, the
run's /gnss/spp (put into the in-memory trial) and the selection info for report.gnss.
"""

from __future__ import annotations

import json
import math

import numpy as np

from insgnss_cli.config import Config
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.spp import SppConfig
from insgnss_cli.schema import SYSTEM_NAMES, SYSTEMS, make_group
from insgnss_cli.store import Trial

DEG = math.pi / 180.0


def gnss_choice(trial: Trial, cfg: Config) -> tuple[tuple[int, ...], dict[int, bytes], list[str]]:
    """(systems, signal per system, notes) of the raw observations this run uses: ``gnss.systems``
    (default: every system of GPS/GLONASS/GALILEO/BEIDOU/QZSS with observations and ephemerides),
    ``gnss.signals`` (default: :func:`gnss.signals.default_signal` of the codes observed — the
    system's DEFAULT_SIGNAL or, noted, its first tracked fallback)."""
    from insgnss_cli.gnss.signals import DEFAULT_SIGNAL, default_signal
    from insgnss_cli.gnss.spp_inputs import SPP_SYSTEMS

    g = cfg.gnss
    if "gnss/obs" not in trial:
        return (), {}, []
    obs = trial["gnss/obs"]
    sysv, sig = np.asarray(obs["system"]), np.asarray(obs["signal"], dtype="S8")
    have_eph = set(np.unique(trial["gnss/ephemeris"]["system"]).tolist()) if "gnss/ephemeris" in trial else set()
    if "gnss/glonass_ephemeris" in trial and len(trial["gnss/glonass_ephemeris"]["prn"]):
        have_eph.add(SYSTEMS["GLONASS"])
    present = [x for x in SPP_SYSTEMS if np.any(sysv == x) and x in have_eph]
    wanted = [SYSTEMS[n] for n in g.systems] if g.systems is not None else present
    systems, signals, notes = [], {}, []
    for x in wanted:
        name = SYSTEM_NAMES[x]
        if x not in present:
            notes.append(f"{name}: no observations with an ephemeris in the trial, not used")
            continue
        codes = set(np.unique(sig[sysv == x]).tolist())
        if name in g.signals:
            want = g.signals[name].encode()
            if want not in codes:
                raise InputError(f"{name} signal {want.decode()} is not in the trial (present: "
                                 f"{', '.join(sorted(c.decode() for c in codes))})", f"gnss.signals.{name}")
        else:
            want = default_signal(x, codes)
            if want is None:
                notes.append(f"{name}: default signal {DEFAULT_SIGNAL[x].decode()} absent and no known "
                             "alternative, not used")
                continue
            if want != DEFAULT_SIGNAL[x]:
                notes.append(f"{name}: default signal {DEFAULT_SIGNAL[x].decode()} absent, using {want.decode()}")
        systems.append(x)
        signals[x] = want
    if not systems:
        raise InputError("no GNSS system with observations and ephemerides to use", "gnss.systems")
    return tuple(systems), signals, notes


def spp_config_for(cfg: Config, systems: tuple[int, ...], signals: dict[int, bytes]) -> SppConfig:
    g = cfg.gnss
    return SppConfig(signals=dict(signals), systems=systems, elevation_mask_rad=g.elevation_mask_deg * DEG,
                     sigma_zenith_m=g.sigma_zenith_m, sigma_doppler_zenith_m_s=g.doppler_sigma_m_s,
                     cn0_weighting=g.cn0_weighting)


def spp_of(trial: Trial, obs: dict, spp_cfg: SppConfig):
    from insgnss_cli.gnss.spp import spp_batch

    iono = trial.groups.get("gnss/iono")
    eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
    glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
    return spp_batch(obs, trial["gnss/epochs"].columns, eph, np.asarray(iono.attrs["alpha"]) if iono else None,
                     np.asarray(iono.attrs["beta"]) if iono else None, spp_cfg, glo)


def selected_observations(trial: Trial, cfg: Config, t0: float) -> tuple[dict, np.ndarray, dict]:
    """The raw observations this run uses — configured systems and signals, and inside each
    ``gnss.visibility`` window only the N highest-elevation satellites (elevations seen from the
    SPP of every satellite) — as (obs columns of the kept rows, kept-row mask, info)."""
    from insgnss_cli.estimation.measurements.tc import signal_rows, visibility_keep

    key = ("selection", cfg.model_dump_json(include={"gnss"}), t0)
    if key in trial.derived:
        return trial.derived[key]
    systems, signals, notes = gnss_choice(trial, cfg)
    obs = dict(trial["gnss/obs"].columns)
    cand = signal_rows(obs, signals, systems)
    keep = cand.copy()
    info: dict = {"systems": [SYSTEM_NAMES[x] for x in systems],
                  "signals": {SYSTEM_NAMES[x]: s.decode() for x, s in signals.items()}}
    if notes:
        info["signal_notes"] = notes
    if cfg.gnss.visibility:
        full = spp_of(trial, obs, spp_config_for(cfg, systems, signals))
        r = full.r_e.copy()
        ok = np.all(np.isfinite(r), axis=1)
        if ok.any():  # epochs without a fix see the satellites from the nearest fix
            k = np.flatnonzero(ok)
            near = k[np.clip(np.searchsorted(k, np.arange(len(r))), 0, len(k) - 1)]
            r = r[near]
        wins = [(t0 + w.start_s, t0 + w.end_s, w.max_satellites) for w in cfg.gnss.visibility]
        eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
        glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
        vis, per = visibility_keep(obs, trial["gnss/epochs"].columns, eph, glo, cand, r, wins)
        keep &= vis
        info["visibility"] = [{**w.model_dump(), **p} for w, p in zip(cfg.gnss.visibility, per, strict=True)]
    out = ({k: np.asarray(v)[keep] for k, v in obs.items()}, keep, info)
    trial.derived[key] = out
    return out


def carrier_observations(trial: Trial, cfg: Config, t0: float) -> dict:
    """The raw observations of the carrier-phase updates (``gnss.carrier``): every signal of the
    configured systems (the phase model picks its frequencies, rtk.frequencies), without the
    satellites that ``gnss.visibility`` removed from an epoch (:func:`selected_observations`)."""
    systems, signals, _ = gnss_choice(trial, cfg)
    obs = trial["gnss/obs"].columns
    _, keep, _ = selected_observations(trial, cfg, t0)
    key = (np.asarray(obs["epoch"], dtype=np.int64) * 100_000 + np.asarray(obs["system"], dtype=np.int64) * 1000
           + np.asarray(obs["prn"], dtype=np.int64))
    from insgnss_cli.estimation.measurements.tc import signal_rows

    dropped = np.unique(key[signal_rows(obs, signals, systems) & ~keep])
    rows = np.isin(np.asarray(obs["system"]), systems) & ~np.isin(key, dropped)
    return {k: np.asarray(v)[rows] for k, v in obs.items()}


def stored_spp_mismatch(attrs: dict, cfg: Config) -> str | None:
    """Why a stored /gnss/spp (its ``settings`` attribute, spp_run.spp_settings) was not made with
    this config's SPP settings (mask, σ's, C/N0 weighting, systems, signals); None when it was."""
    raw = attrs.get("settings")
    if raw is None:
        return "the trial's /gnss/spp does not record its settings"
    try:  # the trial store decodes JSON attributes itself; h5py gives the text
        stored = raw if isinstance(raw, dict) else json.loads(raw if isinstance(raw, str) else bytes(raw).decode())
    except (ValueError, TypeError):
        return "the trial's /gnss/spp settings are unreadable"
    if not isinstance(stored, dict):
        return "the trial's /gnss/spp settings are unreadable"
    g = cfg.gnss
    wanted = {"mask_deg": g.elevation_mask_deg, "sigma_zenith_m": g.sigma_zenith_m,
              "doppler_sigma_m_s": g.doppler_sigma_m_s, "cn0_weighting": g.cn0_weighting,
              "systems": None if g.systems is None else list(g.systems),
              "signals": dict(sorted(g.signals.items())) or None}
    diff = []
    for key, want in wanted.items():
        have = stored.get(key)
        same = (math.isclose(float(have), float(want), rel_tol=1e-9, abs_tol=1e-12)
                if isinstance(want, float) and isinstance(have, (int, float)) else have == want)
        if not same:
            diff.append(f"{key} {have} (stored) vs {want} (config)")
    return "the trial's /gnss/spp was made with other settings: " + ", ".join(diff) if diff else None


def process_spp(trial: Trial, cfg: Config, t0: float) -> dict:
    """Put this run's SPP into the (in-memory) trial as /gnss/spp and return the selection info.
    The trial's stored /gnss/spp is kept only when no system, signal or visibility is configured,
    no default signal had to be replaced and it was made with this config's SPP settings
    (:func:`stored_spp_mismatch`; else report.gnss.spp_recomputed_because says why)."""
    g = cfg.gnss
    stored = "gnss/spp" in trial and not trial.derived.get("spp_replaced", False)
    obs, _, info = selected_observations(trial, cfg, t0)
    why = stored_spp_mismatch(trial["gnss/spp"].attrs, cfg) if stored else None
    if stored and why is None and g.systems is None and not g.signals and not g.visibility \
            and "signal_notes" not in info:
        info["spp"] = "trial /gnss/spp"
        return info
    if why is not None:
        info["spp_recomputed_because"] = why
    systems = tuple(SYSTEMS[n] for n in info["systems"])
    signals = {SYSTEMS[n]: s.encode() for n, s in info["signals"].items()}
    res = spp_of(trial, obs, spp_config_for(cfg, systems, signals))
    trial.groups["gnss/spp"] = make_group("gnss/spp", {"reference_system": SYSTEM_NAMES.get(res.reference_system)},
                                          **res.columns)
    trial.derived["spp_replaced"] = True
    info["spp"] = "computed in process (configured systems, signals, visibility and SPP settings)"
    return info
