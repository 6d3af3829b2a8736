"""What every carrier-phase filter on a rover–base pair needs before its update, shared by the GNSS-only
engine (``engine``) and the INS filter's RTK updates (``estimation.measurements.rtk``):

* :func:`prepare` — base matched to each rover epoch, the signal plan, both receivers' dense
  observations and satellite states, the base's zero differences at its known position, and the
  slips of both receivers (``slips``);
* :class:`Arcs` — which single-differenced ambiguities start a new arc at a rover epoch (a slip of
  either receiver since the ambiguity was last used, a gap beyond ``max_gap_s``, a first use) and
  which are gone;
* :func:`usable`, :func:`ar_candidates`, :func:`fresh_iono`, :func:`loose_hold_rows` — the
  per-epoch selections both filters make the same way.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from insgnss_cli.errors import InputError
from insgnss_cli.gnss.rtk import dd as ddm
from insgnss_cli.gnss.rtk.observations import (
    FREQUENCY_SLOTS,
    N_SLOTS,
    Receiver,
    SignalPlan,
    build_receiver,
    omega_of,
    plan_signals,
)
from insgnss_cli.gnss.rtk.slips import detect_slips
from insgnss_cli.schema import SYSTEMS


@dataclass
class PairInputs:
    """A rover–base pair ready for epoch-by-epoch processing (arrays (E, S, F) per receiver)."""

    plan: SignalPlan
    rov: Receiver
    bas: Receiver
    zb: ddm.ZeroDiff  # the base's zero differences at its known position
    r_base: np.ndarray
    slots: tuple[int, ...]
    slot_mask: np.ndarray  # (F,) the slots of rtk.frequencies
    omega: np.ndarray  # (S,) Earth rate of each satellite's system
    bidx: np.ndarray  # (E_rover,) base epoch of each rover epoch, −1 beyond the age limit
    age: np.ndarray  # (E_rover,) s
    cum_r: np.ndarray  # (E_rover, S, F) slips of the rover so far
    cum_b: np.ndarray  # (E_base, S, F)
    slip_counts: dict[str, int]
    warnings: list[str]

    @property
    def lam(self) -> np.ndarray:
        return self.plan.wavelength

    @property
    def iono_scale(self) -> np.ndarray:
        """(f_0/f)²: the slot's ionosphere per metre at slot 0 (S, F)."""
        return (self.lam / self.lam[:, :1]) ** 2

    @property
    def glo_fixable(self) -> np.ndarray:
        """(S,) satellites whose ambiguities may be fixed (GLONASS: float only, no IFB calibration)."""
        return self.plan.system != SYSTEMS["GLONASS"]


