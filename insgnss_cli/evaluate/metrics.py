"""Errors of a solution against a reference, and the statistics reported on them.

All inputs are plain column dicts (``schema.Group.columns``) of the ``solution``, ``reference`` and
``solution/innovations`` groups; everything here is SI (m, m/s, rad, GPS seconds). Errors are
*solution minus reference*, compared at the reference times (thesis §5.5 "root mean square
differences"), position and velocity in the local ENU frame of the reference point.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

from insgnss_cli.chi2 import chi2_ppf
from insgnss_cli.errors import InputError
from insgnss_cli.nav.earth import C_e_l, geodetic_to_ecef
from insgnss_cli.nav.frames import euler_to_C_b_l

Columns = Mapping[str, np.ndarray]

NO_SAMPLES_NOTE = "no reference samples inside the window"
PER_PRN_KINDS = ("psr", "dopp")  # innovation kinds broken down per satellite


# ---------------------------------------------------------------------------------------------
# small numeric helpers


def wrap_pi(angle: np.ndarray | float) -> np.ndarray:
    """Angle wrapped to [-pi, pi)."""
    return np.mod(np.asarray(angle, dtype=float) + np.pi, 2.0 * np.pi) - np.pi


def interp_columns(t_new: np.ndarray, t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``y`` (N,) or (N, k) sampled at increasing ``t`` to ``t_new``."""
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        return np.interp(t_new, t, y)
    return np.column_stack([np.interp(t_new, t, y[:, i]) for i in range(y.shape[1])])


