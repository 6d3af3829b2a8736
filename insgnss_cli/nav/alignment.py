"""Coarse alignment (thesis §2.2.6): static leveling and kinematic heading from GNSS velocity.

Leveling: a static IMU senses the specific force ``f_b = C_l_b [0, 0, g]``; with
``C_b_l = R_z(-heading) R_x(pitch) R_y(roll)`` (see :mod:`insgnss_cli.nav.frames`) that is
``f_b = g [-cos(pitch) sin(roll), sin(pitch), cos(pitch) cos(roll)]``, so the mean specific force
over the span gives (eqs. 2.47-2.48, without their small-angle form)::

    roll = atan2(-f_x, f_z),    pitch = atan2(f_y, hypot(f_x, f_z))

An accelerometer bias ``b`` on a level IMU tilts the result by ``d_roll = -b_x / g`` and
``d_pitch = +b_y / g`` (eqs. 2.49-2.50 with this frame's signs).

Stationarity: the increments over the span are averaged in blocks of ``block_s`` (which removes
white noise and vibration); the RMS deviation of the block-mean specific-force vectors and of
the block-mean angular-rate vectors from their span means must stay below thresholds. This
bounds the spread of their magnitudes too, and also catches accelerations that leave
``|f|`` nearly unchanged (horizontal acceleration, turns).

Heading (eqs. 2.52-2.53): ``heading = atan2(v_E, v_N)`` at the first GNSS epoch whose horizontal
speed reaches ``min_speed_m_s``, with ``sigma^2 = (v_N^2 sigma_E^2 + v_E^2 sigma_N^2) / v^4``
(= ``sigma_v^2 / v^2`` for equal component sigmas). It assumes the vehicle moves along its body
y axis (no side slip, no reversing).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from insgnss_cli.errors import InputError

_G_NOMINAL = 9.8  # m/s^2, for the plausibility check of the mean specific force only


@dataclass(frozen=True)
class Leveling:
    """Result of static leveling over ``(t_start, t_end]``."""

    roll: float  # rad
    pitch: float  # rad
    t_start: float
    t_end: float
    f_b: np.ndarray  # mean specific force (3,) [m/s^2]
    accel_std: float  # RMS deviation of block-mean specific force [m/s^2]
    gyro_std: float  # RMS deviation of block-mean angular rate [rad/s]


@dataclass(frozen=True)
class KinematicHeading:
    """Heading from GNSS velocity at epoch ``t``."""

    t: float
    heading: float  # rad, [0, 2 pi)
    sigma: float  # rad, eq. 2.53
    speed: float  # horizontal speed [m/s]


def _block_rms(index: np.ndarray, dt: np.ndarray, x: np.ndarray) -> float:
    """RMS deviation of the block means of rate ``x / dt`` from their overall mean."""
    n = index.max() + 1
    duration = np.bincount(index, weights=dt, minlength=n)
    keep = duration > 0.0
    means = np.stack([np.bincount(index, weights=x[:, i], minlength=n) for i in range(3)], axis=-1)
    means = means[keep] / duration[keep, None]
    return float(np.sqrt(np.mean(np.sum((means - means.mean(axis=0)) ** 2, axis=-1))))


def level(
    t: np.ndarray,
    dtheta_b: np.ndarray,
    dvel_b: np.ndarray,
    t_start: float | None = None,
    span_s: float = 60.0,
    block_s: float = 1.0,
    max_accel_std_m_s2: float = 0.1,
    max_gyro_std_rad_s: float = np.radians(0.2),
) -> Leveling:
    """Roll and pitch from the increments (sample k over ``(t[k-1], t[k]]``) in ``(t_start, t_start + span_s]``.

    Raises InputError when the data do not cover the span, when the IMU moves during it, or when
    the mean specific force is not gravity.
    """
    t = np.asarray(t, dtype=float)
    dtheta_b, dvel_b = np.asarray(dtheta_b, dtype=float), np.asarray(dvel_b, dtype=float)
    t_start = float(t[0]) if t_start is None else float(t_start)
    t_end = t_start + span_s
    where = f"alignment over t=({t_start:.3f}, {t_end:.3f}] s"
    sel = np.flatnonzero((t > t_start) & (t <= t_end))
    sel = sel[sel > 0]  # sample 0 has no interval
    if t_start < t[0] or t[-1] < t_end - 0.5 * block_s or sel.size < 2:
        raise InputError(f"IMU data cover t=[{t[0]:.3f}, {t[-1]:.3f}] s, not the {span_s:g} s span", where)
    dt = t[sel] - t[sel - 1]
    block = np.floor((t[sel] - t_start - 1e-9) / block_s).astype(np.int64)
    accel_std = _block_rms(block, dt, dvel_b[sel])
    gyro_std = _block_rms(block, dt, dtheta_b[sel])
    if accel_std > max_accel_std_m_s2 or gyro_std > max_gyro_std_rad_s:
        raise InputError(
            f"IMU is moving (specific-force spread {accel_std:.3f} m/s^2, limit {max_accel_std_m_s2:g}; "
            f"angular-rate spread {np.degrees(gyro_std):.3f} deg/s, limit {np.degrees(max_gyro_std_rad_s):g}); "
            "static leveling needs a stationary span",
            where,
        )
    f_b = dvel_b[sel].sum(axis=0) / dt.sum()
    if abs(np.linalg.norm(f_b) - _G_NOMINAL) > 0.5:
        raise InputError(f"mean specific force {np.linalg.norm(f_b):.3f} m/s^2 is not gravity; check IMU units", where)
    roll = float(np.arctan2(-f_b[0], f_b[2]))  # eq. 2.47
    pitch = float(np.arctan2(f_b[1], np.hypot(f_b[0], f_b[2])))  # eq. 2.48
    return Leveling(roll, pitch, t_start, t_end, f_b, accel_std, gyro_std)


def kinematic_heading(
    t: np.ndarray,
    v_enu: np.ndarray,
    sigma_en_m_s: np.ndarray | float = 0.1,
    min_speed_m_s: float = 5.0,
    max_sigma_rad: float | None = None,
) -> KinematicHeading:
    """Heading at the first GNSS epoch with horizontal speed >= ``min_speed_m_s`` (eqs. 2.52-2.53);
    with ``max_sigma_rad``, at the first epoch whose heading σ (eq. 2.53) is at most that instead
    (a slow mover, e.g. a pedestrian, whose velocity is precise enough below the speed threshold).

    ``v_enu`` is (N, 2 or 3); ``sigma_en_m_s`` the 1-sigma of the east/north velocity, a scalar,
    (N,) or (N, 2).
    """
    t, v = np.asarray(t, dtype=float), np.asarray(v_enu, dtype=float)
    speed = np.hypot(v[:, 0], v[:, 1])
    if max_sigma_rad is None:
        fast = np.flatnonzero(speed >= min_speed_m_s)
    else:
        s = np.broadcast_to(np.asarray(sigma_en_m_s, dtype=float).reshape(-1, 1) if np.ndim(sigma_en_m_s) == 1
                            else np.asarray(sigma_en_m_s, dtype=float), (len(speed), 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            sig_h = np.sqrt(v[:, 1] ** 2 * s[:, 0] ** 2 + v[:, 0] ** 2 * s[:, 1] ** 2) / speed**2  # eq. 2.53
        fast = np.flatnonzero((speed > 0) & (sig_h <= max_sigma_rad))
    if fast.size == 0:
        raise InputError(
            f"GNSS horizontal speed never reaches {min_speed_m_s:g} m/s (max {speed.max(initial=0.0):.2f} m/s); "
            "give the initial heading instead",
            "kinematic heading alignment",
        )
    k = fast[0]
    sigma = np.asarray(sigma_en_m_s, dtype=float)
    sigma_e, sigma_n = np.broadcast_to(sigma[k] if sigma.ndim else sigma, (2,))
    v_e, v_n = v[k, 0], v[k, 1]
    sigma = np.sqrt(v_n**2 * sigma_e**2 + v_e**2 * sigma_n**2) / speed[k] ** 2  # eq. 2.53
    heading = float(np.mod(np.arctan2(v_e, v_n), 2.0 * np.pi))  # eq. 2.52
    return KinematicHeading(float(t[k]), heading, float(sigma), float(speed[k]))
