"""Propagation corrections and look angles: Klobuchar ionosphere, Saastamoinen troposphere,
elevation/azimuth. Vectorized numpy front ends over compiled scalar kernels; the scalar kernels
(``*_one``) are what the SPP loop calls, so each model exists once.

Decisions:

* Klobuchar (IS-GPS-200 Figure 20-4) returns the L1 group delay in metres. Without broadcast
  parameters :data:`KLOBUCHAR_DEFAULT_ALPHA`/``BETA`` are used (the GPS broadcast set of
  2004-01-01 that RTKLIB ships as its default, a moderate mid-cycle ionosphere).
* Troposphere: Saastamoinen zenith hydrostatic and wet delays (Saastamoinen 1972, in the form
  of Davis et al. 1985 with the gravity correction for latitude and height) from a standard
  atmosphere (p0 = 1013.25 hPa, T0 = 15 °C, lapse 6.5 K/km, relative humidity 50 %), mapped to
  the slant with the RTCA DO-229 (Black & Eisner) function m(el) = 1.001/√(0.002001 + sin²el),
  used for both components. It stays within a few cm of Niell above 10° and needs no tables.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from insgnss_cli.gnss.ephemeris import C_LIGHT
from insgnss_cli.nav.earth import C_e_l, ecef_to_geodetic

GPS_PI = 3.1415926535898  # IS-GPS-200: semicircle conversions in Figure 20-4

# units: s, s/semicircle, s/semicircle², s/semicircle³
KLOBUCHAR_DEFAULT_ALPHA = np.array([0.1118e-07, -0.7451e-08, -0.5961e-07, 0.1192e-06])
KLOBUCHAR_DEFAULT_BETA = np.array([0.1167e06, -0.2294e06, -0.1311e06, 0.1049e07])

STANDARD_REL_HUMIDITY = 0.5


# ---------------------------------------------------------------------------------------------
# Geodetic coordinates and look angles


@njit(cache=True)
def geodetic_one(x: float, y: float, z: float) -> tuple[float, float, float]:
    """Scalar form of :func:`insgnss_cli.nav.earth.ecef_to_geodetic` for the compiled loops."""
    r = np.empty((1, 3))
    r[0, 0], r[0, 1], r[0, 2] = x, y, z
    lat, lon, h = ecef_to_geodetic(r)
    return lat[0], lon[0], h[0]


@njit(cache=True)
def enu_one(lat: float, lon: float, dx: float, dy: float, dz: float) -> tuple[float, float, float]:
    """East, north, up components of an ECEF vector at (lat, lon)."""
    sl, cl, sp, cp = np.sin(lon), np.cos(lon), np.sin(lat), np.cos(lat)
    east = -sl * dx + cl * dy
    north = -sp * cl * dx - sp * sl * dy + cp * dz
    up = cp * cl * dx + cp * sl * dy + sp * dz
    return east, north, up


@njit(cache=True)
def el_az_one(lat: float, lon: float, dx: float, dy: float, dz: float) -> tuple[float, float]:
    """Elevation and azimuth (rad, clockwise from north, [0, 2π)) of the ECEF direction (dx, dy, dz)."""
    east, north, up = enu_one(lat, lon, dx, dy, dz)
    el = np.arctan2(up, np.sqrt(east * east + north * north))
    az = np.arctan2(east, north)
    return el, az + 2.0 * np.pi if az < 0.0 else az


def elevation_azimuth(r_rx_e: np.ndarray, r_sat_e: np.ndarray,
                      lat_lon: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Elevation and azimuth (rad) of satellites (N, 3) seen from receiver ECEF position(s): (3,),
    one per satellite (N, 3), or M receivers at once (M, 1, 3) giving (M, N). ``lat_lon``: the
    receivers' geodetic latitude and longitude (shape ``r_rx_e[..., 0]``) when already known."""
    r_sat = np.asarray(r_sat_e, dtype=float)
    r_rx = np.asarray(r_rx_e, dtype=float)
    if lat_lon is None:
        lat, lon, _ = ecef_to_geodetic(np.ascontiguousarray(r_rx.reshape(-1, 3)))
        lat_lon = lat.reshape(r_rx.shape[:-1]), lon.reshape(r_rx.shape[:-1])
    enu = (C_e_l(*lat_lon) @ (r_sat - r_rx)[..., None])[..., 0]  # eq. 2.18: d_l = C_e_l d_e
    east, north, up = enu[..., 0], enu[..., 1], enu[..., 2]
    el = np.arctan2(up, np.hypot(east, north))
    return el, np.mod(np.arctan2(east, north), 2.0 * np.pi)


def _flat_rows(*values: np.ndarray | float) -> tuple[list[np.ndarray], tuple[int, ...]]:
    """Broadcastable inputs as flat contiguous float rows for the compiled row loops, and their
    common shape (inputs already of that shape are not broadcast again)."""
    arrs = [np.asarray(v, dtype=float) for v in values]
    shape = np.broadcast_shapes(*(a.shape for a in arrs))
    return [np.ascontiguousarray(a if a.shape == shape else np.broadcast_to(a, shape)).ravel() for a in arrs], shape


# ---------------------------------------------------------------------------------------------
# Ionosphere: Klobuchar (IS-GPS-200 Figure 20-4)


