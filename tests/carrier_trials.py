"""Trials and per-epoch scores for the carrier-phase checks of the INS filter (``gnss.carrier``, issue 24).

Builders: the real GEONET 0759/3040 pair with a simulated stationary ADIS16488 at 0759 (as
tests/test_tc.py does with the OEMV log), a short simulated drive with a base station (known truth),
and the real u-blox walk's config with the shared data paths. Scores: the filter's solution at each
GNSS epoch against a truth track (horizontal error, position NEES, carrier status) and the epochs
to the first fix after each outage — used by tests/test_carrier_checks.py and
benchmarks/score_urban_rtk.py.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import yaml

from insgnss_cli.convert import Sources, convert
from insgnss_cli.evaluate.metrics import errors_vs_reference, nees_from_sigma
from insgnss_cli.nav import earth
from insgnss_cli.simulate.run import run_scenario
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.store import read_groups
from insgnss_cli.yamlio import parse_model
from tests.conftest import ROOT, shared_file, write_config
from tests.rtk_trials import R_BASE_3040, R_STATIC_0759

CARRIER_FIXED, CARRIER_FLOAT, CARRIER_NONE = 1, 2, 0  # solution.h5 carrier_status (the RTK engine's codes)

# ------------------------------------------------------------------ GEONET 0759 / 3040 + a static IMU
GEONET_ROVER = "rinex-samples/geonet-0759/07590920.05o"
GEONET_NAV = "rinex-samples/geonet-0759/07590920.05n"
GEONET_BASE = "rinex-samples/geonet-3040/30400920.05o"
GEONET_WEEK, GEONET_SOW = 1316, 518400.0  # 2005-04-02 00:00:00 GPST, the rover's first epoch (30 s, 120 epochs)
GEONET_SPAN_S = 3570.0  # first to last epoch (00:59:30)
GEONET_LEAD_S = 20.0  # IMU samples before the first epoch: the static alignment's span


def geonet_static_imu_trial(folder: Path, imu_rate_hz: float = 100.0) -> Path:
    """``insgnss convert`` of the GEONET 0759 RINEX (+ nav), a simulated ADIS16488 standing at 0759's
    static position (RTKLIB's static solution, tests/rtk_trials.R_STATIC_0759) over the rover's hour,
    and 3040 as the base at RTKLIB's test position: one trial with /imu, /gnss and /base.
    The IMU axes are level with y north (heading 0)."""
    rover, nav, base = (shared_file(p) for p in (GEONET_ROVER, GEONET_NAV, GEONET_BASE))
    lat, lon, h = (float(v[0]) for v in earth.ecef_to_geodetic(R_STATIC_0759[None]))
    sc = parse_model(Scenario, {
        "seed": 24, "start": {"lat_deg": float(np.degrees(lat)), "lon_deg": float(np.degrees(lon)), "h_m": h,
                              "heading_deg": 0.0, "gps_week": GEONET_WEEK, "sow_s": GEONET_SOW - GEONET_LEAD_S},
        "motion": [{"kind": "static", "duration_s": GEONET_SPAN_S + GEONET_LEAD_S + 10.0}],
        "imu": {"rate_hz": imu_rate_hz, "preset": "adis16488"},
        "gnss": {"rate_hz": 0.05, "systems": ["GPS"]},  # the simulated receiver's data are not used
        "outputs": {"adis": True, "trial": False, "rinex": False}}, "geonet-static-imu")  # fmt: skip
    run_scenario(sc, folder / "sim")
    dest = folder / "geonet-imu.h5"
    xyz = ",".join(repr(float(v)) for v in R_BASE_3040)
    convert(Sources(novatel=[rover, nav], adis=folder / "sim" / "imu.adis", base=[base], base_position=xyz), dest)
    return dest


# ------------------------------------------------------------------ a short simulated drive with a base
def drive_with_base(seed: int, static_s: float, cruise_s: tuple[float, float]) -> dict:
    """A simulator scenario: ``static_s`` standing, then 10 m/s with two turns and cruises of ``cruise_s``
    s, GPS + Galileo on two frequencies (L1 + L2C, E1 + E5a), a base 1.9 km away (1.5 km E, 1.2 km N)."""
    return {
        "seed": seed,
        "start": {"lat_deg": 45.07, "lon_deg": 7.69, "h_m": 240.0, "heading_deg": 15.0, "sow_s": 345600.0},
        "motion": [{"kind": "static", "duration_s": static_s},
                   {"kind": "accelerate", "to_speed_m_s": 10, "duration_s": 10},
                   {"kind": "turn", "rate_deg_s": 6, "duration_s": 15}, {"kind": "cruise", "duration_s": cruise_s[0]},
                   {"kind": "turn", "rate_deg_s": -6, "duration_s": 15}, {"kind": "cruise", "duration_s": cruise_s[1]}],
        "imu": {"rate_hz": 100, "preset": "adis16488"},
        "gnss": {"systems": ["GPS", "GALILEO"], "signals": {"GPS": ["C1C", "C2S"], "GALILEO": ["C1C", "C5Q"]},
                 "lever_arm_m": [0.0, 0.4, 1.3]},
        "base": {"offset_enu_km": [1.5, 1.2, 0.0]},
        "outputs": {"rinex": False},
    }


SHORT_DRIVE = drive_with_base(24, 40, (30, 20))


def short_drive_trial(folder: Path) -> Path:
    """``insgnss simulate`` of :data:`SHORT_DRIVE` (2 min 10 s, GPS + Galileo on two frequencies, base
    1.9 km away): ``folder/sim/trial.h5`` with its truth in ``folder/sim/truth.h5``."""
    run_scenario(parse_model(Scenario, SHORT_DRIVE, "short-rtk-drive"), folder / "sim")
    return folder / "sim" / "trial.h5"


def drive_config(folder: Path, trial: Path, kind: str, carrier: str, name: str, **sections) -> Path:
    """A process config for :data:`SHORT_DRIVE`: ``kind`` (ekf | ukf), TC 17 states, ``gnss.carrier``,
    the simulated receiver's σ's, the reference = the trial's truth, forward only, no plots."""
    data = {"trial": str(trial), "reference": "trial", "filter": {"kind": kind, "coupling": "tc", "states": 17},
            "imu": {"preset": "adis16488"},
            "gnss": {"source": "spp", "carrier": carrier, "lever_arm_m": SHORT_DRIVE["gnss"]["lever_arm_m"],
                     "sigma_zenith_m": 0.7, "doppler_sigma_m_s": 0.05},
            "alignment": {"mode": "static", "static_span_s": 30.0, "heading_deg": SHORT_DRIVE["start"]["heading_deg"]},
            "smoother": {"enabled": False}, "output": {"dir": str(folder / name), "rate_hz": 10, "plots": False}}
    return write_config(folder / f"{name}.yaml", data, sections)


# ------------------------------------------------------------------ the real u-blox walk
WALK = "rtklibexplorer-gnss-imu/walk_0827"


def walk_config(folder: Path, **sections) -> Path:
    """configs/rtklibexplorer-walk-tc.yaml with the data paths of shared_file and ``sections`` merged."""
    data = yaml.safe_load((ROOT / "configs" / "rtklibexplorer-walk-tc.yaml").read_text())
    data["trial"]["novatel"] = [str(shared_file(f"{WALK}/gnss_1730.ubx"))]
    data["trial"]["imu_text"]["path"] = str(shared_file(f"{WALK}/imu_1730.csv"))
    data["trial"]["reference_file"]["path"] = str(shared_file(f"{WALK}/gnss_1730_sf.pos"))
    return write_config(folder / "walk.yaml", data, sections)


# ------------------------------------------------------------------ scores per GNSS epoch
@dataclass(frozen=True)
class EpochScores:
    """The filter's solution at each GNSS epoch (the first solution row at or after its update)."""

    t: np.ndarray  # GNSS epoch times (s, GPS)
    status: np.ndarray  # carrier_status: 1 fixed, 2 float, 0 no carrier update
    horizontal_m: np.ndarray  # horizontal position error against the truth
    pos_enu_m: np.ndarray  # (N, 3) position error ENU
    nees_pos: np.ndarray  # position NEES (3 dof, full 3×3 block of the solution)


def solution_columns(run_dir: Path, group: str = "forward") -> dict:
    """Columns of ``run_dir/solution.h5`` ``/forward`` (the filter run; ``/solution`` when the run was
    not smoothed) or ``/solution`` (group = "solution": smoothed when the run was)."""
    with h5py.File(Path(run_dir) / "solution.h5", "r") as f:
        groups = read_groups(f)
    if group == "forward" and "forward" not in groups:
        group = "solution"
    return dict(groups[group].columns)


def truth_reference(truth_h5: Path, lever_arm_b: Sequence[float] | None = None) -> dict:
    """The simulator's truth as reference columns of errors_vs_reference: of the IMU (body origin), or
    with ``lever_arm_b`` of the antenna, r_e + C_b_e l_b (thesis §4.2; its velocity stays the IMU's)."""
    from insgnss_cli.nav.frames import quat_to_dcm

    with h5py.File(truth_h5, "r") as f:
        tr = f["truth"]
        ref = {k: tr[k][()] for k in ("t", "lat", "lon", "h", "v_enu", "roll", "pitch", "heading")}
        if lever_arm_b is not None:
            r_ant = tr["r_e"][()] + quat_to_dcm(tr["q_b_e"][()]) @ np.asarray(lever_arm_b, dtype=float)
            ref["lat"], ref["lon"], ref["h"] = earth.ecef_to_geodetic(r_ant)
    return ref


def static_reference(t: np.ndarray, r_e: np.ndarray) -> dict:
    """A standing reference at ECEF ``r_e`` over the times ``t`` (attitude unknown: NaN)."""
    lat, lon, h = (float(v[0]) for v in earth.ecef_to_geodetic(np.asarray(r_e, dtype=float)[None]))
    n = len(t)
    nan = np.full(n, np.nan)
    return {"t": np.asarray(t, dtype=float), "lat": np.full(n, lat), "lon": np.full(n, lon), "h": np.full(n, h),
            "v_enu": np.zeros((n, 3)), "roll": nan, "pitch": nan, "heading": nan}


def epoch_scores(solution: dict, reference: dict, epoch_t: np.ndarray,
                 lever_arm_b: Sequence[float] | None = None) -> EpochScores:
    """Score the solution at the GNSS epochs tagged ``epoch_t`` (receiver time): the filter updates at
    each epoch's reception time, tag − clock bias / c, and a row's carrier_status is that of the last
    update at or before it; so each epoch is scored at the first solution row at or after its
    reception time, against ``reference`` interpolated to that row. The clock bias is the solution's
    own, of its first row more than 2 ms after the tag (after the update: a receiver's millisecond
    clock step is in it). With ``lever_arm_b`` the errors are those of the solution's antenna point
    r + C_b_e l_b against an antenna ``reference`` (:func:`truth_reference` with the lever arm): what
    a carrier fix determines, free of the IMU point's attitude × lever-arm error; NEES is then NaN
    (the solution's σ are the IMU point's)."""
    from insgnss_cli.gnss.ephemeris import C_LIGHT

    t_sol = np.asarray(solution["t"], dtype=float)
    epoch_t = np.asarray(epoch_t, dtype=float)
    after = np.clip(np.searchsorted(t_sol, epoch_t + 0.002), 0, len(t_sol) - 1)
    clock_m = np.asarray(solution["clock_bias"], dtype=float)[after] if "clock_bias" in solution else 0.0
    k = np.clip(np.searchsorted(t_sol, epoch_t - clock_m / C_LIGHT), 0, len(t_sol) - 1)
    rows = {name: np.asarray(v)[k] for name, v in solution.items() if np.ndim(v) and len(v) == len(t_sol)}
    ref_t = np.asarray(reference["t"], dtype=float)
    ref = {"t": t_sol[k]}
    for name in ("lat", "lon", "h"):
        ref[name] = np.interp(t_sol[k], ref_t, np.asarray(reference[name], dtype=float))
    ref["v_enu"] = np.stack([np.interp(t_sol[k], ref_t, np.asarray(reference["v_enu"])[:, i]) for i in range(3)], 1)
    for name in ("roll", "pitch", "heading"):
        ref[name] = np.full(len(k), np.nan)
    unique = np.r_[True, np.diff(k) > 0]  # one row per epoch (an epoch without a row of its own repeats one)
    err = errors_vs_reference({n: v[unique] for n, v in rows.items()}, {n: v[unique] for n, v in ref.items()},
                              lever_arm_b)
    pos = np.full((len(k), 3), np.nan)
    nees = np.full(len(k), np.nan)
    idx = np.flatnonzero(unique)
    pos[idx] = err.pos_enu
    if lever_arm_b is None:
        nees[idx] = nees_from_sigma(err.pos_enu, err.sigma_pos_enu, err.corr_pos_enu)
    status = np.asarray(rows["carrier_status"]) if "carrier_status" in rows else np.zeros(len(k), int)
    status = np.where(unique, status, CARRIER_NONE)
    return EpochScores(np.asarray(epoch_t, dtype=float), status.astype(int), np.hypot(pos[:, 0], pos[:, 1]), pos,
                       nees)


def refix_epochs(epoch_t: np.ndarray, fixed: np.ndarray, windows: Sequence[tuple[float, float]]) -> list[int | None]:
    """Per outage window (absolute GPS s): the count of epochs after the window's end up to and including
    the first fixed one (1 = the first epoch after the outage is fixed, as report.json
    carrier.refix_epochs counts), None when never re-fixed before the next window."""
    epoch_t = np.asarray(epoch_t, dtype=float)
    out: list[int | None] = []
    for i, (_, end) in enumerate(windows):
        nxt = windows[i + 1][0] if i + 1 < len(windows) else np.inf
        after = np.flatnonzero((epoch_t >= end) & (epoch_t < nxt))
        hit = np.flatnonzero(np.asarray(fixed)[after])
        out.append(int(hit[0]) + 1 if len(hit) else None)
    return out


def geonet_config(folder: Path, trial: Path, kind: str, carrier: str, name: str, **sections) -> Path:
    """A process config for :func:`geonet_static_imu_trial`: ``kind`` TC 17 states, ``gnss.carrier``,
    zero-velocity updates (the IMU stands still), no reference (scored against R_STATIC_0759), the
    forward run only, 10 Hz output, no plots."""
    data = {"trial": str(trial), "reference": "none", "filter": {"kind": kind, "coupling": "tc", "states": 17},
            "imu": {"preset": "adis16488"},
            "gnss": {"source": "spp", "carrier": carrier, "lever_arm_m": [0.0, 0.0, 0.0], "sigma_zenith_m": 1.0,
                     "doppler_sigma_m_s": 0.1},
            "alignment": {"mode": "static", "static_span_s": GEONET_LEAD_S - 5.0, "heading_deg": 0.0},
            # the antenna stands on a monument: its velocity is zero to well under 2 mm/s (the default 0.02 m/s
            # is a car's idling); over the 30 s between epochs that ties the epochs together
            "constraints": {"zupt": {"enabled": True, "sigma_m_s": 0.002}},
            "smoother": {"enabled": False}, "output": {"dir": str(folder / name), "rate_hz": 10, "plots": False}}
    return write_config(folder / f"{name}.yaml", data, sections)


def reception_times(truth_h5: Path, t_tag: np.ndarray) -> np.ndarray:
    """True reception times (GPS s) of the simulated rover epochs tagged ``t_tag`` (receiver clock)."""
    with h5py.File(truth_h5, "r") as f:
        g = f["truth"]["gnss"]
        return np.interp(np.asarray(t_tag, dtype=float), g["t_tag"][()], g["t_true"][()])


def antenna_truth_e(truth_h5: Path, t_tag: np.ndarray, lever_arm_b: Sequence[float]) -> np.ndarray:
    """The simulated antenna (ECEF, m) at the true reception times of the rover's epochs tagged ``t_tag``:
    the IMU truth interpolated there plus ``C_b_e l_b`` (thesis §4.2) — what a GNSS-only solution is
    compared with."""
    from insgnss_cli.nav.frames import quat_to_dcm

    with h5py.File(truth_h5, "r") as f:
        tr = f["truth"]
        t, r, q = tr["t"][()], tr["r_e"][()], tr["q_b_e"][()]
    t_rx = reception_times(truth_h5, t_tag)
    k = np.clip(np.searchsorted(t, t_rx), 0, len(t) - 1)
    return np.array([np.interp(t_rx, t, r[:, i]) for i in range(3)]).T + quat_to_dcm(q[k]) @ np.asarray(
        lever_arm_b, dtype=float)
