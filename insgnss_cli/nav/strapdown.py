"""ECEF strapdown mechanization from IMU increments (thesis §2.2.3, eqs. 2.23-2.37).

Data convention: sample ``k`` of ``dtheta_b`` [rad] and ``dvel_b`` [m/s] is the increment over
``(t[k-1], t[k]]`` in the body frame, already corrected for sensor errors (eqs. 2.24-2.25).
Intervals may be irregular. A state ``(r_e, v_e, q_b_e)`` refers to the end of its interval.

One step ``k -> k+1`` over ``dt`` with the increments ``dtheta, dvel`` and the previous sample's
``dtheta_p, dvel_p`` (two-sample coning/sculling, previous-sample form; Savage 1998, Shin 2005):

* attitude (eqs. 2.26-2.32): body rotation vector with coning correction
  ``phi = dtheta + dtheta_p x dtheta / 12``; Earth rotation over the interval ``zeta = omega_ie_e dt``
  is removed as a rotation of the e-frame, ``q_b_e+ = q(-zeta) (x) q_b_e (x) q(phi)``, which is
  eq. 2.27 without its small-angle approximation;
* specific-force velocity increment (eq. 2.35): rotation and sculling compensation
  ``dv_f_b = dvel + dtheta x dvel / 2 + (dtheta_p x dvel + dvel_p x dtheta) / 12``, rotated with
  the mid-interval e-frame, ``dv_f_e = (I - [zeta x] / 2) C_b_e dv_f_b``;
* velocity (eqs. 2.33, 2.34, 2.36): gravity at the mid-interval position
  ``r_e + v_e dt / 2`` and Coriolis by the trapezoidal rule,
  ``v+ = v + dv_f_e + g dt - Omega_ie (v + v+) dt``, solved for ``v+`` in closed form;
* position (eq. 2.37): ``r+ = r + (v + v+) dt / 2``.

:func:`increments_step` inverts one step exactly (used by the simulator to produce error-free
increments from a truth trajectory). The hot loops are numba-compiled with plain-array
interfaces (:func:`mechanize_kernel`, :func:`increments_kernel`); :func:`strapdown_step` is the
single step for the filter loop.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from insgnss_cli.nav.earth import OMEGA_IE, OMEGA_IE_E, gravity_ecef, gravity_ecef_xyz
from insgnss_cli.nav.frames import (
    cross,
    fma,
    quat_conjugate,
    quat_multiply,
    quat_normalize,
    quat_rotate,
    quat_to_dcm_entries,
    quat_to_rotvec,
    rotvec_to_quat,
)


@njit(cache=True)
def _solve_i_plus_skew(a: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x with ``(I + [a x]) x = y``: ``x = (y - a x y + (a . y) a) / (1 + |a|^2)``."""
    return (y - cross(a, y) + np.sum(a * y) * a) / (1.0 + np.sum(a * a))


