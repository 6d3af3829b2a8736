"""Tightly coupled measurement model: pseudorange and range rate per satellite (thesis eqs 4.19–4.23),
for any mix of GNSS.

For each satellite, at the antenna r̂_a = r̂ + Ĉ l, v̂_a = v̂ + Ĉ(ω̂×l) − Ω_ie Ĉ l (eqs 4.1, 4.2):

* ρ̂  = |R3(ω_e τ) r_s(t_tx) − r̂_a| + c·dt̂_r [+ ISB_sys] − c·dt_s + (f_L1/f)² I + T   (eq. 4.19)
* ρ̂̇ = ``ephemeris.range_rate``(S, V, r̂_a, v̂_a, ω_e) + c·ḋt̂_r − c·ḋt_s                (eq. 4.20)

S, V: the satellite position and velocity at transmit time rotated into the ECEF frame of
reception (``Geometry``); the range rate is the exact derivative of the light-time range,
e·(V − v_a)/(1 + e·W/c) with W = V + ω_e ẑ×S (the model SPP uses): the Earth rotation is in S
and V, so there is no separate Sagnac-rate term, and the light-time factor is kept. ω_e is the
Earth rate of each satellite's system. The measured range rate is −λ·D with the signal's own
wavelength (GLONASS FDMA: the satellite's channel).

Several systems (``states``): c·dt_r is the clock of the reference system (GPS when used, else the
first system used, the rule of gnss/spp.py); the pseudoranges of every other system add that
system's inter-system bias state (``isb`` block); one clock drift for all (the Doppler of every
system sees the same oscillator). GLONASS has one bias for the whole system: its inter-frequency
biases (per FDMA channel, a few decimetres on low-cost receivers) are not modelled. Satellite
clocks carry the group delay of the signal used (``group_delay.group_delay_s``; GLONASS: none in
the tables); GLONASS orbits come from ``gnss.glonass``.

With δx = estimate − truth the H rows (eqs 4.21–4.23) are −eᵀ on position (pseudorange) or
∂ρ̇/∂v_a = −e/(1 + e·W/c) on velocity (range rate), +1 on the clock bias (and on the system's ISB)
or drift, and the lever-arm attitude/gyro columns of the LC model projected likewise (so are
its estimated lever-arm and time-offset columns, ``filter.estimate``: the antenna is moved back
by the time offset before the geometry, ``antenna``). R is
diagonal: σ_ρ = σ_zenith / sin(el) (thesis §2.1.4.7), optionally scaled by C/N0, and
σ_ρ̇ = σ_ρ̇,zenith / sin(el).

Satellite identifiers in the innovation record (``kinds`` "psr:<id>", "dopp:<id>"):
id = 100·system + PRN (schema.SYSTEMS; GPS PRNs unchanged).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from insgnss_cli.estimation.measurements.antenna import antenna_jacobian, antenna_states
from insgnss_cli.estimation.measurements.epoch import Epoch
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss.ephemeris import C_LIGHT, SatState, range_rate, signal_geometry
from insgnss_cli.nav.earth import ecef_to_geodetic
from insgnss_cli.schema import SYSTEMS

F_L1 = 1575.42e6
GPS, GLONASS = SYSTEMS["GPS"], SYSTEMS["GLONASS"]
KEPLER_SYSTEMS = (SYSTEMS["GPS"], SYSTEMS["GALILEO"], SYSTEMS["BEIDOU"], SYSTEMS["QZSS"])


@dataclass(frozen=True)
class TcSettings:
    mask_rad: float
    sigma_zenith_m: float
    sigma_rate_zenith_m_s: float
    cn0_weighting: bool
    cn0_ref_dbhz: float
    use_doppler: bool
    iono_alpha: np.ndarray
    iono_beta: np.ndarray


@dataclass(frozen=True)
class TcEpoch:
    """One epoch's observations with the satellite states at transmit time (clock-independent)."""

    t_tag: float
    prn: np.ndarray
    psr: np.ndarray
    range_rate: np.ndarray  # −λ·D (NaN without Doppler)
    cn0: np.ndarray
    t_tx: np.ndarray
    sat: SatState  # at t_tx (group delay of the row's signal applied)
    system: np.ndarray
    isb: np.ndarray | None = None  # per row: index into the isb block, −1 = reference system
    iono_scale: np.ndarray | None = None  # (f_L1/f)² of the row's signal (None: 1)

    @property
    def sat_id(self) -> np.ndarray:
        return 100 * np.asarray(self.system, dtype=np.int64) + np.asarray(self.prn, dtype=np.int64)


