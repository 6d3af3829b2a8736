"""Broadcast Keplerian ephemerides: selection, satellite position/velocity/clock, signal geometry.

Everything is vectorized over rows of (satellite, time) pairs: ``idx`` selects one row of the
ephemeris table (a mapping of ``schema.GROUPS["gnss/ephemeris"]`` columns to arrays) per query.

* Orbit: IS-GPS-200 §20.3.3.4.3, Table 20-IV; velocity is the analytic time derivative of the
  same equations (no finite differences).
* Clock: IS-GPS-200 §20.3.3.3.3.1 (af0..af2 polynomial + relativistic term F·e·√A·sin E) and
  the group delay of the signal tracked (:func:`group_delay_s`: GPS/QZSS T_GD scaled by
  (f_L1/f)², IS-GPS-200 §20.3.3.3.3.2; Galileo BGD, OS SIS ICD §5.1.5; BeiDou TGD1/TGD2,
  BDS-SIS-ICD §5.2.4.10).
* Geometry (system-agnostic): transmit time from the pseudorange, Earth rotation during the
  signal travel time (Sagnac), geometric range and line of sight, and the exact range rate
  (:func:`range_rate`), the one model SPP and the tightly coupled filter share.

The orbit code is the same for every Keplerian broadcast message (GPS LNAV, QZSS, Galileo
F/I-NAV, BeiDou D1/D2); only the constants differ and are looked up by ``system`` code in
:data:`KEPLER_CONSTANTS`. BeiDou GEO satellites (PRN 1–5 and 59–63) follow BDS-SIS-ICD
§5.2.4.12: the orbit is computed in an inertial-like frame (node without the −ω_e·t_k term),
then rotated by R_X(−5°) and R_Z(ω_e·t_k); the velocity is the analytic derivative of that.

BeiDou time: the table's ``t_oe``/``t_oc`` are GPS seconds (BDT + 14 s), so the orbit and clock,
which only use t − t_oe and t − t_oc, need no conversion. The one place BDT seconds of week enter
is the node term −ω_e·t_oe: it is computed here from ``t_oe`` as (t_oe − 14 s) mod 1 week, so it
does not depend on which time scale a decoder put in the ``toe`` column. GLONASS orbits are in
``gnss/glonass.py``; system time offsets are discussed in ``gnss/timesys.py``.

Time precision: absolute GPS seconds (float64, ~1e9 s) resolve ~0.12 µs. Internally the orbit is
evaluated from ``t - t_oe`` so the transmit time ``t_rx - psr/c - dt_sv`` keeps full precision.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from insgnss_cli.gnss.group_delay import group_delay_s
from insgnss_cli.gnss.timesys import BDT_MINUS_GPS_S
from insgnss_cli.schema import SYSTEMS

C_LIGHT = 299792458.0  # m/s, IS-GPS-200 §20.3.4.3

_KEPLER_TOL = 1e-14  # rad
_KEPLER_MAX_ITER = 30
_SAGNAC_MAX_ITER = 10


@dataclass(frozen=True)
class KeplerConstants:
    """Constants of one system's broadcast orbit model."""

    gm: float  # m^3/s^2, Earth gravitational constant used by the fit
    omega_e: float  # rad/s, Earth rotation rate
    f_rel: float  # s/m^0.5, relativistic clock constant F = -2·√GM / c²


GPS_CONSTANTS = KeplerConstants(3.986005e14, 7.2921151467e-5, -4.442807633e-10)  # IS-GPS-200 §20.3.3.4.3
GALILEO_CONSTANTS = KeplerConstants(3.986004418e14, 7.2921151467e-5, -4.442807309e-10)  # Galileo OS ICD §5.1
BEIDOU_CONSTANTS = KeplerConstants(3.986004418e14, 7.2921150e-5, -4.442807309e-10)  # BDS-SIS-ICD §5.2.4

