"""Nominal Galileo, BeiDou and GLONASS constellations as broadcast-ephemeris tables (simulation).

Every table uses the schema's columns and time conventions (``gnss/ephemeris``,
``gnss/glonass_ephemeris``; all reference times GPS seconds):

* Galileo: Walker 24/3/1, a = 29 600 km, i = 56°; ``tgd`` = BGD(E1,E5a), ``tgd2`` =
  BGD(E1,E5b), ``nav_source`` I/NAV (so E1 users apply BGD(E1,E5b), ``group_delay.group_delay_s``);
  ``toe``/``toc`` seconds of the GPS week (GST has the GPS week numbering), t_oe on a 60 s grid.
* BeiDou: MEO Walker 24/3/1 (a = 27 906 km, i = 55°, PRN 19–30, 32–37, 41–46), 3 IGSO
  (a = 42 164 km, i = 55°, one figure-eight ground track crossing the equator at 118°E, PRN
  38–40) and 3 GEO (PRN 59–61 at 140°E, 80°E, 110.5°E): the GEO rows are the elements of the
  BDS-SIS-ICD §5.2.4.12 GEO algorithm that ``gnss/ephemeris.py`` implements (5° inclination in
  the inertial-like frame with the node at 180° where R_X(−5°) cancels it, i.e. geostationary
  over the given longitude). ``tgd`` = TGD1 (B1I), ``tgd2`` = TGD2 (B2I), ``nav_source`` D1 (MEO,
  IGSO) or D2 (GEO); t_oe is GPS seconds, ``toe``/``toc`` BDT seconds of week (t_oe − 14 s), BDT
  toe on an 8 s grid.
* GLONASS: Walker 24/3/1 (slots 1–24, a = 25 510 km, i = 64.8°) with the frequency numbers of
  the real constellation (antipodal slots share one). State vectors at t_b every 30 min of UTC
  (GPS seconds = UTC + leap seconds), the first at or before the first epoch (no t_b after the
  first epoch it serves), up to the one nearest the end (``glonass_t_b``). The truth
  orbit is *defined* as the RK4 integration of ``gnss/glonass.py`` (ICD 5.1 A.3.1.2, the same
  equations and step rule) from the state at the t_b nearest the trajectory's start (the
  reference): each other t_b's state is that integration carried on (backwards for an earlier one),
  the luni-solar acceleration of a satellite is constant over the span, and τ_n continues
  γ_n's drift, so consecutive broadcast rows lie on one orbit and one clock (to the RK4 step
  change, < 1 mm) and the truth a receiver sees is the broadcast model itself.

Clock and harmonic terms are seeded random values of realistic size.
"""

from __future__ import annotations

import math

import numpy as np

from insgnss_cli.gnss import glonass as glo
from insgnss_cli.gnss.ephemeris import BEIDOU_CONSTANTS
from insgnss_cli.gnss.timesys import BDT_MINUS_GPS_S
from insgnss_cli.schema import NAV_SOURCES, SYSTEMS

WEEK = 604800.0
LEAP_S = 18.0  # GPS − UTC since 2017-01-01 (the simulator's dates)

# Real GLONASS frequency numbers per slot (antipodal slots s, s+4 of a plane share k).
GLONASS_FREQ = (1, -4, 5, 6, 1, -4, 5, 6, -2, -7, 0, -1, -2, -7, 0, -1, 4, -3, 3, 2, 4, -3, 3, 2)
BDS_MEO_PRN = (*range(19, 31), *range(32, 38), *range(41, 47))
BDS_IGSO_PRN = (38, 39, 40)
BDS_GEO_PRN = (59, 60, 61)
BDS_GEO_LON_DEG = (140.0, 80.0, 110.5)
BDS_IGSO_CROSSING_LON_DEG = 118.0


def _wrap(x: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(x, dtype=float)))


