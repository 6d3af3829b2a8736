"""Stage 2b — the GNSS measurements of the filter: loosely coupled position/velocity epochs from the
configured source (``gnss.source``: the receiver's solution, a text solution or this run's SPP)
with their σ floors and inflation, outage and processing windows removed; and for tight coupling
the raw-observation epochs at their true reception times with the initial clock and ISBs.

Takes: the trial, the config, the trial's first IMU time and span. Returns: LC measurements and
report.gnss info; the TC epochs, initial clock vector and info.
"""

from __future__ import annotations

import math

import numpy as np

from insgnss_cli.config import Config, ReferenceCfg, outage_windows
from insgnss_cli.decode import RAW_OBSERVATION_INPUTS
from insgnss_cli.errors import InputError
from insgnss_cli.estimation.measurements.lc import LcMeasurement, enu_cov_to_ecef
from insgnss_cli.estimation.measurements.tc import TcModel, TcSettings, isb_systems_for, tc_epochs, tc_loop_epochs
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.nav.earth import C_e_l, geodetic_to_ecef
from insgnss_cli.pipeline.observations import carrier_observations, gnss_choice, process_spp, selected_observations
from insgnss_cli.pipeline.reference import reference_datum_offset
from insgnss_cli.schema import SYSTEM_NAMES
from insgnss_cli.store import Trial

DEG = math.pi / 180.0


def gnss_measurements(trial: Trial, cfg: Config, t0: float, span_s: float,
                      source: str | None = None) -> tuple[list[LcMeasurement], dict]:
    """LC measurements from the configured (or given) source, outage windows removed."""
    g = cfg.gnss
    source = source or g.source
    check_windows(cfg, span_s)
    if source == "spp" and "gnss/obs" not in trial:
        need = "tight coupling (filter.coupling: tc)" if cfg.filter.coupling == "tc" else "gnss.source: spp"
        raise InputError(f"{need} needs raw pseudoranges and the trial has none: give receiver logs with raw "
                         f"observations ({RAW_OBSERVATION_INPUTS}), or use filter.coupling: lc with gnss.source "
                         "bestpos or text",
                         "filter.coupling" if cfg.filter.coupling == "tc" else "gnss.source")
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
    elif source == "rtk":  # carrier-phase positions; no velocity: position-only updates
        from insgnss_cli.pipeline.rtk import rtk_lc_columns  # the engine only for this source (memory, start-up)

        sol, selection_info = rtk_lc_columns(trial, cfg.rtk)
        t, lat, lon, h, sig = sol["t"], sol["lat"], sol["lon"], sol["h"], sol["sigma_enu"]
        v_enu, sig_v, nsats = sol["v_enu"], sol["sigma_v_enu"], sol["n_used"]
    else:
        pos = trial["gnss/pos"]
        if source == "text" and not str(pos.attrs.get("source", "")).startswith(("rtklib", "kf-gins")):
            raise InputError(f"gnss.source is 'text' but /gnss/pos comes from {pos.attrs.get('source')}", "gnss.source")
        ok = pos["sol_status"] == 0
        t, lat, lon, h, sig = pos["t"][ok], pos["lat"][ok], pos["lon"][ok], pos["h"][ok], pos["sigma_enu"][ok]
        if g.height == "msl":  # h = H + N (as reference.height)
            if g.geoid_undulation_m is None:
                raise InputError("gnss.height is msl: give gnss.geoid_undulation_m (N, m)", "gnss.geoid_undulation_m")
            h = h + g.geoid_undulation_m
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
    k = np.flatnonzero(keep)  # every epoch's ECEF covariances and velocity at once
    C = C_e_l(lat[k], lon[k])
    R_pos = inflation * enu_cov_to_ecef(lat[k], lon[k], np.maximum(sig[k], g.pos_sigma_floor_m), C)
    has_v = np.isfinite(v_enu[k]).all(axis=1) & g.use_velocity
    v_e = np.einsum("nji,nj->ni", C, np.where(has_v[:, None], v_enu[k], 0.0))  # Cᵀ v_enu
    sig_v_k = np.maximum(np.where(has_v[:, None], sig_v[k], 1.0), g.vel_sigma_floor_m_s)
    R_vel = enu_cov_to_ecef(lat[k], lon[k], sig_v_k, C)
    meas = [LcMeasurement(float(t[i]), r_e[i], v_e[j] if has_v[j] else None, R_pos[j], R_vel[j] if has_v[j] else None,
                          int(nsats[i])) for j, i in enumerate(k)]
    info = {"source": source, "epochs": int(len(t)), "used": len(meas), "removed_by_outages": int((~keep).sum()),
            "outage_windows_s": [[a - t0, b - t0] for a, b in windows], "pos_variance_inflation": inflation,
            "sigma_floor_raised": floors, **selection_info}
    if removed_by_window:
        info["removed_by_processing_window"] = removed_by_window
    if source != "spp" and g.height == "msl":
        info["height"] = {"input": "msl", "geoid_undulation_m": g.geoid_undulation_m}
    if isinstance(cfg.reference, ReferenceCfg) and cfg.reference.datum_offset_enu_m is not None:
        info["reference_datum_offset_enu_m"] = list(reference_datum_offset(trial, cfg, t0))
    if not meas:
        raise InputError(f"no usable GNSS solutions from source {source!r}", "gnss.source")
    return meas, info


