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
* ``scenario.yaml`` — the scenario as run;
* with a ``base:`` block, a static base station seeing the same satellites through the same
  atmosphere (``simulate/atmosphere.py``) with its own clock, noise, multipath, slips and gaps:
  ``base.gps`` (GPSEPHEM, IONUTC and RANGE, the receiver's encoder), ``base.obs`` (RINEX 3.04, the
  receiver's writer), in ``trial.h5`` ``/base/obs``, ``/base/epochs`` (base.gps decoded as the
  rover's log is) and ``/base/position`` (source ``given``), in ``truth.h5`` ``/truth/base``.
  ``truth.h5`` ``/truth/slips`` lists every injected cycle slip of both receivers.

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
from pathlib import Path

import h5py
import numpy as np
import yaml

from insgnss_cli.convert import Sources, convert, decode_sources
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss.ephemeris import nominal_gps_ephemeris
from insgnss_cli.gnss.spp import SppConfig, has_fix, spp_batch
from insgnss_cli.schema import SYSTEMS, Group, make_group
from insgnss_cli.simulate import atmosphere as sim_atmosphere
from insgnss_cli.simulate import broadcast, constellations
from insgnss_cli.simulate import gnss as sim_gnss
from insgnss_cli.simulate import imu as sim_imu
from insgnss_cli.simulate import scenario as scenario_mod
from insgnss_cli.simulate.logs import (
    slip_warnings,
    write_adis,
    write_base_rinex,
    write_kf_gins,
    write_range_log,
    write_receiver_log,
    write_rinex,
    write_span_log,
    write_truth,
)
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.simulate.simulation import BaseStation, Simulation
from insgnss_cli.simulate.trajectory import Truth, from_motion_script, from_path
from insgnss_cli.store import input_record, write_groups, write_trial

DEG = math.pi / 180.0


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
    t_oe = 16.0 * round((t0 + t1) / 2.0 / 16.0)  # the reference orbit (simulate/broadcast.py)
    eph = nominal_gps_ephemeris(t_oe, sc.gnss.constellation.planes, sc.gnss.constellation.per_plane,
                                sc.gnss.constellation.seed)
    t_tags = _time_tags(t0, t1, sc.gnss.rate_hz)
    t_first = min(float(t_tags[0]), t0 + 1.0 / sc.base.rate_hz) if sc.base is not None else float(t_tags[0])
    # the orbits are those of the reference rows; the broadcast sets re-express them exactly (logged, used by SPP)
    eph_truth, glonass_eph = broadcast_tables(sc, eph, t0, t1, t_first)
    eph = broadcast.broadcast_sets(eph_truth, t_first, t1)
    err = sc.gnss.errors
    errors_model = _error_model(err, err)
    clock = _clock_model(sc.gnss.clock)
    alpha, beta = corr.KLOBUCHAR_DEFAULT_ALPHA, corr.KLOBUCHAR_DEFAULT_BETA
    atm = sim_atmosphere.from_config(err.atmosphere, sc.base is not None, float(truth.lat[0]), float(truth.lon[0]),
                                     t0, sc.seed)
    obs = sim_gnss.simulate_observations(
        eph_truth, t_tags, antenna_track(truth, np.asarray(sc.gnss.lever_arm_m)), rng, errors_model, clock,
        _visibility(sc, t0), _signals(sc), alpha, beta, glonass_eph=glonass_eph,
        isb_m={SYSTEMS[k]: v for k, v in sc.gnss.isb_m.items() if k in sc.gnss.systems} or None,
        atmosphere=atm, slips=_slips(sc.gnss.slips, t0), random_slips=_random_slips(sc.gnss.random_slips),
        aux_rng=np.random.default_rng([sc.seed, 7202]),
    )
    # BESTPOS/BESTVEL σ's as a receiver reports them: from the simulated code noise + multipath
    sigma_z = max(math.hypot(err.psr_sigma_m, err.multipath_sigma_m), 0.1)
    spp_cfg = SppConfig(sigma_zenith_m=sigma_z, sigma_doppler_zenith_m_s=max(err.doppler_sigma_m_s, 0.01))
    spp = spp_batch(obs.obs, obs.epochs, eph, alpha, beta, config=spp_cfg, glonass_eph=glonass_eph).columns
    base = simulate_base(sc, truth, eph_truth, glonass_eph, atm, alpha, beta) if sc.base is not None else None
    return Simulation(truth, dtheta, dvel, errors, eph, obs, spp, alpha, beta, glonass_eph, base, eph_truth)


def _error_model(rcv: scenario_mod.ReceiverErrorsCfg, world: scenario_mod.GnssErrorsCfg) -> sim_gnss.ErrorModel:
    """A receiver's error model: its own noise and multipath, the scenario's iono/tropo switches."""
    return sim_gnss.ErrorModel(iono=world.iono, tropo=world.tropo, psr_sigma_m=rcv.psr_sigma_m,
                               doppler_sigma_m_s=rcv.doppler_sigma_m_s, adr_sigma_cycles=rcv.adr_sigma_cycles,
                               multipath_sigma_m=rcv.multipath_sigma_m, multipath_tau_s=rcv.multipath_tau_s,
                               phase_multipath_alpha=rcv.phase_multipath_alpha,
                               reflector_height_m=rcv.reflector_height_m)


def _clock_model(c: scenario_mod.ClockCfg) -> sim_gnss.ClockModel:
    return sim_gnss.ClockModel(c.bias0_m, c.drift0_m_s, c.bias_noise_m_rt_s, c.drift_noise_m_s_rt_s, c.ms_steps)


def _time_tags(t0: float, t1: float, rate_hz: float) -> np.ndarray:
    """Receiver epochs every 1/rate after the trajectory's start, up to its end."""
    step = 1.0 / rate_hz
    t_tags = t0 + step * np.arange(1, int(math.floor((t1 - t0) / step + 1e-9)) + 1)
    return t_tags[t_tags <= t1 - 0.01]


def _slips(slips: list[scenario_mod.SlipCfg], t0: float) -> list[sim_gnss.Slip]:
    from insgnss_cli.gnss.signals import NOVATEL_TO_RINEX

    return [sim_gnss.Slip(t0 + s.t_s, SYSTEMS[s.system], s.prn,
                          NOVATEL_TO_RINEX.get((SYSTEMS[s.system], s.signal), s.signal).encode(), s.cycles,
                          s.parity_unknown_s) for s in slips]  # fmt: skip


def _random_slips(r: scenario_mod.RandomSlipsCfg) -> sim_gnss.RandomSlips:
    return sim_gnss.RandomSlips(r.rate_per_h, r.max_cycles, r.half_cycle_fraction, r.parity_unknown_s)


def base_position(b: scenario_mod.BaseCfg, truth: Truth) -> np.ndarray:
    """The base antenna's ECEF position (m) from its scenario block."""
    from insgnss_cli.nav import earth

    if b.ecef_m is not None:
        return np.asarray(b.ecef_m, dtype=float)
    if b.offset_enu_km is not None:  # in the tangent plane at the drive's first truth position
        C_l_e = earth.C_e_l(float(truth.lat[0]), float(truth.lon[0])).T
        return truth.r_e[0] + C_l_e @ (1e3 * np.asarray(b.offset_enu_km, dtype=float))
    return np.asarray(earth.geodetic_to_ecef(b.lat_deg * DEG, b.lon_deg * DEG, b.h_m), dtype=float).reshape(3)


def simulate_base(sc: Scenario, truth: Truth, eph: dict, glonass_eph: dict | None, atm, alpha, beta) -> BaseStation:
    """The base station's observations: the rover's satellites, ephemerides and atmosphere; its own
    clock, noise, multipath, mask, slips and random streams; epochs inside ``base.gaps`` removed (every
    satellite is re-acquired after a gap: new ambiguity, lock time from 0)."""
    b = sc.base
    t0, t1 = float(truth.t[0]), float(truth.t[-1])
    r_b = base_position(b, truth)

    def antenna_at(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.tile(r_b, (len(t), 1)), np.zeros((len(t), 3))

    vis = sim_gnss.Visibility(mask_rad=b.mask_deg * DEG, outages=tuple((t0 + g0, t0 + g1) for g0, g1 in b.gaps))
    g = sim_gnss.simulate_observations(
        eph, _time_tags(t0, t1, b.rate_hz), antenna_at, np.random.default_rng([sc.seed, 7203]),
        _error_model(b.errors, sc.gnss.errors), _clock_model(b.clock), vis, _signals(sc), alpha, beta,
        glonass_eph=glonass_eph, isb_m={SYSTEMS[k]: v for k, v in b.isb_m.items() if k in sc.gnss.systems} or None,
        atmosphere=atm, slips=_slips(b.slips, t0), random_slips=_random_slips(b.random_slips),
        aux_rng=np.random.default_rng([sc.seed, 7204]),
    )
    in_gap = np.zeros(len(g.epochs["t"]), dtype=bool)
    for g0, g1 in vis.outages:
        in_gap |= (g.t_true >= g0) & (g.t_true < g1)
    return BaseStation(r_b, drop_epochs(g, in_gap))


def drop_epochs(g: sim_gnss.SimulatedGnss, drop: np.ndarray) -> sim_gnss.SimulatedGnss:
    """The observations without the epochs ``drop`` (no data at all there, as a receiver that logged nothing)."""
    keep_ep = np.flatnonzero(~drop)
    new_index = np.full(len(drop), -1, dtype=np.int64)
    new_index[keep_ep] = np.arange(len(keep_ep))
    rows = ~drop[g.obs["epoch"]]
    obs = {k: v[rows] for k, v in g.obs.items()}
    obs["epoch"] = new_index[obs["epoch"]].astype(g.obs["epoch"].dtype)
    counts = g.epochs["count"][keep_ep]
    epochs = {"t": g.epochs["t"][keep_ep], "offset": np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64),
              "count": counts}
    return sim_gnss.SimulatedGnss(obs, epochs, g.clock_bias_m[keep_ep], g.clock_drift_m_s[keep_ep], g.t_true[keep_ep],
                                  {k: v[rows] for k, v in g.extras.items()}, g.slips, g.slips_not_injected)


def _signals(sc: Scenario):
    """The signals argument of the observation model (the former GPS tuple when GPS only)."""
    if list(sc.gnss.systems) == ["GPS"]:
        return sc.gnss.signal_codes()
    return sc.gnss.signals_by_code()


_SYSTEM_SEEDS = {"GALILEO": 2, "BEIDOU": 4, "GLONASS": 3}


def broadcast_tables(sc: Scenario, gps_eph: dict[str, np.ndarray], t0: float, t1: float,
                     t_first: float | None = None) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray] | None]:
    """The reference Keplerian rows of the scenario's systems, one per satellite with t_oe in the middle of
    the trajectory [t0, t1] (GPS rows first, unchanged when GPS only; the orbits of the simulation,
    ``simulate/broadcast.py`` issues the broadcast sets from them), and the GLONASS table serving the
    epochs from ``t_first`` (default t0) to t1 (None without GLONASS); see ``simulate/constellations.py``."""
    t_first = t0 if t_first is None else t_first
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
        tables.append(broadcast.make_geo_exact(
            constellations.beidou_ephemeris(t_mid, c.planes, c.per_plane, c.phasing, c.igso, c.geo, seed)))
    if tables:
        eph = constellations.concat_tables(tables)
    else:
        eph = {k: v[:0] for k, v in gps_eph.items()}
    geph = None
    if "GLONASS" in systems:
        c, seed = cfg("GLONASS")
        geph = constellations.glonass_ephemeris(t0, t1, c.planes, c.per_plane, c.phasing, seed, t_first=t_first)
    return eph, geph


