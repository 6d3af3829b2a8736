"""A solution of a run's ``solution.h5`` as the exports read it (:class:`Track`): which group
(forward or smoothed), the columns in the units the exports write, the time since the last GNSS
update and the gaps, and the GPS/UTC calendar strings of its epochs."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from insgnss_cli.errors import InputError
from insgnss_cli.store import _open, _read_attrs
from insgnss_cli.timing import LEAP_SECONDS

# a GNSS gap: no accepted update for longer than max(GAP_MIN_S, GAP_FACTOR × median interval)
GAP_MIN_S = 2.0
GAP_FACTOR = 2.5

_GPS_EPOCH_MS = np.datetime64("1980-01-06T00:00:00", "ms")
SOLUTIONS = ("forward", "smoothed")


# ---------------------------------------------------------------------------------------------
# time


def _leap_table() -> tuple[np.ndarray, np.ndarray]:
    """GPS times (s) at which GPS − UTC changed, and the new values."""
    starts, values = [], []
    for (y, m, d), v in LEAP_SECONDS:
        day = np.datetime64(f"{y:04d}-{m:02d}-{d:02d}", "s") - np.datetime64("1980-01-06", "s")
        starts.append(day / np.timedelta64(1, "s") + v)  # at UTC midnight of that date GPS already reads UTC + v
        values.append(v)
    return np.asarray(starts), np.asarray(values, dtype=np.float64)


def gps_minus_utc(t_gps: np.ndarray) -> np.ndarray:
    """GPS − UTC in seconds at GPS times ``t_gps`` (IERS leap-second table of decode/text.py)."""
    starts, values = _leap_table()
    idx = np.searchsorted(starts, np.asarray(t_gps, dtype=np.float64), side="right")
    return np.concatenate(([0.0], values))[idx]


def calendar_strings(t: np.ndarray, utc: bool = False) -> np.ndarray:
    """``YYYY-MM-DDTHH:MM:SS.sss`` of GPS seconds (GPST calendar, or UTC with ``utc``), rounded to 1 ms."""
    t = np.asarray(t, dtype=np.float64)
    if utc:
        t = t - gps_minus_utc(t)
    ms = np.round(t * 1000.0).astype(np.int64)
    return np.datetime_as_string(_GPS_EPOCH_MS + ms.astype("timedelta64[ms]"), unit="ms")


# ---------------------------------------------------------------------------------------------
# reading


@dataclass
class Track:
    """One solution of a solution file, in the units the exports write."""

    name: str  # "forward" | "smoothed"
    group: str  # HDF5 group it was read from
    source: Path
    attrs: dict
    cols: dict[str, np.ndarray]
    age: np.ndarray  # seconds since the last accepted GNSS update (NaN: unknown)
    in_gap: np.ndarray  # between accepted GNSS updates further apart than gap_limit_s
    gap_limit_s: float | None

    def __len__(self) -> int:
        return len(self.cols["t"])

    @property
    def t(self) -> np.ndarray:
        return self.cols["t"]

    def col(self, name: str, width: int = 0, fill: float = np.nan) -> np.ndarray:
        """Column ``name``, or ``fill`` of the right shape when the file lacks it."""
        if name in self.cols:
            return np.asarray(self.cols[name])
        return np.full((len(self), width) if width else len(self), fill)

    @property
    def sigma_h(self) -> np.ndarray:
        s = self.col("sigma_pos_enu", 3)
        return np.hypot(s[:, 0], s[:, 1])

    @property
    def available(self) -> np.ndarray:
        return self.col("gnss_available", fill=True).astype(bool)

    @property
    def gap(self) -> np.ndarray:
        """GNSS allowed but no accepted update for longer than the gap limit (a gap in the data)."""
        return self.available & self.in_gap

    def title(self) -> str:
        f = self.attrs.get("report_filter") or {}
        if isinstance(f, dict) and {"kind", "coupling", "states"} <= set(f):
            return f"{str(f['kind']).upper()} {str(f['coupling']).upper()} {f['states']} states ({self.name})"
        return f"insgnss solution ({self.name})"


def source_kind(src: Path) -> str:
    """What an export source is: ``trial`` (an insgnss trial .h5), ``solution`` (a solution .h5 or a
    run folder) or ``other`` (missing, not HDF5, another kind: the reader then says what is wrong)."""
    p = Path(src)
    if p.is_dir():
        return "solution"
    try:
        with h5py.File(p, "r") as f:
            kind = f.attrs.get("kind")
    except OSError:
        return "other"
    kind = kind.decode(errors="replace") if isinstance(kind, bytes) else kind
    return kind if kind in ("trial", "solution") else "other"


def solution_file(src: Path) -> Path:
    """``src`` itself (a solution .h5) or ``src/solution.h5`` (a run folder)."""
    p = Path(src)
    if not p.exists():
        raise InputError("no such run folder or solution file", str(p))
    if p.is_dir():
        sol = p / "solution.h5"
        if not sol.is_file():
            raise InputError("not a run folder (no solution.h5 in it)", str(p))
        return sol
    return p


def _group_columns(f: h5py.File, name: str) -> dict[str, np.ndarray]:
    g = f[name]
    return {k: v[()] for k, v in g.items() if isinstance(v, h5py.Dataset)}


def _innovation_times(f: h5py.File, group: str) -> np.ndarray | None:
    """Times of accepted GNSS updates: ``<group>/innovations`` (else forward's, else solution's)."""
    for name in (f"{group}/innovations", "forward/innovations", "solution/innovations"):
        if name in f and "t" in f[name]:
            t = f[name]["t"][()]
            acc = f[name]["accepted"][()].astype(bool) if "accepted" in f[name] else np.ones(len(t), bool)
            return np.unique(t[acc])
    return None


def _age(t: np.ndarray, updates: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Per epoch: seconds since the last accepted update (NaN before the first), whether the epoch lies
    in a GNSS gap, and the gap limit.

    A gap is a stretch between two accepted updates more than the limit apart, or after the last
    update when the age exceeds the limit; the limit is max(GAP_MIN_S, GAP_FACTOR × the median
    update interval). Epochs before the first update are not a gap (initialisation).
    """
    n = len(t)
    if updates is None or len(updates) == 0:
        return np.full(n, np.nan), np.zeros(n, dtype=bool), None
    med = float(np.median(np.diff(updates))) if len(updates) > 1 else GAP_MIN_S
    limit = max(GAP_MIN_S, GAP_FACTOR * med)
    i = np.searchsorted(updates, t + 1e-6, side="right") - 1  # last update at or before t (1 µs slack)
    has_prev = i >= 0
    prev = updates[np.clip(i, 0, None)]
    age = np.where(has_prev, t - prev, np.nan)
    nxt = np.where(i + 1 < len(updates), updates[np.clip(i + 1, None, len(updates) - 1)], np.inf)
    gap = has_prev & (np.where(np.isfinite(nxt), nxt - prev, age) > limit)
    gap &= ~((i + 1 < len(updates)) & (np.abs(t - nxt) < 1e-6))  # an update epoch ends the gap
    return age, gap, limit


