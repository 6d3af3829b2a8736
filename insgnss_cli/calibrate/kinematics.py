"""Vehicle kinematics from GNSS and IMU for ``insgnss calibrate``: lag scans (IMU time offset,
GNSS velocity latency) and the signal comparisons the gross mounting uses.

GNSS side. From positions (ENU about the median fix): velocities at the midpoints of consecutive
epochs, ``v_{k+½} = (r_{k+1} − r_k)/Δt``, and accelerations at the epochs,
``a_k = (v_{k+½} − v_{k−½})/Δt``: the true acceleration averaged with a *triangle* of half-width
Δt. From the reported velocities (shifted to their validity time, tag − latency): accelerations
at the midpoints, ``(v_{k+1} − v_k)/Δt``: a *boxcar* of width Δt. Which one is used: the source
whose acceleration noise (estimated from the data's own high differences) is smaller than
``POSITION_ACCEL_NOISE_MAX`` for positions (delay-free, preferred: a receiver's velocity can be a
filter output that lags in a frequency-dependent way), else the velocities. Heading rate ψ̇
(clockwise from north) from the same differences of the velocity direction; along-track and
lateral (right) accelerations by projecting ``a`` on the velocity direction at the same instant.

IMU side: the same averaging kernel applied exactly through the cumulative integrals of the
increments (sample k covers (t[k−1], t[k]]): a boxcar mean over [c − Δ/2, c + Δ/2] is
``(S(c + Δ/2) − S(c − Δ/2))/Δ`` with ``S`` the running sum of increments, and the triangle is the
second difference of ``∫S``. So both sides carry the same smoothing and no lag is introduced.
Body-frame comparisons: ``f_x ↔ a_lateral``, ``f_y ↔ a_along``, ``ω_z ↔ −ψ̇``. Each signal is
high-passed the same way on both sides (centred moving mean over ``HIGHPASS_S`` subtracted:
road grade and a mounting tilt leak gravity into ``f_y`` slowly) and its cost normalised by the
variance of its GNSS series.
(The high-pass is long: a short one removes most of a turn's yaw rate and leaves the noise.)

Moving epochs (:func:`motion`): a car's course is defined above ``MIN_SPEED_M_S``; a platform
that never reaches it (the 95th percentile of the GNSS speed below it: a walk, a hand-held or
body-worn unit) uses the speed at which the course over ground has a σ of ``COURSE_SIGMA_DEG``:
σ_course ≈ σ_v / v for a velocity σ σ_v across the track, so v_min = σ_v / sin(``COURSE_SIGMA_DEG``)
with the median horizontal GNSS velocity σ (from the positions, √2 σ_r / Δt, without
velocities), at least ``WALK_MIN_SPEED_M_S``.

Lag scans: cost(d) on a grid of ``LAG_STEP_S`` over ±``LAG_RANGE_S``, minimum refined by a
parabola through the three grid points around it (sub-sample resolution); σ from a bootstrap over
contiguous blocks of the selected epochs (block cost curves resampled with replacement), and the
curvature σ for information.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from insgnss_cli.estimation.measurements.lc import LcMeasurement
from insgnss_cli.nav.earth import C_e_l, ecef_to_geodetic

LAG_RANGE_S = 1.0
LAG_STEP_S = 0.01
HIGHPASS_S = 30.0
MIN_SPEED_M_S = 3.0  # heading rate and lateral acceleration need a defined course (a car's)
COURSE_SIGMA_DEG = 10.0  # below a car's speeds: moving where the course σ is at most this
WALK_MIN_SPEED_M_S = 0.5
POSITION_ACCEL_NOISE_MAX = 1.0  # m/s²: positions differenced twice are usable below this
BOOT_BLOCKS = 20
BOOT_SAMPLES = 400
MIN_EPOCHS = 40  # fewer moving GNSS epochs: nothing to compare, "not observable"


@dataclass
class GnssTrack:
    """GNSS fixes in a local ENU frame (about the median fix)."""

    t: np.ndarray  # (N,) position epochs
    r: np.ndarray  # (N, 3) ENU [m]
    sig_r: np.ndarray  # (N, 3) ENU σ
    tv: np.ndarray  # (M,) velocity tags
    v: np.ndarray  # (M, 3) ENU [m/s]
    sig_v: np.ndarray  # (M, 3)
    C_e_l0: np.ndarray  # ECEF → that ENU frame
    r0_e: np.ndarray
    lat0: float
    lon0: float
    dt: float  # nominal epoch interval


def gnss_track(meas: list[LcMeasurement]) -> GnssTrack:
    pos = [m for m in meas if m.r_e is not None]
    r_e = np.array([m.r_e for m in pos])
    lat, lon, _ = ecef_to_geodetic(np.median(r_e, axis=0))
    C = C_e_l(float(lat), float(lon))
    r0 = np.median(r_e, axis=0)
    t = np.array([m.t for m in pos])
    r = (r_e - r0) @ C.T
    sig_r = np.array([np.sqrt(np.maximum(np.diag(C @ m.R_pos @ C.T), 0.0)) for m in pos])
    vel = [m for m in meas if m.v_e is not None]
    tv = np.array([m.t for m in vel])
    v = np.array([C @ m.v_e for m in vel]).reshape(-1, 3)
    sig_v = np.array([np.sqrt(np.maximum(np.diag(C @ m.R_vel @ C.T), 0.0)) for m in vel]).reshape(-1, 3)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    return GnssTrack(t, r, sig_r, tv, v, sig_v, C, r0, float(lat), float(lon), dt)


@dataclass
class Motion:
    """How the trial moves: ``platform`` "vehicle" (reaches ``MIN_SPEED_M_S``), "pedestrian" (a
    walk, or any platform below car speeds) or "static" (fewer than ``MIN_EPOCHS`` GNSS epochs
    above the speed threshold)."""

    platform: str
    min_speed_m_s: float  # moving epochs are faster than this
    speed_p95_m_s: float

    @property
    def travel(self) -> str:
        """The word for going straight ahead (user-facing notes)."""
        return "driving" if self.platform == "vehicle" else "walking"


def motion(track: GnssTrack) -> Motion:
    """The platform and the moving-speed threshold of a trial (module docstring)."""
    if len(track.tv) > 1:
        speed, sig_v = np.hypot(track.v[:, 0], track.v[:, 1]), np.hypot(track.sig_v[:, 0], track.sig_v[:, 1])
    elif len(track.t) > 2:
        _, vm = midpoint_velocity(track)
        speed = np.hypot(vm[:, 0], vm[:, 1])
        sig_v = math.sqrt(2.0) * np.hypot(track.sig_r[:, 0], track.sig_r[:, 1]) / track.dt
    else:
        return Motion("static", MIN_SPEED_M_S, 0.0)
    p95 = float(np.percentile(speed, 95)) if len(speed) else 0.0
    if p95 >= MIN_SPEED_M_S:
        return Motion("vehicle", MIN_SPEED_M_S, p95)
    sig = float(np.median(sig_v)) if len(sig_v) else math.inf
    v_min = min(max(sig / math.sin(math.radians(COURSE_SIGMA_DEG)), WALK_MIN_SPEED_M_S), MIN_SPEED_M_S)
    return Motion("pedestrian" if np.sum(speed > v_min) >= MIN_EPOCHS else "static", v_min, p95)


def _regular_pairs(t: np.ndarray, dt: float) -> np.ndarray:
    """Indices k with t[k+1] − t[k] within 10 % of the nominal interval."""
    d = np.diff(t)
    return np.flatnonzero(np.abs(d - dt) < 0.1 * dt)


def midpoint_velocity(track: GnssTrack) -> tuple[np.ndarray, np.ndarray]:
    """(t, v) at the midpoints of consecutive regular position epochs (boxcar of Δt)."""
    k = _regular_pairs(track.t, track.dt)
    dt = (track.t[k + 1] - track.t[k])[:, None]
    return 0.5 * (track.t[k] + track.t[k + 1]), (track.r[k + 1] - track.r[k]) / dt


@dataclass
class Kinematics:
    """GNSS-derived signals at the kernel centres ``t``, with the kernel's order (1 boxcar, 2 triangle)."""

    t: np.ndarray
    a: np.ndarray  # (N, 3) ENU acceleration
    v: np.ndarray  # (N, 3) ENU velocity at the centre
    heading_rate: np.ndarray  # (N,) rad/s, clockwise from north
    width: float  # Δt of the kernel
    order: int
    source: str
    accel_noise: float  # estimated noise of |a| per axis [m/s²]
    min_speed: float = MIN_SPEED_M_S  # moving epochs: faster than this (motion())

    @property
    def speed(self) -> np.ndarray:
        return np.hypot(self.v[:, 0], self.v[:, 1])

    def along_lateral(self) -> tuple[np.ndarray, np.ndarray]:
        s = np.maximum(self.speed, 1e-9)
        e, n = self.v[:, 0] / s, self.v[:, 1] / s
        return self.a[:, 0] * e + self.a[:, 1] * n, self.a[:, 0] * n - self.a[:, 1] * e