@dataclass
class _Predicted:
    """Predicted measurements of M candidate states for the N satellites of an epoch."""

    psr: np.ndarray  # (M, N)
    rate: np.ndarray  # (M, N) range rate (NaN where no Doppler)
    el: np.ndarray  # (M, N)
    los: np.ndarray  # (M, N, 3)
    d_dv: np.ndarray  # (M, N, 3) ∂ρ̇/∂v_a


def _predict(x_a: np.ndarray, clocks: np.ndarray, ep: TcEpoch, s: TcSettings) -> _Predicted:
    """ρ̂ and ρ̂̇ (eqs 4.19–4.20) of every satellite for every candidate antenna state ``x_a`` (M, 6):
    [r̂_a, v̂_a] (``antenna``), vectorized. ``clocks`` (M, 2 + K): c·dt_r, c·ḋt_r and the K
    inter-system biases."""
    m = len(x_a)
    clocks = np.asarray(clocks, dtype=float).reshape(m, -1)
    # candidates along axis 0 (M, 1, ·), satellites along axis 1 (N): every array below is (M, N)
    r_a, v_a = x_a[:, 0:3].copy(), x_a[:, 3:6].copy()
    r_rx, v_rx = r_a[:, None, :], v_a[:, None, :]
    geo = signal_geometry(ep.t_tx, ep.sat, ep.system, r_rx)
    lat, lon, h = (x[:, None] for x in ecef_to_geodetic(r_a))  # once per candidate
    el, az = corr.elevation_azimuth(r_rx, geo.r_sat_e, (lat, lon))
    iono = corr.klobuchar_delay(lat, lon, el, az, ep.t_tag, s.iono_alpha, s.iono_beta)
    if ep.iono_scale is not None:
        iono = iono * ep.iono_scale
    tropo = corr.tropo_delay(lat, h, el)
    bias = clocks[:, 0:1]
    if ep.isb is not None and clocks.shape[1] > 2 and np.any(ep.isb >= 0):
        bias = bias + np.where(ep.isb >= 0, clocks[:, 2 + np.maximum(ep.isb, 0)], 0.0)
    psr = geo.rho + bias - C_LIGHT * geo.clock_bias_s + iono + tropo
    rho_dot, d_dv = range_rate(geo.r_sat_e, geo.v_sat_e, r_rx, v_rx, geo.omega_e)
    rate = rho_dot + clocks[:, 1:2] - C_LIGHT * geo.clock_drift_s_s
    rate = np.where(np.isfinite(ep.range_rate), rate, np.nan)
    return _Predicted(psr, rate, el, geo.los_e, d_dv)


def _rows(pred: _Predicted, ep: TcEpoch, s: TcSettings) -> tuple[np.ndarray, np.ndarray]:
    """Satellites above the mask and, among them, those with a usable Doppler (from candidate 0)."""
    up = pred.el[0] >= s.mask_rad
    have = np.isfinite(ep.range_rate[up]) if s.use_doppler else np.zeros(int(up.sum()), dtype=bool)
    return up, have


def _innovations(pred: _Predicted, ep: TcEpoch, up: np.ndarray, have: np.ndarray) -> np.ndarray:
    """z = ŷ − y (M, rows): pseudoranges of the satellites up, then their range rates."""
    return np.hstack((pred.psr[:, up] - ep.psr[up], pred.rate[:, up][:, have] - ep.range_rate[up][have]))


