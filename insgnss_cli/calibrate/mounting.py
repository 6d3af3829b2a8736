"""IMU-to-vehicle mounting for ``insgnss calibrate``: the gross rotation (a multiple of 90° per
axis) from the data, then the residual misalignment (pitch, yaw) from the non-holonomic
assumption on a filter run.

Gross rotation. The 24 proper rotations whose entries are 0/±1 (signed axis permutations,
det +1) are the candidates for C_imu_b (``imu.mounting_rpy_deg``: IMU axes → body x right,
y forward, z up). The up axis: the mean specific force over the run, rotated by the candidate,
must point within 45° of +z (gravity, f = −g). Among the four rotations about that up axis, the
one whose body-frame f_x, f_y best match the GNSS lateral and along-track accelerations
(kinematics.signal_cost, moving epochs) wins. Observable when the best normalised cost is below
``GROSS_MAX_COST`` and the runner-up's is at least ``GROSS_MARGIN`` times larger; without motion
only the up axis is known.

Yaw from the acceleration directions (:func:`acceleration_yaw`; a walk, where the GNSS
accelerations are too noisy for the cost test: Doppler σ 0.1 m/s at 4 Hz is ~0.6 m/s² and a walk
turns at ~1 m/s²). In the body frame of the best candidate, the vehicle's forward axis at yaw δ
(clockwise from body y, as the misalignment below) makes a_along = f_x sin δ + f_y cos δ and
a_lateral = f_x cos δ − f_y sin δ; the least-squares δ (a 2-D orthogonal Procrustes / Wahba
problem, closed form) is δ = atan2(Σ a_along f_x − a_lateral f_y, Σ a_lateral f_x + a_along f_y).
A time offset lowers the correlation but does not turn the direction. σ: bootstrap over
``BLOCK_S`` blocks. Significance: the gross rotation (the multiple of 90° nearest to the
candidate turned by δ) is taken when at least ``MIN_BLOCKS`` blocks, σ ≤ ``FINE_MAX_SIGMA_DEG``,
and the residual to that multiple plus 3σ stays inside ±45° (no other multiple within 3σ).

Misalignment. With the gross rotation (or the previous estimate) the filter runs without the NHC
(which would force the answer); while driving straight (speed > ``STRAIGHT_MIN_SPEED``,
|yaw rate| < ``STRAIGHT_MAX_RATE_DEG_S``, after ``CONVERGE_S`` of filtering) the body-frame
velocity v_b = C_l_b v_l points along the vehicle's forward axis u. Its median direction gives
yaw δψ = atan2(u_x, u_y) and pitch δθ = asin(u_z), i.e. C_v_b' = euler_to_C_b_l(0, δθ, δψ) (the
vehicle frame in the filter's body frame b'), and the new mounting C_imu_v = C_v_b'ᵀ C_imu_b'.
Roll about the forward axis is not observable this way (kept). σ: a bootstrap of the medians over
``BLOCK_S`` blocks. This is how docs/real-data-lc.md found the drive's −6.79°/94.6° by hand.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from insgnss_cli.calibrate.kinematics import (
    MIN_EPOCHS,
    ImuIntegrals,
    Kinematics,
    gnss_signals,
    highpass,
    imu_signals,
    moving_mask,
    signal_cost,
)
from insgnss_cli.nav.frames import C_b_l_to_euler, euler_to_C_b_l

DEG = math.pi / 180.0
GROSS_MAX_COST = 1.0  # normalised residual of f_x, f_y (sum of two; 4 = opposite sign)
GROSS_MARGIN = 1.5
STRAIGHT_MIN_SPEED = 3.0
STRAIGHT_MAX_RATE_DEG_S = 3.0
CONVERGE_S = 30.0
BLOCK_S = 10.0
MIN_STRAIGHT_S = 20.0
MIN_BLOCKS = 3
FINE_MAX_SIGMA_DEG = 10.0


def rotations_90() -> list[np.ndarray]:
    """The 24 proper signed permutation matrices."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            C = np.zeros((3, 3))
            for i, (j, s) in enumerate(zip(perm, signs, strict=True)):
                C[i, j] = s
            if np.linalg.det(C) > 0:
                out.append(C)
    return out