def add_base_to_trial(trial: Path, base_log: Path, base: BaseStation) -> None:
    """``/base/obs``, ``/base/epochs`` (``base.gps`` decoded as ``convert`` decodes the rover's log) and
    ``/base/position`` (the simulated, known position: source ``given``, σ 0) appended to ``trial``."""
    import json

    res = decode_sources(Sources(novatel=[base_log]))
    groups = {f"base/{k}": Group(f"base/{k}", dict(res.groups[f"gnss/{k}"].columns),
                                 dict(res.groups[f"gnss/{k}"].attrs)) for k in ("obs", "epochs")}
    groups["base/position"] = make_group("base/position", {"source": "given"}, r_e=base.r_e[None, :],
                                         sigma_m=np.zeros(1))
    with h5py.File(trial, "a") as f:
        write_groups(f, groups)
        inputs = json.loads(f.attrs["inputs"])
        f.attrs["inputs"] = json.dumps([*inputs, input_record(base_log)], sort_keys=True)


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
        if sim.base is not None:
            counts["base.gps"] = write_range_log(tmp / "base.gps", sim.base.gnss, sim)
            if sc.outputs.rinex:
                counts["base.obs"] = write_base_rinex(tmp / "base.obs", sim, sc)
        if sc.outputs.trial:
            src = Sources(novatel=[tmp / "receiver.gps", tmp / "span.gps"],
                          adis=tmp / "imu.adis" if sc.outputs.adis else None)
            if list(sc.gnss.systems) == ["GPS"]:
                convert(src, tmp / "trial.h5")
            else:
                write_multi_trial(tmp / "trial.h5", src, sim)
            if sim.base is not None:
                add_base_to_trial(tmp / "trial.h5", tmp / "base.gps", sim.base)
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
               "spp_fixes": int(has_fix(sim.spp["status"]).sum()), "messages": counts,
               "warnings": slip_warnings(sim, float(sim.truth.t[0]))}  # fmt: skip
    summary["slips"] = {"rover": len(sim.gnss.slips["t"])}
    if sim.base is not None:
        from insgnss_cli.nav import earth

        summary["slips"]["base"] = len(sim.base.gnss.slips["t"])
        summary["base"] = {"epochs": len(sim.base.gnss.epochs["t"]),
                           "baseline_km": float(np.linalg.norm(sim.base.r_e - sim.truth.r_e[0]) / 1e3),
                           "lat_lon_h": [float(v) for v in np.ravel(earth.ecef_to_geodetic(sim.base.r_e[None]))]}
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

