"""Single-point positioning (SPP) from code pseudoranges and Doppler, one fix per epoch, every system.

All epochs are solved at once (numpy stacks of per-epoch normal matrices; no compiled loop: the
numba version cost ~18 s of first-call compilation for no gain at this size, see the README).

1. Position + receiver clock bias (m) + one inter-system bias (ISB, m) per extra system by
   iterated weighted least squares (Gauss-Newton) on P = ρ + c·dt_r [+ ISB_sys] − c·dt_SV + I + T,
   ρ with the Earth-rotation correction. The reference clock is GPS when GPS observations are
   used, else the first system present in code order (schema.SYSTEMS); the ISBs of GLONASS,
   Galileo, BeiDou and QZSS are relative to it (the ``isb_m`` column, NaN for a system absent at
   an epoch; they absorb the inter-system time offsets — GGTO, GPS–BDT, GPS–GLONASS — and the
   receiver's inter-system hardware biases, so no broadcast time-offset term is applied).
   Weights σ_i = σ_zenith / sin(el) (thesis §2.1.4.7, σ_zenith = 6 m); optionally scaled by
   C/N0: σ_i² · 10^((C/N0_ref − C/N0)/10). Elevation mask 10° by default. Klobuchar scaled by
   (f_L1/f)² for the signal's carrier f and Saastamoinen corrections (``corrections.py``).
   Satellite states are computed once for the whole batch at transmit time
   t_tx = t_rx − P/c − dt_SV (``ephemeris.transmit_state``, ``glonass.transmit_state``), with the
   group delay of each system's signal (``group_delay.group_delay_s``). The iteration starts from
   the Earth's centre: a coarse phase without mask and corrections (not counted in ``max_iter``)
   brings every epoch within 1 km, then up to ``max_iter`` full iterations.
2. FDE: global χ² test of the weighted post-fit residuals (n − p dof, p = 3 + systems present,
   false-alarm probability ``p_false_alarm``); on failure, exclude the satellite with the largest
   normalized residual |v_i|/√(Q_v)_ii and repeat while n > p + 1.
3. Velocity + clock drift (m/s, one drift for all systems) from Doppler: range rate = −λ·D with
   the signal's own wavelength (obs ``freq_hz`` when present, else ``gnss.signals``), the exact
   light-time range-rate model ``ephemeris.range_rate``, satellite clock drift, same satellites
   as the position, σ = σ_doppler_zenith / sin(el).

Output (``SppResult.columns``), one row per epoch, the ``/gnss/spp`` group: t (GPS time of the
fix = epoch time tag − clock bias/c), lat, lon (rad), h (m), v_enu, sigma_enu, sigma_v_enu,
clock_bias_m, clock_drift_m_s, gdop, pdop, hdop, vdop (of position + reference clock), n_used,
n_excluded, status, n_used_<system> and isb_m. Positions are NaN when status ≥
STATUS_TOO_FEW_SATS (no fix); velocities are NaN when fewer than 4 usable Dopplers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from insgnss_cli.chi2 import chi2_isf
from insgnss_cli.gnss import corrections as corr
from insgnss_cli.gnss.ephemeris import (
    C_LIGHT,
    range_rate,
    sagnac_rotate,
)
from insgnss_cli.gnss.spp_inputs import ISB_SYSTEMS, N_USED_COLUMNS, Prepared, SppConfig, prepare
from insgnss_cli.nav import earth
from insgnss_cli.schema import SYSTEMS

# Status codes. Codes < STATUS_TOO_FEW_SATS carry a position.
STATUS_OK = 0
STATUS_OK_EXCLUDED = 1
STATUS_OK_UNCHECKED = 2
STATUS_CHI2_FAILED = 3
STATUS_TOO_FEW_SATS = 4
STATUS_NO_EPHEMERIS = 5
STATUS_NOT_CONVERGED = 6
STATUS_BAD_GEOMETRY = 7
STATUS_NAMES: dict[int, str] = {
    STATUS_OK: "ok: fix passed the chi-square test",
    STATUS_OK_EXCLUDED: "ok: fix passed the chi-square test after excluding satellites",
    STATUS_OK_UNCHECKED: "fix without redundancy (4 satellites, + 1 per extra system): not tested",
    STATUS_CHI2_FAILED: "fix failed the chi-square test and no satellite could be excluded (no redundancy left)",
    STATUS_TOO_FEW_SATS: "no fix: fewer than 4 usable satellites (+ 1 per extra system; signal, elevation mask)",
    STATUS_NO_EPHEMERIS: "no fix: fewer than 4 satellites with a valid ephemeris",
    STATUS_NOT_CONVERGED: "no fix: least squares did not converge",
    STATUS_BAD_GEOMETRY: "no fix: singular geometry or GDOP above the limit",
}

@dataclass
class SppResult:
    columns: dict[str, np.ndarray]  # the /gnss/spp group, one row per epoch
    status_names: dict[int, str]
    used: np.ndarray  # (n_obs,) bool: observation row used in its epoch's final fix
    residual_m: np.ndarray  # (n_obs,) post-fit pseudorange residual (NaN when not in the fix)
    r_e: np.ndarray  # (E, 3) ECEF position of the fixes
    cov_e: np.ndarray  # (E, 4, 4) covariance of (r_e, c·dt_r), ECEF, m²
    v_e: np.ndarray  # (E, 3) ECEF velocity
    cov_v_e: np.ndarray  # (E, 4, 4) covariance of (v_e, c·ddt_r), ECEF, m²/s²
    reference_system: int = SYSTEMS["GPS"]  # the system whose clock is clock_bias_m
    isb_m: np.ndarray | None = None  # (E, 4) ISBs of ISB_SYSTEMS (NaN when absent)


_MASK_SKIP, _MASK_FREEZE, _MASK_FROZEN = 0, 1, 2
_MASK_FREEZE_STEP_M = 1000.0  # a step below 1 km leaves elevations good to ~0.01°: fix the mask set
_COARSE_ITER = 20


# --- batched least squares ---------------------------------------------------------------------


def _look(x: np.ndarray, s: np.ndarray, omega: np.ndarray):
    """Rotated satellite positions, ranges, lines of sight, geodetic receiver position, el/az
    for the receiver positions x (K, ≥3) and satellites s (K, M, 3)."""
    r_rot, theta, rho = sagnac_rotate(s, x[:, None, :3], omega)
    d = r_rot - x[:, None, :3]
    lat, lon, hgt = earth.ecef_to_geodetic(np.ascontiguousarray(x[:, :3]))
    sl, cl, sp, cp = np.sin(lon)[:, None], np.cos(lon)[:, None], np.sin(lat)[:, None], np.cos(lat)[:, None]
    east = -sl * d[..., 0] + cl * d[..., 1]
    north = -sp * cl * d[..., 0] - sp * sl * d[..., 1] + cp * d[..., 2]
    up = cp * cl * d[..., 0] + cp * sl * d[..., 1] + sp * d[..., 2]
    el = np.arctan2(up, np.hypot(east, north))
    az = np.mod(np.arctan2(east, north), 2.0 * np.pi)
    return r_rot, theta, rho, d / rho[..., None], lat, lon, hgt, el, az


def _spd_inverse(nm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverses of a stack of symmetric matrices; ok=False where not (numerically) positive definite."""
    k = nm.shape[0]
    ok = np.ones(k, dtype=bool)
    inv = np.full(nm.shape, np.nan)
    if k == 0:
        return ok, inv
    try:
        low = np.linalg.cholesky(nm)
        piv = np.diagonal(low, axis1=1, axis2=2) ** 2 / np.maximum(np.diagonal(nm, axis1=1, axis2=2), 1e-300)
        ok = np.all(piv > 1e-12, axis=1) & np.all(np.isfinite(low), axis=(1, 2))
    except np.linalg.LinAlgError:
        for i in range(k):
            try:
                low_i = np.linalg.cholesky(nm[i])
                d = np.diagonal(low_i) ** 2 / np.maximum(np.diagonal(nm[i]), 1e-300)
                ok[i] = bool(np.all(d > 1e-12))
            except np.linalg.LinAlgError:
                ok[i] = False
    if ok.any():
        inv[ok] = np.linalg.inv(nm[ok])
    return ok, inv


