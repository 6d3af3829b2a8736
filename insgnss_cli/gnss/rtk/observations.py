"""Rover and base observations as dense (epoch, satellite, frequency) arrays for the RTK engine.

Frequencies are *slots*: 0 = L1/E1/B1I, 1 = L2/E5b/B2I, 2 = L5/E5a/B2a (:data:`BANDS`). In each
slot and system one signal code is used, the first of :data:`SLOT_CODES` tracked by both receivers:
rover and base must measure the same signal, because signals of one band differ by a fraction of a
cycle (GPS L2C against L2P(Y): a quarter cycle) that does not cancel in the double difference. A
slot where the receivers share no code is refused (a warning names both codes) — no quarter-cycle
correction is applied.

Phase: ``adr`` is −(RINEX carrier phase) (decode/rinex.py), so the phase in cycles is L = −adr,
and λL = ρ + c(dt_r − dt_s) + λN − I + T (RINEX 3.05 §5.2 sign convention).

Satellite states are computed for every (epoch, satellite) at each receiver's own transmit time
t_tx = t_tag − P/c − dt_SV (``ephemeris.transmit_state``, ``glonass.transmit_state``), so a base
whose time tags differ from the rover's by milliseconds is modelled at its own epochs: the
double difference then cancels both receiver clocks exactly and no epoch is dropped.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from insgnss_cli.gnss import glonass
from insgnss_cli.gnss.ephemeris import C_LIGHT, KEPLER_CONSTANTS, earth_rate_for, select_ephemeris, transmit_state
from insgnss_cli.gnss.rtk.slips import previous_valid, take_previous
from insgnss_cli.gnss.signals import carrier_frequencies_hz
from insgnss_cli.schema import SYSTEMS

N_SLOTS = 3
# RINEX band digit of each slot per system (RINEX 3.05 Tables 4-10)
BANDS: dict[int, tuple[str, str, str]] = {
    SYSTEMS["GPS"]: ("1", "2", "5"), SYSTEMS["QZSS"]: ("1", "2", "5"), SYSTEMS["GALILEO"]: ("1", "7", "5"),
    SYSTEMS["BEIDOU"]: ("2", "7", "5"), SYSTEMS["GLONASS"]: ("1", "2", "3"),
}  # fmt: skip
# signal codes per slot, in order of preference (the first one both receivers track is used)
SLOT_CODES: dict[int, tuple[tuple[bytes, ...], ...]] = {
    SYSTEMS["GPS"]: ((b"C1C", b"C1W", b"C1X", b"C1L"), (b"C2W", b"C2P", b"C2L", b"C2S", b"C2X"),
                     (b"C5Q", b"C5X", b"C5I")),
    SYSTEMS["QZSS"]: ((b"C1C", b"C1X", b"C1L"), (b"C2L", b"C2S", b"C2X"), (b"C5Q", b"C5X", b"C5I")),
    SYSTEMS["GALILEO"]: ((b"C1C", b"C1X", b"C1B"), (b"C7Q", b"C7X", b"C7I"), (b"C5Q", b"C5X", b"C5I")),
    SYSTEMS["BEIDOU"]: ((b"C2I", b"C2X"), (b"C7I", b"C7X"), (b"C5P", b"C5X")),
    SYSTEMS["GLONASS"]: ((b"C1C", b"C1P"), (b"C2C", b"C2P"), (b"C3Q", b"C3X")),
}
FREQUENCY_SLOTS = {"l1": (0,), "l1+l2": (0, 1), "l1+l5": (0, 2), "l1+l2+l5": (0, 1, 2)}


@dataclass
class Receiver:
    """One receiver's observations on the satellite list ``sats``: arrays (E, S, F) unless said."""

    t: np.ndarray  # (E,) epoch time tags, GPS s
    psr: np.ndarray  # m
    phase: np.ndarray  # cycles (L = −adr)
    doppler: np.ndarray  # Hz
    lli: np.ndarray  # bool: loss of lock flagged (RINEX LLI bit 0 / lock lost), or a half-cycle change
    half: np.ndarray  # bool: half-cycle ambiguity not resolved (RINEX LLI bit 1)
    locktime: np.ndarray  # s (NaN when unknown)
    sat_r: np.ndarray  # (E, S, 3) satellite ECEF at transmit time (not rotated)
    cdt: np.ndarray  # (E, S) c·dt_SV, m (no group delay: it cancels in the differences)
    ok_sat: np.ndarray  # (E, S) ephemeris found


@dataclass
class SignalPlan:
    sats: np.ndarray  # (S,) system * 1000 + prn
    system: np.ndarray  # (S,)
    prn: np.ndarray  # (S,)
    codes: dict[tuple[int, int], bytes]  # (system, slot) -> code
    wavelength: np.ndarray  # (S, F) m (NaN where the slot is unused)
    freq_hz: np.ndarray  # (S, F)
    warnings: list[str]


