"""The filter loop: propagate (compiled) to each measurement time, update, feed back.

The loop itself is Python over measurement epochs (1–10 Hz); everything at the IMU rate runs in
:func:`insgnss_cli.estimation.kernels.propagate`. A measurement model is a function returning
``(z, H, R, kinds)`` for the current state (or None); the loop does not know which model it is.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import numba
import numpy as np

from insgnss_cli import threads
from insgnss_cli.estimation import kernels
from insgnss_cli.estimation.appended import AppendedStates
from insgnss_cli.estimation.ekf import (
    Innovation,
    apply_update,
    check_health,
    feedback,
    gate_threshold,
    screen_rows,
    spd_solve,
)
from insgnss_cli.estimation.initialize import Initial
from insgnss_cli.estimation.measurements.epoch import Epoch
from insgnss_cli.estimation.process import structural_pattern
from insgnss_cli.estimation.smoother import NodeStore, sigma_cross_covariance
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.estimation.ukf import SigmaPoints, candidate_errors, candidates, ukf_innovation, ukf_weights
from insgnss_cli.nav.earth import C_e_l, ecef_to_geodetic

# mean of the compensated specific force over the last F_MEAN_S seconds goes to the models (f̂_ib^b)
F_MEAN_S = 0.05
PROGRESS_EVERY_S = 0.1  # the progress callback runs at most 10 times a second
# output rows held at a time when run_filter hands them on (``rows``): 1.3 MB instead of 48 for a
# 1 h 200 Hz run at 50 Hz; the solution converts them in slices of the same length (pipeline/solution.py)
ROW_BLOCK = 5000

# what takes the output rows as they are made: (t, nav, diag(P), P blocks, sensor errors) of a block
RowSink = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]


@dataclass
class LoopSettings:
    cov_dt_s: float
    gate_probability: float | None
    gate_max_rejections: int
    max_position_sigma_m: float
    out_every: int


@dataclass
class LoopOutput:
    t: np.ndarray
    # the rows below are None when run_filter handed them on as it went (its ``rows``)
    nav: np.ndarray | None  # (M, 10)
    pdiag: np.ndarray | None  # (M, n) with estimated parameters (states.py), else (M, 0)
    pblk: np.ndarray | None  # (M, 3, 3, 3): the pos, vel and att blocks of P
    sens: np.ndarray | None  # (M, 18) float32
    n_sats: np.ndarray  # (M,) satellites used at each row, 0 in outages (satellites_per_row)
    innovations: dict[str, np.ndarray] = field(default_factory=dict)
    gating: dict[str, int] = field(default_factory=dict)
    updates: int = 0
    clock: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (t, c·dt_r, c·ḋt_r, ISBs…) at updates
    threads: int = 1  # most threads the UKF sigma-point loop ran on (threads.budget)
    nodes: NodeStore | None = None  # what the smoother's backward pass needs (estimation.smoother)
    p_diag_end: np.ndarray = field(default_factory=lambda: np.zeros(0))  # diag(P) at the last sample
    carrier_status: np.ndarray | None = None  # per row (gnss.carrier; pipeline.carrier.carrier_rows)

    def release_rows(self) -> None:
        """Drop the output rows and smoother nodes once the solutions are made of them (memory)."""
        self.nav = self.pdiag = self.pblk = self.sens = None
        self.nodes = None


def run_filter(*args, appended: AppendedStates | None = None, **kwargs) -> LoopOutput:
    """:func:`filter_loop`; with appended states on BLAS's one thread: their joint covariances are
    ~100 × 100, where a multi-threaded BLAS spends more on waking its threads than on the products
    (the RTK engine's reason too, gnss/rtk/engine.run_rtk)."""
    if appended is None:
        return filter_loop(*args, **kwargs)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api="blas"):
        return filter_loop(*args, appended=appended, **kwargs)