class _Lsq:
    """Batched Gauss-Newton for (r_e, c·dt_r, ISBs) over all epochs."""

    def __init__(self, pr: Prepared, cfg: SppConfig):
        self.pr, self.cfg = pr, cfg
        n_ep, m = pr.valid.shape
        self.x = np.zeros((n_ep, pr.n_par))
        self.active = pr.valid.copy()
        self.used = np.zeros((n_ep, m), dtype=bool)
        self.res = np.full((n_ep, m), np.nan)
        self.sig = np.ones((n_ep, m))
        self.el = np.zeros((n_ep, m))
        self.h = np.zeros((n_ep, m, pr.n_par))
        self.ninv = np.full((n_ep, pr.n_par, pr.n_par), np.nan)
        self.m = np.zeros(n_ep, dtype=np.int64)
        self.n_sys = np.zeros(n_ep, dtype=np.int64)
        self.onehot = (pr.col[..., None] == np.arange(pr.n_par)).astype(float)  # (E, M, P)
        self.onehot[..., :3] = 0.0
        self.onehot[..., 3] = 1.0  # the reference clock is in every row

    def linearize(self, e: np.ndarray, mode: np.ndarray | None, corrections: bool):
        """Design rows, residuals, σ of the active satellites of epochs e at x[e]."""
        pr, cfg, x = self.pr, self.cfg, self.x[e]
        active = self.active[e]
        _, _, rho, los, lat, lon, hgt, el, az = _look(x, pr.sat_r[e], pr.omega[e])
        used = active & np.isfinite(rho)
        if mode is not None:
            below = el < cfg.elevation_mask_rad
            skip = below & (mode == _MASK_SKIP)[:, None]
            freeze = below & (mode == _MASK_FREEZE)[:, None]
            used &= ~(skip | freeze)
            active &= ~freeze
            self.active[e] = active
        sin_el = np.sin(el) if mode is not None else np.ones_like(el)
        corr_m = np.zeros_like(rho)
        if corrections:
            t = np.broadcast_to(pr.t_ep[e][:, None], el.shape)
            if cfg.apply_iono:
                shp = el.shape
                latb, lonb = np.broadcast_to(lat[:, None], shp), np.broadcast_to(lon[:, None], shp)
                iono = corr.klobuchar_delay(latb, lonb, el, az, t, pr.alpha, pr.beta)
                corr_m += np.where(used, iono * pr.iono_scale[e], 0.0)
            if cfg.apply_tropo:
                tropo = corr.tropo_delay(np.broadcast_to(lat[:, None], el.shape),
                                         np.broadcast_to(hgt[:, None], el.shape), el, cfg.rel_humidity)
                corr_m += np.where(used, tropo, 0.0)
        var = (cfg.sigma_zenith_m / np.maximum(sin_el, 1e-6)) ** 2  # σ = σ_zenith / sin(el), thesis §2.1.4.7
        if cfg.cn0_weighting:
            cn0 = pr.cn0[e]
            var = var * np.where(np.isfinite(cn0), 10.0 ** ((cfg.cn0_ref_dbhz - cn0) / 10.0), 1.0)
        h = self.onehot[e].copy()
        h[..., :3] = -los
        clk = np.sum(h[..., 3:] * x[:, None, 3:], axis=-1)
        res = pr.psr[e] - (rho + clk - pr.cdt[e] + corr_m)
        self.h[e] = np.where(used[..., None], h, 0.0)
        self.res[e] = np.where(used, res, np.nan)
        self.sig[e] = np.sqrt(var)
        self.el[e] = el
        self.used[e] = used
        self.m[e] = used.sum(axis=1)
        return used

    def normal(self, e: np.ndarray):
        """Normal equations; a clock column no used row touches is fixed at 0 (unit diagonal)."""
        w = np.where(self.used[e], 1.0 / self.sig[e] ** 2, 0.0)
        h = self.h[e]
        nm = np.einsum("emi,em,emj->eij", h, w, h)
        b = np.einsum("emi,em->ei", h, w * np.nan_to_num(self.res[e]))
        touched = np.einsum("emi,em->ei", np.abs(h), w) > 0
        p = self.pr.n_par
        isb_present = touched[:, 4:]
        ref_present = np.any(self.used[e] & (self.pr.col[e] == 3), axis=1)
        self.n_sys[e] = ref_present + isb_present.sum(axis=1)
        diag = np.zeros((len(e), p))
        diag[:, 4:] = np.where(isb_present, 0.0, 1.0)  # a column nothing touches: fixed at 0
        orphan = np.flatnonzero(~ref_present & isb_present.any(axis=1))
        if len(orphan):  # reference system absent: the first ISB present is fixed at 0
            first = 4 + np.argmax(isb_present[orphan], axis=1)
            diag[orphan, first] = 1e6 * np.maximum(np.trace(nm[orphan], axis1=1, axis2=2), 1.0)
        nm = nm + diag[:, :, None] * np.eye(p)[None]
        fix = diag > 0
        return nm, b, fix

    def solve(self, e: np.ndarray) -> np.ndarray:
        """Gauss-Newton on epochs e from x[e]: returns their status."""
        cfg = self.cfg
        status = np.full(len(e), STATUS_NOT_CONVERGED, dtype=np.int64)
        # coarse phase from wherever x is: no mask, no corrections, until a step < 1 km
        run = np.arange(len(e))
        for _ in range(_COARSE_ITER):
            if not len(run):
                break
            ee = e[run]
            saved = self.active[ee].copy()
            self.linearize(ee, None, False)
            self.active[ee] = saved
            nm, b, _ = self.normal(ee)
            ok, ninv = _spd_inverse(nm)
            ok &= self.m[ee] >= self.n_sys[ee] + 3
            dx = np.einsum("eij,ej->ei", np.nan_to_num(ninv), b)
            self.x[ee] += np.where(ok[:, None], dx, 0.0)
            small = np.sum(np.abs(dx[:, :3]), axis=1) < _MASK_FREEZE_STEP_M
            run = run[ok & ~small]
        mode = np.full(len(e), _MASK_SKIP)
        run = np.arange(len(e))
        for _ in range(int(cfg.max_iter)):
            if not len(run):
                break
            ee = e[run]
            self.linearize(ee, mode[run], True)
            nm, b, _ = self.normal(ee)
            few = self.m[ee] < np.maximum(self.n_sys[ee] + 3, 4)
            ok, ninv = _spd_inverse(nm)
            status[run[few]] = STATUS_TOO_FEW_SATS
            status[run[~few & ~ok]] = STATUS_BAD_GEOMETRY
            go = ~few & ok
            run, ee, ninv, b = run[go], ee[go], ninv[go], b[go]
            dx = np.einsum("eij,ej->ei", ninv, b)
            self.x[ee] += dx
            self.ninv[ee] = ninv
            step = np.sqrt(np.sum(dx[:, :3] ** 2, axis=1)) + np.sum(np.abs(dx[:, 3:]), axis=1)
            done = step < cfg.tol_m
            if done.any():
                d = ee[done]
                self.res[d] -= np.einsum("emi,ei->em", self.h[d], dx[done])  # post-fit v = y − H dx
                status[run[done]] = STATUS_OK
            near = step < _MASK_FREEZE_STEP_M
            mode[run] = np.where(near, np.where(mode[run] == _MASK_SKIP, _MASK_FREEZE, _MASK_FROZEN), mode[run])
            run = run[~done]
        return status