def _second_diff(tm: np.ndarray, vm: np.ndarray, dt: float):
    """Centres, differences and mean of consecutive regular samples of (tm, vm)."""
    k = _regular_pairs(tm, dt)
    d = (tm[k + 1] - tm[k])[:, None]
    a = (vm[k + 1] - vm[k]) / d
    vc = 0.5 * (vm[k + 1] + vm[k])
    h0, h1 = np.arctan2(vm[k, 0], vm[k, 1]), np.arctan2(vm[k + 1, 0], vm[k + 1, 1])
    rate = np.angle(np.exp(1j * (h1 - h0))) / d[:, 0]
    return 0.5 * (tm[k] + tm[k + 1]), a, vc, rate


def _noise_of_differences(x: np.ndarray, t: np.ndarray, dt: float, order: int) -> float:
    """Robust white-noise σ of a series from its ``order``-th differences over regular runs."""
    d = x.copy()
    tt = t.copy()
    for _ in range(order):
        ok = np.abs(np.diff(tt) - dt) < 0.1 * dt
        d = np.diff(d, axis=0)[ok]
        tt = tt[1:][ok]
    if len(d) < 10:
        return math.inf
    factor = math.sqrt(math.comb(2 * order, order))  # var of an order-th difference of white noise
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0) * 1.4826
    return float(np.sqrt(np.mean(mad**2)) / factor)


