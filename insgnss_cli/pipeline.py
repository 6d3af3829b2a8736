"""``run(config) -> Results``: the processing stages in data-flow order (docs/conventions.md).

trial (load or convert, cached) → IMU in the body frame → GNSS measurements (minus outages) →
alignment → filter loop → solution → evaluation against the reference → report and plots.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from insgnss_cli.config import Config, ReferenceCfg, TrialSources, ZuptCfg, imu_errors_si, outage_windows
from insgnss_cli.convert import Sources, convert
from insgnss_cli.errors import InputError
from insgnss_cli.estimation.constraints import nhc_model, standstill, zupt_model
from insgnss_cli.estimation.initialize import initialize, parameter_prior
from insgnss_cli.estimation.lc import LcMeasurement, enu_cov_to_ecef, lc_model, lc_residuals_batch
from insgnss_cli.estimation.loop import Epoch, LoopOutput, LoopSettings, run_filter
from insgnss_cli.estimation.smoother import smooth, smooth_rows
from insgnss_cli.estimation.states import PAR_SLICE
from insgnss_cli.estimation.states import layout as state_layout
from insgnss_cli.estimation.tc import TcEpoch, TcSettings, tc_epochs, tc_innovations_batch, tc_model
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss.ephemeris import C_LIGHT
from insgnss_cli.gnss.spp import SppConfig
from insgnss_cli.nav.covariance import enu_sigmas_into
from insgnss_cli.nav.earth import C_e_l, geodetic_to_ecef
from insgnss_cli.nav.frames import euler_to_C_b_l
from insgnss_cli.nav.strapdown import nav_outputs
from insgnss_cli.numba_cache import preload_blas
from insgnss_cli.output import Results, RunOutputs
from insgnss_cli.rundir import run_folder
from insgnss_cli.schema import SYSTEM_NAMES, SYSTEMS, make_group
from insgnss_cli.store import Trial, input_record

DEG = math.pi / 180.0
MAX_BRIDGED_GAP_S = 0.05


# ------------------------------------------------------------------ inputs
def load_trial(cfg: Config) -> Trial:
    """The trial file, or the sources converted into a cached trial (keyed by input hashes)."""
    if isinstance(cfg.trial, Path):
        return Trial(cfg.trial)
    src = _sources(cfg.trial)
    key = hashlib.sha256(json.dumps([input_record(p) for p in src.files()] +
                                    [src.gps_week, src.imu_type, src.imu_format, src.gnss_format,
                                     src.reference_format], sort_keys=True).encode()).hexdigest()[:16]
    cached = cfg.output.dir / ".cache" / f"trial-{key}.h5"
    if not cached.exists():
        convert(src, cached)
    return Trial(cached)


def _sources(t: TrialSources) -> Sources:
    return Sources(
        novatel=list(t.novatel), adis=t.adis,
        imu_text=t.imu_text.path if t.imu_text else None, imu_format=t.imu_text.format if t.imu_text else None,
        gnss_text=t.gnss_text.path if t.gnss_text else None, gnss_format=t.gnss_text.format if t.gnss_text else None,
        reference_file=t.reference_file.path if t.reference_file else None,
        reference_format=t.reference_file.format if t.reference_file else None,
        gps_week=t.gps_week, imu_type=t.imu_type,
    )  # fmt: skip


def imu_in_body(trial: Trial, cfg: Config) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """IMU increments rotated into the body frame; short gaps bridged, long ones refused."""
    imu = trial["imu"]
    t, dth, dv = imu["t"] + cfg.imu.time_offset_s, imu["dtheta"], imu["dvel"]
    window: dict = {}
    if len(t) and (cfg.processing.start_s is not None or cfg.processing.end_s is not None):
        t_trial0 = float(t[0])
        a, b = cfg.processing.bounds(t_trial0)
        cut = (t >= a) & (t <= b)
        t, dth, dv = t[cut], dth[cut], dv[cut]
        window = {"trial_t0": t_trial0, "processing_window_s": [cfg.processing.start_s or 0.0, cfg.processing.end_s],
                  "samples_cut": int((~cut).sum())}
        if len(t) < 100:
            raise InputError(f"only {len(t)} IMU samples inside the processing window", "processing")
    bad = ~(np.isfinite(dth).all(axis=1) & np.isfinite(dv).all(axis=1))
    if bad.any():  # a damaged trial (the decoders drop such samples): dropped, the gap bridged or refused below
        k = int(np.argmax(bad))
        window["warnings"] = [f"imu: {int(bad.sum())} samples with a non-finite increment dropped (first at "
                              f"t = {t[k] - t[0]:.3f} s); the gap they leave is bridged or refused like any other"]
        t, dth, dv = t[~bad], dth[~bad], dv[~bad]
    if len(t) < 100:
        raise InputError(f"only {len(t)} IMU samples", str(trial.path))
    if any(cfg.imu.mounting_rpy_deg):
        r, p, y = (a * DEG for a in cfg.imu.mounting_rpy_deg)
        C_imu_b = euler_to_C_b_l(r, p, y)  # IMU axes → body axes, same angle sequence as attitude
        dth, dv = dth @ C_imu_b.T, dv @ C_imu_b.T
    dt = np.diff(t)
    nominal = float(np.median(dt))
    gap = np.flatnonzero(dt > 1.9 * nominal)
    big = gap[dt[gap] > MAX_BRIDGED_GAP_S]
    if big.size:
        k = int(big[0])
        why = f" (left by {int(bad.sum())} samples with a non-finite increment)" if bad.any() else ""
        raise InputError(f"IMU gap of {dt[k]:.3f} s{why} (nominal interval {nominal:.4f} s) cannot be bridged",
                         f"{trial.path} at t = {t[k] - t[0]:.3f} s")
    if gap.size:  # the sample after a short gap holds one interval: scale it to the gap (rate × gap)
        scale = dt[gap] / nominal
        dth, dv = dth.copy(), dv.copy()
        dth[gap + 1] *= scale[:, None]
        dv[gap + 1] *= scale[:, None]
    return t, np.ascontiguousarray(dth), np.ascontiguousarray(dv), {"bridged_gaps": int(gap.size),
                                                                      "rate_hz": 1.0 / nominal, **window}


def gnss_measurements(trial: Trial, cfg: Config, t0: float, span_s: float,
                      source: str | None = None) -> tuple[list[LcMeasurement], dict]:
    """LC measurements from the configured (or given) source, outage windows removed."""
    g = cfg.gnss
    source = source or g.source
    selection_info: dict = {}
    if source == "spp":
        # this run's SPP: of the configured systems/signals and the visibility-reduced set (the
        # trial's stored /gnss/spp only when nothing of that is configured or chosen)
        selection_info = process_spp(trial, cfg, t0)
        sol = trial["gnss/spp"]
        ok = sol["status"] < 4
        t, lat, lon, h = sol["t"][ok], sol["lat"][ok], sol["lon"][ok], sol["h"][ok]
        sig, v_enu, sig_v = sol["sigma_enu"][ok], sol["v_enu"][ok], sol["sigma_v_enu"][ok]
        nsats = sol["n_used"][ok]
    else:
        pos = trial["gnss/pos"]
        if source == "text" and not str(pos.attrs.get("source", "")).startswith(("rtklib", "kf-gins")):
            raise InputError(f"gnss.source is 'text' but /gnss/pos comes from {pos.attrs.get('source')}", "gnss.source")
        ok = pos["sol_status"] == 0
        t, lat, lon, h, sig = pos["t"][ok], pos["lat"][ok], pos["lon"][ok], pos["h"][ok], pos["sigma_enu"][ok]
        nsats = np.maximum(pos["nsats"][ok], 0)
        v_enu, sig_v, given = _matching_velocity(trial, t, g.vel_sigma_default_m_s)
        if g.vel_sigma_per_pos_sigma is not None:  # no σ from the source: the position's DOP
            sig_v = np.where(given, sig_v, g.vel_sigma_per_pos_sigma * sig)
    windows = [(t0 + a, t0 + b) for a, b in outage_windows(g, span_s)]
    keep = np.ones(len(t), dtype=bool)
    for a, b in windows:
        keep &= ~((t >= a) & (t < b))
    p_lo, p_hi = cfg.processing.bounds(t0)  # processing window: GNSS outside it is cut too
    in_window = (t >= p_lo) & (t <= p_hi)
    removed_by_window = int((keep & ~in_window).sum())
    keep &= in_window
    r_e = geodetic_to_ecef(lat, lon, h)
    inflation = position_error_inflation(g, t)
    floors = sigma_floor_counts(g, sig[keep], sig_v[keep], np.isfinite(v_enu[keep]).all(axis=1))
    meas = []
    for i in np.flatnonzero(keep):
        R_pos = inflation * enu_cov_to_ecef(lat[i], lon[i], np.maximum(sig[i], g.pos_sigma_floor_m))
        has_v = g.use_velocity and np.all(np.isfinite(v_enu[i]))
        v_e = C_e_l(lat[i], lon[i]).T @ v_enu[i] if has_v else None
        R_vel = enu_cov_to_ecef(lat[i], lon[i], np.maximum(sig_v[i], g.vel_sigma_floor_m_s)) if has_v else None
        meas.append(LcMeasurement(float(t[i]), r_e[i], v_e, R_pos, R_vel, int(nsats[i])))
    info = {"source": source, "epochs": int(len(t)), "used": len(meas), "removed_by_outages": int((~keep).sum()),
            "outage_windows_s": [[a - t0, b - t0] for a, b in windows], "pos_variance_inflation": inflation,
            "sigma_floor_raised": floors, **selection_info}
    if removed_by_window:
        info["removed_by_processing_window"] = removed_by_window
    if isinstance(cfg.reference, ReferenceCfg) and cfg.reference.datum_offset_enu_m is not None:
        info["reference_datum_offset_enu_m"] = list(reference_datum_offset(trial, cfg, t0))
    if not meas:
        raise InputError(f"no usable GNSS solutions from source {source!r}", "gnss.source")
    return meas, info


def sigma_floor_counts(g, sig_pos: np.ndarray, sig_vel: np.ndarray, has_vel: np.ndarray) -> dict:
    """How many per-axis σ's of the used GNSS solutions the floors raised (``gnss.pos_sigma_floor_m``,
    ``gnss.vel_sigma_floor_m_s``): report.gnss.sigma_floor_raised, so that a floor that de-weights
    the input is seen. Velocities count only where used (``gnss.use_velocity``, finite)."""
    sp = np.asarray(sig_pos, dtype=float).reshape(-1, 3)
    sv = np.asarray(sig_vel, dtype=float).reshape(-1, 3)[np.asarray(has_vel, dtype=bool)] if g.use_velocity else \
        np.zeros((0, 3))
    return {"position": int((sp < g.pos_sigma_floor_m).sum()), "position_of": int(sp.size),
            "position_floor_m": g.pos_sigma_floor_m,
            "velocity": int((sv < g.vel_sigma_floor_m_s).sum()), "velocity_of": int(sv.size),
            "velocity_floor_m_s": g.vel_sigma_floor_m_s}


def position_error_inflation(g, t: np.ndarray) -> float:
    """Factor on R_pos for time-correlated position errors (``gnss.pos_error_tau_s``): the share f
    of the error variance that is Gauss-Markov with correlation ρ = exp(−Δt/τ) between epochs
    makes the variance of an average over many epochs Σ_k ρ_k = 1 + 2fρ/(1 − ρ) times larger
    than for independent epochs (Δt: the median epoch interval)."""
    if g.pos_error_tau_s is None or len(t) < 2:
        return 1.0
    rho = math.exp(-float(np.median(np.diff(t))) / g.pos_error_tau_s)
    return 1.0 + 2.0 * g.pos_error_correlated_fraction * rho / (1.0 - rho)


def _matching_velocity(trial: Trial, t: np.ndarray,
                       default_sigma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity (N, 3) matched to the position times, its σ, and where that σ came from the source."""
    v_enu, sig = np.full((len(t), 3), np.nan), np.full((len(t), 3), default_sigma)
    given = np.zeros((len(t), 3), dtype=bool)
    if "gnss/vel" not in trial:
        return v_enu, sig, given
    vel = trial["gnss/vel"]
    good = vel["sol_status"] == 0
    tv = vel["t"][good]
    if not len(tv):
        return v_enu, sig, given
    k = np.clip(np.searchsorted(tv, t), 0, len(tv) - 1)
    k = np.where((k > 0) & (np.abs(tv[np.maximum(k - 1, 0)] - t) < np.abs(tv[k] - t)), k - 1, k)
    hit = np.abs(tv[k] - t) < 0.06
    v_enu[hit] = vel["v_enu"][good][k[hit]]
    if "sigma_v_enu" in vel.columns:
        src = vel["sigma_v_enu"][good][k[hit]]
        given[hit] = np.isfinite(src)
        sig[hit] = np.where(given[hit], src, default_sigma)
    return v_enu, sig, given