def _fix_all(pr: Prepared, cfg: SppConfig):
    """Position fixes with the χ² test and exclusion loop for every epoch."""
    lsq = _Lsq(pr, cfg)
    n_ep = len(pr.t_ep)
    status = np.full(n_ep, STATUS_TOO_FEW_SATS, dtype=np.int64)
    n_excl = np.zeros(n_ep, dtype=np.int64)
    n_max = int(max(pr.counts.max(initial=0), 5))
    chi2_thr = np.concatenate(([np.inf], chi2_isf(cfg.p_false_alarm, np.arange(1, n_max + 1))))
    todo = np.flatnonzero(pr.counts >= 4)
    while len(todo):
        st = lsq.solve(todo)
        status[todo] = st
        ok = todo[st == STATUS_OK]
        dof = lsq.m[ok] - (lsq.n_sys[ok] + 3)
        w_res = np.where(lsq.used[ok], lsq.res[ok] / lsq.sig[ok], 0.0)
        t2 = np.sum(np.nan_to_num(w_res) ** 2, axis=1)
        unchecked = dof == 0
        passed = ~unchecked & (t2 <= chi2_thr[np.clip(dof, 0, n_max)])
        status[ok[unchecked]] = STATUS_OK_UNCHECKED
        status[ok[passed]] = np.where(n_excl[ok[passed]] == 0, STATUS_OK, STATUS_OK_EXCLUDED)
        failed = ok[~unchecked & ~passed]
        can = (dof[~unchecked & ~passed] >= 2) & bool(cfg.fde)
        status[failed] = STATUS_CHI2_FAILED
        todo = failed[can]
        if len(todo):  # w-test: exclude the largest |v_i| / √(σ_i² − h_i N⁻¹ h_iᵀ)
            h, ninv = lsq.h[todo], lsq.ninv[todo]
            q = lsq.sig[todo] ** 2 - np.einsum("emi,eij,emj->em", h, ninv, h)
            wt = np.abs(np.nan_to_num(lsq.res[todo])) / np.sqrt(np.maximum(q, 1e-12 * lsq.sig[todo] ** 2))
            worst = np.argmax(np.where(lsq.used[todo], wt, -1.0), axis=1)
            lsq.active[todo, worst] = False
            n_excl[todo] += 1
    # DOPs (position + reference clock block of the unweighted inverse) and the GDOP limit
    fix = status < STATUS_TOO_FEW_SATS
    q = np.full((n_ep, 4, 4), np.nan)
    e = np.flatnonzero(fix)
    if len(e):
        sig_saved = lsq.sig[e].copy()
        lsq.sig[e] = 1.0
        nm, _, _ = lsq.normal(e)
        lsq.sig[e] = sig_saved
        okq, qq = _spd_inverse(nm)
        q[e] = qq[:, :4, :4]
        bad = ~okq | ~(np.sqrt(np.trace(q[e], axis1=1, axis2=2)) <= cfg.max_gdop)
        status[e[bad]] = STATUS_BAD_GEOMETRY
    no_eph = (pr.counts < 4) & (pr.n_observed >= 4)
    status[(status == STATUS_TOO_FEW_SATS) & no_eph] = STATUS_NO_EPHEMERIS
    return lsq, status, n_excl, q