def gnss_kinematics(track: GnssTrack, latency_s: float, prefer: str | None = None,
                    min_speed_m_s: float = MIN_SPEED_M_S) -> Kinematics:
    """Accelerations and heading rate from positions (triangle kernel) or latency-corrected
    velocities (boxcar), whichever is less noisy (positions up to ``POSITION_ACCEL_NOISE_MAX``);
    epochs faster than ``min_speed_m_s`` count as moving."""
    dt = track.dt
    sig_p = _noise_of_differences(track.r, track.t, dt, 3)
    noise_pos = sig_p * math.sqrt(6.0) / dt**2
    have_v = len(track.tv) > 10
    noise_vel = math.inf
    if have_v:
        sig_v = _noise_of_differences(track.v, track.tv, dt, 2)
        noise_vel = sig_v * math.sqrt(2.0) / dt
    use_pos = prefer == "position" or (prefer is None and (noise_pos <= POSITION_ACCEL_NOISE_MAX or not have_v))
    if use_pos:
        tm, vm = midpoint_velocity(track)
        tc, a, vc, rate = _second_diff(tm, vm, dt)
        return Kinematics(tc, a, vc, rate, dt, 2, "positions (differenced twice)", noise_pos, min_speed_m_s)
    tc, a, vc, rate = _second_diff(track.tv - latency_s, track.v, dt)
    return Kinematics(tc, a, vc, rate, dt, 1, f"velocities at tag - {latency_s:.3f} s (differenced once)", noise_vel,
                      min_speed_m_s)