@njit(cache=True)
def _coning(dtheta_p: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """Body rotation vector with the two-sample coning correction."""
    return dtheta + cross(dtheta_p, dtheta) / 12.0


@njit(cache=True)
def _sculling(dtheta_p: np.ndarray, dvel_p: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray) -> np.ndarray:
    """Specific-force increment in the start-of-interval body frame (rotation + sculling)."""
    return dvel + 0.5 * cross(dtheta, dvel) + (cross(dtheta_p, dvel) + cross(dvel_p, dtheta)) / 12.0


@njit(cache=True)
def _cos_sinc(x: float) -> tuple[float, float]:
    """cos x and sin(x)/x. For |x| ≤ 0.1 (half-angles of a sample's rotation, and of the Earth's)
    their Taylor series, whose first omitted terms (x¹²/12!, x¹⁰/11! < 3e-18) lie below the
    double-precision rounding: the same values as the library functions, for a fraction of the cost."""
    if abs(x) > 0.1:
        return np.cos(x), np.sin(x) / x
    x2 = x * x  # Horner in x², coefficients ±1/(2k)! and ±1/(2k+1)!
    c = 1.0 + x2 * (-1.0 / 2.0 + x2 * (1.0 / 24.0 + x2 * (-1.0 / 720.0 + x2 * (1.0 / 40320.0 - x2 / 3628800.0))))
    s = 1.0 + x2 * (-1.0 / 6.0 + x2 * (1.0 / 120.0 + x2 * (-1.0 / 5040.0 + x2 * (1.0 / 362880.0))))
    return c, s


@njit(cache=True)
def strapdown_step(
    r_e: np.ndarray,
    v_e: np.ndarray,
    q_b_e: np.ndarray,
    dtheta_p: np.ndarray,
    dvel_p: np.ndarray,
    dtheta: np.ndarray,
    dvel: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One mechanization step; returns the new ``(r_e, v_e, q_b_e)`` (see module docstring)."""
    nav, inc_p, inc = np.empty(10), np.empty(6), np.empty(6)
    nav[0:3], nav[3:6], nav[6:10] = r_e, v_e, q_b_e
    inc_p[0:3], inc_p[3:6], inc[0:3], inc[3:6] = dtheta_p, dvel_p, dtheta, dvel
    strapdown_into(nav, inc_p, inc, dt, nav)
    return nav[0:3], nav[3:6], nav[6:10]


@njit(cache=True)
def strapdown_into(nav: np.ndarray, inc_p: np.ndarray, inc: np.ndarray, dt: float, out: np.ndarray) -> None:
    """:func:`strapdown_step` written out in scalars on packed arrays: ``nav`` = (r_e, v_e, q_b_e)
    (10), the previous and this sample's increments ``inc_p``, ``inc`` = (dθ, dv) (6 each); the
    result into ``out`` (10), which may be ``nav`` itself.

    The same equations term by term (eqs. 2.26–2.37). The hot loops call this one: no temporary
    arrays and no array views (each view costs numba a reference count, about as much as the
    arithmetic of a step).
    """
    w = OMEGA_IE * dt  # zeta = (0, 0, w), eq. 2.26 as an e-frame rotation
    # coning (eqs. 2.27-2.31): phi = dθ + dθ_p × dθ / 12, q_body = q(phi)
    px = inc[0] + (inc_p[1] * inc[2] - inc_p[2] * inc[1]) / 12.0
    py = inc[1] + (inc_p[2] * inc[0] - inc_p[0] * inc[2]) / 12.0
    pz = inc[2] + (inc_p[0] * inc[1] - inc_p[1] * inc[0]) / 12.0
    ang = np.sqrt(px * px + py * py + pz * pz)
    c_half, sinc_half = _cos_sinc(0.5 * ang)  # q(phi) = (cos(|phi|/2), sin(|phi|/2) phi / |phi|)
    k = 0.5 * sinc_half
    bw, bx, by, bz = c_half, k * px, k * py, k * pz
    qw, qx, qy, qz = nav[6], nav[7], nav[8], nav[9]
    tw = qw * bw - qx * bx - qy * by - qz * bz  # q_b_e ⊗ q_body
    tx = qw * bx + qx * bw + qy * bz - qz * by
    ty = qw * by - qx * bz + qy * bw + qz * bx
    tz = qw * bz + qx * by - qy * bx + qz * bw
    c_half, sinc_half = _cos_sinc(0.5 * w)
    zw, zz = c_half, -w * 0.5 * sinc_half  # q(−zeta)
    nw, nx, ny, nz = zw * tw - zz * tz, zw * tx - zz * ty, zw * ty + zz * tx, zw * tz + zz * tw
    # sculling (eq. 2.35): s = dv + dθ × dv / 2 + (dθ_p × dv + dv_p × dθ) / 12, in the start body frame
    sx = inc[3] + 0.5 * (inc[1] * inc[5] - inc[2] * inc[4]) + (
        inc_p[1] * inc[5] - inc_p[2] * inc[4] + inc_p[4] * inc[2] - inc_p[5] * inc[1]) / 12.0
    sy = inc[4] + 0.5 * (inc[2] * inc[3] - inc[0] * inc[5]) + (
        inc_p[2] * inc[3] - inc_p[0] * inc[5] + inc_p[5] * inc[0] - inc_p[3] * inc[2]) / 12.0
    sz = inc[5] + 0.5 * (inc[0] * inc[4] - inc[1] * inc[3]) + (
        inc_p[0] * inc[4] - inc_p[1] * inc[3] + inc_p[3] * inc[1] - inc_p[4] * inc[0]) / 12.0
    # rotate with q_b_e: t = 2 u × s, v' = s + qw t + u × t
    t1, t2, t3 = 2.0 * (qy * sz - qz * sy), 2.0 * (qz * sx - qx * sz), 2.0 * (qx * sy - qy * sx)
    ex = sx + qw * t1 + (qy * t3 - qz * t2)
    ey = sy + qw * t2 + (qz * t1 - qx * t3)
    ez = sz + qw * t3 + (qx * t2 - qy * t1)
    fx, fy, fz = ex + 0.5 * w * ey, ey - 0.5 * w * ex, ez  # − zeta × dv / 2 (eq. 2.35)
    # gravity at the mid-interval position (eq. 2.34)
    gx, gy, gz = gravity_ecef_xyz(nav[0] + 0.5 * dt * nav[3], nav[1] + 0.5 * dt * nav[4], nav[2] + 0.5 * dt * nav[5])
    # rhs = v − zeta × v + dv_f + g dt (eqs. 2.33, 2.34, 2.36, trapezoidal Coriolis); (I + [zeta×]) v+ = rhs
    yx = nav[3] + w * nav[4] + fx + gx * dt
    yy = nav[4] - w * nav[3] + fy + gy * dt
    yz = nav[5] + fz + gz * dt
    d = 1.0 + w * w
    vx, vy, vz = (yx + w * yy) / d, (yy - w * yx) / d, yz  # (y − a × y + (a·y) a) / (1 + |a|²)
    norm = np.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    rx = nav[0] + 0.5 * dt * (nav[3] + vx)  # eq. 2.37
    ry = nav[1] + 0.5 * dt * (nav[4] + vy)
    rz = nav[2] + 0.5 * dt * (nav[5] + vz)
    out[0], out[1], out[2], out[3], out[4], out[5] = rx, ry, rz, vx, vy, vz
    out[6], out[7], out[8], out[9] = nw / norm, nx / norm, ny / norm, nz / norm


@njit(cache=True)
def increments_step(
    r_e: np.ndarray,
    v_e: np.ndarray,
    q_b_e: np.ndarray,
    v_e_next: np.ndarray,
    q_b_e_next: np.ndarray,
    dtheta_p: np.ndarray,
    dvel_p: np.ndarray,
    dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The ``(dtheta, dvel)`` with which :func:`strapdown_step` moves a state to the next one.

    The position update carries no IMU information; ``v_e_next`` and ``q_b_e_next`` are matched
    exactly (to rounding).
    """
    zeta = OMEGA_IE_E * dt
    q_body = quat_multiply(quat_conjugate(q_b_e), quat_multiply(rotvec_to_quat(zeta), q_b_e_next))
    dtheta = _solve_i_plus_skew(dtheta_p / 12.0, quat_to_rotvec(q_body))
    g_e = gravity_ecef(r_e + 0.5 * dt * v_e)
    dv_f_e = v_e_next + cross(zeta, v_e_next) - v_e + cross(zeta, v_e) - g_e * dt
    dv_f_b = quat_rotate(quat_conjugate(q_b_e), _solve_i_plus_skew(-0.5 * zeta, dv_f_e))
    rhs = dv_f_b - cross(dvel_p, dtheta) / 12.0
    dvel = _solve_i_plus_skew(0.5 * dtheta + dtheta_p / 12.0, rhs)
    return dtheta, dvel


@njit(cache=True)
def mechanize_kernel(
    t: np.ndarray,
    dtheta_b: np.ndarray,
    dvel_b: np.ndarray,
    r_e0: np.ndarray,
    v_e0: np.ndarray,
    q_b_e0: np.ndarray,
    out_r_e: np.ndarray,
    out_v_e: np.ndarray,
    out_q_b_e: np.ndarray,
) -> None:
    """Mechanize from the state at ``t[0]`` through all samples; row 0 of the outputs is the start."""
    out_r_e[0], out_v_e[0], out_q_b_e[0] = r_e0, v_e0, q_b_e0
    for k in range(1, t.shape[0]):
        r, v, q = strapdown_step(
            out_r_e[k - 1], out_v_e[k - 1], out_q_b_e[k - 1],
            dtheta_b[k - 1], dvel_b[k - 1], dtheta_b[k], dvel_b[k], t[k] - t[k - 1],
        )  # fmt: skip
        out_r_e[k], out_v_e[k], out_q_b_e[k] = r, v, q


@njit(cache=True)
def increments_kernel(
    t: np.ndarray,
    r_e: np.ndarray,
    v_e: np.ndarray,
    q_b_e: np.ndarray,
    out_dtheta_b: np.ndarray,
    out_dvel_b: np.ndarray,
) -> None:
    """Exact increments reproducing the state sequence; row 0 (no interval before t[0]) is zero."""
    out_dtheta_b[0] = 0.0
    out_dvel_b[0] = 0.0
    for k in range(1, t.shape[0]):
        dtheta, dvel = increments_step(
            r_e[k - 1], v_e[k - 1], q_b_e[k - 1], v_e[k], q_b_e[k],
            out_dtheta_b[k - 1], out_dvel_b[k - 1], t[k] - t[k - 1],
        )  # fmt: skip
        out_dtheta_b[k], out_dvel_b[k] = dtheta, dvel


class Mechanized(NamedTuple):
    """Mechanized states at the IMU epochs."""

    r_e: np.ndarray  # (N, 3) m
    v_e: np.ndarray  # (N, 3) m/s
    q_b_e: np.ndarray  # (N, 4)


def _check_series(t: np.ndarray, *arrays: np.ndarray) -> None:
    if t.ndim != 1 or any(a.shape != (t.size, 3) for a in arrays):
        raise ValueError("expected t (N,) and (N, 3) arrays")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("sample times must increase strictly")


def mechanize(
    t: np.ndarray,
    dtheta_b: np.ndarray,
    dvel_b: np.ndarray,
    r_e0: np.ndarray,
    v_e0: np.ndarray,
    q_b_e0: np.ndarray,
) -> Mechanized:
    """Free-inertial navigation from the state at ``t[0]`` with increments ``dtheta_b, dvel_b`` (N, 3)."""
    t = np.ascontiguousarray(t, dtype=float)
    dtheta_b = np.ascontiguousarray(dtheta_b, dtype=float)
    dvel_b = np.ascontiguousarray(dvel_b, dtype=float)
    _check_series(t, dtheta_b, dvel_b)
    out = Mechanized(np.empty((t.size, 3)), np.empty((t.size, 3)), np.empty((t.size, 4)))
    mechanize_kernel(
        t, dtheta_b, dvel_b,
        np.asarray(r_e0, dtype=float), np.asarray(v_e0, dtype=float),
        quat_normalize(np.asarray(q_b_e0, dtype=float)), *out,
    )  # fmt: skip
    return out


def exact_increments(
    t: np.ndarray, r_e: np.ndarray, v_e: np.ndarray, q_b_e: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Error-free ``(dtheta_b, dvel_b)`` (N, 3) for which :func:`mechanize` reproduces the states."""
    t = np.ascontiguousarray(t, dtype=float)
    r_e, v_e = (np.ascontiguousarray(a, dtype=float) for a in (r_e, v_e))
    _check_series(t, r_e, v_e)
    dtheta_b, dvel_b = np.empty((t.size, 3)), np.empty((t.size, 3))
    increments_kernel(t, r_e, v_e, np.ascontiguousarray(q_b_e, dtype=float), dtheta_b, dvel_b)
    return dtheta_b, dvel_b


@njit(cache=True)
def level_frame_outputs(C: tuple, vx: float, vy: float, vz: float, qw: float, qx: float, qy: float,
                        qz: float) -> tuple:
    """ENU velocity and the entries (C01, C11, C20, C21, C22) of C_b_l that the Euler angles take
    (frames.euler_of_C_b_l) of one state, v_e = (vx, vy, vz) and q_b_e = (qw, qx, qy, qz), with C = C_e_l
    at its position (the 9 entries of earth.C_e_l_entries): v_enu = C v_e (eq. 2.18), C_b_l = C C_b_e
    (eq. 2.41). Scalars in and out (no arrays: no reference counts in nav/rows.py's loop); each sum in the
    order numpy takes (einsum; matmul: fused multiply-adds), so the bits of the array forms."""
    c00, c01, c02, c10, c11, c12, c20, c21, c22 = C
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = quat_to_dcm_entries(qw, qx, qy, qz)
    return ((c00 * vx + c02 * vz) + c01 * vy, (c10 * vx + c12 * vz) + c11 * vy, (c20 * vx + c22 * vz) + c21 * vy,
            fma(c02, b21, fma(c01, b11, c00 * b01)), fma(c12, b21, fma(c11, b11, c10 * b01)),
            fma(c22, b20, fma(c21, b10, c20 * b00)), fma(c22, b21, fma(c21, b11, c20 * b01)),
            fma(c22, b22, fma(c21, b12, c20 * b02)))