def _velocity(pr: Prepared, cfg: SppConfig, lsq: _Lsq, fix: np.ndarray):
    """Velocity and c·clock drift by LSQ on range rates (−λ·D) with the exact model
    ``ephemeris.range_rate``; one drift for all systems. Returns (v (E, 4), cov (E, 4, 4))."""
    n_ep = len(pr.t_ep)
    v_out, cov_out = np.full((n_ep, 4), np.nan), np.full((n_ep, 4, 4), np.nan)
    e = np.flatnonzero(fix)
    if not len(e):
        return v_out, cov_out
    x = lsq.x[e]
    r_rot, theta, _ = sagnac_rotate(pr.sat_r[e], x[:, None, :3], pr.omega[e])
    c, s = np.cos(theta), np.sin(theta)
    vs = pr.sat_v[e]
    v_rot = np.stack((c * vs[..., 0] + s * vs[..., 1], -s * vs[..., 0] + c * vs[..., 1], vs[..., 2]), axis=-1)
    rate0, d_dv = range_rate(r_rot, v_rot, np.broadcast_to(x[:, None, :3], r_rot.shape), 0.0, pr.omega[e])
    use = lsq.used[e] & np.isfinite(pr.rr[e])
    y = pr.rr[e] + pr.cddt[e] - rate0  # ρ̇ = rate0 + (∂ρ̇/∂v_r)·v_r
    h = np.concatenate((d_dv, np.ones(d_dv.shape[:-1] + (1,))), axis=-1)
    w = np.where(use, (np.sin(lsq.el[e]) / cfg.sigma_doppler_zenith_m_s) ** 2, 0.0)
    h = np.where(use[..., None], h, 0.0)
    nm = np.einsum("emi,em,emj->eij", h, w, h)
    b = np.einsum("emi,em->ei", h, w * np.where(use, y, 0.0))
    ok, cov = _spd_inverse(nm)
    ok &= use.sum(axis=1) >= 4
    v_out[e[ok]] = np.einsum("eij,ej->ei", cov[ok], b[ok])
    cov_out[e[ok]] = cov[ok]
    return v_out, cov_out