def tc_model(nav: np.ndarray, omega_ib_b: np.ndarray, clock: np.ndarray, layout: StateLayout,
             lever_b: np.ndarray, ep: TcEpoch, s: TcSettings, sens: np.ndarray | None = None,
             f_ib_b: np.ndarray | None = None):
    """(z, H, R, kinds) for every satellite above the mask, or None when none is. ``clock``:
    [c·dt_r, c·ḋt_r, ISB_1..ISB_K] (the layout's isb block order); ``sens``, ``f_ib_b``: as
    ``lc.lc_model`` (estimated lever arm and time offset)."""
    x_a, H_a = antenna_jacobian(nav, omega_ib_b, lever_b, sens, f_ib_b, layout)
    pred = _predict(x_a[None, :], np.asarray(clock)[None, :], ep, s)
    up, have = _rows(pred, ep, s)
    if not up.any():
        return None
    e, sin_el = pred.los[0][up], np.sin(pred.el[0][up])
    var = (s.sigma_zenith_m / sin_el) ** 2
    if s.cn0_weighting:
        var = var * 10.0 ** ((s.cn0_ref_dbhz - np.nan_to_num(ep.cn0[up], nan=s.cn0_ref_dbhz)) / 10.0)
    H = -e @ H_a[0:3]  # ∂ρ/∂r_a = −eᵀ (eqs 4.21–4.23)
    H[:, layout["clk"]] = 1.0
    if ep.isb is not None and "isb" in layout:
        col = ep.isb[up]
        rows = np.flatnonzero(col >= 0)
        H[rows, layout["isb"].start + col[rows]] = 1.0
    Hd = pred.d_dv[0][up][have] @ H_a[3:6]  # ∂ρ̇/∂v_a = −e/(1 + e·W/c)
    Hd[:, layout["clk_drift"]] = 1.0
    R = np.diag(np.concatenate((var, (s.sigma_rate_zenith_m_s / sin_el[have]) ** 2)))
    ids = ep.sat_id[up]
    kinds = [f"psr:{int(p)}" for p in ids] + [f"dopp:{int(p)}" for p in ids[have]]
    return _innovations(pred, ep, up, have)[0], np.vstack((H, Hd)), R, kinds


def tc_innovations_batch(navs: np.ndarray, omega_ib_b: np.ndarray, clocks: np.ndarray, lever_b: np.ndarray,
                         ep: TcEpoch, s: TcSettings, senss: np.ndarray | None = None,
                         f_ib_b: np.ndarray | None = None) -> np.ndarray:
    """z of :func:`tc_model` for many candidate states at once (rows chosen by candidate 0)."""
    pred = _predict(antenna_states(navs, omega_ib_b, lever_b, senss, f_ib_b), clocks, ep, s)
    up, have = _rows(pred, ep, s)
    return _innovations(pred, ep, up, have)


# ------------------------------------------------------------------ observation selection
def reference_system(systems: Sequence[int]) -> int:
    """The receiver-clock system: GPS when used, else the first used in code order (as gnss/spp.py)."""
    systems = sorted(int(x) for x in systems)
    return GPS if GPS in systems or not systems else systems[0]


def isb_systems_for(systems: Sequence[int]) -> tuple[int, ...]:
    """The systems that get an inter-system-bias state: every used system but the reference, in
    code order (the order of gnss/spp.py's ISB columns)."""
    ref = reference_system(systems)
    return tuple(sorted(int(x) for x in set(int(s) for s in systems) if x != ref))


