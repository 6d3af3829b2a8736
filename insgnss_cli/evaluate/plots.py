"""PNG plots of one run, of a comparison of runs and of an alpha sweep.

Figures are built with :class:`matplotlib.figure.Figure` on the Agg canvas (no pyplot, no screen)
and written atomically. Time axes are seconds since the first solution sample (or ``t0``);
GNSS outages are shaded on every time plot; ±3σ envelopes come from the solution's covariance.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from insgnss_cli.evaluate.metrics import ErrorSeries, OutageDrift, as_str, to_local_enu
from insgnss_cli.store import atomic_path

Columns = Mapping[str, np.ndarray]
Window = tuple[float, float]

DPI = 110
MAX_POINTS = 20000  # decimate long series for plotting
OUTAGE_COLOR = "tab:orange"
RAD_S_TO_DEG_H = np.degrees(1.0) * 3600.0
MS2_TO_MG = 1.0 / 9.80665e-3
PPM = 1e6
ENU = ("East", "North", "Up")
RPH = ("Roll", "Pitch", "Heading")


# ---------------------------------------------------------------------------------------------
# helpers


def _save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically."""
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return path


def _every(n: int) -> slice:
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


def _windows(outages: Sequence[OutageDrift | Sequence[float]]) -> list[Window]:
    return [(o.start, o.end) if isinstance(o, OutageDrift) else (float(o[0]), float(o[1])) for o in outages]


def time_series_axes(
    ax: object,
    lines: Mapping[str, tuple[np.ndarray, np.ndarray]],
    *,
    sigma: tuple[np.ndarray, np.ndarray] | None = None,
    spans: Sequence[Window] = (),
    ylabel: str = "",
) -> list[Window]:
    """The shared time-series axes: ``lines`` (label -> (t, y)), ±3σ envelope ``sigma`` = (t, σ),
    outage ``spans`` shaded. Times and spans are in the same relative seconds. Returns the shaded spans.
    """
    for label, (t, y) in lines.items():
        s = _every(len(t))
        ax.plot(t[s], np.asarray(y)[s], lw=0.8, label=label)
    if sigma is not None and np.isfinite(sigma[1]).any():
        t, sd = sigma
        s = _every(len(t))
        ax.fill_between(t[s], -3.0 * sd[s], 3.0 * sd[s], color="0.6", alpha=0.3, lw=0, label="±3σ")
    shaded = [(float(a), float(b)) for a, b in spans]
    for a, b in shaded:
        ax.axvspan(a, b, color=OUTAGE_COLOR, alpha=0.2, lw=0)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.3)
    if len(lines) > 1 or sigma is not None:
        ax.legend(fontsize="x-small", loc="upper right")
    return shaded


def _satellite_axes(ax: object, sats: Mapping[str, tuple[np.ndarray, np.ndarray]], spans: Sequence[Window]) -> None:
    """Satellite count vs time beneath the error plots (thesis Figure 5.22)."""
    for label, (t, n) in sats.items():
        s = _every(len(t))
        ax.step(t[s], np.asarray(n)[s], where="post", lw=0.8, label=label)
    time_series_axes(ax, {}, spans=spans, ylabel="Satellites (count)")


def _error_figure(
    series: Mapping[str, tuple[np.ndarray, np.ndarray]],
    names: Sequence[str],
    unit: str,
    *,
    sigma: np.ndarray | None,
    spans: Sequence[Window],
    sats: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str,
) -> Figure:
    """One row per component of (N, 3) errors (one line per series), satellite count beneath."""
    rows = len(names) + (1 if sats else 0)
    fig = Figure(figsize=(10, 2.0 * rows + 0.5))
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    t_sigma = next(iter(series.values()))[0]
    for i, name in enumerate(names):
        lines = {label: (t, err[:, i]) for label, (t, err) in series.items()}
        sd = None if sigma is None else (t_sigma, sigma[:, i])
        time_series_axes(axes[i], lines, sigma=sd, spans=spans, ylabel=f"{name} ({unit})")
    if sats:
        _satellite_axes(axes[-1], sats, spans)
    axes[0].set_title(title)
    axes[-1].set_xlabel("Time since start (s)")
    return fig