KEPLER_CONSTANTS: dict[int, KeplerConstants] = {
    SYSTEMS["GPS"]: GPS_CONSTANTS,
    SYSTEMS["QZSS"]: GPS_CONSTANTS,  # IS-QZSS-PNT uses the GPS values
    SYSTEMS["GALILEO"]: GALILEO_CONSTANTS,
    SYSTEMS["BEIDOU"]: BEIDOU_CONSTANTS,
}
OMEGA_E_GLONASS = 7.292115e-5  # rad/s, GLONASS ICD 5.1 §3.1.3 (PZ-90)
# Earth rotation rate for the Sagnac correction, every system with an orbit model
EARTH_RATE: dict[int, float] = {
    **{k: c.omega_e for k, c in KEPLER_CONSTANTS.items()},
    SYSTEMS["GLONASS"]: OMEGA_E_GLONASS,
    SYSTEMS["SBAS"]: GPS_CONSTANTS.omega_e,
}
BDS_GEO_TILT_RAD = np.deg2rad(-5.0)  # BDS-SIS-ICD §5.2.4.12: R_X(−5°)

# Columns the orbit/clock model reads (gathered once per query batch).
_MODEL_COLUMNS = (
    "system", "toe", "t_oe", "t_oc", "af0", "af1", "af2", "crs", "crc", "cus", "cuc", "cis", "cic",
    "delta_n", "m0", "e", "sqrt_a", "omega0", "i0", "omega", "omega_dot", "idot", "tgd", "prn",
)  # fmt: skip
_OPTIONAL_COLUMNS = {"tgd2": np.nan, "nav_source": -1.0}


@dataclass
class SatState:
    """Satellite state at the given GPS times, ECEF (WGS84) at those same times."""

    r_e: np.ndarray  # (N, 3) m
    v_e: np.ndarray  # (N, 3) m/s, ECEF-relative velocity
    clock_bias_s: np.ndarray  # (N,) s, satellite clock offset (incl. relativity, minus TGD if applied)
    clock_drift_s_s: np.ndarray  # (N,) s/s


@dataclass
class Geometry:
    """Satellites as seen by a receiver: everything in the ECEF frame of the reception time."""

    t_tx: np.ndarray  # (N,) GPS s, transmit time
    r_sat_e: np.ndarray  # (N, 3) m, satellite position at t_tx rotated into ECEF at reception
    v_sat_e: np.ndarray  # (N, 3) m/s, satellite ECEF velocity, rotated likewise
    clock_bias_s: np.ndarray  # (N,) s
    clock_drift_s_s: np.ndarray  # (N,) s/s
    rho: np.ndarray  # (N,) m, geometric range
    los_e: np.ndarray  # (N, 3) unit vector receiver → satellite
    omega_e: np.ndarray  # (N,) rad/s, the Earth rate of each row's system


