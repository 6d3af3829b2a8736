"""The data behind report.html's interactive plots: long series decimated for display, as compact JSON.

A 1 h run at 200 Hz has 720 000 rows; the page gets about :data:`BUCKETS` time buckets per series
(finer ones inside GNSS outages and visibility cuts, :func:`bucket_edges`). Each bucket of a time
series keeps its minimum and its maximum, in the order they occur (a min/max envelope), so that a
spike or an outage's peak drift is drawn at its full height at any zoom. The trajectory keeps the
first sample of each bucket, coloured by the worst fix status or the largest σ in the bucket.

Times are seconds since ``t0`` (the run's first epoch); floats are rounded to what a plot shows
(:data:`DECIMALS`) and non-finite values become ``null`` (a gap in the line).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from insgnss_cli.evaluate.metrics import ErrorSeries, to_local_enu
from insgnss_cli.store import atomic_path

PLOTDATA_FILE = "plotdata.json"  # in the run folder: read by its report.html and by compare's overlays

BUCKETS = 1000  # buckets over the whole span (about one per pixel of a plot): ≤ 2 points each
FINE = 20  # buckets inside an outage / visibility window are this much narrower
MAX_FINE = 2 * BUCKETS  # at most this many extra buckets in all windows together
WINDOW_PAD = 0.25  # windows widened by this fraction of their length each side
DECIMALS = {"t": 3, "m": 3, "m_s": 4, "deg": 4, "enu": 2, "count": 0}
# carrier_status of solution.h5: 1 fixed, 2 float, 0 none; worse ranks higher
STATUS_RANK = {1: 0, 2: 1, 0: 2}
STATUS_NAMES = ("fixed", "float", "none")


def bucket_edges(t: np.ndarray, windows: Sequence[tuple[float, float]] = (), buckets: int = BUCKETS) -> np.ndarray:
    """Bucket edges over ``t`` (sorted): ``buckets`` equal ones, each ``FINE`` times narrower inside
    ``windows`` (widened by :data:`WINDOW_PAD`), at most :data:`MAX_FINE` extra in all."""
    t0, t1 = float(t[0]), float(t[-1])
    step = max((t1 - t0) / buckets, 1e-9)
    edges = [np.arange(t0, t1 + step, step)]
    spans = [(a - WINDOW_PAD * (b - a), b + WINDOW_PAD * (b - a)) for a, b in windows if b > a]
    total = sum(min(b, t1) - max(a, t0) for a, b in spans if b > t0 and a < t1)
    if total > 0:
        fine = max(step / FINE, total / MAX_FINE)
        edges += [np.arange(max(a, t0), min(b, t1), fine) for a, b in spans if b > t0 and a < t1]
    return np.unique(np.concatenate(edges))


def _starts(t: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """First row of each non-empty bucket (``t`` sorted)."""
    idx = np.searchsorted(edges, t, side="right")
    return np.flatnonzero(np.r_[True, idx[1:] != idx[:-1]])


def _first_of(mask: np.ndarray, bucket: np.ndarray, n_buckets: int) -> np.ndarray:
    """Per bucket, the first row where ``mask`` holds (rows of ``bucket`` are contiguous)."""
    rows = np.flatnonzero(mask)
    first = np.full(n_buckets, -1)
    b, at = np.unique(bucket[rows], return_index=True)
    first[b] = rows[at]
    return first


def envelope(t: np.ndarray, series: Mapping[str, np.ndarray], edges: np.ndarray) -> dict[str, np.ndarray]:
    """Min/max envelope of each 1-D series on the buckets ``edges``: a bucket of one row stays one
    point, any other gives two, at its first and last time, holding its minimum and maximum in the
    order they occur. Every series of a plot shares the returned ``t``."""
    t = np.asarray(t, dtype=float)
    starts = _starts(t, edges)
    ends = np.r_[starts[1:], len(t)] - 1
    counts = ends - starts + 1
    bucket = np.repeat(np.arange(len(starts)), counts)
    pair = counts > 1
    # output positions: one per single-row bucket, two per other bucket
    width = np.where(pair, 2, 1)
    pos = np.r_[0, np.cumsum(width)[:-1]]
    out_t = np.empty(int(width.sum()))
    out_t[pos] = t[starts]
    out_t[pos[pair] + 1] = t[ends[pair]]
    out = {"t": out_t}
    for name, y in series.items():
        y = np.asarray(y, dtype=float)
        finite = np.isfinite(y)
        lo = np.minimum.reduceat(np.where(finite, y, np.inf), starts)
        hi = np.maximum.reduceat(np.where(finite, y, -np.inf), starts)
        empty = ~np.isfinite(lo)
        at_lo = _first_of(finite & (y == lo[bucket]), bucket, len(starts))
        at_hi = _first_of(finite & (y == hi[bucket]), bucket, len(starts))
        max_first = at_hi < at_lo
        first = np.where(max_first, hi, lo)
        second = np.where(max_first, lo, hi)
        v = np.empty(len(out_t))
        v[pos] = np.where(empty, np.nan, np.where(pair, first, y[starts]))
        v[pos[pair] + 1] = np.where(empty, np.nan, second)[pair]
        out[name] = v
    return out


def rounded(values: np.ndarray, decimals: int) -> list:
    """``values`` rounded, non-finite ones as ``None`` (JSON ``null``)."""
    v = np.round(np.asarray(values, dtype=float), decimals)
    out = v.tolist()
    if not np.isfinite(v).all():
        bad = np.flatnonzero(~np.isfinite(v))
        for i in bad:
            out[i] = None
    return out


def _plot(t_rel: np.ndarray, series: Mapping[str, tuple[np.ndarray, str]], edges: np.ndarray) -> dict:
    env = envelope(t_rel, {k: v for k, (v, _) in series.items()}, edges)
    return {"t": rounded(env["t"], DECIMALS["t"]),
            **{k: rounded(env[k], DECIMALS[unit]) for k, (_, unit) in series.items()}}


def track_data(solution: Mapping[str, np.ndarray], t0: float, edges: np.ndarray) -> dict:
    """The trajectory: ENU [m] about the first epoch at the first row of each bucket (and the last
    row), with the worst fix status in the bucket when ``carrier_status`` exists, else the largest
    horizontal 1σ [m]; ``gnss`` says whether GNSS updates were allowed there."""
    t = np.asarray(solution["t"], dtype=float)
    lat, lon, h = (np.asarray(solution[k], dtype=float) for k in ("lat", "lon", "h"))
    starts = _starts(t - t0, edges)
    rows = np.unique(np.r_[starts, len(t) - 1])
    enu = to_local_enu(lat[rows], lon[rows], h[rows], (lat[0], lon[0], h[0]))
    out = {"t": rounded(t[rows] - t0, DECIMALS["t"]), "e": rounded(enu[:, 0], DECIMALS["enu"]),
           "n": rounded(enu[:, 1], DECIMALS["enu"])}
    reduce_at = rows  # each kept row stands for the rows up to the next one
    if "carrier_status" in solution:
        status = np.asarray(solution["carrier_status"]).astype(int)
        rank = np.full(len(status), STATUS_RANK[0])
        for code, r in STATUS_RANK.items():
            rank[status == code] = r
        out["status"] = np.maximum.reduceat(rank, reduce_at).tolist()
        out["status_names"] = list(STATUS_NAMES)
    sig = np.asarray(solution["sigma_pos_enu"], dtype=float)
    sig_h = np.hypot(sig[:, 0], sig[:, 1])
    out["sigma_h"] = rounded(np.fmax.reduceat(sig_h, reduce_at), DECIMALS["m"])
    if "gnss_available" in solution:
        out["gnss"] = np.logical_and.reduceat(np.asarray(solution["gnss_available"], bool), reduce_at).astype(
            int).tolist()
    return out


def _spans(t0: float, windows_abs: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    return [(a - t0, b - t0) for a, b in windows_abs]


def error_plots(errors: ErrorSeries, t0: float, windows_abs: Sequence[tuple[float, float]] = (),
                buckets: int = BUCKETS) -> dict:
    """Position, velocity and attitude errors with their 1σ (``e``/``se`` ...), and the horizontal
    error, against the reference [m, m/s, deg]."""
    te = errors.t - t0
    edges = bucket_edges(te, _spans(t0, windows_abs), buckets)
    deg = np.degrees
    blocks = {
        "pos": {c: (errors.pos_enu[:, i], "m") for i, c in enumerate("enu")}
        | {f"s{c}": (errors.sigma_pos_enu[:, i], "m") for i, c in enumerate("enu")},
        "vel": {c: (errors.vel_enu[:, i], "m_s") for i, c in enumerate("enu")}
        | {f"s{c}": (errors.sigma_v_enu[:, i], "m_s") for i, c in enumerate("enu")},
        "att": {c: (deg(errors.att[:, i]), "deg") for i, c in enumerate("rph")}
        | {f"s{c}": (deg(errors.sigma_rph[:, i]), "deg") for i, c in enumerate("rph")},
        "horizontal": {"h": (errors.horizontal, "m")},
    }
    return {name: _plot(te, series, edges) for name, series in blocks.items()}


def plot_data(solution: Mapping[str, np.ndarray], errors: ErrorSeries | None, t0: float,
              windows_abs: Sequence[tuple[float, float]] = (), visibility_abs: Sequence[tuple[float, float]] = (),
              buckets: int = BUCKETS) -> dict:
    """Everything the page's plots draw (see the module docstring): GNSS ``outages`` and
    ``visibility`` cuts [s since t0], the ``track``, the filter's own σ's and satellite count
    (``state``) and, with ``errors``, the error plots (:func:`error_plots`)."""
    t = np.asarray(solution["t"], dtype=float) - t0
    spans = _spans(t0, windows_abs) + _spans(t0, visibility_abs)
    edges = bucket_edges(t, spans, buckets)
    sig = np.asarray(solution["sigma_pos_enu"], dtype=float)
    state = {"sigma_h": (np.hypot(sig[:, 0], sig[:, 1]), "m"), "sigma_u": (sig[:, 2], "m")}
    if "n_sats" in solution:
        state["n_sats"] = (np.asarray(solution["n_sats"], dtype=float), "count")
    out: dict = {"t0": float(t0), "span_s": round(float(t[-1] - t[0]), 3),
                 "outages": [[round(a, 3), round(b, 3)] for a, b in _spans(t0, windows_abs)],
                 "visibility": [[round(a, 3), round(b, 3)] for a, b in _spans(t0, visibility_abs)],
                 "track": track_data(solution, t0, edges), "state": _plot(t, state, edges)}
    if errors is not None and len(errors) > 1:
        out.update(error_plots(errors, t0, list(windows_abs) + list(visibility_abs), buckets))
    return out

def write_plot_data(data: Mapping, path: Path) -> Path:
    """``plotdata.json`` (compact: no spaces), atomically."""
    with atomic_path(Path(path)) as tmp:
        tmp.write_text(json.dumps(data, separators=(",", ":"), allow_nan=False), encoding="utf-8")
    return Path(path)


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not JSON")


def read_plot_data(run_dir: Path) -> tuple[dict | None, str | None]:
    """(a run folder's ``plotdata.json``, None) or (None, why it cannot be used): absent, not JSON
    (NaN/Infinity included), not an object."""
    path = Path(run_dir) / PLOTDATA_FILE
    if not path.is_file():
        return None, f"no {PLOTDATA_FILE} in the run folder"
    try:
        data = json.loads(path.read_text(encoding="utf-8"), parse_constant=_no_constant)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        return None, f"{PLOTDATA_FILE} is unreadable ({exc})"
    if not isinstance(data, dict):
        return None, f"{PLOTDATA_FILE} is not a JSON object"
    return data, None
