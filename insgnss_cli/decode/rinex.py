"""RINEX 2.10/2.11 and 3.02–3.05 observation and navigation files → trial groups.

Plain, gzip (``gzip``), Hatanaka compact RINEX and unix-compress ``.Z`` (both via the
``hatanaka`` package) are recognised by content, never by file name.

Observation files (``gnss/obs`` + ``gnss/epochs``), one row per satellite-signal:

* ``signal`` is the RINEX 3 *code* observation type of the signal (``insgnss_cli.gnss.signals``):
  the C/L/D/S observables of one band+attribute (``C1C L1C D1C S1C``) form one row; a signal with
  phase or Doppler but no code still gets a row (psr NaN). S-only signals get no row.
  RINEX 3.02 BeiDou band 1 (B1I) is renamed to band 2 as RINEX 3.03 defines it (``C1I`` → ``C2I``).
* RINEX 2 observation types map per system (RINEX 2.11 §5.1, the RTKLIB convention, except
  GPS/QZSS ``C2`` which is named like the NovAtel L2C M signal of this project):

  ======  ===========================  ===========  ==================
  type    GPS / QZSS                   GLONASS      Galileo / SBAS
  ======  ===========================  ===========  ==================
  C1      C1C                          C1C          C1X / C1C
  P1      C1W                          C1P          —
  C2      C2S                          C2C          —
  P2      C2W                          C2P          —
  C5      C5X                          —            C5X / C5X
  C6,C7,  —                            —            C6X, C7X, C8X (Gal)
  C8
  ======  ===========================  ===========  ==================

  The phase/Doppler/SNR of band 1 (``L1 D1 S1``) join C1 when the file has C1, else P1; band 2
  (``L2 D2 S2``) joins P2 when the file has P2, else C2 — so ``L1 C1 L2 P2`` gives rows C1C and C2W.
* ``adr`` = − RINEX phase (cycles): NovAtel's accumulated Doppler range has the opposite sign of
  the RINEX carrier phase, and ``adr`` means the same for every source.
* LLI of the phase: ``phase_lock`` = phase present and LLI bit 0 (loss of lock) clear;
  ``parity_known`` = LLI bit 1 (half-cycle ambiguity) clear; ``code_lock`` = psr present.
  RINEX has no lock time, σ's or tracking status: ``locktime``/``psr_std``/``adr_std`` NaN, ``status`` 0.
* Epoch time tags are in the file's time system (``TIME OF FIRST OBS``; GPS unless a single-system
  file says otherwise): GPS/GAL/QZS/IRN = GPS seconds, BDT = GPS − 14 s, GLO = UTC (RINEX writes
  GLONASS time tags in UTC(SU), without the +3 h of GLONASS system time) → + leap seconds
  (header ``LEAP SECONDS`` when present, else the IERS table below).
* ``prn``: the RINEX satellite number, except SBAS (``S20`` → PRN 120) and QZSS (``J01`` → PRN 193).
* ``glo_freq`` from ``GLONASS SLOT / FRQ #`` (0 when unknown; ``freq_hz`` is then NaN for the
  GLONASS FDMA bands); ``freq_hz`` from :func:`insgnss_cli.gnss.signals.carrier_frequency_hz`.
* Epoch flags: 0 kept; 1 (power failure) kept and counted; 2–5 (event: header records follow) the
  records are skipped, counted, and a new ``SYS / # / OBS TYPES`` / ``# / TYPES OF OBSERV`` in them
  applies from there on; 6 (cycle-slip records) skipped and counted.
* Epochs whose time does not increase are dropped (``timing.monotonic_mask``) and reported.

Speed: the whole body is parsed by one compiled scan (numba) over the file bytes with the fixed
RINEX columns (F14.3 + LLI + SSI per observation), ~100 MB/s; Python touches only headers.

Navigation files: ``gnss/ephemeris`` (GPS, QZSS, Galileo, BeiDou Keplerian, ``nav_source`` =
RINEX), ``gnss/glonass_ephemeris`` and ``gnss/iono`` (Klobuchar α/β from ``ION ALPHA``/``ION BETA``
or ``IONOSPHERIC CORR GPSA/GPSB``). Times: ``t_oe``/``t_oc`` GPS seconds; BeiDou BDT week + 1356
and +14 s; Galileo's week in RINEX 3 is already the GPS week (RINEX 3.05 Table A8); ``toe``/``toc``
stay seconds of the system's own week. GLONASS: epoch (UTC) + leap seconds → ``t_b``, km → m,
``tau_n`` = − (RINEX "−TauN").

Damaged input (unknown version, obs-type counts the records contradict, cut lines, non-numeric
fields, garbage lines) is counted per reason with the first line numbers in the report and the
damaged record skipped; :class:`InputError` only when nothing usable remains.
"""

from __future__ import annotations

import calendar
import gzip
import math
import re
import zlib
from pathlib import Path

import numpy as np
from numba import njit

from insgnss_cli.decode.sniff import is_crinex, sniff_rinex  # noqa: F401  (sniff_rinex: the reader's API)
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.signals import carrier_frequency_hz
from insgnss_cli.schema import NAV_SOURCES, SYSTEMS, Group, make_group
from insgnss_cli.timing import LEAP_SECONDS, leap_seconds_on, monotonic_mask

GPS_EPOCH_DAYS = 722820  # datetime.date(1980, 1, 6).toordinal()
BDT_GPS_WEEK = 1356  # BDT week 0 = GPS week 1356 (2006-01-01)
BDT_GPS_S = 14.0  # GPS − BDT, s

# RINEX system letter → schema code, and the order systems are indexed in the compiled scans.
SYS_LETTERS = "GRSECJI"
LETTER_TO_SYSTEM = {"G": SYSTEMS["GPS"], "R": SYSTEMS["GLONASS"], "S": SYSTEMS["SBAS"], "E": SYSTEMS["GALILEO"],
                    "C": SYSTEMS["BEIDOU"], "J": SYSTEMS["QZSS"], "I": SYSTEMS["NAVIC"]}  # fmt: skip
SYSTEM_TO_LETTER = {v: k for k, v in LETTER_TO_SYSTEM.items()}
PRN_OFFSET = {"S": 100, "J": 192}  # RINEX satellite number → PRN
TIME_SYSTEM_OFFSET = {"GPS": 0.0, "GAL": 0.0, "QZS": 0.0, "IRN": 0.0, "BDT": BDT_GPS_S}  # "GLO"/"UTC": leap s

# Reasons a body line can be skipped (line codes of the compiled scans).
_OK, _BLANK, _BAD_EPOCH, _BAD_FIELD, _TOO_LONG, _BAD_SAT, _UNDECLARED, _ORPHAN = 0, 1, 2, 3, 4, 5, 6, 7
_EVENT, _SLIP, _CUT, _OF_BAD_EPOCH, _EVENT_EPOCH = 8, 9, 10, 11, 12
REASONS = {
    _BLANK: "blank line",
    _BAD_EPOCH: "damaged epoch line (cut, non-numeric or impossible date/flag)",
    _BAD_FIELD: "satellite record with a non-numeric or cut field",
    _TOO_LONG: "satellite record longer than the header's observation types",
    _BAD_SAT: "satellite record with an unknown system or satellite number",
    _UNDECLARED: "satellite record of a system without declared observation types",
    _ORPHAN: "line outside any epoch (unrecognised)",
    _EVENT: "header record inside the body (epoch flag 2-5)",
    _SLIP: "cycle-slip record (epoch flag 6)",
    _CUT: "epoch cut short (satellite list or records interrupted)",
    _OF_BAD_EPOCH: "record of a damaged epoch",
    _EVENT_EPOCH: "event epoch line (flag 2-5)",
}
_NOT_DAMAGE = (_OK, _EVENT, _EVENT_EPOCH, _SLIP)
_POW10 = 10.0 ** np.arange(23)


# ============================================================================== compiled scans