def match_base(t_rover: np.ndarray, t_base: np.ndarray, max_age_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Index of the nearest base epoch of each rover epoch (−1 beyond the age limit) and its age."""
    if not len(t_base):
        return np.full(len(t_rover), -1), np.full(len(t_rover), np.inf)
    j = np.clip(np.searchsorted(t_base, t_rover), 1, len(t_base) - 1) if len(t_base) > 1 else np.zeros(
        len(t_rover), dtype=np.int64)
    if len(t_base) > 1:
        j = np.where(np.abs(t_base[j - 1] - t_rover) <= np.abs(t_base[j] - t_rover), j - 1, j)
    age = np.abs(t_rover - t_base[j])
    return np.where(age <= max_age_s, j, -1), age


def span_text(t: np.ndarray) -> str:
    return f"{t[0]:.1f}–{t[-1]:.1f}" if len(t) else "none"


def prepare(rover_obs: Mapping[str, np.ndarray], rover_epochs: Mapping[str, np.ndarray],
            base_obs: Mapping[str, np.ndarray], base_epochs: Mapping[str, np.ndarray], r_base_e: np.ndarray,
            eph, glo_eph, cfg) -> PairInputs:
    """The pair's inputs for the settings ``cfg`` (``engine.RtkSettings``); one-line errors when the
    receivers share no epoch within ``cfg.max_age_s`` or no satellite with a common signal."""
    slots = FREQUENCY_SLOTS[cfg.frequencies]
    r_base = np.asarray(r_base_e, dtype=float).reshape(3)
    t_r = np.asarray(rover_epochs["t"], dtype=float)
    t_b = np.asarray(base_epochs["t"], dtype=float)
    bidx, age = match_base(t_r, t_b, cfg.max_age_s)
    if not np.any(bidx >= 0):
        raise InputError(f"rover ({span_text(t_r)} s GPS) and base ({span_text(t_b)} s GPS) have no common epoch "
                         f"within the age limit rtk.max_age_s = {cfg.max_age_s:g} s", "base/epochs")
    plan = plan_signals(rover_obs, base_obs, cfg.systems, slots)
    if not len(plan.sats):
        raise InputError("rover and base observe no common satellite with a common signal of rtk.systems",
                         "base/obs")
    rov = build_receiver(rover_obs, rover_epochs, plan, eph, glo_eph)
    bas = build_receiver(base_obs, base_epochs, plan, eph, glo_eph)
    lam, omega = plan.wavelength, omega_of(plan)
    zb = ddm.zero_diff(bas.sat_r, bas.cdt, omega, r_base, bas.psr, bas.phase, lam)
    sl_r = detect_slips(t_r, rov.phase, rov.psr, rov.doppler, rov.lli, lam, cfg.slips, rov.locktime)
    sl_b = detect_slips(t_b, bas.phase, bas.psr, bas.doppler, bas.lli, lam, cfg.slips, bas.locktime)
    slot_mask = np.zeros(N_SLOTS, bool)
    slot_mask[list(slots)] = True
    return PairInputs(plan, rov, bas, zb, r_base, slots, slot_mask, omega, bidx, age,
                      np.cumsum(sl_r.slip, axis=0), np.cumsum(sl_b.slip, axis=0),
                      {k: sl_r.counts[k] + sl_b.counts[k] for k in sl_r.counts}, list(plan.warnings))


def usable(inp: PairInputs, k: int, b: int, mask_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(code_ok, phase_ok) (S, F) of rover epoch k against base epoch b: satellites above the mask with
    an ephemeris at both, code (and phase) at both receivers on the configured slots."""
    el = inp.zb.el[b]
    sat_ok = inp.rov.ok_sat[k] & inp.bas.ok_sat[b] & (el >= mask_rad)
    code_ok = sat_ok[:, None] & np.isfinite(inp.rov.psr[k]) & np.isfinite(inp.bas.psr[b]) & inp.slot_mask
    return code_ok, code_ok & np.isfinite(inp.rov.phase[k]) & np.isfinite(inp.bas.phase[b])


class Arcs:
    """Slips counted up to the last epoch each ambiguity was used: a slip while a satellite is below
    the mask (or its base epoch skipped) still resets it when it returns."""

    def __init__(self, inp: PairInputs, max_gap_s: float) -> None:
        n_s = len(inp.plan.sats)
        self.inp, self.max_gap_s = inp, max_gap_s
        self.last_seen = np.full((n_s, N_SLOTS), -np.inf)
        self.seen_r = np.zeros((n_s, N_SLOTS), dtype=inp.cum_r.dtype)
        self.seen_b = np.zeros((n_s, N_SLOTS), dtype=inp.cum_b.dtype)

    def step(self, k: int, b: int, t: float, phase_ok: np.ndarray, active: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """(new, gone) (S, F) at rover epoch k: ambiguities that start a new arc (used now and slipped,
        too long unused, or not active) and active ones unused for longer than ``max_gap_s``; marks
        the used ones as seen."""
        inp = self.inp
        stale = (t - self.last_seen) > self.max_gap_s
        slipped = (inp.cum_r[k] > self.seen_r) | (inp.cum_b[b] > self.seen_b) | stale
        gone = active & stale & ~phase_ok
        new = phase_ok & (slipped | ~active)
        self.last_seen[phase_ok] = t
        self.seen_r[phase_ok] = inp.cum_r[k][phase_ok]
        self.seen_b[phase_ok] = inp.cum_b[b][phase_ok]
        return new, gone


def fresh_iono(iono_active: np.ndarray, phase_ok: np.ndarray, new: np.ndarray) -> np.ndarray:
    """Satellites (rows of the given (K, F) arrays) whose ionosphere starts afresh: not yet estimated,
    or every phase used now is a new arc."""
    return ~iono_active | ~np.any(phase_ok & ~new, axis=1)


def ar_candidates(inp: PairInputs, k: int, b: int, amb_used: np.ndarray, mask_rad: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Of the used ambiguities (flat indices s·N_SLOTS + f): which may be fixed (CDMA, half cycle
    resolved at both receivers, above the AR mask), their (system, slot) groups and elevations."""
    s_c, f_c = np.divmod(amb_used, N_SLOTS)
    el = inp.zb.el[b]
    fixable = inp.glo_fixable[s_c] & ~inp.rov.half[k][s_c, f_c] & ~inp.bas.half[b][s_c, f_c] & (el[s_c] >= mask_rad)
    return fixable, inp.plan.system[s_c[fixable]] * N_SLOTS + f_c[fixable], el[s_c[fixable]]


def loose_hold_rows(T: np.ndarray, P: np.ndarray, sigma_cycles: float) -> np.ndarray:
    """Fix-and-hold rows the float knows less well than the hold σ: repeated every epoch, the pseudo-
    measurements would otherwise pile up information without bound, and the float covariance would
    no longer describe the float error (the wrong-fix guard tests the float against it)."""
    return np.sum((T @ P) * T, axis=1) > sigma_cycles**2
