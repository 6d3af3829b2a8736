"""Zero-, single- and double-differenced observation residuals and the DD design matrix.

Zero difference (one receiver, satellite s, slot f), residual against the model at position r:
    code  y_P = P − (ρ(r) − c·dt_s + T)       phase  y_L = λL − (ρ(r) − c·dt_s + T)
ρ with the Earth-rotation correction (``ephemeris.sagnac_rotate``), T Saastamoinen
(``corrections.tropo_delay``); the ionosphere is left to cancel (short baselines).
Single difference rover − base (receiver clock of the base cancels in the next step), double
difference satellite i − reference j of the same system and slot (both clocks cancel):
    DD y_L = −(e_i − e_j)·δr + λ_i N_i − λ_j N_j,      DD y_P = −(e_i − e_j)·δr
with N the single-differenced ambiguities (cycles) and e the rover's unit lines of sight.
Variances (RTKLIB's model, manual §E.7): σ² = a² + b²/sin²(el) + (c·baseline/10 km)² per receiver for the phase,
(code_ratio)² times that for the code; a DD group sharing a reference has covariance
diag(σ²_SD,i) + σ²_SD,j (the common reference term).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss.ephemeris import sagnac_rotate
from insgnss_cli.nav import earth


@dataclass
class ZeroDiff:
    code: np.ndarray  # (..., S, F) m
    phase: np.ndarray  # (..., S, F) m
    los: np.ndarray  # (..., S, 3) unit receiver → satellite
    el: np.ndarray  # (..., S) rad


def zero_diff(sat_r: np.ndarray, cdt: np.ndarray, omega: np.ndarray, r_rx: np.ndarray, psr: np.ndarray,
              phase_cycles: np.ndarray, wavelength_m: np.ndarray, tropo: bool = True) -> ZeroDiff:
    """Residuals of one receiver at position r_rx ((3,) or (E, 1, 3) against sat arrays (E, S, ...))."""
    r_rx = np.asarray(r_rx, dtype=float)
    r_rot, _, rho = sagnac_rotate(sat_r, r_rx, omega)
    los = (r_rot - r_rx) / rho[..., None]
    flat = r_rx.reshape(-1, 3)
    lat, lon, hgt = earth.ecef_to_geodetic(np.ascontiguousarray(flat))
    lat, lon, hgt = (np.asarray(v).reshape(r_rx.shape[:-1]) for v in (lat, lon, hgt))
    up = np.stack((np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)), axis=-1)
    el = np.arcsin(np.clip(np.sum(los * up, axis=-1), -1.0, 1.0))
    model = rho - cdt
    if tropo:
        ok = np.isfinite(el) & (el > 0)
        t = np.zeros(el.shape)
        shp = el.shape
        t[ok] = corr.tropo_delay(np.broadcast_to(lat, shp)[ok], np.broadcast_to(hgt, shp)[ok], el[ok])
        model = model + t
    return ZeroDiff(psr - model[..., None], wavelength_m * phase_cycles - model[..., None], los, el)


def sd_variance(el: np.ndarray, a_m: float, b_m: float, c_m: float = 0.0) -> np.ndarray:
    """σ² of one receiver's phase (m²): a² + b²/sin²(el) + c², c the baseline-length term (the
    residual ionosphere and troposphere, RTKLIB's errphasebl × baseline / 10 km); both receivers:
    twice this."""
    s = np.maximum(np.sin(el), 0.05)
    return a_m**2 + (b_m / s) ** 2 + c_m**2


@dataclass
class DdSet:
    """The double differences of one epoch: rows (i, j, slot, is_phase) and their covariance."""

    sat: np.ndarray  # (M,) satellite index i
    ref: np.ndarray  # (M,) reference satellite j
    slot: np.ndarray  # (M,)
    phase: np.ndarray  # (M,) bool
    R: np.ndarray  # (M, M) m²

    def values(self, sd_code: np.ndarray, sd_phase: np.ndarray) -> np.ndarray:
        """DD of single-differenced residuals (..., S, F): phase rows from sd_phase, code rows from sd_code."""
        sd = np.where(self.phase, sd_phase[..., self.sat, self.slot], sd_code[..., self.sat, self.slot])
        sd_ref = np.where(self.phase, sd_phase[..., self.ref, self.slot], sd_code[..., self.ref, self.slot])
        return sd - sd_ref

    def only_phase(self) -> DdSet:
        k = np.flatnonzero(self.phase)
        return DdSet(self.sat[k], self.ref[k], self.slot[k], self.phase[k], self.R[np.ix_(k, k)])


def pick_references(system: np.ndarray, el: np.ndarray, usable: np.ndarray, slots: tuple[int, ...]
                    ) -> dict[tuple[int, int], int]:
    """The highest satellite of each (system, slot) among usable ones (usable (S, F)), for the systems
    with at least two; keys in slot order, then system order (the order of the DD rows)."""
    refs = {}
    for f in slots:
        idx = np.flatnonzero(usable[:, f])
        if len(idx) < 2:
            continue
        sysv = system[idx]
        order = idx[np.lexsort((-el[idx], sysv))]  # by system, highest first (stable: the lower index on ties)
        s_ord = system[order]
        first = np.r_[True, s_ord[1:] != s_ord[:-1]]
        count = np.diff(np.r_[np.flatnonzero(first), len(order)])
        for j, n in zip(order[first], count, strict=True):
            if n >= 2:
                refs[(int(system[j]), f)] = int(j)
    return refs


def build_dd(system: np.ndarray, var_sd: np.ndarray, code_ok: np.ndarray, phase_ok: np.ndarray, refs_phase: dict,
             refs_code: dict, code_ratio: float) -> DdSet:
    """DD rows (phase first, then code) and their covariance; ``var_sd`` (S,) phase variance of
    the single difference (both receivers)."""
    sats, refs, slots, kinds = [], [], [], []
    for is_phase, refmap, ok in ((True, refs_phase, phase_ok), (False, refs_code, code_ok)):
        for (sysc, f), j in refmap.items():
            others = np.flatnonzero((system == sysc) & ok[:, f])
            others = others[others != j]
            sats.append(others)
            refs.append(np.full(len(others), j))
            slots.append(np.full(len(others), f))
            kinds.append(np.full(len(others), is_phase))
    if not sats:
        e = np.zeros(0, dtype=np.int64)
        return DdSet(e, e, e, np.zeros(0, bool), np.zeros((0, 0)))
    sat, ref, slot = (np.concatenate(v).astype(np.int64) for v in (sats, refs, slots))
    phase = np.concatenate(kinds).astype(bool)
    scale = np.where(phase, 1.0, code_ratio**2)
    var_i = var_sd[sat] * scale
    var_j = var_sd[ref] * scale
    group = (ref * 8 + slot) * 2 + phase
    same = group[:, None] == group[None, :]
    R = np.where(same, var_j[:, None], 0.0)
    R[np.diag_indices_from(R)] += var_i
    return DdSet(sat, ref, slot, phase, R)