@njit(cache=True)
def _days_from_civil(y, m, d):
    """Days since 0001-01-01 (proleptic Gregorian, = date.toordinal() - 1)."""
    y2 = y - 1 if m <= 2 else y
    era = (y2 if y2 >= 0 else y2 - 399) // 400
    yoe = y2 - era * 400
    mp = m + 9 if m <= 2 else m - 3
    doy = (153 * mp + 2) // 5 + d - 1
    doe = yoe * 365 + yoe // 4 - yoe // 100 + doy
    return era * 146097 + doe - 306  # 0000-03-01 based → 0001-01-01 based


@njit(cache=True)
def _num(buf, a, b, e, out, j):
    """F-format number in buf[a:b) of a line ending at e → out[j]; 0 ok, 1 blank, 2 invalid/cut."""
    end = b if b < e else e
    i = a
    while i < end and buf[i] == 32:
        i += 1
    if i >= end:
        out[j] = np.nan
        return 1
    if b > e:
        return 2  # the line ends inside a non-blank number: cut
    neg = False
    c = buf[i]
    if c == 45:
        neg = True
        i += 1
    elif c == 43:
        i += 1
    mant = 0
    nd = 0
    frac = 0
    dot = False
    while i < end:
        c = buf[i]
        if 48 <= c <= 57:
            mant = mant * 10 + (c - 48)
            nd += 1
            if dot:
                frac += 1
        elif c == 46 and not dot:
            dot = True
        else:
            break
        i += 1
    while i < end:
        if buf[i] != 32:
            return 2
        i += 1
    if nd == 0 or nd > 18:
        return 2
    v = mant / _POW10[frac]
    out[j] = -v if neg else v
    return 0


@njit(cache=True)
def _int(buf, a, b, e, blank):
    """Integer in buf[a:b) (spaces around, optional '-'); ``blank`` when empty; -999999 invalid."""
    end = b if b < e else e
    i = a
    while i < end and buf[i] == 32:
        i += 1
    if i >= end:
        return blank
    neg = False
    if buf[i] == 45:
        neg = True
        i += 1
    v = 0
    nd = 0
    while i < end and 48 <= buf[i] <= 57:
        v = v * 10 + (buf[i] - 48)
        nd += 1
        i += 1
    while i < end:
        if buf[i] != 32:
            return -999999
        i += 1
    if nd == 0 or nd > 9:
        return -999999
    return -v if neg else v


@njit(cache=True)
def _digit(buf, i, e):
    """LLI/SSI digit at i (0 when blank or beyond the line), -1 when not a digit."""
    if i >= e:
        return 0
    c = buf[i]
    if c == 32:
        return 0
    if 48 <= c <= 57:
        return c - 48
    return -1


@njit(cache=True)
def _epoch_fields(buf, y0, y1, e, out):
    """Year (columns y0..y1: 4 digits in RINEX 3, 2 in RINEX 2), then month, day, hour and minute
    (3 columns each) and the seconds (11 columns, into ``out[0]``) of an epoch line; the same layout
    after the year in both versions. Blank or bad integers are −999999; the seconds' status is
    :func:`_num`'s."""
    y = _int(buf, y0, y1, e, -999999)
    mo = _int(buf, y1 + 1, y1 + 3, e, -999999)
    d = _int(buf, y1 + 4, y1 + 6, e, -999999)
    h = _int(buf, y1 + 7, y1 + 9, e, -999999)
    mi = _int(buf, y1 + 10, y1 + 12, e, -999999)
    return y, mo, d, h, mi, _num(buf, y1 + 12, y1 + 23, e, out, 0)


@njit(cache=True)
def _epoch_time(y, mo, d, h, mi, sec, offset):
    if mo < 1 or mo > 12 or d < 1 or d > 31 or h < 0 or h > 24 or mi < 0 or mi > 59 or not (0.0 <= sec < 62.0):
        return np.nan
    days = _days_from_civil(y, mo, d) + 1 - GPS_EPOCH_DAYS
    return days * 86400.0 + h * 3600.0 + mi * 60.0 + sec + offset


@njit(cache=True)
def _emit(k, prn, vals, lli, sig_fields, nsig, sig_gid, scale, ep, line, n_row, ri, rf):
    """Rows of one satellite record: one per signal with code, phase or Doppler."""
    n = 0
    for q in range(nsig[k]):
        ic, il, idd, isn = sig_fields[k, q, 0], sig_fields[k, q, 1], sig_fields[k, q, 2], sig_fields[k, q, 3]
        psr = vals[ic] / scale[k, ic] if ic >= 0 else np.nan
        ph = vals[il] / scale[k, il] if il >= 0 else np.nan
        dop = vals[idd] / scale[k, idd] if idd >= 0 else np.nan
        if np.isnan(psr) and np.isnan(ph) and np.isnan(dop):
            continue
        r = n_row + n
        ri[r, 0] = ep
        ri[r, 1] = k
        ri[r, 2] = prn
        ri[r, 3] = sig_gid[k, q]
        ri[r, 4] = lli[il] if (il >= 0 and not np.isnan(ph)) else 0
        ri[r, 5] = line
        rf[r, 0] = psr
        rf[r, 1] = -ph  # NovAtel ADR sign: adr = − phase
        rf[r, 2] = dop
        rf[r, 3] = vals[isn] / scale[k, isn] if isn >= 0 else np.nan
        n += 1
    return n



@njit(cache=True)
def _read_fields(buf: np.ndarray, start: int, end: int, count: int, vals: np.ndarray, lli: np.ndarray,
                 first: int) -> bool:
    """``count`` observation fields (F14.3 + LLI + signal strength, 16 columns each) of one record
    line from column ``start`` into vals/lli[first:]; False at a field that is not a number."""
    for f in range(count):
        fs = start + 16 * f
        st = _num(buf, fs, fs + 14, end, vals, first + f)
        ll = _digit(buf, fs + 14, end)
        ss = _digit(buf, fs + 15, end)
        if st == 2 or ll < 0 or ss < 0:
            return False
        lli[first + f] = ll
    return True


@njit(cache=True)
def _open_epoch(ep_t: np.ndarray, ep_i: np.ndarray, cur: int, t: float, flag: int, li: int, n_row: int,
                n: int) -> None:
    """Start epoch record ``cur``: time, flag, first line, first row, rows so far, satellites listed."""
    ep_t[cur] = t
    ep_i[cur, 0] = flag
    ep_i[cur, 1] = li
    ep_i[cur, 2] = n_row
    ep_i[cur, 3] = 0
    ep_i[cur, 4] = n
    ep_i[cur, 5] = 0