@njit(cache=True)
def klobuchar_one(lat: float, lon: float, el: float, az: float, t_gps: float, alpha, beta) -> float:
    """L1 ionospheric group delay (m) — IS-GPS-200 Figure 20-4, angles in rad, t in GPS s."""
    phi_u, lam_u, e_sc = lat / GPS_PI, lon / GPS_PI, el / GPS_PI  # semicircles
    psi = 0.0137 / (e_sc + 0.11) - 0.022  # Earth-centred angle
    phi_i = min(max(phi_u + psi * np.cos(az), -0.416), 0.416)  # IPP latitude
    lam_i = lam_u + psi * np.sin(az) / np.cos(phi_i * GPS_PI)  # IPP longitude
    phi_m = phi_i + 0.064 * np.cos((lam_i - 1.617) * GPS_PI)  # geomagnetic latitude
    t = (4.32e4 * lam_i + t_gps) % 86400.0  # local time, 0 ≤ t < 86400
    amp = max(alpha[0] + phi_m * (alpha[1] + phi_m * (alpha[2] + phi_m * alpha[3])), 0.0)
    per = max(beta[0] + phi_m * (beta[1] + phi_m * (beta[2] + phi_m * beta[3])), 72000.0)
    x = 2.0 * np.pi * (t - 50400.0) / per  # phase (rad)
    f = 1.0 + 16.0 * (0.53 - e_sc) ** 3  # obliquity factor
    if abs(x) < 1.57:
        return C_LIGHT * f * (5e-9 + amp * (1.0 - x * x / 2.0 + x**4 / 24.0))
    return C_LIGHT * f * 5e-9


@njit(cache=True)
def _klobuchar_rows(lat, lon, el, az, t, alpha, beta):
    out = np.empty(lat.size)
    for i in range(lat.size):
        out[i] = klobuchar_one(lat[i], lon[i], el[i], az[i], t[i], alpha, beta)
    return out


def klobuchar_delay(
    lat: np.ndarray,
    lon: np.ndarray,
    el: np.ndarray,
    az: np.ndarray,
    t_gps: np.ndarray,
    alpha: np.ndarray | None = None,
    beta: np.ndarray | None = None,
) -> np.ndarray:
    """Klobuchar L1 slant ionospheric delay (m); broadcastable inputs, angles rad, t GPS s.
    ``alpha``/``beta`` default to :data:`KLOBUCHAR_DEFAULT_ALPHA`/``BETA``."""
    a = np.asarray(KLOBUCHAR_DEFAULT_ALPHA if alpha is None else alpha, dtype=float)
    b = np.asarray(KLOBUCHAR_DEFAULT_BETA if beta is None else beta, dtype=float)
    flat, shape = _flat_rows(lat, lon, el, az, t_gps)
    return _klobuchar_rows(*flat, a, b).reshape(shape)


# ---------------------------------------------------------------------------------------------
# Troposphere: Saastamoinen with a standard atmosphere


@njit(cache=True)
def standard_atmosphere_one(h: float, rel_humidity: float) -> tuple[float, float, float]:
    """Pressure (hPa), temperature (K), water-vapour partial pressure (hPa) at height h (m)."""
    h = min(max(h, -500.0), 11000.0)  # troposphere of the standard atmosphere
    p = 1013.25 * (1.0 - 2.2557e-5 * h) ** 5.2568
    t = 15.0 - 6.5e-3 * h + 273.15
    e = 6.108 * rel_humidity * np.exp((17.15 * t - 4684.0) / (t - 38.45))  # Magnus-type saturation
    return p, t, e


@njit(cache=True)
def saastamoinen_zenith_one(lat: float, h: float, p: float, t: float, e: float) -> tuple[float, float]:
    """Saastamoinen zenith hydrostatic and wet delays (m) from p, e (hPa) and T (K)."""
    h = min(max(h, -500.0), 11000.0)
    zhd = 0.0022768 * p / (1.0 - 0.00266 * np.cos(2.0 * lat) - 0.00028e-3 * h)
    zwd = 0.002277 * (1255.0 / t + 0.05) * e
    return zhd, zwd


@njit(cache=True)
def tropo_mapping_one(el: float) -> float:
    """RTCA DO-229 (Black & Eisner) elevation mapping function."""
    s = np.sin(el)
    return 1.001 / np.sqrt(0.002001 + s * s)


@njit(cache=True)
def tropo_one(lat: float, h: float, el: float, rel_humidity: float) -> float:
    """Slant tropospheric delay (m) with the standard atmosphere; 0 below the horizon."""
    if el <= 0.0:
        return 0.0
    p, t, e = standard_atmosphere_one(h, rel_humidity)
    zhd, zwd = saastamoinen_zenith_one(lat, h, p, t, e)
    return (zhd + zwd) * tropo_mapping_one(el)


@njit(cache=True)
def _tropo_rows(lat, h, el, rh):
    out = np.empty(lat.size)
    for i in range(lat.size):
        out[i] = tropo_one(lat[i], h[i], el[i], rh)
    return out


def tropo_delay(
    lat: np.ndarray, h: np.ndarray, el: np.ndarray, rel_humidity: float = STANDARD_REL_HUMIDITY
) -> np.ndarray:
    """Saastamoinen slant delay (m) with standard-atmosphere meteorology and DO-229 mapping."""
    flat, shape = _flat_rows(lat, h, el)
    return _tropo_rows(*flat, float(rel_humidity)).reshape(shape)


def saastamoinen_zenith(
    lat: float, h: float, rel_humidity: float = STANDARD_REL_HUMIDITY
) -> tuple[float, float]:
    """Zenith hydrostatic and wet delays (m) at (lat, h) with the standard atmosphere."""
    p, t, e = standard_atmosphere_one(float(h), float(rel_humidity))
    return saastamoinen_zenith_one(float(lat), float(h), p, t, e)