def gnss_choice(trial: Trial, cfg: Config) -> tuple[tuple[int, ...], dict[int, bytes], list[str]]:
    """(systems, signal per system, notes) of the raw observations this run uses: ``gnss.systems``
    (default: every system of GPS/GLONASS/GALILEO/BEIDOU/QZSS with observations and ephemerides),
    ``gnss.signals`` (default: :func:`gnss.signals.default_signal` of the codes observed — the
    system's DEFAULT_SIGNAL or, noted, its first tracked fallback)."""
    from insgnss_cli.gnss.signals import DEFAULT_SIGNAL, default_signal
    from insgnss_cli.gnss.spp import SPP_SYSTEMS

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


def _spp_of(trial: Trial, obs: dict, spp_cfg: SppConfig):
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
    from insgnss_cli.estimation.tc import signal_rows, visibility_keep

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
        full = _spp_of(trial, obs, spp_config_for(cfg, systems, signals))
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
    res = _spp_of(trial, obs, spp_config_for(cfg, systems, signals))
    trial.groups["gnss/spp"] = make_group("gnss/spp", {"reference_system": SYSTEM_NAMES.get(res.reference_system)},
                                          **res.columns)
    trial.derived["spp_replaced"] = True
    info["spp"] = "computed in process (configured systems, signals, visibility and SPP settings)"
    return info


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
    spp = _spp_of(trial, obs, spp_config_for(cfg, systems, signals)).columns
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