@njit(cache=True)
def _scan_obs3(buf, ls, le, l0, l1, sys_of_char, ntypes, sig_fields, nsig, sig_gid, scale, offset,
               code, ep_t, ep_i, ri, rf, n_ep0, n_row0):
    """RINEX 3 observation body lines [l0, l1). ep_i: flag, line, offset, count, declared, found."""
    max_t = ntypes.max() if ntypes.size else 0
    vals = np.empty(max(max_t, 1))
    lli = np.zeros(max(max_t, 1), dtype=np.int32)
    n_ep = n_ep0
    n_row = n_row0
    mode = 0  # 0 outside, 1 data epoch, 2 event header lines, 3 cycle-slip records, 4 damaged epoch
    remaining = 0
    cur = -1
    for li in range(l0, l1):
        s = ls[li]
        e = le[li]
        if e <= s:
            code[li] = _BLANK
            continue
        c = buf[s]
        if c == 62:  # '>'
            mode = 4
            y, mo, d, h, mi, st = _epoch_fields(buf, s + 2, s + 6, e, vals)
            flag = _digit(buf, s + 31, e) if e > s + 31 else -1
            n = _int(buf, s + 32, s + 35, e, -999999)
            if flag >= 2 and flag <= 5 and n >= 0:  # event: the time tag may be blank
                code[li] = _EVENT_EPOCH
                mode = 2
                remaining = n
                continue
            if min(y, mo, d, h, mi, n) < 0 or st != 0 or flag < 0 or flag > 6:
                code[li] = _BAD_EPOCH
                continue
            if flag == 6:
                mode = 3
                remaining = n
                continue
            t = _epoch_time(y, mo, d, h, mi, vals[0], offset)
            if np.isnan(t):
                code[li] = _BAD_EPOCH
                continue
            mode = 1
            cur = n_ep
            n_ep += 1
            _open_epoch(ep_t, ep_i, cur, t, flag, li, n_row, n)
            continue
        if mode == 2 and remaining > 0:
            code[li] = _EVENT
            remaining -= 1
            continue
        if mode == 3 and remaining > 0:
            code[li] = _SLIP
            remaining -= 1
            continue
        if mode == 4:
            code[li] = _OF_BAD_EPOCH
            continue
        if mode != 1:
            code[li] = _ORPHAN
            continue
        k = sys_of_char[c]
        if k < 0:
            code[li] = _ORPHAN if (c == 32 or c == 9) else _BAD_SAT
            continue
        nt = ntypes[k]
        if nt == 0:
            code[li] = _UNDECLARED
            continue
        prn = _int(buf, s + 1, s + 3, e, -999999)
        if prn <= 0 or e < s + 3:
            code[li] = _BAD_SAT
            continue
        width = s + 3 + 16 * nt
        bad = False
        for i in range(width, e):
            if buf[i] != 32:
                bad = True
                break
        if bad:
            code[li] = _TOO_LONG
            continue
        bad = not _read_fields(buf, s + 3, e, nt, vals, lli, 0)
        if bad:
            code[li] = _BAD_FIELD
            continue
        n = _emit(k, prn, vals, lli, sig_fields, nsig, sig_gid, scale, cur, li, n_row, ri, rf)
        n_row += n
        ep_i[cur, 3] += n
        ep_i[cur, 5] += 1
        code[li] = _OK
    return n_ep, n_row


@njit(cache=True)
def _is_epoch2(buf, s, e):
    """RINEX 2 epoch line: ' yy mm dd hh mm ss.sssssss  f' (separators, the dot, the flag digit)."""
    if e - s < 29:
        return False
    for off in (0, 3, 6, 9, 12):
        if buf[s + off] != 32:
            return False
    for off in (2, 5, 8, 11, 14, 17, 28):
        c = buf[s + off]
        if c < 48 or c > 57:
            return False
    return buf[s + 18] == 46 and buf[s + 10] != 46


@njit(cache=True)
def _is_blank_event2(buf, s, e):
    """RINEX 2 event epoch line (flag 2-5) whose time tag is blank."""
    if e - s < 29 or buf[s + 28] < 50 or buf[s + 28] > 53:
        return False
    for i in range(s, s + 28):
        if buf[i] != 32:
            return False
    return True


@njit(cache=True)
def _scan_obs2(buf, ls, le, l0, l1, sys_of_char, default_sys, ntypes, sig_fields, nsig, sig_gid, scale,
               offset, code, ep_t, ep_i, ri, rf, n_ep0, n_row0):
    """RINEX 2 observation body lines [l0, l1): record structure from the epoch's satellite list."""
    nt = ntypes.max() if ntypes.size else 0
    vals = np.empty(max(nt, 1))
    lli = np.zeros(max(nt, 1), dtype=np.int32)
    tmp = np.empty(1)
    sat_k = np.empty(1000, dtype=np.int64)
    sat_p = np.empty(1000, dtype=np.int64)
    per = (nt + 4) // 5  # lines per satellite
    n_ep = n_ep0
    n_row = n_row0
    li = l0
    while li < l1:
        s = ls[li]
        e = le[li]
        if e <= s:
            code[li] = _BLANK
            li += 1
            continue
        if not _is_epoch2(buf, s, e):
            if _is_blank_event2(buf, s, e):
                n = _int(buf, s + 29, s + 32, e, 0)
                code[li] = _EVENT_EPOCH
                for j in range(li + 1, min(li + 1 + n, l1)):
                    code[j] = _EVENT
                li += 1 + max(n, 0)
                continue
            code[li] = _ORPHAN
            li += 1
            continue
        y, mo, d, h, mi, st = _epoch_fields(buf, s + 1, s + 3, e, tmp)
        flag = buf[s + 28] - 48
        n = _int(buf, s + 29, s + 32, e, -999999)
        if min(y, mo, d, h, mi, n) < 0 or st != 0 or flag > 6 or n > 999:
            code[li] = _BAD_EPOCH
            li += 1
            continue
        if 2 <= flag <= 5:
            code[li] = _EVENT_EPOCH
            for j in range(li + 1, min(li + 1 + n, l1)):
                code[j] = _EVENT
            li += 1 + n
            continue
        year = y + 2000 if y < 80 else y + 1900
        t = _epoch_time(year, mo, d, h, mi, tmp[0], offset)
        nlist = (n + 11) // 12
        ok = not np.isnan(t)
        # satellite list: 12 per line in columns 33-68, continuation lines below
        for j in range(n):
            if not ok:
                break
            lj = li + j // 12
            if lj >= l1:
                ok = False
                break
            sj = ls[lj]
            ej = le[lj]
            if j >= 12 and j % 12 == 0 and (_is_epoch2(buf, sj, ej) or buf[sj] != 32):
                ok = False
                break
            col = sj + 32 + 3 * (j % 12)
            if col + 3 > ej:
                ok = False
                break
            c = buf[col]
            sat_k[j] = default_sys if c == 32 else sys_of_char[c]
            p = _int(buf, col + 1, col + 3, ej, -999999)
            sat_p[j] = p if p > 0 else -1
        lend = li + nlist + n * per
        if ok:
            for j in range(li + 1, min(lend, l1)):
                if j >= li + nlist and _is_epoch2(buf, ls[j], le[j]):
                    ok = False  # records interrupted by the next epoch
                    break
            if lend > l1:
                ok = False
        if not ok:
            code[li] = _CUT
            j = li + 1
            while j < l1 and not _is_epoch2(buf, ls[j], le[j]):
                code[j] = _CUT
                j += 1
            li = j
            continue
        for j in range(li, li + nlist):
            code[j] = _OK
        if flag == 6:
            for j in range(li + nlist, lend):
                code[j] = _SLIP
            li = lend
            continue
        cur = n_ep
        n_ep += 1
        _open_epoch(ep_t, ep_i, cur, t, flag, li, n_row, n)
        for j in range(n):
            l_first = li + nlist + j * per
            k = sat_k[j]
            why = _OK
            if k < 0 or sat_p[j] < 0:
                why = _BAD_SAT
            else:
                for r in range(per):
                    lr = l_first + r
                    sr = ls[lr]
                    er = le[lr]
                    nf = min(5, nt - 5 * r)
                    for i in range(sr + 16 * nf, er):
                        if buf[i] != 32:
                            why = _TOO_LONG
                            break
                    if why != _OK:
                        break
                    if not _read_fields(buf, sr, er, nf, vals, lli, 5 * r):
                        why = _BAD_FIELD
                        break
            for r in range(per):
                code[l_first + r] = why
            if why != _OK:
                continue
            m = _emit(k, sat_p[j], vals, lli, sig_fields, nsig, sig_gid, scale, cur, l_first, n_row, ri, rf)
            n_row += m
            ep_i[cur, 3] += m
            ep_i[cur, 5] += 1
        li = lend
    return n_ep, n_row


# ============================================================================== bytes and lines


def _decompress(raw: bytes, path: Path) -> tuple[bytes, str]:
    """Plain, gzip, unix compress and/or Hatanaka → plain RINEX bytes, and what was undone."""
    steps = []
    data = raw
    if data[:2] == b"\x1f\x8b":
        steps.append("gzip")
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error):
            d = zlib.decompressobj(wbits=31)
            try:
                data = d.decompress(data)
            except zlib.error as exc:
                raise InputError(f"damaged gzip stream ({exc})", where=str(path)) from None
            steps.append("truncated")
    elif data[:2] == b"\x1f\x9d":
        steps.append("compress")
        try:
            import ncompress  # installed with hatanaka

            data = ncompress.decompress(data)
        except Exception as exc:  # noqa: BLE001 - any failure of the external decoder is a bad file
            raise InputError(f"damaged unix-compress (.Z) stream ({exc})", where=str(path)) from None
    if is_crinex(data[:200]):
        steps.append("hatanaka")
        try:
            import hatanaka

            data = hatanaka.decompress(data, skip_strange_epochs=True)
        except Exception as exc:  # noqa: BLE001
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(f"damaged Hatanaka (compact RINEX) file: {msg}", where=str(path)) from None
    return data, "+".join(steps) or "none"


