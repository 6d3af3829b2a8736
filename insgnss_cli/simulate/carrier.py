"""Carrier phase of the simulated receivers: integer ambiguities per tracking arc, lock times, phase
multipath (one reflector, bounded by λ/4), and the injected cycle and half-cycle slips (``gnss.slips``,
``random_slips``) with the flags receivers set (lock time restarted, parity unknown, half cycle added)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Slip:
    """A cycle slip to inject: at the first tracked epoch with time tag ≥ ``t_tag`` (GPS s) the phase
    L (= −ADR) of (system code, prn, signal) jumps by ``cycles``; half-integer cycles: half-cycle slip,
    parity unknown for ``parity_unknown_s``, then the receiver adds the half cycle (L +0.5)."""

    t_tag: float
    system: int
    prn: int
    signal: bytes
    cycles: float
    parity_unknown_s: float = 6.0


@dataclass(frozen=True)
class RandomSlips:
    """Poisson slips per tracked satellite-signal arc (rate per hour), sizes uniform in ±[1, max_cycles]."""

    rate_per_h: float = 0.0
    max_cycles: int = 20
    half_cycle_fraction: float = 0.0
    parity_unknown_s: float = 6.0


SLIP_COLUMNS = ("t", "system", "prn", "signal", "cycles", "half_cycle", "t_parity_known")


def phase_multipath_cycles(sin_el: np.ndarray, lam: float | np.ndarray, phase0: np.ndarray, alpha_zenith: float,
                           reflector_height_m: float) -> np.ndarray:
    """Carrier-phase multipath (cycles) of one specular reflector below the antenna: reflected/direct
    amplitude α = min(α_zenith / sin el, 0.9), relative phase θ = 2π·2h·sin(el)/λ + θ0, error
    atan2(α sin θ, 1 + α cos θ)/2π, bounded by arcsin(α)/2π < λ/4 (Georgiadou & Kleusberg 1988)."""
    alpha = np.minimum(alpha_zenith / sin_el, 0.9)
    theta = 2.0 * np.pi * 2.0 * reflector_height_m * sin_el / lam + phase0
    return np.arctan2(alpha * np.sin(theta), 1.0 + alpha * np.cos(theta)) / (2.0 * np.pi)


def draw_random_slips(cfg: RandomSlips, system: int, signal: bytes, prn: np.ndarray, arc: np.ndarray,
                  keep: np.ndarray, t_tag: np.ndarray, rng: np.random.Generator) -> list[Slip]:
    """Poisson slips (rate per hour) on every tracked arc of one signal, after the arc's first epoch."""
    out: list[Slip] = []
    if cfg.rate_per_h <= 0:
        return out
    for a in np.unique(arc[keep]):
        rows = np.flatnonzero(keep & (arc == a))
        t_a, t_b = float(t_tag[rows[0]]), float(t_tag[rows[-1]])
        for _ in range(rng.poisson(cfg.rate_per_h * (t_b - t_a) / 3600.0)):
            size = float(rng.integers(1, cfg.max_cycles + 1) * rng.choice((-1, 1)))
            if rng.random() < cfg.half_cycle_fraction:
                size -= 0.5 * np.sign(size)
            out.append(Slip(float(rng.uniform(t_a + 1e-3, t_b)), system, int(prn[rows[0]]), signal, size,
                            cfg.parity_unknown_s))
    return out


def inject_slip(slip: Slip, prn: np.ndarray, arc: np.ndarray, keep: np.ndarray, t_tag: np.ndarray, t_true: np.ndarray,
            adr: np.ndarray, lock: np.ndarray, parity: np.ndarray, half_added: np.ndarray) -> dict | None:
    """Apply one slip to a signal's rows in place (ADR, lock time, parity and half-cycle flags); its
    record (SLIP_COLUMNS), or None when the satellite is not tracked then. A slip needs an epoch of
    the arc before it: at an arc's first epoch (a new lock, lock time 0) it moves to the next one."""
    rows = np.flatnonzero(keep & (prn == slip.prn) & (t_tag >= slip.t_tag - 1e-6) & (lock > 0))
    if not len(rows):
        return None
    r0 = rows[0]
    after = rows[arc[rows] == arc[r0]]
    adr[after] -= slip.cycles
    lock[after] = t_true[after] - t_true[r0]
    half_added[after] = False  # a new lock: the receiver's half-cycle decision starts over
    half = (2 * slip.cycles) % 2 == 1
    t_fix = np.nan
    if half:
        unknown = after[t_tag[after] < t_tag[r0] + slip.parity_unknown_s - 1e-6]
        fixed = after[t_tag[after] >= t_tag[r0] + slip.parity_unknown_s - 1e-6]
        parity[unknown] = False
        adr[fixed] -= 0.5  # the receiver adds the half cycle once the parity is known: L + 0.5
        half_added[fixed] = True
        if len(fixed):
            t_fix = float(t_tag[fixed[0]])
    return {"t": float(t_tag[r0]), "system": slip.system, "prn": slip.prn, "signal": slip.signal,
            "cycles": float(slip.cycles), "half_cycle": bool(half), "t_parity_known": t_fix}


def lock_times(sat_key: np.ndarray, ep: np.ndarray, keep: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Seconds since each satellite was (re)acquired; restarts after any epoch it was not tracked."""
    lock = np.zeros(len(ep))
    for key in np.unique(sat_key):
        rows = np.flatnonzero(sat_key == key)
        start = None
        for j, r in enumerate(rows):
            if not keep[r]:
                start = None
                continue
            if start is None or ep[r] != ep[rows[j - 1]] + 1 or not keep[rows[j - 1]]:
                start = t[r]
            lock[r] = t[r] - start
    return lock


def arc_ids(sat_key: np.ndarray, ep: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """A number per continuous tracking arc of a satellite (−1 where not tracked), as in :func:`_lock_times`."""
    arc = np.full(len(ep), -1, dtype=np.int64)
    count = 0
    for key in np.unique(sat_key):
        rows = np.flatnonzero(sat_key == key)
        prev_ep, prev_kept = None, False
        for r in rows:
            if keep[r]:
                if not prev_kept or ep[r] != prev_ep + 1:
                    count += 1
                arc[r] = count
            prev_ep, prev_kept = ep[r], bool(keep[r])
    return arc


def ambiguities(sat_key: np.ndarray, ep: np.ndarray, keep: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Integer ambiguity per continuous tracking arc (a new one after every loss of lock)."""
    n = np.zeros(len(ep))
    for key in np.unique(sat_key):
        rows = np.flatnonzero(sat_key == key)
        value, tracked = 0.0, False
        for r in rows:
            if keep[r] and not tracked:
                value = float(rng.integers(-(2**20), 2**20))
            tracked = bool(keep[r])
            n[r] = value
    return n