# ------------------------------------------------------------------ run
def run(cfg: Config, config_text: str = "", progress=None) -> Results:
    """Run one configuration end to end and write its outputs."""
    wall0 = time.perf_counter()
    preload_blas()  # before the first compiled call (numba_cache.py)
    trial = load_trial(cfg)
    t, dth, dv, imu_info = imu_in_body(trial, cfg)
    t0 = imu_info.get("trial_t0", float(t[0]))  # the trial's first IMU sample, also with a processing window
    span = float(t[-1] - t0)
    errors = imu_errors_si(cfg.imu, cfg.gnss)
    # 15/17 states: the scale factors of the IMU model enter P as consider states (states.py)
    consider = cfg.filter.consider_scale_factors and (errors.noise.sa_sigma > 0 or errors.noise.sg_sigma > 0)
    tc = cfg.filter.coupling == "tc"
    isb = tc_isb_systems(trial, cfg) if tc else ()  # one ISB state per extra GNSS (states.py)
    layout = state_layout(cfg.filter.states, cfg.filter.coupling, consider_scale_factors=consider, isb_systems=isb,
                          consider_misalignment=cfg.filter.consider_misalignment,
                          estimate=tuple(cfg.filter.estimate))
    lever = np.asarray(cfg.gnss.lever_arm_m, dtype=float)
    # TC aligns on single-point fixes of the same observations; LC on its configured source
    meas, gnss_info = gnss_measurements(trial, cfg, t0, span, "spp" if tc else None)
    rate = cfg.output.rate_hz or imu_info["rate_hz"]
    # the reference is read after the filter loop (memory: the IMU samples are gone by then),
    # before it only when the alignment takes the initial state from it
    reference, ref_warnings = (reference_for(cfg, trial, rate, t0) if cfg.alignment.mode == "reference"
                               else (None, []))
    trial.release("imu")  # the run keeps the body-frame copies
    init = initialize(t, dth, dv, meas, reference, cfg.alignment, errors, layout, lever,
                      np.asarray(cfg.output.reference_lever_arm_m, dtype=float))
    es = cfg.filter.estimate_sigma  # estimated parameters (filter.estimate, estimation/states.py)
    parameter_prior(init, layout, es.lever_arm_m, es.time_offset_s, es.mounting_deg * DEG)
    out_every = max(1, round(imu_info["rate_hz"] / rate))
    settings = LoopSettings(cfg.filter.covariance_dt_s, cfg.filter.gate_probability, cfg.filter.gate_max_rejections,
                            cfg.filter.max_position_sigma_m, out_every)
    clock0 = None
    if tc:
        epochs, clock0, tc_info = tc_setup(trial, cfg, layout, lever, t0, span, t[init.k_start])
        gnss_info.update(tc_info)
    else:
        epochs = lc_epochs(meas, layout, lever, cfg.gnss.velocity_latency_s)
    nhc = cfg.constraints.nhc
    if nhc.enabled:
        t_nhc = np.arange(t[init.k_start], t[-1], 1.0 / nhc.rate_hz)[1:]
        sigmas = (nhc.sigma_m_s, nhc.sigma_vertical_m_s or nhc.sigma_m_s)  # lateral, vertical row
        model = _nhc_closure(layout, sigmas, nhc.min_speed_m_s)
        epochs = sorted(epochs + [Epoch(float(tc), model, -1) for tc in t_nhc], key=lambda e: e.t)
    if cfg.constraints.zupt.enabled:
        zupt, n_still = zupt_epochs(t, dth, dv, cfg.constraints.zupt, layout, t[init.k_start])
        epochs = sorted(epochs + zupt, key=lambda e: e.t)
        imu_info["standstill_s"] = n_still / imu_info["rate_hz"]
    u = cfg.filter.ukf
    smoothing = cfg.smoother.enabled
    if tc and epochs:
        steps_of = epochs[0].model.steps_of
    if smoothing:
        epochs = grid_nodes(epochs, t[init.k_start], cfg.smoother.node_interval_s)
    t_loop = time.perf_counter()
    loop = run_filter(t, dth, dv, init, epochs, layout, errors.noise.params(), settings, t0, clock0,
                      (u.alpha, u.beta, u.kappa) if cfg.filter.kind == "ukf" else None, smooth=smoothing,
                      progress=progress)
    loop_s = time.perf_counter() - t_loop
    has_epochs = bool(epochs)
    del t, dth, dv, epochs, meas  # the IMU samples and the measurement models are done with (memory)
    if tc and has_epochs:
        gnss_info["clock_steps_absorbed"] = steps_of.steps
    if layout.isb_systems and len(loop.clock):  # the forward run's last estimate ± 1σ
        isb = layout["isb"]
        gnss_info["isb_estimated_m"] = {
            SYSTEM_NAMES[x]: {"value": float(loop.clock[-1, 3 + i]), "sigma": float(np.sqrt(loop.p_diag_end[isb][i]))}
            for i, x in enumerate(layout.isb_systems)}
    windows = gnss_info["outage_windows_s"]
    configured = {"lever": lever, "dt_imu": cfg.imu.time_offset_s}
    smoother_s = 0.0
    with run_folder(cfg.output.dir) as folder:
        out = RunOutputs(cfg, config_text, folder, t0, windows, layout, loop.nodes is not None)
        try:  # each solution written as soon as it exists, evaluated once the filter rows are gone (memory)
            out.write_forward(solution_columns(loop, layout, windows=windows, t0=t0, configured=configured))
            smoothed = None
            if loop.nodes is not None:
                t_smooth = time.perf_counter()
                smoothed = smoothed_solution(loop, layout, windows, t0, configured)
                smoother_s = time.perf_counter() - t_smooth
            data_s = float(loop.t[-1] - loop.t[0]) if len(loop.t) > 1 else 0.0
            loop.release_rows()
            if reference is None:
                reference, ref_warnings = reference_for(cfg, trial, rate, t0)
            out.reference = reference
            out.warnings += imu_info.get("warnings", []) + ref_warnings
            trial.release("reference")  # the run keeps the thinned copy
            if smoothed is not None:
                out.add_smoothed(smoothed)
                del smoothed
            out.add_forward(loop)
            # wall_s: this run (loading the trial to the solutions, evaluated and written); loop_s:
            # the filter loop alone; command_s (added with the report): the whole command since its
            # process started
            timing = {"data_s": data_s, "wall_s": time.perf_counter() - wall0, "loop_s": loop_s,
                      "smoother_s": smoother_s}
            report, final, files = out.finish(trial, loop, init.info, gnss_info, imu_info, timing,
                                              lambda solution: estimated_report(solution, layout, cfg))
        finally:
            out.file.close()
    return Results(report, cfg.output.dir, final, [cfg.output.dir / Path(f).relative_to(folder) for f in files])