def rpy_deg(C_imu_b: np.ndarray) -> list[float]:
    """``imu.mounting_rpy_deg`` of a rotation (the inverse of pipeline.imu_in_body's euler_to_C_b_l)."""
    r, p, y = C_b_l_to_euler(C_imu_b)
    out = [math.degrees(float(r)), math.degrees(float(p)), math.degrees(float(y))]
    out[2] = (out[2] + 180.0) % 360.0 - 180.0  # yaw in (−180, 180]
    return [0.0 if abs(a) < 1e-9 else a for a in out]


def C_of_rpy(rpy_deg_: tuple[float, float, float] | list[float]) -> np.ndarray:
    r, p, y = (a * DEG for a in rpy_deg_)
    return euler_to_C_b_l(r, p, y)


def nearest_90(C: np.ndarray) -> np.ndarray:
    """The signed permutation closest to a rotation (largest trace of CᵀR)."""
    return max(rotations_90(), key=lambda R: float(np.trace(C.T @ R)))


@dataclass
class FineYaw:
    yaw_deg: float  # forward axis clockwise from the candidate's body y
    sigma_deg: float
    correlation: float  # |Σ a·R f| / √(Σ|a|² Σ|f|²), 1 = perfect match
    n: int
    blocks: int


def acceleration_yaw(imu: ImuIntegrals, kin: Kinematics, C_imu_b: np.ndarray, shift: float = 0.0) -> FineYaw | None:
    """Yaw of the forward axis in the body frame ``C_imu_b`` from the directions of the horizontal
    accelerations (module docstring), moving epochs; None with fewer than ``MIN_EPOCHS`` of them."""
    valid = imu.covers(kin.t, kin.width, shift)
    t, g = kin.t[valid], gnss_signals(kin)[valid]
    mask = moving_mask(kin)[valid]
    if mask.sum() < MIN_EPOCHS:
        return None
    g_hp = highpass(t, g)[mask]
    f = highpass(t, imu_signals(imu.mean(t, kin.width, kin.order, shift), C_imu_b))[mask]
    lat, along, fx, fy = g_hp[:, 0], g_hp[:, 1], f[:, 0], f[:, 1]
    s_sin, s_cos = along * fx - lat * fy, lat * fx + along * fy

    def yaw(ix: np.ndarray) -> float:
        return math.atan2(float(s_sin[ix].sum()), float(s_cos[ix].sum()))

    ts = t[mask]
    block = np.floor((ts - ts[0]) / BLOCK_S).astype(int)
    by = [np.flatnonzero(block == b) for b in np.unique(block)]
    d = yaw(np.arange(len(ts)))
    rng = np.random.default_rng(5)
    boots = [yaw(np.concatenate([by[i] for i in rng.integers(0, len(by), len(by))])) for _ in range(300)]
    spread = np.angle(np.exp(1j * (np.asarray(boots) - d)))  # wrapped about the estimate
    sigma = math.degrees(float(np.std(spread, ddof=1))) if len(by) > 1 else math.inf
    corr = math.hypot(float(s_sin.sum()), float(s_cos.sum())) / math.sqrt(
        float(np.sum(f[:, :2] ** 2)) * float(np.sum(g_hp[:, :2] ** 2)))
    return FineYaw(math.degrees(d), sigma, corr, int(mask.sum()), len(by))


@dataclass
class Gross:
    C: np.ndarray
    up_observable: bool
    yaw_observable: bool
    cost: float
    runner_up_cost: float
    up_angle_deg: float
    n_moving: int
    candidates: list[dict]
    fine: FineYaw | None = None  # the acceleration-direction yaw in the frame of the cost's best candidate
    C_fine: np.ndarray | None = None  # that candidate turned by it (when significant)
    by_directions: bool = False  # the gross rotation was decided by the directions, not the cost test


