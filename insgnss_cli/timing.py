"""GPS time handling and time-series hygiene (duplicates, backwards steps, gaps).

Time inside the code is GPS seconds since the GPS epoch (see ``insgnss_cli.__init__``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from insgnss_cli import GPS_WEEK_S

# 1970-01-01 to 1980-01-06 in seconds: converts "seconds since 1970 on the GPS scale" to GPS time.
GPS_EPOCH_MINUS_UNIX_EPOCH_S = 315964800.0

# GPS − UTC (s) from the given UTC date on (IERS Bulletin C).
LEAP_SECONDS = (
    ((1981, 7, 1), 1), ((1982, 7, 1), 2), ((1983, 7, 1), 3), ((1985, 7, 1), 4), ((1988, 1, 1), 5),
    ((1990, 1, 1), 6), ((1991, 1, 1), 7), ((1992, 7, 1), 8), ((1993, 7, 1), 9), ((1994, 7, 1), 10),
    ((1996, 1, 1), 11), ((1997, 7, 1), 12), ((1999, 1, 1), 13), ((2006, 1, 1), 14), ((2009, 1, 1), 15),
    ((2012, 7, 1), 16), ((2015, 7, 1), 17), ((2017, 1, 1), 18),
)  # fmt: skip


def leap_seconds_on(y: int, m: int, d: int) -> int:
    """GPS − UTC (s) on the UTC date y-m-d (:data:`LEAP_SECONDS`; 0 before 1981-07-01)."""
    return max([v for date, v in LEAP_SECONDS if (y, m, d) >= date], default=0)


def gps_time(week: np.ndarray | int, seconds_of_week: np.ndarray | float) -> np.ndarray:
    """GPS seconds since the GPS epoch from a full GPS week and seconds of week."""
    return np.asarray(week, dtype=np.float64) * GPS_WEEK_S + np.asarray(seconds_of_week, dtype=np.float64)


def week_seconds(t_gps: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Split GPS seconds into (week, seconds of week)."""
    t = np.asarray(t_gps, dtype=np.float64)
    week = np.floor(t / GPS_WEEK_S).astype(np.int64)
    return week, t - week * GPS_WEEK_S


def gps_utc_offset_s(t_gps: float) -> int:
    """GPS − UTC (leap seconds) at GPS time ``t_gps`` (:data:`LEAP_SECONDS`)."""
    import datetime

    unix = float(t_gps) + GPS_EPOCH_MINUS_UNIX_EPOCH_S
    leap = 0
    for _ in range(2):  # the table is by UTC date: look up again with the first estimate removed
        d = datetime.datetime.fromtimestamp(unix - leap, datetime.timezone.utc).date()
        leap = leap_seconds_on(d.year, d.month, d.day)
    return leap


def utc_of(t_gps: float):
    """The UTC ``datetime`` of GPS time ``t_gps`` (leap seconds of :func:`gps_utc_offset_s`)."""
    import datetime

    return datetime.datetime.fromtimestamp(float(t_gps) + GPS_EPOCH_MINUS_UNIX_EPOCH_S - gps_utc_offset_s(t_gps),
                                           datetime.timezone.utc)


def describe_gps_time(t_gps: float) -> str:
    """'GPS week 2200 sow 345600.000 (2022-03-06 23:59:42 UTC)' for messages a user reads."""
    week, sow = week_seconds(float(t_gps))
    return f"GPS week {int(week)} sow {float(sow):.3f} ({utc_of(t_gps):%Y-%m-%d %H:%M:%S} UTC)"


@dataclass
class SeriesCheck:
    """What :func:`monotonic_mask` found in one time series."""

    duplicates: int = 0
    backwards: int = 0
    gaps: list[tuple[float, float]] = field(default_factory=list)
    median_dt: float = float("nan")
    nonfinite: int = 0  # NaN/inf time tags (dropped)
    outliers: int = 0  # isolated time tags far from their neighbours (dropped, see isolated_outliers)

    @property
    def dropped(self) -> int:
        return self.nonfinite + self.outliers + self.duplicates + self.backwards

    def summary(self) -> str:
        """'3 non-finite, 1 isolated outlier, 2 duplicate' (empty when nothing was dropped)."""
        parts = [(self.nonfinite, "non-finite"), (self.outliers, "isolated outlier"),
                 (self.duplicates, "duplicate"), (self.backwards, "backwards")]
        return ", ".join(f"{n} {what}" for n, what in parts if n)

    def as_dict(self) -> dict:
        return {
            "duplicates": self.duplicates,
            "backwards": self.backwards,
            "nonfinite": self.nonfinite,
            "outliers": self.outliers,
            "gaps": [[a, b] for a, b in self.gaps],
            "median_dt_s": self.median_dt,
        }


# An isolated run is at most this many samples (and less than half of the series) ...
MAX_OUTLIER_RUN = 5
# ... separated from its neighbours by jumps larger than max(JUMP_FACTOR x median step, JUMP_MIN_S) ...
JUMP_FACTOR = 20.0
JUMP_MIN_S = 1.0
# ... that either breaks the order of its neighbours or lies this far from the series' median time.
FAR_MIN_S = 86400.0


def _jump_s(step: float) -> float:
    """The jump that splits a series into runs, for a median step ``step``."""
    return max(JUMP_FACTOR * step, JUMP_MIN_S)


