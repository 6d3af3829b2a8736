"""Cycle-slip detection on one receiver's phase, all epochs at once (arrays (E, S, F)).

A slip is flagged at epoch k for (satellite, slot) when any of these fires:

- LLI: the receiver says lock was lost (RINEX LLI bit 0, ``phase_lock`` clear), or the phase
  arc restarts (no phase at the previous epoch);
- lock time (NovAtel RANGE, u-blox RAWX): shorter than the time since the previous phase epoch
  (tracking restarted in between), or shorter than at that epoch (a saturated u-blox lock time
  stays at 64.5 s: not a restart);
- geometry-free: |Δ(λ1L1 − λjLj)| > ``gf_m`` between consecutive phase epochs (both slots flagged;
  the combination keeps only the ionosphere, which changes by mm over seconds);
- Melbourne–Wübbena: the wide-lane phase minus the narrow-lane code, in wide-lane cycles, departs
  from its running mean over the arc by more than ``mw_cycles`` (Melbourne 1985, Wübbena 1985);
- Doppler: the phase change differs from −∫D dt (trapezoid of the two Dopplers) by more than
  ``doppler_cycles`` after removing the epoch's median over satellites (the receiver clock's
  common drift), over gaps up to ``doppler_max_gap_s``.

Each of the last three thresholds is raised, per satellite and receiver, to ``noise_sigmas`` times
the robust σ (1.4826 × median absolute deviation) of its test quantity over the whole series
(epoch-to-epoch changes for the geometry-free and Doppler tests, MW changes / √2): a noisy code or
phase (a low-cost receiver, multipath) would otherwise fire the fixed thresholds every few epochs.

Half-cycle flags (RINEX LLI bit 1) are not slips; the engine keeps those ambiguities float.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LOCK_TOLERANCE_S = 0.005  # lock times come in ms (u-blox) or finer; epochs tags can jitter by ms


@dataclass(frozen=True)
class SlipThresholds:
    gf_m: float = 0.05
    mw_cycles: float = 5.0
    doppler_cycles: float = 5.0
    doppler_max_gap_s: float = 2.0
    noise_sigmas: float = 6.0


@dataclass
class SlipFlags:
    slip: np.ndarray  # (E, S, F) bool: the ambiguity must be reset here
    counts: dict[str, int]  # detections by test (an epoch can fire several)


def previous_valid(valid: np.ndarray) -> np.ndarray:
    """Index of the previous epoch with valid[k] True for each epoch (−1 when none), along axis 0."""
    n_e = valid.shape[0]
    idx = np.where(valid, np.arange(n_e).reshape((-1,) + (1,) * (valid.ndim - 1)), -1)
    last = np.maximum.accumulate(idx, axis=0)
    prev = np.full(valid.shape, -1)
    prev[1:] = last[:-1]
    return prev


def take_previous(a: np.ndarray, prev: np.ndarray) -> np.ndarray:
    return np.take_along_axis(a, np.maximum(prev, 0), axis=0)


def robust_sigma(x: np.ndarray) -> np.ndarray:
    """1.4826 × median |x − median x| along axis 0, NaNs ignored (NaN where no value)."""
    ok = np.isfinite(x).any(axis=0)
    out = np.full(x.shape[1:], np.nan)
    if ok.any():
        xs = x[:, ok]
        med = np.nanmedian(xs, axis=0)
        out[ok] = 1.4826 * np.nanmedian(np.abs(xs - med), axis=0)
    return out


def _threshold(fixed: float, x: np.ndarray, k: float) -> np.ndarray:
    """max(fixed, k × robust σ of x) per column (the fixed value where σ is unknown)."""
    return np.fmax(fixed, k * robust_sigma(x))


def detect_slips(t: np.ndarray, phase: np.ndarray, psr: np.ndarray, doppler: np.ndarray, lli: np.ndarray,
                 wavelength_m: np.ndarray, thr: SlipThresholds, locktime: np.ndarray | None = None) -> SlipFlags:
    """Slip flags of one receiver; ``wavelength_m`` (S, F); ``locktime`` (E, S, F) s or NaN."""
    valid = np.isfinite(phase)
    prev = previous_valid(valid)
    restart = valid & (prev < 0)
    lli_slip = valid & lli & ~restart
    slip = restart | lli
    counts = {"lli": int(lli_slip.sum())}
    lock_slip = np.zeros(valid.shape, bool)
    if locktime is not None:
        dt = t[:, None, None] - t[np.maximum(prev, 0)]
        lock_prev = take_previous(locktime, prev)
        have = valid & (prev >= 0) & np.isfinite(locktime) & np.isfinite(lock_prev)
        lock_slip = have & ((locktime < dt - LOCK_TOLERANCE_S) | (locktime < lock_prev - LOCK_TOLERANCE_S))
    counts["locktime"] = int((lock_slip & ~slip).sum())
    slip |= lock_slip
    lam = wavelength_m[None]
    # geometry-free, slot 0 against each other slot
    gf_slip = np.zeros(valid.shape, bool)
    mw_slip = np.zeros(valid.shape, bool)
    for f in range(1, phase.shape[2]):
        both = valid[:, :, 0] & valid[:, :, f]
        if not both.any():
            continue
        gf = np.where(both, lam[:, :, 0] * phase[:, :, 0] - lam[:, :, f] * phase[:, :, f], np.nan)
        p_gf = previous_valid(both)
        d_gf = np.where(both & (p_gf >= 0), gf - take_previous(gf, p_gf), np.nan)
        jump = np.abs(d_gf) > _threshold(thr.gf_m, d_gf, thr.noise_sigmas)
        gf_slip[:, :, 0] |= jump
        gf_slip[:, :, f] |= jump
        mw_jump = _mw_jumps(phase[:, :, 0], phase[:, :, f], psr[:, :, 0], psr[:, :, f], lam[0, :, 0], lam[0, :, f],
                            both, slip[:, :, 0] | slip[:, :, f] | jump, thr)
        mw_slip[:, :, 0] |= mw_jump
        mw_slip[:, :, f] |= mw_jump
    counts["geometry_free"] = int((gf_slip & ~slip).sum())
    counts["melbourne_wubbena"] = int((mw_slip & ~slip & ~gf_slip).sum())
    slip |= gf_slip | mw_slip
    dop_slip = _doppler_jumps(t, phase, doppler, valid, prev, thr)
    counts["doppler"] = int((dop_slip & ~slip).sum())
    slip |= dop_slip
    return SlipFlags(slip, counts)


def _mw_jumps(l1, l2, p1, p2, lam1, lam2, both, reset, thr: SlipThresholds):
    """Melbourne–Wübbena test, in wide-lane cycles: MW = (L1 − L2) − (f1·P1 + f2·P2)/(f1 + f2)/λ_WL
    with λ_WL = c/(f1 − f2) (here f = 1/λ in cycles per metre), compared with the running mean of
    its arc (restarted at the other slips and at its own)."""
    f1, f2 = 1.0 / lam1, 1.0 / lam2  # cycles per metre ∝ frequency
    lam_wl = 1.0 / (f1 - f2)
    mw = (l1 - l2) - (f1 * p1 + f2 * p2) / (f1 + f2) / lam_wl
    ok_all = both & np.isfinite(mw)
    prev = previous_valid(ok_all)
    d_mw = np.where(ok_all & (prev >= 0), mw - take_previous(np.where(ok_all, mw, np.nan), prev), np.nan)
    thr_cycles = _threshold(thr.mw_cycles, d_mw / np.sqrt(2.0), thr.noise_sigmas)  # (S,)
    n_e, n_s = l1.shape
    mean = np.zeros(n_s)
    count = np.zeros(n_s)
    out = np.zeros((n_e, n_s), bool)
    for k in range(n_e):
        ok = ok_all[k]
        r = ok & reset[k]
        count[r] = 0.0
        test = ok & (count > 0)
        jump = test & (np.abs(mw[k] - mean) > thr_cycles)
        out[k] = jump
        count[jump] = 0.0
        upd = ok
        count[upd] += 1.0
        mean[upd] += (mw[k, upd] - mean[upd]) / count[upd]
    return out


def _doppler_jumps(t, phase, doppler, valid, prev, thr: SlipThresholds):
    """Phase change against the Doppler-integrated change, epoch median removed."""
    dt = t[:, None, None] - t[np.maximum(prev, 0)]
    d_prev = take_previous(doppler, prev)
    ok = valid & (prev >= 0) & np.isfinite(doppler) & np.isfinite(d_prev) & (dt <= thr.doppler_max_gap_s)
    if not ok.any():
        return np.zeros(valid.shape, bool)
    pred = -0.5 * (doppler + d_prev) * dt  # dL/dt = −D (RINEX sign conventions)
    d = np.where(ok, (phase - take_previous(phase, prev)) - pred, np.nan)
    n_ok = ok.reshape(ok.shape[0], -1).sum(axis=1)
    med = np.zeros(ok.shape[0])
    has = n_ok > 0
    med[has] = np.nanmedian(d.reshape(ok.shape[0], -1)[has], axis=1)
    dev = d - med[:, None, None]
    return ok & (np.abs(dev) > _threshold(thr.doppler_cycles, dev, thr.noise_sigmas))