def _mask_in(t: np.ndarray, windows: Sequence[Window]) -> np.ndarray:
    m = np.zeros(len(t), dtype=bool)
    for a, b in windows:
        m |= (t >= a) & (t <= b)
    return m


def _origin(reference: Columns | None, solution: Columns) -> tuple[float, float, float]:
    src = reference if reference is not None and len(reference["t"]) else solution
    return float(src["lat"][0]), float(src["lon"][0]), float(src["h"][0])


def _enu(cols: Columns, origin: tuple[float, float, float]) -> np.ndarray:
    return to_local_enu(cols["lat"], cols["lon"], cols["h"], origin)


def _trajectory_axes(ax: object, ref_enu: np.ndarray | None, tracks: Mapping[str, np.ndarray]) -> None:
    if ref_enu is not None:
        ax.plot(ref_enu[:, 0], ref_enu[:, 1], color="k", lw=1.6, alpha=0.5, label="reference")
    for label, enu in tracks.items():
        s = _every(len(enu))
        ax.plot(enu[s, 0], enu[s, 1], lw=0.9, label=label)


def _relative(cols: Columns | None, t0: float) -> np.ndarray:
    return np.asarray(cols["t"], dtype=float) - t0 if cols is not None else np.zeros(0)


# ---------------------------------------------------------------------------------------------
# one run


def _sensor_figure(solution: Columns, t: np.ndarray, spans: Sequence[Window]) -> Figure | None:
    """Estimated sensor errors (and receiver clock for TC) vs time, in human units."""
    rows = [
        (key, scale, label)
        for key, scale, label in (
            ("gyro_bias", RAD_S_TO_DEG_H, "Gyro bias (deg/h)"),
            ("accel_bias", MS2_TO_MG, "Accel bias (mg)"),
            ("gyro_scale", PPM, "Gyro scale factor (ppm)"),
            ("accel_scale", PPM, "Accel scale factor (ppm)"),
            ("clock_bias", 1.0, "Clock bias (m)"),
            ("clock_drift", 1.0, "Clock drift (m/s)"),
        )
        if key in solution
    ]
    if not rows:
        return None
    fig = Figure(figsize=(10, 2.0 * len(rows) + 0.5))
    axes = fig.subplots(len(rows), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (key, scale, label) in zip(axes, rows, strict=True):
        y = np.asarray(solution[key], dtype=float) * scale
        lines = {"xyz"[i]: (t, y[:, i]) for i in range(y.shape[1])} if y.ndim == 2 else {key: (t, y)}
        time_series_axes(ax, lines, spans=spans, ylabel=label)
    axes[0].set_title("Estimated sensor errors")
    axes[-1].set_xlabel("Time since start (s)")
    return fig


def _innovation_figure(innovations: Columns, t0: float, spans: Sequence[Window]) -> Figure | None:
    """Normalized innovations per measurement group; rejected ones marked."""
    kinds = as_str(innovations["kind"])
    groups = sorted({k.split("_")[0] for k in kinds})
    if not groups:
        return None
    t = np.asarray(innovations["t"], dtype=float) - t0
    nu = np.asarray(innovations["normalized"], dtype=float)
    acc = np.asarray(innovations["accepted"], dtype=bool)
    fig = Figure(figsize=(10, 2.0 * len(groups) + 0.5))
    axes = fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0]
    for ax, g in zip(axes, groups, strict=True):
        m = np.char.startswith(kinds, g)
        ax.plot(t[m & acc], nu[m & acc], ".", ms=1.5, label="accepted")
        ax.plot(t[m & ~acc], nu[m & ~acc], "x", ms=3, color="tab:red", label="rejected")
        time_series_axes(ax, {}, spans=spans, ylabel=f"{g} normalized (1)")
        ax.legend(fontsize="x-small", loc="upper right")
    axes[0].set_title("Normalized innovations")
    axes[-1].set_xlabel("Time since start (s)")
    return fig


