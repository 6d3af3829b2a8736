"""The RTK/PPK epoch loop: base matching, slips, the float EKF, ambiguity resolution, output.

For every rover epoch: the base epoch nearest in time within ``max_age_s`` (tags a few ms apart
are matched; each receiver is modelled at its own tag, see ``observations``), satellites above the
mask with code and phase at both receivers, slips of either receiver reset their ambiguities,
the float update on DD phase and code, then AR (``resolve``) and, with fix-and-hold, the fixed
DD ambiguities fed back as pseudo-measurements of σ ``hold_sigma_cycles``. A validated fix whose
position σ (3D) stays above ``fix_max_sigma_m`` (a partial set that fixes too little) is output
as float, though held. Baselines longer than ``iono_estimate_above_m`` get one single-differenced
slant ionosphere state per satellite (random walk growing with the baseline; −μI on the phase,
+μI on the code, μ = (f_0/f)²), shorter ones leave it to cancel. Without a base within
the age limit the epoch takes the rover's SPP (status 5, counted); with a base but no usable phase
DD, the code-DD solution (status 4, DGPS). Status codes are RTKLIB's Q: 1 fixed, 2 float,
4 DGPS, 5 single.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from insgnss_cli.errors import InputError
from insgnss_cli.gnss.rtk import arcs
from insgnss_cli.gnss.rtk import dd as ddm
from insgnss_cli.gnss.rtk.filter import RtkFilter
from insgnss_cli.gnss.rtk.observations import N_SLOTS
from insgnss_cli.gnss.rtk.resolve import ArSettings, resolve
from insgnss_cli.gnss.rtk.slips import SlipThresholds
from insgnss_cli.gnss.spp import SppConfig, has_fix, spp_batch
from insgnss_cli.nav import earth
from insgnss_cli.schema import SYSTEMS

Q_FIX, Q_FLOAT, Q_DGPS, Q_SINGLE = 1, 2, 4, 5
BASE_CHECK_EPOCHS = 60
MAX_VELOCITY_GAP_S = 5.0  # the kinematic prediction extrapolates the last two positions up to this far


@dataclass(frozen=True)
class RtkSettings:
    """Engine settings in SI (``config.RtkCfg.settings()`` makes them from the rtk: section)."""

    mode: str = "kinematic"
    frequencies: str = "l1+l2+l5"
    systems: tuple[int, ...] = (SYSTEMS["GPS"], SYSTEMS["GALILEO"], SYSTEMS["BEIDOU"], SYSTEMS["QZSS"])
    elevation_mask_rad: float = float(np.deg2rad(10.0))
    ar_elevation_mask_rad: float = float(np.deg2rad(15.0))
    max_age_s: float = 30.0
    sigma_phase_m: float = 0.003
    sigma_phase_el_m: float = 0.003
    sigma_phase_baseline_m_per_10km: float = 0.005
    code_phase_ratio: float = 100.0
    sigma_amb0_cycles: float = 30.0
    q_amb_cycles_rt_s: float = 1e-4
    q_pos_m_rt_s: float = 10.0
    sigma_pos0_m: float = 30.0
    reject_sigma: float = 30.0
    max_gap_s: float = 120.0
    fix_and_hold: bool = True
    hold_sigma_cycles: float = 0.03
    fix_max_sigma_m: float = 0.05
    iono_estimate_above_m: float | None = 5000.0
    iono_sigma_m_per_10km: float = 0.03
    iono_noise_m_rt_s_per_10km: float = 2e-4
    ar: ArSettings = field(default_factory=ArSettings)
    slips: SlipThresholds = field(default_factory=SlipThresholds)
    base_check_m: float | None = 30.0


@dataclass
class RtkResult:
    columns: dict[str, np.ndarray]  # the /gnss/rtk group
    r_e: np.ndarray  # (E, 3) output positions
    r_float_e: np.ndarray  # (E, 3) float solution of every epoch (NaN without one)
    P_float_e: np.ndarray  # (E, 3, 3)
    P_e: np.ndarray  # (E, 3, 3) covariance of the output position
    slips: dict[str, int]
    warnings: list[str]
    counts: dict[str, int]
    resets: np.ndarray  # (E, S, F) bool: ambiguity (re)initialised at this rover epoch (new arc, slip, gate)
    sats: np.ndarray  # (S,) satellite keys system * 1000 + prn of the resets' axis 1
    used: np.ndarray  # (E, S, F) bool: phase of both receivers used at this rover epoch


def _velocity(x_hist: list[tuple[float, np.ndarray]], dt_next: float) -> np.ndarray | None:
    """Velocity of the last two filter positions, for the kinematic prediction over dt_next; None
    when they are missing or farther apart than MAX_VELOCITY_GAP_S (or the next step is)."""
    if len(x_hist) < 2:
        return None
    (t0, r0), (t1, r1) = x_hist
    if not 0 < t1 - t0 <= MAX_VELOCITY_GAP_S or dt_next > MAX_VELOCITY_GAP_S:
        return None
    return (r1 - r0) / (t1 - t0)


def _spp_at(obs: Mapping[str, np.ndarray], t: np.ndarray, pick: np.ndarray, eph, glo_eph, alpha, beta):
    """SPP of the epochs ``pick`` only (their rows of ``obs``), in the order of ``pick``."""
    ep = np.asarray(obs["epoch"], dtype=np.int64)
    new_index = np.full(len(t), -1)
    new_index[pick] = np.arange(len(pick))
    rows = new_index[ep] >= 0
    sub = {k: np.asarray(v)[rows] for k, v in obs.items()}
    sub["epoch"] = new_index[ep[rows]]
    return spp_batch(sub, {"t": t[pick]}, eph, alpha, beta, SppConfig(), glo_eph)


class _RoverSpp:
    """The rover's SPP where the engine needs it (its first position, epochs without a base),
    computed in blocks of ``block`` epochs on first use: most epochs never need one."""

    def __init__(self, obs, t, eph, glo_eph, alpha, beta, block: int = 60):
        self.args = (obs, t, eph, glo_eph, alpha, beta)
        self.block = block
        self.r_e = np.full((len(t), 3), np.nan)
        self.cov = np.full((len(t), 3, 3), np.nan)
        self.n_used = np.zeros(len(t), dtype=np.int64)
        self.done = np.zeros(len(t), bool)

    def at(self, k: int) -> tuple[np.ndarray, np.ndarray, int] | None:
        """(r_e, covariance, satellites used) of epoch k, None without a fix."""
        if not self.done[k]:
            pick = np.arange(k, min(k + self.block, len(self.done)))
            pick = pick[~self.done[pick]]
            res = _spp_at(*self.args[:2], pick, *self.args[2:])
            ok = has_fix(res.columns["status"])
            self.r_e[pick[ok]], self.cov[pick[ok]] = res.r_e[ok], res.cov_e[ok, :3, :3]
            self.n_used[pick] = res.columns["n_used"]
            self.done[pick] = True
        if not np.all(np.isfinite(self.r_e[k])):
            return None
        return self.r_e[k], self.cov[k], int(self.n_used[k])


def check_base_position(base_obs, base_epochs, eph, glo_eph, r_base: np.ndarray, limit_m: float | None,
                         alpha, beta) -> None:
    """Refuse a base position far from the base's own SPP (a wrong --base-position or header)."""
    if limit_m is None:
        return
    # at most BASE_CHECK_EPOCHS epochs spread over the run: a median of SPP fixes needs no more
    t_b = np.asarray(base_epochs["t"], dtype=float)
    pick = np.unique(np.linspace(0, len(t_b) - 1, min(len(t_b), BASE_CHECK_EPOCHS)).round().astype(np.int64))
    spp = _spp_at(base_obs, t_b, pick, eph, glo_eph, alpha, beta)
    ok = has_fix(spp.columns["status"])
    if not ok.any():
        return
    d = np.linalg.norm(np.median(spp.r_e[ok], axis=0) - r_base)
    if d > limit_m:
        raise InputError(f"the base position is {d:.1f} m from the base's own single-point solution (median of "
                         f"{int(ok.sum())} epochs): wrong base position? (limit rtk.base_check_m = {limit_m:g} m)",
                         "base/position")


