"""WGS84 Earth model: constants, radii, geodetic <-> ECEF, local-level rotations, normal gravity.

Gravity convention (thesis eq. 2.23): the e-frame mechanization integrates
``v_dot_e = C_b_e f_b - 2 Omega_ie_e v_e + g_e`` where ``g_e`` is *gravity* (plumb-line gravity),
i.e. the mass attraction (gravitation) ``G_e`` plus the centrifugal acceleration of the rotating
Earth: ``g_e = G_e - Omega_ie Omega_ie r_e``. :func:`gravity_ecef` returns that ``g_e`` (WGS84
normal gravity); :func:`gravitation_ecef` returns ``G_e`` for inertial-frame uses.

Functions decorated with ``@njit`` take float arrays with the vector in the last axis
(``(3,)`` or ``(N, 3)``) and are callable from Python and from compiled kernels alike.
Angles are radians, lengths metres.
"""

from __future__ import annotations

import numpy as np
from numba import njit

A = 6378137.0  # semi-major axis [m]
F = 1.0 / 298.257223563  # flattening
B = A * (1.0 - F)  # semi-minor axis [m]
E2 = F * (2.0 - F)  # first eccentricity squared
EP2 = E2 / (1.0 - E2)  # second eccentricity squared
OMEGA_IE = 7.292115e-5  # Earth rotation rate [rad/s]
GM = 3.986004418e14  # Earth's gravitational constant [m^3/s^2]
GAMMA_E = 9.7803253359  # normal gravity at the equator [m/s^2]
GAMMA_P = 9.8321849378  # normal gravity at the poles [m/s^2]
K_SOMIGLIANA = B * GAMMA_P / (A * GAMMA_E) - 1.0
M_GRAV = OMEGA_IE**2 * A**2 * B / GM  # omega^2 a^2 b / GM (NIMA TR8350.2 eq. 4-3)
OMEGA_IE_E = np.array([0.0, 0.0, OMEGA_IE])  # Earth rate in the e-frame [rad/s]


