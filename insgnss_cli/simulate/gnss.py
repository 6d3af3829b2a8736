"""Simulated GNSS observations with known truth: pseudorange, Doppler, carrier phase, C/N0, for
GPS and (given their tables) Galileo, BeiDou and GLONASS.

Signal model per satellite, signal s and epoch (receiver time tag ``t_tag``, true reception time
``t = t_tag − dt_r``):

* P   = ρ + c·dt_r + ISB_sys − c·dt_SV,s + I_s + T + m + ε_P
* D   = −(ρ̇ + c·ḋt_r − c·ḋt_SV) / λ_s + ε_D
* ADR = −(ρ + c·dt_r + ISB_sys − c·dt_SV,s − I_s + T + λ_s·N) / λ_s − m_Φ + ε_Φ   (NovAtel's sign: ADR = −phase)

ρ is the exact light-time range with Earth rotation (``gnss.ephemeris.light_time_geometry``;
GLONASS ``gnss.glonass.light_time_geometry``, the RK4 orbit of its broadcast rows, selected by
the time tag as a receiver does); dt_SV,s includes the relativistic term and the group delay of
signal s exactly as ``gnss.group_delay.group_delay_s`` defines it (GPS (f1/f)²·T_GD, Galileo
BGD, BeiDou TGD1/TGD2; GLONASS none); ISB_sys the receiver's inter-system bias (GPS 0); I is
Klobuchar (IS-GPS-200 Figure 20-4) scaled by (f_L1/f_s)² with each signal's carrier (GLONASS:
its FDMA channel), T Saastamoinen with the same mapping the SPP uses; m a first-order
Gauss–Markov multipath of σ_m / sin(el); m_Φ the carrier multipath of one reflector (mm level,
< λ/4, :func:`_phase_multipath_cycles`); ε white noise of σ / sin(el); with an ``atmosphere``
(``simulate/atmosphere.py``) I and T also carry the scenario's spatial structure, the same for
every receiver, so that rover and base differ by what their separation implies. N is an integer
per signal and tracking arc (λ_s per signal, per FDMA channel for GLONASS); injected slips
(:class:`Slip`, :class:`RandomSlips`) change it by whole or half cycles, restart the lock time and
clear the parity-known flag of a half-cycle slip until the receiver adds the half cycle (status
bits 11 and 28, ``parity_known``/``half_cycle_added`` columns). The receiver clock is
bias + drift driven by white noise (two-state model with ``h0``/``h-2``-style σ's), optionally
kept within ±0.5 ms by 1 ms steps as receivers without clock steering do. Visibility: elevation
mask, azimuth/elevation masks, urban-canyon windows that keep only the ``max_sats`` highest
satellites and/or those above a canyon elevation mask, and full outages. A satellite that
reappears gets a new ambiguity and its lock time restarts.

A GPS-only call draws the same random numbers in the same order as before the other systems
were added, so GPS-only scenarios reproduce bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from insgnss_cli.decode.channel_status import encode_channel_status
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss import glonass
from insgnss_cli.gnss.ephemeris import (
    C_LIGHT,
    KEPLER_CONSTANTS,
    group_delay_s,
    is_beidou_geo,
    light_time_geometry,
    select_ephemeris,
)
from insgnss_cli.gnss.signals import DEFAULT_SIGNAL, carrier_frequency_hz
from insgnss_cli.nav import earth
from insgnss_cli.schema import SYSTEMS
from insgnss_cli.simulate.atmosphere import Atmosphere
from insgnss_cli.simulate.carrier import (
    SLIP_COLUMNS,
    RandomSlips,
    Slip,
    ambiguities,
    arc_ids,
    draw_random_slips,
    inject_slip,
    lock_times,
    phase_multipath_cycles,
)

F_L1 = carrier_frequency_hz(SYSTEMS["GPS"], b"C1C")


@dataclass(frozen=True)
class ClockModel:
    """Receiver clock (SI: m and m/s of c·dt)."""

    bias0_m: float = 30000.0
    drift0_m_s: float = 30.0
    bias_noise_m_rt_s: float = 0.1  # white frequency noise → random walk of the bias
    drift_noise_m_s_rt_s: float = 0.01  # random walk of the drift
    ms_steps: bool = False  # keep |dt_r| < 0.5 ms with 1 ms steps


@dataclass(frozen=True)
class ErrorModel:
    """Observation errors; all σ's at zenith (divided by sin(el))."""

    iono: bool = True
    tropo: bool = True
    psr_sigma_m: float = 0.5
    doppler_sigma_m_s: float = 0.03
    adr_sigma_cycles: float = 0.01
    multipath_sigma_m: float = 0.5
    multipath_tau_s: float = 15.0
    phase_multipath_alpha: float = 0.0  # reflected/direct amplitude at zenith (÷ sin el, ≤ 0.9); 0 = none
    reflector_height_m: float = 1.5
    cn0_zenith_dbhz: float = 50.0
    cn0_horizon_dbhz: float = 36.0
    cn0_sigma_dbhz: float = 1.0

    @classmethod
    def error_free(cls) -> ErrorModel:
        return cls(iono=False, tropo=False, psr_sigma_m=0.0, doppler_sigma_m_s=0.0, adr_sigma_cycles=0.0,
                   multipath_sigma_m=0.0, cn0_sigma_dbhz=0.0)