def grid_nodes(epochs: list[Epoch], t_start: float, interval_s: float) -> list[Epoch]:
    """Smoother grid nodes (epochs without a measurement) every ``interval_s`` inside longer gaps
    between measurement epochs (outages), so the smoothed correction is evaluated there."""
    times = np.array([t_start] + [e.t for e in epochs if e.t > t_start])
    nodes = []
    for a, b in zip(times[:-1], times[1:], strict=True):
        if b - a > interval_s:
            nodes += [Epoch(float(tn), _no_measurement, -1) for tn in np.arange(a + interval_s, b - 0.5 * interval_s,
                                                                                interval_s)]
    return sorted(epochs + nodes, key=lambda e: e.t)


def _no_measurement(nav, omega_b, clock, sens=None, f_b=None):
    return None


def smoothed_solution(loop: LoopOutput, layout, windows: list, t0: float,
                      configured: dict | None = None) -> dict[str, np.ndarray]:
    """Backward pass over the loop's nodes, applied to its output rows in place (the forward
    solution has been taken from them already) → the smoothed /solution columns."""
    estimated = np.ones(layout.n, dtype=bool)
    mask = layout.consider_mask()
    if mask is not None:
        estimated[mask] = False
    clk = (layout.offset("clk"), layout.offset("clk_drift")) if "clk" in layout else None
    sm = smooth(loop.nodes, estimated, clk)
    smooth_rows(loop.t, loop.nav, loop.sens, loop.pdiag, loop.pblk, loop.nodes, sm, layout.offsets())
    loop.clock = sm.clock
    return solution_columns(loop, layout, windows=windows, t0=t0, configured=configured)