def _kepler_table(system: int, prn: np.ndarray, t_oe: float, toe_sow: float, sqrt_a: np.ndarray,
                  i0: np.ndarray, omega0: np.ndarray, u0: np.ndarray, rng: np.random.Generator,
                  circular: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Rows with the given shape elements; small random eccentricity, harmonics and clock terms."""
    n = len(prn)

    def u(lo: float, hi: float) -> np.ndarray:
        return rng.uniform(lo, hi, n)

    e = u(0.0002, 0.003)
    omega = u(-np.pi, np.pi)
    if circular is not None:  # GEO: near-circular, argument of perigee 0
        e = np.where(circular, 3e-4, e)
        omega = np.where(circular, 0.0, omega)
    a = np.asarray(sqrt_a) ** 2
    delta_n = u(2e-9, 4e-9) * (26.56e6 / a) ** 1.5
    week = int(t_oe // WEEK)
    cols: dict[str, np.ndarray] = {
        "system": np.full(n, system), "prn": np.asarray(prn), "week": np.full(n, week),
        "toe": np.full(n, toe_sow), "toc": np.full(n, toe_sow), "t_oe": np.full(n, t_oe), "t_oc": np.full(n, t_oe),
        "af0": u(-5e-4, 5e-4), "af1": u(-5e-12, 5e-12), "af2": np.zeros(n),
        "crs": u(-60, 60), "crc": u(100, 250), "cus": u(-8e-6, 8e-6), "cuc": u(-8e-6, 8e-6),
        "cis": u(-1e-7, 1e-7), "cic": u(-1e-7, 1e-7), "delta_n": delta_n,
        "m0": _wrap(u0 - omega), "e": e, "sqrt_a": np.asarray(sqrt_a, dtype=float),
        "omega0": _wrap(omega0), "i0": np.asarray(i0, dtype=float), "omega": omega,
        "omega_dot": u(-6e-9, -5e-9), "idot": u(-3e-10, 3e-10),
        "tgd": u(-8e-9, 8e-9), "tgd2": u(-8e-9, 8e-9),
        "iode": np.arange(n) % 256, "iodc": np.arange(n) % 256, "health": np.zeros(n, dtype=int),
        "ura_m": np.full(n, 3.0), "fit_interval_h": np.full(n, 4.0),
    }  # fmt: skip
    return cols


def galileo_ephemeris(t_mid: float, planes: int = 3, per_plane: int = 8, phasing: int = 1,
                      seed: int = 2) -> dict[str, np.ndarray]:
    """Galileo Walker constellation (24/3/1 by default) with t_oe nearest ``t_mid`` on a 60 s grid."""
    rng = np.random.default_rng(seed)
    n = planes * per_plane
    plane, slot = np.divmod(np.arange(n), per_plane)
    t_oe = 60.0 * round(t_mid / 60.0)
    toe = t_oe - (t_oe // WEEK) * WEEK
    node = 2 * np.pi * plane / planes + rng.uniform(-0.01, 0.01, n)
    u0 = 2 * np.pi * slot / per_plane + 2 * np.pi * phasing * plane / n
    sqrt_a = math.sqrt(29600e3) + rng.uniform(-0.05, 0.05, n)
    i0 = np.deg2rad(56.0) + rng.uniform(-0.01, 0.01, n)
    cols = _kepler_table(SYSTEMS["GALILEO"], np.arange(1, n + 1), t_oe, toe, sqrt_a, i0, node, u0,
                         rng)
    cols["iode"] = np.arange(n) % 1024
    cols["iodc"] = cols["iode"].copy()
    cols["nav_source"] = np.full(n, NAV_SOURCES["INAV"])
    return cols


def beidou_ephemeris(t_mid: float, planes: int = 3, per_plane: int = 8, phasing: int = 1, igso: int = 3,
                     geo: int = 3, seed: int = 4) -> dict[str, np.ndarray]:
    """BeiDou MEO Walker (24/3/1) + IGSO + GEO (BDS-3-like) with t_oe nearest ``t_mid`` (BDT toe on 8 s)."""
    rng = np.random.default_rng(seed)
    omega_e = BEIDOU_CONSTANTS.omega_e
    t_oe = -BDT_MINUS_GPS_S + 8.0 * round((t_mid + BDT_MINUS_GPS_S) / 8.0)  # GPS s, BDT toe on 8 s
    toe = (t_oe + BDT_MINUS_GPS_S) % WEEK  # BDT seconds of week
    n_meo = planes * per_plane
    if n_meo > len(BDS_MEO_PRN) or igso > len(BDS_IGSO_PRN) or geo > len(BDS_GEO_PRN):
        raise ValueError(f"BeiDou: at most {len(BDS_MEO_PRN)} MEO, {len(BDS_IGSO_PRN)} IGSO, "
                         f"{len(BDS_GEO_PRN)} GEO satellites")
    plane, slot = np.divmod(np.arange(n_meo), per_plane)
    node = [2 * np.pi * plane / planes + rng.uniform(-0.01, 0.01, n_meo)]
    u0 = [2 * np.pi * slot / per_plane + 2 * np.pi * phasing * plane / n_meo]
    sqrt_a = [math.sqrt(27906e3) + rng.uniform(-0.05, 0.05, n_meo)]
    inc = [np.deg2rad(55.0) + rng.uniform(-0.01, 0.01, n_meo)]
    prn = [np.array(BDS_MEO_PRN[:n_meo])]
    a_geo = 42164.17e3
    # IGSO: equator crossing (u = 0) at one longitude λ_c for all: λ_c = Ω0 − ω_e·toe + u0 (n ≈ ω_e)
    j = np.arange(igso)
    u_igso = 2 * np.pi * j / max(igso, 1)
    node.append(np.deg2rad(BDS_IGSO_CROSSING_LON_DEG) + omega_e * toe - u_igso)
    u0.append(u_igso)
    sqrt_a.append(np.full(igso, math.sqrt(a_geo)))
    inc.append(np.full(igso, np.deg2rad(55.0)))
    prn.append(np.array(BDS_IGSO_PRN[:igso]))
    # GEO (BDS-SIS-ICD §5.2.4.12): node 180° in the GK frame at t_k = 0, 5° inclination, u = λ − 180°
    lon = np.deg2rad(np.array(BDS_GEO_LON_DEG[:geo]))
    node.append(np.full(geo, omega_e * toe + np.pi))
    u0.append(lon - np.pi)
    sqrt_a.append(np.full(geo, math.sqrt(a_geo)))
    inc.append(np.full(geo, np.deg2rad(5.0) + 1e-4))
    prn.append(np.array(BDS_GEO_PRN[:geo]))
    is_geo = np.concatenate((np.zeros(n_meo + igso, bool), np.ones(geo, bool)))
    cols = _kepler_table(SYSTEMS["BEIDOU"], np.concatenate(prn), t_oe, toe, np.concatenate(sqrt_a),
                         np.concatenate(inc), np.concatenate(node), np.concatenate(u0), rng,
                         circular=is_geo)
    cols["delta_n"] = np.where(is_geo, 1e-10, cols["delta_n"])
    cols["omega_dot"] = np.where(is_geo, 1e-9, cols["omega_dot"])
    cols["nav_source"] = np.where(is_geo, NAV_SOURCES["D2"], NAV_SOURCES["D1"])
    cols["ura_m"] = np.full(len(cols["prn"]), 2.0)
    return cols


def glonass_t_b(t0: float, t1: float) -> np.ndarray:
    """t_b (GPS s) every 30 min of UTC serving [t0, t1]: the first at or before t0 (no set after the
    first epoch it serves), then up to the one nearest t1 (t_b is the middle of the 30 min a set is
    broadcast in, ICD 5.1 §4.4: receivers use the nearest, |t − t_b| ≤ 15 min)."""
    k0 = math.floor((t0 - LEAP_S) / 1800.0)
    k1 = math.floor((t1 - LEAP_S) / 1800.0 + 0.5)
    return LEAP_S + 1800.0 * np.arange(k0, k1 + 1)


def glonass_t_b_reference(t0: float) -> float:
    """The t_b (GPS s) whose state defines the simulated orbits: the one nearest the trajectory's start."""
    return LEAP_S + 1800.0 * math.floor((t0 - LEAP_S) / 1800.0 + 0.5)


def glonass_ephemeris(t0: float, t1: float, planes: int = 3, per_plane: int = 8, phasing: int = 1,
                      seed: int = 3, t_first: float | None = None) -> dict[str, np.ndarray]:
    """GLONASS state vectors at every t_b serving the epochs from ``t_first`` (default t0) to t1 (see
    the module docstring)."""
    rng = np.random.default_rng(seed)
    n = planes * per_plane
    if n > len(GLONASS_FREQ):
        raise ValueError(f"GLONASS: at most {len(GLONASS_FREQ)} satellites")
    t_b = glonass_t_b(t0 if t_first is None else t_first, t1)
    t_ref = glonass_t_b_reference(t0)
    plane, slot = np.divmod(np.arange(n), per_plane)
    a = 25510e3
    node = 2 * np.pi * plane / planes + rng.uniform(-0.01, 0.01, n)
    uu = 2 * np.pi * slot / per_plane + 2 * np.pi * phasing * plane / n
    inc = np.deg2rad(64.8) + rng.uniform(-0.005, 0.005, n)
    cn, sn, ci, si = np.cos(node), np.sin(node), np.cos(inc), np.sin(inc)
    cu, su = np.cos(uu), np.sin(uu)
    p = np.stack((cn * cu - sn * su * ci, sn * cu + cn * su * ci, su * si), axis=1)
    q = np.stack((-cn * su - sn * cu * ci, -sn * su + cn * cu * ci, cu * si), axis=1)
    r = a * p
    v = math.sqrt(glo.GM_GLONASS / a) * q - np.cross([0.0, 0.0, glo.OMEGA_E_GLONASS], r)  # ECEF velocity
    a_ls = rng.uniform(-2.5e-6, 2.5e-6, (n, 3))
    tau0 = rng.uniform(-3e-4, 3e-4, n)
    gamma = rng.uniform(-2e-12, 2e-12, n)
    # the reference state at t_ref, carried to every t_b in steps of 30 min (forwards and backwards)
    states = {t_ref: (r, v)}
    for direction in (1.0, -1.0):
        t_k, (r_k, v_k) = t_ref, states[t_ref]
        for t_next in sorted((t for t in t_b if (t - t_ref) * direction > 0), key=lambda t: direction * t):
            r_k, v_k, _ = glo.integrate(r_k, v_k, a_ls, np.full(n, t_next - t_k))
            states[float(t_next)], t_k = (r_k, v_k), t_next
    rows_r = [states[float(t)][0] for t in t_b]
    rows_v = [states[float(t)][1] for t in t_b]
    rows_tau = [tau0 - gamma * (t - t_ref) for t in t_b]  # clock −τ_n + γ_n (t − t_b) continues
    m = len(t_b)
    return {
        "prn": np.tile(np.arange(1, n + 1), m), "glo_freq": np.tile(np.array(GLONASS_FREQ[:n], dtype=np.int8), m),
        "t_b": np.repeat(t_b, n), "r_e": np.concatenate(rows_r), "v_e": np.concatenate(rows_v),
        "a_e": np.tile(a_ls, (m, 1)), "tau_n": np.concatenate(rows_tau), "gamma_n": np.tile(gamma, m),
        "health": np.zeros(n * m, dtype=int), "age_d": np.zeros(n * m, dtype=int),
    }  # fmt: skip


def concat_tables(tables: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Keplerian tables of several systems in one; ``tgd2``/``nav_source`` filled for tables without
    them (NaN, and LNAV for GPS/QZSS rows)."""
    if len(tables) == 1:
        return tables[0]
    out = []
    for t in tables:
        t = dict(t)
        n = len(t["prn"])
        t.setdefault("tgd2", np.full(n, np.nan))
        t.setdefault("nav_source", np.full(n, NAV_SOURCES["LNAV"]))
        out.append(t)
    keys = [k for k in out[0] if all(k in t for t in out)]
    return {k: np.concatenate([np.asarray(t[k]) for t in out]) for k in keys}