@dataclass(frozen=True)
class Visibility:
    """What the antenna can see: masks, urban canyons, outages (times in GPS seconds)."""

    mask_rad: float = np.deg2rad(10.0)
    azimuth_masks: tuple[tuple[float, float, float], ...] = ()  # (az_from, az_to, el_max) rad
    canyons: tuple[tuple[float, float, int], ...] = ()  # (t_start, t_end, max_sats)
    canyon_masks: tuple[tuple[float, float, float], ...] = ()  # (t_start, t_end, elevation mask rad)
    outages: tuple[tuple[float, float], ...] = ()  # (t_start, t_end)


@dataclass
class SimulatedGnss:
    """Observation columns (``gnss/obs`` names) and the truth behind them."""

    obs: dict[str, np.ndarray]
    epochs: dict[str, np.ndarray]  # t (time tags), offset, count
    clock_bias_m: np.ndarray  # per epoch, truth
    clock_drift_m_s: np.ndarray
    t_true: np.ndarray
    extras: dict[str, np.ndarray] = field(default_factory=dict)  # per obs row: el, az, iono_m, tropo_m, multipath_m
    # slips present in the data (SLIP_COLUMNS: time tag of the slip epoch, the size in cycles of L,
    # half_cycle, time tag from which the receiver added the half cycle); requested slips not injected
    slips: dict[str, np.ndarray] = field(default_factory=dict)
    slips_not_injected: list[Slip] = field(default_factory=list)


