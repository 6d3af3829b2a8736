"""Zero-velocity / zero angular-rate updates (ZUPT / ZARU) at standstill (beyond the thesis).

ZUPT / ZARU. At standstill v^e = 0 and ω_eb^b = 0; standstill is detected from the IMU alone
(:func:`standstill`), so the updates also run inside GNSS outages.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from insgnss_cli.estimation.measurements.epoch import Epoch
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.nav.earth import OMEGA_IE_E
from insgnss_cli.nav.frames import quat_to_dcm, skew


def trailing_std(t: np.ndarray, x: np.ndarray, window_s: float) -> np.ndarray:
    """Per-axis standard deviation of the rates x (N, 3) over the trailing window (t − window_s, t]
    at every sample: causal, only samples up to and including the current one."""
    n = max(2, int(round(window_s / float(np.median(np.diff(t))))))
    c1 = np.cumsum(np.vstack((np.zeros((1, 3)), x)), axis=0)
    c2 = np.cumsum(np.vstack((np.zeros((1, 3)), x * x)), axis=0)
    i = np.arange(1, len(x) + 1)
    j = np.maximum(i - n, 0)
    m = (i - j)[:, None]
    mean = (c1[i] - c1[j]) / m
    return np.sqrt(np.maximum((c2[i] - c2[j]) / m - mean**2, 0.0))


def standstill(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, window_s: float, accel_std_m_s2: float,
               gyro_std_rad_s: float) -> tuple[np.ndarray, np.ndarray]:
    """IMU-only standstill detector (moving-variance test): at rest the specific force and the
    angular rate keep their means, so their spread over the trailing window stays at the sensor
    noise (plus engine vibration), while driving adds road vibration and manoeuvres. Returns the
    per-sample flag and the trailing per-axis gyro standard deviation [rad/s] (the ZARU noise)."""
    dt = np.diff(t, prepend=t[0] - float(np.median(np.diff(t))))[:, None]
    s_f = trailing_std(t, dvel / dt, window_s)
    s_w = trailing_std(t, dtheta / dt, window_s)
    still = (s_f.max(axis=1) < accel_std_m_s2) & (s_w.max(axis=1) < gyro_std_rad_s)
    still &= t - t[0] >= window_s  # a full window behind
    return still, s_w


def zupt_model(nav: np.ndarray, omega_ib_b: np.ndarray, layout: StateLayout, sigma_v_m_s: float,
               sigma_w_rad_s: np.ndarray | None):
    """(z, H, R, kinds) of a zero-velocity update v̂^e = 0 and, with ``sigma_w_rad_s`` (3,), a
    zero angular-rate update ω̂_eb^b = ω̂_ib^b − Ĉ_e^b ω_ie^e = 0 at standstill.

    Velocity rows: H = I on δv. Rate rows (ZARU): ω̂_ib = ω_ib + x_g (+ diag(ω̂) s_g) and
    Ĉ_e^b = C_e^b (I − [ψ×]) give z ≈ x_g + x_g,ton + diag(ω̂) s_g − C_e^b [ω_ie×] ψ."""
    n_rows = 3 if sigma_w_rad_s is None else 6
    H = np.zeros((n_rows, layout.n))
    H[0:3, layout["vel"]] = np.eye(3)
    z = [nav[3:6]]
    R = [np.full(3, sigma_v_m_s**2)]
    if sigma_w_rad_s is not None:
        C_e_b = quat_to_dcm(nav[6:10]).T
        z.append(omega_ib_b - C_e_b @ OMEGA_IE_E)
        H[3:6, layout["att"]] = -C_e_b @ skew(OMEGA_IE_E)
        H[3:6, layout["bg"]] = np.eye(3)
        if "bg_ton" in layout:
            H[3:6, layout["bg_ton"]] = np.eye(3)
        if "sg" in layout:  # estimated (27/29) or consider (15/17) scale factors
            H[3:6, layout["sg"]] = np.diag(omega_ib_b)
        R.append(np.asarray(sigma_w_rad_s, float) ** 2)
    kinds = ["zupt"] * 3 + (["zaru"] * 3 if sigma_w_rad_s is not None else [])
    return np.concatenate(z), H, np.diag(np.concatenate(R)), kinds


# ------------------------------------------------------------------ epochs
@dataclass(frozen=True)
class ZuptSettings:
    """The detector and the update (``constraints.zupt``, in SI): window, still thresholds, epoch
    rate, velocity σ, and the ZARU σ floor (None: no ZARU rows)."""

    window_s: float
    accel_std_m_s2: float
    gyro_std_rad_s: float
    rate_hz: float
    sigma_m_s: float
    zaru_sigma_floor_rad_s: float | None


def zupt_epochs(t: np.ndarray, dth: np.ndarray, dv: np.ndarray, z: ZuptSettings, layout: StateLayout,
                t_start: float) -> tuple[list[Epoch], int]:
    """ZUPT/ZARU epochs at ``z.rate_hz`` wherever the IMU-only detector flags standstill (each
    epoch takes the detector's verdict at the last IMU sample at or before it: causal), and the
    number of still samples."""
    still, s_w = standstill(t, dth, dv, z.window_s, z.accel_std_m_s2, z.gyro_std_rad_s)
    t_ep = np.arange(t_start, t[-1], 1.0 / z.rate_hz)[1:]
    k = np.searchsorted(t, t_ep, side="right") - 1
    floor = z.zaru_sigma_floor_rad_s
    epochs = [Epoch(float(te), _zupt_closure(layout, z.sigma_m_s,
                                             None if floor is None else np.maximum(s_w[kk], floor)), -1)
              for te, kk in zip(t_ep, k, strict=True) if still[kk]]
    return epochs, int(still.sum())


def _zupt_closure(layout, sigma_v: float, sigma_w: np.ndarray | None):
    return lambda nav, omega_b, clock, sens=None, f_b=None: zupt_model(nav, omega_b, layout, sigma_v, sigma_w)