# --- batch front end --------------------------------------------------------------------------


def spp_batch(
    obs: Mapping[str, np.ndarray],
    epochs: Mapping[str, np.ndarray],
    eph: Mapping[str, np.ndarray] | None,
    iono_alpha: np.ndarray | None = None,
    iono_beta: np.ndarray | None = None,
    config: SppConfig | None = None,
    glonass_eph: Mapping[str, np.ndarray] | None = None,
) -> SppResult:
    """SPP + Doppler velocity for every epoch of trial-style arrays.

    ``obs``: ``gnss/obs`` columns (epoch, t, system, prn, signal, psr, doppler, cn0, optional
    code_lock, glo_freq, freq_hz); ``epochs``: ``gnss/epochs`` (t; rows of obs grouped by their
    ``epoch`` index); ``eph``: ``gnss/ephemeris`` columns (Keplerian systems);
    ``glonass_eph``: ``gnss/glonass_ephemeris`` columns; ``iono_alpha``/``iono_beta``:
    Klobuchar parameters (``corrections.KLOBUCHAR_DEFAULT_*`` when None).
    """
    cfg = config or SppConfig()
    pr = prepare(obs, epochs, eph, iono_alpha, iono_beta, cfg, glonass_eph)
    lsq, status, n_excl, q = _fix_all(pr, cfg)
    fix = status < STATUS_TOO_FEW_SATS
    n_ep = len(pr.t_ep)
    x = np.where(fix[:, None], lsq.x, np.nan)
    p_pos = np.where(fix[:, None, None], lsq.ninv[:, :4, :4], np.nan)
    q = np.where(fix[:, None, None], q, np.nan)
    v, p_vel = _velocity(pr, cfg, lsq, fix)
    used = np.where(fix[:, None], lsq.used, False)
    n_used = np.where(status == STATUS_NO_EPHEMERIS, 0, lsq.m)
    used_obs = np.zeros(len(obs["psr"]), dtype=bool)
    res_obs = np.full(len(obs["psr"]), np.nan)
    if len(pr.rows):
        used_obs[pr.rows] = used[pr.ep, pr.slot]
        res_obs[pr.rows] = np.where(used_obs[pr.rows], lsq.res[pr.ep, pr.slot], np.nan)
    isb = np.full((n_ep, len(ISB_SYSTEMS)), np.nan)
    for j, sysc in enumerate(pr.isb_systems):
        present = np.any(used & (pr.sysv == sysc), axis=1)
        isb[:, ISB_SYSTEMS.index(sysc)] = np.where(present & fix, lsq.x[:, 4 + j], np.nan)
    cols = _columns(pr.t_ep, x, p_pos, q, v, p_vel, n_used, n_excl, status)
    for sysc, name in N_USED_COLUMNS.items():
        cols[name] = np.sum(used & (pr.sysv == sysc), axis=1).astype(np.int16)
    cols["isb_m"] = isb
    return SppResult(cols, dict(STATUS_NAMES), used_obs, res_obs, x[:, :3], p_pos, v[:, :3], p_vel,
                     pr.ref, isb)