def plot_run(
    solution: Columns,
    reference: Columns | None,
    errors: ErrorSeries | None,
    innovations: Columns | None,
    outages: Sequence[OutageDrift | Sequence[float]],
    out_dir: str | Path,
    t0: float | None = None,
) -> list[Path]:
    """Plots of one run into ``out_dir``; outages are GPS-time windows. Returns the files written."""
    out = Path(out_dir)
    t0 = float(solution["t"][0]) if t0 is None else t0
    windows = _windows(outages)
    spans = [(a - t0, b - t0) for a, b in windows]
    t_sol = _relative(solution, t0)
    sats = {"satellites": (t_sol, solution["n_sats"])} if "n_sats" in solution else {}
    written = [_save(_run_trajectory(solution, reference, windows), out / "trajectory.png")]
    if errors is not None and len(errors):
        t_err = errors.t - t0
        for fname, err, sigma, names, unit in (
            ("position_error.png", errors.pos_enu, errors.sigma_pos_enu, ENU, "m"),
            ("velocity_error.png", errors.vel_enu, errors.sigma_v_enu, ENU, "m/s"),
            ("attitude_error.png", np.degrees(errors.att), np.degrees(errors.sigma_rph), RPH, "deg"),
        ):
            title = f"{fname.split('_')[0].capitalize()} error (solution − reference)"
            fig = _error_figure({"error": (t_err, err)}, names, unit, sigma=sigma, spans=spans, sats=sats, title=title)
            written.append(_save(fig, out / fname))
    for fname, fig in (
        ("sensor_errors.png", _sensor_figure(solution, t_sol, spans)),
        ("innovations.png", _innovation_figure(innovations, t0, spans) if innovations is not None else None),
    ):
        if fig is not None:
            written.append(_save(fig, out / fname))
    return written


def _run_trajectory(solution: Columns, reference: Columns | None, windows: Sequence[Window]) -> Figure:
    origin = _origin(reference, solution)
    sol = _enu(solution, origin)
    fig = Figure(figsize=(8, 8))
    ax = fig.subplots()
    _trajectory_axes(ax, _enu(reference, origin) if reference is not None else None, {"solution": sol})
    out = np.where(_mask_in(np.asarray(solution["t"], dtype=float), windows), 1.0, np.nan)
    ax.plot(sol[:, 0] * out, sol[:, 1] * out, color=OUTAGE_COLOR, lw=2.5, label="GNSS outage")
    _finish_trajectory(ax, "Trajectory (local ENU)")
    return fig