def filter_loop(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray, init: Initial, epochs: Sequence[Epoch],
               layout: StateLayout, proc: np.ndarray, s: LoopSettings, t0: float,
               clock0: np.ndarray | None = None, ukf: tuple[float, float, float] | None = None,
               smooth: bool = False, progress: Callable[[float, float, int], None] | None = None,
               rows: RowSink | None = None, appended: AppendedStates | None = None) -> LoopOutput:
    """Closed-loop error-state filter from ``init`` over all IMU samples and measurement epochs:
    the EKF, or with ``ukf = (α, β, κ)`` the scaled UKF (``estimation.ukf``). With ``smooth`` every
    epoch becomes a smoother node (``LoopOutput.nodes``; estimation.smoother). ``progress(t_done_s,
    t_total_s, updates)`` is called at most every :data:`PROGRESS_EVERY_S` of wall time and once at
    the end (data seconds since the start epoch, of the whole span; updates applied so far).
    ``rows``: takes the output rows in blocks of :data:`ROW_BLOCK` as the loop goes (memory; the
    LoopOutput then holds their times only), else they are all kept in the LoopOutput.
    ``appended``: states outside the INS layout (carrier-phase ambiguities, a cloned position;
    estimation.appended) that the epochs marked ``appended`` update jointly with the INS. The
    smoother's nodes keep the INS states only: smoothed with the appended states marginalised."""
    nav, sens, P = init.nav.copy(), init.sens.copy(), init.P.copy()
    prev = np.zeros(6)
    k0 = init.k_start
    cur = np.zeros(kernels.N_CUR)
    cur[kernels.C_K], cur[kernels.C_T] = k0 + 1, t[k0]
    acc = np.zeros(6)
    n_out = (len(t) - k0) // s.out_every + 2
    t_rows = np.zeros(n_out)  # every row's time (satellites_per_row); the other columns in blocks when handed on
    n_block = n_out if rows is None else min(n_out, ROW_BLOCK)
    out_t, out_nav = (t_rows if rows is None else np.zeros(n_block)), np.zeros((n_block, 10))
    # output rows keep the 18 sensor values, and the parameters too when some are estimated (states.py)
    # diag(P) per row only where solution columns take it (σ of estimated parameters; else width 0)
    out_pdiag = np.zeros((n_block, layout.n if layout.estimates() else 0), np.float32)
    # float32 rows: variances, sensor errors and parameters need no double precision (memory)
    out_sens = np.zeros((n_block, len(sens) if layout.estimates() else 18), np.float32)
    out_pblk = np.zeros((n_block, 3, 3, 3), np.float32)
    handed = 0  # rows handed on to ``rows``
    off = layout.offsets()
    pattern = structural_pattern(off, proc, layout.n)  # where F and Φ − I can be nonzero, once per run
    consider = layout.consider_mask()  # Schmidt–Kalman consider states (never estimated)
    log = InnovationLog()
    sat_t, sat_n = [], []
    tested = rejected = forced = streak = updates = rows_rejected = 0
    clock = np.zeros(2) if clock0 is None else np.asarray(clock0, dtype=float).copy()
    clock_rec: list[np.ndarray] = []  # (t, c·dt_r, c·ḋt_r, ISB_1..ISB_K) after each accepted update
    threads_used = 1  # most threads the sigma-point loop ran on

    sigma = SigmaPoints(ukf_weights(layout.n, *ukf), layout["att"]) if ukf is not None else None
    nodes = NodeStore(layout.n, None if consider is None else ~consider, len(sens), len(epochs) + 1) if smooth else None
    no_phi = np.zeros((0, 0))
    # EKF: Φ since the last node (smoother) or of the last step (appended states: P_xb ← Φ P_xb)
    phi = np.eye(layout.n) if (smooth or appended is not None) and sigma is None else no_phi
    consider_j = consider  # the consider mask of a joint update: appended states are estimated
    last = {"P_post": P.copy(), "cross": None, "shift": None}  # UKF: D and mean shift of the last step
    if appended is not None:
        appended.P_ins = P  # the loop's INS covariance, for the carrier models' own tests (updated in place)
    if nodes is not None:
        nodes.add(t[k0], P, None, None)
        nodes.close(P, None, nav, sens, clock[:2])

    def hand_on_rows() -> None:
        nonlocal handed
        m = int(cur[kernels.C_OUT])
        t_rows[handed : handed + m] = out_t[:m]
        rows(out_t[:m], out_nav[:m], out_pdiag[:m], out_pblk[:m], out_sens[:m])
        handed += m
        cur[kernels.C_OUT] = 0

    def propagate(t_stop: float, phi_: np.ndarray = no_phi, q_: np.ndarray = no_phi) -> None:
        while True:  # the kernel returns early when the rows are full (handed on, then it goes on)
            kernels.propagate(t, dtheta, dvel, t_stop, nav, prev, sens, P, off, proc, pattern, s.cov_dt_s, cur, acc,
                              s.out_every, out_t, out_nav, out_pdiag, out_pblk, out_sens, phi_, q_)
            if rows is None or cur[kernels.C_OUT] < n_block:
                return
            hand_on_rows()

    def advance(t_stop: float) -> None:
        """EKF: mechanize and propagate P. UKF: also mechanize every sigma point (eqs 3.31–3.34)."""
        nonlocal threads_used
        t_from, k_next = cur[kernels.C_T], int(cur[kernels.C_K])
        if sigma is None or not np.isfinite(t_stop):
            if appended is not None and nodes is None and phi.size:  # (the UKF's last step has no Φ)
                phi[:, :] = np.eye(layout.n)  # (with nodes it restarts at every node, i.e. every epoch)
            propagate(t_stop, phi)
            if np.isfinite(t_stop):
                clock[0] += clock[1] * (t_stop - t_from)  # receiver clock: bias integrates the drift
                if appended is not None:
                    appended.propagate(phi, t_stop - t_from)
            return
        X = sigma.draw(P)
        P_before = P.copy() if appended is not None else None  # the kernel propagates P for the output rows
        navs, senss, clocks = candidates(nav, sens, clock, X, layout)
        prevs = np.tile(prev, (len(X), 1))
        Q = np.zeros_like(P)
        propagate(t_stop, no_phi, Q)  # the nominal, its (output-row) P, and the process noise of the step in Q
        n_threads = threads.budget()
        if n_threads > 1:
            numba.set_num_threads(n_threads)
        points = kernels.propagate_points_parallel if n_threads > 1 else kernels.propagate_points
        points(t, dtheta, dvel, t_from, t_stop, k_next, navs[1:], prevs[1:], senss[1:])
        threads_used = max(threads_used, n_threads)
        navs[0] = nav
        clocks[:, 0] += clocks[:, 1] * (t_stop - t_from)
        E = candidate_errors(navs, senss, clocks, layout)
        mean, cov = sigma.mean_cov(E)
        if consider is not None:
            mean[consider] = 0.0  # consider states are not estimated: nothing to feed back
        if nodes is not None or appended is not None:  # cross-covariance D of this step (Särkkä 2008 eq. 14)
            D = sigma_cross_covariance(sigma.w.wm, sigma.w.wc, X, E)
            if nodes is not None:
                last["cross"], last["shift"] = D, mean.copy()
            if appended is not None:  # Φ̃ = Dᵀ P⁻¹ (estimation.appended)
                appended.propagate(spd_solve(P_before, D).T, t_stop - t_from)
        P[:, :] = cov + Q
        feedback(nav, sens, mean, layout)
        clock[:] = clocks[0]
        if "clk" in layout:
            clock[:] -= mean[layout.clock_indices()]  # [c·dt, c·ḋt, ISBs]

    def rates() -> tuple[np.ndarray, np.ndarray]:
        """ω̂_ib^b and f̂_ib^b (mean of the last F_MEAN_S) at the current sample, compensated."""
        k = min(int(cur[kernels.C_K]), len(t) - 1)
        omega_b = (dtheta[k] / (t[k] - t[k - 1]) - sens[3:6] - sens[9:12]) / (1.0 + sens[15:18])
        j = max(1, min(k, int(np.searchsorted(t, t[k] - F_MEAN_S, side="right"))))
        f_b = (dvel[j : k + 1].sum(axis=0) / (t[k] - t[j - 1]) - sens[0:3] - sens[6:9]) / (1.0 + sens[12:15])
        return omega_b, f_b

    def joint() -> tuple[np.ndarray, np.ndarray | None]:
        """The covariance an update works on: P, or the joint one with the appended states."""
        nonlocal consider_j
        if appended is None:
            return P, None
        Pj, c = appended.joint(P)
        if consider is not None:
            consider_j = np.concatenate((consider, np.zeros(len(c), bool)))
        return Pj, c

    def apply(inn: Innovation, Pu: np.ndarray, c: np.ndarray | None, gate: float | None):
        """Update Pu (P itself, or the joint covariance of the appended states ``c``) and feed the
        correction back; the update's result."""
        res = apply_update(Pu, inn, gate, consider if c is None else consider_j)
        if c is not None:
            appended.store(Pu, c, P)
        if res.accepted:
            feedback(nav, sens, res.dx[: layout.n], layout)
            if c is not None:
                appended.feedback(res.dx[layout.n :], c)
            if "clk" in layout:
                clock[:] -= res.dx[layout.clock_indices()]  # [c·dt, c·ḋt, ISBs]
        return res

    def apply_pseudo(z: np.ndarray, H: np.ndarray, R: np.ndarray, kinds: list[str]) -> np.ndarray | None:
        """A joint update without gate (fix-and-hold pseudo-measurements of an epoch's ``after``)."""
        Pu, c = joint()
        res = apply(Innovation.linear(Pu, z, H, R, kinds), Pu, c, None)
        return res.dx[: layout.n] if res.accepted else None

    def update(ep: Epoch, omega_b: np.ndarray, f_b: np.ndarray) -> np.ndarray | None:
        """One measurement epoch: innovation (EKF or UKF), gating, Joseph update, feedback; the
        correction fed back (None when nothing was applied)."""
        nonlocal tested, rejected, forced, streak, updates, rows_rejected
        # with appended states every update is joint (P_xb changes with the INS states' update too);
        # an epoch that does not see them has zero columns there
        aug = appended is not None
        if sigma is None:
            built = ep.model(nav, omega_b, clock, sens, f_b)
            Pu, c = joint() if aug else (P, None)  # after the model: it may (re)start appended states
            inn = None
            if built is not None:
                H = built[1]
                if aug and not ep.appended:
                    H = np.hstack((H, np.zeros((len(H), len(c)))))
                inn = Innovation.linear(Pu, built[0], H, built[2], built[3])
        else:
            inn = ukf_innovation(P, nav, sens, clock, ep.model, omega_b, layout, sigma, f_b)
            Pu, c = joint() if aug else (P, None)
            if inn is not None and aug:
                if inn.H_b is None:
                    inn.H_b = np.zeros((len(inn.z), len(c)))
                inn = inn.joint(P, Pu)
        if inn is None:
            return None
        if ep.per_row_gate and s.gate_probability is not None:
            keep = screen_rows(inn, gate_threshold(1, s.gate_probability))
            if streak >= s.gate_max_rejections:
                keep[:], forced = True, forced + 1
            if not keep.all():
                log.add(ep.t, inn.subset(~keep), False, nav)
                rows_rejected += int((~keep).sum())
                inn = inn.subset(keep)
            if not len(inn.z):
                streak, rejected = streak + 1, rejected + 1
                return None
            gate = None
        else:
            gate = None if s.gate_probability is None else gate_threshold(len(inn.z), s.gate_probability)
            if gate is not None and streak >= s.gate_max_rejections:
                gate, forced = None, forced + 1  # after a long rejection streak, trust GNSS again
        nav_prior = nav.copy()  # the innovations are rotated to ENU at the predicted position
        res = apply(inn, Pu, c, gate)
        tested += 1
        log.add(ep.t, inn, res.accepted, nav_prior)
        kinds = inn.kinds
        if res.accepted:
            if "clk" in layout:
                clock_rec.append(np.concatenate(([ep.t], clock)))
            streak, updates = 0, updates + 1
            if ep.n_sats >= 0:  # constraint pseudo-measurements (−1) carry no satellites
                sat_t.append(ep.t)
                sat_n.append(ep.n_sats if ep.n_sats > 0 else sum(k.startswith("psr") for k in kinds))
        else:
            streak, rejected = streak + 1, rejected + 1
        return res.dx[: layout.n] if res.accepted else None

    def open_node(t_node: float) -> None:
        """Smoother node at t_node: prior P and the cross-covariance with the previous node."""
        if sigma is None:
            nodes.add(t_node, P, last["P_post"] @ phi.T, None, last["P_post"])
            phi[:, :] = np.eye(layout.n)
        else:
            cross = last["P_post"] if last["cross"] is None else last["cross"]
            nodes.add(t_node, P, cross, last["shift"], last["P_post"])

    t_start = t[k0]  # the alignment epoch: its measurement initialized the state, not used again
    t_total = float(t[-1] - t_start)
    next_report = time.monotonic() + PROGRESS_EVERY_S
    for ep in epochs:
        # the alignment epoch's own measurement initialized the state; its carrier phase did not (appended)
        if ep.t < t_start or (ep.t == t_start and not ep.appended) or ep.t < cur[kernels.C_T] or ep.t > t[-1]:
            continue
        if progress is not None and time.monotonic() >= next_report:
            progress(float(ep.t - t_start), t_total, updates)
            next_report = time.monotonic() + PROGRESS_EVERY_S
        n_sat_records = len(sat_t)
        if ep.t > cur[kernels.C_T]:  # epochs at the same time (e.g. GNSS and a constraint) share it
            advance(ep.t)
        elif sigma is not None:
            last["cross"], last["shift"] = None, None  # no step: D = P⁺ of the previous node
        if nodes is not None:
            open_node(ep.t)
        omega_b, f_b = rates()
        dx = update(ep, omega_b, f_b)
        if ep.after is not None:
            dx_after = ep.after(nav, sens, P, omega_b, f_b, apply_pseudo, dx is not None)
            if dx_after is not None:
                dx = dx_after if dx is None else dx + dx_after  # the node's correction: both updates
        if ep.n_sats >= 0 and len(sat_t) == n_sat_records:  # a GNSS epoch that updated nothing: 0 used
            sat_t.append(ep.t)
            sat_n.append(0)
        if nodes is not None:
            nodes.close(P, dx, nav, sens, clock[:2])
            last["P_post"] = P.copy()
        check_health(P, nav, layout, ep.t - t0, s.max_position_sigma_m)
    advance(np.inf)
    if progress is not None:
        progress(t_total, t_total, updates)
    if rows is not None:
        hand_on_rows()
    m = handed + int(cur[kernels.C_OUT])
    n_sats = satellites_per_row(t_rows[:m], np.asarray(sat_t, dtype=float), np.asarray(sat_n, dtype=int))
    innov = log.columns()
    counts = {"tested": tested, "rejected": rejected, "forced_after_streak": forced, "rows_rejected": rows_rejected,
              "ukf_cholesky_repairs": sigma.repairs if sigma else 0,
              "ukf_narrowed_draws": sigma.narrowed if sigma else 0}
    kept = (None,) * 4 if rows is not None else (out_nav[:m], out_pdiag[:m], out_pblk[:m], out_sens[:m])
    return LoopOutput(t_rows[:m], *kept, n_sats, innov, counts,
                      updates, np.asarray(clock_rec).reshape(-1, 1 + len(clock)), threads_used, nodes,
                      np.diag(P).copy())