def run_rtk(*args, **kwargs) -> RtkResult:
    """RTK/PPK solution of every rover epoch (:func:`_run_rtk`), with BLAS on one thread: the
    matrices are small (≤ ~100 rows), where a multi-threaded BLAS spends more on waking its threads
    than on the products (5× slower on the 2-core test machine)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _run_rtk(*args, **kwargs)


def _run_rtk(rover_obs: Mapping[str, np.ndarray], rover_epochs: Mapping[str, np.ndarray],
            base_obs: Mapping[str, np.ndarray], base_epochs: Mapping[str, np.ndarray], r_base_e: np.ndarray,
            eph: Mapping[str, np.ndarray] | None, glo_eph: Mapping[str, np.ndarray] | None = None,
            settings: RtkSettings | None = None, iono_alpha=None, iono_beta=None) -> RtkResult:
    """RTK/PPK solution of every rover epoch (see the module docstring)."""
    cfg = settings or RtkSettings()
    r_base = np.asarray(r_base_e, dtype=float).reshape(3)
    t_r = np.asarray(rover_epochs["t"], dtype=float)
    t_b = np.asarray(base_epochs["t"], dtype=float)
    if np.any(arcs.match_base(t_r, t_b, cfg.max_age_s)[0] >= 0):  # else prepare says so
        check_base_position(base_obs, base_epochs, eph, glo_eph, r_base, cfg.base_check_m, iono_alpha, iono_beta)
    inp = arcs.prepare(rover_obs, rover_epochs, base_obs, base_epochs, r_base, eph, glo_eph, cfg)
    warnings = inp.warnings
    plan, rov, zb, lam, omega, slots = inp.plan, inp.rov, inp.zb, inp.lam, inp.omega, inp.slots
    bidx, age, slip_counts = inp.bidx, inp.age, inp.slip_counts
    spp = _RoverSpp(rover_obs, t_r, eph, glo_eph, iono_alpha, iono_beta)
    x_hist: list[tuple[float, np.ndarray]] = []  # the last two filter positions: the kinematic prediction
    n_e, n_s = len(t_r), len(plan.sats)
    kf = RtkFilter(n_s, N_SLOTS)
    out_r = np.full((n_e, 3), np.nan)
    out_P = np.full((n_e, 3, 3), np.nan)
    flt_r = np.full((n_e, 3), np.nan)
    flt_P = np.full((n_e, 3, 3), np.nan)
    status = np.full(n_e, 0, dtype=np.uint8)
    ns = np.zeros(n_e, dtype=np.uint8)
    ratio_out = np.zeros(n_e, dtype=np.float32)
    t_prev = None
    book = arcs.Arcs(inp, cfg.max_gap_s)
    iono_scale = inp.iono_scale
    iono_on = False
    n_imprecise = 0
    resets = np.zeros((n_e, n_s, N_SLOTS), bool)
    used = np.zeros((n_e, n_s, N_SLOTS), bool)
    n_too_old = n_no_data = n_code_outliers = 0
    for k in range(n_e):
        b = int(bidx[k])
        if b < 0 or not kf.pos_init:
            fix = spp.at(k)
            if b < 0 or fix is None:
                n_too_old += b < 0
                n_no_data += b >= 0
                if fix is not None:
                    out_r[k], out_P[k], ns[k] = fix
                    status[k] = Q_SINGLE
                continue
        # --- time update ---
        if not kf.pos_init:
            kf.init_position(fix[0], cfg.sigma_pos0_m)
            iono_on = cfg.iono_estimate_above_m is not None and \
                float(np.linalg.norm(kf.x[:3] - r_base)) > cfg.iono_estimate_above_m
        else:
            per_10km = float(np.linalg.norm(kf.x[:3] - r_base)) / 1e4
            q_iono = cfg.iono_noise_m_rt_s_per_10km * per_10km
            if cfg.mode == "kinematic":
                kf.predict(t_r[k] - t_prev, _velocity(x_hist, t_r[k] - t_prev), cfg.q_pos_m_rt_s,
                           cfg.q_amb_cycles_rt_s, q_iono)
            else:
                kf.predict(t_r[k] - t_prev, None, 0.0, cfg.q_amb_cycles_rt_s, q_iono)
        t_prev = t_r[k]
        # --- usable satellites and slips ---
        el = zb.el[b]
        code_ok, phase_ok = arcs.usable(inp, k, b, cfg.elevation_mask_rad)
        idx_all = kf.amb(*np.nonzero(np.ones((n_s, N_SLOTS), bool)))
        new, gone = book.step(k, b, t_r[k], phase_ok, kf.active[idx_all].reshape(n_s, N_SLOTS))
        if gone.any():
            kf.drop(kf.amb(*np.nonzero(gone)))
        # rover residuals at the prior position: the SD phase - SD code gives the new ambiguities
        zr = ddm.zero_diff(rov.sat_r[k], rov.cdt[k], omega, kf.x[:3], rov.psr[k], rov.phase[k], lam)
        sd_code0 = zr.code - zb.code[b]
        sd_phase0 = zr.phase - zb.phase[b]
        resets[k] = new
        used[k] = phase_ok
        if new.any():
            s_i, f_i = np.nonzero(new)
            kf.reset_amb(kf.amb(s_i, f_i), (sd_phase0[s_i, f_i] - sd_code0[s_i, f_i]) / lam[s_i, f_i],
                         cfg.sigma_amb0_cycles)
        baseline_m = float(np.linalg.norm(kf.x[:3] - r_base))
        var_sd = 2.0 * ddm.sd_variance(el, cfg.sigma_phase_m, cfg.sigma_phase_el_m,
                                       cfg.sigma_phase_baseline_m_per_10km * baseline_m / 1e4)
        iono_sats = np.flatnonzero(code_ok.any(axis=1)) if iono_on else np.zeros(0, dtype=np.int64)
        if len(iono_sats):  # a satellite whose every used phase is new starts its ionosphere afresh
            fresh = arcs.fresh_iono(kf.active[kf.iono(iono_sats)], phase_ok[iono_sats], new[iono_sats])
            if fresh.any():
                kf.reset_amb(kf.iono(iono_sats[fresh]), 0.0, max(cfg.iono_sigma_m_per_10km * baseline_m / 1e4, 1e-3))
        refs_p = ddm.pick_references(plan.system, el, phase_ok, slots)
        refs_c = ddm.pick_references(plan.system, el, code_ok, slots)
        amb_used = np.flatnonzero(phase_ok.ravel())
        idx = np.concatenate((np.arange(3), 3 + amb_used, kf.iono(iono_sats)))
        col = np.full(n_s * N_SLOTS, -1)
        col[amb_used] = 3 + np.arange(len(amb_used))
        col_iono = np.full(n_s, -1)
        col_iono[iono_sats] = 3 + len(amb_used) + np.arange(len(iono_sats))
        dd = ddm.build_dd(plan.system, var_sd, code_ok, phase_ok, refs_p, refs_c, cfg.code_phase_ratio)
        em = DdEpochModel(rov.sat_r[k], rov.cdt[k], omega, rov.psr[k], rov.phase[k], lam, zb.code[b], zb.phase[b],
                         dd, col, col_iono, iono_scale)
        v0, H0, R0 = em.residuals(kf.x[idx])
        if not len(v0):
            n_no_data += 1
            fix = spp.at(k)
            if fix is not None:
                out_r[k], out_P[k], ns[k] = fix
                status[k] = Q_SINGLE
            continue
        # innovation gate: a phase DD far outside its prior σ is a slip the tests missed
        S0 = H0 @ kf.P[np.ix_(idx, idx)] @ H0.T + R0
        bad = np.abs(v0) > cfg.reject_sigma * np.sqrt(np.diag(S0))
        if bad.any():
            for m in np.flatnonzero(bad & dd.phase):
                s_m, f_m = int(dd.sat[m]), int(dd.slot[m])
                resets[k, s_m, f_m] = True
                kf.reset_amb(kf.amb(s_m, f_m), (sd_phase0[s_m, f_m] - sd_code0[s_m, f_m]) / lam[s_m, f_m],
                             cfg.sigma_amb0_cycles)
            slip_counts["innovation"] = slip_counts.get("innovation", 0) + int((bad & dd.phase).sum())
            code_bad = np.flatnonzero(bad & ~dd.phase)  # a code outlier: its row kept but given no weight
            if len(code_bad):
                dd.R[code_bad, code_bad] += 1e12
                em._last = None
                n_code_outliers += len(code_bad)
        kf.update(idx, em.residuals)
        xs, Ps = kf.x[idx].copy(), kf.P[np.ix_(idx, idx)].copy()
        x_hist = [*x_hist[-1:], (float(t_r[k]), xs[:3].copy())]
        flt_r[k], flt_P[k] = xs[:3], Ps[:3, :3]
        n_phase = int(dd.phase.sum())
        ns[k] = len(np.unique(np.concatenate((dd.sat, dd.ref))))
        if n_phase == 0:
            out_r[k], out_P[k], status[k] = xs[:3], Ps[:3, :3], Q_DGPS
            continue
        # --- ambiguity resolution ---
        fixable, groups, el_c = arcs.ar_candidates(inp, k, b, amb_used, cfg.ar_elevation_mask_rad)
        cand_cols = np.flatnonzero(fixable) + 3

        out = resolve(xs, Ps, cand_cols, groups, el_c, em.normalised_phase_residuals, cfg.ar)
        ratio_out[k] = out.ratio if np.isfinite(out.ratio) else 999.0
        if out.fix is None:
            out_r[k], out_P[k], status[k] = xs[:3], Ps[:3, :3], Q_FLOAT
            continue
        # a validated (partial) fix that leaves the position imprecise is held but reported float
        precise = np.sqrt(np.trace(out.fix.P_r)) <= cfg.fix_max_sigma_m
        out_r[k], out_P[k] = out.fix.r_e, out.fix.P_r
        status[k] = Q_FIX if precise else Q_FLOAT
        n_imprecise += not precise
        if cfg.fix_and_hold:
            T = out.fix.T
            loose = arcs.loose_hold_rows(T, kf.P[np.ix_(idx, idx)], cfg.hold_sigma_cycles)
            if loose.any():
                kf.update(idx, _HoldModel(T[loose], out.fix.a_int[loose], cfg.hold_sigma_cycles).residuals, n_iter=1)
    counts = {"epochs": n_e, "fixed": int((status == Q_FIX).sum()), "float": int((status == Q_FLOAT).sum()),
              "dgps": int((status == Q_DGPS).sum()), "single": int((status == Q_SINGLE).sum()),
              "none": int((status == 0).sum()), "base_too_old": int(n_too_old),
              "fixed_imprecise": int(n_imprecise), "too_few_common": int(n_no_data),
              "code_outliers": int(n_code_outliers)}
    if n_too_old:
        warnings.append(f"{n_too_old} rover epochs without base observations within rtk.max_age_s = "
                        f"{cfg.max_age_s:g} s: single-point positions (status 5) or none")
    if n_code_outliers:
        warnings.append(f"{n_code_outliers} double-differenced code measurements beyond rtk.reject_sigma = "
                        f"{cfg.reject_sigma:g} σ of their prediction were given no weight")
    if n_no_data:
        warnings.append(f"{n_no_data} rover epochs with a base epoch but fewer than two common satellites of a "
                        f"system (or no SPP to start from): single-point positions (status 5) or none")
    cols = _columns(t_r, out_r, out_P, status, ns, ratio_out, np.where(bidx >= 0, age, np.nan))
    return RtkResult(cols, out_r, flt_r, flt_P, out_P, slip_counts, warnings, counts, resets, plan.sats, used)


@dataclass
class DdEpochModel:
    """The DD measurement model of one epoch on the state subset [r_e, active ambiguities]."""

    sat_r: np.ndarray
    cdt: np.ndarray
    omega: np.ndarray
    psr: np.ndarray
    phase: np.ndarray
    lam: np.ndarray
    base_code: np.ndarray
    base_phase: np.ndarray
    dd: ddm.DdSet
    col: np.ndarray  # state-subset column of ambiguity s * N_SLOTS + f (−1: not in the subset)
    col_iono: np.ndarray  # (S,) state-subset column of the satellite's ionosphere (−1: not estimated)
    iono_scale: np.ndarray  # (S, F) (f_0/f)²
    _last: tuple | None = None  # (key, (v, H, R)) of the last linearisation
    _xs: np.ndarray | None = None  # its state

    def residuals(self, xs: np.ndarray):
        """(z − h(xs), H, R) at the subset state xs (eq. in ``dd``); the last one is kept."""
        key = xs.tobytes()
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        dd = self.dd
        z = ddm.zero_diff(self.sat_r, self.cdt, self.omega, xs[:3], self.psr, self.phase, self.lam)
        v = dd.values(z.code - self.base_code, z.phase - self.base_phase)
        H = np.zeros((len(v), len(xs)))
        H[:, :3] = -(z.los[dd.sat] - z.los[dd.ref])
        m = np.flatnonzero(dd.phase)
        ci = self.col[dd.sat[m] * N_SLOTS + dd.slot[m]]
        cj = self.col[dd.ref[m] * N_SLOTS + dd.slot[m]]
        li, lj = self.lam[dd.sat[m], dd.slot[m]], self.lam[dd.ref[m], dd.slot[m]]
        H[m, ci] = li
        H[m, cj] = -lj
        v[m] -= li * xs[ci] - lj * xs[cj]
        # ionosphere: −μI on the phase, +μI on the code (μ = (f_0/f)², I at slot 0)
        ii, ij = self.col_iono[dd.sat], self.col_iono[dd.ref]
        est = (ii >= 0) & (ij >= 0)
        if est.any():
            e = np.flatnonzero(est)
            sign = np.where(dd.phase[e], -1.0, 1.0)
            mi, mj = self.iono_scale[dd.sat[e], dd.slot[e]], self.iono_scale[dd.ref[e], dd.slot[e]]
            H[e, ii[e]] = sign * mi
            H[e, ij[e]] = -sign * mj
            v[e] -= sign * (mi * xs[ii[e]] - mj * xs[ij[e]])
        out = (v, H, dd.R)
        self._last = (key, out)
        self._xs = xs.copy()
        return out

    def residuals_batch(self, r_e: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """z − h of many positions r_e (M, 3), the other states at xs (the INS filter's UKF sigma points):
        the ambiguity and ionosphere terms are linear and the same for every position."""
        v_nominal = self.residuals(xs)[0]
        geo = self._geometric(np.vstack((xs[None, :3], r_e)))
        return geo[1:] - (geo[0] - v_nominal)

    def _geometric(self, r_e: np.ndarray) -> np.ndarray:
        """The DD of the zero-difference residuals at positions r_e (M, 3), no ambiguity or ionosphere."""
        z = ddm.zero_diff(self.sat_r, self.cdt, self.omega, r_e[:, None, :], self.psr, self.phase, self.lam)
        return self.dd.values(z.code - self.base_code, z.phase - self.base_phase)

    def normalised_phase_residuals(self, x_fix: np.ndarray) -> np.ndarray:
        """DD phase residuals over their σ at a (fixed) state, from the last linearisation (the
        model is linear to < 1e-7 m over a fix's step): the wrong-fix guard."""
        v, H, R = self._last[1]
        m = self.dd.phase
        w = v[m] - H[m] @ (x_fix - self._xs)
        return w / np.sqrt(np.diag(R)[m])


@dataclass
class _HoldModel:
    """Fix-and-hold pseudo-measurements T x = ǎ (cycles) of σ ``sigma``."""

    T: np.ndarray
    a_int: np.ndarray
    sigma: float

    def residuals(self, xs: np.ndarray):
        return self.a_int - self.T @ xs, self.T, np.eye(len(self.a_int)) * self.sigma**2


def _columns(t, r_e, P_e, status, ns, ratio, age) -> dict[str, np.ndarray]:
    have = np.all(np.isfinite(r_e), axis=1)
    lat, lon, h = (np.full(len(t), np.nan) for _ in range(3))
    if have.any():
        lat[have], lon[have], h[have] = earth.ecef_to_geodetic(r_e[have])
    C = earth.C_e_l(np.nan_to_num(lat), np.nan_to_num(lon))
    P_enu = C @ np.nan_to_num(P_e, nan=0.0) @ np.swapaxes(C, -1, -2)
    sig = np.sqrt(np.maximum(np.diagonal(P_enu, axis1=1, axis2=2), 0.0))
    sig[~have] = np.nan
    return {"t": t, "lat": lat, "lon": lon, "h": h, "status": status.astype(np.uint8), "ns": ns.astype(np.uint8),
            "ratio": ratio.astype(np.float32), "sigma_enu": sig.astype(np.float32),
            "age_s": age.astype(np.float32)}