def tc_isb_systems(trial: Trial, cfg: Config) -> tuple[int, ...]:
    """The systems with an inter-system-bias state: every used system but the reference clock's."""
    from insgnss_cli.estimation.tc import isb_systems_for

    return isb_systems_for(gnss_choice(trial, cfg)[0])


def tc_setup(trial: Trial, cfg: Config, layout, lever: np.ndarray, t0: float, span: float, t_start: float):
    """TC epochs at their true reception times (tag − SPP clock), the initial clock, and info."""
    from insgnss_cli.gnss.spp import ISB_SYSTEMS

    g = cfg.gnss
    spp = trial["gnss/spp"]
    fix = spp["status"] < 4
    if not fix.any():
        raise InputError("no single-point fix to initialize the receiver clock", "gnss")
    ep = trial["gnss/epochs"]
    clock_at_tag = np.interp(ep["t"], ep["t"][fix], spp["clock_bias_m"][fix])
    iono = trial.groups.get("gnss/iono")
    settings = TcSettings(g.elevation_mask_deg * DEG, g.sigma_zenith_m, g.doppler_sigma_m_s, g.cn0_weighting, 45.0,
                          g.use_doppler,
                          np.asarray(iono.attrs["alpha"]) if iono else corr.KLOBUCHAR_DEFAULT_ALPHA,
                          np.asarray(iono.attrs["beta"]) if iono else corr.KLOBUCHAR_DEFAULT_BETA)
    windows = [(t0 + a, t0 + b) for a, b in outage_windows(g, span)]
    model = _TcModel(layout, lever, settings)
    epochs = []
    obs, _, _ = selected_observations(trial, cfg, t0)
    systems, signals, _ = gnss_choice(trial, cfg)
    eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
    glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
    for e in tc_epochs(obs, ep.columns, eph, signals, systems, glo, layout.isb_systems):
        k = int(np.searchsorted(ep["t"], e.t_tag))
        t_true = e.t_tag - clock_at_tag[min(k, len(ep) - 1)] / C_LIGHT
        if t_true <= t_start or any(a <= t_true < b for a, b in windows):
            continue
        epochs.append(Epoch(t_true, model.bind(e), 0, per_row_gate=True))
    k0 = int(np.flatnonzero(fix & (spp["t"] >= t_start))[0]) if np.any(fix & (spp["t"] >= t_start)) else 0
    clock0 = np.array([spp["clock_bias_m"][k0], np.nan_to_num(spp["clock_drift_m_s"][k0])])
    isb0 = []
    for x in layout.isb_systems:  # initial ISBs: the SPP's over the first 20 fixes from the start
        col = np.asarray(spp["isb_m"])[:, ISB_SYSTEMS.index(x)] if "isb_m" in spp.columns else np.zeros(0)
        near = col[k0 : k0 + 20][np.isfinite(col[k0 : k0 + 20])] if len(col) else col
        if not len(near):  # the system's first fixes lie later: its median over the run, else 0
            near = col[np.isfinite(col)] if len(col) else col
        isb0.append(float(np.median(near)) if len(near) else 0.0)
    clock0 = np.concatenate((clock0, isb0))
    return epochs, clock0, {"tc_epochs": len(epochs), "mask_deg": g.elevation_mask_deg,
                            "sigma_zenith_m": g.sigma_zenith_m,
                            "isb_systems": [SYSTEM_NAMES[x] for x in layout.isb_systems],
                            "isb_initial_m": isb0, "isb_psd_m2_s": g.isb_psd_m2_s}