def residuals_at(
    obs: Mapping[str, np.ndarray],
    epochs: Mapping[str, np.ndarray],
    eph: Mapping[str, np.ndarray] | None,
    r_rx_e: np.ndarray,
    iono_alpha: np.ndarray | None = None,
    iono_beta: np.ndarray | None = None,
    config: SppConfig | None = None,
    glonass_eph: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Corrected pseudorange residuals at given receiver positions ((E, 3), one per epoch).

    The same measurement model as the fix (satellite clock, Sagnac, Klobuchar, troposphere);
    each epoch's receiver clock of each system is that system's weighted mean residual. Returns
    one value per obs row (NaN where not used: other signal, below the mask, no ephemeris).
    """
    cfg = config or SppConfig()
    pr = prepare(obs, epochs, eph, iono_alpha, iono_beta, cfg, glonass_eph)
    out = np.full(len(obs["psr"]), np.nan)
    r = np.broadcast_to(np.asarray(r_rx_e, dtype=float), (len(pr.t_ep), 3))
    e = np.flatnonzero(np.all(np.isfinite(r), axis=1) & (pr.counts > 0))
    if not len(e) or not len(pr.rows):
        return out
    lsq = _Lsq(pr, cfg)
    lsq.x[e, :3] = r[e]
    lsq.linearize(e, np.full(len(e), _MASK_SKIP), True)
    used = lsq.used[e]
    res = np.where(used, lsq.res[e], 0.0)
    w = np.where(used, 1.0 / lsq.sig[e] ** 2, 0.0)
    col = pr.col[e]
    clock = np.zeros(res.shape)
    for c in np.unique(col):
        sel = col == c
        num = np.sum(np.where(sel, w * res, 0.0), axis=1)
        den = np.sum(np.where(sel, w, 0.0), axis=1)
        clock = np.where(sel, (num / np.where(den > 0, den, 1.0))[:, None], clock)
    full = np.full(pr.valid.shape, np.nan)
    full[e] = np.where(used, res - clock, np.nan)
    out[pr.rows] = full[pr.ep, pr.slot]
    return out


def _to_enu(c_e_l: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """ENU covariance C P Cᵀ of the 3×3 position block of (E, 4, 4) covariances."""
    return c_e_l @ cov[:, :3, :3] @ np.swapaxes(c_e_l, -1, -2)


def _diag_sqrt(m: np.ndarray) -> np.ndarray:
    return np.sqrt(np.diagonal(m, axis1=-2, axis2=-1))


def _columns(t_ep, x, p_pos, q, v, p_vel, n_used, n_excl, status) -> dict[str, np.ndarray]:
    """The /gnss/spp columns from the per-epoch states and covariances (ECEF → ENU)."""
    fix = status < STATUS_TOO_FEW_SATS
    lat, lon, h = np.full(len(t_ep), np.nan), np.full(len(t_ep), np.nan), np.full(len(t_ep), np.nan)
    if fix.any():
        lat[fix], lon[fix], h[fix] = earth.ecef_to_geodetic(x[fix, :3])
    c_e_l = earth.C_e_l(np.nan_to_num(lat), np.nan_to_num(lon))
    q_enu = _to_enu(c_e_l, q)
    clock_bias = x[:, 3]
    return {
        "t": np.where(fix, t_ep - np.nan_to_num(clock_bias) / C_LIGHT, t_ep),
        "lat": lat, "lon": lon, "h": h,
        "v_enu": np.einsum("eij,ej->ei", c_e_l, v[:, :3]),
        "sigma_enu": _diag_sqrt(_to_enu(c_e_l, p_pos)),
        "sigma_v_enu": _diag_sqrt(_to_enu(c_e_l, p_vel)),
        "clock_bias_m": clock_bias, "clock_drift_m_s": v[:, 3],
        "gdop": np.sqrt(np.trace(q, axis1=1, axis2=2)),
        "pdop": np.sqrt(np.trace(q_enu, axis1=1, axis2=2)),
        "hdop": np.sqrt(q_enu[:, 0, 0] + q_enu[:, 1, 1]),
        "vdop": np.sqrt(q_enu[:, 2, 2]),
        "n_used": n_used.astype(np.int16), "n_excluded": n_excl.astype(np.int16),
        "status": status.astype(np.int8),
    }  # fmt: skip


def has_fix(status: np.ndarray) -> np.ndarray:
    """True where the status code carries a position."""
    return np.asarray(status) < STATUS_TOO_FEW_SATS