def gross_mounting(imu: ImuIntegrals, dvel: np.ndarray, kin: Kinematics | None, configured: np.ndarray,
                   shift: float = 0.0) -> Gross:
    """The gross rotation from the data (see the module docstring); ``configured`` breaks ties
    (no motion: the configured rotation's yaw about the up axis is kept when its up axis agrees)."""
    f_mean = dvel.sum(axis=0) / max(float(imu.t[-1] - imu.t[0]), 1e-9)
    g_dir = f_mean / max(np.linalg.norm(f_mean), 1e-12)
    ups = []
    for C in rotations_90():
        ang = math.degrees(math.acos(float(np.clip((C @ g_dir)[2], -1.0, 1.0))))
        if ang < 45.0:
            ups.append((C, ang))
    up_angle = min(a for _, a in ups) if ups else 180.0
    cand = []
    for C, ang in ups:
        cost, n = signal_cost(imu, kin, C, shift) if kin is not None else (math.nan, 0)
        cand.append({"C": C, "rpy_deg": rpy_deg(C), "up_angle_deg": ang, "cost": cost, "n": n})
    finite = sorted((c for c in cand if math.isfinite(c["cost"])), key=lambda c: c["cost"])
    listing = [{"mounting_rpy_deg": [round(a, 3) for a in c["rpy_deg"]], "cost": _r(c["cost"])} for c in cand]
    cfg_gross = nearest_90(configured)
    if len(finite) >= 2:
        best, second = finite[0], finite[1]
        yaw_ok = best["cost"] < GROSS_MAX_COST and second["cost"] > GROSS_MARGIN * best["cost"]
        fine = acceleration_yaw(imu, kin, best["C"], shift)
        C, C_fine, by_dir = best["C"], None, False
        if fine is not None and fine.blocks >= MIN_BLOCKS and fine.sigma_deg <= FINE_MAX_SIGMA_DEG:
            C_fine = apply_misalignment(best["C"], 0.0, fine.yaw_deg)
            C_near = nearest_90(C_fine)
            residual = abs(rpy_deg(C_fine @ C_near.T)[2])
            if not yaw_ok and residual + 3.0 * fine.sigma_deg < 45.0:
                C, yaw_ok, by_dir = C_near, True, True
        return Gross(C, up_angle < 45.0, bool(yaw_ok), best["cost"], second["cost"], up_angle,
                     best["n"], listing, fine, C_fine, by_dir)
    # no motion: the up axis from gravity; the rotation about it from the configuration
    same_up = [c for c in cand if np.allclose(c["C"][2], cfg_gross[2])]
    pick = same_up[0]["C"] if same_up else (cand[0]["C"] if cand else cfg_gross)
    if same_up:
        pick = cfg_gross
    n = cand[0]["n"] if cand else 0
    return Gross(pick, up_angle < 45.0, False, math.nan, math.nan, up_angle, n, listing)


