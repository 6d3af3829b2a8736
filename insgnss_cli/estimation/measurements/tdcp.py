"""Time-differenced carrier phase (TDCP) inside the INS filter: the rover's phase between successive
epochs as a relative-position update, with no base and no ambiguity (it cancels while the receiver
keeps lock).

For satellites s tracked without a slip from epoch k−1 to k, with the phase residual of one epoch
y_s = λL_s − (ρ_s(r_a) − c·dt_s + T_s) (``gnss.rtk.dd.zero_diff``, the Earth rotation in ρ):

    Δy_s = y_s(k) − y_s(k−1) = c·Δdt_r + ε,   between satellites  ∇Δy_s = Δy_s − Δy_ref = ε'

so the receiver clock (and every constant bias: ISBs, ambiguities) cancels. The satellite states of
both epochs come from one ephemeris set, the one chosen at epoch k (``observations.sat_states``):
a new broadcast set in between would otherwise appear as a range jump.

The antenna position at k−1 is a *cloned* state (stochastic cloning, Roumeliotis & Burdick 2002):
after the updates at k−1 the appended states take r_a(k−1) with its full covariance with the INS
(``AppendedStates.clone``); the INS propagates, the clone does not move, so Cov(δx_k, δr_clone)
carries what the INS knows about the motion between the epochs. The rows at k are
z = h(x̂) − y with ∂h/∂r_a(k) = −(e_s − e_ref)(k) and ∂h/∂r_clone = +(e_s − e_ref)(k−1). R: σ_s =
``gnss.tdcp_sigma_m`` / sin(el) per satellite's difference, the reference's shared by every row
(R = diag(σ_s²) + σ_ref² 11ᵀ).

Slips: a flagged loss of lock, a lock-time reset or a Doppler-predicted jump (``gnss.rtk.slips``,
the rtk: thresholds) drops the satellite's pair; so does the INS: a row beyond
``gnss.carrier_slip_sigma`` σ of its prediction (if most rows fail, the reference slipped and the
next highest satellite is tried). Pairs farther apart than 3 median epoch intervals, or with an
epoch between them left out (outages), give no update: the clone restarts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from insgnss_cli.estimation.appended import AppendedStates
from insgnss_cli.estimation.measurements.antenna import antenna_position, antenna_states
from insgnss_cli.estimation.measurements.carrier_log import FLOAT, NONE, CarrierLog, carrier_summary
from insgnss_cli.estimation.measurements.epoch import Epoch
from insgnss_cli.estimation.states import StateLayout
from insgnss_cli.gnss.rtk import dd as ddm
from insgnss_cli.gnss.rtk.engine import RtkSettings
from insgnss_cli.gnss.rtk.observations import build_receiver, omega_of, plan_signals, sat_states
from insgnss_cli.gnss.rtk.slips import detect_slips
from insgnss_cli.schema import SYSTEMS

CLONE = np.arange(3)  # the appended states: the antenna position at the previous epoch


@dataclass(frozen=True)
class TdcpSettings:
    mask_rad: float
    sigma_m: float  # one satellite's time difference at zenith
    slip_sigma: float
    rtk: RtkSettings  # slip thresholds


class TdcpCarrier:
    """The INS filter's TDCP updates on the rover's first-frequency phase (module docstring)."""

    def __init__(self, obs, epochs, eph, glo_eph, layout: StateLayout, lever_b: np.ndarray, s: TdcpSettings,
                 signals: dict[int, bytes] | None = None) -> None:
        systems = tuple(int(x) for x in np.unique(np.asarray(obs["system"])) if int(x) != SYSTEMS["SBAS"])
        plan = plan_signals(obs, obs, systems, (0,), signals)  # the TC's signal of each system first
        self.plan, self.s, self.layout, self.lever = plan, s, layout, lever_b
        rov = build_receiver(obs, epochs, plan, eph, glo_eph)
        self.rov, self.omega, self.lam = rov, omega_of(plan), plan.wavelength[:, 0]
        sl = detect_slips(rov.t, rov.phase, rov.psr, rov.doppler, rov.lli, plan.wavelength, s.rtk.slips, rov.locktime)
        self.slip = sl.slip[:, :, 0]
        # satellite states at k−1 with the ephemeris of epoch k (row k of these arrays)
        prev_r = np.full_like(rov.sat_r, np.nan)
        prev_c = np.full_like(rov.cdt, np.nan)
        if len(rov.t) > 1:
            prev_r[1:], prev_c[1:], _ = sat_states(rov.t[:-1], rov.psr[:-1], plan, eph, glo_eph, select_t=rov.t[1:])
        self.prev_r, self.prev_c = prev_r, prev_c
        dt = np.diff(rov.t)
        self.max_dt_s = 3.0 * float(np.median(dt)) if len(dt) else 0.0
        self.states = AppendedStates(layout.n, len(CLONE))
        self.log = CarrierLog(slips={k: int(v) for k, v in sl.counts.items()})
        self.cloned_k = -1  # the epoch whose antenna the clone holds
        self.sat_id = (plan.system * 100 + plan.prn).astype(np.int64)

    def summary(self, windows: Sequence[tuple[float, float]], t0: float) -> dict:
        return carrier_summary(self.log, "tdcp", windows, t0)

    def epochs(self, t_true: np.ndarray, t_start: float, windows: Sequence[tuple[float, float]],
               imu_dt_s: float) -> list[Epoch]:
        out = []
        for k in range(len(self.rov.t)):
            tk = float(t_true[k])
            if tk < t_start - imu_dt_s or any(a <= tk < b for a, b in windows):
                continue
            # the alignment epoch (within one IMU interval before its sample): its phase at the alignment's
            # time; the alignment used that epoch's single-point position, not its phase
            tk = max(tk, t_start)
            model, after = self._bind(k, tk)
            out.append(Epoch(tk, model, -1, per_row_gate=True, appended=True, after=after))
        return out

    # ------------------------------------------------------------------ one pair
    def _pairs(self, k: int) -> np.ndarray:
        """Satellites with a slip-free phase at k−1 and k, states of one ephemeris, above the mask."""
        rov = self.rov
        if self.cloned_k != k - 1 or k < 1 or not 0 < rov.t[k] - rov.t[k - 1] <= self.max_dt_s:
            return np.zeros(0, dtype=np.int64)
        ok = np.isfinite(rov.phase[k, :, 0]) & np.isfinite(rov.phase[k - 1, :, 0]) & ~self.slip[k]
        ok &= rov.ok_sat[k] & np.isfinite(self.prev_c[k]) & np.isfinite(rov.psr[k, :, 0])
        return np.flatnonzero(ok)

    def _residuals(self, k: int, sats: np.ndarray, r_a: np.ndarray, r_clone: np.ndarray):
        """Δy_s (m), the lines of sight at k and k−1 and the elevations at k of ``sats``."""
        rov = self.rov
        lam = self.lam[sats, None]
        now = ddm.zero_diff(rov.sat_r[k, sats], rov.cdt[k, sats], self.omega[sats], r_a, rov.psr[k, sats, :1],
                            rov.phase[k, sats, :1], lam)
        before = ddm.zero_diff(self.prev_r[k, sats], self.prev_c[k, sats], self.omega[sats], r_clone,
                               rov.psr[k - 1, sats, :1], rov.phase[k - 1, sats, :1], lam)
        return now.phase[:, 0] - before.phase[:, 0], now.los, before.los, now.el

    def _rows(self, k: int, sats: np.ndarray, ref: int, r_a: np.ndarray, Hp: np.ndarray):
        """(z, H, R, kinds) of the between-satellite differences against ``sats[ref]``."""
        return self._differences(sats, self._residuals(k, sats, r_a, self.states.x[CLONE]), ref, Hp)

    def _differences(self, sats: np.ndarray, res: tuple, ref: int, Hp: np.ndarray):
        """:meth:`_rows` from the satellites' :meth:`_residuals` ``res``."""
        dy, e_now, e_before, el = res
        o = np.flatnonzero(np.arange(len(sats)) != ref)
        v = dy[o] - dy[ref]
        de_now, de_before = e_now[o] - e_now[ref], e_before[o] - e_before[ref]
        H = np.hstack((-de_now @ Hp, de_before))  # [INS | clone]
        var = (self.s.sigma_m / np.maximum(np.sin(el), 0.05)) ** 2
        R = np.diag(var[o]) + var[ref]
        return -v, H, R, [f"tdcp:{int(i)}" for i in self.sat_id[sats[o]]]

    def _bind(self, k: int, t: float):
        ctx: dict = {}

        def model(nav, omega_b, clock, sens=None, f_b=None):
            ctx.clear()
            sats = self._pairs(k)
            if len(sats) < 2:
                return None
            r_a, Hp = antenna_position(nav, omega_b, self.lever, sens, f_b, self.layout)
            res = self._residuals(k, sats, r_a, self.states.x[CLONE])
            up = res[3] >= self.s.mask_rad
            sats, res = sats[up], tuple(x[up] for x in res)
            if len(sats) < 2:
                return None
            for ref in np.argsort(-res[3])[:3]:  # the highest first; another when the INS says the reference slipped
                z, H, R, kinds = self._differences(sats, res, int(ref), Hp)
                bad = self._jumped(z, H, R)
                if len(bad) <= len(z) // 2:
                    break
            else:
                self.log.count("ins_reference", 1)
                return None
            if len(bad):
                self.log.count("ins", len(bad))
                keep = np.setdiff1d(np.arange(len(sats)), np.flatnonzero(np.arange(len(sats)) != ref)[bad])
                sats, res, ref = sats[keep], tuple(x[keep] for x in res), int(np.flatnonzero(keep == ref)[0])
                if len(sats) < 2:
                    return None
                z, H, R, kinds = self._differences(sats, res, ref, Hp)
            ctx.update(sats=sats, ref=ref)
            return z, H, R, kinds

        def batch(navs, omega_b, clocks, senss=None, f_b=None):  # the UKF's sigma points (rows of the nominal)
            r_a = np.ascontiguousarray(antenna_states(navs, omega_b, self.lever, senss, f_b)[:, 0:3])
            sats, ref = ctx["sats"], ctx["ref"]
            return np.array([self._rows(k, sats, ref, r, np.zeros((3, self.layout.n)))[0] for r in r_a])

        def after(nav, sens, P, omega_b, f_b, apply, accepted: bool):
            self.log.add(t, FLOAT if ctx and accepted else NONE)
            r_a, Hp = antenna_position(nav, omega_b, self.lever, sens, f_b, self.layout)
            self.states.clone(CLONE, r_a, Hp, P)  # the next pair starts here
            self.cloned_k = k
            return None

        model.batch = batch
        return model, after

    def _jumped(self, z: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
        """Rows beyond ``slip_sigma`` σ of their joint prediction (INS + clone)."""
        Pj, _ = self.states.joint(self.states.P_ins)
        s = np.sum((H @ Pj) * H, axis=1) + np.diag(R)
        return np.flatnonzero(np.abs(z) > self.s.slip_sigma * np.sqrt(s))