def interp_angle(t_new: np.ndarray, t: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Wrapping-aware interpolation of an angle series: unwrap, interpolate linearly, wrap to [0, 2 pi)."""
    return np.mod(np.interp(t_new, t, np.unwrap(np.asarray(angle, dtype=float))), 2.0 * np.pi)


def C_l_e(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """ENU -> ECEF rotation (N, 3, 3), the transpose of eq. 2.18."""
    return np.swapaxes(C_e_l(lat, lon), -1, -2)


def to_local_enu(lat: np.ndarray, lon: np.ndarray, h: np.ndarray, origin: Sequence[float]) -> np.ndarray:
    """East/north/up (N, 3) [m] of geodetic points in the tangent frame at ``origin`` = (lat0, lon0, h0)."""
    lat0, lon0, h0 = origin
    d_e = geodetic_to_ecef(lat, lon, h) - geodetic_to_ecef(lat0, lon0, h0)
    return d_e @ C_e_l(lat0, lon0).T  # d_l = C_e_l d_e, row-wise


def _rotate(C: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Row-wise ``C[i] @ v[i]`` for C (N, 3, 3), v (N, 3) or (3,)."""
    return np.einsum("nij,nj->ni", C, np.broadcast_to(v, (C.shape[0], 3)))


# ---------------------------------------------------------------------------------------------
# error series


@dataclass(frozen=True)
class ErrorSeries:
    """Solution minus reference at the reference times inside the solution span.

    ``pos_enu``/``vel_enu`` are in the ENU frame of the reference point [m, m/s]; ``att`` holds the
    roll, pitch and heading differences [rad] wrapped to [-pi, pi) (NaN where the reference has no
    attitude). The ``sigma_*`` are the solution's 1-sigma values interpolated to ``t``, the
    ``corr_*`` (optional) its correlation coefficients (ρ01, ρ02, ρ12) of the same three blocks.
    ``t_start`` is the first solution epoch: the origin of ``skip_s``.
    """

    t: np.ndarray
    pos_enu: np.ndarray
    vel_enu: np.ndarray
    att: np.ndarray
    sigma_pos_enu: np.ndarray
    sigma_v_enu: np.ndarray
    sigma_rph: np.ndarray
    t_start: float
    corr_pos_enu: np.ndarray | None = None
    corr_v_enu: np.ndarray | None = None
    corr_rph: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    @classmethod
    def empty(cls) -> ErrorSeries:
        """A series without epochs (no reference): every statistic of it is NaN."""
        z = np.zeros((0, 3))
        return cls(np.zeros(0), z, z, z, z, z, z, float("nan"))

    def select(self, mask: np.ndarray) -> ErrorSeries:
        """The epochs where ``mask`` is true."""
        arrays = {f.name: getattr(self, f.name)[mask] for f in fields(self)
                  if f.name != "t_start" and getattr(self, f.name) is not None}
        return replace(self, **arrays)

    def after(self, skip_s: float) -> ErrorSeries:
        """Drop the first ``skip_s`` seconds after the solution start (filter convergence)."""
        return self.select(self.t >= self.t_start + skip_s) if skip_s > 0 else self

    @property
    def horizontal(self) -> np.ndarray:
        """Horizontal position error magnitude [m]."""
        return np.hypot(self.pos_enu[:, 0], self.pos_enu[:, 1])


def _reference_times(t_sol: np.ndarray, t_ref: np.ndarray, max_gap_s: float | None) -> np.ndarray:
    """Mask of reference epochs inside the solution span (and not inside a solution gap)."""
    inside = (t_ref >= t_sol[0]) & (t_ref <= t_sol[-1])
    if max_gap_s is not None and len(t_sol) > 1:
        i = np.clip(np.searchsorted(t_sol, t_ref, side="right"), 1, len(t_sol) - 1)
        exact = t_sol[i - 1] == t_ref
        inside &= exact | (t_sol[i] - t_sol[i - 1] <= max_gap_s)
    return inside


def _lever_offset_e(solution: Columns, lever_arm_b: np.ndarray | None) -> np.ndarray:
    """ECEF offset (N, 3) solution point -> reference point, ``C_l_e C_b_l l_b`` (lever arm, thesis §4.2)."""
    n = len(solution["t"])
    if lever_arm_b is None or not np.any(lever_arm_b):
        return np.zeros((n, 3))
    C_b_l = euler_to_C_b_l(solution["roll"], solution["pitch"], solution["heading"])
    return _rotate(C_l_e(solution["lat"], solution["lon"]) @ C_b_l, np.asarray(lever_arm_b, dtype=float))


def _sigma(columns: Columns, name: str, t_new: np.ndarray, t: np.ndarray) -> np.ndarray:
    if name not in columns:
        return np.full((len(t_new), 3), np.nan)
    return interp_columns(t_new, t, columns[name])


def _corr(columns: Columns, name: str, t_new: np.ndarray, t: np.ndarray) -> np.ndarray | None:
    return interp_columns(t_new, t, columns[name]) if name in columns else None


EVAL_CHUNK = 20000  # reference epochs per block of :func:`errors_vs_reference` (bounded temporaries)


def errors_vs_reference(
    solution: Columns,
    reference: Columns,
    lever_arm_b: Sequence[float] | np.ndarray | None = None,
    max_gap_s: float | None = None,
) -> ErrorSeries:
    """Solution minus reference at the reference epochs inside the solution span (no extrapolation).

    Position and velocity are interpolated linearly in ECEF (linear interpolation commutes with the
    affine map to any fixed local frame, so this is linear interpolation in a local frame); roll,
    pitch and heading are unwrapped before interpolation. ``lever_arm_b`` (body x right, y forward,
    z up) goes from the solution point to the reference point: ``r_ref = r_sol + C_b_e l_b`` and
    ``v_ref = v_sol + d/dt(C_b_e l_b)`` (thesis §4.2), the rate taken by finite differences of the
    offset. ``max_gap_s`` drops reference epochs that fall inside a longer gap of the solution.
    Computed in blocks of :data:`EVAL_CHUNK` reference epochs (bounded temporaries).
    """
    t_sol = np.asarray(solution["t"], dtype=float)
    if len(t_sol) == 0 or np.any(np.diff(t_sol) <= 0):
        raise ValueError("solution times must be non-empty and strictly increasing")
    t_ref = np.asarray(reference["t"], dtype=float)
    keep = _reference_times(t_sol, t_ref, max_gap_s)
    keep &= np.isfinite(reference["lat"]) & np.isfinite(reference["lon"]) & np.isfinite(reference["h"])
    if not keep.any():
        raise InputError("no reference epoch inside the solution time span", where="reference")
    rows = np.flatnonzero(keep)
    t = t_ref[rows]
    lever = None if lever_arm_b is None else np.asarray(lever_arm_b, dtype=float)
    out = {"pos_enu": np.empty((len(t), 3)), "vel_enu": np.empty((len(t), 3)), "att": np.empty((len(t), 3))}
    for name in ("sigma_pos_enu", "sigma_v_enu", "sigma_rph", "corr_pos_enu", "corr_v_enu", "corr_rph"):
        if name in solution or name.startswith("sigma"):  # interpolated at the solution's precision (float32 σ's)
            dtype = np.float32 if name in solution and np.asarray(solution[name]).dtype == np.float32 else float
            out[name] = np.empty((len(t), 3), dtype)
    for a in range(0, len(t), EVAL_CHUNK):
        b = min(a + EVAL_CHUNK, len(t))
        # the solution rows around these epochs, two more each side (the central differences of the lever rate)
        lo = max(0, int(np.searchsorted(t_sol, t[a], side="right")) - 3)
        hi = min(len(t_sol), int(np.searchsorted(t_sol, t[b - 1], side="left")) + 3)
        sol = {k: v[lo:hi] for k, v in solution.items() if np.ndim(v) and len(v) == len(t_sol)}
        ref = {k: np.asarray(reference[k])[rows[a:b]] for k in ("lat", "lon", "h", "v_enu", "roll", "pitch", "heading")}
        for name, block in _errors_block(sol, ref, t[a:b], lever).items():
            if name in out:
                out[name][a:b] = block
    return ErrorSeries(t=t, t_start=float(t_sol[0]), corr_pos_enu=out.pop("corr_pos_enu", None),
                       corr_v_enu=out.pop("corr_v_enu", None), corr_rph=out.pop("corr_rph", None), **out)


def _errors_block(solution: Columns, ref: Columns, t: np.ndarray, lever_arm_b: np.ndarray | None) -> dict:
    """:func:`errors_vs_reference` for reference epochs ``t`` inside the span of the solution rows given."""
    t_sol = np.asarray(solution["t"], dtype=float)
    offset_e = _lever_offset_e(solution, lever_arm_b)
    rate_e = np.gradient(offset_e, t_sol, axis=0) if len(t_sol) > 1 else np.zeros_like(offset_e)
    r_sol_e = geodetic_to_ecef(solution["lat"], solution["lon"], solution["h"]) + offset_e
    v_sol_e = _rotate(C_l_e(solution["lat"], solution["lon"]), solution["v_enu"]) + rate_e
    C_e_l_ref = C_e_l(ref["lat"], ref["lon"])
    d_e = interp_columns(t, t_sol, r_sol_e) - geodetic_to_ecef(ref["lat"], ref["lon"], ref["h"])
    out = {
        "pos_enu": _rotate(C_e_l_ref, d_e),  # eq. 2.18: delta r_l = C_e_l delta r_e
        "vel_enu": _rotate(C_e_l_ref, interp_columns(t, t_sol, v_sol_e)) - ref["v_enu"],
        "att": np.column_stack([wrap_pi(interp_angle(t, t_sol, solution[k]) - np.asarray(ref[k], float))
                                for k in ("roll", "pitch", "heading")]),
    }
    for name in ("sigma_pos_enu", "sigma_v_enu", "sigma_rph"):
        out[name] = _sigma(solution, name, t, t_sol)
    for name in ("corr_pos_enu", "corr_v_enu", "corr_rph"):
        out[name] = _corr(solution, name, t, t_sol)
    return out


# ---------------------------------------------------------------------------------------------
# per-component statistics (NaN samples ignored; a component without finite samples gives NaN)


def _columnwise(fn: Callable[[np.ndarray], float], x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    cols = (x[:, None] if x.ndim == 1 else x).T
    out = np.array([fn(c[np.isfinite(c)]) if np.isfinite(c).any() else np.nan for c in cols])
    return out if x.ndim > 1 else out[0]


def rms(x: np.ndarray) -> np.ndarray:
    """Root mean square per column: ``sqrt(mean(x^2))``."""
    return _columnwise(lambda c: float(np.sqrt(np.mean(c * c))), x)


def max_abs(x: np.ndarray) -> np.ndarray:
    """Largest absolute value per column."""
    return _columnwise(lambda c: float(np.max(np.abs(c))), x)


def p95_abs(x: np.ndarray) -> np.ndarray:
    """95th percentile of the absolute value per column."""
    return _columnwise(lambda c: float(np.percentile(np.abs(c), 95.0)), x)


def norm_3d(x: np.ndarray) -> np.ndarray:
    """Row-wise Euclidean norm of (N, 3) errors: its RMS is the 3D RMS, ``sqrt(sum_i rms_i^2)``."""
    return np.linalg.norm(np.asarray(x, dtype=float), axis=1)


# ---------------------------------------------------------------------------------------------
# GNSS outages


@dataclass(frozen=True)
class OutageDrift:
    """Largest position error inside one GNSS outage window [GPS s] (NaN when it has no samples)."""

    start: float
    end: float
    samples: int
    max_horizontal_m: float
    max_vertical_m: float
    note: str = ""


def outage_drift(errors: ErrorSeries, windows: Iterable[Sequence[float]]) -> list[OutageDrift]:
    """Per outage window ``[start, end]`` (GPS s): max horizontal and vertical position error inside it."""
    out = []
    for start, end in windows:
        m = (errors.t >= start) & (errors.t <= end)
        if not m.any():
            out.append(OutageDrift(float(start), float(end), 0, np.nan, np.nan, NO_SAMPLES_NOTE))
            continue
        out.append(
            OutageDrift(
                float(start),
                float(end),
                int(m.sum()),
                float(max_abs(errors.horizontal[m])),
                float(max_abs(errors.pos_enu[m, 2])),
            )
        )
    return out


def window_horizontal_rms(errors: ErrorSeries | None, windows: Iterable[Sequence[float]]) -> list[float | None]:
    """Per window ``[start, end)`` (GPS s): RMS of the horizontal position error at the reference
    epochs inside it (None without a reference or without epochs there)."""
    out: list[float | None] = []
    for start, end in windows:
        if errors is None:
            out.append(None)
            continue
        m = (errors.t >= start) & (errors.t < end)
        out.append(float(rms(errors.horizontal[m])) if m.any() else None)
    return out


def visibility_windows_report(visibility, errors: ErrorSeries | None, t0: float) -> list[dict]:
    """``report.visibility_windows``: each ``gnss.visibility`` window with the horizontal RMS of a
    solution (its ``errors``) against the reference inside it."""
    wins = [(t0 + w.start_s, t0 + w.end_s) for w in visibility]
    rms_m = window_horizontal_rms(errors, wins)
    return [{"start_s": w.start_s, "end_s": w.end_s, "max_satellites": w.max_satellites, "horizontal_rms_m": rms_m[k]}
            for k, w in enumerate(visibility)]


def outage_drift_rms(drifts: Sequence[OutageDrift]) -> float:
    """RMS over outages of the per-outage max horizontal drift (outages without samples left out)."""
    return float(rms(np.array([d.max_horizontal_m for d in drifts], dtype=float))) if drifts else float("nan")


# ---------------------------------------------------------------------------------------------
# consistency: NEES


NEES_CHUNK = 65536  # epochs per linear solve in :func:`nees`


def nees(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Normalized estimation error squared ``e_k^T P_k^-1 e_k`` per epoch; err (N, k), cov (N, k, k).

    Epochs with a non-finite error or a singular covariance (a block known exactly) give NaN.
    """
    err = np.asarray(err, dtype=float)
    cov = np.asarray(cov, dtype=float)
    out = np.full(len(err), np.nan)
    for a in range(0, len(err), NEES_CHUNK):  # in chunks: the solver's copies stay small
        e, c = err[a : a + NEES_CHUNK], cov[a : a + NEES_CHUNK]
        ok = np.isfinite(e).all(axis=1) & np.isfinite(c).all(axis=(1, 2))
        if ok.any():
            out[a : a + NEES_CHUNK][ok] = _quadratic_form_inv(c[ok], e[ok])
    return out


def _quadratic_form_inv(cov: np.ndarray, err: np.ndarray) -> np.ndarray:
    """eᵀ P⁻¹ e per row by one batched solve; when some P is singular, by the eigen-decomposition
    of every P, NaN where its smallest eigenvalue is ≤ 1e-12 × the largest (undefined there)."""
    try:
        return np.sum(err * np.linalg.solve(cov, err[..., None])[..., 0], axis=1)
    except np.linalg.LinAlgError:
        vals, vecs = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, 1, 2)))
        proj = np.einsum("nij,ni->nj", vecs, err)
        regular = vals[:, 0] > 1e-12 * np.abs(vals[:, -1])
        q = np.sum(proj**2 / np.where(regular[:, None], vals, 1.0), axis=1)
        return np.where(regular, q, np.nan)


def nees_from_sigma(err: np.ndarray, sigma: np.ndarray, corr: np.ndarray | None = None) -> np.ndarray:
    """NEES from 1-sigma values (N, 3) and, when given, the correlation coefficients (N, 3) in the
    order (ρ01, ρ02, ρ12): ``e^T P^-1 e`` with ``P_ij = ρ_ij σ_i σ_j``. Without ``corr`` the covariance
    is diagonal, ``sum_i (e_i / sigma_i)^2``. sigma <= 0 counts as unknown (NaN).

    A diagonal NEES of correlated errors is not chi2(dof) distributed: pass ``corr`` when the
    filter's covariance has off-diagonal terms (e.g. roll/heading after a turn).
    """
    out = np.empty(len(err))
    for a in range(0, len(err), NEES_CHUNK):  # covariances built a block at a time (memory)
        sl = slice(a, a + NEES_CHUNK)
        sig = np.asarray(sigma[sl], dtype=float)
        sig = np.where(sig > 0, sig, np.nan)
        cov = sig[..., :, None] ** 2 * np.eye(sig.shape[-1])
        if corr is not None:
            c = np.asarray(corr[sl], dtype=float)
            for k, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
                cov[:, i, j] = cov[:, j, i] = c[:, k] * sig[:, i] * sig[:, j]
        out[sl] = nees(err[sl], cov)
    return out


@dataclass(frozen=True)
class NeesSummary:
    """NEES consistency of one state block (Bar-Shalom et al. 2001, §5.4.2).

    ``fraction_within``: epochs inside the two-sided chi2(dof) ``confidence`` interval ``interval``
    (expected ≈ confidence). ``mean`` is the time-averaged NEES; ``N * mean ~ chi2(N * dof)`` for
    independent epochs, giving ``mean_bounds`` — filter errors are correlated in time, so read
    these bounds as a guide, not a test.
    """

    dof: int
    epochs: int
    confidence: float
    interval: tuple[float, float]
    fraction_within: float
    mean: float
    mean_bounds: tuple[float, float]


def nees_consistency(values: np.ndarray, dof: int, confidence: float = 0.95) -> NeesSummary:
    """Summarize per-epoch NEES values (NaN ignored) against chi-square bounds."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    tails = np.array([(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0])
    lo, hi = (float(b) for b in chi2_ppf(tails, dof))
    n = len(v)
    if n == 0:
        return NeesSummary(dof, 0, confidence, (lo, hi), np.nan, np.nan, (np.nan, np.nan))
    mean_lo, mean_hi = (float(b) for b in chi2_ppf(tails, n * dof) / n)
    frac = float(np.mean((v >= lo) & (v <= hi)))
    return NeesSummary(dof, n, confidence, (lo, hi), frac, float(np.mean(v)), (mean_lo, mean_hi))


def nees_summary(errors: ErrorSeries, confidence: float = 0.95) -> dict[str, NeesSummary]:
    """NEES consistency of the position, velocity and attitude blocks from the solution's 3×3
    covariance blocks (sigmas and, when the solution has them, correlations)."""
    blocks = {
        "position": (errors.pos_enu, errors.sigma_pos_enu, errors.corr_pos_enu),
        "velocity": (errors.vel_enu, errors.sigma_v_enu, errors.corr_v_enu),
        "attitude": (errors.att, errors.sigma_rph, errors.corr_rph),
    }
    return {name: nees_consistency(nees_from_sigma(e, s, c), e.shape[1], confidence)
            for name, (e, s, c) in blocks.items()}


# ---------------------------------------------------------------------------------------------
# innovations


def as_str(a: np.ndarray) -> np.ndarray:
    """Text column (bytes or str) as a str array."""
    a = np.asarray(a)
    return np.char.decode(a, "ascii").astype(str) if a.dtype.kind == "S" else a.astype(str)


def _innovation_block(normalized: np.ndarray, accepted: np.ndarray) -> dict:
    n = len(normalized)
    acc = int(np.count_nonzero(accepted))
    return {
        "count": n,
        "accepted": acc,
        "rejected": n - acc,
        "accepted_fraction": acc / n if n else float("nan"),
        "mean_normalized": _columnwise(lambda c: float(np.mean(c)), normalized),
        "rms_normalized": rms(normalized),
        "rms_normalized_accepted": rms(normalized[accepted]),
    }


def innovation_stats(innovations: Columns, skip_s: float = 0.0, t_start: float | None = None) -> dict[str, dict]:
    """Per innovation kind (and per PRN for psr/dopp): count, accepted fraction, mean and RMS normalized.

    Innovations before ``t_start + skip_s`` are left out (``t_start`` defaults to the first one).
    """
    t = np.asarray(innovations["t"], dtype=float)
    if len(t) == 0:
        return {}
    keep = t >= (t[0] if t_start is None else t_start) + skip_s
    kinds = as_str(innovations["kind"])[keep]
    prn = np.asarray(innovations["prn"])[keep]
    nu = np.asarray(innovations["normalized"], dtype=float)[keep]
    acc = np.asarray(innovations["accepted"], dtype=bool)[keep]
    out = {}
    for kind in np.unique(kinds):
        m = kinds == kind
        block = _innovation_block(nu[m], acc[m])
        if kind in PER_PRN_KINDS:
            per = {p: m & (prn == p) for p in np.unique(prn[m])}
            block["per_prn"] = {str(p): _innovation_block(nu[mp], acc[mp]) for p, mp in per.items()}
        out[str(kind)] = block
    return out