def signal_rows(obs: Mapping[str, np.ndarray], signals: Mapping[int, bytes] | bytes | None,
                systems: Sequence[int] | None = None) -> np.ndarray:
    """Mask of the rows of each used system's signal with a usable pseudorange."""
    from insgnss_cli.gnss.signals import default_signal

    sysv, sig = np.asarray(obs["system"]), np.asarray(obs["signal"], dtype="S8")
    if systems is None:
        systems = [int(x) for x in np.unique(sysv) if int(x) in (*KEPLER_SYSTEMS, GLONASS)]
    ok = np.zeros(len(sysv), dtype=bool)
    for x in systems:
        mine = sysv == x
        want = signals if isinstance(signals, bytes) else (signals or {}).get(int(x)) or default_signal(
            int(x), set(np.unique(sig[mine]).tolist()))
        ok |= mine & (sig == want)
    psr = np.asarray(obs["psr"], dtype=float)
    ok &= np.isfinite(psr) & (psr > 1e7) & (psr < 1e8)
    if "code_lock" in obs:
        ok &= np.asarray(obs["code_lock"], dtype=bool)
    return ok


def _satellite_states(obs, epochs, eph, glo_eph, rows: np.ndarray):
    """Transmit times and satellite states (group delay of each row's signal) of obs ``rows``:
    (rows with an ephemeris, t_tx, SatState)."""
    from insgnss_cli.gnss import glonass
    from insgnss_cli.gnss.ephemeris import select_ephemeris, transmit_state

    sysv = np.asarray(obs["system"])[rows]
    t_rx = np.asarray(epochs["t"])[np.asarray(obs["epoch"])[rows]]
    psr = np.asarray(obs["psr"], dtype=float)[rows]
    n = len(rows)
    found = np.zeros(n, dtype=bool)
    t_tx = np.full(n, np.nan)
    r, v, cb, cd = np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full(n, np.nan), np.full(n, np.nan)
    kep = np.flatnonzero(np.isin(sysv, KEPLER_SYSTEMS))
    if len(kep) and eph is not None and len(eph["prn"]):
        idx, ok = select_ephemeris(eph, sysv[kep], np.asarray(obs["prn"])[rows][kep], t_rx[kep])
        k, idx = kep[ok], idx[ok]
        if len(k):
            tt, st = transmit_state(eph, idx, t_rx[k], psr[k], signal=np.asarray(obs["signal"], dtype="S8")[rows][k])
            t_tx[k], r[k], v[k], cb[k], cd[k], found[k] = tt, st.r_e, st.v_e, st.clock_bias_s, st.clock_drift_s_s, True
    glo = np.flatnonzero(sysv == GLONASS)
    if len(glo) and glo_eph is not None and len(glo_eph["prn"]):
        idx, ok = glonass.select_glonass(glo_eph, np.asarray(obs["prn"])[rows][glo], t_rx[glo])
        k, idx = glo[ok], idx[ok]
        if len(k):
            tt, st = glonass.transmit_state(glo_eph, idx, t_rx[k], psr[k])
            t_tx[k], r[k], v[k], cb[k], cd[k], found[k] = tt, st.r_e, st.v_e, st.clock_bias_s, st.clock_drift_s_s, True
    f = np.flatnonzero(found)
    return rows[f], t_tx[f], SatState(r[f], v[f], cb[f], cd[f])


