"""``insgnss allan``: IMU noise identification from a static span by the overlapping Allan deviation.

Input: the ``/imu`` increments of a trial (``dtheta`` rad, ``dvel`` m/s per sample). The
integrated increments are the "phase" of IEEE Std 952-1997 / NIST SP 1065 (angle for a gyro,
velocity for an accelerometer), so the overlapping Allan variance at τ = m τ0 is (SP 1065 eq. 11)

    σ²(τ) = Σ_{i=0}^{P-2m-1} (x_{i+2m} − 2 x_{i+m} + x_i)² / (2 τ² (P − 2m)),   x = cumsum(increments),

in rad/s or m/s² (P = N + 1 phase points for N increments). The constant part of the rate
(Earth rate, gravity, turn-on bias) cancels in the second difference; it is removed before the
cumulative sum only to keep the sum small (rounding). One compiled O(N)-per-τ loop
(:func:`overlapping_avar`); checked against ``allantools.oadev`` in the tests.

τ grid: m = round(10^(k/10)) (10 per decade, duplicates dropped) from 1 up to N / ``MIN_CLUSTERS``.
Relative uncertainty of an overlapping ADEV point: u(m) ≈ 1 / sqrt(2 (N/m − 1)) (IEEE 952 Annex C,
eq. C.3 with K = N/m clusters).

Fits per axis (IEEE 952 Annex C; El-Sheimy, Hou & Niu, IEEE TIM 57(1) 2008):

* angle / velocity random walk N: the τ left of the curve's minimum whose local slope
  d log σ / d log τ lies within ``SLOPE_BAND`` of −½; a −½ line log σ = log N − ½ log τ fitted
  there by weighted least squares (weights 1/u²); N = σ(τ = 1 s) of that line. Its uncertainty
  treats the fitted points as fully correlated (overlapping estimates are): the u-weighted mean of
  their u's, not the ~1/sqrt(n) of independent points.
* bias instability B = min σ(τ) / 0.664 (flicker floor, Annex C.1.3: σ = B sqrt(2 ln 2 / π)),
  with the τ of the minimum; its uncertainty u(m) at the minimum. When the minimum is the last
  τ the curve never turned up: B is an upper bound (``bias_instability_is_upper_bound``).
* rate random walk K: the τ right of the minimum whose local slope lies within ``SLOPE_BAND``
  of +½ (at least two points); σ(τ) = K sqrt(τ/3), so K = σ(τ) sqrt(3/τ) of the fitted +½ line;
  ``None`` with "not reached" otherwise.
* for the filter config: a first-order Gauss–Markov in-run bias (the model the filter and the
  simulator use, stationary σ_GM, correlation time T) fitted with the white noise to the curve
  (weighted least squares in log σ). Its Allan variance (driving noise q² = 2σ_GM²/T; Annex C.1.6
  "correlated noise", in the form of El-Sheimy et al. eq. 14):

      σ²_GM(τ) = (σ_GM T / τ)² [2τ/T − 3 + 4 e^{−τ/T} − e^{−2τ/T}],

  which rises as q sqrt(τ/3) for τ ≪ T, peaks at ≈ 0.618 σ_GM near τ ≈ 1.89 T and falls as
  q T / sqrt(τ) beyond. :func:`theoretical_adev` gives white + Gauss–Markov, which is also how a
  simulator parameter set maps to the Allan figures.

The ``imu:`` block uses the config's keys (``insgnss_cli.config.ImuCfg``): the worst (largest)
axis of ARW / VRW, and the Gauss–Markov pair (σ, T) of the axis with the largest σ_GM; when that
fit is not determined by the data (T outside the τ range), σ = B and T = τ at the minimum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from insgnss_cli.errors import InputError

G0 = 9.80665
RAD_S_TO_DEG_H = 180.0 / math.pi * 3600.0
RAD_RT_S_TO_DEG_RT_H = 180.0 / math.pi * 60.0  # rad/√s → deg/√h
M_S_RT_S_TO_M_S_RT_H = 60.0  # m/s/√s → m/s/√h
RAD_S_RT_S_TO_DEG_H_RT_H = RAD_S_TO_DEG_H * 60.0  # rad/s/√s → deg/h/√h
MS2_TO_MG = 1.0 / (1e-3 * G0)
FLICKER = 0.664  # sqrt(2 ln 2 / π), IEEE 952 Annex C
TAU_PER_DECADE = 10
MIN_CLUSTERS = 5  # largest τ = N/5 (u ≈ 0.35 there)
MIN_FIT_TAU_S = 100.0  # the bias-instability fit needs τ up to at least this
MIN_SPAN_S = MIN_CLUSTERS * MIN_FIT_TAU_S  # so the static span must be this long
SLOPE_BAND = 0.1  # |local slope ∓ ½| within this
# stillness: the ZUPT detector with the config defaults (insgnss_cli.config.ZuptCfg)
STILL_WINDOW_S = 2.0
STILL_ACCEL_STD_M_S2 = 0.15
STILL_GYRO_STD_DEG_S = 2.0
STILL_EDGE_S = 1.0  # trimmed off both ends of a detected span


# ------------------------------------------------------------------ Allan deviation
@njit(cache=True)
def _oavar_sums(x: np.ndarray, ms: np.ndarray) -> np.ndarray:
    """Mean squared second difference of each row of the phase x (K, P) at every lag m."""
    k_rows, p = x.shape
    out = np.empty((k_rows, ms.size))
    for r in range(k_rows):
        xr = x[r]
        for j in range(ms.size):
            m = ms[j]
            n = p - 2 * m
            total = 0.0
            i = 0
            while i < n:  # blocks of 4096, summed separately: rounding grows with log, not N
                stop = min(i + 4096, n)
                block = 0.0
                for q in range(i, stop):
                    d = xr[q + 2 * m] - 2.0 * xr[q + m] + xr[q]
                    block += d * d
                total += block
                i = stop
            out[r, j] = total / n
    return out


def tau_lags(n: int, per_decade: int = TAU_PER_DECADE, min_clusters: int = MIN_CLUSTERS) -> np.ndarray:
    """Log-spaced averaging factors m (int64) from 1 to n // min_clusters."""
    m_max = max(1, n // min_clusters)
    k = np.arange(0, int(math.floor(per_decade * math.log10(m_max))) + 1)
    return np.unique(np.round(10.0 ** (k / per_decade)).astype(np.int64))


def overlapping_avar(increments: np.ndarray, tau0: float, ms: np.ndarray) -> np.ndarray:
    """Overlapping Allan variance (len(ms), K) of the rates of per-sample ``increments`` (N, K)."""
    inc = np.asarray(increments, dtype=float)
    if inc.ndim == 1:
        inc = inc[:, None]
    inc = inc - inc.mean(axis=0)
    x = np.zeros((inc.shape[1], inc.shape[0] + 1))
    np.cumsum(inc.T, axis=1, out=x[:, 1:])
    sums = _oavar_sums(x, np.ascontiguousarray(ms, dtype=np.int64))
    tau = np.asarray(ms, dtype=float) * tau0
    return (sums / (2.0 * tau**2)).T


def relative_uncertainty(n: int, ms: np.ndarray) -> np.ndarray:
    """≈ 1 / sqrt(2 (N/m − 1)) of an overlapping ADEV point (IEEE 952 Annex C, eq. C.3)."""
    return 1.0 / np.sqrt(2.0 * np.maximum(n / np.asarray(ms, dtype=float) - 1.0, 1.0))


def gauss_markov_avar(tau: np.ndarray, sigma: float, t_corr: float) -> np.ndarray:
    """Allan variance of a first-order Gauss–Markov rate (stationary σ, correlation time T)."""
    x = np.asarray(tau, dtype=float) / t_corr
    # 2x − 3 + 4e^{−x} − e^{−2x} → 2x³/3 − x⁴/2 for small x: the series there (cancellation)
    xs = np.maximum(x, 1e-3)
    bracket = np.where(x < 1e-3, 2.0 * x**3 / 3.0 - x**4 / 2.0, 2.0 * xs - 3.0 + 4.0 * np.exp(-xs) - np.exp(-2.0 * xs))
    return sigma**2 * bracket / np.maximum(x, 1e-300) ** 2


def theoretical_adev(
    tau: np.ndarray, noise_density: float, gm_sigma: float, gm_tau_s: float, rrw: float = 0.0
) -> np.ndarray:
    """ADEV of white noise N/√τ + a Gauss–Markov bias (σ, T) (+ rate random walk K sqrt(τ/3))."""
    tau = np.asarray(tau, dtype=float)
    avar = noise_density**2 / tau + rrw**2 * tau / 3.0
    if gm_sigma > 0.0:
        avar = avar + gauss_markov_avar(tau, gm_sigma, gm_tau_s)
    return np.sqrt(avar)


# ------------------------------------------------------------------ fits
@dataclass
class AxisFit:
    """Noise figures of one axis, SI (rad/s-based for gyros, m/s²-based for accelerometers)."""

    white: float | None  # N [rad/√s or m/s/√s]
    white_sigma: float | None
    white_tau: tuple[float, float] | None  # τ range of the −½ fit
    bias_instability: float  # B [rad/s or m/s²]
    bias_instability_sigma: float
    bias_instability_tau: float
    bias_upper_bound: bool
    rrw: float | None  # K [rad/s/√s or m/s²/√s]
    rrw_sigma: float | None
    rrw_tau: tuple[float, float] | None
    gm_sigma: float | None  # fitted Gauss–Markov stationary σ
    gm_sigma_sigma: float | None
    gm_tau: float | None
    gm_tau_sigma: float | None
    gm_ok: bool


def _line_fit(tau: np.ndarray, adev: np.ndarray, u: np.ndarray, sel: np.ndarray, slope: float):
    """Intercept at τ = 1 s of a fixed-slope line in log-log (weights 1/u²) and its relative σ."""
    w = 1.0 / u[sel] ** 2
    ln_c = float(np.sum(w * (np.log(adev[sel]) - slope * np.log(tau[sel]))) / np.sum(w))
    rel = float(np.sum(w * u[sel]) / np.sum(w))  # fully correlated points
    c = math.exp(ln_c)
    return c, c * rel, (float(tau[sel].min()), float(tau[sel].max()))


def _region(mask: np.ndarray, anchor: int, side: str) -> np.ndarray:
    """The contiguous run of ``mask`` nearest to ``anchor`` on one side (left: ≤, right: >)."""
    idx = np.flatnonzero(mask)
    idx = idx[idx <= anchor] if side == "left" else idx[idx > anchor]
    if idx.size == 0:
        return np.zeros_like(mask)
    # the longest contiguous run (noise can tip single points in or out)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    best = max(runs, key=len)
    out = np.zeros_like(mask)
    out[best] = True
    return out


def _gm_fit(tau: np.ndarray, adev: np.ndarray, u: np.ndarray, lo: int, n0: float, b: float, t_min: float):
    """White + Gauss–Markov fitted to the curve from index lo: (σ, σ_σ, T, σ_T, ok)."""
    from scipy.optimize import least_squares

    t, y, w = tau[lo:], np.log(adev[lo:]), 1.0 / u[lo:]

    def resid(p):
        n_, s_, T_ = np.exp(p)
        return w * (0.5 * np.log(n_**2 / t + gauss_markov_avar(t, s_, T_)) - y)

    best = None
    for t_guess in (t_min / 2.0, t_min * 2.0, t_min * 8.0):
        p0 = np.log([max(n0, 1e-30), max(b, 1e-30), max(t_guess, tau[0])])
        lb = p0 - [3.0, 8.0, 12.0]
        ub = p0 + [3.0, 8.0, 12.0]
        try:
            r = least_squares(resid, p0, bounds=(lb, ub), x_scale=1.0)
        except (ValueError, np.linalg.LinAlgError):
            continue
        if best is None or r.cost < best.cost:
            best = r
    if best is None or not best.success:
        return None, None, None, None, False
    _, s_, T_ = np.exp(best.x)
    try:
        cov = np.linalg.inv(best.jac.T @ best.jac)  # formal (independent points): optimistic
        d_ln = np.sqrt(np.maximum(np.diag(cov), 0.0))
    except np.linalg.LinAlgError:
        d_ln = np.full(3, np.inf)
    ok = bool(tau[0] < T_ < tau[-1] / 1.89 and np.all(np.isfinite(d_ln)) and d_ln[1] < 1.0 and d_ln[2] < 1.0)
    return float(s_), float(s_ * d_ln[1]), float(T_), float(T_ * d_ln[2]), ok


def fit_axis(tau: np.ndarray, adev: np.ndarray, u: np.ndarray) -> AxisFit:
    """Noise figures of one ADEV curve (see the module docstring)."""
    ln_t, ln_a = np.log(tau), np.log(adev)
    slope = np.gradient(ln_a, ln_t) if tau.size > 2 else np.full(tau.size, np.nan)
    i_min = int(np.argmin(adev))
    upper = i_min == tau.size - 1
    b = float(adev[i_min] / FLICKER)
    b_sigma = float(b * u[i_min])

    white_sel = _region(np.abs(slope + 0.5) <= SLOPE_BAND, i_min, "left")
    if white_sel.sum() >= 2:
        n0, n0_s, n0_tau = _line_fit(tau, adev, u, white_sel, -0.5)
    else:
        n0 = n0_s = n0_tau = None
    rrw_sel = _region(np.abs(slope - 0.5) <= SLOPE_BAND, i_min, "right")
    if rrw_sel.sum() >= 2:
        c, c_s, k_tau = _line_fit(tau, adev, u, rrw_sel, 0.5)
        k, k_s = c * math.sqrt(3.0), c_s * math.sqrt(3.0)  # σ(τ) = K sqrt(τ/3)
    else:
        k = k_s = k_tau = None

    gm = (None, None, None, None, False)
    if n0 is not None and not upper:
        lo = int(np.flatnonzero(white_sel)[0])
        gm = _gm_fit(tau, adev, u, lo, n0, b, float(tau[i_min]))
    return AxisFit(n0, n0_s, n0_tau, b, b_sigma, float(tau[i_min]), upper, k, k_s, k_tau, *gm)


# ------------------------------------------------------------------ static span
def _still_flags(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray) -> np.ndarray:
    from insgnss_cli.estimation.measurements.zupt import standstill

    still, _ = standstill(t, dtheta, dvel, STILL_WINDOW_S, STILL_ACCEL_STD_M_S2, math.radians(STILL_GYRO_STD_DEG_S))
    return still


def detect_static_span(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray) -> tuple[float, float]:
    """Longest still span (seconds after t[0]), from the ZUPT stillness detector
    (:func:`insgnss_cli.estimation.measurements.zupt.standstill`, trailing window): a run of still flags
    k0..k1 covers the samples (t[k0] − window, t[k1]]; ``STILL_EDGE_S`` is trimmed off each end."""
    still = _still_flags(t, dtheta, dvel)
    if not still.any():
        raise InputError(
            f"no static span: the IMU is never still (spread over {STILL_WINDOW_S:g} s windows above "
            f"{STILL_ACCEL_STD_M_S2:g} m/s^2 or {STILL_GYRO_STD_DEG_S:g} deg/s); give --start/--end"
        )
    edges = np.diff(np.concatenate(([0], still.astype(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    lengths = t[ends] - t[starts] + STILL_WINDOW_S
    k = int(np.argmax(lengths))
    a = t[starts[k]] - STILL_WINDOW_S + STILL_EDGE_S
    b = t[ends[k]] - STILL_EDGE_S
    return float(a - t[0]), float(max(b, a) - t[0])


def check_static(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, t_offset: float) -> None:
    """InputError when the span moves: every full window inside it must pass the stillness test."""
    still = _still_flags(t, dtheta, dvel)
    full = t - t[0] >= STILL_WINDOW_S
    moving = full & ~still
    if moving.any():
        k = int(np.flatnonzero(moving)[0])
        frac = moving.sum() / max(full.sum(), 1)
        raise InputError(
            f"span {t[0] - t_offset:.1f}–{t[-1] - t_offset:.1f} s is not static: the IMU moves at "
            f"{t[k] - t_offset:.1f} s ({100 * frac:.1f} % of the span; thresholds {STILL_ACCEL_STD_M_S2:g} m/s^2, "
            f"{STILL_GYRO_STD_DEG_S:g} deg/s over {STILL_WINDOW_S:g} s)"
        )


# ------------------------------------------------------------------ analysis on arrays
@dataclass
class AllanResult:
    tau: np.ndarray  # (M,) s
    adev: np.ndarray  # (M, 6) gyro x,y,z [rad/s], accel x,y,z [m/s^2]
    u: np.ndarray  # (M,) relative uncertainty
    gyro: list[AxisFit]
    accel: list[AxisFit]
    n: int
    tau0: float


def analyse(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray) -> AllanResult:
    """Overlapping ADEV of the six axes and the fits, from increments of a static span."""
    n = len(t)
    tau0 = float(t[-1] - t[0]) / (n - 1)  # mean interval (a median of differences of GPS seconds rounds)
    ms = tau_lags(n)
    avar = overlapping_avar(np.hstack((dtheta, dvel)), tau0, ms)
    tau = ms * tau0
    adev = np.sqrt(np.maximum(avar, 1e-300))
    u = relative_uncertainty(n, ms)
    fits = [fit_axis(tau, adev[:, j], u) for j in range(6)]
    return AllanResult(tau, adev, u, fits[:3], fits[3:], n, tau0)
