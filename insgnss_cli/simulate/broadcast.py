"""Broadcast ephemerides as receivers log them: a new set per satellite at each system's cadence.

The simulated orbit and clock of a Keplerian satellite are *defined* by one reference row (the
nominal constellation of ``gnss/ephemeris.py`` / ``simulate/constellations.py``, its t_oe in the
middle of the drive). The broadcast sets are that same orbit re-expressed at the issue times
t_oe' = t_oe + Δ, exactly:

* GPS, Galileo, BeiDou MEO/IGSO (IS-GPS-200 Table 20-IV; BDS-SIS-ICD §5.2.4.12): M0' = M0 + n Δ
  (n = √(μ/A³) + Δn), i0' = i0 + IDOT Δ, Ω0' = Ω0 + (Ω̇ − ω_e) Δ + ω_e (toe' − toe) (toe in the
  system's seconds of week), every other orbital element unchanged: each set gives the same
  position at every time as the reference row (float64 rounding, < 1 µm).
* BeiDou GEO (§5.2.4.12: r = R_Z(ω_e t_k) R_X(−5°) r_GK): the GK frame turns with t_oe about the
  tilted pole, r_GK' = R_X(5°) R_Z(ω_e Δ) R_X(−5°) r_GK, so a set is exact only for a fixed Kepler
  ellipse: the simulated GEO rows have no harmonic terms, Ω̇ = IDOT = 0 in their GK frame, and
  their (i, Ω, ω) are recomputed in the new frame from the orbit's perigee and normal vectors.
* Clock: af0..af2 re-expanded about t_oc' = t_oe' (the same polynomial).

Issue times (``CADENCE_S``): GPS every 2 h, Galileo 10 min, BeiDou 1 h (on its BDT grid), each
set's t_oe on the grid and *before* the first epoch it serves, so that RTKLIB (which refuses a
Galileo set whose t_oe is after the epoch) and receivers that keep the latest set agree: the first
set's t_oe is the last grid point at least 1 s before the first epoch. GLONASS
(``constellations.glonass_t_b``): t_b every 30 min, the first at or before the first epoch.
"""

from __future__ import annotations

import math

import numpy as np

from insgnss_cli.gnss.ephemeris import KEPLER_CONSTANTS, is_beidou_geo
from insgnss_cli.gnss.timesys import BDT_MINUS_GPS_S
from insgnss_cli.schema import SYSTEMS

WEEK = 604800.0
CADENCE_S = {SYSTEMS["GPS"]: 7200.0, SYSTEMS["GALILEO"]: 600.0, SYSTEMS["BEIDOU"]: 3600.0}
IOD_MODULO = {SYSTEMS["GPS"]: 256, SYSTEMS["GALILEO"]: 1024, SYSTEMS["BEIDOU"]: 256}
FIT_INTERVAL_H = 4.0
GEO_TILT_RAD = np.deg2rad(5.0)


def issue_times(system: int, t_first: float, t_last: float) -> np.ndarray:
    """t_oe (GPS s) of the sets serving epochs [t_first, t_last]: grid points of the system's time,
    the first the last one ≤ t_first − 1 s."""
    cadence = CADENCE_S[system]
    shift = BDT_MINUS_GPS_S if system == SYSTEMS["BEIDOU"] else 0.0  # the BDT grid
    k0 = math.floor((t_first - 1.0 + shift) / cadence)
    k1 = math.floor((t_last + shift) / cadence)
    return cadence * np.arange(k0, max(k1, k0) + 1) - shift


def _rot_x(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])  # BDS-SIS-ICD R_X