def tc_epochs(obs: Mapping[str, np.ndarray], epochs: Mapping[str, np.ndarray], eph: Mapping[str, np.ndarray] | None,
              signal: Mapping[int, bytes] | bytes | None = None, systems: Sequence[int] | None = None,
              glonass_eph: Mapping[str, np.ndarray] | None = None,
              isb_systems: Sequence[int] | None = None, keep: np.ndarray | None = None) -> list[TcEpoch]:
    """Per-epoch observation sets with satellite states at transmit time (from the pseudorange).

    ``signal``: one RINEX code for every system, or a mapping system code → code (None:
    ``gnss.signals.DEFAULT_SIGNAL``); ``systems``: the systems used (None: every system with
    observations, SBAS excluded); ``isb_systems``: the systems with an ISB state, in state order
    (None: from :func:`isb_systems_for`); rows of a system that is neither the reference nor in
    ``isb_systems`` are dropped. ``keep``: an extra row mask (e.g. the visibility selection)."""
    from insgnss_cli.gnss.signals import carrier_frequencies_hz

    ok = signal_rows(obs, signal, systems)
    if keep is not None:
        ok &= keep
    sysv_all = np.asarray(obs["system"])
    used = sorted(set(int(x) for x in np.unique(sysv_all[ok])))
    isb_list = tuple(isb_systems_for(used) if isb_systems is None else (int(x) for x in isb_systems))
    ref = reference_system(used) if isb_systems is None else reference_system([*isb_list, *used])
    if isb_systems is not None:  # the reference of the configured set: the system without an ISB
        ref = next((x for x in used if x not in isb_list), ref)
    ok &= np.isin(sysv_all, [ref, *isb_list])
    rows = np.flatnonzero(ok)
    rows = rows[np.lexsort((np.asarray(obs["prn"])[rows], sysv_all[rows], np.asarray(obs["epoch"])[rows]))]
    rows, t_tx, sat = _satellite_states(obs, epochs, eph, glonass_eph, rows)
    if not len(rows):
        return []
    sysv, sig = sysv_all[rows], np.asarray(obs["signal"], dtype="S8")[rows]
    freq = np.asarray(obs["freq_hz"], dtype=float)[rows] if "freq_hz" in obs else np.full(len(rows), np.nan)
    bad = ~np.isfinite(freq) | (freq <= 0)
    if bad.any():
        freq[bad] = carrier_frequencies_hz(sysv[bad], sig[bad],
                                           np.asarray(obs["glo_freq"])[rows][bad] if "glo_freq" in obs else None)
    rr = -C_LIGHT / freq * np.asarray(obs["doppler"], dtype=float)[rows]
    if "phase_lock" in obs:  # a Doppler without phase lock is a frequency-loop estimate: skip it
        rr = np.where(np.asarray(obs["phase_lock"], dtype=bool)[rows], rr, np.nan)
    col = np.full(len(rows), -1, dtype=np.int64)
    for j, x in enumerate(isb_list):
        col[sysv == x] = j
    scale = (F_L1 / freq) ** 2
    t_rx = np.asarray(epochs["t"])[np.asarray(obs["epoch"])[rows]]
    cn0 = np.asarray(obs["cn0"], dtype=float)[rows]
    prn, psr = np.asarray(obs["prn"])[rows], np.asarray(obs["psr"], dtype=float)[rows]
    ep_of_row = np.asarray(obs["epoch"])[rows]
    out = []
    for sl in np.split(np.arange(len(rows)), np.flatnonzero(np.diff(ep_of_row)) + 1):
        if not len(sl):
            continue
        sat_e = SatState(sat.r_e[sl], sat.v_e[sl], sat.clock_bias_s[sl], sat.clock_drift_s_s[sl])
        out.append(TcEpoch(float(t_rx[sl[0]]), prn[sl], psr[sl], rr[sl], cn0[sl], t_tx[sl], sat_e, sysv[sl],
                           col[sl], scale[sl]))
    return out


