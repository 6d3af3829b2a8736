"""The simulated receivers' files: NovAtel logs (RANGE, GPSEPHEM, IONUTC, BESTPOS/BESTVEL, INSPVAX),
ADIS16488 frames, RINEX 3.04 observation and navigation files, KF-GINS text, and ``truth.h5``."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np
import yaml

from insgnss_cli import __version__
from insgnss_cli.decode import adis
from insgnss_cli.gnss.spp import has_fix
from insgnss_cli.schema import SYSTEM_NAMES, SYSTEMS, Group
from insgnss_cli.simulate import gnss as sim_gnss
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.simulate.simulation import Simulation
from insgnss_cli.simulate.writers import NovatelWriter
from insgnss_cli.store import write_groups

DEG = math.pi / 180.0


def write_receiver_log(path: Path, sim: Simulation) -> dict[str, int]:
    """The rover's log: see :func:`write_range_log`, with BESTPOS/BESTVEL where the SPP has a fix."""
    return write_range_log(path, sim.gnss, sim, sim.spp)


def write_range_log(path: Path, g: sim_gnss.SimulatedGnss, sim: Simulation, spp: dict | None = None
                    ) -> dict[str, int]:
    """GPSEPHEM + IONUTC once, then RANGE and (where ``spp`` has a fix) BESTPOS/BESTVEL per epoch."""
    o, ep = g.obs, g.epochs
    with open(path, "wb") as f:
        w = NovatelWriter(f)
        t_first = float(ep["t"][0]) - 0.5
        eph = sim.eph
        gps = np.flatnonzero(np.asarray(eph["system"]) == SYSTEMS["GPS"])  # GPSEPHEM: GPS only
        gps = gps[np.argsort(np.asarray(eph["t_oe"])[gps], kind="stable")]
        t_oe = np.asarray(eph["t_oe"])[gps]

        def ephemerides_until(t: float, done: int) -> int:
            """GPSEPHEM of the sets issued by t (at t_first: every set already valid), as a receiver logs them."""
            upto = int(np.searchsorted(t_oe, t, side="right"))
            for i in gps[done:upto]:
                w.gpsephem(max(t, t_first), {k: v[i] for k, v in eph.items()})
            return max(upto, done)

        written = ephemerides_until(t_first, 0)
        w.ionutc(t_first, list(sim.alpha), list(sim.beta), int(t_first // 604800))
        fix = has_fix(spp["status"]) if spp is not None else np.zeros(len(ep["t"]), dtype=bool)
        # OEM7 RANGE: GLONASS PRN = slot + 37 and frequency channel k + 7 (0 for the other systems)
        glo = np.asarray(o["system"]) == SYSTEMS["GLONASS"]
        glo_prn = np.where(glo, 37, 0)
        glo_freq = np.where(glo, np.asarray(o.get("glo_freq", np.zeros(len(glo)))).astype(np.int64) + 7, 0)
        for e, t in enumerate(ep["t"]):
            written = ephemerides_until(float(t) - 0.5, written)
            lo, n = int(ep["offset"][e]), int(ep["count"][e])
            rows = [(int(o["prn"][i]) + glo_prn[i], int(glo_freq[i]), o["psr"][i], o["psr_std"][i], o["adr"][i],
                     o["adr_std"][i], o["doppler"][i], o["cn0"][i], o["locktime"][i], int(o["status"][i]))
                    for i in range(lo, lo + n)]  # fmt: skip
            w.range(float(t), rows)
            if fix[e]:
                s = spp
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
    groups["truth/slips"] = _slip_group(sim)
    if sim.base is not None:
        from insgnss_cli.nav import earth

        b = sim.base
        lat, lon, h = earth.ecef_to_geodetic(b.r_e[None, :])
        groups["truth/base_position"] = Group("truth/base_position", {
            "r_e": b.r_e[None, :], "lat": np.atleast_1d(lat), "lon": np.atleast_1d(lon), "h": np.atleast_1d(h)},
            {"_units": {"r_e": "m", "lat": "rad", "lon": "rad", "h": "m"}})
        groups["truth/base"] = Group("truth/base", {
            "t_tag": b.gnss.epochs["t"], "t_true": b.gnss.t_true, "clock_bias_m": b.gnss.clock_bias_m,
            "clock_drift_m_s": b.gnss.clock_drift_m_s},
            {"_units": {"t_tag": "s receiver time", "t_true": "s GPS", "clock_bias_m": "m", "clock_drift_m_s": "m/s"}})
    with h5py.File(path, "w") as f:
        f.attrs["kind"] = "truth"
        f.attrs["created_by"] = f"insgnss {__version__}"
        f.attrs["scenario"] = yaml.safe_dump(sc.model_dump(mode="json"), sort_keys=False)
        write_groups(f, groups)


def _slip_group(sim: Simulation) -> Group:
    """Every injected slip of the rover and the base (``simulate.gnss.SLIP_COLUMNS`` + receiver)."""
    parts = [(b"rover", sim.gnss.slips)] + ([(b"base", sim.base.gnss.slips)] if sim.base is not None else [])
    cols = {k: np.concatenate([np.asarray(p[k]) for _, p in parts]) for k in sim_gnss.SLIP_COLUMNS}
    cols["receiver"] = np.concatenate([np.full(len(p["t"]), name, dtype="S5") for name, p in parts])
    cols["system"] = cols["system"].astype(np.uint8)
    cols["prn"] = cols["prn"].astype(np.uint16)
    cols["signal"] = cols["signal"].astype("S8")
    cols["half_cycle"] = cols["half_cycle"].astype(bool)
    units = {"t": "s receiver time tag of the slip epoch", "system": "code (schema.SYSTEMS)", "prn": "PRN or slot",
             "signal": "RINEX 3 code", "cycles": "cycles of L (= -ADR); half-integer: half-cycle slip",
             "half_cycle": "bool", "t_parity_known": "s time tag from which the receiver added the half cycle "
             "(L +0.5; NaN: not in the data)", "receiver": "rover | base"}  # fmt: skip
    return Group("truth/slips", cols, {"_units": units})


def slip_warnings(sim: Simulation, t0: float) -> list[str]:
    """A line per requested slip that could not be injected (satellite not tracked after its time)."""
    out = []
    for name, g in (("gnss", sim.gnss), ("base", sim.base.gnss if sim.base is not None else None)):
        for s in (g.slips_not_injected if g is not None else []):
            out.append(f"{name}.slips: {SYSTEM_NAMES[s.system]} {s.prn} {s.signal.decode()} at t_s = "
                       f"{s.t_tag - t0:g}: not tracked then (or only at a new lock); slip not injected")
    return out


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
    obs_counts = write_rinex_obs(obs_path, _with_glo_freq(sim.gnss.obs), sim.gnss.epochs, header)
    nav_counts = write_rinex_nav(nav_path, sim.eph if len(sim.eph["prn"]) else None, sim.glonass_eph,
                                 {"alpha": list(sim.alpha), "beta": list(sim.beta)})
    return obs_counts, nav_counts


def _with_glo_freq(obs: dict) -> dict:
    o = dict(obs)
    if "glo_freq" not in o:
        o["glo_freq"] = np.zeros(len(o["prn"]), dtype=np.int8)
    return o


def write_base_rinex(obs_path: Path, sim: Simulation, sc: Scenario) -> dict:
    """``base.obs``: the base station's observations as RINEX 3.04 (the receiver's writer); the header's
    approximate position is the base's given position."""
    from insgnss_cli.encode.rinex import write_rinex_obs

    header = {"marker_name": "SIMBASE", "receiver_type": "INSGNSS SIMULATOR", "antenna_type": "SIMULATED",
              "approx_position_xyz_m": tuple(float(v) for v in sim.base.r_e), "interval_s": 1.0 / sc.base.rate_hz,
              "comments": [f"insgnss simulate, seed {sc.seed}: base station of the drive",
                           "position exact (truth.h5 /truth/base_position)"]}  # fmt: skip
    return write_rinex_obs(obs_path, _with_glo_freq(sim.base.gnss.obs), sim.base.gnss.epochs, header)