def _r(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(f"{x:.4g}")


@dataclass
class Misalignment:
    pitch_deg: float
    yaw_deg: float
    sigma_pitch_deg: float
    sigma_yaw_deg: float
    straight_s: float
    observable: bool
    lateral_rms_m_s: float


def misalignment(sol: dict, t_start: float, min_speed_m_s: float = STRAIGHT_MIN_SPEED) -> Misalignment:
    """Median direction of the body-frame velocity of a filter solution while going straight
    faster than ``min_speed_m_s``."""
    t = np.asarray(sol["t"])
    C = euler_to_C_b_l(sol["roll"], sol["pitch"], sol["heading"])
    v_b = np.einsum("nji,nj->ni", C, np.asarray(sol["v_enu"]))  # C_l_b v_l
    speed = np.linalg.norm(v_b, axis=1)
    hdg = np.unwrap(np.asarray(sol["heading"]))
    rate = np.gradient(hdg, t)
    # yaw rate over ~1 s: a moving mean of the rate
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    n = max(1, int(round(1.0 / dt)))
    rate = np.convolve(rate, np.ones(n) / n, mode="same")
    sel = (t > t_start + CONVERGE_S) & (speed > min_speed_m_s) & (np.abs(rate) < STRAIGHT_MAX_RATE_DEG_S * DEG)
    straight_s = float(sel.sum() * dt)
    if straight_s < MIN_STRAIGHT_S:
        return Misalignment(0.0, 0.0, math.inf, math.inf, straight_s, False, math.nan)
    u = v_b[sel] / speed[sel, None]
    yaw = np.degrees(np.arctan2(u[:, 0], u[:, 1]))
    pitch = np.degrees(np.arcsin(np.clip(u[:, 2], -1, 1)))
    ts = t[sel]
    block = np.floor((ts - ts[0]) / BLOCK_S).astype(int)
    ids = np.unique(block)
    rng = np.random.default_rng(7)
    by = [np.flatnonzero(block == b) for b in ids]
    boots = []
    for _ in range(300):
        pick = np.concatenate([by[i] for i in rng.integers(0, len(by), len(by))])
        boots.append((np.median(pitch[pick]), np.median(yaw[pick])))
    boots = np.array(boots)
    s_p, s_y = (float(np.std(boots[:, j], ddof=1)) for j in range(2)) if len(by) > 1 else (math.inf, math.inf)
    yaw_m, pitch_m = float(np.median(yaw)), float(np.median(pitch))
    lateral = v_b[sel, 0] - speed[sel] * math.sin(yaw_m * DEG)
    return Misalignment(pitch_m, yaw_m, s_p, s_y, straight_s, len(by) >= 3,
                        float(np.sqrt(np.mean(lateral**2))))


def apply_misalignment(C_imu_b: np.ndarray, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """C_imu_v = C_v_b'ᵀ C_imu_b' with C_v_b' = euler_to_C_b_l(0, pitch, yaw): the vehicle's forward
    axis at ``yaw_deg`` clockwise from body y (as course − heading) and ``pitch_deg`` up."""
    C_v_b = euler_to_C_b_l(0.0, pitch_deg * DEG, yaw_deg * DEG)
    return C_v_b.T @ C_imu_b


def turned_mounting(mounting_rpy_deg: tuple[float, float, float] | list[float], yaw_deg: float) -> list[float]:
    """``imu.mounting_rpy_deg`` whose forward axis is the configured one's turned by ``yaw_deg``
    clockwise about body z (the value to write when course − heading is ``yaw_deg``); for a pure
    yaw mounting ψ the result is ψ − ``yaw_deg``."""
    return rpy_deg(apply_misalignment(C_of_rpy(mounting_rpy_deg), 0.0, yaw_deg))


def same_forward_axis(C_imu_v: np.ndarray, middle_deg: float) -> list[float]:
    """``mounting_rpy_deg`` (r, ``middle_deg``, y) with the same forward axis (IMU-frame direction of
    body y) as ``C_imu_v``: the roll about the forward axis is not observable, so the middle angle
    of the gross rotation is kept and r, y carry the pitch and yaw misalignment (the form of
    configs/rtklibexplorer-drive.yaml: [-6.79, 0, 94.6])."""
    from scipy.optimize import least_squares

    fwd = C_imu_v.T @ np.array([0.0, 1.0, 0.0])
    start = rpy_deg(C_imu_v)

    def resid(x):
        C = C_of_rpy((x[0], middle_deg, x[1]))
        return np.cross(C.T @ np.array([0.0, 1.0, 0.0]), fwd) + 0.1 * (C.T @ np.array([0.0, 1.0, 0.0]) - fwd)

    r = least_squares(resid, [start[0], start[2]], x_scale=1.0, diff_step=1e-6)
    if np.linalg.norm(resid(r.x)) > 1e-7:  # this form cannot hold that axis (e.g. no 90° yaw): plain Euler
        return start
    out = [float(r.x[0]), float(middle_deg), float((r.x[1] + 180.0) % 360.0 - 180.0)]
    return [0.0 if abs(a) < 1e-9 else a for a in out]
