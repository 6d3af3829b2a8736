"""``insgnss simulate``: a scenario → real-format logs, truth and a trial, all with known truth.

Writes into the output folder:

* ``receiver.gps`` — the standalone GNSS receiver: GPSEPHEM, IONUTC, RANGE per epoch, and
  BESTPOS/BESTVEL computed by this project's SPP from the simulated observations;
* ``span.gps`` — the reference unit: INSPVAX from the truth (plus RAWIMUSX when enabled);
* ``imu.adis`` — the IMU under test as ADIS16488 raw frames (docs/adis16488-frames.md);
* ``truth.h5`` — trajectory, IMU errors and receiver clock at full rate;
* ``receiver.obs`` / ``receiver.nav`` — the same receiver as RINEX 3.04 observation and mixed
  navigation files (``outputs.rinex``, default on): every system's observations, Keplerian
  ephemerides (GPS, Galileo, BeiDou), GLONASS state vectors and the Klobuchar parameters;
* ``kf_gins_imu.txt``, ``kf_gins_gnss.txt``, ``kf_gins_truth.nav`` — the IMU, the SPP fixes and the
  truth in KF-GINS's text formats (``outputs.kf_gins``, default off);
* ``trial.h5`` — the logs above converted by the same code path as ``insgnss convert``;
* ``scenario.yaml`` — the scenario as run.

Other systems than GPS (``gnss.systems``): RANGE carries their observations (channel-status
system and signal bits, GLONASS PRN = slot + 37 and frequency number + 7 as OEM7 logs them), but
the NovAtel log carries only GPS ephemerides (GPSEPHEM: this project's NovAtel decoder reads no
GALEPHEMERIS/BDSEPHEMERIS/GLOEPHEMERIS), so ``trial.h5`` gets the Galileo/BeiDou rows of
``gnss/ephemeris`` and the ``gnss/glonass_ephemeris`` table directly from the simulation (the
decode report says so under ``simulated_ephemerides``), and ``receiver.nav`` carries them all.

The folder is built under a temporary name and renamed when complete.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import yaml

from insgnss_cli import __version__
from insgnss_cli.convert import Sources, convert, decode_sources
from insgnss_cli.decode import adis
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss.ephemeris import nominal_gps_ephemeris
from insgnss_cli.gnss.spp import SppConfig, has_fix, spp_batch
from insgnss_cli.schema import SYSTEMS, Group, make_group
from insgnss_cli.simulate import constellations
from insgnss_cli.simulate import gnss as sim_gnss
from insgnss_cli.simulate import imu as sim_imu
from insgnss_cli.simulate import scenario as scenario_mod
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.simulate.trajectory import Truth, from_motion_script, from_path
from insgnss_cli.simulate.writers import NovatelWriter
from insgnss_cli.store import input_record, write_groups, write_trial

DEG = math.pi / 180.0


@dataclass
class Simulation:
    truth: Truth
    dtheta_b: np.ndarray
    dvel_b: np.ndarray
    imu_errors: sim_imu.ImuErrors
    eph: dict[str, np.ndarray]
    gnss: sim_gnss.SimulatedGnss
    spp: dict[str, np.ndarray]
    alpha: np.ndarray
    beta: np.ndarray
    glonass_eph: dict[str, np.ndarray] | None = None  # gnss/glonass_ephemeris columns (GLONASS simulated)


def truth_for(sc: Scenario, base_dir: Path) -> Truth:
    """Truth trajectory of a scenario at the IMU rate."""
    t0 = sc.start.gps_week * 604800.0 + sc.start.sow_s
    if sc.motion is not None:
        start = {"lat_deg": sc.start.lat_deg, "lon_deg": sc.start.lon_deg, "h_m": sc.start.h_m,
                 "heading_deg": sc.start.heading_deg, "t0_s": t0}  # fmt: skip
        return from_motion_script(sc.motion, start, sc.imu.rate_hz)
    from insgnss_cli.decode import text

    path = sc.path.file if sc.path.file.is_absolute() else base_dir / sc.path.file
    ref, _ = text.read_reference_text(path, sc.path.format)
    return from_path(ref["t"], ref["lat"], ref["lon"], ref["h"], sc.imu.rate_hz, sc.path.sigma_m,
                     heading_deg=sc.start.heading_deg)


def antenna_track(truth: Truth, lever_b: np.ndarray):
    """``antenna_at(t) -> (r_e, v_e)`` of the antenna at ``lever_b`` in the body frame (eqs 4.1–4.2).

    Position: the IMU-point truth plus C_b_e·l, Hermite-interpolated between samples with the
    antenna velocity, which is the central difference of the antenna positions.
    """
    r_ant = truth.r_e + np.einsum("nij,j->ni", truth.C_b_e, lever_b)
    v_ant = np.gradient(r_ant, truth.t, axis=0, edge_order=2)

    def antenna_at(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(truth.t, t) - 1, 0, len(truth.t) - 2)
        h = truth.t[k + 1] - truth.t[k]
        s = ((t - truth.t[k]) / h)[:, None]
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        r = h00 * r_ant[k] + h10 * h[:, None] * v_ant[k] + h01 * r_ant[k + 1] + h11 * h[:, None] * v_ant[k + 1]
        v = (1 - s) * v_ant[k] + s * v_ant[k + 1]
        return r, v

    return antenna_at


def _visibility(sc: Scenario, t0: float) -> sim_gnss.Visibility:
    g = sc.gnss
    return sim_gnss.Visibility(
        mask_rad=g.mask_deg * DEG,
        azimuth_masks=tuple((m.az_from_deg * DEG, m.az_to_deg * DEG, m.el_max_deg * DEG) for m in g.azimuth_masks),
        canyons=tuple((t0 + c.start_s, t0 + c.end_s, c.max_sats) for c in g.canyons if c.max_sats is not None),
        canyon_masks=tuple((t0 + c.start_s, t0 + c.end_s, c.mask_deg * DEG) for c in g.canyons
                           if c.mask_deg is not None),
        outages=tuple((t0 + a, t0 + b) for a, b in g.outages),
    )


def simulate(sc: Scenario, base_dir: Path = Path(".")) -> Simulation:
    """Run the scenario in memory: truth, IMU increments, GNSS observations and their SPP."""
    rng = np.random.default_rng(sc.seed)
    truth = truth_for(sc, base_dir)
    model = sim_imu.preset(sc.imu.preset)
    if sc.imu.errors:
        merged = {s: {**sim_imu.PRESETS[sc.imu.preset].get(s, {}), **sc.imu.errors.get(s, {})}
                  for s in ("gyro", "accel")}  # fmt: skip
        model = sim_imu.model_from_human(merged)
    dtheta, dvel, errors = sim_imu.simulate_imu(truth, model, rng)

    t0, t1 = float(truth.t[0]), float(truth.t[-1])
    span_h = (t1 - t0) / 3600.0
    t_oe = 16.0 * round((t0 + t1) / 2.0 / 16.0)
    fit_h = max(4.0, 2.0 * math.ceil(span_h))
    eph = nominal_gps_ephemeris(t_oe, sc.gnss.constellation.planes, sc.gnss.constellation.per_plane,
                                sc.gnss.constellation.seed, fit_interval_h=fit_h)
    eph, glonass_eph = broadcast_tables(sc, eph, t0, t1, fit_h)
    err = sc.gnss.errors
    errors_model = sim_gnss.ErrorModel(iono=err.iono, tropo=err.tropo, psr_sigma_m=err.psr_sigma_m,
                                       doppler_sigma_m_s=err.doppler_sigma_m_s, adr_sigma_cycles=err.adr_sigma_cycles,
                                       multipath_sigma_m=err.multipath_sigma_m, multipath_tau_s=err.multipath_tau_s)
    c = sc.gnss.clock
    clock = sim_gnss.ClockModel(c.bias0_m, c.drift0_m_s, c.bias_noise_m_rt_s, c.drift_noise_m_s_rt_s, c.ms_steps)
    step = 1.0 / sc.gnss.rate_hz
    t_tags = t0 + step * np.arange(1, int(math.floor((t1 - t0) / step + 1e-9)) + 1)
    t_tags = t_tags[t_tags <= t1 - 0.01]
    alpha, beta = corr.KLOBUCHAR_DEFAULT_ALPHA, corr.KLOBUCHAR_DEFAULT_BETA
    obs = sim_gnss.simulate_observations(
        eph, t_tags, antenna_track(truth, np.asarray(sc.gnss.lever_arm_m)), rng, errors_model, clock,
        _visibility(sc, t0), _signals(sc), alpha, beta, glonass_eph=glonass_eph,
        isb_m={SYSTEMS[k]: v for k, v in sc.gnss.isb_m.items() if k in sc.gnss.systems} or None,
    )
    # BESTPOS/BESTVEL σ's as a receiver reports them: from the simulated code noise + multipath
    sigma_z = max(math.hypot(err.psr_sigma_m, err.multipath_sigma_m), 0.1)
    spp_cfg = SppConfig(sigma_zenith_m=sigma_z, sigma_doppler_zenith_m_s=max(err.doppler_sigma_m_s, 0.01))
    spp = spp_batch(obs.obs, obs.epochs, eph, alpha, beta, config=spp_cfg, glonass_eph=glonass_eph).columns
    return Simulation(truth, dtheta, dvel, errors, eph, obs, spp, alpha, beta, glonass_eph)


def _signals(sc: Scenario):
    """The signals argument of the observation model (the former GPS tuple when GPS only)."""
    if list(sc.gnss.systems) == ["GPS"]:
        return sc.gnss.signal_codes()
    return sc.gnss.signals_by_code()


_SYSTEM_SEEDS = {"GALILEO": 2, "BEIDOU": 4, "GLONASS": 3}


def broadcast_tables(sc: Scenario, gps_eph: dict[str, np.ndarray], t0: float, t1: float, fit_h: float = 4.0
                     ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
    """The Keplerian table of the scenario's systems (GPS rows first, unchanged when GPS only) and
    the GLONASS table (None without GLONASS); see ``simulate/constellations.py``."""
    systems = sc.gnss.systems
    t_mid = (t0 + t1) / 2.0

    def cfg(name: str):
        c = sc.gnss.constellations.get(name) or scenario_mod.SystemConstellationCfg()
        return c, (c.seed if c.seed is not None else _SYSTEM_SEEDS[name])

    tables = [gps_eph] if "GPS" in systems else []
    if "GALILEO" in systems:
        c, seed = cfg("GALILEO")
        tables.append(constellations.galileo_ephemeris(t_mid, c.planes, c.per_plane, c.phasing, seed))
    if "BEIDOU" in systems:
        c, seed = cfg("BEIDOU")
        tables.append(constellations.beidou_ephemeris(t_mid, c.planes, c.per_plane, c.phasing, c.igso, c.geo, seed))
    for t in tables[1:] if "GPS" in systems else tables:
        t["fit_interval_h"] = np.full(len(t["prn"]), fit_h)
    if tables:
        eph = constellations.concat_tables(tables)
    else:
        eph = {k: v[:0] for k, v in gps_eph.items()}
    geph = None
    if "GLONASS" in systems:
        c, seed = cfg("GLONASS")
        geph = constellations.glonass_ephemeris(t0, t1, c.planes, c.per_plane, c.phasing, seed)
    return eph, geph


def write_receiver_log(path: Path, sim: Simulation) -> dict[str, int]:
    """GPSEPHEM + IONUTC once, then RANGE and (where SPP has a fix) BESTPOS/BESTVEL per epoch."""
    o, ep = sim.gnss.obs, sim.gnss.epochs
    with open(path, "wb") as f:
        w = NovatelWriter(f)
        t_first = float(ep["t"][0]) - 0.5
        eph = sim.eph
        for i in np.flatnonzero(np.asarray(eph["system"]) == SYSTEMS["GPS"]):  # GPSEPHEM: GPS only
            w.gpsephem(t_first, {k: v[i] for k, v in eph.items()})
        w.ionutc(t_first, list(sim.alpha), list(sim.beta), int(t_first // 604800))
        fix = has_fix(sim.spp["status"])
        # OEM7 RANGE: GLONASS PRN = slot + 37 and frequency channel k + 7 (0 for the other systems)
        glo = np.asarray(o["system"]) == SYSTEMS["GLONASS"]
        glo_prn = np.where(glo, 37, 0)
        glo_freq = np.where(glo, np.asarray(o.get("glo_freq", np.zeros(len(glo)))).astype(np.int64) + 7, 0)
        for e, t in enumerate(ep["t"]):
            lo, n = int(ep["offset"][e]), int(ep["count"][e])
            rows = [(int(o["prn"][i]) + glo_prn[i], int(glo_freq[i]), o["psr"][i], o["psr_std"][i], o["adr"][i],
                     o["adr_std"][i], o["doppler"][i], o["cn0"][i], o["locktime"][i], int(o["status"][i]))
                    for i in range(lo, lo + n)]  # fmt: skip
            w.range(float(t), rows)
            if fix[e]:
                s = sim.spp
                w.bestpos(float(t), s["lat"][e], s["lon"][e], s["h"][e], s["sigma_enu"][e], int(s["n_used"][e]))
                if np.all(np.isfinite(s["v_enu"][e])):
                    w.bestvel(float(t), s["v_enu"][e])
        return dict(w.counts)


def write_span_log(path: Path, sim: Simulation, sc: Scenario) -> dict[str, int]:
    """INSPVAX from the truth at the reference rate; RAWIMUSX of the IMU when enabled."""
    tr = sim.truth
    every = max(1, round(sc.imu.rate_hz / sc.reference.rate_hz))
    r = sc.reference
    with open(path, "wb") as f:
        w = NovatelWriter(f)
        if sc.outputs.rawimusx:
            w.rawimusx(tr.t, sim.dtheta_b, sim.dvel_b, imu_type=31)
        for k in range(0, len(tr.t), every):
            w.inspvax(float(tr.t[k]), tr.lat[k], tr.lon[k], tr.h[k], tr.v_enu[k], tr.roll[k], tr.pitch[k],
                      tr.heading[k], (r.sigma_pos_m,) * 3, (r.sigma_vel_m_s,) * 3, (r.sigma_att_deg * DEG,) * 3)
        return dict(w.counts)


def write_adis(path: Path, sim: Simulation, sc: Scenario) -> None:
    t = sim.truth.t
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))[:, None]
    adis.write_adis_frames(path, t, sim.dtheta_b, sim.dvel_b, sim.dtheta_b / dt, sim.dvel_b / dt,
                           np.full(len(t), sc.imu.temperature_c), week=int(t[0] // 604800))


def write_kf_gins(folder: Path, sim: Simulation, sc: Scenario) -> None:
    """The IMU, the receiver's SPP fixes and the truth (at the reference rate) in KF-GINS text."""
    from insgnss_cli.simulate import kf_gins_writer as kf

    tr, s = sim.truth, sim.spp
    kf.write_kf_gins_imu(folder / "kf_gins_imu.txt", tr.t, sim.dtheta_b, sim.dvel_b)
    fix = has_fix(s["status"])
    kf.write_kf_gins_gnss(folder / "kf_gins_gnss.txt", np.asarray(sim.gnss.epochs["t"])[fix], s["lat"][fix],
                          s["lon"][fix], s["h"][fix], s["sigma_enu"][fix])
    k = slice(None, None, max(1, round(sc.imu.rate_hz / sc.reference.rate_hz)))
    kf.write_kf_gins_nav(folder / "kf_gins_truth.nav", tr.t[k], tr.lat[k], tr.lon[k], tr.h[k], tr.v_enu[k],
                         tr.roll[k], tr.pitch[k], tr.heading[k])