def isolated_outliers(t: np.ndarray) -> np.ndarray:
    """Mask of isolated absurd time tags (finite ``t``, file order).

    The series is split into runs at jumps (either way) larger than the jump threshold. A short
    run is an outlier when it does not fit between the runs around it (e.g. one message with week
    9999 between two good ones, or one with a time from the past) or, at either end of the series,
    when it lies more than max(1 day, 10 x the span of the long runs) from their median time. A short run
    inside a real gap (a few GNSS epochs between two outages) fits between its neighbours and stays.
    """
    n = t.size
    out = np.zeros(n, dtype=bool)
    if n < 3:
        return out
    d = np.diff(t)
    pos = d[d > 0]
    step = float(np.median(pos)) if pos.size else 0.0
    jump = _jump_s(step)
    cuts = np.flatnonzero(np.abs(d) > jump) + 1
    if cuts.size == 0:
        return out
    bounds = np.concatenate(([0], cuts, [n]))
    runs = list(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))
    max_run = min(MAX_OUTLIER_RUN, (n - 1) // 2)
    if max_run < 1:
        return out
    lengths = [b - a for a, b in runs]
    trusted = [ln > max_run for ln in lengths]
    if not any(trusted):
        trusted[int(np.argmax(lengths))] = True
    body = np.concatenate([t[a:b] for (a, b), ok in zip(runs, trusted, strict=True) if ok])
    med = float(np.median(body))
    far = max(FAR_MIN_S, 10.0 * float(body.max() - body.min()))
    prev_end = -np.inf  # last accepted time before the run being looked at
    for k, (a, b) in enumerate(runs):
        if trusted[k]:
            prev_end = float(t[b - 1])
            continue
        nxt = next((runs[j][0] for j in range(k + 1, len(runs)) if trusted[j]), None)
        next_start = float(t[nxt]) if nxt is not None else np.inf
        seg_lo, seg_hi = float(t[a:b].min()), float(t[a:b].max())
        fits = prev_end < seg_lo and seg_hi < next_start
        if not fits or abs(0.5 * (seg_lo + seg_hi) - med) > far:
            out[a:b] = True
        else:
            prev_end = seg_hi
    return out


def monotonic_mask(t: np.ndarray, gap_factor: float = 1.9) -> tuple[np.ndarray, SeriesCheck]:
    """Rows to keep so that time strictly increases, in original order.

    Robust cleaning, each reason counted: non-finite times are dropped first, then isolated
    absurd times (:func:`isolated_outliers`: one message with week 9999 in the middle of a log is
    dropped, not every good epoch after it); then a sample whose time is not later than the
    latest kept time is dropped: equal time counts as a duplicate, earlier time as a backwards
    step. Gaps are intervals between kept samples longer than ``gap_factor`` × the median interval.
    """
    t = np.asarray(t, dtype=np.float64)
    check = SeriesCheck()
    if t.size == 0:
        return np.zeros(0, dtype=bool), check
    keep = np.isfinite(t)
    check.nonfinite = int(t.size - np.count_nonzero(keep))
    if not check.nonfinite and t.size > 1:  # the usual series, already in order: one diff, one median
        dt = np.diff(t)
        if dt.min() > 0.0:
            step = float(np.median(dt))  # :func:`isolated_outliers`' step and the gaps' median interval
            if not (dt > _jump_s(step)).any():  # no jump: no isolated outlier
                _gaps(t, dt, step, gap_factor, check)
                return keep, check
    idx = np.flatnonzero(keep)
    tf = t[idx]
    bad = isolated_outliers(tf)
    check.outliers = int(np.count_nonzero(bad))
    idx, tf = idx[~bad], tf[~bad]
    keep[:] = False
    if tf.size:
        running_max = np.maximum.accumulate(tf)
        prev_max = np.concatenate(([-np.inf], running_max[:-1]))
        ok = tf > prev_max
        check.duplicates = int(np.count_nonzero(tf == prev_max))
        check.backwards = int(np.count_nonzero(tf < prev_max))
        keep[idx[ok]] = True
    tk = t[keep]
    if tk.size > 1:
        dt = np.diff(tk)
        _gaps(tk, dt, float(np.median(dt)), gap_factor, check)
    return keep, check


def _gaps(tk: np.ndarray, dt: np.ndarray, median_dt: float, gap_factor: float, check: SeriesCheck) -> None:
    """The median interval and the gaps (intervals over ``gap_factor`` × the median) of kept times ``tk``."""
    check.median_dt = median_dt
    check.gaps = [(float(tk[i]), float(tk[i + 1])) for i in np.flatnonzero(dt > gap_factor * median_dt)]


def process_uptime_s() -> float | None:
    """Wall seconds since this process started (Linux /proc; None elsewhere): the whole command's
    time, interpreter start-up and imports included."""
    import os

    try:
        with open("/proc/self/stat") as f:
            start_ticks = float(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime") as f:
            uptime = float(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return max(uptime - start_ticks / os.sysconf("SC_CLK_TCK"), 0.0)


def peak_rss_mb() -> float | None:
    """This process's peak resident memory (VmHWM, MB). Not ``getrusage``'s ru_maxrss: Linux
    carries that over from the parent across fork and exec, so a child of a big process reports
    the parent's peak."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None
