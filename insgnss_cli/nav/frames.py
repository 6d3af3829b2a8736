"""Rotations: DCMs, quaternions, rotation vectors, Euler angles.

Conventions
-----------
* Frames (see ``insgnss_cli``): b = body, x right, y forward, z up; l = local level ENU;
  e = ECEF. ``C_b_l`` rotates a body vector into ENU: ``v_l = C_b_l @ v_b``.
* Euler angles (SPAN vehicle-frame convention): roll about body y (forward, right side down
  positive), pitch about body x (right, nose up positive), heading = azimuth of body y clockwise
  from north (a rotation about -z). With active elementary rotations ``R_x, R_y, R_z``
  (``R_z(a) = [[cos a, -sin a, 0], [sin a, cos a, 0], [0, 0, 1]]``)::

      C_b_l = R_z(-heading) @ R_x(pitch) @ R_y(roll)

  i.e. thesis eq. 2.20 ``R_Z(psi) R_X(-xi) R_Y(-eta)`` written with the thesis' passive matrices.
  Zero roll/pitch with heading 0 gives ``C_b_l = I``: body y = north, x = east, z = up.
  Extraction (thesis eqs. 2.42-2.44): ``roll = atan2(-C[2,0], C[2,2])``,
  ``pitch = asin(C[2,1])``, ``heading = atan2(C[0,1], C[1,1])`` in [0, 2 pi).
* Quaternions are Hamilton, scalar first ``q = [w, x, y, z]``; ``q_b_e`` rotates b into e:
  ``v_e = q_b_e (x) [0, v_b] (x) conj(q_b_e)``, ``C_b_e = quat_to_dcm(q_b_e)``, and chains like
  DCMs: ``q_b_e = q_l_e (x) q_b_l``. A rotation vector ``phi`` (rad) maps to
  ``[cos(|phi|/2), sin(|phi|/2) phi/|phi|]``.

Functions decorated with ``@njit`` take float arrays with the vector in the last axis
(``(4,)`` / ``(N, 4)``, ``(3,)`` / ``(N, 3)``) and are used by the compiled kernels too.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

from insgnss_cli.nav.earth import C_e_l


@intrinsic
def fma(typingctx, a, b, c):
    """``a * b + c`` rounded once (IEEE fused multiply-add, in compiled code): how numpy's matmul sums a
    product of two 3×3 matrices on an FMA CPU, ``fma(a2, b2, fma(a1, b1, a0 * b0))``."""
    sig = types.float64(types.float64, types.float64, types.float64)
    return sig, lambda context, builder, signature, args: builder.fma(*args)


@njit(cache=True)
def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product ``a x b`` over the last axis (broadcasting)."""
    out = np.empty_like(a * b)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix (..., 3, 3) with ``skew(v) @ u == cross(v, u)``."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:  # one vector (the measurement models, once per epoch): built at once
        x, y, z = v.tolist()
        return np.array(((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0)))
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


@njit(cache=True)
def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p (x) q`` (..., 4)."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty_like(p * q)
    out[..., 0] = pw * qw - px * qx - py * qy - pz * qz
    out[..., 1] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 2] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 3] = pw * qz + px * qy - py * qx + pz * qw
    return out


_CONJUGATE = np.array([1.0, -1.0, -1.0, -1.0])


@njit(cache=True)
def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (= inverse for unit quaternions) ``[w, -x, -y, -z]``."""
    return q * _CONJUGATE  # exact: a product by ±1 (no slice assignment: see ekf.feedback_into)


@njit(cache=True)
def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with the same rotation as ``q``."""
    n = np.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + q[..., 2] ** 2 + q[..., 3] ** 2)
    out = np.empty_like(q)
    for i in range(4):
        out[..., i] = q[..., i] / n
    return out