def write_truth(path: Path, sim: Simulation, sc: Scenario) -> None:
    tr, e = sim.truth, sim.imu_errors
    groups = {
        "truth": Group("truth", {"t": tr.t, "lat": tr.lat, "lon": tr.lon, "h": tr.h, "v_enu": tr.v_enu,
                                 "roll": tr.roll, "pitch": tr.pitch, "heading": tr.heading, "r_e": tr.r_e,
                                 "v_e": tr.v_e, "q_b_e": tr.q_b_e},
                       {"_units": {"t": "s GPS", "lat": "rad", "lon": "rad", "h": "m", "v_enu": "m/s", "roll": "rad",
                                   "pitch": "rad", "heading": "rad", "r_e": "m", "v_e": "m/s", "q_b_e": "1"}}),
        "truth/imu_errors": Group("truth/imu_errors", {
            "gyro_bias": e.gyro.bias, "accel_bias": e.accel.bias, "gyro_turn_on_bias": e.gyro.turn_on_bias,
            "accel_turn_on_bias": e.accel.turn_on_bias, "gyro_scale_factor": e.gyro.scale_factor,
            "accel_scale_factor": e.accel.scale_factor, "gyro_misalignment": e.gyro.misalignment,
            "accel_misalignment": e.accel.misalignment},
            {"_units": {"gyro_bias": "rad/s", "accel_bias": "m/s^2", "gyro_turn_on_bias": "rad/s",
                        "accel_turn_on_bias": "m/s^2", "gyro_scale_factor": "1", "accel_scale_factor": "1",
                        "gyro_misalignment": "rad", "accel_misalignment": "rad"}}),
        "truth/gnss": Group("truth/gnss", {"t_tag": sim.gnss.epochs["t"], "t_true": sim.gnss.t_true,
                                           "clock_bias_m": sim.gnss.clock_bias_m,
                                           "clock_drift_m_s": sim.gnss.clock_drift_m_s},
                            {"_units": {"t_tag": "s receiver time", "t_true": "s GPS", "clock_bias_m": "m",
                                        "clock_drift_m_s": "m/s"}}),
    }  # fmt: skip
    with h5py.File(path, "w") as f:
        f.attrs["kind"] = "truth"
        f.attrs["created_by"] = f"insgnss {__version__}"
        f.attrs["scenario"] = yaml.safe_dump(sc.model_dump(mode="json"), sort_keys=False)
        write_groups(f, groups)