def satellites_per_row(t_rows: np.ndarray, sat_t: np.ndarray, sat_n: np.ndarray) -> np.ndarray:
    """Satellites used at each output row: those of the GNSS epoch at or before the row (0 when
    that epoch updated nothing), and 0 when no GNSS epoch lies within one GNSS interval before
    the row (outages, missing epochs). The interval is the 75th percentile of the spacing of the
    GNSS epoch times (robust to outages and to velocity-latency epochs)."""
    if not len(sat_t):
        return np.zeros(len(t_rows), dtype=int)
    order = np.argsort(sat_t, kind="stable")
    sat_t, sat_n = sat_t[order], sat_n[order]
    d = np.diff(np.unique(sat_t))
    interval = float(np.percentile(d, 75)) if len(d) else np.inf
    idx = np.searchsorted(sat_t, t_rows, side="right") - 1
    held = sat_n[np.maximum(idx, 0)]
    recent = (idx >= 0) & (t_rows - sat_t[np.maximum(idx, 0)] <= 1.05 * interval)
    return np.where(recent, held, 0)


@lru_cache(maxsize=1024)
def _record_layout(kinds: tuple[str, ...]) -> tuple[list[str], list[int], tuple[int, ...]]:
    """Names and PRNs of an innovation's rows, and where its position/velocity triplets start
    (they are stored in local ENU): the same few layouts come back epoch after epoch."""
    names: list[str] = []
    prns: list[int] = []
    triplets: list[int] = []
    i, n = 0, len(kinds)
    while i < n:
        kind = kinds[i]
        if kind in ("pos", "vel") and i + 2 < n and kinds[i + 2] == kind:
            names += [f"{kind}_{a}" for a in "enu"]
            prns += [-1, -1, -1]
            triplets.append(i)
            i += 3
        else:
            name, _, prn = kind.partition(":")
            names.append(name)
            prns.append(int(prn) if prn else -1)
            i += 1
    return names, prns, tuple(triplets)