def _finish_trajectory(ax: object, title: str) -> None:
    ax.set_xlabel("East (m)")
    ax.set_ylabel("North (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(fontsize="small")
    ax.set_title(title)


# ---------------------------------------------------------------------------------------------
# many runs


def worst_stretch(runs: Mapping[str, tuple[Columns, ErrorSeries]]) -> float | None:
    """GPS time of the largest horizontal error over all runs (centre of the zoomed inset)."""
    best = (-1.0, None)
    for _, errors in runs.values():
        h = errors.horizontal
        if len(h) and np.isfinite(h).any():
            i = int(np.nanargmax(h))
            best = max(best, (float(h[i]), float(errors.t[i])), key=lambda b: b[0])
    return best[1]


def _at(t_series: np.ndarray, enu: np.ndarray, t: float) -> np.ndarray | None:
    """The (E, N) of a track at time ``t`` (linear interpolation; None outside the track)."""
    ts = np.asarray(t_series, dtype=float)
    if not len(ts) or t < ts[0] or t > ts[-1]:
        return None
    return np.array([np.interp(t, ts, enu[:, 0]), np.interp(t, ts, enu[:, 1])])


MIN_INSET_HALF_M = 0.25  # the inset never zooms in further than ±0.25 m


def _zoom_box(
    reference: Columns,
    ref_enu: np.ndarray,
    runs: Mapping[str, tuple[Columns, ErrorSeries]],
    tracks,
    t: float,
) -> tuple[np.ndarray, float]:
    """Centre and half-size of a square showing how the runs differ at ``t``: the reference and
    every track at that time, the square sized by the spread of those points (the runs'
    differences from the reference and from each other) with a margin, not by a time span, so
    decimetre differences of a fast vehicle stay visible and a 60 m jump stays inside."""
    pts = [_at(reference["t"], ref_enu, t)] + [_at(sol["t"], tracks[name], t) for name, (sol, _) in runs.items()]
    pts = np.array([p for p in pts if p is not None] or [ref_enu[0, :2]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return 0.5 * (lo + hi), max(0.75 * float(np.max(hi - lo)), MIN_INSET_HALF_M)


def _inset(ax: object, ref_enu: np.ndarray, tracks: Mapping[str, np.ndarray], centre: np.ndarray, half: float) -> None:
    inset = ax.inset_axes([0.64, 0.64, 0.34, 0.34])
    _trajectory_axes(inset, ref_enu, tracks)
    inset.set_xlim(centre[0] - half, centre[0] + half)
    inset.set_ylim(centre[1] - half, centre[1] + half)
    inset.tick_params(labelsize="x-small")
    inset.grid(True, lw=0.3)
    ax.indicate_inset_zoom(inset, edgecolor="0.3")


def _comparison_trajectory(runs: Mapping[str, tuple[Columns, ErrorSeries]], reference: Columns) -> Figure:
    first_solution = next(iter(runs.values()))[0]
    origin = _origin(reference, first_solution)
    ref_enu = _enu(reference, origin)
    tracks = {name: _enu(sol, origin) for name, (sol, _) in runs.items()}
    fig = Figure(figsize=(9, 8))
    ax = fig.subplots()
    _trajectory_axes(ax, ref_enu, tracks)
    t_worst = worst_stretch(runs)
    if t_worst is not None:
        _inset(ax, ref_enu, tracks, *_zoom_box(reference, ref_enu, runs, tracks, t_worst))
    _finish_trajectory(ax, "Trajectories (local ENU); inset: largest horizontal error")
    ax.legend(fontsize="small", loc="lower left")
    return fig


def plot_comparison(
    runs: Mapping[str, tuple[Columns, ErrorSeries]],
    reference: Columns,
    out_dir: str | Path,
    outages: Sequence[OutageDrift | Sequence[float]] = (),
    t0: float | None = None,
) -> list[Path]:
    """Overlay plots of several runs (name -> (solution, errors)) against one reference."""
    out = Path(out_dir)
    t0 = float(reference["t"][0]) if t0 is None else t0
    spans = [(a - t0, b - t0) for a, b in _windows(outages)]
    sats = {name: (_relative(sol, t0), sol["n_sats"]) for name, (sol, _) in runs.items() if "n_sats" in sol}
    written = [_save(_comparison_trajectory(runs, reference), out / "comparison_trajectory.png")]
    for fname, get, names, unit, title in (
        (
            "comparison_latlon_error.png",
            lambda e: e.pos_enu[:, [1, 0]],
            ("Latitude", "Longitude"),
            "m",
            "Latitude (north) and longitude (east) error",
        ),
        ("comparison_position_error.png", lambda e: e.pos_enu, ENU, "m", "Position error"),
        ("comparison_velocity_error.png", lambda e: e.vel_enu, ENU, "m/s", "Velocity error"),
        ("comparison_attitude_error.png", lambda e: np.degrees(e.att), RPH, "deg", "Attitude error"),
    ):
        series = {name: (e.t - t0, get(e)) for name, (_, e) in runs.items()}
        fig = _error_figure(series, names, unit, sigma=None, spans=spans, sats=sats, title=title)
        written.append(_save(fig, out / fname))
    return written


def plot_sweep(alpha_values: Sequence[float], table_json: Mapping, out_dir: str | Path) -> list[Path]:
    """Each metric of a comparison table (:func:`report.comparison_table`) vs UKF alpha.

    ``alpha_values[i]`` belongs to column ``table_json["columns"][i]``.
    """
    return [_save(sweep_figure(alpha_values, table_json), Path(out_dir) / "sweep_alpha.png")]


def sweep_figure(alpha_values: Sequence[float], table_json: Mapping) -> Figure:
    """The figure of :func:`plot_sweep`: one axis per metric, the best point (``table_json["best"]``,
    else :func:`report.best_column`) marked with a star on every axis."""
    columns = table_json["columns"]
    alpha = np.asarray(alpha_values, dtype=float)
    metrics = list(table_json["metrics"].values())
    best = (table_json.get("best") or {}).get("column")
    if best is None and "metrics" in table_json:
        from insgnss_cli.evaluate.report import best_column

        try:
            best = best_column(table_json)
        except KeyError:  # a table without the criterion's rows
            best = None
    i_best = columns.index(best) if best in columns else None
    ncols = 3
    nrows = -(-len(metrics) // ncols)
    fig = Figure(figsize=(4.0 * ncols, 2.8 * nrows))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, metric in zip(axes, metrics, strict=False):
        y = np.array([np.nan if metric["values"][c] is None else metric["values"][c] for c in columns], dtype=float)
        order = np.argsort(alpha)
        ax.plot(alpha[order], y[order], "o-")
        if i_best is not None and np.isfinite(y[i_best]):
            ax.plot([alpha[i_best]], [y[i_best]], "*", ms=14, color="tab:red", zorder=5, label=f"best: {best}")
            ax.legend(fontsize="x-small", loc="best")
        if not np.isfinite(y).any():
            ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center", color="0.5")
            ax.set_xlim(alpha.min() * 0.9, alpha.max() * 1.1)
        if alpha.min() > 0 and alpha.max() / alpha.min() > 20:
            ax.set_xscale("log")
        ax.set_title(metric["label"], fontsize="small")
        ax.set_xlabel("α")
        ax.grid(True, lw=0.3)
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    return fig


def plot_smoother_qc(forward: Columns, smoothed: Columns, outages: Sequence[OutageDrift | Sequence[float]],
                     out_dir: str | Path, t0: float | None = None) -> Path:
    """Quality control of a combined solution: forward − smoothed separation of position (ENU)
    and attitude over time, with the smoothed ±3σ envelope and the outages shaded."""
    t0 = float(smoothed["t"][0]) if t0 is None else t0
    t = _relative(smoothed, t0)
    spans = [(a - t0, b - t0) for a, b in _windows(outages)]
    origin = (float(smoothed["lat"][0]), float(smoothed["lon"][0]), float(smoothed["h"][0]))
    d_pos = _enu(forward, origin) - _enu(smoothed, origin)
    d_att = np.degrees(np.angle(np.exp(1j * (np.column_stack([forward[k] for k in ("roll", "pitch", "heading")])
                                             - np.column_stack([smoothed[k] for k in ("roll", "pitch", "heading")])))))
    rows = (("position", d_pos, smoothed["sigma_pos_enu"], ENU, "m"),
            ("attitude", d_att, np.degrees(smoothed["sigma_rph"]), RPH, "deg"))
    fig = Figure(figsize=(10, 12.5))
    axes = fig.subplots(6, 1, sharex=True)
    for r, (_, diff, sigma, names, unit) in enumerate(rows):
        for i, name in enumerate(names):
            time_series_axes(axes[3 * r + i], {"forward − smoothed": (t, diff[:, i])}, sigma=(t, sigma[:, i]),
                             spans=spans, ylabel=f"{name} ({unit})")
    axes[0].set_title("Forward − smoothed separation (smoothed ±3σ; outages shaded)")
    axes[-1].set_xlabel("Time since start (s)")
    return _save(fig, Path(out_dir) / "smoother_qc.png")