def read_track(src: Path, solution: str | None = None) -> Track:
    """The chosen solution (``forward``, ``smoothed`` or ``None`` = the best present) of a run/solution file."""
    if solution not in (None, *SOLUTIONS):
        raise InputError(f"unknown solution {solution!r} (known: {', '.join(SOLUTIONS)})")
    path = solution_file(src)
    with _open(path, "solution") as f:
        attrs = _read_attrs(f)
        smoothed = bool(attrs.get("smoothed", False))
        if solution == "smoothed" and not smoothed:
            raise InputError("the run was not smoothed (no smoothed solution; use --solution forward)", str(path))
        name = solution or ("smoothed" if smoothed else "forward")
        group = "solution" if name == "smoothed" else ("forward" if "forward" in f else "solution")
        if group not in f or "t" not in f[group]:
            raise InputError(f"no /{group} group with a time column", str(path))
        cols = _group_columns(f, group)
        updates = _innovation_times(f, group)
    missing = [c for c in ("t", "lat", "lon", "h") if c not in cols]
    if missing:
        raise InputError(f"/{group} lacks {', '.join(missing)}", str(path))
    if len(cols["t"]) == 0:
        raise InputError(f"/{group} is empty (no epochs)", str(path))
    age, gap, limit = _age(cols["t"], updates)
    return Track(name, group, path, attrs, cols, age, gap, limit)


def degrees(a: np.ndarray) -> np.ndarray:
    """Radians → degrees, as float64 (the exports' angles)."""
    return np.degrees(np.asarray(a, dtype=np.float64))