# ------------------------------------------------------------------ IMU side
class ImuIntegrals:
    """Exact kernel means of the IMU rates from cumulative sums of the increments (N, 6)."""

    def __init__(self, t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray) -> None:
        inc = np.hstack((dtheta, dvel))
        self.t = t
        self.S = np.cumsum(inc, axis=0)  # ∫ from t[0] to t[k]
        self.S -= self.S[0]  # sample 0 has no interval
        dtk = np.diff(t)[:, None]
        self.S2 = np.vstack((np.zeros((1, 6)), np.cumsum(0.5 * (self.S[1:] + self.S[:-1]) * dtk, axis=0)))

    def _interp(self, x: np.ndarray, tq: np.ndarray, shift: float) -> np.ndarray:
        tt = self.t + shift
        out = np.empty((len(tq), x.shape[1]))
        for j in range(x.shape[1]):
            out[:, j] = np.interp(tq, tt, x[:, j])
        return out

    def mean(self, tc: np.ndarray, width: float, order: int, shift: float = 0.0) -> np.ndarray:
        """Kernel mean of (ω, f) (N, 6) at the centres, IMU time tags shifted by ``shift``."""
        if order == 1:
            h = 0.5 * width
            return (self._interp(self.S, tc + h, shift) - self._interp(self.S, tc - h, shift)) / width
        s2 = self._interp(self.S2, np.concatenate((tc + width, tc, tc - width)), shift)
        n = len(tc)
        return (s2[:n] - 2.0 * s2[n:2 * n] + s2[2 * n:]) / width**2

    def covers(self, tc: np.ndarray, width: float, shift: float) -> np.ndarray:
        return (tc - width - LAG_RANGE_S >= self.t[0] + shift) & (tc + width + LAG_RANGE_S <= self.t[-1] + shift)


def highpass(t: np.ndarray, x: np.ndarray, span_s: float = HIGHPASS_S) -> np.ndarray:
    """x minus its centred moving mean over ±span/2 (samples at irregular times allowed)."""
    c = np.vstack((np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)))
    lo = np.searchsorted(t, t - 0.5 * span_s, side="left")
    hi = np.searchsorted(t, t + 0.5 * span_s, side="right")
    n = (hi - lo).reshape((-1,) + (1,) * (x.ndim - 1))
    return x - (c[hi] - c[lo]) / n


def gnss_signals(kin: Kinematics) -> np.ndarray:
    """(N, 3): lateral accel, along-track accel, −heading rate (the body-frame f_x, f_y, ω_z)."""
    along, lat = kin.along_lateral()
    return np.stack((lat, along, -kin.heading_rate), axis=1)