def visibility_keep(obs: Mapping[str, np.ndarray], epochs: Mapping[str, np.ndarray],
                    eph: Mapping[str, np.ndarray] | None, glonass_eph: Mapping[str, np.ndarray] | None,
                    candidates: np.ndarray, r_rx_epoch: np.ndarray,
                    windows: Sequence[tuple[float, float, int]]) -> tuple[np.ndarray, list[dict]]:
    """Row mask for a simulated canyon: inside each window (absolute GPS times [a, b) of the epoch
    time tags) only the ``n`` highest-elevation satellites among the ``candidates`` rows (the
    used signals) are kept, seen from ``r_rx_epoch`` (E, 3). Satellites without an ephemeris rank
    last. Every row of a dropped satellite is dropped. Returns (mask over obs rows, per window
    {epochs, satellites_before (median), kept (median)})."""
    keep = np.ones(len(obs["psr"]), dtype=bool)
    t_ep = np.asarray(epochs["t"], dtype=float)
    ep_row = np.asarray(obs["epoch"])
    info = []
    for a, b, n_max in windows:
        in_win = np.flatnonzero((t_ep >= a) & (t_ep < b))
        rows = np.flatnonzero(candidates & np.isin(ep_row, in_win))
        with_state, _, sat = _satellite_states(obs, epochs, eph, glonass_eph, rows)
        el = np.full(len(obs["psr"]), -np.inf)
        if len(with_state):
            r_rx = r_rx_epoch[ep_row[with_state]]
            good = np.all(np.isfinite(r_rx), axis=1)
            e_, _ = corr.elevation_azimuth(np.where(good[:, None], r_rx, 0.0), sat.r_e)
            el[with_state] = np.where(good, e_, -np.inf)
        before, kept = [], []
        win_rows = np.flatnonzero(np.isin(ep_row, in_win))
        sat_key = 100 * np.asarray(obs["system"], dtype=np.int64) + np.asarray(obs["prn"], dtype=np.int64)
        for e in in_win:
            r_e = rows[ep_row[rows] == e]
            ids = sat_key[r_e]
            uniq = np.unique(ids)
            best = np.array([el[r_e][ids == u].max() for u in uniq]) if len(uniq) else np.zeros(0)
            order = uniq[np.argsort(-best, kind="stable")]
            chosen = set(order[:n_max].tolist())
            drop = win_rows[(ep_row[win_rows] == e) & ~np.isin(sat_key[win_rows], list(chosen))]
            keep[drop] = False
            before.append(len(uniq))
            kept.append(min(len(uniq), n_max))
        info.append({"epochs": int(len(in_win)), "satellites_before_median": float(np.median(before)) if before
                     else 0.0, "satellites_kept_median": float(np.median(kept)) if kept else 0.0})
    return keep, info


# ------------------------------------------------------------------ epochs
class TcModel:
    """The TC measurement model bound to epochs; absorbs receiver clock steps (ms jumps)."""

    CLOCK_STEP_M = 1.0e3  # a common-mode pseudorange innovation above this is a clock step

    def __init__(self, layout, lever: np.ndarray, settings: TcSettings) -> None:
        self.layout, self.lever, self.settings, self.steps = layout, lever, settings, 0

    def bind(self, ep: TcEpoch):
        def model(nav, omega_b, clock, sens=None, f_b=None):
            built = tc_model(nav, omega_b, clock, self.layout, self.lever, ep, self.settings, sens, f_b)
            if built is None:
                return None
            psr = np.array([k.startswith("psr") for k in built[3]])
            jump = float(np.median(built[0][psr]))
            if abs(jump) > self.CLOCK_STEP_M:  # the receiver stepped its clock: move the clock, not the INS
                clock[0] -= jump
                self.steps += 1
                built = tc_model(nav, omega_b, clock, self.layout, self.lever, ep, self.settings, sens, f_b)
            return built

        def batch(navs, omega_b, clocks, senss=None, f_b=None):  # all UKF sigma points (rows chosen by navs[0])
            return tc_innovations_batch(navs, omega_b, clocks, self.lever, ep, self.settings, senss, f_b)

        model.steps_of, model.batch = self, batch
        return model


def tc_loop_epochs(tc_eps: Iterable[TcEpoch], epoch_t: np.ndarray, clock_at_tag_m: np.ndarray, t_start: float,
                   windows: Sequence[tuple[float, float]], model: TcModel) -> list[Epoch]:
    """The loop's epochs of :func:`tc_epochs` at their true reception times, tag − c·dt_r/c with the
    receiver clock c·dt_r (m) at each trial epoch ``epoch_t``; those before ``t_start`` and inside
    the outage ``windows`` (absolute GPS s) left out."""
    epochs = []
    for e in tc_eps:
        k = int(np.searchsorted(epoch_t, e.t_tag))
        t_true = e.t_tag - clock_at_tag_m[min(k, len(epoch_t) - 1)] / C_LIGHT
        if t_true <= t_start or any(a <= t_true < b for a, b in windows):
            continue
        epochs.append(Epoch(t_true, model.bind(e), 0, per_row_gate=True))
    return epochs