class InnovationLog:
    """The innovations of a run as they come (z, the variances diag S, the 3×3 blocks of S of the
    position/velocity triplets and the state's position), made into the log's columns once, at the
    end: the triplets are stored in local ENU at the state's position, rotated all at once."""

    def __init__(self) -> None:
        self.t: list[np.ndarray] = []
        self.names: list[str] = []
        self.prns: list[int] = []
        self.values: list[np.ndarray] = []
        self.var: list[np.ndarray] = []
        self.accepted: list[np.ndarray] = []
        self.rows = 0  # log rows so far
        self.triplet_rows: list[int] = []  # the first log row of each triplet
        self.triplet_S: list[np.ndarray] = []
        self.triplet_r_e: list[np.ndarray] = []

    def add(self, t: float, inn: Innovation, accepted: bool, nav: np.ndarray) -> None:
        names, prns, triplets = _record_layout(tuple(inn.kinds))
        n = len(names)
        self.t.append(np.full(n, t))
        self.names += names
        self.prns += prns
        self.values.append(np.array(inn.z, dtype=float))
        self.var.append(inn.S.diagonal().copy())
        self.accepted.append(np.full(n, accepted))
        for i in triplets:
            self.triplet_rows.append(self.rows + i)
            self.triplet_S.append(inn.S[i : i + 3, i : i + 3].copy())
            self.triplet_r_e.append(nav[0:3].copy())
        self.rows += n

    def columns(self) -> dict[str, np.ndarray]:
        """t, kind, prn, value, sigma, normalized (value/σ; NaN where σ = 0), accepted."""
        if not self.rows:
            return {k: np.zeros(0) for k in ("t", "kind", "prn", "value", "sigma", "normalized", "accepted")}
        value, var = np.concatenate(self.values), np.concatenate(self.var)
        if self.triplet_rows:  # ECEF -> ENU at the state's position: v = C z, diag(C S Cᵀ)
            lat, lon, _ = ecef_to_geodetic(np.array(self.triplet_r_e))
            C = C_e_l(lat, lon)
            rows = np.array(self.triplet_rows)[:, None] + np.arange(3)
            value[rows] = (C @ value[rows][..., None])[..., 0]
            var[rows] = np.einsum("kij,kij->ki", C @ np.array(self.triplet_S), C)
        sigma = np.sqrt(var)
        with np.errstate(divide="ignore", invalid="ignore"):
            normalized = np.where(sigma > 0, value / np.where(sigma > 0, sigma, 1.0), np.nan)
        return {"t": np.concatenate(self.t), "kind": np.array(self.names), "prn": np.array(self.prns),
                "value": value, "sigma": sigma, "normalized": normalized, "accepted": np.concatenate(self.accepted)}