def _rot_z(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    out = np.zeros(np.shape(theta) + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1], out[..., 2, 2] = c, s, -s, c, 1.0
    return out  # BDS-SIS-ICD R_Z


def _orbit_axes(node: np.ndarray, inc: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Perigee direction P and orbit normal W (N, 3) of (Ω, i, ω) in the frame they are given in."""
    cn, sn, ci, si, cw, sw = np.cos(node), np.sin(node), np.cos(inc), np.sin(inc), np.cos(omega), np.sin(omega)
    p = np.stack((cn * cw - sn * sw * ci, sn * cw + cn * sw * ci, sw * si), axis=-1)
    w = np.stack((sn * si, -cn * si, ci), axis=-1)
    return p, w


def _elements(p: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Ω, i, ω) of a perigee direction P and orbit normal W."""
    inc = np.arccos(np.clip(w[:, 2], -1.0, 1.0))
    node = np.arctan2(w[:, 0], -w[:, 1])
    n_vec = np.stack((np.cos(node), np.sin(node), np.zeros(len(node))), axis=-1)
    omega = np.arctan2(np.einsum("ij,ij->i", p, np.cross(w, n_vec)), np.einsum("ij,ij->i", p, n_vec))
    return node, inc, omega


def _wrap(x: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * np.asarray(x, dtype=float)))


def reissue(ref: dict[str, np.ndarray], t_oe_new: float, k: int) -> dict[str, np.ndarray]:
    """The reference rows ``ref`` (one system) re-expressed at reference time ``t_oe_new`` (GPS s);
    ``k`` numbers the set (its issue of data)."""
    system = int(np.asarray(ref["system"])[0])
    const = KEPLER_CONSTANTS[system]
    out = {key: np.array(v, copy=True) for key, v in ref.items()}
    n = len(out["prn"])
    t_oe = np.asarray(ref["t_oe"], dtype=float)
    delta = t_oe_new - t_oe
    sow = (lambda t: np.mod(t + BDT_MINUS_GPS_S, WEEK)) if system == SYSTEMS["BEIDOU"] else \
        (lambda t: t - np.floor(t / WEEK) * WEEK)  # fmt: skip
    toe_old, toe_new = sow(t_oe), sow(np.full(n, t_oe_new))
    a = np.asarray(ref["sqrt_a"], dtype=float) ** 2
    mean_motion = np.sqrt(const.gm / a**3) + ref["delta_n"]
    out["m0"] = _wrap(ref["m0"] + mean_motion * delta)
    out["i0"] = ref["i0"] + ref["idot"] * delta
    out["omega0"] = _wrap(ref["omega0"] + (ref["omega_dot"] - const.omega_e) * delta
                          + const.omega_e * (toe_new - toe_old))
    geo = is_beidou_geo(np.asarray(ref["system"]), np.asarray(ref["prn"]))
    if np.any(geo):
        # GK frame of the new t_oe: r_GK' = R_X(5°) R_Z(ω_e Δ) R_X(−5°) r_GK (module docstring)
        node_k = ref["omega0"][geo] - const.omega_e * toe_old[geo]  # Ω_k at t_k = 0 (Ω̇ = 0)
        p, w = _orbit_axes(node_k, ref["i0"][geo], ref["omega"][geo])
        q = _rot_x(GEO_TILT_RAD) @ _rot_z(const.omega_e * delta[geo]) @ _rot_x(-GEO_TILT_RAD)
        node_new, inc_new, omega_new = _elements(np.einsum("nij,nj->ni", q, p), np.einsum("nij,nj->ni", q, w))
        out["omega0"][geo] = _wrap(node_new + const.omega_e * toe_new[geo])
        out["i0"][geo], out["omega"][geo] = inc_new, omega_new
    dt_c = t_oe_new - np.asarray(ref["t_oc"], dtype=float)  # clock polynomial about the new t_oc
    out["af0"] = ref["af0"] + dt_c * (ref["af1"] + dt_c * ref["af2"])
    out["af1"] = ref["af1"] + 2.0 * ref["af2"] * dt_c
    out["t_oe"] = out["t_oc"] = np.full(n, t_oe_new)
    out["toe"] = out["toc"] = toe_new
    out["week"] = np.full(n, int(t_oe_new // WEEK))
    iod = (np.asarray(ref["iode"]) + k) % IOD_MODULO[system]
    out["iode"], out["iodc"] = iod, iod.copy()
    out["fit_interval_h"] = np.full(n, FIT_INTERVAL_H)
    return out


def broadcast_sets(ref: dict[str, np.ndarray], t_first: float, t_last: float) -> dict[str, np.ndarray]:
    """Every system's sets over [t_first, t_last] (rows by set, then as in ``ref``)."""
    system = np.asarray(ref["system"])
    parts = []
    for sysc in [int(s) for s in dict.fromkeys(system.tolist())]:
        rows = {key: np.asarray(v)[system == sysc] for key, v in ref.items()}
        for k, t_oe in enumerate(issue_times(sysc, t_first, t_last)):
            parts.append(reissue(rows, float(t_oe), k))
    if not parts:
        return ref
    return {key: np.concatenate([p[key] for p in parts]) for key in ref}


def make_geo_exact(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """BeiDou GEO rows as a fixed Kepler ellipse in their GK frame (no harmonics, Ω̇ = IDOT = 0), the
    condition under which :func:`reissue` is exact for them."""
    geo = is_beidou_geo(np.asarray(cols["system"]), np.asarray(cols["prn"]))
    for key in ("crs", "crc", "cus", "cuc", "cis", "cic", "omega_dot", "idot"):
        cols[key] = np.where(geo, 0.0, cols[key])
    return cols
