"""IMU simulation: exact increments from a truth trajectory, and a seeded sensor error model.

Exact increments come from inverting the mechanization step
(:func:`insgnss_cli.nav.strapdown.increments_step`), so mechanizing them reproduces the truth to
rounding. Sample ``k`` is the increment over ``(t[k-1], t[k]]``; sample 0 has no interval and is 0.

Error model, per triad and in increment form (thesis eqs. 2.45-2.46), applied in this order::

    x_meas = (I + diag(s) + M) x + (b_on + b_gm(t_k)) dt_k + n sqrt(dt_k) w_k
    x_meas = clip(x_meas, -range dt_k, +range dt_k)                     # saturation
    x_meas = quantized to the LSB, remainder carried to the next sample  # no quantization bias

``s`` scale factors, ``M`` off-diagonal misalignment/non-orthogonality, ``b_on`` turn-on bias (a
random constant), ``b_gm`` a first-order Gauss-Markov in-run bias (stationary std ``sigma``,
correlation time ``tau``: ``b_k = phi b_{k-1} + sigma sqrt(1 - phi^2) w``, ``phi = exp(-dt/tau)``),
``n`` the white-noise density (ARW rad/sqrt(s), VRW m/s/sqrt(s)). Every random quantity is drawn
from the given ``numpy.random.Generator`` in a fixed order (gyro then accel; turn-on bias, scale
factor, misalignment, Gauss-Markov start, Gauss-Markov driving noise, white noise), whether or
not its sigma is zero, so one seed gives the same draws for any parameter values.

Human units (YAML, presets) are converted once by :func:`model_from_human`; see ``HUMAN_KEYS``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numba import njit

from insgnss_cli.errors import InputError
from insgnss_cli.nav.strapdown import exact_increments

# annotations only: the trajectory module imports scipy.interpolate (~60 MB resident), which a
# filter run does not need, and the filter's config imports PRESETS from here
if TYPE_CHECKING:
    from insgnss_cli.simulate.trajectory import Truth

G0 = 9.80665  # standard gravity, for mg and g [m/s^2]
_DEG = np.pi / 180.0


@dataclass(frozen=True)
class SensorModel:
    """Error parameters of one sensor triad, SI (gyro: rad, rad/s; accel: m/s, m/s^2)."""

    turn_on_bias: float = 0.0  # 1 sigma of the constant bias
    bias_instability: float = 0.0  # stationary 1 sigma of the Gauss-Markov in-run bias
    bias_tau_s: float = 3600.0  # Gauss-Markov correlation time
    noise_density: float = 0.0  # ARW [rad/sqrt(s)] or VRW [m/s/sqrt(s)]
    scale_factor: float = 0.0  # 1 sigma, dimensionless
    misalignment: float = 0.0  # 1 sigma of each off-diagonal coupling [rad]
    lsb: float = 0.0  # increment quantum [rad or m/s]; 0 = no quantization
    range: float = np.inf  # rate limit per axis [rad/s or m/s^2]


@dataclass(frozen=True)
class ImuModel:
    """Gyro and accelerometer error models."""

    gyro: SensorModel
    accel: SensorModel


@dataclass(frozen=True)
class SensorErrors:
    """Errors applied to one triad (the truth for filter tests)."""

    bias: np.ndarray  # (N, 3) total bias, turn-on + in-run [rad/s or m/s^2]
    turn_on_bias: np.ndarray  # (3,)
    scale_factor: np.ndarray  # (3,)
    misalignment: np.ndarray  # (3, 3) off-diagonal M


@dataclass(frozen=True)
class ImuErrors:
    """Errors applied to gyros and accelerometers."""

    gyro: SensorErrors
    accel: SensorErrors


# human key -> (SensorModel field, factor to SI), per sensor
HUMAN_KEYS: dict[str, dict[str, tuple[str, float]]] = {
    "gyro": {
        "turn_on_bias_deg_h": ("turn_on_bias", _DEG / 3600.0),
        "bias_instability_deg_h": ("bias_instability", _DEG / 3600.0),
        "bias_tau_s": ("bias_tau_s", 1.0),
        "arw_deg_rt_h": ("noise_density", _DEG / 60.0),
        "scale_factor_ppm": ("scale_factor", 1e-6),
        "misalignment_deg": ("misalignment", _DEG),
        "lsb_deg": ("lsb", _DEG),
        "range_deg_s": ("range", _DEG),
    },
    "accel": {
        "turn_on_bias_mg": ("turn_on_bias", 1e-3 * G0),
        "bias_instability_mg": ("bias_instability", 1e-3 * G0),
        "bias_tau_s": ("bias_tau_s", 1.0),
        "vrw_m_s_rt_h": ("noise_density", 1.0 / 60.0),
        "scale_factor_ppm": ("scale_factor", 1e-6),
        "misalignment_deg": ("misalignment", _DEG),
        "lsb_m_s": ("lsb", 1.0),
        "range_g": ("range", G0),
    },
}

# Presets in human units. adis16488: ADIS16488A data-sheet typical values (in-run bias
# stability, ARW/VRW, bias repeatability as turn-on bias, sensitivity repeatability as scale
# factor, axis-to-axis misalignment, +-450 deg/s and +-18 g ranges, 32-bit delta-angle and
# delta-velocity LSBs of 720 deg / 2^31 and 200 m/s / 2^31); the correlation time is a choice.
# tactical / navigation: generic grade-typical values.
PRESETS: dict[str, dict[str, dict[str, float]]] = {
    "adis16488": {
        "gyro": {"turn_on_bias_deg_h": 720.0, "bias_instability_deg_h": 5.1, "bias_tau_s": 500.0,
                 "arw_deg_rt_h": 0.26, "scale_factor_ppm": 10000.0, "misalignment_deg": 0.05,
                 "lsb_deg": 720.0 / 2**31, "range_deg_s": 450.0},
        "accel": {"turn_on_bias_mg": 16.0, "bias_instability_mg": 0.1, "bias_tau_s": 500.0,
                  "vrw_m_s_rt_h": 0.029, "scale_factor_ppm": 5000.0, "misalignment_deg": 0.035,
                  "lsb_m_s": 200.0 / 2**31, "range_g": 18.0},
    },
    "tactical": {
        "gyro": {"turn_on_bias_deg_h": 1.0, "bias_instability_deg_h": 0.5, "bias_tau_s": 1000.0,
                 "arw_deg_rt_h": 0.1, "scale_factor_ppm": 150.0, "misalignment_deg": 0.01},
        "accel": {"turn_on_bias_mg": 1.0, "bias_instability_mg": 0.05, "bias_tau_s": 1000.0,
                  "vrw_m_s_rt_h": 0.03, "scale_factor_ppm": 300.0, "misalignment_deg": 0.01},
    },
    "navigation": {
        "gyro": {"turn_on_bias_deg_h": 0.01, "bias_instability_deg_h": 0.005, "bias_tau_s": 3600.0,
                 "arw_deg_rt_h": 0.002, "scale_factor_ppm": 5.0, "misalignment_deg": 0.002},
        "accel": {"turn_on_bias_mg": 0.025, "bias_instability_mg": 0.01, "bias_tau_s": 3600.0,
                  "vrw_m_s_rt_h": 0.003, "scale_factor_ppm": 20.0, "misalignment_deg": 0.002},
    },
}  # fmt: skip


def _to_si(value: object, factor: float, positive: bool, where: str) -> float:
    try:
        si = float(value) * factor
    except (TypeError, ValueError):
        raise InputError(f"must be a number, got {value!r}", where) from None
    if not (si > 0.0 if positive else si >= 0.0):  # also rejects NaN
        raise InputError(f"must be {'positive' if positive else 'non-negative'}, got {value!r}", where)
    return si


def model_from_human(params: Mapping[str, Mapping[str, float]]) -> ImuModel:
    """``ImuModel`` (SI) from ``{"gyro": {...}, "accel": {...}}`` in human units (``HUMAN_KEYS``)."""
    unknown = sorted(set(params) - set(HUMAN_KEYS))
    if unknown:
        raise InputError(f"unknown sensor(s) {', '.join(unknown)}; expected gyro, accel", "imu")
    sensors = {}
    for sensor, keys in HUMAN_KEYS.items():
        given = params.get(sensor, {})
        bad = sorted(set(given) - set(keys))
        if bad:
            raise InputError(f"unknown key(s) {', '.join(bad)}; expected {', '.join(keys)}", f"imu.{sensor}")
        fields = {}
        for key, value in given.items():
            field, factor = keys[key]
            fields[field] = _to_si(value, factor, positive=field == "bias_tau_s", where=f"imu.{sensor}.{key}")
        sensors[sensor] = SensorModel(**fields)
    return ImuModel(**sensors)


def preset(name: str) -> ImuModel:
    """SI model of a preset (``adis16488``, ``tactical``, ``navigation``)."""
    if name not in PRESETS:
        raise InputError(f"unknown IMU preset {name!r}; expected one of {', '.join(PRESETS)}", "imu.preset")
    return model_from_human(PRESETS[name])


@njit(cache=True)
def _gauss_markov(dt: np.ndarray, sigma: float, tau: float, w0: np.ndarray, w: np.ndarray) -> np.ndarray:
    """First-order Gauss-Markov samples (N, 3), started from its stationary distribution."""
    out = np.empty_like(w)
    out[0] = sigma * w0
    for k in range(1, w.shape[0]):
        phi = np.exp(-dt[k] / tau)
        out[k] = phi * out[k - 1] + sigma * np.sqrt(1.0 - phi * phi) * w[k]
    return out


def _quantize(x: np.ndarray, lsb: float) -> np.ndarray:
    """Multiples of ``lsb`` whose running sum stays within lsb/2 of the running sum of ``x``."""
    if lsb <= 0.0:
        return x
    total = lsb * np.round(np.cumsum(x, axis=0) / lsb)
    return np.diff(total, axis=0, prepend=np.zeros((1, 3)))


def _corrupt(
    x: np.ndarray, dt: np.ndarray, m: SensorModel, rng: np.random.Generator
) -> tuple[np.ndarray, SensorErrors]:
    n = x.shape[0]
    turn_on = m.turn_on_bias * rng.standard_normal(3)
    scale = m.scale_factor * rng.standard_normal(3)
    mis = m.misalignment * rng.standard_normal((3, 3))
    np.fill_diagonal(mis, 0.0)
    gm0, gm_w, white = rng.standard_normal(3), rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    bias = turn_on + _gauss_markov(dt, m.bias_instability, m.bias_tau_s, gm0, gm_w)
    y = x @ (np.eye(3) + np.diag(scale) + mis).T + bias * dt[:, None]
    y += m.noise_density * np.sqrt(dt)[:, None] * white
    limit = m.range * dt[:, None]
    y = _quantize(np.clip(y, -limit, limit), m.lsb)
    return y, SensorErrors(bias, turn_on, scale, mis)


def apply_errors(
    t: np.ndarray, dtheta_b: np.ndarray, dvel_b: np.ndarray, model: ImuModel, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, ImuErrors]:
    """Measured ``(dtheta, dvel, errors)`` from error-free increments (N, 3) at times ``t`` (N,)."""
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        raise ValueError("need at least two IMU samples")
    dt = np.diff(t, prepend=2.0 * t[0] - t[1])  # sample 0 takes the next interval
    dtheta, gyro = _corrupt(np.asarray(dtheta_b, dtype=float), dt, model.gyro, rng)
    dvel, accel = _corrupt(np.asarray(dvel_b, dtype=float), dt, model.accel, rng)
    return dtheta, dvel, ImuErrors(gyro, accel)


def ideal_increments(truth: Truth) -> tuple[np.ndarray, np.ndarray]:
    """Error-free ``(dtheta_b, dvel_b)`` (N, 3) that mechanize exactly into ``truth``."""
    return exact_increments(truth.t, truth.r_e, truth.v_e, truth.q_b_e)


def simulate_imu(truth: Truth, model: ImuModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, ImuErrors]:
    """Measured increments along ``truth``: :func:`ideal_increments` then :func:`apply_errors`."""
    return apply_errors(truth.t, *ideal_increments(truth), model, rng)
