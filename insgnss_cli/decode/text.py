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

import io
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from insgnss_cli import GPS_WEEK_S
from insgnss_cli.errors import InputError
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
# Reading numeric tables, in blocks of a few MB split at line ends
#
# A block of plain numeric lines is read by the compiled reader (decode/fastfloat.py: exact,
# bit-identical to np.loadtxt, ~0.9 GB/s) straight into the float table, when numba is loaded
# already (``process``: its filter kernels; ``convert`` of text stays without numba: with it, the
# 88 MB KF-GINS IMU text took 290 MB instead of 163 MB and 1.3 s instead of 1.0 s). Else, or when
# that reader bails, the block goes to numpy's C reader (np.loadtxt on the block's bytes: no Python
# string per line; 130-220 MB/s on one core, where splitting, stripping and listing the whole
# file's lines first ran at ~95 MB/s and held ~5× the file size) when it has no comment character;
# the row count must then equal the block's line count (no blank line skipped) and the column
# count the table's. A block with comments, blank lines or a line the C reader refuses is read
# line by line: the same counts, line numbers and one-line errors as a whole-file read. Memory:
# the float table (filled in place, sized from the file size) plus one block.

CHUNK_BYTES = 2 << 20  # block size: numpy's per-call costs are paid off at ~0.5 MB; memory grows with it
COMMENTS = ("#", "%")
_COMMENT_BYTES = (b"#", b"%")
_SNIFF_LINES = 2  # data lines a format looks at to choose its layout


def read_bytes(path: str | os.PathLike) -> bytes:
    """The whole file; a missing file, a directory or an unreadable file is an InputError."""
    where = os.fspath(path)
    with _open_text(where) as f:
        return _read(f, -1, where)


def _open_text(where: str):
    if os.path.isdir(where):
        raise InputError("is a directory, expected a file", where)
    try:
        return open(where, "rb")
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), where) from None


def _read(f, size: int, where: str) -> bytes:
    try:
        return f.read(size)
    except OSError as exc:
        raise InputError(exc.strerror or str(exc), where) from None


@dataclass(frozen=True)
class _Layout:
    """How a format's data lines are read (chosen from its first data lines)."""

    ncols: tuple[int, ...]  # allowed column counts
    sep: str | None = None  # None: whitespace
    as_space: bytes = b""  # characters read as separators (RTKLIB dates and times: "/" and ":")
    partial_ends: bool = False  # a logger's file: the first data line and an unterminated last line are cut

    def separator(self) -> str:
        return "whitespace-separated" if self.sep is None else f"{self.sep!r}-separated"


@dataclass
class _Table:
    """The numeric rows of a text file, with their 1-based line numbers and what was skipped."""

    path: str
    data: np.ndarray
    numbers: np.ndarray
    first: list[str]  # the first data lines (stripped), as the format saw them
    total: int  # lines in the file
    size: int  # bytes in the file
    lf_only: int  # line ends that are a bare LF (no CR before it), counted with ``ends``
    ends: np.ndarray | None = None  # byte offset just after each row's line (when asked for)
    skipped: dict[str, int] = field(default_factory=dict)

    def where(self, i: int) -> str:
        return f"{self.path}:{int(self.numbers[i])}"

    def count(self, reason: str, n: int) -> None:
        if n:
            self.skipped[reason] = self.skipped.get(reason, 0) + n

    def take(self, index: slice | np.ndarray, reason: str) -> None:
        """Keep only rows[index]; count the others as skipped for ``reason``."""
        before = len(self.numbers)
        self.data, self.numbers = self.data[index], self.numbers[index]
        if self.ends is not None:
            self.ends = self.ends[index]
        self.count(reason, before - len(self.numbers))