def radii(lat: np.ndarray | float) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Meridian radius R_M and normal (prime-vertical) radius R_N at geodetic latitude ``lat``."""
    w2 = 1.0 - E2 * np.sin(lat) ** 2
    return A * (1.0 - E2) / w2**1.5, A / np.sqrt(w2)


def geodetic_to_ecef(lat: np.ndarray | float, lon: np.ndarray | float, h: np.ndarray | float) -> np.ndarray:
    """ECEF position ``r_e`` (..., 3) of geodetic latitude, longitude [rad] and ellipsoidal height [m]."""
    _, r_n = radii(lat)
    cos_lat = np.cos(lat)
    return np.stack(
        np.broadcast_arrays(
            (r_n + h) * cos_lat * np.cos(lon),
            (r_n + h) * cos_lat * np.sin(lon),
            (r_n * (1.0 - E2) + h) * np.sin(lat),
        ),
        axis=-1,
    )


@njit(cache=True)
def _geodetic_sin_cos(x, y, z) -> tuple:
    """sin lat, cos lat, the atan2 arguments of lat, the distance p from the axis and the height h
    of ECEF (x, y, z) (floats or arrays alike): the iteration of :func:`ecef_to_geodetic`.

    Bowring's parametric-latitude formula, iterated three times from Bowring's start value; the
    error is below 1e-9 m for heights from -10 km to beyond GNSS orbits. The angles are carried as
    their atan2 arguments (sin, cos of atan2(a, b) = (a, b) / sqrt(a^2 + b^2)), which is the same
    iteration without trigonometric functions. The height formula
    ``h = p cos(lat) + z sin(lat) - a sqrt(1 - e^2 sin^2 lat)`` is well-conditioned at the poles.
    """
    p = np.sqrt(x * x + y * y)
    a, b = z * A, p * B  # reduced latitude beta = atan2(a, b), first guess
    for _ in range(3):
        nb = np.sqrt(a * a + b * b)
        sb, cb = a / nb, b / nb
        num, den = z + EP2 * B * sb**3, p - E2 * A * cb**3  # lat = atan2(num, den)
        a, b = (1.0 - F) * num, den  # beta = atan2((1 - f) sin lat, cos lat)
    nl = np.sqrt(num * num + den * den)
    sl, cl = num / nl, den / nl
    h = p * cl + z * sl - A * np.sqrt(1.0 - E2 * sl * sl)
    return sl, cl, num, den, p, h


@njit(cache=True)
def geodetic_xyz(x, y, z) -> tuple:
    """Geodetic (lat, lon, h) of ECEF (x, y, z), floats (the compiled per-row loops) or arrays alike
    (the iteration: :func:`_geodetic_sin_cos`)."""
    _, _, num, den, _, h = _geodetic_sin_cos(x, y, z)
    return np.arctan2(num, den), np.arctan2(y, x), h


@njit(cache=True)
def ecef_to_geodetic(r_e: np.ndarray) -> tuple:
    """Geodetic (lat, lon, h) of ECEF ``r_e`` (..., 3) (:func:`geodetic_xyz`)."""
    return geodetic_xyz(r_e[..., 0], r_e[..., 1], r_e[..., 2])


@njit(cache=True)
def normal_gravity_s2(sin2_lat, h):
    """:func:`normal_gravity` of ``sin^2 lat`` (the formula; no trigonometric function)."""
    g0 = GAMMA_E * (1.0 + K_SOMIGLIANA * sin2_lat) / np.sqrt(1.0 - E2 * sin2_lat)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + M_GRAV - 2.0 * F * sin2_lat) * h + 3.0 * h * h / (A * A))


@njit(cache=True)
def normal_gravity(lat: np.ndarray | float, h: np.ndarray | float) -> np.ndarray | float:
    """WGS84 normal gravity magnitude [m/s^2] at latitude ``lat`` [rad] and height ``h`` [m].

    Somigliana's closed formula on the ellipsoid with the second-order height correction of
    NIMA TR8350.2 eq. 4-3: ``g_h = g_0 (1 - 2/a (1 + f + m - 2 f sin^2 lat) h + 3 h^2 / a^2)``.
    """
    return normal_gravity_s2(np.sin(lat) ** 2, h)


@njit(cache=True)
def gravity_ecef_xyz(x: float, y: float, z: float) -> tuple[float, float, float]:
    """:func:`gravity_ecef` at the ECEF point (x, y, z), in scalars (the formula; for the hot loops).

    Down along the ellipsoidal normal with magnitude :func:`normal_gravity`, plus the small
    northward term of the plumb-line curvature, ``g_N = -8.08e-9 h sin(2 lat)`` m/s^2
    (Groves 2013, eq. 2.140). sin, cos of lat and lon come without trigonometric functions:
    lon = atan2(y, x) (0 on the axis).
    """
    sl, cl, _, _, p, h = _geodetic_sin_cos(x, y, z)
    g_down = normal_gravity_s2(sl * sl, h)
    g_north = -8.08e-9 * h * (2.0 * sl * cl)
    so, co = (y / p, x / p) if p > 0.0 else (0.0, 1.0)
    return (-g_down * cl * co - g_north * sl * co, -g_down * cl * so - g_north * sl * so,
            -g_down * sl + g_north * cl)


@njit(cache=True)
def gravity_ecef(r_e: np.ndarray) -> np.ndarray:
    """Normal gravity vector ``g_e`` (gravitation + centrifugal) in ECEF at ``r_e`` (..., 3)
    (:func:`gravity_ecef_xyz` per point). This is the ``gamma^e`` of thesis eqs. 2.23 and 2.34."""
    r = np.ascontiguousarray(r_e).reshape(-1, 3)
    out = np.empty(r.shape)
    for i in range(r.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = gravity_ecef_xyz(r[i, 0], r[i, 1], r[i, 2])
    return out.reshape(r_e.shape)


@njit(cache=True)
def gravitation_ecef(r_e: np.ndarray) -> np.ndarray:
    """Gravitation ``G_e = g_e + Omega_ie Omega_ie r_e`` (centrifugal term removed) at ``r_e``."""
    out = gravity_ecef(r_e)
    w2 = OMEGA_IE * OMEGA_IE
    out[..., 0] -= w2 * r_e[..., 0]
    out[..., 1] -= w2 * r_e[..., 1]
    return out


@njit(cache=True)
def C_e_l_entries(lat, lon) -> tuple:
    """The entries of :func:`C_e_l`, row by row (eq. 2.18), of floats (the compiled per-row loops) or
    arrays alike (``C_e_l``: numpy, through ``.py_func``)."""
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    return -so, co, 0.0, -sl * co, -sl * so, cl, cl * co, cl * so, sl


@njit(cache=True)
def _C_e_l_one(lat: float, lon: float) -> np.ndarray:
    C = np.empty((3, 3))
    C[0, 0], C[0, 1], C[0, 2], C[1, 0], C[1, 1], C[1, 2], C[2, 0], C[2, 1], C[2, 2] = C_e_l_entries(lat, lon)
    return C


def C_e_l(lat: np.ndarray | float, lon: np.ndarray | float) -> np.ndarray:
    """Rotation ECEF -> local level ENU, (..., 3, 3); rows are the E, N, U axes in ECEF (eq. 2.18)."""
    if isinstance(lat, float) and isinstance(lon, float):  # one position (per-epoch calls): compiled scalar math
        return _C_e_l_one(lat, lon)
    entries = C_e_l_entries.py_func(np.asarray(lat), np.asarray(lon))  # numpy's vector loops
    C = np.empty(np.broadcast_shapes(*(np.shape(e) for e in entries)) + (3, 3), dtype=np.result_type(*entries))
    for k, e in enumerate(entries):
        C[..., k // 3, k % 3] = e
    return C


def C_e_n(lat: np.ndarray | float, lon: np.ndarray | float) -> np.ndarray:
    """Rotation ECEF -> NED, (..., 3, 3): the ENU rows reordered as N, E, -U."""
    enu = C_e_l(lat, lon)
    return np.stack([enu[..., 1, :], enu[..., 0, :], -enu[..., 2, :]], axis=-2)
