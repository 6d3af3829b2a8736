"""Spatial structure of the simulated atmosphere: what two receivers km apart see differently.

Klobuchar (a continental-scale model) and Saastamoinen with a standard atmosphere change too little
over a few km to give a realistic rover–base residual. This module adds, on top of them, a smooth
field per layer, the same for every receiver of the scenario (rover and base):

* Ionosphere (thin shell at 350 km): the extra vertical L1 delay at the ionospheric pierce point
  (IPP; the Klobuchar geometry, IS-GPS-200 Figure 20-4, in its spherical form) is
  ``I_v = g · p + F(p − v t)``: a horizontal gradient ``g`` (mm/km, east/north) plus a Gaussian
  random field F of standard deviation σ_F and correlation length L (covariance
  σ_F² exp(−d²/2L²)) drifting with velocity v, drawn by the spectral method (a sum of K = 64 cosine
  waves with random phases and wave vectors from the field's spectrum N(0, I/L²); Shinozuka &
  Deodatis 1991). p is the IPP in km east/north of the drive's start. The slant delay is
  M(el)·I_v with the thin-shell mapping M = 1/√(1 − (R cos el/(R + 350 km))²), scaled by (f_L1/f)²
  per signal like the Klobuchar part.
* Troposphere: an extra zenith wet delay ``g_T · p + F_T(p)`` at the receiver (static field),
  mapped with 1/sin(el).

Defaults when the scenario has a base station (``gnss.errors.atmosphere`` keys left out), mid-latitude
quiet-to-moderate conditions: g = (0.5, −0.5) mm/km, σ_F = 0.15 m, L = 150 km, v = 100 m/s (gradient
RMS of F: σ_F·√2/L = 1.4 mm/km), giving a double-differenced L1 ionosphere of ≈ 1.7 cm RMS on a
10 km baseline (a few cm on the low satellites) and ≈ 1.5 mm on 1 km (tests/test_sim_base.py
measures both); troposphere g_T = (0.1, 0.05) mm/km, σ_T = 5 mm over 50 km (DD tropo of a few mm on
10 km, ~1 cm on the lowest satellites). With these, RTKLIB 2.4.3 (kinematic, L1+L2, broadcast
ionosphere, continuous AR) fixes ≈ 45 % of the epochs of the first 17 min of
configs/scenarios/rtk-drive.yaml, and 95 % with the spatial structure switched off. Without a base
station the defaults are zero and the rover data are those of the former model, draw for draw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from insgnss_cli.nav import earth

R_EARTH_M = 6378136.3  # the thin-shell radius of IS-GPS-200 Figure 20-4's spherical form
H_IONO_M = 350e3
N_MODES = 64

BASE_DEFAULTS = {"iono_gradient_mm_km": (0.5, -0.5), "iono_field_sigma_m": 0.15,
                 "tropo_gradient_mm_km": (0.1, 0.05), "tropo_field_sigma_m": 0.005}  # fmt: skip


@dataclass(frozen=True)
class SmoothField:
    """g·p + F(p − v t) over a plane (p, v in km and km/s east/north of the origin), in metres."""

    gradient_m_km: tuple[float, float] = (0.0, 0.0)
    sigma_m: float = 0.0
    k_rad_km: np.ndarray | None = None  # (K, 2) wave vectors
    phase_rad: np.ndarray | None = None  # (K,)
    velocity_km_s: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def draw(cls, gradient_mm_km, sigma_m: float, scale_km: float, speed_m_s: float,
             rng: np.random.Generator) -> SmoothField:
        k = rng.standard_normal((N_MODES, 2)) / scale_km
        phase = rng.uniform(0.0, 2.0 * np.pi, N_MODES)
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        v = (speed_m_s * 1e-3 * math.sin(azimuth), speed_m_s * 1e-3 * math.cos(azimuth))
        g = tuple(1e-3 * float(x) for x in gradient_mm_km)
        return cls(g, float(sigma_m), k, phase, v)

    @property
    def active(self) -> bool:
        return self.sigma_m > 0 or any(self.gradient_m_km)

    def value(self, east_km: np.ndarray, north_km: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        out = self.gradient_m_km[0] * east_km + self.gradient_m_km[1] * north_km
        if self.sigma_m > 0:
            x = east_km - self.velocity_km_s[0] * t_s
            y = north_km - self.velocity_km_s[1] * t_s
            arg = np.multiply.outer(x, self.k_rad_km[:, 0]) + np.multiply.outer(y, self.k_rad_km[:, 1])
            out = out + self.sigma_m * math.sqrt(2.0 / N_MODES) * np.cos(arg + self.phase_rad).sum(axis=-1)
        return out


@dataclass(frozen=True)
class Atmosphere:
    """The scenario's extra atmosphere: origin (the drive's start), ionosphere and troposphere fields."""

    lat0: float
    lon0: float
    t0: float
    iono: SmoothField = SmoothField()
    tropo: SmoothField = SmoothField()

    def _plane_km(self, lat: np.ndarray, lon: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
        east = radius_m * 1e-3 * np.cos(self.lat0) * np.angle(np.exp(1j * (lon - self.lon0)))
        return east, radius_m * 1e-3 * (lat - self.lat0)

    def iono_l1_m(self, lat: np.ndarray, lon: np.ndarray, el: np.ndarray, az: np.ndarray,
                  t: np.ndarray) -> np.ndarray:
        """Extra L1 slant ionospheric delay (m) of receivers at lat/lon seeing satellites at el/az."""
        if not self.iono.active:
            return np.zeros(np.shape(el))
        ratio = R_EARTH_M / (R_EARTH_M + H_IONO_M) * np.cos(el)
        psi = np.pi / 2 - el - np.arcsin(ratio)  # Earth-central angle receiver–IPP
        lat_i = np.arcsin(np.sin(lat) * np.cos(psi) + np.cos(lat) * np.sin(psi) * np.cos(az))
        lon_i = lon + np.arcsin(np.sin(psi) * np.sin(az) / np.cos(lat_i))
        east, north = self._plane_km(lat_i, lon_i, R_EARTH_M + H_IONO_M)
        mapping = 1.0 / np.sqrt(1.0 - ratio**2)
        return mapping * self.iono.value(east, north, t - self.t0)

    def tropo_m(self, lat: np.ndarray, lon: np.ndarray, el: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Extra slant tropospheric delay (m): the zenith wet field at the receiver mapped with 1/sin(el)."""
        if not self.tropo.active:
            return np.zeros(np.shape(el))
        east, north = self._plane_km(lat, lon, earth.A)
        return self.tropo.value(east, north, np.zeros_like(east)) / np.sin(np.maximum(el, np.deg2rad(3.0)))


def from_config(cfg, has_base: bool, lat0: float, lon0: float, t0: float, seed: int) -> Atmosphere:
    """The scenario's atmosphere (``gnss.errors.atmosphere``; None keys: BASE_DEFAULTS with a base, else 0)."""

    def pick(key: str):
        v = getattr(cfg, key)
        return v if v is not None else (BASE_DEFAULTS[key] if has_base else (0.0, 0.0) if "gradient" in key else 0.0)

    rng = np.random.default_rng([seed, 7201])  # its own stream: the receivers' draws are unchanged
    iono = SmoothField.draw(pick("iono_gradient_mm_km"), pick("iono_field_sigma_m"), cfg.iono_field_scale_km,
                            cfg.iono_field_speed_m_s, rng)
    tropo = SmoothField.draw(pick("tropo_gradient_mm_km"), pick("tropo_field_sigma_m"), cfg.tropo_field_scale_km,
                             0.0, rng)
    return Atmosphere(lat0, lon0, t0, iono, tropo)