def simulate_clock(t: np.ndarray, model: ClockModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """c·dt_r and c·ḋt_r at the epochs t: exact discretization of the two-state random walk."""
    n = len(t)
    bias, drift = np.empty(n), np.empty(n)
    b, d = model.bias0_m, model.drift0_m_s
    dts = np.diff(t, prepend=t[:1])
    wb = rng.standard_normal(n)
    wd = rng.standard_normal(n)
    for k in range(n):
        dt = dts[k]
        if dt > 0:
            # Qd of [bias, drift] for white drift noise q_d and white bias noise q_b (Brown & Hwang §9.3)
            qb, qd = model.bias_noise_m_rt_s**2, model.drift_noise_m_s_rt_s**2
            q11, q12, q22 = qb * dt + qd * dt**3 / 3.0, qd * dt**2 / 2.0, qd * dt
            l11 = np.sqrt(q11)
            l21 = q12 / l11 if l11 > 0 else 0.0
            l22 = np.sqrt(max(q22 - l21**2, 0.0))
            b, d = b + d * dt + l11 * wb[k], d + l21 * wb[k] + l22 * wd[k]
        if model.ms_steps and abs(b) > 0.5e-3 * C_LIGHT:
            b -= np.sign(b) * 1e-3 * C_LIGHT
        bias[k], drift[k] = b, d
    return bias, drift


def _visible(t: np.ndarray, el: np.ndarray, az: np.ndarray, ep: np.ndarray, vis: Visibility) -> np.ndarray:
    keep = el >= vis.mask_rad
    for a0, a1, el_max in vis.azimuth_masks:
        inside = (az - a0) % (2 * np.pi) <= (a1 - a0) % (2 * np.pi)
        keep &= ~(inside & (el < el_max))
    for t0, t1 in vis.outages:
        keep &= ~((t >= t0) & (t < t1))
    for t0, t1, mask in vis.canyon_masks:
        keep &= ~((t >= t0) & (t < t1) & (el < mask))
    for t0, t1, max_sats in vis.canyons:
        window = (t >= t0) & (t < t1) & keep
        for e in np.unique(ep[window]):
            rows = np.flatnonzero(window & (ep == e))
            keep[rows[np.argsort(-el[rows])[max_sats:]]] = False
    return keep


def _gauss_markov_rows(sat_key: np.ndarray, t: np.ndarray, sigma: np.ndarray, tau: float,
                       rng: np.random.Generator) -> np.ndarray:
    """Per-satellite first-order Gauss–Markov sequence (stationary σ per row), rows time-ordered."""
    out = np.zeros(len(t))
    if tau <= 0 or not np.any(sigma > 0):
        return out
    w = rng.standard_normal(len(t))
    for key in np.unique(sat_key):
        rows = np.flatnonzero(sat_key == key)
        x = 0.0
        for j, r in enumerate(rows):
            phi = np.exp(-(t[r] - t[rows[j - 1]]) / tau) if j else 0.0
            x = phi * x + np.sqrt(1.0 - phi**2) * w[r]
            out[r] = sigma[r] * x
    return out


Signals = tuple[bytes, ...] | Mapping[int, tuple[bytes, ...]]  # see signals_by_system


def signals_by_system(signals, systems) -> dict[int, tuple[bytes, ...]]:
    """Per-system signal lists: a plain tuple names the GPS (and QZSS) signals, the other systems
    get their :data:`~insgnss_cli.gnss.signals.DEFAULT_SIGNAL`; a mapping is by system code
    (systems missing from it get their default signal)."""
    if isinstance(signals, Mapping):
        given = {int(k): tuple(v) for k, v in signals.items()}
    else:
        given = {SYSTEMS["GPS"]: tuple(signals), SYSTEMS["QZSS"]: tuple(signals)}
    return {int(s): given.get(int(s), (DEFAULT_SIGNAL.get(int(s), b"C1C"),)) for s in systems}


def simulate_observations(
    eph: Mapping[str, np.ndarray],
    t_tag: np.ndarray,
    antenna_at: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    rng: np.random.Generator,
    errors: ErrorModel = ErrorModel(),
    clock: ClockModel = ClockModel(),
    visibility: Visibility = Visibility(),
    signals: Signals = (b"C1C",),
    iono_alpha: np.ndarray | None = None,
    iono_beta: np.ndarray | None = None,
    glonass_eph: Mapping[str, np.ndarray] | None = None,
    isb_m: Mapping[int, float] | None = None,
    **extra,
) -> SimulatedGnss:
    """Observations at receiver time tags ``t_tag``: simulates the receiver clock, then
    :func:`observations` at the true reception times ``t = t_tag − dt_r`` (``extra``: its
    atmosphere, slips, random_slips, aux_rng arguments).

    ``antenna_at(t) -> (r_e (E,3), v_e (E,3))`` gives the true antenna position and velocity at
    true GPS times ``t``.
    """
    t_tag = np.asarray(t_tag, dtype=float)
    bias, drift = simulate_clock(t_tag, clock, rng)
    t_true = t_tag - bias / C_LIGHT
    r_rx, v_rx = antenna_at(t_true)
    return observations(eph, t_true, r_rx, v_rx, bias, drift, rng, errors, visibility, signals, iono_alpha,
                        iono_beta, t_tag=t_tag, glonass_eph=glonass_eph, isb_m=isb_m, **extra)


def observations(
    eph: Mapping[str, np.ndarray] | None,
    t_true: np.ndarray,
    r_rx: np.ndarray,
    v_rx: np.ndarray,
    clock_bias_m: np.ndarray,
    clock_drift_m_s: np.ndarray,
    rng: np.random.Generator | None = None,
    errors: ErrorModel | None = None,
    visibility: Visibility = Visibility(),
    signals: Signals = (b"C1C",),
    iono_alpha: np.ndarray | None = None,
    iono_beta: np.ndarray | None = None,
    dt_doppler_s: float = 0.05,
    t_tag: np.ndarray | None = None,
    glonass_eph: Mapping[str, np.ndarray] | None = None,
    isb_m: Mapping[int, float] | None = None,
    atmosphere: Atmosphere | None = None,
    slips: Sequence[Slip] = (),
    random_slips: RandomSlips = RandomSlips(),
    aux_rng: np.random.Generator | None = None,
) -> SimulatedGnss:
    """Observations of every satellite of ``eph`` (Keplerian systems) and ``glonass_eph`` for a
    receiver at r_rx/v_rx (E, 3) at true GPS times ``t_true`` with clock c·dt_r =
    ``clock_bias_m``, c·ḋt_r = ``clock_drift_m_s``.

    ``signals``: see :func:`signals_by_system`; ``isb_m``: the receiver's inter-system bias per
    system code (m, added to that system's code and phase; GPS is the reference, 0).
    Error-free by default (``errors=None``); time tags default to t_true + dt_r.
    ``atmosphere``: the scenario's spatial iono/tropo structure added to Klobuchar/Saastamoinen
    (``simulate/atmosphere.py``); ``slips``/``random_slips``: cycle slips to inject; ``aux_rng``
    draws what the former model did not have (phase multipath, random slips), so that ``rng``'s
    draws, and without them the data, are unchanged.
    """
    aux_rng = aux_rng if aux_rng is not None else np.random.default_rng(7202)
    rng = rng if rng is not None else np.random.default_rng(0)
    errors = errors if errors is not None else ErrorModel.error_free()
    t_true = np.asarray(t_true, dtype=float)
    bias, drift = np.asarray(clock_bias_m, dtype=float), np.asarray(clock_drift_m_s, dtype=float)
    t_tag = t_true + bias / C_LIGHT if t_tag is None else np.asarray(t_tag, dtype=float)
    r_rx, v_rx = np.asarray(r_rx, dtype=float), np.asarray(v_rx, dtype=float)
    n_ep = len(t_true)
    has_kep = eph is not None and len(eph["prn"]) > 0
    has_glo = glonass_eph is not None and len(glonass_eph["prn"]) > 0
    if not has_glo:  # exactly the former single-table path (same dtypes, same draws)
        sats = np.unique(np.stack((np.asarray(eph["system"]), np.asarray(eph["prn"])), axis=1), axis=0)
    else:
        g_prn = np.asarray(glonass_eph["prn"]).astype(np.int64)
        parts = [np.stack((np.full(len(g_prn), SYSTEMS["GLONASS"]), g_prn), axis=1)]
        if has_kep:
            parts.append(np.stack((np.asarray(eph["system"]), np.asarray(eph["prn"])), axis=1).astype(np.int64))
        sats = np.unique(np.concatenate(parts), axis=0)
    ep = np.repeat(np.arange(n_ep), len(sats))
    system, prn = np.tile(sats[:, 0], n_ep), np.tile(sats[:, 1], n_ep)
    is_glo = system == SYSTEMS["GLONASS"]
    idx = np.full(len(ep), -1, dtype=np.int64)
    found = np.zeros(len(ep), dtype=bool)
    if has_kep:
        k = np.flatnonzero(~is_glo)
        idx[k], found[k] = select_ephemeris(eph, system[k], prn[k], t_true[ep[k]], margin_s=np.inf)
    if has_glo:
        # selected by the receiver time tag, as a receiver (and the SPP) does: at a t_b midpoint
        # the row changes at the same epoch for both
        k = np.flatnonzero(is_glo)
        idx[k], found[k] = glonass.select_glonass(glonass_eph, prn[k], t_tag[ep[k]], margin_s=np.inf)
    ep, system, prn, idx, is_glo = ep[found], system[found], prn[found], idx[found], is_glo[found]
    kep_rows, glo_rows = np.flatnonzero(~is_glo), np.flatnonzero(is_glo)
    glo_freq = np.zeros(len(ep), dtype=np.int64)
    if has_glo:
        glo_freq[glo_rows] = np.asarray(glonass_eph["glo_freq"]).astype(np.int64)[idx[glo_rows]]

    def geometry(dt: float):
        """(ρ, c·dt_SV with each system's default-signal group delay, r_sat_e) and the step."""
        step = (t_true[ep] + dt) - t_true[ep]  # the step actually represented in float64
        if not len(glo_rows):
            g = light_time_geometry(eph, idx, t_true[ep] + step, r_rx[ep] + v_rx[ep] * step[:, None])
            return (g.rho, g.clock_bias_s, g.r_sat_e), step
        rho, clk, r_sat = np.empty(len(ep)), np.empty(len(ep)), np.empty((len(ep), 3))
        for rows, mod in ((kep_rows, None), (glo_rows, glonass)):
            if not len(rows):
                continue
            t_q, r_q = t_true[ep[rows]] + step[rows], r_rx[ep[rows]] + v_rx[ep[rows]] * step[rows, None]
            if mod is None:
                g = light_time_geometry(eph, idx[rows], t_q, r_q)
            else:
                g = glonass.light_time_geometry(glonass_eph, idx[rows], t_q, r_q)
            rho[rows], clk[rows], r_sat[rows] = g.rho, g.clock_bias_s, g.r_sat_e
        return (rho, clk, r_sat), step

    (rho0, clk0, r_sat0), _ = geometry(0.0)
    lat, lon, h = earth.ecef_to_geodetic(r_rx)
    el, az = corr.elevation_azimuth(r_rx[ep], r_sat0)
    keep = _visible(t_true[ep], el, az, ep, visibility)
    ((rho_p, clk_p, _), s_plus), ((rho_m, clk_m, _), s_minus) = geometry(dt_doppler_s), geometry(-dt_doppler_s)
    # ρ̇ − c·ḋt_SV by a central difference of the exact light-time solution
    rate = ((rho_p - C_LIGHT * clk_p) - (rho_m - C_LIGHT * clk_m)) / (s_plus - s_minus)

    sin_el = np.sin(np.maximum(el, np.deg2rad(1.0)))
    iono_l1 = corr.klobuchar_delay(lat[ep], lon[ep], el, az, t_true[ep], iono_alpha, iono_beta) if errors.iono \
        else np.zeros(len(ep))  # fmt: skip
    tropo = corr.tropo_delay(lat[ep], h[ep], el) if errors.tropo else np.zeros(len(ep))
    if atmosphere is not None:
        if errors.iono:
            iono_l1 = iono_l1 + atmosphere.iono_l1_m(lat[ep], lon[ep], el, az, t_true[ep])
        if errors.tropo:
            tropo = tropo + atmosphere.tropo_m(lat[ep], lon[ep], el, t_true[ep])
    sat_key = system.astype(np.int64) * 1000 + prn
    mp = _gauss_markov_rows(sat_key, t_true[ep], errors.multipath_sigma_m / sin_el, errors.multipath_tau_s, rng)
    isb = np.zeros(len(ep))
    for sysc, value in (isb_m or {}).items():
        isb[system == int(sysc)] = float(value)
    # group delay of each system's default signal (in clk0), to swap for the signal's own below
    gd_default = np.zeros(len(ep))
    if len(kep_rows):
        gd_default[kep_rows] = group_delay_s(_eph_rows(eph, idx[kep_rows]), system[kep_rows])

    rows = {k: [] for k in ("epoch", "t", "system", "prn", "glo_freq", "signal", "psr", "psr_std", "doppler", "adr",
                            "adr_std", "cn0", "locktime", "status")}  # fmt: skip
    lock = lock_times(sat_key, ep, keep, t_true[ep])
    arc = arc_ids(sat_key, ep, keep)
    mp_phase0 = aux_rng.uniform(0.0, 2.0 * np.pi, len(sats)) if errors.phase_multipath_alpha > 0 else None
    applied: list[dict] = []
    wanted = sorted(slips, key=lambda s: s.t_tag)
    injected: set[int] = set()
    present = [int(x) for x in np.unique(system)]
    for sysc, sigs in signals_by_system(signals, present).items():
        in_sys = system == sysc
        everything = bool(in_sys.all())
        for sig in sigs:
            sel = slice(None) if everything else np.flatnonzero(in_sys)
            freq = _frequencies(sysc, sig, glo_freq[sel])
            lam = C_LIGHT / freq
            iono = iono_l1[sel] * (F_L1 / freq) ** 2
            n_amb = ambiguities(sat_key[sel], ep[sel], keep[sel], rng)
            s_el, m = sin_el[sel], len(ep[sel])
            gd = gd_default[sel] - group_delay_s(_eph_rows(eph, idx[sel]), sysc, sig) if sysc in KEPLER_CONSTANTS \
                else 0.0  # fmt: skip
            base = rho0[sel] + bias[ep[sel]] + isb[sel] - C_LIGHT * (clk0[sel] + gd)
            psr = base + iono + tropo[sel] + mp[sel] + errors.psr_sigma_m / s_el * rng.standard_normal(m)
            dop = -(rate[sel] + drift[ep[sel]]) / lam + errors.doppler_sigma_m_s / s_el / lam * rng.standard_normal(m)
            adr = -(base - iono + tropo[sel]) / lam - n_amb + errors.adr_sigma_cycles / s_el * rng.standard_normal(m)
            if mp_phase0 is not None:  # L + m_Φ, ADR − m_Φ
                sat_index = np.searchsorted(sats[:, 0] * 1000 + sats[:, 1], sat_key[sel])
                adr = adr - phase_multipath_cycles(s_el, lam, mp_phase0[sat_index], errors.phase_multipath_alpha,
                                                   errors.reflector_height_m)
            lock_s = np.array(lock[sel], dtype=float)
            parity = np.ones(m, dtype=bool)
            half_added = np.zeros(m, dtype=bool)
            todo = [(i, s) for i, s in enumerate(wanted) if s.system == sysc and s.signal == sig]
            todo += [(-1, s) for s in draw_random_slips(random_slips, sysc, sig, prn[sel], arc[sel], keep[sel],
                                                   t_tag[ep[sel]], aux_rng)]
            for i, slip in sorted(todo, key=lambda x: x[1].t_tag):
                done = inject_slip(slip, prn[sel], arc[sel], keep[sel], t_tag[ep[sel]], t_true[ep[sel]], adr, lock_s,
                               parity, half_added)
                if done is not None:
                    applied.append(done)
                    injected.add(i)
            cn0 = errors.cn0_horizon_dbhz + (errors.cn0_zenith_dbhz - errors.cn0_horizon_dbhz) * s_el
            cn0 = cn0 + errors.cn0_sigma_dbhz * rng.standard_normal(m)
            status = _status(system[sel], prn[sel], sig)
            status = np.where(parity, status, status & ~np.uint32(1 << 11))  # parity known (bit 11)
            status = np.where(half_added, status | np.uint32(1 << 28), status).astype(np.uint32)  # half cycle added
            kp = keep[sel]
            for name, val in (("epoch", ep[sel]), ("t", t_tag[ep[sel]]), ("system", system[sel]), ("prn", prn[sel]),
                              ("glo_freq", glo_freq[sel]), ("signal", np.full(m, sig, dtype="S8")), ("psr", psr),
                              ("psr_std", np.maximum(errors.psr_sigma_m, 0.02) / s_el), ("doppler", dop),
                              ("adr", adr), ("adr_std", np.full(m, max(errors.adr_sigma_cycles, 0.002))),
                              ("cn0", cn0), ("locktime", lock_s), ("status", status), ("parity_known", parity),
                              ("half_cycle_added", half_added), ("el", el[sel]),
                              ("az", az[sel]), ("iono_m", iono), ("tropo_m", tropo[sel]),
                              ("multipath_m", mp[sel])):  # fmt: skip
                rows.setdefault(name, []).append(np.broadcast_to(val, (m,))[kp])
    cols = {k: np.concatenate(v) for k, v in rows.items()}
    cols["glo_freq"] = cols["glo_freq"].astype(np.int8)
    order = np.lexsort((cols["prn"], cols["system"], cols["epoch"]))  # epoch-major, like RANGE
    cols = {k: v[order] for k, v in cols.items()}
    extras = {k: cols.pop(k) for k in ("el", "az", "iono_m", "tropo_m", "multipath_m")}
    counts = np.bincount(cols["epoch"], minlength=n_ep)
    epochs = {"t": t_tag, "offset": np.concatenate(([0], np.cumsum(counts)[:-1])), "count": counts}
    slip_cols = {k: np.array([a[k] for a in applied]) for k in SLIP_COLUMNS} if applied else \
        {k: np.zeros(0) for k in SLIP_COLUMNS}  # fmt: skip
    if applied:
        order = np.lexsort((slip_cols["prn"], slip_cols["system"], slip_cols["t"]))
        slip_cols = {k: v[order] for k, v in slip_cols.items()}
    slip_cols["signal"] = slip_cols["signal"].astype("S8")
    missed = [s for i, s in enumerate(wanted) if i not in injected]
    return SimulatedGnss(cols, epochs, bias, drift, t_true, extras, slip_cols, missed)


def _eph_rows(eph: Mapping[str, np.ndarray] | None, idx: np.ndarray) -> dict[str, np.ndarray]:
    """The group-delay columns of ephemeris rows ``idx`` (``group_delay.group_delay_s`` input)."""
    out = {"tgd": np.asarray(eph["tgd"], dtype=float)[idx]}
    for k in ("tgd2", "nav_source"):
        if k in eph:
            out[k] = np.asarray(eph[k], dtype=float)[idx]
    return out


def _frequencies(system: int, signal: bytes, glo_freq: np.ndarray) -> float | np.ndarray:
    """Carrier frequency of ``signal``: one value, or per row for the GLONASS FDMA bands."""
    if system == SYSTEMS["GLONASS"]:
        return np.array([carrier_frequency_hz(system, signal, int(k)) for k in glo_freq])
    return carrier_frequency_hz(system, signal)


def _status(system: np.ndarray, prn: np.ndarray, signal: bytes) -> np.ndarray:
    """RANGE channel status words; BeiDou GEO signals are the D2 variants (NovAtel signal types 4–6)."""
    status = encode_channel_status(system, signal, phase_lock=True, code_lock=True, parity_known=True)
    geo = is_beidou_geo(system, prn)
    if geo.any():
        d2 = encode_channel_status(system[geo], signal, True, True, True)
        sig_type = (d2 >> np.uint32(21)) & np.uint32(31)
        d2 = (d2 & ~np.uint32(31 << 21)) | ((sig_type + np.uint32(4)) << np.uint32(21))  # B1I/B2I/B3I D1 → D2
        status = status.copy()
        status[geo] = d2
    return status