def constants_for(system: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-row (gm, omega_e, f_rel) for an array of system codes; unknown systems raise KeyError."""
    system = np.asarray(system)
    out = np.empty((3, system.size))
    for code in np.unique(system):
        if int(code) not in KEPLER_CONSTANTS:
            raise KeyError(f"no Keplerian broadcast model for system code {int(code)}")
        k = KEPLER_CONSTANTS[int(code)]
        out[:, system.ravel() == code] = np.array([[k.gm], [k.omega_e], [k.f_rel]])
    return out[0], out[1], out[2]


def earth_rate_for(system: np.ndarray) -> np.ndarray:
    """Per-row Earth rotation rate (rad/s) of each row's system (GLONASS and SBAS included)."""
    system = np.asarray(system)
    out = np.empty(system.shape)
    for code in np.unique(system):
        if int(code) not in EARTH_RATE:
            raise KeyError(f"no Earth rotation rate for system code {int(code)}")
        out[system == code] = EARTH_RATE[int(code)]
    return out


def is_beidou_geo(system: np.ndarray, prn: np.ndarray) -> np.ndarray:
    """BeiDou GEO satellites: PRN 1–5 and 59–63 (BDS-SIS-ICD §5.2.4.12 applies to them)."""
    prn = np.asarray(prn)
    return (np.asarray(system) == SYSTEMS["BEIDOU"]) & ((prn <= 5) | (prn >= 59))


def _rows(eph: Mapping[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
    """The model columns of the selected ephemeris rows."""
    idx = np.asarray(idx, dtype=np.int64)
    if np.any(idx < 0):
        raise ValueError("ephemeris index < 0 (no ephemeris for some queries): filter with the select mask")
    rows = {k: np.asarray(eph[k])[idx].astype(np.float64) for k in _MODEL_COLUMNS}
    for k, default in _OPTIONAL_COLUMNS.items():
        rows[k] = np.asarray(eph[k])[idx].astype(np.float64) if k in eph else np.full(len(idx), default)
    bds = rows["system"] == SYSTEMS["BEIDOU"]
    # seconds of week of t_oe in the system's own time (the node term −ω_e·t_oe)
    rows["toe_sys"] = np.where(bds, np.mod(rows["t_oe"] + BDT_MINUS_GPS_S, 604800.0), rows["toe"])
    rows["geo"] = is_beidou_geo(rows["system"], rows["prn"])
    return rows


# ---------------------------------------------------------------------------------------------
# Ephemeris selection


def select_ephemeris(
    eph: Mapping[str, np.ndarray],
    system: np.ndarray,
    prn: np.ndarray,
    t: np.ndarray,
    margin_s: float = 300.0,
) -> tuple[np.ndarray, np.ndarray]:
    """For each query (system, prn, t) the healthy ephemeris row with the smallest |t − t_oe|.

    Valid when |t − t_oe| ≤ fit_interval/2 + ``margin_s`` (fit interval 4 h when absent or 0,
    IS-GPS-200 §20.3.3.4.3.1). Rows with equal t_oe (a re-upload with a new IODE) are resolved
    in favour of the later row of the table, i.e. the latest IODE received (decoders append in
    reception order). Returns ``(idx, found)``: idx is −1 where ``found`` is False.
    """
    system, prn, t = np.broadcast_arrays(np.asarray(system), np.asarray(prn), np.asarray(t, dtype=float))
    n_eph = len(eph["prn"])
    idx = np.full(t.shape, -1, dtype=np.int64)
    if n_eph == 0 or t.size == 0:
        return idx, idx >= 0
    healthy = np.flatnonzero(np.asarray(eph["health"]) == 0)
    key = np.asarray(eph["system"]).astype(np.int64)[healthy] * 4096 + np.asarray(eph["prn"])[healthy]
    t_oe = np.asarray(eph["t_oe"], dtype=float)[healthy]
    order = np.lexsort((healthy, t_oe, key))  # by key, then t_oe, then table row
    key, t_oe, rows = key[order], t_oe[order], healthy[order]
    last = np.ones(len(rows), dtype=bool)  # keep the last row of each (key, t_oe) run
    last[:-1] = (key[1:] != key[:-1]) | (t_oe[1:] != t_oe[:-1])
    key, t_oe, rows = key[last], t_oe[last], rows[last]
    if len(rows) == 0:
        return idx, idx >= 0

    q_key = system.astype(np.int64) * 4096 + prn.astype(np.int64)
    # lexicographic search on (key, t_oe): split the sorted table into key segments
    seg_lo = np.searchsorted(key, q_key, side="left")
    seg_hi = np.searchsorted(key, q_key, side="right")
    pos = np.empty(t.shape, dtype=np.int64)
    for k in np.unique(q_key):  # one vectorized search per satellite, not per query
        sel = q_key == k
        lo, hi = seg_lo[sel][0], seg_hi[sel][0]
        pos[sel] = lo + np.searchsorted(t_oe[lo:hi], t[sel])
    best_dt = np.full(t.shape, np.inf)
    for cand in (pos - 1, pos):
        ok = (cand >= seg_lo) & (cand < seg_hi)
        c = np.clip(cand, 0, len(rows) - 1)
        dt = np.where(ok, np.abs(t - t_oe[c]), np.inf)
        better = dt < best_dt  # pos-1 first: ties go to the earlier t_oe (ephemeris being transmitted)
        idx = np.where(better, rows[c], idx)
        best_dt = np.where(better, dt, best_dt)
    fit = np.asarray(eph["fit_interval_h"], dtype=float)[np.clip(idx, 0, n_eph - 1)]
    fit = np.where(np.isfinite(fit) & (fit > 0), fit, 4.0)
    found = (idx >= 0) & (best_dt <= fit * 1800.0 + margin_s)
    return np.where(found, idx, -1), found


# ---------------------------------------------------------------------------------------------
# Orbit and clock


def _eccentric_anomaly(m: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Solve Kepler's equation M = E − e sin E by Newton iteration (IS-GPS-200 Table 20-IV)."""
    ecc = m.copy()
    for _ in range(_KEPLER_MAX_ITER):
        step = (ecc - e * np.sin(ecc) - m) / (1.0 - e * np.cos(ecc))
        ecc -= step
        if not np.any(np.abs(step) > _KEPLER_TOL):
            break
    return ecc


def _anomaly(rows: dict[str, np.ndarray], tk: np.ndarray, gm: np.ndarray):
    """Semi-major axis, corrected mean motion, E and dE/dt at tk = t − t_oe (Table 20-IV)."""
    a = rows["sqrt_a"] ** 2  # A = (√A)²
    n = np.sqrt(gm / a**3) + rows["delta_n"]  # n = n0 + Δn
    ecc = _eccentric_anomaly(rows["m0"] + n * tk, rows["e"])  # M_k = M0 + n t_k
    ecc_dot = n / (1.0 - rows["e"] * np.cos(ecc))  # dE/dt
    return a, ecc, ecc_dot


def _clock(rows, tk, ecc, ecc_dot, f_rel, gd) -> tuple[np.ndarray, np.ndarray]:
    """Satellite clock offset and drift (IS-GPS-200 §20.3.3.3.3.1); ``gd`` the group delay subtracted."""
    dt_c = tk + (rows["t_oe"] - rows["t_oc"])  # t − t_oc
    rel = f_rel * rows["e"] * rows["sqrt_a"]  # Δt_r = F e √A sin E_k
    bias = rows["af0"] + dt_c * (rows["af1"] + dt_c * rows["af2"]) + rel * np.sin(ecc)
    bias = bias - gd  # e.g. (Δt_SV)_L1 = Δt_SV − T_GD
    drift = rows["af1"] + 2.0 * rows["af2"] * dt_c + rel * np.cos(ecc) * ecc_dot
    return bias, drift


def _orbit(rows, tk, a, ecc, ecc_dot, omega_e) -> tuple[np.ndarray, np.ndarray]:
    """ECEF position (IS-GPS-200 Table 20-IV) and its analytic time derivative."""
    e = rows["e"]
    sq = np.sqrt(1.0 - e * e)
    one_minus = 1.0 - e * np.cos(ecc)
    nu = np.arctan2(sq * np.sin(ecc), np.cos(ecc) - e)  # true anomaly ν_k
    nu_dot = ecc_dot * sq / one_minus
    phi = nu + rows["omega"]  # argument of latitude Φ_k = ν_k + ω
    s2, c2 = np.sin(2.0 * phi), np.cos(2.0 * phi)
    # second-harmonic perturbations δu, δr, δi and their rates
    u = phi + rows["cus"] * s2 + rows["cuc"] * c2
    r = a * one_minus + rows["crs"] * s2 + rows["crc"] * c2
    inc = rows["i0"] + rows["idot"] * tk + rows["cis"] * s2 + rows["cic"] * c2
    u_dot = nu_dot * (1.0 + 2.0 * (rows["cus"] * c2 - rows["cuc"] * s2))
    r_dot = a * e * np.sin(ecc) * ecc_dot + 2.0 * nu_dot * (rows["crs"] * c2 - rows["crc"] * s2)
    inc_dot = rows["idot"] + 2.0 * nu_dot * (rows["cis"] * c2 - rows["cic"] * s2)
    # position in the orbital plane
    xp, yp = r * np.cos(u), r * np.sin(u)
    xp_dot = r_dot * np.cos(u) - yp * u_dot
    yp_dot = r_dot * np.sin(u) + xp * u_dot
    # corrected longitude of ascending node Ω_k = Ω0 + (Ω̇ − Ω̇e) t_k − Ω̇e t_oe
    # (BeiDou GEO: Ω_k = Ω0 + Ω̇ t_k − Ω̇e t_oe, BDS-SIS-ICD §5.2.4.12)
    geo = rows["geo"]
    node_rate = rows["omega_dot"] - np.where(geo, 0.0, omega_e)
    node = rows["omega0"] + node_rate * tk - omega_e * rows["toe_sys"]
    cn, sn, ci, si = np.cos(node), np.sin(node), np.cos(inc), np.sin(inc)
    x = xp * cn - yp * ci * sn
    y = xp * sn + yp * ci * cn
    z = yp * si
    vx = xp_dot * cn - yp_dot * ci * sn + yp * si * sn * inc_dot - y * node_rate
    vy = xp_dot * sn + yp_dot * ci * cn - yp * si * cn * inc_dot + x * node_rate
    vz = yp_dot * si + yp * ci * inc_dot
    if np.any(geo):
        x, y, z, vx, vy, vz = _beidou_geo_rotation(geo, tk, omega_e, x, y, z, vx, vy, vz)
    return np.stack((x, y, z), axis=-1), np.stack((vx, vy, vz), axis=-1)


def _beidou_geo_rotation(geo, tk, omega_e, x, y, z, vx, vy, vz):
    """BDS-SIS-ICD §5.2.4.12: r = R_Z(ω_e t_k) R_X(−5°) r_GK on the GEO rows, with the analytic
    velocity R_Z R_X v_GK + (dR_Z/dt) R_X r_GK."""
    cf, sf = np.cos(BDS_GEO_TILT_RAD), np.sin(BDS_GEO_TILT_RAD)
    # R_X(φ) = [[1, 0, 0], [0, cos φ, sin φ], [0, −sin φ, cos φ]]
    y1, z1 = cf * y + sf * z, -sf * y + cf * z
    vy1, vz1 = cf * vy + sf * vz, -sf * vy + cf * vz
    th = omega_e * tk
    cz, sz = np.cos(th), np.sin(th)
    # R_Z(θ) = [[cos θ, sin θ, 0], [−sin θ, cos θ, 0], [0, 0, 1]]
    x2, y2 = cz * x + sz * y1, -sz * x + cz * y1
    vx2 = cz * vx + sz * vy1 + omega_e * y2
    vy2 = -sz * vx + cz * vy1 - omega_e * x2
    return (np.where(geo, x2, x), np.where(geo, y2, y), np.where(geo, z1, z),
            np.where(geo, vx2, vx), np.where(geo, vy2, vy), np.where(geo, vz1, vz))


def _group_delay(rows, apply_tgd: bool, signal) -> np.ndarray | float:
    return group_delay_s(rows, rows["system"].astype(np.int64), signal) if apply_tgd else 0.0


def _state_at(rows: dict[str, np.ndarray], tk: np.ndarray, apply_tgd: bool, signal=None) -> SatState:
    gm, omega_e, f_rel = constants_for(rows["system"])
    a, ecc, ecc_dot = _anomaly(rows, tk, gm)
    r, v = _orbit(rows, tk, a, ecc, ecc_dot, omega_e)
    bias, drift = _clock(rows, tk, ecc, ecc_dot, f_rel, _group_delay(rows, apply_tgd, signal))
    return SatState(r, v, bias, drift)


def sat_state(
    eph: Mapping[str, np.ndarray], idx: np.ndarray, t: np.ndarray, apply_tgd: bool = True,
    signal: bytes | np.ndarray | None = None,
) -> SatState:
    """Position, velocity (ECEF at time t), clock bias and drift of ephemeris rows ``idx`` at GPS time t.

    ``apply_tgd`` subtracts the group delay of ``signal`` (:func:`group_delay_s`; None: each
    system's default signal, T_GD for GPS L1 C/A): the clock as seen by a single-frequency user.
    """
    rows = _rows(eph, idx)
    return _state_at(rows, np.asarray(t, dtype=float) - rows["t_oe"], apply_tgd, signal)


def sat_clock(
    eph: Mapping[str, np.ndarray], idx: np.ndarray, t: np.ndarray, apply_tgd: bool = True,
    signal: bytes | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Satellite clock bias (s) and drift (s/s) at GPS time t (IS-GPS-200 §20.3.3.3.3)."""
    rows = _rows(eph, idx)
    tk = np.asarray(t, dtype=float) - rows["t_oe"]
    gm, _, f_rel = constants_for(rows["system"])
    _, ecc, ecc_dot = _anomaly(rows, tk, gm)
    return _clock(rows, tk, ecc, ecc_dot, f_rel, _group_delay(rows, apply_tgd, signal))


# ---------------------------------------------------------------------------------------------
# Signal geometry (system-agnostic)


def sagnac_rotate(r_sat_e: np.ndarray, r_rx_e: np.ndarray, omega_e: np.ndarray, n_iter: int = 3):
    """Vectorized Earth-rotation correction: the satellite position r_sat (ECEF at transmit time)
    rotated into the ECEF frame of reception, R3(ω_e τ) r_sat with τ = ρ/c. Each pass shrinks the
    error by ω_e|r_s|/c ≈ 6e-6, so 3 passes are exact to float64. The arrays broadcast against
    each other (e.g. satellites (N, 3) and receivers (M, 1, 3): (M, N)). Returns (r_rot, theta, rho)."""
    r_sat = np.asarray(r_sat_e, dtype=float)
    r_rx = np.asarray(r_rx_e, dtype=float)
    x, y, z = r_sat[..., 0], r_sat[..., 1], r_sat[..., 2]
    dz = z - r_rx[..., 2]
    rho = np.sqrt((x - r_rx[..., 0]) ** 2 + (y - r_rx[..., 1]) ** 2 + dz**2)
    for _ in range(n_iter):
        theta = omega_e * rho / C_LIGHT
        c, s = np.cos(theta), np.sin(theta)
        xr, yr = c * x + s * y, -s * x + c * y
        rho = np.sqrt((xr - r_rx[..., 0]) ** 2 + (yr - r_rx[..., 1]) ** 2 + dz**2)
    r_rot = np.empty(rho.shape + (3,))
    r_rot[..., 0], r_rot[..., 1], r_rot[..., 2] = xr, yr, z
    return r_rot, theta, rho


def signal_geometry(t_tx: np.ndarray, sat: SatState, system: np.ndarray, r_rx_e: np.ndarray) -> Geometry:
    """Range and line of sight from receiver position(s) ``r_rx_e`` ((3,) or (N, 3)) to satellites
    whose state ``sat`` is given at their transmit times, with the Earth-rotation correction.
    Receivers (M, 1, 3) give the geometry of M candidate positions at once ((M, N) rows; the
    satellite times, clocks and Earth rates stay (N,))."""
    omega_e = earth_rate_for(system)
    r_rx = np.asarray(r_rx_e, dtype=float)
    r_rot, theta, rho = sagnac_rotate(sat.r_e, r_rx, omega_e)
    c, s = np.cos(theta), np.sin(theta)
    v = np.asarray(sat.v_e, dtype=float)
    v_rot = np.empty(r_rot.shape)
    v_rot[..., 0], v_rot[..., 1], v_rot[..., 2] = c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]
    los = (r_rot - r_rx) / rho[..., None]
    t_tx = np.asarray(t_tx, float)
    return Geometry(t_tx, r_rot, v_rot, sat.clock_bias_s, sat.clock_drift_s_s, rho, los, omega_e)


def range_rate(
    r_sat_e: np.ndarray, v_sat_e: np.ndarray, r_rx_e: np.ndarray, v_rx_e: np.ndarray, omega_e: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Exact rate of the light-time range ρ(t) = |R3(ω_e τ) r_s(t − τ) − r_r(t)|, τ = ρ/c, with
    respect to the true reception time t (no clock terms).

    Inputs, vectorized over rows: satellite position and ECEF velocity at the transmit time, both
    already rotated into the ECEF frame of reception (``Geometry.r_sat_e``/``v_sat_e``); receiver
    ECEF position and velocity at reception; each row's Earth rate. Differentiating ρ (with
    dR3(θ)/dθ·r = −ẑ×R3(θ)r and τ̇ = ρ̇/c):

        ρ̇ = e·(V − v_r) / (1 + e·W/c),  W = V + ω_e ẑ × S

    with e the unit line of sight receiver → satellite, S, V the rotated satellite position and
    velocity, W the satellite's inertial velocity in reception axes. No separate Sagnac-rate term:
    the rotation is already in S and V. Returns ``(rate, d_rate_d_v_rx)``: the range rate (N,)
    and its partial derivative with respect to the receiver velocity (N, 3) = −e/(1 + e·W/c).
    """
    s = np.asarray(r_sat_e, dtype=float)
    v = np.asarray(v_sat_e, dtype=float)
    r = np.asarray(r_rx_e, dtype=float)
    vr = np.asarray(v_rx_e, dtype=float)
    om = np.asarray(omega_e, dtype=float)
    d = s - r
    e = d / np.linalg.norm(d, axis=-1, keepdims=True)
    w = np.array(np.broadcast_to(v, np.broadcast_shapes(v.shape, s.shape)))  # W = V + ω_e ẑ × S
    w[..., 0] -= om * s[..., 1]
    w[..., 1] += om * s[..., 0]
    scale = 1.0 + np.sum(e * w, axis=-1) / C_LIGHT
    rate = np.sum(e * (v - vr), axis=-1) / scale
    return rate, -e / scale[..., None]


def transmit_state(
    eph: Mapping[str, np.ndarray],
    idx: np.ndarray,
    t_rx: np.ndarray,
    psr: np.ndarray,
    apply_tgd: bool = True,
    n_iter: int = 3,
    signal: bytes | np.ndarray | None = None,
) -> tuple[np.ndarray, SatState]:
    """Transmit time and satellite state from the receiver time tag and the pseudorange.

    t_tx = t_rx − psr/c − Δt_SV(t_tx) (IS-GPS-200 §20.3.3.3.3.1, iterated: Δt_SV changes by
    < 1e-14 s after two passes). Independent of the receiver clock bias, because psr is
    measured against the receiver clock. Satellite state is in ECEF at t_tx (not rotated).
    ``signal``: the signal(s) of the pseudoranges, for the group delay (:func:`group_delay_s`).
    """
    rows = _rows(eph, idx)
    gm, _, f_rel = constants_for(rows["system"])
    gd = _group_delay(rows, apply_tgd, signal)
    tk_sv = (np.asarray(t_rx, dtype=float) - rows["t_oe"]) - np.asarray(psr, dtype=float) / C_LIGHT
    tk = tk_sv
    for _ in range(n_iter):
        _, ecc, ecc_dot = _anomaly(rows, tk, gm)
        bias, _ = _clock(rows, tk, ecc, ecc_dot, f_rel, gd)
        tk = tk_sv - bias
    return rows["t_oe"] + tk, _state_at(rows, tk, apply_tgd, signal)


def transmit_geometry(
    eph: Mapping[str, np.ndarray],
    idx: np.ndarray,
    t_rx: np.ndarray,
    psr: np.ndarray,
    r_rx_e: np.ndarray,
    apply_tgd: bool = True,
    signal: bytes | np.ndarray | None = None,
) -> Geometry:
    """Satellite positions at transmit time (from the pseudorange) rotated into the ECEF frame of
    reception, geometric ranges and lines of sight from the (approximate) receiver position."""
    t_tx, sat = transmit_state(eph, idx, t_rx, psr, apply_tgd, signal=signal)
    return signal_geometry(t_tx, sat, np.asarray(eph["system"])[np.asarray(idx)], r_rx_e)


def light_time_geometry(
    eph: Mapping[str, np.ndarray],
    idx: np.ndarray,
    t_rx_true: np.ndarray,
    r_rx_e: np.ndarray,
    apply_tgd: bool = True,
    tol_m: float = 1e-6,
    signal: bytes | np.ndarray | None = None,
) -> Geometry:
    """Exact light-time solution for a receiver at a known position and *true* GPS reception
    time (for simulation and checks): τ = |R3(ω_e τ)·r_sat(t − τ) − r_rx| / c, iterated with
    the satellite re-evaluated at t − τ until the range changes by < ``tol_m``."""
    rows = _rows(eph, idx)
    tk_rx = np.asarray(t_rx_true, dtype=float) - rows["t_oe"]
    r_rx = np.broadcast_to(np.asarray(r_rx_e, dtype=float), (len(tk_rx), 3))
    tau = np.full(len(tk_rx), 0.075)
    for _ in range(_SAGNAC_MAX_ITER):
        sat = _state_at(rows, tk_rx - tau, apply_tgd, signal)
        geo = signal_geometry(rows["t_oe"] + tk_rx - tau, sat, rows["system"].astype(np.int64), r_rx)
        converged = np.all(np.abs(geo.rho - C_LIGHT * tau) < tol_m)
        tau = geo.rho / C_LIGHT
        if converged:
            break
    return geo


# ---------------------------------------------------------------------------------------------
# A nominal constellation (tests, benchmarks, simulation)


def nominal_gps_ephemeris(
    t_oe: float, n_planes: int = 6, per_plane: int = 5, seed: int = 0, fit_interval_h: float = 4.0
) -> dict[str, np.ndarray]:
    """A GPS-like constellation as an ephemeris table (all ``gnss/ephemeris`` columns), one row
    per satellite with reference time ``t_oe``: 55° inclination, √A ≈ 5153.6 m^0.5, small random
    eccentricities, harmonic corrections and clock terms of realistic size (seeded)."""
    rng = np.random.default_rng(seed)
    n = n_planes * per_plane
    plane, slot = np.divmod(np.arange(n), per_plane)
    week = int(t_oe // 604800.0)
    toe = t_oe - week * 604800.0

    def u(lo: float, hi: float) -> np.ndarray:
        return rng.uniform(lo, hi, n)

    cols: dict[str, np.ndarray] = {
        "system": np.full(n, SYSTEMS["GPS"]), "prn": np.arange(1, n + 1), "week": np.full(n, week),
        "toe": np.full(n, toe), "toc": np.full(n, toe), "t_oe": np.full(n, t_oe), "t_oc": np.full(n, t_oe),
        "af0": u(-3e-4, 3e-4), "af1": u(-5e-12, 5e-12), "af2": np.zeros(n),
        "crs": u(-100, 100), "crc": u(150, 300), "cus": u(-1e-5, 1e-5), "cuc": u(-1e-5, 1e-5),
        "cis": u(-2e-7, 2e-7), "cic": u(-2e-7, 2e-7), "delta_n": u(4e-9, 5.5e-9),
        "m0": np.angle(np.exp(1j * (2 * np.pi * slot / per_plane + np.pi / per_plane * plane / n_planes))),
        "e": u(0.002, 0.02), "sqrt_a": u(5153.5, 5153.8),
        "omega0": np.angle(np.exp(1j * (2 * np.pi * plane / n_planes + u(-0.05, 0.05)))),
        "i0": np.deg2rad(55.0) + u(-0.02, 0.02), "omega": u(-np.pi, np.pi),
        "omega_dot": u(-8.5e-9, -7.5e-9), "idot": u(-5e-10, 5e-10), "tgd": u(-1.5e-8, 5e-9),
        "iode": np.arange(n) % 256, "iodc": np.arange(n) % 256, "health": np.zeros(n, dtype=int),
        "ura_m": np.full(n, 2.0), "fit_interval_h": np.full(n, fit_interval_h),
    }  # fmt: skip
    return cols