class _Rows:
    """A float table filled block by block: sized from the file size and the rows per byte so
    far, grown by at least a quarter when the estimate was short."""

    def __init__(self) -> None:
        self.buf: np.ndarray | None = None
        self.n = 0

    def room(self, rows: int, ncols: int, estimate: int) -> None:
        """Make room for ``rows`` more rows of ``ncols`` columns (the table's, once it has rows)."""
        if self.buf is None:
            self.buf = np.empty((max(estimate, rows), ncols))
        elif self.n + rows > len(self.buf):
            grown = np.empty((max(self.n + rows, estimate, len(self.buf) * 5 // 4), self.buf.shape[1]))
            grown[: self.n] = self.buf[: self.n]
            self.buf = grown

    def add(self, d: np.ndarray, estimate: int) -> None:
        self.room(len(d), d.shape[1], estimate)
        self.buf[self.n: self.n + len(d)] = d
        self.n += len(d)

    def free(self) -> np.ndarray:
        """The unused rows, flat (row after row): where the compiled reader writes."""
        return self.buf.reshape(-1)[self.n * self.buf.shape[1]:]

    def array(self) -> np.ndarray:
        return np.zeros((0, 0)) if self.buf is None else self.buf[: self.n]


def _first_data_lines(f, where: str) -> tuple[list[str], list[str], int]:
    """The first data lines (stripped) of the file's first block, the comment lines before them,
    and the byte offset after the first data line (0 if none)."""
    head = _read(f, CHUNK_BYTES, where)
    f.seek(0)
    found: list[str] = []
    comments: list[str] = []
    pos = cut = 0
    while pos < len(head) and len(found) < _SNIFF_LINES:
        end = head.find(b"\n", pos)
        end = len(head) if end < 0 else end + 1
        s = head[pos:end].decode("latin-1").strip()
        if s and not s.startswith(COMMENTS):
            found.append(s)
            cut = cut or end
        elif s and not found:
            comments.append(s)
        pos = end
    return found, comments, cut


def _blocks(f, where: str, first_cut: int):
    """(offset, bytes) pieces of the file ending at line ends (the last may not): the head up to
    ``first_cut``, then blocks of about CHUNK_BYTES."""
    if first_cut:
        yield 0, _read(f, first_cut, where)
    offset, tail = first_cut, b""
    while True:
        block = _read(f, CHUNK_BYTES, where)
        if not block:
            break
        cut = block.rfind(b"\n") + 1
        if cut == 0:
            tail += block
            continue
        piece, tail = tail + block[:cut], block[cut:]
        yield offset, piece
        offset += len(piece)
    if tail:
        yield offset, tail


def _read_table(path: str | os.PathLike, layout_of: Callable[[list[str], list[str]], _Layout],
                need_ends: bool = False) -> _Table:
    """Parse a text file's data lines as a float table (see the section comment); ``layout_of``
    gets the first data lines and the comment lines before them. Non-finite rows are dropped and
    counted."""
    where = os.fspath(path)
    with _open_text(where) as f:
        first, comments, first_cut = _first_data_lines(f, where)
        layout = layout_of(first, comments) if first else _Layout((0,))
        file_size = os.fstat(f.fileno()).st_size
        tab = _Table(where, np.zeros((0, 0)), np.zeros(0, np.int64), first, 0, 0, 0)
        rows, numbers, ends, slow = _Rows(), [], [], []
        allowed, line0 = layout.ncols, 1
        translate = bytes.maketrans(layout.as_space, b" " * len(layout.as_space)) if layout.as_space else None
        sep = _fast_sep(layout)

        def estimate(n_block: int) -> int:  # rows of the whole file, from the rows per byte so far
            return int((rows.n + n_block) / max(tab.size, 1) * file_size * 1.02) + 16

        for offset, piece in _blocks(f, where, first_cut):
            nul = piece.find(b"\0")
            if nul >= 0:
                raise InputError("binary data (NUL byte), expected a text file", f"{where}@{offset + nul}")
            head = offset == 0 and first_cut > 0
            tab.size += len(piece)
            body, cut = piece, 0
            if layout.partial_ends and not head and not piece.endswith(b"\n"):  # the logger stopped mid-line
                tail = piece[piece.rfind(b"\n") + 1:].strip()
                if tail and not tail.startswith(_COMMENT_BYTES):
                    body, cut = piece[: piece.rfind(b"\n") + 1], 1
                    tab.count("partial", 1)

            src = body if translate is None or head else body.translate(translate)
            fast = None if head or sep is None or _has_comment(body) else _parse_fast(rows, src, sep, allowed,
                                                                                      estimate)
            if fast is not None:
                body_lines = fast
                allowed = (rows.buf.shape[1],)
                num = np.arange(line0, line0 + body_lines, dtype=np.int64)
            else:
                body_lines = body.count(b"\n") + (not body.endswith(b"\n")) if body else 0
                d, num = _parse_block(tab, body, src, line0, body_lines, layout, allowed, translate, head)
                if len(d):
                    allowed = (d.shape[1],)
                    slow.append((rows.n, rows.n + len(d)))
                    rows.add(d, estimate(len(d)))
            n_lines = body_lines + cut
            if len(num):
                numbers.append(num)
            if need_ends:  # from the LF positions: each line's end, and the LFs without a CR before them
                raw = np.frombuffer(piece, np.uint8)
                lf = np.flatnonzero(raw == 10)
                tab.lf_only += len(lf) - int(np.count_nonzero(raw[lf[lf > 0] - 1] == 13))  # (pieces end at LFs)
                if len(num):
                    ends.append((offset + np.append(lf + 1, len(piece)))[num - line0])
            line0 += n_lines
    tab.total = line0 - 1
    if rows.n == 0:
        if not tab.skipped.get("comment") and tab.skipped.get("blank", 0) == tab.total:
            raise InputError("empty file", where)
        if tab.skipped.get("partial"):
            raise InputError("no complete data lines (the first and an unterminated last line are cut)", where)
        raise InputError("no data lines (only comments or blank lines)", where)
    tab.data, tab.numbers = rows.array(), np.concatenate(numbers)
    tab.ends = np.concatenate(ends) if need_ends else None
    # "nan"/"inf" tokens parse as numbers in the slow path (the compiled reader bails on them):
    # such rows are dropped and counted
    bad = [a + np.flatnonzero(~np.isfinite(tab.data[a:b]).all(axis=1)) for a, b in slow]
    bad = np.concatenate(bad) if bad else np.zeros(0, np.int64)
    if len(bad):
        if len(bad) == len(tab.data):
            raise InputError("every data line has a NaN or infinite value", where)
        finite = np.ones(len(tab.data), bool)
        finite[bad] = False
        tab.take(np.flatnonzero(finite), "non-finite value")
    return tab


def _has_comment(piece: bytes) -> bool:
    return any(c in piece for c in _COMMENT_BYTES)


def _fast_sep(layout: _Layout) -> int | None:
    """The compiled reader's separator for a layout (-1: whitespace), or None when it is not to be
    used: a separator it does not know, or numba not loaded (see the section comment)."""
    if "numba" not in sys.modules:
        return None
    if layout.sep is None:
        return -1
    if len(layout.sep) == 1 and layout.sep not in " \t\r\n0123456789+-.eE":
        return ord(layout.sep)
    return None


def _parse_fast(rows: _Rows, piece: bytes, sep: int, allowed: tuple[int, ...],
                estimate: Callable[[int], int]) -> int | None:
    """Read a block of plain numeric lines with the compiled reader (:mod:`.fastfloat`) straight into
    ``rows``: its line count, or None when the reader bailed (nothing is kept then)."""
    from insgnss_cli.decode.fastfloat import BAILED, FULL, parse_table

    text, want = np.frombuffer(piece, np.uint8), np.array(allowed, np.int64)
    if rows.buf is None:  # the first rows: the column count is not known yet
        out = np.empty((piece.count(b"\n") + 1) * max(allowed))
        n, ncols = parse_table(text, sep, want, out)
        if n in (BAILED, FULL):
            return None
        rows.add(out[: n * ncols].reshape(n, ncols), estimate(n))
        return n
    ncols = rows.buf.shape[1]
    n, _ = parse_table(text, sep, want, rows.free())
    if n == FULL:  # the estimate was short: room for the most lines the block can hold (2 bytes a field)
        rows.room(len(piece) // (2 * ncols) + 1, ncols, estimate(0))
        n, _ = parse_table(text, sep, want, rows.free())
    if n in (BAILED, FULL):  # FULL again: a line with more columns than the table's
        return None
    rows.n += n
    return n


def _parse_block(tab: _Table, piece: bytes, src: bytes, line0: int, n_lines: int, layout: _Layout,
                 allowed: tuple[int, ...], translate: bytes | None, head: bool) -> tuple[np.ndarray, np.ndarray]:
    """Rows and line numbers of one block (``src``: its bytes with ``translate`` applied unless
    ``head``): numpy's C reader when the block is plain numbers only, else line by line."""
    if not piece:
        return np.zeros((0, 1)), np.zeros(0, np.int64)
    if not head and not _has_comment(piece):
        try:
            d = np.loadtxt(io.BytesIO(src), dtype=np.float64, delimiter=layout.sep, comments=None, ndmin=2,
                           encoding="latin-1")
        except ValueError:
            d = None
        if d is not None and len(d) == n_lines and d.shape[1] in allowed:
            return d, np.arange(line0, line0 + n_lines, dtype=np.int64)
    return _parse_lines(tab, piece, line0, layout, allowed, translate, head)


def _parse_lines(tab: _Table, piece: bytes, line0: int, layout: _Layout, allowed: tuple[int, ...],
                 translate: bytes | None, head: bool) -> tuple[np.ndarray, np.ndarray]:
    """One block line by line: comment and blank lines are counted, the rest parsed."""
    text = piece.decode("latin-1").split("\n")  # latin-1: one char per byte, offsets stay aligned
    if text and text[-1] == "":
        text.pop()
    data, numbers = [], []
    for i, line in enumerate(text):
        s = line.strip()
        if not s:
            tab.count("blank", 1)
        elif s.startswith(COMMENTS):
            tab.count("comment", 1)
        else:
            data.append(s)
            numbers.append(line0 + i)
    if head and layout.partial_ends and data:  # the logger started mid-line
        data, numbers = data[1:], numbers[1:]
        tab.count("partial", 1)
    num = np.array(numbers, dtype=np.int64)
    if not data:
        return np.zeros((0, allowed[0] if allowed[0] else 1)), num
    prepared = data if translate is None else [s.translate({c: " " for c in layout.as_space}) for s in data]
    try:
        d = np.loadtxt(prepared, dtype=np.float64, delimiter=layout.sep, comments=None, ndmin=2)
    except ValueError as exc:
        raise _diagnose(tab.path, num, data, prepared, layout, allowed, exc) from None
    if d.shape[1] not in allowed:
        raise _column_error(allowed, d.shape[1], f"{tab.path}:{int(num[0])}", layout)
    return d, num


def _column_error(ncols: tuple[int, ...], found: int, where: str, layout: _Layout) -> InputError:
    return InputError(f"expected {' or '.join(map(str, ncols))} columns, found {found} "
                      f"({layout.separator()})", where)


def _diagnose(path: str, numbers: np.ndarray, original: list[str], text: list[str], layout: _Layout,
              ncols: tuple[int, ...], exc: ValueError) -> InputError:
    """The first line that breaks the table (column count or a non-numeric field), in file order."""
    sep = layout.sep
    first = len(text[0].split(sep))
    allowed = (first,) if first in ncols else ncols
    for i, line in enumerate(text):
        row = line.split(sep)
        where = f"{path}:{int(numbers[i])}"
        if len(row) not in allowed:
            return _column_error(allowed, len(row), where, layout)
        for j, tok in enumerate(row):
            try:
                float(tok)
            except ValueError:
                cols = [c.strip() for c in original[i].split(sep)]  # column as the user sees it
                col = cols.index(tok.strip()) + 1 if tok.strip() in cols else j + 1
                return InputError(f"not a number in column {col}: {tok.strip()[:40]!r} ({layout.separator()})",
                                  where)
    return InputError(f"unreadable numeric table ({exc})", path)


def _report(lines: _Table, fmt: str, **extra: object) -> dict:
    return {"file": lines.path, "format": fmt, "lines_read": lines.total, "skipped": dict(lines.skipped),
            **extra}


def _clean_time(t: np.ndarray, lines: _Table, report: dict) -> np.ndarray:
    """Mask of rows to keep (time strictly increasing); fills duplicates/backwards/gaps in report."""
    keep, check = monotonic_mask(t, gap_factor=GAP_FACTOR)
    report.update(check.as_dict())
    report["rows"] = int(np.count_nonzero(keep))
    if report["rows"] == 0:
        raise InputError("no usable rows", lines.path)
    return keep


def _kept(t: np.ndarray, lines: _Table, report: dict) -> tuple[np.ndarray, np.ndarray]:
    """Times and rows after :func:`_clean_time` (no copy when every row is kept)."""
    keep = _clean_time(t, lines, report)
    if keep.all():
        return t, lines.data
    return t[keep], lines.data[keep]


def _sow_to_gps(week: int | None, sow: np.ndarray, lines: _Table, fmt: str) -> np.ndarray:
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


def _frd_to_rfu(d: np.ndarray, c0: int) -> np.ndarray:
    """C_FRD_TO_RFU x of the FRD vectors in columns c0..c0+2 of ``d`` (N, ·): the matrix is a signed
    permutation, so its rows pick and sign columns (exact, one pass; no 0·x terms)."""
    out = np.empty((d.shape[0], 3))
    for i, row in enumerate(C_FRD_TO_RFU):
        j = int(np.flatnonzero(row)[0])
        np.multiply(d[:, c0 + j], row[j], out=out[:, i])
    return out


def read_kf_gins_imu(path: str | os.PathLike, gps_week: int | None) -> tuple[Group, dict]:
    """KF-GINS IMU text: sow, Δθx Δθy Δθz [rad], Δvx Δvy Δvz [m/s] in FRD → imu group (body RFU axes)."""
    lines = _read_table(path, lambda first, header: _Layout((7,)))
    report = _report(lines, "kf-gins-imu")
    t = _sow_to_gps(gps_week, lines.data[:, 0], lines, "kf-gins")
    t, d = _kept(t, lines, report)
    attrs = {"sensor": "unknown (KF-GINS text)", "rate_hz": _rate_hz(t), "source": "kf-gins-imu-text",
             "axes": "body: x right, y forward, z up (mapped from KF-GINS forward-right-down)",
             "source_frame": "FRD"}
    imu = make_group("imu", attrs, t=t, dtheta=_frd_to_rfu(d, 1), dvel=_frd_to_rfu(d, 4))
    return imu, report


def read_kf_gins_gnss(path: str | os.PathLike, gps_week: int | None) -> tuple[Group, Group | None, dict]:
    """KF-GINS GNSS text: sow, lat lon [deg], h, σN σE σD [m] (+ vN vE vD σvN σvE σvD) → gnss/pos, gnss/vel."""
    lines = _read_table(path, lambda first, header: _Layout((7, 13)))
    report = _report(lines, "kf-gins-gnss")
    t = _sow_to_gps(gps_week, lines.data[:, 0], lines, "kf-gins")
    t, d = _kept(t, lines, report)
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
    lines = _read_table(path, lambda first, header: _Layout((11,)))
    report = _report(lines, "kf-gins-nav")
    t = gps_time(lines.data[:, 0], lines.data[:, 1])
    t, d = _kept(t, lines, report)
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


def _pos_layout(header: list[str], where: str) -> _PosColumns:
    cols = [h for h in header if any(k in h for k in ("latitude", "x-ecef", "e-baseline"))]
    if not cols:
        return _PosColumns("llh", "GPST")
    head = cols[-1]
    if "e-baseline" in head:
        raise InputError("RTKLIB ENU-baseline solutions are not supported (export lat/lon/height or "
                         "ECEF x/y/z)", where)
    if "latitude(d'" in head:
        raise InputError("RTKLIB lat/lon in deg-min-sec are not supported (export in degrees)", where)
    system = head.lstrip("%").split()[0].upper()
    if system not in ("GPST", *_TIME_SYSTEM_OFFSET_FROM_UTC_S):
        raise InputError(f"unknown time system {system!r} in the column header (expected GPST, UTC, JST)",
                         where)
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
    columns: list[_PosColumns] = []

    def layout_of(first: list[str], header: list[str]) -> _Layout:  # Y/M/D h:m:s or week, seconds of week
        columns.append(_pos_layout(header, os.fspath(path)))
        nt = 6 if "/" in first[0].split()[0] else 2
        return _Layout((nt + 13, nt + 22), as_space=b"/:" if nt == 6 else b"")

    lines = _read_table(path, layout_of)
    layout = columns[0]
    calendar = "/" in lines.first[0].split()[0]
    nt = 6 if calendar else 2
    t = _pos_time(lines.data, calendar, layout.time_system)
    report = _report(lines, "rtklib-pos", time_system=layout.time_system, position=layout.kind)
    t, d = _kept(t, lines, report)
    s = d[:, nt:]
    if layout.kind == "xyz":
        from insgnss_cli.nav.earth import C_e_l, ecef_to_geodetic  # numba-compiled: ~100 MB, only here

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


def _imu_clock_to_gps(imu_s: np.ndarray, lines: _Table, tag: TimeTag, report: dict) -> np.ndarray:
    """GPS time of IMU clock readings, from when their lines reached the file (RTKLIB time tag).

    Each line's arrival is the first tag record whose file size covers the line's end; arrival
    (tag tick / 1000 after ``gpst_start``) is fitted as ``offset + scale × imu_s`` and the line is
    shifted down to the earliest arrival (the lower envelope: minimum logging latency). Files
    whose CR+LF line ends were turned into LF (git does) are recognized from the tag's final size.
    If the tag does not describe this file, the rtklibexplorer converter's rule is used: first
    sample at file open, span stretched to the last tag tick.
    """
    ends = lines.ends
    size, n_lf = lines.size, lines.lf_only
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


def read_rtklibexplorer_imu(path: str | os.PathLike, tag_path: str | os.PathLike | None = None
                            ) -> tuple[Group, dict]:
    """rtklibexplorer IMU CSV → imu group (IMU frame, rates integrated to increments).

    Raw log (7 columns: acc x y z [g], gyro x y z [deg/s], IMU ms since power-up) with its RTKLIB
    time tag (default ``path + '.tag'``), or the converted ``_sf.csv`` (11 columns: GPST seconds
    since 1970, acc [g], gyro [rad/s], 4 unused). Increments are trapezoidal between consecutive
    samples; the first sample has none and is dropped (counted as ``no_increment``).
    """
    def layout_of(first: list[str], header: list[str]) -> _Layout:  # the raw log (7 columns) is cut at both ends
        return _Layout((7, 11), ",", partial_ends=len(first[min(1, len(first) - 1)].split(",")) == 7)

    lines = _read_table(path, layout_of, need_ends=True)
    d = lines.data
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
