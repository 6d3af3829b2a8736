"""RTK inside the INS filter: double-differenced phase and code against a base, with the single-differenced
ambiguities (and, on long baselines, the single-differenced slant ionosphere) as states appended to the
INS error state (``estimation.appended``).

At each rover epoch with a base epoch within ``rtk.max_age_s`` (``gnss.rtk.arcs``):

1. the arcs: an ambiguity used now that slipped at either receiver (``gnss.rtk.slips``), was unused
   for ``rtk.max_gap_s`` or is new starts afresh from SD phase − SD code at the INS antenna
   (σ ``rtk.sigma_ambiguity_init_cycles``, random walk ``rtk.ambiguity_noise_cycles_rt_s``);
2. the DD model of the GNSS-only engine (``gnss.rtk.engine.DdEpochModel``) at the INS-predicted
   antenna r̂_a = r̂ + Ĉl: z = h(x̂) − y on [r_a, appended states], so that the INS columns are
   ∂h/∂r_a · ∂r_a/∂δx (``antenna.antenna_position``) and the appended columns are the model's own
   (λ on the ambiguities, ∓μ on the ionosphere);
3. the INS as one more slip test: a DD phase row beyond ``gnss.carrier_slip_sigma`` σ of its joint
   prediction (INS + ambiguities) restarts that satellite's ambiguity before the update (counted
   in ``slips.ins``); the loop's per-row gate then screens what is left;
4. after the update, ambiguity resolution on the filter's own covariance: the float [r_a, b] with
   Cov = J P_joint Jᵀ (J = blockdiag(∂r_a/∂δx, I)), LAMBDA, partial AR, the wrong-fix guard and
   the success-rate bound (``gnss.rtk.resolve``); a validated fix is fed back as fix-and-hold
   pseudo-measurements T b = ǎ of σ ``rtk.hold_sigma_cycles`` (only the rows the filter knows less
   well than that, ``arcs.loose_hold_rows``): the fixed solution conditions the INS through its
   correlation with the ambiguities. The epoch is *fixed* when the fix's antenna position σ (3D) is
   within ``gnss.carrier_fix_max_sigma_m`` (2 cm: a partial wide-lane-like fix is held but float).

The DD model is linear in the appended states, so in the UKF they get no sigma points: the
sigma points of the INS states give the DD innovations (``batch``) and the update is the joint
linear one with the statistical linearisation of the INS part (``ekf.Innovation.joint``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from insgnss_cli.estimation.appended import AppendedStates
from insgnss_cli.estimation.measurements.antenna import antenna_position, antenna_states
from insgnss_cli.estimation.measurements.carrier_log import (
    FIXED,
    FLOAT,
    NONE,
    CarrierLog,
    carrier_summary,
)
from insgnss_cli.estimation.measurements.epoch import Epoch
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.gnss.rtk import arcs
from insgnss_cli.gnss.rtk import dd as ddm
from insgnss_cli.gnss.rtk.engine import DdEpochModel, RtkSettings
from insgnss_cli.gnss.rtk.observations import N_SLOTS
from insgnss_cli.gnss.rtk.resolve import resolve

# AR tries the ambiguities settled for this many epochs first (RTKLIB's lock count): a satellite just
# risen or restarted after a slip would otherwise fail the ratio test of the whole set at every epoch
# until it has settled, and partial AR would search again without it; when the settled set fails (or
# is too small) the whole set is tried as before
SETTLED_EPOCHS = 5


class RtkCarrier:
    """The INS filter's RTK updates on one rover–base pair (module docstring)."""

    def __init__(self, inp: arcs.PairInputs, cfg: RtkSettings, layout: StateLayout, lever_b: np.ndarray,
                 slip_sigma: float, fix_max_sigma_m: float) -> None:
        self.inp, self.cfg, self.layout, self.lever, self.slip_sigma = inp, cfg, layout, lever_b, slip_sigma
        self.fix_max_sigma_m = fix_max_sigma_m
        self.n_s = len(inp.plan.sats)
        self.states = AppendedStates(layout.n, self.n_s * (N_SLOTS + 1))
        self.book = arcs.Arcs(inp, cfg.max_gap_s)
        self.log = CarrierLog(slips=dict(inp.slip_counts))
        self.iono_on: bool | None = None  # decided at the first epoch (baseline length)
        self.last_t: float | None = None  # the last carrier epoch's rover time
        dt = np.diff(inp.rov.t)
        self.interval_s = float(np.median(dt)) if len(dt) else 1.0
        self.sat_id = (inp.plan.system * 100 + inp.plan.prn).astype(np.int64)  # 100·system + PRN (tc.py)
        self.started = np.zeros(self.n_s * N_SLOTS, dtype=np.int64)  # rover epoch of each ambiguity's (re)start

    def summary(self, windows: Sequence[tuple[float, float]], t0: float) -> dict:
        return carrier_summary(self.log, "rtk", windows, t0)

    def amb(self, s, f):
        return np.asarray(s) * N_SLOTS + np.asarray(f)

    def iono(self, s):
        return self.n_s * N_SLOTS + np.asarray(s)

    def epochs(self, t_true: np.ndarray, t_start: float, windows: Sequence[tuple[float, float]],
               imu_dt_s: float) -> list[Epoch]:
        """One loop epoch per rover epoch with a base epoch, at its true reception time ``t_true``;
        those before ``t_start`` and inside the outage ``windows`` left out."""
        out = []
        for k in np.flatnonzero(self.inp.bidx >= 0):
            tk = float(t_true[k])
            if tk < t_start - imu_dt_s or any(a <= tk < b for a, b in windows):
                continue
            # the alignment epoch (within one IMU interval before its sample): its phase at the alignment's
            # time; the alignment used that epoch's single-point position, not its phase
            tk = max(tk, t_start)
            model, after = self._bind(int(k), tk)
            out.append(Epoch(tk, model, -1, per_row_gate=True, appended=True, after=after))
        return out

    # ------------------------------------------------------------------ one epoch
    def _prepare(self, k: int, r_a: np.ndarray):
        """Arcs, new ambiguities and ionosphere, the DD set and model at the antenna r_a (None: no DD)."""
        inp, cfg, st = self.inp, self.cfg, self.states
        b = int(inp.bidx[k])
        code_ok, phase_ok = arcs.usable(inp, k, b, cfg.elevation_mask_rad)
        all_amb = np.arange(self.n_s * N_SLOTS)
        new, gone = self.book.step(k, b, float(inp.rov.t[k]), phase_ok, st.active[all_amb].reshape(self.n_s, N_SLOTS))
        if gone.any():
            st.drop(self.amb(*np.nonzero(gone)))
        if new.any():
            self._restart(k, r_a, *np.nonzero(new))
        baseline_m = float(np.linalg.norm(r_a - inp.r_base))
        if self.iono_on is None:
            self.iono_on = cfg.iono_estimate_above_m is not None and baseline_m > cfg.iono_estimate_above_m
        iono_sats = np.flatnonzero(code_ok.any(axis=1)) if self.iono_on else np.zeros(0, dtype=np.int64)
        if len(iono_sats):
            fresh = arcs.fresh_iono(st.active[self.iono(iono_sats)], phase_ok[iono_sats], new[iono_sats])
            t_k = float(inp.rov.t[k])
            if self.last_t is not None and t_k - self.last_t > 2.0 * self.interval_s and new[phase_ok].all():
                # after an outage the receiver lost lock on every satellite, the ionosphere went on as its
                # random walk says: its states are kept, so that the INS re-fixes on what it knew
                fresh &= ~st.active[self.iono(iono_sats)]
            self.last_t = t_k
            if fresh.any():
                st.reset(self.iono(iono_sats[fresh]), 0.0, max(cfg.iono_sigma_m_per_10km * baseline_m / 1e4, 1e-3),
                         cfg.iono_noise_m_rt_s_per_10km * baseline_m / 1e4)
        el = inp.zb.el[b]
        var_sd = 2.0 * ddm.sd_variance(el, cfg.sigma_phase_m, cfg.sigma_phase_el_m,
                                       cfg.sigma_phase_baseline_m_per_10km * baseline_m / 1e4)
        refs_p = ddm.pick_references(inp.plan.system, el, phase_ok, inp.slots)
        refs_c = ddm.pick_references(inp.plan.system, el, code_ok, inp.slots)
        dd = ddm.build_dd(inp.plan.system, var_sd, code_ok, phase_ok, refs_p, refs_c, cfg.code_phase_ratio)
        if not len(dd.sat):
            return None
        return self._model(k, b, dd), np.flatnonzero(phase_ok.ravel())

    def _restart(self, k: int, r_a: np.ndarray, s_i: np.ndarray, f_i: np.ndarray) -> None:
        """New arcs of the ambiguities (s_i, f_i) at rover epoch k: SD phase − SD code at the antenna r_a,
        in cycles (σ rtk.sigma_ambiguity_init_cycles), uncorrelated."""
        inp, cfg = self.inp, self.cfg
        b = int(inp.bidx[k])
        zr = ddm.zero_diff(inp.rov.sat_r[k], inp.rov.cdt[k], inp.omega, r_a, inp.rov.psr[k], inp.rov.phase[k], inp.lam)
        sd_code0, sd_phase0 = zr.code - inp.zb.code[b], zr.phase - inp.zb.phase[b]
        self.states.reset(self.amb(s_i, f_i), (sd_phase0[s_i, f_i] - sd_code0[s_i, f_i]) / inp.lam[s_i, f_i],
                          cfg.sigma_amb0_cycles, cfg.q_amb_cycles_rt_s)
        self.started[self.amb(s_i, f_i)] = k
        self.log.resets += len(s_i)

    def _model(self, k: int, b: int, dd: ddm.DdSet) -> DdEpochModel:
        """The engine's DD model with the appended states in joint order as its columns 3..."""
        inp, st = self.inp, self.states
        c = st.cols()
        pos = np.full(len(st.x), -1)
        pos[c] = 3 + np.arange(len(c))
        n_amb = self.n_s * N_SLOTS
        return DdEpochModel(inp.rov.sat_r[k], inp.rov.cdt[k], inp.omega, inp.rov.psr[k], inp.rov.phase[k], inp.lam,
                            inp.zb.code[b], inp.zb.phase[b], dd, pos[:n_amb], pos[n_amb:], inp.iono_scale)

    def _joint_rows(self, em: DdEpochModel, r_a: np.ndarray, Hp: np.ndarray):
        """(z, H, R) on the joint state: z = h(x̂) − y = −(y − h), H = [∂h/∂r_a Hp, ∂h/∂b]."""
        v, He, R = em.residuals(np.concatenate((r_a, self.states.x[self.states.cols()])))
        return -v, np.hstack((He[:, :3] @ Hp, He[:, 3:])), R

    def _bind(self, k: int, t: float):
        ctx: dict = {}

        def model(nav, omega_b, clock, sens=None, f_b=None):
            r_a, Hp = antenna_position(nav, omega_b, self.lever, sens, f_b, self.layout)
            prep = self._prepare(k, r_a)
            if prep is None:
                ctx.clear()
                return None
            em, amb_used = prep
            z, H, R = self._joint_rows(em, r_a, Hp)
            bad = self._slipped(z, H, R, em.dd)
            if len(bad):  # the INS says these phases jumped: new arcs, then the model again
                self._restart(k, r_a, em.dd.sat[bad], em.dd.slot[bad])
                self.log.count("ins", len(bad))
                em = self._model(k, int(self.inp.bidx[k]), em.dd)
                z, H, R = self._joint_rows(em, r_a, Hp)
            ctx.update(em=em, amb_used=amb_used, n_phase=int(em.dd.phase.sum()))
            ids = self.sat_id[em.dd.sat]
            kinds = [f"{'ddphase' if p else 'ddcode'}:{int(i)}" for p, i in zip(em.dd.phase, ids, strict=True)]
            return z, H, R, kinds

        def batch(navs, omega_b, clocks, senss=None, f_b=None):  # the UKF's sigma points (rows of the nominal)
            em = ctx["em"]
            r_a = np.ascontiguousarray(antenna_states(navs, omega_b, self.lever, senss, f_b)[:, 0:3])
            xs = np.concatenate((r_a[0], self.states.x[self.states.cols()]))  # the nominal (sigma point 0)
            return -em.residuals_batch(r_a, xs)

        def after(nav, sens, P, omega_b, f_b, apply, accepted: bool):
            if not ctx or not accepted or not ctx["n_phase"]:  # no phase update was applied
                self.log.add(t, NONE)
                return None
            return self._resolve(k, t, ctx, nav, sens, P, omega_b, f_b, apply)

        model.batch = batch
        return model, after

    def _slipped(self, z: np.ndarray, H: np.ndarray, R: np.ndarray, dd: ddm.DdSet) -> np.ndarray:
        """DD phase rows beyond ``slip_sigma`` σ of their joint prediction (INS + appended states)."""
        Pj, _ = self.states.joint(self.states.P_ins)
        s = np.sum((H @ Pj) * H, axis=1) + np.diag(R)
        return np.flatnonzero(dd.phase & (np.abs(z) > self.slip_sigma * np.sqrt(s)))

    def _resolve(self, k, t, ctx, nav, sens, P, omega_b, f_b, apply):
        """AR on the posterior joint covariance, fix-and-hold into the filter (module docstring)."""
        inp, cfg, st = self.inp, self.cfg, self.states
        b = int(inp.bidx[k])
        r_a, Hp = antenna_position(nav, omega_b, self.lever, sens, f_b, self.layout)
        Pj, c = st.joint(P)
        n_b = len(c)
        J = np.zeros((3 + n_b, Pj.shape[0]))
        J[:3, : self.layout.n] = Hp
        J[3:, self.layout.n :] = np.eye(n_b)
        x_ar, P_ar = np.concatenate((r_a, st.x[c])), J @ Pj @ J.T
        fixable, groups, el_c = arcs.ar_candidates(inp, k, b, ctx["amb_used"], cfg.ar_elevation_mask_rad)
        pos = np.full(len(st.x), -1)
        pos[c] = 3 + np.arange(n_b)
        amb = ctx["amb_used"][fixable]
        cand = pos[amb]
        P_ar = 0.5 * (P_ar + P_ar.T)
        settled = k - self.started[amb] >= SETTLED_EPOCHS
        out = None
        if 0 < settled.sum() < len(settled):  # the settled ones first (SETTLED_EPOCHS)
            out = resolve(x_ar, P_ar, cand[settled], groups[settled], el_c[settled],
                          ctx["em"].normalised_phase_residuals, cfg.ar)
        if out is None or out.fix is None:
            out = resolve(x_ar, P_ar, cand, groups, el_c, ctx["em"].normalised_phase_residuals, cfg.ar)
        ratio = out.ratio if np.isfinite(out.ratio) else 999.0
        if out.fix is None:
            self.log.add(t, FLOAT, ratio)
            return None
        precise = np.sqrt(np.trace(out.fix.P_r)) <= self.fix_max_sigma_m
        self.log.add(t, FIXED if precise else FLOAT, ratio)
        T = out.fix.T
        loose = arcs.loose_hold_rows(T, P_ar, cfg.hold_sigma_cycles)
        if not loose.any():
            return None
        T_l = T[loose]
        H = np.hstack((np.zeros((len(T_l), self.layout.n)), T_l[:, 3:]))
        z = T_l @ x_ar - out.fix.a_int[loose]
        return apply(z, H, np.eye(len(T_l)) * cfg.hold_sigma_cycles**2, ["hold"] * len(T_l))
