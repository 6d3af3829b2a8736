"""SPP inputs: the settings, and the batch preparation of :mod:`spp` — the observation rows of the
used systems and signals, satellite states at transmit time (``ephemeris.transmit_state``,
``glonass.transmit_state``) with each signal's group delay, wavelengths for the Doppler range rate,
and everything padded into per-epoch (E, M) stacks for the batched least squares."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from insgnss_cli.errors import InputError
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss import glonass
from insgnss_cli.gnss.ephemeris import C_LIGHT, KEPLER_CONSTANTS, earth_rate_for, select_ephemeris, transmit_state
from insgnss_cli.gnss.signals import carrier_frequencies_hz, default_signal
from insgnss_cli.schema import SYSTEMS

# Systems SPP can use, and the order of the ISB columns (relative to the reference clock system).
SPP_SYSTEMS = (SYSTEMS["GPS"], SYSTEMS["GLONASS"], SYSTEMS["GALILEO"], SYSTEMS["BEIDOU"], SYSTEMS["QZSS"])
ISB_SYSTEMS = (SYSTEMS["GLONASS"], SYSTEMS["GALILEO"], SYSTEMS["BEIDOU"], SYSTEMS["QZSS"])
N_USED_COLUMNS = {SYSTEMS["GPS"]: "n_used_gps", SYSTEMS["GLONASS"]: "n_used_glonass",
                  SYSTEMS["GALILEO"]: "n_used_galileo", SYSTEMS["BEIDOU"]: "n_used_beidou",
                  SYSTEMS["QZSS"]: "n_used_qzss"}  # fmt: skip
F_L1 = 1575.42e6

@dataclass(frozen=True)
class SppConfig:
    """SPP settings (SI units).

    ``signals``: the signal (RINEX code) used per system; a system not listed takes
    ``gnss.signals.default_signal`` of the codes observed (C1C for GPS/Galileo/GLONASS/QZSS, C2I for
    BeiDou, or the first tracked fallback such as BeiDou C6I). ``systems``: the systems used (None: every
    system of :data:`SPP_SYSTEMS` present in the observations with an ephemeris; SBAS is never
    used by default)."""

    signals: dict[int, bytes] = field(default_factory=dict)
    systems: tuple[int, ...] | None = None
    elevation_mask_rad: float = float(np.deg2rad(10.0))
    sigma_zenith_m: float = 6.0  # thesis §2.1.4.7
    sigma_doppler_zenith_m_s: float = 0.1
    cn0_weighting: bool = False
    cn0_ref_dbhz: float = 45.0
    fde: bool = True
    p_false_alarm: float = 1e-3
    apply_iono: bool = True
    apply_tropo: bool = True
    rel_humidity: float = corr.STANDARD_REL_HUMIDITY
    max_iter: int = 10
    tol_m: float = 1e-4
    max_gdop: float = 30.0
    eph_margin_s: float = 300.0
    apply_tgd: bool = True  # group delay of the signal for a single-frequency user (group_delay.group_delay_s)


# --- batch preparation -------------------------------------------------------------------------


def epoch_groups(epoch_of_row: np.ndarray, n_epochs: int) -> tuple[np.ndarray, np.ndarray]:
    """Offsets and counts of consecutive rows per epoch index (rows sorted by epoch)."""
    offsets = np.searchsorted(epoch_of_row, np.arange(n_epochs), side="left")
    counts = np.searchsorted(epoch_of_row, np.arange(n_epochs), side="right") - offsets
    return offsets.astype(np.int64), counts.astype(np.int64)


def _systems(obs, eph, glo_eph, cfg: SppConfig) -> tuple[int, ...]:
    if cfg.systems is not None:
        return tuple(int(x) for x in cfg.systems)
    present = set(np.unique(np.asarray(obs["system"])).tolist()) if len(obs["system"]) else set()
    have = set(np.unique(np.asarray(eph["system"])).tolist()) if eph is not None and len(eph["prn"]) else set()
    if glo_eph is not None and len(glo_eph["prn"]):
        have.add(SYSTEMS["GLONASS"])
    return tuple(x for x in SPP_SYSTEMS if x in present and x in have)


def _select_rows(obs: Mapping[str, np.ndarray], systems: tuple[int, ...], cfg: SppConfig) -> np.ndarray:
    """Rows of the configured signal of each system used with a usable pseudorange."""
    psr = np.asarray(obs["psr"], dtype=float)
    sysv, sig = np.asarray(obs["system"]), np.asarray(obs["signal"])
    ok = np.zeros(len(psr), dtype=bool)
    for x in systems:
        mine = sysv == x
        want = cfg.signals.get(x) or default_signal(x, set(np.unique(sig[mine]).tolist()))
        if want is not None:
            ok |= mine & (sig == want)
    ok &= np.isfinite(psr) & (psr > 1.0e7) & (psr < 1.0e8)  # MEO/IGSO/GEO ranges: 19 000–42 000 km
    if "code_lock" in obs:
        ok &= np.asarray(obs["code_lock"], dtype=bool)
    return np.flatnonzero(ok)


@dataclass
class Prepared:
    """Per-observation arrays padded into (E, M) per-epoch stacks."""

    t_ep: np.ndarray
    rows: np.ndarray  # obs row of each work row (sorted by epoch)
    ep: np.ndarray  # epoch of each work row
    slot: np.ndarray  # position of each work row in its epoch's stack
    valid: np.ndarray  # (E, M)
    sat_r: np.ndarray  # (E, M, 3) satellite ECEF at t_tx
    sat_v: np.ndarray
    cdt: np.ndarray  # (E, M) c·dt_SV (group delay included)
    cddt: np.ndarray
    omega: np.ndarray
    psr: np.ndarray
    rr: np.ndarray  # −λ·D
    cn0: np.ndarray
    iono_scale: np.ndarray  # (f_L1/f)²
    col: np.ndarray  # (E, M) int: parameter column of the row's clock (3 = reference, 4.. = ISBs)
    sysv: np.ndarray  # (E, M) system code
    counts: np.ndarray
    n_observed: np.ndarray
    n_par: int
    ref: int
    isb_systems: tuple[int, ...]
    alpha: np.ndarray
    beta: np.ndarray


def _pad(values: np.ndarray, ep: np.ndarray, slot: np.ndarray, shape, fill=np.nan) -> np.ndarray:
    out = np.full(shape + values.shape[1:], fill, dtype=values.dtype if fill is not np.nan else float)
    out[ep, slot] = values
    return out


def prepare(obs, epochs, eph, iono_alpha, iono_beta, cfg: SppConfig, glo_eph=None) -> Prepared:
    t_ep = np.asarray(epochs["t"], dtype=float)
    n_ep = len(t_ep)
    systems = _systems(obs, eph, glo_eph, cfg)
    rows = _select_rows(obs, systems, cfg)
    rows = rows[np.argsort(np.asarray(obs["epoch"])[rows], kind="stable")]
    ep_all = np.asarray(obs["epoch"], dtype=np.int64)[rows]
    if len(ep_all) and (ep_all[0] < 0 or ep_all[-1] >= n_ep):
        raise InputError(f"observation epoch index {ep_all[-1] if ep_all[-1] >= n_ep else ep_all[0]} outside "
                         f"the {n_ep} epochs", "gnss/obs")  # fmt: skip
    sysv = np.asarray(obs["system"])[rows].astype(np.int64)
    prn = np.asarray(obs["prn"])[rows]
    t_row = t_ep[ep_all]
    psr = np.asarray(obs["psr"], dtype=float)[rows]
    sig = np.asarray(obs["signal"], dtype="S8")[rows]
    n = len(rows)
    sat_r, sat_v = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
    cdt, cddt = np.full(n, np.nan), np.full(n, np.nan)
    found = np.zeros(n, dtype=bool)
    kep = np.isin(sysv, list(KEPLER_CONSTANTS))
    if kep.any() and eph is not None and len(eph["prn"]):
        k = np.flatnonzero(kep)
        idx, ok = select_ephemeris(eph, sysv[k], prn[k], t_row[k], cfg.eph_margin_s)
        k, idx = k[ok], idx[ok]
        if len(k):
            _, st = transmit_state(eph, idx, t_row[k], psr[k], cfg.apply_tgd, signal=sig[k])
            sat_r[k], sat_v[k], cdt[k], cddt[k] = st.r_e, st.v_e, st.clock_bias_s, st.clock_drift_s_s
            found[k] = True
    glo = sysv == SYSTEMS["GLONASS"]
    if glo.any() and glo_eph is not None and len(glo_eph["prn"]):
        k = np.flatnonzero(glo)
        idx, ok = glonass.select_glonass(glo_eph, prn[k], t_row[k], cfg.eph_margin_s)
        k, idx = k[ok], idx[ok]
        if len(k):
            _, st = glonass.transmit_state(glo_eph, idx, t_row[k], psr[k])
            sat_r[k], sat_v[k], cdt[k], cddt[k] = st.r_e, st.v_e, st.clock_bias_s, st.clock_drift_s_s
            found[k] = True
    _, n_observed = epoch_groups(ep_all, n_ep)
    keep = np.flatnonzero(found)
    rows, ep_row, sysv, psr, sig = rows[keep], ep_all[keep], sysv[keep], psr[keep], sig[keep]
    sat_r, sat_v, cdt, cddt = sat_r[keep], sat_v[keep], cdt[keep] * C_LIGHT, cddt[keep] * C_LIGHT
    offsets, counts = epoch_groups(ep_row, n_ep)
    slot = np.arange(len(rows)) - offsets[ep_row]
    m_max = int(max(counts.max(initial=0), 1))
    shape = (n_ep, m_max)

    if "freq_hz" in obs:
        freq = np.asarray(obs["freq_hz"], dtype=float)[rows]
    else:
        freq = np.full(len(rows), np.nan)
    bad = ~np.isfinite(freq) | (freq <= 0)
    if bad.any():
        freq[bad] = carrier_frequencies_hz(sysv[bad], sig[bad],
                                           np.asarray(obs["glo_freq"])[rows][bad] if "glo_freq" in obs else None)
    rr = -C_LIGHT / freq * np.asarray(obs["doppler"], dtype=float)[rows]  # range rate = −λ·D
    cn0 = np.asarray(obs["cn0"], dtype=float)[rows] if "cn0" in obs else np.full(len(rows), np.nan)

    present = [x for x in SPP_SYSTEMS if np.any(sysv == x)]
    ref = SYSTEMS["GPS"] if SYSTEMS["GPS"] in present else (present[0] if present else SYSTEMS["GPS"])
    isb_systems = tuple(x for x in ISB_SYSTEMS if x in present and x != ref)
    col = np.full(len(rows), 3, dtype=np.int64)
    for j, x in enumerate(isb_systems):
        col[sysv == x] = 4 + j

    alpha = np.asarray(corr.KLOBUCHAR_DEFAULT_ALPHA if iono_alpha is None else iono_alpha, dtype=float)
    beta = np.asarray(corr.KLOBUCHAR_DEFAULT_BETA if iono_beta is None else iono_beta, dtype=float)
    valid = np.zeros(shape, dtype=bool)
    valid[ep_row, slot] = True
    omega = earth_rate_for(sysv) if len(rows) else np.zeros(0)
    return Prepared(
        t_ep, rows, ep_row, slot, valid,
        _pad(sat_r, ep_row, slot, shape), _pad(sat_v, ep_row, slot, shape),
        _pad(cdt, ep_row, slot, shape), _pad(cddt, ep_row, slot, shape), _pad(omega, ep_row, slot, shape),
        _pad(psr, ep_row, slot, shape), _pad(rr, ep_row, slot, shape), _pad(cn0, ep_row, slot, shape),
        _pad((F_L1 / freq) ** 2, ep_row, slot, shape),
        _pad(col, ep_row, slot, shape, 3), _pad(sysv, ep_row, slot, shape, -1),
        counts, n_observed, 4 + len(isb_systems), ref, isb_systems, alpha, beta,
    )  # fmt: skip