class _TcModel:
    """The TC measurement model bound to epochs; absorbs receiver clock steps (ms jumps)."""

    CLOCK_STEP_M = 1.0e3  # a common-mode pseudorange innovation above this is a clock step

    def __init__(self, layout, lever: np.ndarray, settings: TcSettings) -> None:
        self.layout, self.lever, self.settings, self.steps = layout, lever, settings, 0

    def bind(self, ep: TcEpoch):
        def model(nav, omega_b, clock, sens=None, f_b=None):
            built = tc_model(nav, omega_b, clock, self.layout, self.lever, ep, self.settings, sens, f_b)
            if built is None:
                return None
            psr = np.array([k.startswith("psr") for k in built[3]])
            jump = float(np.median(built[0][psr]))
            if abs(jump) > self.CLOCK_STEP_M:  # the receiver stepped its clock: move the clock, not the INS
                clock[0] -= jump
                self.steps += 1
                built = tc_model(nav, omega_b, clock, self.layout, self.lever, ep, self.settings, sens, f_b)
            return built

        def batch(navs, omega_b, clocks, senss=None, f_b=None):  # all UKF sigma points (rows chosen by navs[0])
            return tc_innovations_batch(navs, omega_b, clocks, self.lever, ep, self.settings, senss, f_b)

        model.steps_of, model.batch = self, batch
        return model