def run_scenario(sc: Scenario, out_dir: Path, base_dir: Path = Path(".")) -> dict:
    """Simulate and write every output into ``out_dir`` (built under a temporary name)."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    tmp.chmod(0o755)
    try:
        sim = simulate(sc, base_dir)
        counts = {"receiver.gps": write_receiver_log(tmp / "receiver.gps", sim),
                  "span.gps": write_span_log(tmp / "span.gps", sim, sc)}  # fmt: skip
        if sc.outputs.adis:
            write_adis(tmp / "imu.adis", sim, sc)
        write_truth(tmp / "truth.h5", sim, sc)
        (tmp / "scenario.yaml").write_text(yaml.safe_dump(sc.model_dump(mode="json"), sort_keys=False))
        if sc.outputs.rinex:
            counts["receiver.obs"], counts["receiver.nav"] = write_rinex(tmp / "receiver.obs", tmp / "receiver.nav",
                                                                         sim, sc)
        if sc.outputs.kf_gins:
            write_kf_gins(tmp, sim, sc)
        if sc.outputs.trial:
            src = Sources(novatel=[tmp / "receiver.gps", tmp / "span.gps"],
                          adis=tmp / "imu.adis" if sc.outputs.adis else None)
            if list(sc.gnss.systems) == ["GPS"]:
                convert(src, tmp / "trial.h5")
            else:
                write_multi_trial(tmp / "trial.h5", src, sim)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        os.replace(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    o, n_ep = sim.gnss.obs, len(sim.gnss.epochs["t"])
    n_sats = satellites_per_epoch(o, n_ep)
    summary = {"duration_s": float(sim.truth.t[-1] - sim.truth.t[0]), "imu_samples": len(sim.truth.t),
               "gnss_epochs": n_ep, "sats_min": int(n_sats.min()), "sats_max": int(n_sats.max()),
               "spp_fixes": int(has_fix(sim.spp["status"]).sum()), "messages": counts}  # fmt: skip
    if list(sc.gnss.systems) != ["GPS"]:
        summary["sats_mean"] = float(n_sats.mean())
        summary["per_system"] = {}
        for name in sc.gnss.systems:
            k = satellites_per_epoch(o, n_ep, SYSTEMS[name])
            summary["per_system"][name] = {"sats_min": int(k.min()), "sats_max": int(k.max()),
                                           "sats_mean": round(float(k.mean()), 2)}
    return summary


def satellites_per_epoch(obs: dict[str, np.ndarray], n_epochs: int, system: int | None = None) -> np.ndarray:
    """Satellites (not signals) tracked per epoch, of one system or all."""
    sel = np.ones(len(obs["prn"]), bool) if system is None else np.asarray(obs["system"]) == system
    key = np.unique(np.stack((obs["epoch"][sel], obs["system"][sel].astype(np.int64), obs["prn"][sel]), axis=1),
                    axis=0)
    return np.bincount(key[:, 0], minlength=n_epochs) if len(key) else np.zeros(n_epochs, dtype=np.int64)


def write_rinex(obs_path: Path, nav_path: Path, sim: Simulation, sc: Scenario) -> tuple[dict, dict]:
    """``receiver.obs`` (RINEX 3.04 observations of every system) and ``receiver.nav`` (mixed navigation:
    the Keplerian table, the GLONASS table and the Klobuchar parameters)."""
    from insgnss_cli.encode.rinex import write_rinex_nav, write_rinex_obs

    tr = sim.truth
    r0 = tr.r_e[0] + tr.C_b_e[0] @ np.asarray(sc.gnss.lever_arm_m)
    header = {"marker_name": "SIMULATED", "receiver_type": "INSGNSS SIMULATOR", "antenna_type": "SIMULATED",
              "approx_position_xyz_m": tuple(float(v) for v in r0), "interval_s": 1.0 / sc.gnss.rate_hz,
              "comments": [f"insgnss simulate, seed {sc.seed}, systems {' '.join(sc.gnss.systems)}",
                           "psr/phase/Doppler/C/N0 of the simulated receiver; truth in truth.h5"]}  # fmt: skip
    o = dict(sim.gnss.obs)
    if "glo_freq" not in o:
        o["glo_freq"] = np.zeros(len(o["prn"]), dtype=np.int8)
    obs_counts = write_rinex_obs(obs_path, o, sim.gnss.epochs, header)
    nav_counts = write_rinex_nav(nav_path, sim.eph if len(sim.eph["prn"]) else None, sim.glonass_eph,
                                 {"alpha": list(sim.alpha), "beta": list(sim.beta)})
    return obs_counts, nav_counts


def trial_ephemeris_groups(decoded: dict[str, Group], sim: Simulation) -> dict[str, Group]:
    """``gnss/ephemeris`` (the GPS rows as GPSEPHEM decodes them + the simulation's Galileo/BeiDou rows)
    and ``gnss/glonass_ephemeris`` (the simulation's table)."""
    from insgnss_cli.schema import GROUPS, NAV_SOURCES

    eph = sim.eph
    other = np.flatnonzero(np.asarray(eph["system"]) != SYSTEMS["GPS"])
    out: dict[str, Group] = {}
    spec = GROUPS["gnss/ephemeris"]
    parts = []
    if "gnss/ephemeris" in decoded and len(decoded["gnss/ephemeris"]):
        g = dict(decoded["gnss/ephemeris"].columns)
        n = len(g["prn"])
        g.setdefault("tgd2", np.full(n, np.nan))
        g.setdefault("nav_source", np.full(n, NAV_SOURCES["LNAV"]))
        parts.append(g)
    if len(other):
        parts.append({k: np.asarray(eph[k])[other] for k in spec if k in eph})
    if parts:
        keys = [k for k in spec if all(k in p for p in parts)]
        cols = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in keys}
        attrs = dict(decoded["gnss/ephemeris"].attrs) if "gnss/ephemeris" in decoded else {}
        out["gnss/ephemeris"] = make_group("gnss/ephemeris", attrs, **cols)
    if sim.glonass_eph is not None:
        out["gnss/glonass_ephemeris"] = make_group("gnss/glonass_ephemeris", {"source": "insgnss simulate"},
                                                   **sim.glonass_eph)
    return out


def write_multi_trial(path: Path, src: Sources, sim: Simulation) -> None:
    """trial.h5 of a multi-system scenario: the logs decoded as ``convert`` does, plus the ephemerides
    NovAtel logs cannot carry here (Galileo/BeiDou Keplerian rows, the GLONASS table)."""
    res = decode_sources(src)
    groups = dict(res.groups)
    groups.update(trial_ephemeris_groups(groups, sim))
    report = dict(res.report)
    n_other = int(np.count_nonzero(np.asarray(sim.eph["system"]) != SYSTEMS["GPS"]))
    n_glo = 0 if sim.glonass_eph is None else len(sim.glonass_eph["prn"])
    report["simulated_ephemerides"] = (
        f"{n_other} Galileo/BeiDou rows of /gnss/ephemeris and {n_glo} rows of /gnss/glonass_ephemeris written "
        "by insgnss simulate directly (GPSEPHEM carries GPS only; receiver.nav holds them all)")
    write_trial(path, groups, report, [input_record(p) for p in src.files() if Path(p).is_file()])

