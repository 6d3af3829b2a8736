"""The GNSS antenna predicted from the INS state (thesis eqs 4.1, 4.2) and its Jacobians: the part of
every GNSS measurement model (loose and tight coupling, and carrier phase) that moves the IMU's
navigation state to the antenna.

    r̂_a = r̂ + Ĉ_b^e l,      v̂_a = v̂ + Ĉ_b^e (ω̂_ib × l) − Ω_ie Ĉ_b^e l

With Ĉ = (I + [ψ×])C the attitude columns are −[(Ĉl)×] for position and −[a×] + Ω_ie[(Ĉl)×] for
velocity, a = Ĉ(ω̂×l); the gyro-error columns of velocity are −Ĉ[l×] (eq. 4.4 with the lever arm known).

Estimated parameters (``filter.estimate``, states.py; their values in the ``sens`` slots
PAR_LEVER, PAR_DT of each candidate state):

* lever arm: l = ``gnss.lever_arm_m`` + l̂; columns ∂r̂_a/∂l̂ = Ĉ, ∂v̂_a/∂l̂ = Ĉ[ω̂×] − Ω_ie Ĉ;
* IMU time offset τ (sign of ``imu.time_offset_s``): the measurement at t sees the INS at t − τ,
  r̂_a ← r̂_a − v̂_a τ̂ and v̂_a ← v̂_a − â_a τ̂ (first order), with the antenna acceleration
  â_a = Ĉ f̂ + g − 2Ω_ie v̂ + Ĉ(ω̂×(ω̂×l)) − 2Ω_ie Ĉ(ω̂×l) + Ω_ieΩ_ie Ĉl (the derivative of eq. 4.2
  without the angular-acceleration term); columns −v̂_a (position) and −â_a (velocity).

One compiled kernel (:func:`antenna_into`) serves one state with its Jacobian and a batch of
candidates (the UKF's sigma points) without; the functions below it are its Python faces. A state
is packed as ``x_a`` = [r̂_a, v̂_a] (6,), the Jacobian as H (6, n): rows ∂r̂_a/∂δx, then ∂v̂_a/∂δx.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from insgnss_cli.estimation.process import gravity_body
from insgnss_cli.estimation.states import (
    BLOCK_NAMES,
    I_ATT,
    I_BA,
    I_BA_TON,
    I_BG,
    I_BG_TON,
    I_DT,
    I_LEVER,
    I_POS,
    I_SA,
    I_SG,
    I_VEL,
    PAR_DT,
    PAR_LEVER,
    SENS_PARAMS,
    StateLayout,
)
from insgnss_cli.nav.earth import OMEGA_IE_E, gravity_ecef_xyz
from insgnss_cli.nav.frames import quat_to_dcm_into, skew

OMEGA_IE_SKEW = skew(OMEGA_IE_E)  # [Ω_ie×]: Ω_ie x = ω_ie × x
_OMEGA = tuple(float(x) for x in OMEGA_IE_E)  # ω_ie for the compiled kernels
_NO_SENS = np.zeros((1, 0))  # no sensor/parameter vector: the configured lever arm, no time offset
_NO_OFFSETS = np.full(len(BLOCK_NAMES), -1, dtype=np.int64)  # no layout (no Jacobian wanted)
_NO_F = np.zeros(3)  # no specific force (only a time offset needs it)


# 3-vectors are tuples in the kernels (no allocation per candidate)
@njit(cache=True)
def _mv(A: np.ndarray, x: tuple) -> tuple:
    """A x of a 3 × 3 matrix and a 3-vector."""
    return (A[0, 0] * x[0] + A[0, 1] * x[1] + A[0, 2] * x[2],
            A[1, 0] * x[0] + A[1, 1] * x[1] + A[1, 2] * x[2],
            A[2, 0] * x[0] + A[2, 1] * x[1] + A[2, 2] * x[2])


@njit(cache=True)
def _mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B of two 3 × 3 matrices."""
    out = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]
    return out