def _lc_closure(layout, lever, m: LcMeasurement):
    def model(nav, omega_b, clock, sens=None, f_b=None):
        return lc_model(nav, omega_b, layout, lever, m, sens, f_b)

    def batch(navs, omega_b, clocks, senss=None, f_b=None):  # UKF sigma points
        return lc_residuals_batch(navs, omega_b, lever, m, senss, f_b)

    model.batch = batch
    return model


def lc_epochs(meas: list[LcMeasurement], layout, lever: np.ndarray, velocity_latency_s: float) -> list[Epoch]:
    """One LC epoch per GNSS solution; with a velocity latency (``gnss.velocity_latency_s``) the
    velocity becomes its own epoch at t − latency, its validity time, and the position stays at t."""
    if velocity_latency_s <= 0.0:
        return [Epoch(m.t, _lc_closure(layout, lever, m), m.n_sats) for m in meas]
    epochs = []
    for m in meas:
        epochs.append(Epoch(m.t, _lc_closure(layout, lever, replace(m, v_e=None, R_vel=None)), m.n_sats))
        if m.v_e is not None:
            velocity = replace(m, t=m.t - velocity_latency_s, r_e=None, R_pos=None)
            epochs.append(Epoch(velocity.t, _lc_closure(layout, lever, velocity), m.n_sats))
    return sorted(epochs, key=lambda e: e.t)


def _nhc_closure(layout, sigma: tuple[float, float], min_speed: float):
    return lambda nav, omega_b, clock, sens=None, f_b=None: nhc_model(nav, layout, sigma, min_speed, sens)


def zupt_epochs(t: np.ndarray, dth: np.ndarray, dv: np.ndarray, z: ZuptCfg, layout,
                t_start: float) -> tuple[list[Epoch], int]:
    """ZUPT/ZARU epochs at ``z.rate_hz`` wherever the IMU-only detector flags standstill (each
    epoch takes the detector's verdict at the last IMU sample at or before it: causal), and the
    number of still samples."""
    still, s_w = standstill(t, dth, dv, z.window_s, z.accel_std_m_s2, z.gyro_std_deg_s * DEG)
    t_ep = np.arange(t_start, t[-1], 1.0 / z.rate_hz)[1:]
    k = np.searchsorted(t, t_ep, side="right") - 1
    floor = z.zaru_sigma_floor_deg_s * DEG
    epochs = [Epoch(float(te), _zupt_closure(layout, z.sigma_m_s, np.maximum(s_w[kk], floor) if z.zaru else None), -1)
              for te, kk in zip(t_ep, k, strict=True) if still[kk]]
    return epochs, int(still.sum())


def _zupt_closure(layout, sigma_v: float, sigma_w: np.ndarray | None):
    return lambda nav, omega_b, clock, sens=None, f_b=None: zupt_model(nav, omega_b, layout, sigma_v, sigma_w)