def imu_signals(means: np.ndarray, C_imu_b: np.ndarray, lever: np.ndarray | None = None,
                wdot: np.ndarray | None = None, speed: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) f_x, f_y, ω_z in the body frame from kernel means (ω, f) in the IMU frame; with the
    antenna ``lever`` (body) and the angular acceleration ``wdot`` (IMU frame), the antenna's:
    a_ant = a + ω̇×l + ω×(ω×l), and its course rate changes by d/dt((ω×l)_x / v) ≈ (ω̇×l)_x / v.
    (Without it a forward lever arm l_y looks like a lead of l_y / v: 0.12 s for 1.2 m at 10 m/s.)"""
    w_b = means[:, 0:3] @ C_imu_b.T
    f_b = means[:, 3:6] @ C_imu_b.T
    out = np.stack((f_b[:, 0], f_b[:, 1], w_b[:, 2]), axis=1)
    if lever is not None and wdot is not None and np.any(lever):
        wd_b = wdot @ C_imu_b.T
        tang = np.cross(wd_b, lever)
        cent = np.cross(w_b, np.cross(w_b, lever))
        out[:, 0] += tang[:, 0] + cent[:, 0]
        out[:, 1] += tang[:, 1] + cent[:, 1]
        if speed is not None:
            out[:, 2] -= tang[:, 0] / np.maximum(speed, 1.0)
    return out


def _imu_signals_at(imu: ImuIntegrals, kin: Kinematics, t: np.ndarray, d: float, C_imu_b: np.ndarray,
                    lever: np.ndarray | None, speed: np.ndarray) -> np.ndarray:
    means = imu.mean(t, kin.width, kin.order, d)
    wdot = None
    if lever is not None and np.any(lever):
        h = 0.5 * kin.width
        wdot = (imu.mean(t + h, kin.width, kin.order, d)[:, 0:3] - imu.mean(t - h, kin.width, kin.order, d)[:, 0:3]) \
            / (2.0 * h)
    return imu_signals(means, C_imu_b, lever, wdot, speed)


def moving_mask(kin: Kinematics) -> np.ndarray:
    return kin.speed > kin.min_speed


@dataclass
class LagScan:
    value: float
    sigma: float
    sigma_curvature: float
    lags: np.ndarray
    cost: np.ndarray
    observable: bool
    n: int
    note: str


def parabolic_min(lags: np.ndarray, cost: np.ndarray) -> tuple[float, float]:
    """Sub-grid minimum of a cost curve and the curvature there (parabola through 3 points)."""
    i = int(np.argmin(cost))
    if i == 0 or i == len(cost) - 1:
        return float(lags[i]), 0.0
    y0, y1, y2 = cost[i - 1], cost[i], cost[i + 1]
    h = lags[1] - lags[0]
    den = y0 - 2.0 * y1 + y2
    if den <= 0:
        return float(lags[i]), 0.0
    return float(lags[i] + 0.5 * h * (y0 - y2) / den), float(den / h**2)


def scan(lags: np.ndarray, block_costs: np.ndarray, n: int, rng: np.random.Generator) -> LagScan:
    """Minimum of the summed block cost curves (B, L), bootstrap σ over the blocks."""
    total = block_costs.sum(axis=0)
    value, curv = parabolic_min(lags, total)
    at_edge = int(np.argmin(total)) in (0, len(lags) - 1)
    boots = []
    nb = block_costs.shape[0]
    for _ in range(BOOT_SAMPLES):
        pick = rng.integers(0, nb, nb)
        boots.append(parabolic_min(lags, block_costs[pick].sum(axis=0))[0])
    sigma = float(np.std(boots, ddof=1)) if nb > 1 else math.inf
    # curvature σ: S(d) = Σ r², σ_r² ≈ S_min / n, σ_d² = 2 σ_r² / S''
    s_curv = math.sqrt(2.0 * float(total.min()) / n / curv) if curv > 0 and n > 0 else math.inf
    sigma = max(sigma, s_curv)
    observable = not at_edge and math.isfinite(sigma) and sigma < 0.1
    note = "minimum at the edge of the scanned range" if at_edge else ""
    return LagScan(value, sigma, s_curv, lags, total, observable, n, note)


def _blocks(n: int, nb: int = BOOT_BLOCKS) -> list[np.ndarray]:
    return [b for b in np.array_split(np.arange(n), nb) if len(b)]


def velocity_latency(track: GnssTrack, rng: np.random.Generator) -> LagScan | None:
    """Lag L of the reported velocity behind the differenced positions: v_rep(tag) vs v_diff(tag − L)."""
    if len(track.tv) < MIN_EPOCHS:
        return None
    tm, vm = midpoint_velocity(track)
    if len(tm) < MIN_EPOCHS:
        return None
    lags = np.arange(-0.5, LAG_RANGE_S + 1e-9, LAG_STEP_S / 2)
    speed = np.hypot(track.v[:, 0], track.v[:, 1])
    inside = (track.tv - LAG_RANGE_S > tm[0]) & (track.tv + 0.5 < tm[-1]) & (speed > 1.0)
    # both neighbouring midpoints of every lag within one interval of a regular pair
    sel = np.flatnonzero(inside)
    if len(sel) < MIN_EPOCHS:
        return None
    gaps = np.diff(tm) > 1.5 * track.dt
    ok = np.ones(len(sel), dtype=bool)
    for L in (lags[0], lags[-1], 0.0):
        j = np.clip(np.searchsorted(tm, track.tv[sel] - L) - 1, 0, len(tm) - 2)
        ok &= ~gaps[j]
    sel = sel[ok]
    if len(sel) < MIN_EPOCHS:
        return None
    v_rep = track.v[sel]
    blocks = _blocks(len(sel))
    costs = np.zeros((len(blocks), len(lags)))
    for i, L in enumerate(lags):
        vd = np.stack([np.interp(track.tv[sel] - L, tm, vm[:, j]) for j in range(3)], axis=1)
        r2 = np.sum((v_rep - vd) ** 2, axis=1)
        for b, idx in enumerate(blocks):
            costs[b, i] = r2[idx].sum()
    return scan(lags, costs, len(sel), rng)


def time_offset(imu: ImuIntegrals, kin: Kinematics, C_imu_b: np.ndarray, rng: np.random.Generator,
                lever: np.ndarray | None = None) -> LagScan | None:
    """IMU time offset d (IMU time = tag + d, as ``imu.time_offset_s``): the d that best matches the
    body-frame f_x, f_y, ω_z of the IMU to the GNSS lateral/along-track acceleration and −ψ̇."""
    lags = np.arange(-LAG_RANGE_S, LAG_RANGE_S + 1e-9, LAG_STEP_S)
    valid = imu.covers(kin.t, kin.width, 0.0)
    t, g = kin.t[valid], gnss_signals(kin)[valid]
    mask = moving_mask(kin)[valid]
    if mask.sum() < MIN_EPOCHS:
        return None
    g_hp = highpass(t, g)
    speed = kin.speed[valid]
    scale = np.var(g_hp[mask], axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    sel = np.flatnonzero(mask)
    blocks = _blocks(len(sel))
    costs = np.zeros((len(blocks), len(lags)))
    for i, d in enumerate(lags):
        s = highpass(t, _imu_signals_at(imu, kin, t, d, C_imu_b, lever, speed))
        r2 = np.sum((s[sel] - g_hp[sel]) ** 2 / scale, axis=1)
        for b, idx in enumerate(blocks):
            costs[b, i] = r2[idx].sum()
    return scan(lags, costs, len(sel), rng)


def signal_cost(imu: ImuIntegrals, kin: Kinematics, C_imu_b: np.ndarray, shift: float = 0.0) -> tuple[float, int]:
    """Normalised mean squared residual of the three body-frame signals (f_x, f_y only: the
    accelerations, which tell a rotation about the vertical), moving epochs."""
    valid = imu.covers(kin.t, kin.width, shift)
    t, g = kin.t[valid], gnss_signals(kin)[valid]
    mask = moving_mask(kin)[valid]
    if mask.sum() < MIN_EPOCHS:
        return math.nan, int(mask.sum())
    g_hp = highpass(t, g)
    s = highpass(t, imu_signals(imu.mean(t, kin.width, kin.order, shift), C_imu_b))
    var = np.var(g_hp[mask], axis=0)
    r = np.mean((s[mask] - g_hp[mask]) ** 2, axis=0) / np.where(var > 0, var, 1.0)
    return float(r[0] + r[1]), int(mask.sum())