class _Lines:
    """The file split into lines (numpy start/end offsets, ``\\r`` excluded)."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.buf = np.frombuffer(data, dtype=np.uint8)
        nl = np.flatnonzero(self.buf == 10)
        starts = np.concatenate(([0], nl + 1))
        ends = np.concatenate((nl, [len(data)]))
        if len(data) and data.endswith(b"\n"):
            starts, ends = starts[:-1], ends[:-1]
        cr = (ends > starts) & (self.buf[np.maximum(ends - 1, 0)] == 13) if len(data) else np.zeros(1, bool)
        self.ls = starts.astype(np.int64)
        self.le = (ends - cr).astype(np.int64)

    def __len__(self) -> int:
        return len(self.ls)

    def text(self, i: int) -> str:
        return self.data[self.ls[i] : self.le[i]].decode("latin-1")

    def line_of(self, pos: int) -> int:
        return int(np.searchsorted(self.ls, pos, side="right") - 1)


def _header_end(lines: _Lines, path: Path) -> int:
    pos = lines.data.find(b"END OF HEADER")
    if pos < 0:
        raise InputError("no END OF HEADER record: not a complete RINEX header", where=f"{path}:1")
    return lines.line_of(pos)


def _f(s: str, default: float = math.nan) -> float:
    s = s.strip().replace("D", "E").replace("d", "e")
    if not s:
        return default
    try:
        return float(s)
    except ValueError:
        return default


def _gps_seconds(y: int, mo: int, d: int, h: int, mi: int, sec: float) -> float:
    days = (calendar.timegm((y, mo, d, 0, 0, 0)) // 86400) + 719163 - GPS_EPOCH_DAYS
    return days * 86400.0 + h * 3600.0 + mi * 60.0 + sec


def _skip_report(code: np.ndarray, base_line: int) -> dict:
    out = {}
    counts = np.bincount(code, minlength=16)
    for c, name in REASONS.items():
        if c in (_EVENT, _EVENT_EPOCH, _SLIP) or counts[c] == 0:
            continue
        first = (np.flatnonzero(code == c)[:5] + base_line + 1).tolist()
        out[name] = {"count": int(counts[c]), "first_lines": first}
    return out


# ============================================================================== observation header


def _version(lines: _Lines, path: Path) -> tuple[float, str, str]:
    first = lines.text(0) if len(lines) else ""
    if "RINEX VERSION / TYPE" not in first[60:]:
        raise InputError("not a RINEX file (no RINEX VERSION / TYPE first line)", where=f"{path}:1")
    try:
        version = float(first[:9])
    except ValueError:
        version = math.nan
    return version, first[20:21].upper(), first[40:41].upper()


class _ObsHeader:
    def __init__(self, version: float, sys_char: str) -> None:
        self.version = version
        self.sys_char = sys_char if sys_char.strip() else "G"
        self.types: dict[str, list[str]] = {}  # RINEX 3 per system; RINEX 2 under " "
        self.scale: dict[str, dict[str, float]] = {}
        self.facts: dict[str, object] = {}
        self.glo_slots: dict[int, int] = {}
        self.time_system = ""
        self.leap: int | None = None
        self.first_obs: tuple | None = None
        self.notes: list[str] = []
        self._pending: tuple[str, int] | None = None  # (system, count) of a multi-line types record
        self._scale_pending: tuple[str, float, int] | None = None

    def record(self, line: str) -> None:
        label = line[60:80].strip()
        body = line[:60]
        if label == "SYS / # / OBS TYPES":
            if body[:1].strip():
                sysc = body[0]
                n = _int_or(body[3:6], 0)
                self.types[sysc] = []
                self._pending = (sysc, n)
            if self._pending:
                sysc, n = self._pending
                for j in range(13):
                    t = body[7 + 4 * j : 10 + 4 * j].strip()
                    if t and len(self.types[sysc]) < n:
                        self.types[sysc].append(t)
        elif label == "# / TYPES OF OBSERV":
            if body[:6].strip():
                self.types[" "] = []
                self._pending = (" ", _int_or(body[:6], 0))
            if self._pending:
                _, n = self._pending
                for j in range(9):
                    t = body[10 + 6 * j : 12 + 6 * j].strip()
                    if t and len(self.types[" "]) < n:
                        self.types[" "].append(t)
        elif label == "SYS / SCALE FACTOR":
            if body[:1].strip():
                sysc, fac = body[0], _f(body[2:6], 1.0)
                n = _int_or(body[8:10], 0)
                self.scale.setdefault(sysc, {})
                self._scale_pending = (sysc, fac, n)
                if n == 0:
                    self.scale[sysc]["*"] = fac
            if self._scale_pending:
                sysc, fac, _ = self._scale_pending
                for j in range(12):
                    t = body[11 + 4 * j : 14 + 4 * j].strip()
                    if t:
                        self.scale[sysc][t] = fac
        elif label == "MARKER NAME":
            self.facts["marker_name"] = body.strip()
        elif label == "MARKER NUMBER":
            self.facts["marker_number"] = body[:20].strip()
        elif label == "REC # / TYPE / VERS":
            self.facts["receiver"] = {"number": body[:20].strip(), "type": body[20:40].strip(),
                                      "version": body[40:60].strip()}  # fmt: skip
        elif label == "ANT # / TYPE":
            self.facts["antenna"] = {"number": body[:20].strip(), "type": body[20:40].strip()}
        elif label == "APPROX POSITION XYZ":
            xyz = [_f(body[0:14]), _f(body[14:28]), _f(body[28:42])]
            if all(math.isfinite(v) for v in xyz):
                self.facts["approx_position_xyz_m"] = xyz
        elif label == "ANTENNA: DELTA H/E/N":
            self.facts["antenna_delta_hen_m"] = [_f(body[0:14]), _f(body[14:28]), _f(body[28:42])]
        elif label == "INTERVAL":
            v = _f(body[:10])
            if math.isfinite(v):
                self.facts["interval_s"] = v
        elif label == "TIME OF FIRST OBS":
            self.time_system = body[48:51].strip().upper()
            try:
                self.first_obs = (int(body[0:6]), int(body[6:12]), int(body[12:18]))
            except ValueError:
                pass
            self.facts["time_of_first_obs"] = body[:43].split()
        elif label == "TIME OF LAST OBS":
            self.facts["time_of_last_obs"] = body[:43].split()
        elif label == "LEAP SECONDS":
            v = _int_or(body[:6], None)
            if v is not None:
                self.leap = v
        elif label == "GLONASS SLOT / FRQ #":
            # I3,1X,8(A1,I2.2,1X,I2,1X); some writers shift the columns by one: take the tokens
            for slot, kv in _GLO_SLOT.findall(body):
                self.glo_slots[int(slot)] = int(kv)
        elif label == "WAVELENGTH FACT L1/2":
            if body[:6].strip() not in ("", "1") or body[6:12].strip() not in ("", "1", "0"):
                self.notes.append(f"WAVELENGTH FACT L1/2 '{body[:12].strip()}': phases taken as full cycles")
        elif label == "SIGNAL STRENGTH UNIT":
            self.facts["signal_strength_unit"] = body[:20].strip()


_GLO_SLOT = re.compile(r"R([ \d]\d) +(-?\d{1,2})(?!\d)")


def _int_or(s: str, default):
    try:
        return int(s)
    except ValueError:
        return default


# RINEX 2 observation type → (band, attribute) per system letter (see the module docstring).
_R2_CODE = {
    "G": {"C1": "1C", "P1": "1W", "C2": "2S", "P2": "2W", "C5": "5X"},
    "J": {"C1": "1C", "P1": "1W", "C2": "2S", "P2": "2W", "C5": "5X"},
    "R": {"C1": "1C", "P1": "1P", "C2": "2C", "P2": "2P"},
    "E": {"C1": "1X", "C5": "5X", "C6": "6X", "C7": "7X", "C8": "8X"},
    "S": {"C1": "1C", "C5": "5X"},
}


def _r2_signals(sysc: str, types: list[str]) -> dict[str, dict[str, int]]:
    """RINEX 2 types → {RINEX 3 signal (band+attr): {C/L/D/S: column}} for one system."""
    codes = _R2_CODE.get(sysc, {})
    sig: dict[str, dict[str, int]] = {}
    for j, t in enumerate(types):
        if t in codes:
            sig.setdefault(codes[t], {})["C"] = j
    for j, t in enumerate(types):
        if len(t) != 2 or t[0] not in "LDS" or t in codes:
            continue
        band = t[1]
        if band == "1":
            pick = ("C1", "P1")
        elif band == "2":
            pick = ("P2", "C2")
        else:
            pick = ("C" + band,)
        target = next((codes[p] for p in pick if p in codes and p in types), None)
        if target is None:
            target = next((codes[p] for p in pick if p in codes), None)
        if target is None:
            continue
        sig.setdefault(target, {})[t[0]] = j
    return sig


def _r3_signals(sysc: str, types: list[str], version: float) -> dict[str, dict[str, int]]:
    sig: dict[str, dict[str, int]] = {}
    for j, t in enumerate(types):
        if len(t) != 3 or t[0] not in "CLDS":
            continue
        ba = t[1:3]
        if sysc == "C" and version < 3.025 and ba[0] == "1":
            ba = "2" + ba[1]  # RINEX 3.02 BeiDou B1 = band 1; 3.03+ = band 2
        sig.setdefault(ba, {})[t[0]] = j
    return sig


class _Tables:
    """The per-system lookup arrays of the compiled scans for one set of observation types."""

    def __init__(self, hdr: _ObsHeader, names: list[str]) -> None:
        v2 = hdr.version < 3
        self.sys_of_char = np.full(256, -1, dtype=np.int64)
        for k, c in enumerate(SYS_LETTERS):
            self.sys_of_char[ord(c)] = k
        n_sys = len(SYS_LETTERS)
        per_sys = {}
        ntypes = np.zeros(n_sys, dtype=np.int64)
        for k, c in enumerate(SYS_LETTERS):
            types = hdr.types.get(" ", []) if v2 else hdr.types.get(c, [])
            ntypes[k] = len(types)
            per_sys[c] = (_r2_signals(c, types) if v2 else _r3_signals(c, types, hdr.version), types)
        max_t = max(1, int(ntypes.max()))
        max_s = max(1, max(len(s) for s, _ in per_sys.values()))
        self.sig_fields = np.full((n_sys, max_s, 4), -1, dtype=np.int64)
        self.nsig = np.zeros(n_sys, dtype=np.int64)
        self.sig_gid = np.zeros((n_sys, max_s), dtype=np.int64)
        self.scale = np.ones((n_sys, max_t))
        self.declared: dict[str, list[str]] = {}
        for k, c in enumerate(SYS_LETTERS):
            sigs, types = per_sys[c]
            for q, (ba, fields) in enumerate(sigs.items()):
                name = "C" + ba
                if name not in names:
                    names.append(name)
                self.sig_gid[k, q] = names.index(name)
                for m, obs in enumerate("CLDS"):
                    self.sig_fields[k, q, m] = fields.get(obs, -1)
            self.nsig[k] = len(sigs)
            sc = hdr.scale.get(c, {})
            for j, t in enumerate(types):
                f = sc.get(t, sc.get("*", 1.0))
                self.scale[k, j] = f if f and math.isfinite(f) else 1.0
            if types and (v2 and (c == hdr.sys_char or hdr.sys_char == "M") or not v2):
                self.declared[c] = ["C" + ba for ba in sigs]
        self.ntypes = ntypes


def _time_offset(hdr: _ObsHeader, report: dict) -> float:
    ts = hdr.time_system
    if not ts:
        single = {"R": "GLO", "E": "GAL", "C": "BDT", "J": "QZS", "I": "IRN"}
        ts = single.get(hdr.sys_char, "GPS")
    report["time_system"] = ts
    if ts in TIME_SYSTEM_OFFSET:
        return TIME_SYSTEM_OFFSET[ts]
    if ts in ("GLO", "UTC"):
        if hdr.leap is not None:
            leap = hdr.leap
        elif hdr.first_obs:
            leap = leap_seconds_on(*hdr.first_obs)
        else:
            leap = LEAP_SECONDS[-1][1]
        report["leap_seconds_applied"] = leap
        return float(leap)
    report.setdefault("warnings", []).append(f"unknown time system '{ts}': epochs taken as GPS time")
    return 0.0


# ============================================================================== observation body


def _segments(lines: _Lines, body0: int, v2: bool) -> list[tuple[int, int, list[int]]]:
    """The body split after each event block (flag 2-5) that redefines the observation types:
    [(first line, end line, the event's header lines to apply before the segment)]."""
    data = lines.data
    key = b"# / TYPES OF OBSERV" if v2 else b"SYS / # / OBS TYPES"
    start = int(lines.ls[body0]) if body0 < len(lines) else len(data)
    segs, lo, apply = [], body0, []
    pos = data.find(key, start)
    while pos >= 0:
        li = lines.line_of(pos)
        ev = li
        while ev > lo and ev > li - 1000 and not _is_event_line(lines.text(ev), v2):
            ev -= 1
        if _is_event_line(lines.text(ev), v2):
            txt = lines.text(ev)
            n = _int_or(txt[29:32] if v2 else txt[32:35], 0)
            end = min(ev + 1 + n, len(lines))
            segs.append((lo, end, apply))
            apply = list(range(ev + 1, end))
            lo = end
        pos = data.find(key, int(lines.le[max(li, lo - 1)]))
    segs.append((lo, len(lines), apply))
    return segs


def _is_event_line(txt: str, v2: bool) -> bool:
    if v2:
        return txt[28:29] in ("2", "3", "4", "5") and (txt[18:19] == "." or not txt[:26].strip())
    return txt[:1] == ">" and txt[31:32] in "2345"




def _read_obs(lines: _Lines, path: Path, version: float, sys_char: str, report: dict) -> dict[str, Group]:
    h_end = _header_end(lines, path)
    hdr = _ObsHeader(version, sys_char)
    for i in range(1, h_end):
        hdr.record(lines.text(i))
    v2 = hdr.version < 3
    if not hdr.types:
        raise InputError("the header declares no observation types", where=f"{path}:{h_end + 1}")
    offset = _time_offset(hdr, report)
    report["header"] = {**hdr.facts, "obs_types": {k if k != " " else "all": v for k, v in hdr.types.items()}}
    if hdr.glo_slots:
        report["header"]["glonass_slots"] = {str(k): v for k, v in sorted(hdr.glo_slots.items())}
    if hdr.leap is not None:
        report["header"]["leap_seconds"] = hdr.leap
    if "approx_position_xyz_m" in hdr.facts:
        report["approx_position_xyz_m"] = hdr.facts["approx_position_xyz_m"]
    if hdr.notes:
        report.setdefault("warnings", []).extend(hdr.notes)

    body0 = h_end + 1
    n_lines = len(lines)
    n_body = max(n_lines - body0, 0)
    code = np.zeros(n_lines, dtype=np.int8)
    ep_t = np.empty(n_body + 1)
    ep_i = np.zeros((n_body + 1, 6), dtype=np.int64)
    names: list[str] = []
    segs = _segments(lines, body0, v2)
    # rows: an upper bound from the lines' first characters and each system's signals per record
    first = lines.buf[np.minimum(lines.ls[body0:], max(len(lines.buf) - 1, 0))] if n_body else np.zeros(0, np.uint8)
    n_ep, n_row = 0, 0
    ri = rf = None
    declared: dict[str, list[str]] = {}
    for lo, hi, hdr_lines in segs:
        for i in hdr_lines:
            hdr.record(lines.text(i))
        tab = _Tables(hdr, names)
        for c, sigs in tab.declared.items():
            declared.setdefault(c, [])
            declared[c] += [s for s in sigs if s not in declared[c]]
        if v2:
            bound = (hi - lo) * int(tab.nsig.max(initial=0))
        else:
            f = first[lo - body0 : hi - body0]
            counts = np.bincount(f, minlength=256)
            bound = int(sum(counts[ord(c)] * tab.nsig[k] for k, c in enumerate(SYS_LETTERS)))
        need = n_row + bound + 1
        if ri is None or len(ri) < need:
            ri2, rf2 = np.zeros((need, 6), dtype=np.int32), np.empty((need, 4))
            if ri is not None:
                ri2[:n_row], rf2[:n_row] = ri[:n_row], rf[:n_row]
            ri, rf = ri2, rf2
        if v2:
            default = SYS_LETTERS.index(hdr.sys_char) if hdr.sys_char in SYS_LETTERS else 0
            n_ep, n_row = _scan_obs2(lines.buf, lines.ls, lines.le, lo, hi, tab.sys_of_char, default, tab.ntypes,
                                     tab.sig_fields, tab.nsig, tab.sig_gid, tab.scale, offset, code, ep_t, ep_i,
                                     ri, rf, n_ep, n_row)  # fmt: skip
        else:
            n_ep, n_row = _scan_obs3(lines.buf, lines.ls, lines.le, lo, hi, tab.sys_of_char, tab.ntypes,
                                     tab.sig_fields, tab.nsig, tab.sig_gid, tab.scale, offset, code, ep_t, ep_i,
                                     ri, rf, n_ep, n_row)  # fmt: skip
    report["declared_signals"] = {LETTER_SYSTEM_NAME[c]: s for c, s in declared.items() if s}
    body_code = code[body0:]
    report["skipped"] = _skip_report(body_code, body0)
    ep_t, ep_i = ep_t[:n_ep], ep_i[:n_ep]
    ri, rf = (ri[:n_row], rf[:n_row]) if ri is not None else (np.zeros((0, 6), np.int32), np.zeros((0, 4)))
    ev = np.flatnonzero(body_code == _EVENT_EPOCH) + body0
    events: dict[str, int] = {}
    for li in ev:
        txt = lines.text(int(li))
        flag = txt[31:32] if not v2 else txt[28:29]
        events[f"flag {flag}"] = events.get(f"flag {flag}", 0) + 1
    n_slip = int(np.count_nonzero(body_code == _SLIP))
    mismatch = np.flatnonzero(ep_i[:, 4] != ep_i[:, 5] + _damaged_per_epoch(body_code, ep_i, body0, n_lines, v2))
    if len(mismatch) and not v2:
        report.setdefault("anomalies", []).append(
            f"{len(mismatch)} epochs whose satellite count differs from the records that follow "
            f"(first at lines {(ep_i[mismatch[:5], 1] + 1).tolist()})"
        )
    keep, check = monotonic_mask(ep_t)
    if check.duplicates or check.backwards or check.nonfinite or check.outliers:
        report.setdefault("anomalies", []).append(
            f"dropped {check.duplicates} duplicate, {check.backwards} backwards and "
            f"{check.outliers + check.nonfinite} absurd epoch time tags"
        )
    if not np.all(keep):
        row_keep = np.repeat(keep, ep_i[:, 3])
        ri, rf = ri[row_keep], rf[row_keep]
        ep_t, ep_i = ep_t[keep], ep_i[keep]
    report["epochs"] = {
        "count": int(len(ep_t)),
        "first_t": float(ep_t[0]) if len(ep_t) else None,
        "last_t": float(ep_t[-1]) if len(ep_t) else None,
        "power_failure_flag_1": int(np.count_nonzero(ep_i[:, 0] == 1)),
        "events": events,
        "cycle_slip_records_skipped": n_slip,
    }
    if n_row == 0 or len(ri) == 0:
        damage = sum(v["count"] for v in report["skipped"].values())
        where = report["skipped"] and min(v["first_lines"][0] for v in report["skipped"].values())
        why = f"{damage} damaged or unrecognised lines" if damage else "no observation records"
        raise InputError(f"no usable observations ({why})", where=f"{path}:{where or h_end + 2}")
    return _obs_groups(ep_t, ep_i, ri, rf, names, hdr, report)


LETTER_SYSTEM_NAME = {c: next(k for k, v in SYSTEMS.items() if v == code) for c, code in LETTER_TO_SYSTEM.items()}


def _damaged_per_epoch(code, ep_i, body0, n_lines, v2) -> np.ndarray:
    """Damaged satellite records per epoch (they were declared but yielded no record)."""
    if v2 or len(ep_i) == 0:
        return np.zeros(len(ep_i), dtype=np.int64)
    bad = np.isin(code, (_BAD_FIELD, _TOO_LONG, _BAD_SAT, _UNDECLARED)).astype(np.int64)
    cum = np.concatenate(([0], np.cumsum(bad)))
    starts = ep_i[:, 1] - body0 + 1
    ends = np.concatenate((ep_i[1:, 1] - body0, [n_lines - body0]))
    return cum[np.minimum(ends, len(bad))] - cum[np.minimum(starts, len(bad))]


def _obs_groups(ep_t, ep_i, ri, rf, names, hdr: _ObsHeader, report: dict) -> dict[str, Group]:
    n_ep = len(ep_t)
    counts = ep_i[:, 3]
    offsets = np.concatenate(([0], np.cumsum(counts)[:-1])) if n_ep else np.zeros(0, np.int64)
    epoch = np.repeat(np.arange(n_ep), counts)
    k = ri[:, 1].astype(np.int64)
    sys_codes = np.array([LETTER_TO_SYSTEM[c] for c in SYS_LETTERS], dtype=np.int64)
    prn_off = np.array([PRN_OFFSET.get(c, 0) for c in SYS_LETTERS], dtype=np.int64)
    system = sys_codes[k]
    prn = ri[:, 2].astype(np.int64) + prn_off[k]
    glo_k = np.zeros(64, dtype=np.int64)
    known = np.zeros(64, dtype=bool)
    for slot, fk in hdr.glo_slots.items():
        if 0 <= slot < 64:
            glo_k[slot], known[slot] = fk, True
    is_glo = system == SYSTEMS["GLONASS"]
    slot = np.clip(ri[:, 2], 0, 63)
    glo_freq = np.where(is_glo, glo_k[slot], 0)
    # carrier frequency by (signal, system, k) lookup table
    sig_arr = np.array([n.encode() for n in names] or [b""], dtype="S8")
    n_sys = len(SYS_LETTERS)
    table = np.full((max(len(names), 1), n_sys, 32), np.nan)
    used = np.unique(ri[:, 3].astype(np.int64) * n_sys + k) if len(k) else np.zeros(0, np.int64)
    for u in used:
        g, kk = divmod(int(u), n_sys)
        code = int(sys_codes[kk])
        ks = range(-16, 16) if code == SYSTEMS["GLONASS"] else [0] * 32
        table[g, kk, :] = [carrier_frequency_hz(code, names[g], q) for q in ks]
    freq = table[ri[:, 3], k, np.clip(glo_freq, -16, 15) + 16]
    fdma = is_glo & ~known[slot] & np.isin(sig_arr[ri[:, 3]], [b"C1C", b"C1P", b"C2C", b"C2P"])
    freq[fdma] = np.nan
    psr, adr = rf[:, 0], rf[:, 1]
    lli = ri[:, 4]
    nan4 = np.full(len(ri), np.nan, dtype=np.float32)
    has_phase = np.isfinite(adr)
    obs = make_group(
        "gnss/obs",
        {"source": f"RINEX {hdr.version:.2f}", "adr_sign": "adr = -(RINEX carrier phase)"},
        epoch=epoch, t=ep_t[epoch] if n_ep else np.zeros(0), system=system, prn=prn, glo_freq=glo_freq,
        signal=sig_arr[ri[:, 3]], freq_hz=freq, psr=psr, psr_std=nan4, doppler=rf[:, 2], adr=adr, adr_std=nan4,
        cn0=rf[:, 3], locktime=nan4, status=np.zeros(len(ri), dtype=np.uint32),
        phase_lock=has_phase & ((lli & 1) == 0), code_lock=np.isfinite(psr), parity_known=(lli & 2) == 0,
        half_cycle_added=np.zeros(len(ri), dtype=bool),
    )  # fmt: skip
    ep_attrs = {"source": f"RINEX {hdr.version:.2f}"}
    if "approx_position_xyz_m" in hdr.facts:
        ep_attrs["approx_position_xyz_m"] = list(hdr.facts["approx_position_xyz_m"])
    if "interval_s" in hdr.facts:
        ep_attrs["interval_s"] = hdr.facts["interval_s"]
    epochs = make_group("gnss/epochs", ep_attrs, t=ep_t, offset=offsets, count=counts)
    # counts per system and signal
    per: dict[str, dict] = {}
    key = k * len(sig_arr) + ri[:, 3].astype(np.int64)
    for u, n in zip(*np.unique(key, return_counts=True), strict=True):
        kk, g = divmod(int(u), len(sig_arr))
        d = per.setdefault(LETTER_SYSTEM_NAME[SYS_LETTERS[kk]], {"rows": 0, "satellites": 0, "signals": {}})
        d["signals"][names[g]] = int(n)
        d["rows"] += int(n)
    sats = np.unique(k * 1024 + ri[:, 2].astype(np.int64))
    for kk in sats // 1024:
        per[LETTER_SYSTEM_NAME[SYS_LETTERS[int(kk)]]]["satellites"] += 1
    report["observations"] = {"rows": int(len(ri)), "per_system": per}
    missing_k = sorted({int(s) for s in np.unique(ri[is_glo, 2])} - set(hdr.glo_slots)) if is_glo.any() else []
    if missing_k:
        report.setdefault("warnings", []).append(
            f"GLONASS slots without a frequency number in the header (glo_freq 0, freq_hz NaN): {missing_k}"
        )
    return {"gnss/obs": obs, "gnss/epochs": epochs}


# ============================================================================== navigation


_NAV_LINES = {"G": 8, "J": 8, "E": 8, "C": 8, "I": 8, "R": 4, "S": 4}


def _read_nav(lines: _Lines, path: Path, version: float, kind: str, sys_char: str, report: dict) -> dict[str, Group]:
    h_end = _header_end(lines, path)
    v2 = version < 3
    default_sys = {"N": "G", "G": "R", "H": "S"}.get(kind, "G") if v2 else (sys_char if sys_char in "GRECJSI" else "G")
    if not v2 and kind == "G":
        default_sys = "R"
    alpha: list[float] = []
    beta: list[float] = []
    leap: int | None = None
    facts: dict[str, object] = {}
    for i in range(1, h_end):
        line = lines.text(i)
        label, body = line[60:80].strip(), line[:60]
        if label == "ION ALPHA":
            alpha = [_f(body[2 + 12 * j : 14 + 12 * j]) for j in range(4)]
        elif label == "ION BETA":
            beta = [_f(body[2 + 12 * j : 14 + 12 * j]) for j in range(4)]
        elif label == "IONOSPHERIC CORR":
            vals = [_f(body[5 + 12 * j : 17 + 12 * j]) for j in range(4)]
            if body[:4] == "GPSA":
                alpha = vals
            elif body[:4] == "GPSB":
                beta = vals
            else:
                facts.setdefault("ionospheric_corr", {})[body[:4].strip()] = vals
        elif label == "LEAP SECONDS":
            leap = _int_or(body[:6], None)
        elif label == "PGM / RUN BY / DATE":
            facts["program"] = body[:20].strip()
    if leap is not None:
        facts["leap_seconds"] = leap
    report["header"] = facts

    # records: a start line (satellite id in the first columns) and its continuation lines
    body = [lines.text(i) for i in range(h_end + 1, len(lines))]
    starts = []
    for j, ln in enumerate(body):
        if v2:
            if len(ln) > 2 and ln[1].isdigit() and ln[2] == " ":
                starts.append(j)
        elif ln[:1].strip():
            starts.append(j)
    skipped: dict[str, list[int]] = {}

    def skip(reason: str, j: int) -> None:
        skipped.setdefault(reason, []).append(h_end + 2 + j)

    if starts and starts[0] > 0:
        for j in range(starts[0]):
            if body[j].strip():
                skip("line outside any record (unrecognised)", j)
    kep, glo, counts = [], [], {}
    for n, j in enumerate(starts):
        end = starts[n + 1] if n + 1 < len(starts) else len(body)
        rec = body[j:end]
        first = rec[0]
        if v2:
            sysc, prn = default_sys, _int_or(first[:2], -1)
            epoch = first[2:22]
            vals = [first[22 + 19 * q : 41 + 19 * q] for q in range(3)]
            cont = 3
        else:
            sysc, prn = first[0], _int_or(first[1:3], -1)
            epoch = first[3:23]
            vals = [first[23 + 19 * q : 42 + 19 * q] for q in range(3)]
            cont = 4
        if sysc not in _NAV_LINES or prn <= 0:
            skip("record of an unknown system or satellite number", j)
            continue
        if version >= 3.045 and sysc == "R" and len(rec) >= 5:
            rec = rec[:5]  # RINEX 3.05 GLONASS: a fifth line (status flags, group delay, URAI, health)
        need = _NAV_LINES[sysc]
        for ln in rec[1:]:
            vals += [ln[cont + 19 * q : cont + 19 + 19 * q] for q in range(4)]
        if len(rec) < need - (1 if sysc in "GJECI" else 0):
            skip("record cut short (fewer lines than its system needs)", j)
            continue
        if len(rec) > need + (1 if sysc == "R" else 0):
            for q in range(need, len(rec)):
                skip("line outside any record (unrecognised)", j + q)
        try:
            ep = epoch.split()
            y, mo, d, h, mi = (int(x) for x in ep[:5])
            sec = float(ep[5])
            if v2:
                y += 2000 if y < 80 else 1900
            t_epoch = _gps_seconds(y, mo, d, h, mi, sec)
            if not (1 <= mo <= 12 and 1 <= d <= 31 and 0 <= h <= 24 and 0 <= mi <= 59):
                raise ValueError
        except (ValueError, IndexError):
            skip("record with a damaged epoch", j)
            continue
        try:
            v = [_strict(x) for x in vals]
        except ValueError:
            skip("record with a non-numeric field", j)
            continue
        if sysc == "R":
            lp = leap if leap is not None else leap_seconds_on(y, mo, d)
            row = _glonass_row(prn, t_epoch + lp, v)
            if row is None:
                skip("record with a missing required field", j)
                continue
            glo.append(row)
        elif sysc in "GJEC":
            row = _kepler_row(sysc, prn, t_epoch, v, report)
            if row is None:
                skip("record with a missing required field", j)
                continue
            kep.append(row)
        else:
            skip(f"{LETTER_SYSTEM_NAME[sysc]} navigation record (not decoded)", j)
            continue
        name = LETTER_SYSTEM_NAME[sysc]
        counts[name] = counts.get(name, 0) + 1
    report["skipped"] = {k: {"count": len(v), "first_lines": v[:5]} for k, v in skipped.items()}
    out: dict[str, Group] = {}
    if kep:
        cols = {k: np.asarray([r[k] for r in kep]) for k in kep[0]}
        key = np.stack([cols["system"], cols["prn"], cols["t_oe"], cols["iode"], cols["af0"], cols["tgd2"]], axis=1)
        key = np.where(np.isnan(key), -1e300, key)
        _, first = np.unique(key, axis=0, return_index=True)
        first = np.sort(first)
        if len(first) < len(kep):
            report["duplicates_dropped"] = int(len(kep) - len(first))
        out["gnss/ephemeris"] = make_group("gnss/ephemeris", {"source": f"RINEX {version:.2f}"},
                                           **{k: v[first] for k, v in cols.items()})  # fmt: skip
    if glo:
        cols = {k: np.asarray([r[k] for r in glo]) for k in glo[0]}
        key = np.stack([cols["prn"], cols["t_b"], cols["tau_n"]], axis=1)
        _, first = np.unique(key, axis=0, return_index=True)
        first = np.sort(first)
        out["gnss/glonass_ephemeris"] = make_group("gnss/glonass_ephemeris", {"source": f"RINEX {version:.2f}"},
                                                   **{k: v[first] for k, v in cols.items()})  # fmt: skip
    if len(alpha) == 4 and len(beta) == 4 and all(map(math.isfinite, alpha + beta)):
        out["gnss/iono"] = Group("gnss/iono", {}, {"alpha": alpha, "beta": beta, "t": float("nan")})
        report["iono"] = {"alpha": alpha, "beta": beta}
    report["records"] = counts
    if not kep and not glo:
        where = min((v[0] for v in skipped.values()), default=h_end + 2)
        raise InputError("no usable navigation records", where=f"{path}:{where}")
    return out


def _strict(s: str) -> float:
    s = s.strip()
    if not s:
        return math.nan
    return float(s.replace("D", "E").replace("d", "e"))


def _kepler_row(sysc: str, prn: int, t_epoch: float, v: list[float], report: dict) -> dict | None:
    """One Keplerian record (RINEX 3.05 Tables A6 GPS, A8 Galileo, A10 QZSS, A12 BeiDou)."""
    v = v + [math.nan] * (31 - len(v))
    required = [*range(0, 20), 21, 24, 25]  # clock, orbits 1-5 (week), health, TGD
    if any(math.isnan(v[q]) for q in required):
        return None
    system = LETTER_TO_SYSTEM[sysc]
    af0, af1, af2 = v[0], v[1], v[2]
    iode, crs, delta_n, m0 = v[3], v[4], v[5], v[6]
    cuc, e, cus, sqrt_a = v[7], v[8], v[9], v[10]
    toe, cic, omega0, cis = v[11], v[12], v[13], v[14]
    i0, crc, omega, omega_dot = v[15], v[16], v[17], v[18]
    idot, week_field = v[19], v[21]
    acc, health, tgd, f26 = v[23], v[24], v[25], v[26]
    f28 = v[28]
    tgd2 = math.nan
    fit = math.nan
    if sysc == "C":
        t_oc = t_epoch + BDT_GPS_S  # BeiDou epochs are BDT
        gps_week_of_toe = int(week_field) + BDT_GPS_WEEK
        t_oe = gps_week_of_toe * 604800.0 + toe + BDT_GPS_S
        toc = (t_epoch - BDT_GPS_WEEK * 604800.0) % 604800.0
        tgd2 = f26
        iodc = v[28] if not math.isnan(v[28]) else iode  # AODC
    else:
        t_oc = t_epoch
        t_oe = int(week_field) * 604800.0 + toe
        toc = t_epoch % 604800.0
        if sysc == "E":
            tgd2 = f26
            iodc = iode
        else:
            iodc = f26
            if sysc == "G":
                fit = f28
            else:  # QZSS: fit interval flag (0 = 2 h, 1 = more)
                fit = 2.0 if f28 == 0 else (4.0 if f28 == 1 else math.nan)
    # a week column that disagrees with the epoch (e.g. modulo 1024): take the week nearest to t_oc
    dk = round((t_oc - t_oe) / 604800.0)
    if dk:
        t_oe += dk * 604800.0
        report["week_adjusted"] = report.get("week_adjusted", 0) + 1
    return {
        "system": system, "prn": prn + PRN_OFFSET.get(sysc, 0),
        "week": int(math.floor(t_oe / 604800.0)), "toe": toe, "toc": toc, "t_oe": t_oe, "t_oc": t_oc,
        "af0": af0, "af1": af1, "af2": af2, "crs": crs, "crc": crc, "cus": cus, "cuc": cuc, "cis": cis, "cic": cic,
        "delta_n": delta_n, "m0": m0, "e": e, "sqrt_a": sqrt_a, "omega0": omega0, "i0": i0, "omega": omega,
        "omega_dot": omega_dot, "idot": idot, "tgd": tgd, "iode": int(round(iode)),
        "iodc": int(round(iodc)) if math.isfinite(iodc) else int(round(iode)),
        "health": int(round(health)) if math.isfinite(health) else 0, "ura_m": acc, "fit_interval_h": fit,
        "tgd2": tgd2, "nav_source": NAV_SOURCES["RINEX"],
    }  # fmt: skip


def _glonass_row(prn: int, t_b: float, v: list[float]) -> dict | None:
    """One GLONASS record (RINEX 3.05 Table A10): km → m, −TauN → tau_n."""
    v = v + [math.nan] * (15 - len(v))
    if any(math.isnan(v[q]) for q in (0, 1, 3, 4, 5, 7, 8, 9, 11, 12, 13)):
        return None
    return {
        "prn": prn, "glo_freq": int(round(v[10])) if math.isfinite(v[10]) else 0, "t_b": t_b,
        "r_e": np.array([v[3], v[7], v[11]]) * 1e3, "v_e": np.array([v[4], v[8], v[12]]) * 1e3,
        "a_e": np.array([v[5], v[9], v[13]]) * 1e3, "tau_n": -v[0], "gamma_n": v[1],
        "health": int(round(v[6])) if math.isfinite(v[6]) else 0,
        "age_d": int(round(v[14])) if math.isfinite(v[14]) else 0,
    }  # fmt: skip


# ============================================================================== entry point


def read_rinex(path: Path) -> tuple[dict[str, Group], dict]:
    """Decode one RINEX obs or nav file (plain, gzip, Hatanaka, .Z) → trial groups + a decode report.

    Raises :class:`InputError` (one line naming the problem and the place) when nothing usable remains.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", where=str(path)) from None
    if not raw:
        raise InputError("empty file", where=f"{path}:1")
    data, compression = _decompress(raw, path)
    if not data.strip():
        raise InputError(f"nothing left after {compression} decompression", where=f"{path}:1")
    lines = _Lines(data)
    version, kind, sys_char = _version(lines, path)
    report: dict = {"format": "RINEX", "file": str(path), "size_bytes": len(raw), "compression": compression,
                    "version": version, "file_type": kind, "system": sys_char}  # fmt: skip
    if "truncated" in compression:
        report.setdefault("warnings", []).append("gzip stream truncated: decoded what was there")
    if not (2.0 <= version < 5.0):
        # unknown version: read by the body's structure (RINEX 3 epoch lines start with '>')
        body = data[data.find(b"END OF HEADER") :] if b"END OF HEADER" in data else b""
        guess = 3.04 if b"\n>" in body else 2.11
        found = lines.text(0)[:9].strip()
        report.setdefault("warnings", []).append(f"unknown RINEX version '{found}': read as {guess}")
        report["version_unknown"] = True
        version = guess
    elif version >= 4.0:
        report.setdefault("warnings", []).append(f"RINEX {version:.2f}: read with the RINEX 3.05 rules")
    if kind == "O":
        report["kind"] = "obs"
        groups = _read_obs(lines, path, version, sys_char, report)
    elif kind in ("N", "G", "H"):
        report["kind"] = "nav"
        if version >= 4.0:
            raise InputError("RINEX 4 navigation files are not supported", where=f"{path}:1")
        groups = _read_nav(lines, path, version, kind, sys_char, report)
    else:
        raise InputError(f"RINEX file type '{kind}' is neither observation nor navigation data", where=f"{path}:1")
    return groups, report