def solution_columns(loop: LoopOutput, layout, windows: list, t0: float,
                     configured: dict | None = None) -> dict[str, np.ndarray]:
    """Filter output rows → the /solution columns (geodetic, ENU, Euler, σ's, sensor errors, and
    the estimated parameters with their σ's: ``configured`` holds the configured lever arm and
    time offset the estimated corrections add to)."""
    m = len(loop.t)
    cols = {"t": loop.t, **{name: np.empty(m) for name in ("lat", "lon", "h", "roll", "pitch", "heading")}}
    cols["v_enu"] = np.empty((m, 3))
    sig, corr = np.empty((3, m, 3), np.float32), np.empty((3, m, 3), np.float32)  # position, velocity, attitude
    for sl in (slice(i, i + 20000) for i in range(0, m, 20000)):  # bounded temporaries
        no = nav_outputs(loop.nav[sl, 0:3], loop.nav[sl, 3:6], loop.nav[sl, 6:10])
        for name in ("lat", "lon", "h", "v_enu", "roll", "pitch", "heading"):
            cols[name][sl] = getattr(no, name)
        enu_sigmas_into(loop.pblk[sl].astype(float), no.lat, no.lon, no.heading, no.pitch, sig[:, sl], corr[:, sl])
    for b, block in enumerate(("pos_enu", "v_enu", "rph")):
        cols[f"sigma_{block}"], cols[f"corr_{block}"] = sig[b], corr[b]
    sens = loop.sens
    cols.update({
        "gyro_bias": sens[:, 3:6] + sens[:, 9:12], "accel_bias": sens[:, 0:3] + sens[:, 6:9],
        "n_sats": loop.n_sats.astype(np.int16),
        "gnss_available": ~np.any([(loop.t >= t0 + a) & (loop.t < t0 + b) for a, b in windows], axis=0)
        if windows else np.ones(len(loop.t), dtype=bool),
    })  # fmt: skip
    if layout.estimated("sa"):
        cols["accel_scale"], cols["gyro_scale"] = sens[:, 12:15], sens[:, 15:18]
    configured = configured or {}
    for block, name, base in (("lever", "lever_arm", configured.get("lever", 0.0)),
                              ("dt_imu", "imu_time_offset", configured.get("dt_imu", 0.0)), ("mount", "mounting", 0.0)):
        if block in layout:  # estimated parameters (filter.estimate): configured + estimated correction
            value = np.asarray(base, dtype=float) + sens[:, PAR_SLICE[block]]
            sigma = np.sqrt(np.maximum(loop.pdiag[:, layout[block]].astype(float), 0.0))
            cols[name], cols[f"sigma_{name}"] = (value[:, 0], sigma[:, 0]) if block == "dt_imu" else (value, sigma)
    if "clk" in layout and len(loop.clock):  # clock after each update, held in between
        k = np.clip(np.searchsorted(loop.clock[:, 0], loop.t, side="right") - 1, 0, len(loop.clock) - 1)
        cols["clock_bias"], cols["clock_drift"] = loop.clock[k, 1], loop.clock[k, 2]
    return cols


def estimated_report(solution: dict[str, np.ndarray], layout, cfg: Config) -> dict | None:
    """report.json ``estimated``: the final value ± σ of each estimated parameter (filter.estimate)
    in report units (m, s, deg) — from the smoothed solution when there is one (its last row is the
    forward filter's: the estimate of a constant there uses every measurement) — and what is not
    observable (σ above half the prior)."""
    if not layout.estimates() or not len(solution["t"]):
        return None
    es = cfg.filter.estimate_sigma
    out: dict = {"source": "smoothed" if cfg.smoother.enabled else "forward"}
    for name, unit, scale, prior in (("lever_arm", "m", 1.0, es.lever_arm_m),
                                     ("imu_time_offset", "s", 1.0, es.time_offset_s),
                                     ("mounting", "deg", 1.0 / DEG, es.mounting_deg)):
        if name not in solution:
            continue
        v = np.asarray(solution[name], dtype=float)[-1] * scale
        s = np.asarray(solution[f"sigma_{name}"], dtype=float)[-1] * scale
        vector = np.ndim(v) > 0
        out[name] = {"value": v.tolist() if vector else float(v), "sigma": s.tolist() if vector else float(s),
                     "unit": unit, "prior_sigma": prior,
                     "observable": (s < 0.5 * prior).tolist() if vector else bool(s < 0.5 * prior)}
    notes = []
    if "lever_arm" in out:
        out["lever_arm"]["frame"] = "body (x right, y forward, z up); gnss.lever_arm_m + estimated correction"
    if "imu_time_offset" in out:
        out["imu_time_offset"]["convention"] = "imu.time_offset_s + estimated correction (IMU time = tag + offset)"
    if "mounting" in out:
        out["mounting"]["convention"] = "rotation vector μ in body axes, v_vehicle = (I − [μ×]) v_body"
        notes.append("mounting about the forward (y) axis is not observable from the NHC" if cfg.constraints.nhc.enabled
                     else "mounting is not observable without constraints.nhc (its σ stays at the prior)")
    if notes:
        out["notes"] = notes
    return out
