"""The filter's output rows in report form, in compiled passes over a block (no numpy temporaries, and no
arrays passed to the per-row functions: each would cost reference counts per row), with the bits of the
array functions: the geodetic position (earth.geodetic_xyz), ENU velocity and C_b_l (strapdown.level_frame_outputs),
the ENU 1σ's and correlations of the covariance blocks (covariance.py), read from the rows as they are (the
float32 blocks too). The Euler angles between the two passes are numpy's (frames.euler_of_C_b_l; its
atan2/asin differ from the C library's by 1 ulp); the attitude σ's take them."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from insgnss_cli.nav.covariance import PAIRS, attitude_jacobian, correlation, sandwich_upper
from insgnss_cli.nav.earth import C_e_l_entries, geodetic_xyz
from insgnss_cli.nav.frames import euler_of_C_b_l
from insgnss_cli.nav.strapdown import level_frame_outputs


@njit(cache=True)
def _sigmas_into(M: tuple, pblk: np.ndarray, n: int, b: int, sig: np.ndarray, corr: np.ndarray) -> None:
    """sig[b, n], corr[b, n] of M P Mᵀ, P = pblk[n, b]; a correlation takes the σ's as stored (float32
    outputs: their float32 product)."""
    S = sandwich_upper(M, (pblk[n, b, 0, 0], pblk[n, b, 0, 1], pblk[n, b, 0, 2], pblk[n, b, 1, 0], pblk[n, b, 1, 1],
                           pblk[n, b, 1, 2], pblk[n, b, 2, 0], pblk[n, b, 2, 1], pblk[n, b, 2, 2]))
    for i in range(3):
        sig[b, n, i] = math.sqrt(max(S[i], 0.0))
    for k in range(3):
        i, j = PAIRS[k]
        corr[b, n, k] = correlation(S[3 + k], sig[b, n, i] * sig[b, n, j])


@njit(cache=True)
def _position_velocity_pass(nav: np.ndarray, pblk: np.ndarray, lat: np.ndarray, lon: np.ndarray, h: np.ndarray,
                            v_enu: np.ndarray, c_b_l: np.ndarray, sig: np.ndarray, corr: np.ndarray) -> None:
    for n in range(nav.shape[0]):
        la, lo, h[n] = geodetic_xyz(nav[n, 0], nav[n, 1], nav[n, 2])
        lat[n], lon[n] = la, lo
        C = C_e_l_entries(la, lo)
        (v_enu[n, 0], v_enu[n, 1], v_enu[n, 2], c_b_l[0, n], c_b_l[1, n], c_b_l[2, n], c_b_l[3, n],
         c_b_l[4, n]) = level_frame_outputs(C, nav[n, 3], nav[n, 4], nav[n, 5], nav[n, 6], nav[n, 7], nav[n, 8],
                                            nav[n, 9])
        _sigmas_into(C, pblk, n, 0, sig, corr)
        _sigmas_into(C, pblk, n, 1, sig, corr)


@njit(cache=True)
def _attitude_pass(pblk: np.ndarray, lat: np.ndarray, lon: np.ndarray, heading: np.ndarray, pitch: np.ndarray,
                   sig: np.ndarray, corr: np.ndarray) -> None:
    for n in range(pblk.shape[0]):
        _sigmas_into(attitude_jacobian(C_e_l_entries(lat[n], lon[n]), heading[n], pitch[n]), pblk, n, 2, sig, corr)


def report_rows(nav: np.ndarray, pblk: np.ndarray, sig: np.ndarray, corr: np.ndarray) -> dict[str, np.ndarray]:
    """Rows ``nav`` (N, 10) = (r_e, v_e, q_b_e) and ``pblk`` (N, 3, 3, 3) (the ECEF covariance blocks of
    position, velocity, attitude error ψ) → the columns ``lat``, ``lon``, ``h``, ``roll``, ``pitch``,
    ``heading`` (N) and ``v_enu`` (N, 3); into ``sig``/``corr`` (3, N, 3): 1σ and correlations (ρ01, ρ02,
    ρ12) of ENU position and velocity (C P Cᵀ, C = C_e_l, eq. 2.18) and of roll/pitch/heading (J P Jᵀ,
    covariance.attitude_jacobian)."""
    m = len(nav)
    cols = {name: np.empty(m) for name in ("lat", "lon", "h")}
    cols["v_enu"], c_b_l = np.empty((m, 3)), np.empty((5, m))
    _position_velocity_pass(nav, pblk, cols["lat"], cols["lon"], cols["h"], cols["v_enu"], c_b_l, sig, corr)
    cols["roll"], cols["pitch"], cols["heading"] = euler_of_C_b_l(*c_b_l)
    _attitude_pass(pblk, cols["lat"], cols["lon"], cols["heading"], cols["pitch"], sig, corr)
    return cols