def plan_signals(rover: Mapping[str, np.ndarray], base: Mapping[str, np.ndarray], systems: tuple[int, ...],
                 slots: tuple[int, ...], first: Mapping[int, bytes] | None = None) -> SignalPlan:
    """The satellites both receivers observe and the code of each (system, slot); ``first``: a code per
    system preferred in slot 0 (the time-differenced phase of the rover alone takes the TC's signal,
    e.g. BeiDou B3I C6I where a receiver has no B1I)."""
    warnings: list[str] = []
    codes: dict[tuple[int, int], bytes] = {}
    r_sys, b_sys = np.asarray(rover["system"]), np.asarray(base["system"])
    r_sig, b_sig = np.asarray(rover["signal"], dtype="S8"), np.asarray(base["signal"], dtype="S8")
    for sysc in systems:
        have_r = set(np.unique(r_sig[r_sys == sysc]).tolist())
        have_b = set(np.unique(b_sig[b_sys == sysc]).tolist())
        for f in slots:
            prefs = SLOT_CODES.get(sysc, ((), (), ()))[f]
            if f == 0 and first and first.get(sysc):
                prefs = (first[sysc], *prefs)
            both = [c for c in prefs if c in have_r and c in have_b]
            if both:
                codes[(sysc, f)] = both[0]
                continue
            r_only = [c.decode() for c in prefs if c in have_r]
            b_only = [c.decode() for c in prefs if c in have_b]
            if r_only and b_only:
                from insgnss_cli.schema import SYSTEM_NAMES

                warnings.append(f"{SYSTEM_NAMES[sysc]} slot L{BANDS[sysc][f]}: rover tracks {','.join(r_only)}, base "
                                f"{','.join(b_only)}: different signals of one band (e.g. L2C vs L2P, a quarter-"
                                f"cycle apart) are not differenced: that frequency is not used for this system")
    key_r = r_sys.astype(np.int64) * 1000 + np.asarray(rover["prn"]).astype(np.int64)
    key_b = b_sys.astype(np.int64) * 1000 + np.asarray(base["prn"]).astype(np.int64)
    sats = np.intersect1d(np.unique(key_r[np.isin(r_sys, systems)]), np.unique(key_b))
    sats = sats[[(int(s) // 1000, 0) in codes for s in sats]]
    system, prn = sats // 1000, sats % 1000
    n_f = N_SLOTS
    freq = np.full((len(sats), n_f), np.nan)
    glo_k = _glonass_channels(rover, base, sats)
    for f in range(n_f):
        sig = np.array([codes.get((int(x), f), b"") for x in system], dtype="S8")
        have = sig != b""
        if have.any():
            freq[have, f] = carrier_frequencies_hz(system[have], sig[have], glo_k[have])
    return SignalPlan(sats, system, prn, codes, C_LIGHT / freq, freq, warnings)


def _glonass_channels(rover, base, sats) -> np.ndarray:
    """GLONASS frequency channel number k of each satellite (0 for CDMA systems)."""
    k = np.zeros(len(sats), dtype=np.int64)
    for obs in (base, rover):
        if "glo_freq" not in obs:
            continue
        key = np.asarray(obs["system"]).astype(np.int64) * 1000 + np.asarray(obs["prn"]).astype(np.int64)
        gf = np.asarray(obs["glo_freq"]).astype(np.int64)
        glo = (key // 1000) == SYSTEMS["GLONASS"]
        for s_i in np.flatnonzero((sats // 1000) == SYSTEMS["GLONASS"]):
            rows = np.flatnonzero(glo & (key == sats[s_i]))
            if len(rows):
                k[s_i] = gf[rows[0]]
    return k


def build_receiver(obs: Mapping[str, np.ndarray], epochs: Mapping[str, np.ndarray], plan: SignalPlan,
                   eph: Mapping[str, np.ndarray] | None, glo_eph: Mapping[str, np.ndarray] | None,
                   margin_s: float = 300.0) -> Receiver:
    """Dense arrays of one receiver on the plan's satellites and codes, and satellite states."""
    t = np.asarray(epochs["t"], dtype=float)
    n_e, n_s, n_f = len(t), len(plan.sats), N_SLOTS
    key = np.asarray(obs["system"]).astype(np.int64) * 1000 + np.asarray(obs["prn"]).astype(np.int64)
    s_idx = np.searchsorted(plan.sats, key)
    s_idx = np.clip(s_idx, 0, max(n_s - 1, 0))
    in_plan = (plan.sats[s_idx] == key) if n_s else np.zeros(len(key), bool)
    sig = np.asarray(obs["signal"], dtype="S8")
    sysv = np.asarray(obs["system"]).astype(np.int64)
    slot = np.full(len(key), -1)
    for (sysc, f), code in plan.codes.items():
        slot[(sysv == sysc) & (sig == code)] = f
    use = in_plan & (slot >= 0)
    e, s, f = np.asarray(obs["epoch"], dtype=np.int64)[use], s_idx[use], slot[use]
    shape = (n_e, n_s, n_f)

    def dense(col: str, fill=np.nan, dtype=float, transform=None):
        out = np.full(shape, fill, dtype=dtype)
        if col in obs:
            v = np.asarray(obs[col])[use]
            out[e, s, f] = transform(v) if transform else v
        return out

    psr = dense("psr")
    psr[~((psr > 1.0e7) & (psr < 1.0e8))] = np.nan
    phase = dense("adr", transform=lambda v: -np.asarray(v, dtype=float))
    phase[phase == 0.0] = np.nan
    doppler = dense("doppler")
    have_phase = np.isfinite(phase)
    lli = np.zeros(shape, bool)
    if "phase_lock" in obs:
        lli = have_phase & ~dense("phase_lock", True, bool)
    half = np.zeros(shape, bool)
    if "parity_known" in obs:
        half = have_phase & ~dense("parity_known", True, bool)
    added = dense("half_cycle_added", False, bool) if "half_cycle_added" in obs else np.zeros(shape, bool)
    lli |= half_cycle_changes(have_phase, half, added)
    locktime = dense("locktime")
    sat_r, cdt, ok = sat_states(t, psr, plan, eph, glo_eph, margin_s)
    return Receiver(t, psr, phase, doppler, lli, half, locktime, sat_r, cdt, ok)


def half_cycle_changes(have_phase: np.ndarray, half: np.ndarray, added: np.ndarray) -> np.ndarray:
    """Epochs (E, S, F) where the phase may have moved by half a cycle since the previous phase epoch:
    the half-cycle ambiguity got resolved (parity became known: the receiver then corrects the
    phase by ½ cycle, or not) or the receiver's "½ cycle added" flag changed. The ambiguity restarts
    there (counted with the LLI slips); while parity is unknown it is never fixed (engine)."""
    prev = previous_valid(have_phase)
    had = prev >= 0
    return have_phase & had & ((take_previous(half, prev) & ~half) | (take_previous(added, prev) != added))


def sat_states(t, psr, plan: SignalPlan, eph, glo_eph, margin_s: float = 300.0, select_t: np.ndarray | None = None):
    """Satellite ECEF position and c·clock at each receiver's transmit time (E, S), and where found;
    the ephemeris chosen for the epoch's time, or for ``select_t`` (E,) when given (one ephemeris
    set for both epochs of a time difference)."""
    n_e, n_s = psr.shape[:2]
    sat_r = np.full((n_e, n_s, 3), np.nan)
    cdt = np.full((n_e, n_s), np.nan)
    p = psr[:, :, 0].copy()
    for f in range(1, psr.shape[2]):
        p = np.where(np.isfinite(p), p, psr[:, :, f])
    ee, ss = np.nonzero(np.isfinite(p))
    sysv, prn, tt, pp = plan.system[ss], plan.prn[ss], t[ee], p[ee, ss]
    ts = tt if select_t is None else np.asarray(select_t, dtype=float)[ee]
    kep = np.isin(sysv, list(KEPLER_CONSTANTS))
    if kep.any() and eph is not None and len(eph["prn"]):
        k = np.flatnonzero(kep)
        idx, found = select_ephemeris(eph, sysv[k], prn[k], ts[k], margin_s)
        k, idx = k[found], idx[found]
        if len(k):
            _, st = transmit_state(eph, idx, tt[k], pp[k], False)
            sat_r[ee[k], ss[k]] = st.r_e
            cdt[ee[k], ss[k]] = st.clock_bias_s * C_LIGHT
    glo = sysv == SYSTEMS["GLONASS"]
    if glo.any() and glo_eph is not None and len(glo_eph["prn"]):
        k = np.flatnonzero(glo)
        idx, found = glonass.select_glonass(glo_eph, prn[k], ts[k], margin_s)
        k, idx = k[found], idx[found]
        if len(k):
            _, st = glonass.transmit_state(glo_eph, idx, tt[k], pp[k])
            sat_r[ee[k], ss[k]] = st.r_e
            cdt[ee[k], ss[k]] = st.clock_bias_s * C_LIGHT
    return sat_r, cdt, np.isfinite(cdt)


def omega_of(plan: SignalPlan) -> np.ndarray:
    """Earth rotation rate of each satellite's system (rad/s)."""
    return earth_rate_for(plan.system)