def check_windows(cfg: Config, span_s: float) -> None:
    """``gnss.outages`` (a list) and ``gnss.visibility`` windows must overlap the data: a window that
    starts after its end (or ends before its start) is a unit slip (ms for s) or another trial's."""
    g = cfg.gnss
    lists = [("gnss.outages", [tuple(w) for w in g.outages])] if isinstance(g.outages, list) else []
    lists.append(("gnss.visibility", [(w.start_s, w.end_s) for w in g.visibility]))
    for key, windows in lists:
        for a, b in windows:
            if a >= span_s or b <= 0.0:
                unit = "; the key is in seconds: was it given in ms?" if a >= span_s and a / 1000.0 < span_s else ""
                raise InputError(f"window [{a:g}, {b:g}] s lies outside the data (0–{span_s:.1f} s after the "
                                 f"trial's first IMU sample){unit}", key)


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
    makes the variance of the mean of the run's N epochs 1 + 2f Σ_{k=1}^{N−1} (1 − k/N) ρ^k times
    larger than for independent epochs (Δt: the median epoch interval). The finite sum stays ≤ N
    as τ → ∞ (an error constant over the run: the run's epochs count as one), where the infinite
    one, 1 + 2fρ/(1 − ρ), grows without bound."""
    if g.pos_error_tau_s is None or len(t) < 2:
        return 1.0
    rho = math.exp(-float(np.median(np.diff(t))) / g.pos_error_tau_s)
    k = np.arange(1, len(t))
    return 1.0 + 2.0 * g.pos_error_correlated_fraction * float(np.sum((1.0 - k / len(t)) * rho**k))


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


def tc_isb_systems(trial: Trial, cfg: Config) -> tuple[int, ...]:
    """The systems with an inter-system-bias state: every used system but the reference clock's."""
    return isb_systems_for(gnss_choice(trial, cfg)[0])


def tc_setup(trial: Trial, cfg: Config, layout, lever: np.ndarray, t0: float, span: float, t_start: float,
             imu_dt_s: float):
    """TC epochs at their true reception times (tag − SPP clock), the initial clock, info, the
    model behind the epochs (it counts the receiver clock steps it absorbed) and the carrier-phase
    updates of ``gnss.carrier`` (pipeline.carrier; None without)."""
    from insgnss_cli.gnss.spp_inputs import ISB_SYSTEMS
    from insgnss_cli.pipeline.carrier import carrier_setup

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
    obs, _, _ = selected_observations(trial, cfg, t0)
    systems, signals, _ = gnss_choice(trial, cfg)
    eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
    glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
    model = TcModel(layout, lever, settings)
    epochs = tc_loop_epochs(tc_epochs(obs, ep.columns, eph, signals, systems, glo, layout.isb_systems), ep["t"],
                            clock_at_tag, t_start, windows, model)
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
    carrier = None if g.carrier == "none" else carrier_setup(
        trial, cfg, layout, lever, carrier_observations(trial, cfg, t0), signals, ep["t"], clock_at_tag, t_start,
        windows, imu_dt_s)
    return epochs, clock0, model, carrier, {"tc_epochs": len(epochs), "mask_deg": g.elevation_mask_deg,
                            "sigma_zenith_m": g.sigma_zenith_m,
                            "isb_systems": [SYSTEM_NAMES[x] for x in layout.isb_systems],
                            "isb_initial_m": isb0, "isb_psd_m2_s": g.isb_psd_m2_s}
