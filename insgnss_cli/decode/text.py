"""Public text formats: KF-GINS (IMU, GNSS, truth), RTKLIB solutions (.pos) and the
rtklibexplorer GNSS_IMU logger (IMU CSV + RTKLIB time-tag file).

Every reader returns schema groups (:mod:`insgnss_cli.schema`) and a report dict::

    {"file", "format", "lines_read", "rows", "skipped": {reason: count}, "duplicates",
     "backwards", "gaps": [[t_start, t_end], ...], "median_dt_s", ...}

Rows whose time is not later than the latest kept time are dropped (the first one is kept):
equal time counts as a duplicate, earlier time as a backwards step; gaps are intervals longer than
2 × the median interval (:func:`insgnss_cli.timing.monotonic_mask`). Malformed lines (wrong column
count, non-numeric field) raise :class:`InputError` naming ``file:line``.

Frames: KF-GINS IMU increments are forward-right-down (FRD); they are mapped to the project body
frame (x right, y forward, z up): ``x_b = y_FRD``, ``y_b = x_FRD``, ``z_b = -z_FRD``.
rtklibexplorer IMU data stay in the IMU's own frame (the mounting is configured later).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from insgnss_cli import GPS_WEEK_S
from insgnss_cli.errors import InputError
from insgnss_cli.nav.earth import C_e_l, ecef_to_geodetic
from insgnss_cli.schema import Group, make_group
from insgnss_cli.timing import GPS_EPOCH_MINUS_UNIX_EPOCH_S, LEAP_SECONDS, gps_time, monotonic_mask

G0 = 9.80665  # standard gravity, m/s^2 (rtklibexplorer accelerations are in g)
DEG = np.pi / 180.0
GAP_FACTOR = 2.0  # a gap is an interval longer than this × the median interval

# KF-GINS forward-right-down → body right-forward-up: row i gives body axis i from FRD axes.
C_FRD_TO_RFU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

_TIME_SYSTEM_OFFSET_FROM_UTC_S = {"UTC": 0.0, "JST": 9 * 3600.0}

IMU_TEXT_FORMATS = ("kf-gins", "rtklibexplorer")
GNSS_TEXT_FORMATS = ("kf-gins", "rtklib-pos")
REFERENCE_FORMATS = ("kf-gins-nav", "rtklib-pos")

# ---------------------------------------------------------------------------------------------
# Reading lines and numeric tables


def read_bytes(path: str | os.PathLike) -> bytes:
    """The whole file; a missing file, a directory or an unreadable file is an InputError."""
    where = os.fspath(path)
    if os.path.isdir(where):
        raise InputError("is a directory, expected a file", where)
    try:
        with open(where, "rb") as f:
            return f.read()
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), where) from None


@dataclass
class _Lines:
    """Data lines of a text file (comments and blank lines removed), with their 1-based numbers."""

    path: str
    raw: bytes
    lines: list[str]
    numbers: np.ndarray
    header: list[str]
    total: int
    skipped: dict[str, int] = field(default_factory=dict)

    def where(self, i: int) -> str:
        return f"{self.path}:{int(self.numbers[i])}"

    def take(self, index: slice | np.ndarray, reason: str) -> None:
        """Keep only lines[index]; count the others as skipped for ``reason``."""
        sel = np.arange(len(self.lines))[index]
        dropped = len(self.lines) - len(sel)
        if dropped:
            self.skipped[reason] = self.skipped.get(reason, 0) + dropped
        self.lines = [self.lines[i] for i in sel]
        self.numbers = self.numbers[sel]


def _load_lines(path: str | os.PathLike, comments: tuple[str, ...] = ("#", "%")) -> _Lines:
    where = os.fspath(path)
    raw = read_bytes(where)
    if not raw.strip():
        raise InputError("empty file", where)
    nul = raw.find(b"\0")
    if nul >= 0:
        raise InputError("binary data (NUL byte), expected a text file", f"{where}@{nul}")
    text = raw.decode("latin-1").split("\n")  # latin-1: one char per byte, offsets stay aligned
    if text and text[-1] == "":
        text.pop()
    stripped = [s.strip() for s in text]
    is_comment = [s.startswith(comments) for s in stripped]
    keep = [i for i, s in enumerate(stripped) if s and not is_comment[i]]
    header = [s for s, c in zip(stripped, is_comment, strict=True) if c]
    skipped = {"comment": len(header), "blank": len(text) - len(keep) - len(header)}
    lines = _Lines(where, raw, [stripped[i] for i in keep], np.array(keep, dtype=np.int64) + 1, header,
                   len(text), {k: v for k, v in skipped.items() if v})
    if not lines.lines:
        raise InputError("no data lines (only comments or blank lines)", where)
    return lines


def _table(lines: _Lines, ncols: tuple[int, ...], sep: str | None = None,
           prepare: Callable[[str], str] | None = None) -> np.ndarray:
    """Parse the data lines as a float table with one of the allowed column counts."""
    text = lines.lines if prepare is None else [prepare(s) for s in lines.lines]
    try:
        data = np.loadtxt(text, dtype=np.float64, delimiter=sep, comments=None, ndmin=2)
    except ValueError as exc:
        raise _diagnose(lines, text, sep, ncols, exc) from None
    if data.shape[1] not in ncols:
        raise _column_error(ncols, data.shape[1], lines.where(0))
    finite = np.all(np.isfinite(data), axis=1)
    if not finite.all():  # "nan"/"inf" tokens parse as numbers: such rows are dropped and counted
        if not finite.any():
            raise InputError("every data line has a NaN or infinite value", lines.path)
        lines.take(np.flatnonzero(finite), "non-finite value")
        data = data[finite]
    return data


def _column_error(ncols: tuple[int, ...], found: int, where: str) -> InputError:
    return InputError(f"expected {' or '.join(map(str, ncols))} columns, found {found}", where)


def _diagnose(lines: _Lines, text: list[str], sep: str | None, ncols: tuple[int, ...],
              exc: ValueError) -> InputError:
    """The first line that breaks the table (column count or a non-numeric field), in file order."""
    first = len(text[0].split(sep))
    allowed = (first,) if first in ncols else ncols
    for i, line in enumerate(text):
        row = line.split(sep)
        if len(row) not in allowed:
            return _column_error(allowed, len(row), lines.where(i))
        for j, tok in enumerate(row):
            try:
                float(tok)
            except ValueError:
                original = [c.strip() for c in lines.lines[i].split(sep)]  # column as the user sees it
                col = original.index(tok.strip()) + 1 if tok.strip() in original else j + 1
                return InputError(f"not a number in column {col}: {tok.strip()[:40]!r}", lines.where(i))
    return InputError(f"unreadable numeric table ({exc})", lines.path)


def _report(lines: _Lines, fmt: str, **extra: object) -> dict:
    return {"file": lines.path, "format": fmt, "lines_read": lines.total, "skipped": dict(lines.skipped),
            **extra}


def _clean_time(t: np.ndarray, lines: _Lines, report: dict) -> np.ndarray:
    """Mask of rows to keep (time strictly increasing); fills duplicates/backwards/gaps in report."""
    keep, check = monotonic_mask(t, gap_factor=GAP_FACTOR)
    report.update(check.as_dict())
    report["rows"] = int(np.count_nonzero(keep))
    if report["rows"] == 0:
        raise InputError("no usable rows", lines.path)
    return keep


def _sow_to_gps(week: int | None, sow: np.ndarray, lines: _Lines, fmt: str) -> np.ndarray:
    """GPS seconds from seconds of week; a wrap of the week (sow drops by > half a week) adds a week."""
    if week is None:
        raise InputError(f"{fmt} files give seconds of week only: the GPS week (gps_week) is needed",
                         lines.path)
    rollover = np.concatenate(([0], np.cumsum(np.diff(sow) < -GPS_WEEK_S / 2)))
    return gps_time(int(week) + rollover, sow)


def _rate_hz(t: np.ndarray) -> float:
    return float(1.0 / np.median(np.diff(t))) if t.size > 1 else float("nan")


# ---------------------------------------------------------------------------------------------
# KF-GINS


def read_kf_gins_imu(path: str | os.PathLike, gps_week: int | None) -> tuple[Group, dict]:
    """KF-GINS IMU text: sow, Δθx Δθy Δθz [rad], Δvx Δvy Δvz [m/s] in FRD → imu group (body RFU axes)."""
    lines = _load_lines(path)
    data = _table(lines, (7,))
    report = _report(lines, "kf-gins-imu")
    t = _sow_to_gps(gps_week, data[:, 0], lines, "kf-gins")
    keep = _clean_time(t, lines, report)
    t, d = t[keep], data[keep]
    attrs = {"sensor": "unknown (KF-GINS text)", "rate_hz": _rate_hz(t), "source": "kf-gins-imu-text",
             "axes": "body: x right, y forward, z up (mapped from KF-GINS forward-right-down)",
             "source_frame": "FRD"}
    imu = make_group("imu", attrs, t=t, dtheta=d[:, 1:4] @ C_FRD_TO_RFU.T, dvel=d[:, 4:7] @ C_FRD_TO_RFU.T)
    return imu, report


def read_kf_gins_gnss(path: str | os.PathLike, gps_week: int | None) -> tuple[Group, Group | None, dict]:
    """KF-GINS GNSS text: sow, lat lon [deg], h, σN σE σD [m] (+ vN vE vD σvN σvE σvD) → gnss/pos, gnss/vel."""
    lines = _load_lines(path)
    data = _table(lines, (7, 13))
    report = _report(lines, "kf-gins-gnss")
    t = _sow_to_gps(gps_week, data[:, 0], lines, "kf-gins")
    keep = _clean_time(t, lines, report)
    t, d = t[keep], data[keep]
    n = len(t)
    attrs = {"source": "kf-gins-gnss-text", "nsats": "-1 = not in the file", "sol_type": "-1 = not in the file"}
    pos = make_group("gnss/pos", attrs, t=t, lat=d[:, 1] * DEG, lon=d[:, 2] * DEG, h=d[:, 3],
                     sigma_enu=d[:, [5, 4, 6]], nsats=np.full(n, -1), sol_type=np.full(n, -1),
                     sol_status=np.zeros(n))
    vel = None
    if d.shape[1] == 13:
        vel = make_group("gnss/vel", attrs, t=t, v_enu=_ned_to_enu(d[:, 7:10]), sigma_v_enu=d[:, [11, 10, 12]],
                         latency=np.zeros(n), sol_type=np.full(n, -1), sol_status=np.zeros(n))
    return pos, vel, report


def _ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    return np.column_stack((v_ned[:, 1], v_ned[:, 0], -v_ned[:, 2]))


def read_kf_gins_nav(path: str | os.PathLike) -> tuple[Group, dict]:
    """KF-GINS truth/nav text: week sow lat lon h vN vE vD roll pitch yaw [deg] → reference group.

    KF-GINS angles are NED/FRD Euler angles: roll about forward (right wing down +), pitch about
    right (nose up +), yaw about down (clockwise from north). The project's roll (about y forward)
    and pitch (about x right) with heading clockwise from north are the same physical angles in
    the same order (heading, then pitch, then roll), so the values carry over unchanged; heading
    is wrapped to [0, 2π).
    """
    lines = _load_lines(path)
    d = _table(lines, (11,))
    report = _report(lines, "kf-gins-nav")
    t = gps_time(d[:, 0], d[:, 1])
    keep = _clean_time(t, lines, report)
    t, d = t[keep], d[keep]
    attrs = {"source": "kf-gins-nav-text", "status": "-1 = not in the file",
             "source_frame": "NED, FRD Euler angles (same physical roll/pitch/heading)"}
    ref = make_group("reference", attrs, t=t, lat=d[:, 2] * DEG, lon=d[:, 3] * DEG, h=d[:, 4],
                     v_enu=_ned_to_enu(d[:, 5:8]), roll=d[:, 8] * DEG, pitch=d[:, 9] * DEG,
                     heading=np.mod(d[:, 10] * DEG, 2 * np.pi), status=np.full(len(t), -1))
    return ref, report


# ---------------------------------------------------------------------------------------------
# RTKLIB solution files (.pos)

def _sigma_enu_from_ecef(C_e_l: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """1σ ENU from RTKLIB's ECEF sd's (sdx sdy sdz sdxy sdyz sdzx; off-diagonals are signed √|cov|)."""
    sx, sy, sz, sxy, syz, szx = (np.sign(sd[:, k]) * sd[:, k] ** 2 for k in range(6))
    P = np.stack([np.stack([sx, sxy, szx], -1), np.stack([sxy, sy, syz], -1), np.stack([szx, syz, sz], -1)], -2)
    P_l = np.einsum("nij,njk,nlk->nil", C_e_l, P, C_e_l)
    return np.sqrt(np.clip(np.diagonal(P_l, axis1=1, axis2=2), 0.0, None))


def _utc_to_gps_offset(t_naive: np.ndarray) -> np.ndarray:
    """GPS − UTC [s] for times given as UTC-calendar seconds since 1980-01-06 (IERS table)."""
    starts = np.array([(np.datetime64(f"{y:04d}-{m:02d}-{d:02d}") - np.datetime64("1980-01-06"))
                       / np.timedelta64(1, "s") for (y, m, d), _ in LEAP_SECONDS])
    values = np.array([0] + [v for _, v in LEAP_SECONDS], dtype=np.float64)
    return values[np.searchsorted(starts, t_naive, side="right")]


def _calendar_seconds(ymdhms: np.ndarray) -> np.ndarray:
    """Seconds since 1980-01-06 00:00:00 of calendar dates (N×6: Y M D h m s), no leap seconds."""
    y, mo, d = (ymdhms[:, k].astype(np.int64) for k in range(3))
    day = (np.asarray(y - 1970, "datetime64[Y]").astype("datetime64[M]") + (mo - 1)).astype("datetime64[D]")
    days = (day + (d - 1) - np.datetime64("1980-01-06", "D")).astype(np.float64)
    return days * 86400.0 + ymdhms[:, 3] * 3600.0 + ymdhms[:, 4] * 60.0 + ymdhms[:, 5]


@dataclass
class _PosColumns:
    """Where the solution columns sit in an RTKLIB .pos row (after the time columns)."""

    kind: str  # "llh" | "xyz"
    time_system: str  # "GPST" | "UTC" | "JST"


def _pos_layout(lines: _Lines) -> _PosColumns:
    cols = [h for h in lines.header if any(k in h for k in ("latitude", "x-ecef", "e-baseline"))]
    if not cols:
        return _PosColumns("llh", "GPST")
    head = cols[-1]
    if "e-baseline" in head:
        raise InputError("RTKLIB ENU-baseline solutions are not supported (export lat/lon/height or "
                         "ECEF x/y/z)", lines.path)
    if "latitude(d'" in head:
        raise InputError("RTKLIB lat/lon in deg-min-sec are not supported (export in degrees)", lines.path)
    system = head.lstrip("%").split()[0].upper()
    if system not in ("GPST", *_TIME_SYSTEM_OFFSET_FROM_UTC_S):
        raise InputError(f"unknown time system {system!r} in the column header (expected GPST, UTC, JST)",
                         lines.path)
    return _PosColumns("xyz" if "x-ecef" in head else "llh", system)


@dataclass
class _PosSolution:
    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    h: np.ndarray
    q: np.ndarray
    ns: np.ndarray
    sigma_enu: np.ndarray
    v_enu: np.ndarray | None
    sigma_v_enu: np.ndarray | None
    attrs: dict
    report: dict


def _pos_time(d: np.ndarray, calendar: bool, time_system: str) -> np.ndarray:
    """GPS seconds from the time columns: Y M D h m s (calendar) or week, seconds of week."""
    if not calendar:
        return gps_time(d[:, 0], d[:, 1])
    t = _calendar_seconds(d[:, :6])
    if time_system != "GPST":
        t = t - _TIME_SYSTEM_OFFSET_FROM_UTC_S[time_system]
        t = t + _utc_to_gps_offset(t)
    return t


def _parse_rtklib_pos(path: str | os.PathLike) -> _PosSolution:
    lines = _load_lines(path, comments=("%", "#"))
    layout = _pos_layout(lines)
    calendar = "/" in lines.lines[0].split()[0]
    prepare = (lambda s: s.replace("/", " ").replace(":", " ")) if calendar else None
    nt = 6 if calendar else 2
    d = _table(lines, (nt + 13, nt + 22), prepare=prepare)
    t = _pos_time(d, calendar, layout.time_system)
    report = _report(lines, "rtklib-pos", time_system=layout.time_system, position=layout.kind)
    keep = _clean_time(t, lines, report)
    t, s = t[keep], d[keep, nt:]
    if layout.kind == "xyz":
        lat, lon, h = ecef_to_geodetic(np.ascontiguousarray(s[:, 0:3]))
        C = C_e_l(lat, lon)
        sigma = _sigma_enu_from_ecef(C, s[:, 5:11])
        v = np.einsum("nij,nj->ni", C, s[:, 13:16]) if s.shape[1] > 13 else None
        sv = _sigma_enu_from_ecef(C, s[:, 16:22]) if s.shape[1] > 13 else None
    else:
        lat, lon, h = s[:, 0] * DEG, s[:, 1] * DEG, s[:, 2]
        sigma = s[:, [6, 5, 7]]
        v = s[:, [14, 13, 15]] if s.shape[1] > 13 else None
        sv = s[:, [17, 16, 18]] if s.shape[1] > 13 else None
    attrs = {"source": "rtklib-pos", "time_system": layout.time_system,
             "time_note": "GPST in file" if layout.time_system == "GPST"
             else f"{layout.time_system} in file, converted to GPST with the GPS-UTC leap-second table",
             "sol_type": "RTKLIB Q (1 fix, 2 float, 3 sbas, 4 dgps, 5 single, 6 ppp)"}
    return _PosSolution(t, lat, lon, h, s[:, 3], s[:, 4], sigma, v, sv, attrs, report)


def read_rtklib_pos(path: str | os.PathLike) -> tuple[Group, Group | None, dict]:
    """RTKLIB solution file → gnss/pos (+ gnss/vel when the file has velocity columns)."""
    sol = _parse_rtklib_pos(path)
    n = len(sol.t)
    pos = make_group("gnss/pos", sol.attrs, t=sol.t, lat=sol.lat, lon=sol.lon, h=sol.h, sigma_enu=sol.sigma_enu,
                     nsats=sol.ns, sol_type=sol.q, sol_status=np.zeros(n))
    vel = None
    if sol.v_enu is not None:
        vel = make_group("gnss/vel", sol.attrs, t=sol.t, v_enu=sol.v_enu, sigma_v_enu=sol.sigma_v_enu,
                         latency=np.zeros(n), sol_type=sol.q, sol_status=np.zeros(n))
    return pos, vel, sol.report


def read_rtklib_reference(path: str | os.PathLike) -> tuple[Group, dict]:
    """RTKLIB solution file as a reference trajectory: attitude NaN, v_enu NaN when absent, status = Q."""
    sol = _parse_rtklib_pos(path)
    n = len(sol.t)
    nan3 = np.full((n, 3), np.nan)
    nan = np.full(n, np.nan)
    extra = {} if sol.sigma_v_enu is None else {"sigma_v_enu": sol.sigma_v_enu}
    ref = make_group("reference", {**sol.attrs, "status": "RTKLIB Q", "attitude": "not in the file (NaN)"},
                     t=sol.t, lat=sol.lat, lon=sol.lon, h=sol.h, v_enu=nan3 if sol.v_enu is None else sol.v_enu,
                     roll=nan, pitch=nan, heading=nan, status=sol.q, sigma_pos_enu=sol.sigma_enu, **extra)
    return ref, sol.report


# ---------------------------------------------------------------------------------------------
# rtklibexplorer GNSS_IMU logger: IMU CSV + RTKLIB time tag

_TAG_HEADER = 60
_TAG_MAGIC = b"TIMETAG RTKLIB"


@dataclass
class TimeTag:
    """An RTKLIB time-tag file: when (logger ms since file open) the data file reached which size."""

    gpst_start: float  # GPS seconds at file open
    tick_f: int  # logger tick (ms) at file open
    ticks_ms: np.ndarray  # per write: ms since file open
    fpos: np.ndarray  # per write: data file size after the write, bytes


def read_time_tag(path: str | os.PathLike) -> TimeTag:
    """Read an RTKLIB ``.tag`` file (60-byte header, u32 tick_f, u32 time, f64 sec, then u32 tick/u32 fpos)."""
    where = os.fspath(path)
    raw = read_bytes(where)
    if not raw.startswith(_TAG_MAGIC):
        raise InputError(f"not an RTKLIB time-tag file (no {_TAG_MAGIC.decode()!r} header)", f"{where}@0")
    if len(raw) < _TAG_HEADER + 16 + 8:
        raise InputError("time-tag file has no tag records", where)
    tick_f, time_s = np.frombuffer(raw, "<u4", 2, _TAG_HEADER)
    sec = float(np.frombuffer(raw, "<f8", 1, _TAG_HEADER + 8)[0])
    nrec = (len(raw) - _TAG_HEADER - 16) // 8
    rec = np.frombuffer(raw, "<u4", 2 * nrec, _TAG_HEADER + 16).reshape(-1, 2).astype(np.int64)
    return TimeTag(float(time_s) + sec - GPS_EPOCH_MINUS_UNIX_EPOCH_S, int(tick_f), rec[:, 0], rec[:, 1])


def _line_end_offsets(lines: _Lines) -> np.ndarray:
    """Byte offset just after each data line in the file."""
    nl = np.flatnonzero(np.frombuffer(lines.raw, np.uint8) == 10) + 1
    ends = np.append(nl, len(lines.raw)) if len(nl) < lines.total else nl
    return ends[lines.numbers - 1]


def _imu_clock_to_gps(imu_s: np.ndarray, lines: _Lines, tag: TimeTag, report: dict) -> np.ndarray:
    """GPS time of IMU clock readings, from when their lines reached the file (RTKLIB time tag).

    Each line's arrival is the first tag record whose file size covers the line's end; arrival
    (tag tick / 1000 after ``gpst_start``) is fitted as ``offset + scale × imu_s`` and the line is
    shifted down to the earliest arrival (the lower envelope: minimum logging latency). Files
    whose CR+LF line ends were turned into LF (git does) are recognized from the tag's final size.
    If the tag does not describe this file, the rtklibexplorer converter's rule is used: first
    sample at file open, span stretched to the last tag tick.
    """
    ends = _line_end_offsets(lines)
    size, n_lf = len(lines.raw), lines.raw.count(b"\n") - lines.raw.count(b"\r\n")
    final = int(tag.fpos[-1])
    if final == size + n_lf and n_lf:
        ends = ends + lines.numbers  # one CR lost per line up to and including this one
    if final not in (size, size + n_lf):
        report["time_method"] = (f"span (tag final size {final} != file size {size}: first sample at file "
                                 "open, stretched to the last tag tick)")
        rel = imu_s - imu_s[0]
        return tag.gpst_start + rel * (tag.ticks_ms[-1] / 1000.0) / rel[-1]
    k = np.minimum(np.searchsorted(tag.fpos, ends, side="left"), len(tag.fpos) - 1)
    arrival = tag.ticks_ms[k] / 1000.0
    A = np.column_stack((np.ones_like(imu_s), imu_s - imu_s[0]))
    (offset, scale), *_ = np.linalg.lstsq(A, arrival, rcond=None)
    resid = arrival - A @ (offset, scale)
    report["time_method"] = "tag arrival fit (lower envelope)"
    report["clock_fit"] = {"scale": float(scale), "latency_spread_s": float(resid.max() - resid.min()),
                           "residual_rms_s": float(np.sqrt(np.mean(resid**2)))}
    return tag.gpst_start + offset + resid.min() + scale * (imu_s - imu_s[0])


def _raw_imu_lines(lines: _Lines) -> None:
    """The logger starts and may stop mid-line: drop the first line, and the last one if unterminated."""
    lines.take(slice(1, None), "partial")
    if not lines.raw.endswith(b"\n") and lines.numbers.size and lines.numbers[-1] == lines.total:
        lines.take(slice(0, -1), "partial")
    if not lines.lines:
        raise InputError("no complete IMU lines", lines.path)


def read_rtklibexplorer_imu(path: str | os.PathLike, tag_path: str | os.PathLike | None = None
                            ) -> tuple[Group, dict]:
    """rtklibexplorer IMU CSV → imu group (IMU frame, rates integrated to increments).

    Raw log (7 columns: acc x y z [g], gyro x y z [deg/s], IMU ms since power-up) with its RTKLIB
    time tag (default ``path + '.tag'``), or the converted ``_sf.csv`` (11 columns: GPST seconds
    since 1970, acc [g], gyro [rad/s], 4 unused). Increments are trapezoidal between consecutive
    samples; the first sample has none and is dropped (counted as ``no_increment``).
    """
    lines = _load_lines(path)
    ncols = len(lines.lines[min(1, len(lines.lines) - 1)].split(","))
    if ncols == 7:
        _raw_imu_lines(lines)
    d = _table(lines, (7, 11), sep=",")
    report = _report(lines, "rtklibexplorer-imu")
    if d.shape[1] == 7:
        tag = read_time_tag(tag_path if tag_path is not None else os.fspath(path) + ".tag")
        t = _imu_clock_to_gps(d[:, 6] / 1000.0, lines, tag, report)
        gyro, source = d[:, 3:6] * DEG, "rtklibexplorer-csv"
    else:
        t = d[:, 0] - GPS_EPOCH_MINUS_UNIX_EPOCH_S
        gyro, source = d[:, 4:7], "rtklibexplorer-sf-csv"
    accel = d[:, 0:3] * G0 if d.shape[1] == 7 else d[:, 1:4] * G0
    keep = _clean_time(t, lines, report)
    t, gyro, accel = t[keep], gyro[keep], accel[keep]
    if len(t) < 2:
        raise InputError("fewer than two IMU samples: no increment can be formed", lines.path)
    dt = np.diff(t)[:, None]
    report["skipped"]["no_increment"] = 1
    report["rows"] -= 1
    attrs = {"sensor": "unknown (rtklibexplorer GNSS_IMU logger)", "rate_hz": _rate_hz(t), "source": source,
             "axes": "IMU frame (no remapping)",
             "units_note": "acc g → m/s² (×9.80665), gyro → rad/s; increments = trapezoid of rates over dt"}
    imu = make_group("imu", attrs, t=t[1:], dtheta=0.5 * (gyro[1:] + gyro[:-1]) * dt,
                     dvel=0.5 * (accel[1:] + accel[:-1]) * dt)
    return imu, report


# ---------------------------------------------------------------------------------------------
# Dispatch by format name (the CLI's --imu-format / --gnss-format / --reference-format)


def _unknown(kind: str, fmt: str, known: tuple[str, ...]) -> InputError:
    return InputError(f"unknown {kind} format {fmt!r} (known: {', '.join(known)})")


def read_imu_text(path: str | os.PathLike, fmt: str, gps_week: int | None = None) -> tuple[Group, dict]:
    """IMU text file in format ``kf-gins`` or ``rtklibexplorer`` → (imu group, report)."""
    if fmt == "kf-gins":
        return read_kf_gins_imu(path, gps_week)
    if fmt == "rtklibexplorer":
        return read_rtklibexplorer_imu(path)
    raise _unknown("IMU text", fmt, IMU_TEXT_FORMATS)


def read_gnss_text(path: str | os.PathLike, fmt: str, gps_week: int | None = None
                   ) -> tuple[dict[str, Group], dict]:
    """GNSS solution text (``kf-gins`` or ``rtklib-pos``) → ({"gnss/pos": .., "gnss/vel": ..}, report)."""
    if fmt == "kf-gins":
        pos, vel, report = read_kf_gins_gnss(path, gps_week)
    elif fmt == "rtklib-pos":
        pos, vel, report = read_rtklib_pos(path)
    else:
        raise _unknown("GNSS text", fmt, GNSS_TEXT_FORMATS)
    return {g.name: g for g in (pos, vel) if g is not None}, report


def read_reference_text(path: str | os.PathLike, fmt: str) -> tuple[Group, dict]:
    """Reference trajectory text (``kf-gins-nav`` or ``rtklib-pos``) → (reference group, report)."""
    if fmt == "kf-gins-nav":
        return read_kf_gins_nav(path)
    if fmt == "rtklib-pos":
        return read_rtklib_reference(path)
    raise _unknown("reference", fmt, REFERENCE_FORMATS)