@njit(cache=True)
def _cross(a: tuple, b: tuple) -> tuple:
    """a × b (frames.cross)."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def _add(a: tuple, b: tuple) -> tuple:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@njit(cache=True)
def _sub(a: tuple, b: tuple) -> tuple:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(cache=True)
def _scale(s: float, a: tuple) -> tuple:
    return (s * a[0], s * a[1], s * a[2])


# 3 × 3 matrices: small arrays, combined by the loops below (numba's array expressions would make
# the cached kernel several times larger, and slower to load at the start of every run)
@njit(cache=True)
def _skew(v: tuple) -> np.ndarray:
    """[v×] (frames.skew of one vector)."""
    S = np.zeros((3, 3))
    S[0, 1], S[0, 2], S[1, 0], S[1, 2], S[2, 0], S[2, 1] = -v[2], v[1], v[2], -v[0], -v[1], v[0]
    return S


@njit(cache=True)
def _scaled(s: float, A: np.ndarray) -> np.ndarray:
    """s A."""
    out = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            out[r, c] = s * A[r, c]
    return out


@njit(cache=True)
def _neg(A: np.ndarray) -> np.ndarray:
    """−A."""
    out = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            out[r, c] = -A[r, c]
    return out


@njit(cache=True)
def _plus(A: np.ndarray, B: np.ndarray, sign: float) -> np.ndarray:
    """A + B (sign 1) or A − B (sign −1)."""
    out = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, c] + B[r, c] if sign > 0.0 else A[r, c] - B[r, c]
    return out


@njit(cache=True)
def _put(H: np.ndarray, r0: int, c0: int, M: np.ndarray) -> None:
    """H[r0:r0+3, c0:c0+3] = M, when the block is present (c0 ≥ 0)."""
    if c0 >= 0:
        for r in range(3):
            for c in range(3):
                H[r0 + r, c0 + c] = M[r, c]


@njit(cache=True)
def antenna_into(navs: np.ndarray, omega_ib_b: np.ndarray, f_ib_b: np.ndarray, lever_b: np.ndarray,
                 senss: np.ndarray, off: np.ndarray, x_a: np.ndarray, H: np.ndarray) -> None:
    """[r̂_a, v̂_a] of every state ``navs`` (M, 10) into ``x_a`` (M, 6), and the Jacobian (6, n) of
    the first K states into ``H`` (K, 6, n), K = 0 or 1, columns at the layout offsets ``off``
    (states.StateLayout.offsets). ``senss`` (M, S): each state's sensor/parameter vector; with
    S ≥ SENS_PARAMS its estimated lever arm and time offset τ̂ apply (the latter with the
    compensated specific force ``f_ib_b``), else (S = 0 allowed) the configured ``lever_b``."""
    wide = senss.shape[1] >= SENS_PARAMS
    w = (omega_ib_b[0], omega_ib_b[1], omega_ib_b[2])
    C = np.empty((3, 3))
    for i in range(navs.shape[0]):
        quat_to_dcm_into(C, navs[i], 6)
        lever = (lever_b[0], lever_b[1], lever_b[2])
        if wide:
            lever = _add(lever, (senss[i, PAR_LEVER], senss[i, PAR_LEVER + 1], senss[i, PAR_LEVER + 2]))
        v_ins = (navs[i, 3], navs[i, 4], navs[i, 5])
        Cl = _mv(C, lever)
        wl = _cross(w, lever)
        a = _mv(C, wl)
        r_a = _add((navs[i, 0], navs[i, 1], navs[i, 2]), Cl)  # eq. 4.1
        v_a = _sub(_add(v_ins, a), _cross(_OMEGA, Cl))  # eq. 4.2
        tau, f_acc, acc, f_sa = 0.0, v_a, v_a, v_a  # (no time offset: unused)
        if wide:  # the antenna acceleration (module docstring) and the time-offset shift
            tau = senss[i, PAR_DT]
            f_b = (f_ib_b[0], f_ib_b[1], f_ib_b[2])
            f_acc = _add(f_b, _cross(w, wl))
            # what δs_a scales in f̂, as in F (process.error_dynamics): f̂, or f̂ + g_b for consider states
            f_sa = f_b if off[I_BA_TON] >= 0 else _add(f_b, gravity_body(C, navs[i]))
            acc = _add(_sub(_sub(_add(_mv(C, f_acc), gravity_ecef_xyz(navs[i, 0], navs[i, 1], navs[i, 2])),
                                 _scale(2.0, _cross(_OMEGA, v_ins))), _scale(2.0, _cross(_OMEGA, a))),
                       _cross(_OMEGA, _cross(_OMEGA, Cl)))
            for k in range(3):
                x_a[i, k] = r_a[k] - v_a[k] * tau
                x_a[i, 3 + k] = v_a[k] - acc[k] * tau
        else:
            for k in range(3):
                x_a[i, k] = r_a[k]
                x_a[i, 3 + k] = v_a[k]
        if i < H.shape[0]:
            _jacobian_into(H[i], C, omega_ib_b, lever, Cl, a, wl, v_a, f_acc, f_sa, acc, tau, wide, off)


@njit(cache=True)
def _jacobian_into(h: np.ndarray, C: np.ndarray, omega_ib_b: np.ndarray, lever: tuple, Cl: tuple, a: tuple,
                   wl: tuple, v_a: tuple, f_acc: tuple, f_sa: tuple, acc: tuple, tau: float, wide: bool,
                   off: np.ndarray) -> None:
    """∂[r̂_a, v̂_a]/∂δx (6, n) of one state into ``h`` from the terms of :func:`antenna_into`."""
    Om = OMEGA_IE_SKEW
    for r in range(6):
        for c in range(h.shape[1]):
            h[r, c] = 0.0
    I3 = np.zeros((3, 3))
    for r in range(3):
        I3[r, r] = 1.0
    Cl_x, l_x = _skew(Cl), _skew(lever)
    _put(h, 0, off[I_POS], I3)
    _put(h, 0, off[I_ATT], _neg(Cl_x))
    _put(h, 3, off[I_VEL], I3)
    _put(h, 3, off[I_ATT], _plus(_neg(_skew(a)), _mm(Om, Cl_x), 1.0))
    gyro = _mm(_neg(C), l_x)  # eq. 4.4
    _put(h, 3, off[I_BG], gyro)
    _put(h, 3, off[I_BG_TON], gyro)
    if off[I_SG] >= 0:  # gyro diag(ω̂)
        for r in range(3):
            for c in range(3):
                h[3 + r, off[I_SG] + c] = gyro[r, c] * omega_ib_b[c]
    W = _skew((omega_ib_b[0], omega_ib_b[1], omega_ib_b[2]))
    _put(h, 0, off[I_LEVER], C)  # l = configured + l̂: ∂r_a/∂l̂ = Ĉ, ∂v_a/∂l̂ = Ĉ[ω×] − Ω_ie Ĉ
    _put(h, 3, off[I_LEVER], _plus(_mm(C, W), _mm(Om, C), -1.0))
    if not wide:
        return
    if tau != 0.0:  # the shift's dependence on the other states, scaled by τ̂ (attitude: τ̂[(Ĉ f_acc)×])
        J_acc = np.zeros((3, h.shape[1]))
        _put(J_acc, 0, off[I_VEL], _scaled(-2.0, Om))
        _put(J_acc, 0, off[I_ATT], _neg(_skew(_mv(C, f_acc))))
        # ∂/∂ω of Ĉ(ω×(ω×l)) − 2Ω_ie Ĉ(ω×l): Ĉ(−[(ω×l)×] − [ω×][l×]) + 2Ω_ie Ĉ[l×]
        Om2_C = _mm(_scaled(2.0, Om), C)
        J_w = _plus(_mm(C, _plus(_neg(_skew(wl)), _mm(W, l_x), -1.0)), _mm(Om2_C, l_x), 1.0)
        _put(J_acc, 0, off[I_BA], C)
        _put(J_acc, 0, off[I_BA_TON], C)
        _put(J_acc, 0, off[I_BG], J_w)
        _put(J_acc, 0, off[I_BG_TON], J_w)
        for r in range(3):  # scale factors: the bias columns times diag(f̂) and diag(ω̂) (as in F)
            for c in range(3):
                if off[I_SA] >= 0:
                    J_acc[r, off[I_SA] + c] = C[r, c] * f_sa[c]
                if off[I_SG] >= 0:
                    J_acc[r, off[I_SG] + c] = J_w[r, c] * omega_ib_b[c]
        _put(J_acc, 0, off[I_LEVER], _plus(_plus(_mm(_mm(C, W), W), _mm(Om2_C, W), -1.0), _mm(_mm(Om, Om), C), 1.0))
        for r in range(3):
            for c in range(h.shape[1]):
                h[r, c] = h[r, c] - tau * h[3 + r, c]
                h[3 + r, c] = h[3 + r, c] - tau * J_acc[r, c]
    dt = off[I_DT]
    if dt >= 0:
        for r in range(3):
            h[r, dt] = -v_a[r]
            h[3 + r, dt] = -acc[r]


def _run(navs: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray, senss: np.ndarray | None,
         f_ib_b: np.ndarray | None, off: np.ndarray, H: np.ndarray) -> np.ndarray:
    """:func:`antenna_into` on (M, 10) states; [r̂_a, v̂_a] (M, 6)."""
    if senss is None:
        senss = _NO_SENS
    elif senss.shape[-1] >= SENS_PARAMS and f_ib_b is None:
        raise ValueError("a time offset needs the specific force")
    x_a = np.empty((navs.shape[0], 6))
    antenna_into(navs, omega_ib_b, _NO_F if f_ib_b is None else f_ib_b, lever_b, senss, off, x_a, H)
    return x_a


def antenna_states(navs: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray, senss: np.ndarray | None = None,
                   f_ib_b: np.ndarray | None = None) -> np.ndarray:
    """[r̂_a, v̂_a] (M, 6) of many states (M, 10) (the UKF's candidates), each with its own
    sensor/parameter vector in ``senss`` (M, ·) (estimated lever arm, time offset) or none; the
    compensated specific force ``f_ib_b`` is needed with a time offset."""
    senss = None if senss is None else np.ascontiguousarray(senss, dtype=np.float64)
    return _run(np.ascontiguousarray(navs, dtype=np.float64), omega_ib_b, lever_b, senss, f_ib_b, _NO_OFFSETS,
                np.empty((0, 6, 0)))


def antenna_jacobian(nav: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray, sens: np.ndarray | None,
                     f_ib_b: np.ndarray | None, layout: StateLayout) -> tuple[np.ndarray, np.ndarray]:
    """(x_a = [r̂_a, v̂_a] (6,), H = ∂x_a/∂δx (6, n)) of one INS state ``nav`` (10,) with its
    sensor/parameter vector ``sens`` (or None), ``f_ib_b`` as :func:`antenna_states`."""
    H = np.empty((1, 6, layout.n))
    x_a = _run(nav.reshape(1, 10), omega_ib_b, lever_b, None if sens is None else sens.reshape(1, -1), f_ib_b,
               layout.offsets(), H)
    return x_a[0], H[0]


def antenna_position(nav: np.ndarray, omega_ib_b: np.ndarray, lever_b: np.ndarray, sens: np.ndarray | None,
                     f_ib_b: np.ndarray | None, layout: StateLayout) -> tuple[np.ndarray, np.ndarray]:
    """(r̂_a, ∂r̂_a/∂δx (3, n)) of one INS state with its estimated lever arm and time offset."""
    x_a, H = antenna_jacobian(nav, omega_ib_b, lever_b, sens, f_ib_b, layout)
    return x_a[0:3], H[0:3]