@njit(cache=True)
def quat_to_dcm_entries(w, x, y, z) -> tuple:
    """The entries of :func:`quat_to_dcm` of the unit quaternion (w, x, y, z), row by row, of floats
    (the compiled per-row loops) or arrays alike."""
    return (w * w + x * x - y * y - z * z, 2.0 * (x * y - w * z), 2.0 * (x * z + w * y),
            2.0 * (x * y + w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z - w * x),
            2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z)


@njit(cache=True)
def quat_to_dcm_into(C: np.ndarray, q: np.ndarray, i0: int) -> None:
    """The DCM of the unit quaternion q[i0 : i0 + 4] into the 3×3 ``C`` (``q_b_e`` -> ``C_b_e``):
    scalars only, for hot loops (no temporary, no array view)."""
    (C[0, 0], C[0, 1], C[0, 2], C[1, 0], C[1, 1], C[1, 2], C[2, 0], C[2, 1],
     C[2, 2]) = quat_to_dcm_entries(q[i0], q[i0 + 1], q[i0 + 2], q[i0 + 3])


@njit(cache=True)
def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """DCM (..., 3, 3) of unit quaternion ``q`` (``q_b_e`` -> ``C_b_e``): :func:`quat_to_dcm_into` per row."""
    rows = np.ascontiguousarray(q).reshape((-1, 4))
    C = np.empty((rows.shape[0], 3, 3))
    for m in range(rows.shape[0]):
        quat_to_dcm_into(C[m], rows[m], 0)
    return C.reshape(q.shape[:-1] + (3, 3))


@njit(cache=True)
def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate ``v`` (..., 3) by unit quaternion ``q``: ``quat_to_dcm(q) @ v``."""
    u = q[..., 1:]
    t = 2.0 * cross(u, v)
    out = v + cross(u, t)
    for i in range(3):
        out[..., i] += q[..., 0] * t[..., i]
    return out


@njit(cache=True)
def rotvec_to_quat(phi: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) of rotation vector ``phi`` (..., 3) [rad]; exact for small angles."""
    angle = np.sqrt(phi[..., 0] ** 2 + phi[..., 1] ** 2 + phi[..., 2] ** 2)
    k = 0.5 * np.sinc(angle / (2.0 * np.pi))  # sin(angle/2) / angle
    out = np.empty(phi.shape[:-1] + (4,))
    out[..., 0] = np.cos(0.5 * angle)
    for i in range(3):
        out[..., i + 1] = k * phi[..., i]
    return out


