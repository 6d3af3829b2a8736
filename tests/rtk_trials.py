"""Rover + base trials for the RTK tests: real pairs through ``insgnss convert --base`` (optionally
damaged afterwards), and a simulated pair on a 1 km circle with injected slips (the engine's own
fixture, beside the simulator's ``base:`` scenarios that test_rtk_lc.py and the README use)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from insgnss_cli.convert import Sources, convert
from insgnss_cli.schema import Group, make_group
from insgnss_cli.store import Trial, write_trial

# GEONET 0759 (rover) / 3040 (base), ../shared/data/rinex-samples/README.md
R_BASE_3040 = np.array([-3978241.958, 3382840.234, 3649900.853])  # RTKLIB rnx2rtkp test OPTS1
R_STATIC_0759 = np.array([-3976219.1872, 3382371.6049, 3652511.1422])  # RTKLIB's static solution of 0759


def rover_base_trial(dest: Path, rover: list[Path], base: Path, r_base_e, nav: list[Path] = (),
                     edit_base: Callable[[dict, dict], tuple[dict, dict]] | None = None) -> Path:
    """``insgnss convert ROVER... NAV... --base BASE --base-position X,Y,Z`` into ``dest``; then
    ``edit_base(obs, epochs) -> (obs, epochs)`` damages the base columns (bad-input tests)."""
    xyz = ",".join(repr(float(v)) for v in np.asarray(r_base_e, dtype=float).ravel())
    convert(Sources(novatel=[*rover, *nav], base=[base], base_position=xyz), dest)
    if edit_base is not None:
        trial = Trial(dest)
        groups = {name: Group(name, dict(trial[name].columns), dict(trial[name].attrs)) for name in trial.groups}
        obs, epochs = edit_base(dict(groups["base/obs"].columns), dict(groups["base/epochs"].columns))
        groups["base/obs"] = replace(groups["base/obs"], columns=obs)
        groups["base/epochs"] = replace(groups["base/epochs"], columns=epochs)
        write_trial(dest, groups, {}, [])
    return dest


@dataclass
class SimPair:
    """A simulated rover + base: trial-style columns, the truth and the injected slips."""

    rover_obs: dict
    rover_epochs: dict
    base_obs: dict
    base_epochs: dict
    r_base_e: np.ndarray
    eph: dict
    glo_eph: dict
    r_true_e: np.ndarray  # (E, 3) rover antenna at its true reception times
    slips: list[tuple[int, int, bytes, float, float]]  # (system, prn, signal, t, cycles)


SIM_SIGNALS = {0: (b"C1C", b"C2W"), 3: (b"C1C", b"C7Q"), 4: (b"C2I", b"C7I"), 1: (b"C1C", b"C2C")}


def simulated_pair(duration_s: float = 3600.0, rate_hz: float = 1.0, baseline_m: float = 10_000.0,
                   n_slips: int = 12, seed: int = 7, multipath_sigma_m: float = 0.3) -> SimPair:
    """Rover driving a 1 km circle at ~15 m/s, a static base ``baseline_m`` west, GPS + Galileo + BeiDou
    + GLONASS on two frequencies (``SIM_SIGNALS``), Klobuchar at each receiver (a residual ionosphere
    growing with the baseline), code/phase noise and multipath; ``n_slips`` integer slips (1–5 cycles,
    no LLI) added to random rover phase arcs from a random epoch on."""
    from insgnss_cli.gnss.ephemeris import nominal_gps_ephemeris
    from insgnss_cli.nav import earth
    from insgnss_cli.simulate.constellations import (
        beidou_ephemeris,
        concat_tables,
        galileo_ephemeris,
        glonass_ephemeris,
    )
    from insgnss_cli.simulate.gnss import ErrorModel, Visibility, observations

    rng = np.random.default_rng(seed)
    t0 = 1562 * 604800.0 + 518400.0
    eph = concat_tables([nominal_gps_ephemeris(t0 + duration_s / 2, n_planes=6, per_plane=5),
                         galileo_ephemeris(t0 + duration_s / 2), beidou_ephemeris(t0 + duration_s / 2)])
    glo = glonass_ephemeris(t0 - 900.0, t0 + duration_s + 900.0)
    t = t0 + np.arange(0.0, duration_s, 1.0 / rate_hz)
    lat0, lon0 = np.deg2rad(35.0), np.deg2rad(139.0)
    c_e_l = earth.C_e_l(lat0, lon0)
    center = earth.geodetic_to_ecef(lat0, lon0, 50.0)
    w = 15.0 / 500.0
    ang = w * (t - t0)
    enu = np.stack((500.0 * np.cos(ang), 500.0 * np.sin(ang), np.zeros_like(ang)), axis=1)
    v_enu = np.stack((-15.0 * np.sin(ang), 15.0 * np.cos(ang), np.zeros_like(ang)), axis=1)
    r_rov = center + enu @ c_e_l
    v_rov = v_enu @ c_e_l
    r_base = center + np.array([-baseline_m, 0.0, 0.0]) @ c_e_l
    err = ErrorModel(psr_sigma_m=0.3, adr_sigma_cycles=0.005, multipath_sigma_m=multipath_sigma_m,
                     multipath_tau_s=15.0)
    vis = Visibility(mask_rad=np.deg2rad(10.0))
    bias = np.full(len(t), 300.0)
    drift = np.zeros(len(t))
    rov = observations(eph, t, r_rov, v_rov, bias, drift, rng, err, vis, SIM_SIGNALS, glonass_eph=glo)
    bas = observations(eph, t, np.tile(r_base, (len(t), 1)), np.zeros((len(t), 3)), bias * 2, drift, rng, err, vis,
                       SIM_SIGNALS, glonass_eph=glo)
    ro = dict(rov.obs)
    slips = []
    key = ro["system"].astype(np.int64) * 1000 + ro["prn"]
    arcs = np.unique(np.stack((key, np.arange(len(key)) * 0), axis=1)[:, 0])
    for _ in range(n_slips):
        k = int(rng.choice(arcs))
        sig = SIM_SIGNALS[k // 1000][int(rng.integers(0, 2))]
        rows = np.flatnonzero((key == k) & (ro["signal"] == sig))
        if len(rows) < 20:
            continue
        start = rows[int(rng.integers(10, len(rows) - 5))]
        cycles = float(rng.choice([-5, -3, -2, -1, 1, 2, 3, 5]))
        after = rows[rows >= start]
        ro["adr"] = ro["adr"].copy()
        ro["adr"][after] -= cycles  # adr = −phase
        slips.append((k // 1000, k % 1000, sig, float(ro["t"][start]), cycles))
    bo = dict(bas.obs)
    for o in (ro, bo):  # lock flags as a receiver reports them: the injected slips carry no LLI
        n = len(o["psr"])
        o.update(phase_lock=np.ones(n, bool), code_lock=np.ones(n, bool), parity_known=np.ones(n, bool),
                 half_cycle_added=np.zeros(n, bool))
    return SimPair(ro, rov.epochs, bo, bas.epochs, r_base, eph, glo, r_rov, slips)


def write_sim_trial(pair: SimPair, dest: Path) -> Path:
    """A trial file of a simulated pair (rover /gnss/..., base /base/..., ephemerides)."""
    groups = {
        "gnss/obs": make_group("gnss/obs", {}, **pair.rover_obs),
        "gnss/epochs": make_group("gnss/epochs", {}, **pair.rover_epochs),
        "base/obs": make_group("base/obs", {}, **pair.base_obs),
        "base/epochs": make_group("base/epochs", {}, **pair.base_epochs),
        "base/position": make_group("base/position", {"source": "given"}, r_e=pair.r_base_e.reshape(1, 3),
                                    sigma_m=np.zeros(1)),
        "gnss/ephemeris": make_group("gnss/ephemeris", {}, **pair.eph),
        "gnss/glonass_ephemeris": make_group("gnss/glonass_ephemeris", {}, **pair.glo_eph),
    }
    write_trial(dest, groups, {}, [])
    return dest