@njit(cache=True)
def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector (..., 3) of quaternion ``q`` (any norm, either sign), angle in [0, pi]."""
    sign = np.copysign(1.0, q[..., 0])
    w = np.abs(q[..., 0])
    n = np.sqrt(q[..., 1] ** 2 + q[..., 2] ** 2 + q[..., 3] ** 2)
    angle = 2.0 * np.arctan2(n, w)
    k = sign * 2.0 / (np.sinc(angle / (2.0 * np.pi)) * np.sqrt(w * w + n * n))  # angle / sin(angle/2)
    out = np.empty(q.shape[:-1] + (3,))
    for i in range(3):
        out[..., i] = k * q[..., i + 1]
    return out


def dcm_to_quat(C: np.ndarray) -> np.ndarray:
    """Unit quaternion (..., 4) with ``w >= 0`` of a rotation matrix (..., 3, 3).

    Each column j of the symmetric matrix K below equals ``4 q_j q``; the column with the largest
    diagonal entry gives ``q`` without cancellation (Shepperd's method).
    """
    C = np.asarray(C, dtype=float)
    c00, c11, c22 = C[..., 0, 0], C[..., 1, 1], C[..., 2, 2]
    K = np.empty(C.shape[:-2] + (4, 4))
    K[..., 0, 0] = 1.0 + c00 + c11 + c22
    K[..., 1, 1] = 1.0 + c00 - c11 - c22
    K[..., 2, 2] = 1.0 - c00 + c11 - c22
    K[..., 3, 3] = 1.0 - c00 - c11 + c22
    off = {
        (0, 1): C[..., 2, 1] - C[..., 1, 2],
        (0, 2): C[..., 0, 2] - C[..., 2, 0],
        (0, 3): C[..., 1, 0] - C[..., 0, 1],
        (1, 2): C[..., 0, 1] + C[..., 1, 0],
        (1, 3): C[..., 0, 2] + C[..., 2, 0],
        (2, 3): C[..., 1, 2] + C[..., 2, 1],
    }
    for (i, j), value in off.items():
        K[..., i, j] = K[..., j, i] = value
    j = np.argmax(np.diagonal(K, axis1=-2, axis2=-1), axis=-1)[..., None, None]
    col = np.take_along_axis(K, j, axis=-1)[..., 0]
    q = col * np.copysign(1.0, col[..., :1])
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def euler_to_C_b_l(roll: np.ndarray | float, pitch: np.ndarray | float, heading: np.ndarray | float) -> np.ndarray:
    """``C_b_l = R_z(-heading) R_x(pitch) R_y(roll)`` (..., 3, 3), angles in rad (eq. 2.20)."""
    roll, pitch, heading = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (roll, pitch, heading)))
    sr, cr = np.sin(roll), np.cos(roll)
    sp, cp = np.sin(pitch), np.cos(pitch)
    sh, ch = np.sin(heading), np.cos(heading)
    C = np.empty(roll.shape + (3, 3))
    C[..., 0, 0] = ch * cr + sh * sp * sr
    C[..., 0, 1] = sh * cp
    C[..., 0, 2] = ch * sr - sh * sp * cr
    C[..., 1, 0] = -sh * cr + ch * sp * sr
    C[..., 1, 1] = ch * cp
    C[..., 1, 2] = -sh * sr - ch * sp * cr
    C[..., 2, 0] = -cp * sr
    C[..., 2, 1] = sp
    C[..., 2, 2] = cp * cr
    return C


def euler_of_C_b_l(c01: np.ndarray, c11: np.ndarray, c20: np.ndarray, c21: np.ndarray,
                   c22: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, heading) [rad] of the entries ``C_b_l[i, j]`` = ``cij`` (eqs. 2.42-2.44); heading in
    [0, 2 pi). numpy's atan2/asin (vector loops; the compiled per-row C library ones differ by 1 ulp)."""
    roll = np.arctan2(-c20, c22)
    pitch = np.arcsin(np.clip(c21, -1.0, 1.0))
    heading = np.mod(np.arctan2(c01, c11), 2.0 * np.pi)
    return roll, pitch, heading


def C_b_l_to_euler(C_b_l: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, heading) [rad] of ``C_b_l`` (..., 3, 3) (:func:`euler_of_C_b_l`)."""
    C = np.asarray(C_b_l, dtype=float)
    return euler_of_C_b_l(C[..., 0, 1], C[..., 1, 1], C[..., 2, 0], C[..., 2, 1], C[..., 2, 2])


def euler_to_q_b_e(
    roll: np.ndarray | float,
    pitch: np.ndarray | float,
    heading: np.ndarray | float,
    lat: np.ndarray | float,
    lon: np.ndarray | float,
) -> np.ndarray:
    """``q_b_e`` of roll/pitch/heading at geodetic (lat, lon): ``C_b_e = C_l_e C_b_l`` (eq. 2.21)."""
    C_l_e = np.swapaxes(C_e_l(lat, lon), -1, -2)
    return dcm_to_quat(C_l_e @ euler_to_C_b_l(roll, pitch, heading))


def q_b_e_to_euler(
    q_b_e: np.ndarray, lat: np.ndarray | float, lon: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, heading) [rad] of ``q_b_e`` at geodetic (lat, lon): ``C_b_l = C_e_l C_b_e`` (eq. 2.41)."""
    return C_b_l_to_euler(C_e_l(lat, lon) @ quat_to_dcm(np.asarray(q_b_e, dtype=float)))
