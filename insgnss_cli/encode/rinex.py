"""RINEX 3.04 mixed observation and navigation writers (``insgnss simulate``'s receiver files,
``insgnss export --format rinex``).

The inverse of :mod:`insgnss_cli.decode.rinex` at RINEX resolution: psr, phase, Doppler and C/N0
in F14.3 (1 mm, 1e-3 cycle, 1e-3 Hz, 1e-3 dB-Hz), navigation data in D19.12 (13 significant
digits). Conventions (the reader's, see its docstring):

* every signal of a system gets its observables ``C L D S`` + band + attribute in
  ``SYS / # / OBS TYPES`` (order of first appearance; L, D and S only when some row of the signal
  has that value), empty fields blank;
* RINEX phase = − ``adr``; phase LLI bit 0 when ``phase_lock`` is False or the lock time
  restarted since the signal's previous epoch (a slip or a re-acquisition), bit 1 when
  ``parity_known`` is False; ``psr`` NaN (no code) leaves the C field blank;
* epochs are written in GPS time; PRNs back to RINEX numbers (SBAS − 100, QZSS − 192);
  ``GLONASS SLOT / FRQ #`` from the rows' ``glo_freq``;
* navigation: GPS/QZSS/Galileo weeks are GPS weeks, BeiDou epochs and weeks BDT (GPS − 14 s,
  week − 1356); GLONASS epochs UTC (the ``LEAP SECONDS`` record says the offset used), km.

Values a field cannot hold (F14.3 beyond ±1e10) are left blank and counted in the returned dict.
Header COMMENT text longer than a record's 60 columns is wrapped over several COMMENT lines.
Files are written to a temporary name and renamed, so no partial file is left under the final name.
"""

from __future__ import annotations

import datetime as dt
import math
import os
import textwrap
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from insgnss_cli.decode.rinex import BDT_GPS_S, BDT_GPS_WEEK, PRN_OFFSET, SYSTEM_TO_LETTER
from insgnss_cli.schema import NAV_SOURCES, SYSTEMS
from insgnss_cli.timing import leap_seconds_on

_GPS_EPOCH = dt.datetime(1980, 1, 6)
_SYS_ORDER = "GRECJSI"
_POW = 10 ** np.arange(12, -1, -1, dtype=np.int64)  # digit weights of the 13 digits of F14.3 (×1000)


def _col(m: Mapping, name: str, default=None) -> np.ndarray | None:
    try:
        return np.asarray(m[name])
    except (KeyError, IndexError):
        return None if default is None else np.asarray(default)


def _label(body: str, label: str) -> str:
    return f"{body[:60]:<60}{label:<20}"


def _comments(texts: list[str]) -> list[str]:
    """COMMENT records of ``texts``, each wrapped at word boundaries into the 60 columns a record holds."""
    return [_label(part, "COMMENT") for c in texts for part in (textwrap.wrap(str(c), 60) or [""])]


def _calendar(t: float) -> dt.datetime:
    return _GPS_EPOCH + dt.timedelta(seconds=float(t))


def _leap_at(t_gps: float) -> int:
    d = _calendar(t_gps - 18.0).date()
    return leap_seconds_on(d.year, d.month, d.day)


def _f143(v: np.ndarray) -> tuple[np.ndarray, int]:
    """Values → (n, 14) uint8 of F14.3 text; NaN and out-of-range values blank (counted)."""
    v = np.asarray(v, dtype=np.float64)
    n = len(v)
    out = np.full((n, 14), 32, dtype=np.uint8)
    finite = np.isfinite(v)
    m = np.rint(np.abs(np.where(finite, v, 0.0)) * 1000.0)
    neg = (v < 0) & (m > 0)
    ok = finite & (m < 1e13) & ~(neg & (m >= 1e12))
    overflow = int(np.count_nonzero(finite & ~ok))
    m = np.where(ok, m, 0).astype(np.int64)
    digits = (m[:, None] // _POW[None, :]) % 10
    cols = np.r_[0:10, 11:14]
    # an integer digit is shown from the first significant one on; the units digit always
    shown = np.ones((n, 13), dtype=bool)
    shown[:, :9] = m[:, None] >= _POW[None, :9]
    txt = np.where(shown, digits + 48, 32).astype(np.uint8)
    out[:, cols] = txt
    out[:, 10] = 46
    first = np.argmax(shown[:, :10], axis=1)  # column of the first shown integer digit
    rows = np.flatnonzero(neg & ok)
    out[rows, first[rows] - 1] = 45
    out[~ok] = 32
    return out, overflow


def _replace(path: Path, data: bytes) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.partial")
    with open(tmp, "wb") as f:
        f.write(data)
    os.replace(tmp, path)


# ============================================================================== observations


def write_rinex_obs(path: Path, obs: Mapping, epochs: Mapping, header: dict | None = None) -> dict:
    """Write ``gnss/obs`` rows (by ``gnss/epochs``) as a RINEX 3.04 mixed observation file.

    ``header`` (all optional): marker_name, marker_number, observer, agency, receiver_number,
    receiver_type, receiver_version, antenna_number, antenna_type, approx_position_xyz_m,
    antenna_delta_hen_m, interval_s, program, comments (list of str). Returns counts.
    """
    header = dict(header or {})
    ep_t = np.asarray(epochs["t"], dtype=np.float64)
    ep_off = np.asarray(epochs["offset"], dtype=np.int64)
    ep_cnt = np.asarray(epochs["count"], dtype=np.int64)
    n_rows = int(ep_cnt.sum())
    rows = np.concatenate([np.arange(o, o + c) for o, c in zip(ep_off, ep_cnt, strict=True)]) if n_rows else \
        np.zeros(0, np.int64)  # fmt: skip
    epoch = np.repeat(np.arange(len(ep_t)), ep_cnt)
    system = np.asarray(obs["system"]).astype(np.int64)[rows]
    prn = np.asarray(obs["prn"]).astype(np.int64)[rows]
    signal = np.asarray(obs["signal"]).astype("S8")[rows]
    psr = np.asarray(obs["psr"], dtype=np.float64)[rows]
    adr = np.asarray(obs["adr"], dtype=np.float64)[rows]
    dop = np.asarray(obs["doppler"], dtype=np.float64)[rows]
    cn0 = np.asarray(obs["cn0"], dtype=np.float64)[rows]
    n = len(rows)
    phase_lock = _col(obs, "phase_lock")
    parity = _col(obs, "parity_known")
    phase_lock = np.ones(n, bool) if phase_lock is None else phase_lock.astype(bool)[rows]
    parity = np.ones(n, bool) if parity is None else parity.astype(bool)[rows]
    glo = _col(obs, "glo_freq")
    glo = np.zeros(n, np.int64) if glo is None else glo.astype(np.int64)[rows]

    letters = np.array([SYSTEM_TO_LETTER.get(int(s), "?") for s in range(8)])
    sys_letter = letters[np.clip(system, 0, 7)]
    known = sys_letter != "?"
    sat = prn - np.array([PRN_OFFSET.get(c, 0) for c in letters])[np.clip(system, 0, 7)]
    known &= (sat > 0) & (sat < 100)
    stats = {"epochs": int(len(ep_t)), "rows": int(np.count_nonzero(known)), "rows_not_written": int(n - known.sum()),
             "overflow_fields": 0}  # fmt: skip

    # observation types per system: C/L/D/S of each signal in order of first appearance
    sig_slot = np.zeros(n, dtype=np.int64)
    types: dict[str, list[str]] = {}
    columns: dict[str, np.ndarray] = {}  # per system: (signals, 4) record field of each observable
    for c in _SYS_ORDER:
        sel = np.flatnonzero(known & (sys_letter == c))
        if not len(sel):
            continue
        uniq, first = np.unique(signal[sel], return_index=True)
        order = uniq[np.argsort(first)]
        names = [u.decode() for u in order]
        for q in range(len(names)):
            sig_slot[sel[signal[sel] == order[q]]] = q
        # C always (it names the signal); L, D, S only when some row of the signal has that value
        present = np.ones((len(names), 4), dtype=bool)
        for q in range(len(names)):
            rows_q = sel[sig_slot[sel] == q]
            present[q, 1:] = [np.isfinite(v[rows_q]).any() for v in (adr, dop, cn0)]
        column = np.where(present.ravel(), np.cumsum(present.ravel()) - 1, -1).reshape(-1, 4)
        columns[c] = column
        types[c] = [o + name[1:3] for q, name in enumerate(names) for j, o in enumerate("CLDS") if present[q, j]]
    # one record line per (epoch, system, satellite)
    rank = np.array([_SYS_ORDER.index(c) if c in _SYS_ORDER else 7 for c in letters])[np.clip(system, 0, 7)]
    key = (epoch.astype(np.int64) << 12 | rank << 8 | np.clip(sat, 0, 255))[known]
    line_key, line_of = np.unique(key, return_inverse=True)
    kr = np.flatnonzero(known)
    slip = _lock_restarted(system, prn, signal, epoch, ep_t, _col(obs, "locktime"), rows)
    lli = np.where(np.isfinite(adr) & (~phase_lock | slip), 1, 0) + np.where(np.isfinite(adr) & ~parity, 2, 0)
    line_bytes: list[bytes] = [b""] * len(line_key)
    line_rank = (line_key >> 8) & 15
    for c in _SYS_ORDER:
        if c not in types:
            continue
        r = _SYS_ORDER.index(c)
        lines_c = np.flatnonzero(line_rank == r)
        pos = np.full(len(line_key), -1, dtype=np.int64)
        pos[lines_c] = np.arange(len(lines_c))
        sel = kr[rank[kr] == r]
        li = pos[line_of[np.searchsorted(kr, sel)]]
        nt = len(types[c])
        vals = np.full((len(lines_c), nt), np.nan)
        llis = np.zeros((len(lines_c), nt), dtype=np.int64)
        col = columns[c][sig_slot[sel]]  # (rows, 4): field of C, L, D, S in the record, -1 when not declared
        for j, v in enumerate((psr[sel], -adr[sel], dop[sel], cn0[sel])):
            has = col[:, j] >= 0
            vals[li[has], col[has, j]] = v[has]
        has = col[:, 1] >= 0
        llis[li[has], col[has, 1]] = lli[sel][has]
        width = 3 + 16 * nt
        mat = np.full((len(lines_c), width + 1), 32, dtype=np.uint8)
        ids = np.char.add(c, np.char.zfill(((line_key[lines_c]) & 255).astype("U2"), 2)).astype("S3")
        mat[:, :3] = np.frombuffer(ids.tobytes(), dtype=np.uint8).reshape(-1, 3)
        for j in range(nt):
            txt, over = _f143(vals[:, j])
            stats["overflow_fields"] += over
            mat[:, 3 + 16 * j : 17 + 16 * j] = txt
            has = llis[:, j] > 0
            mat[has, 17 + 16 * j] = (llis[has, j] + 48).astype(np.uint8)
        mat[:, -1] = 10
        blob = mat.tobytes()
        w = width + 1
        for q, i in enumerate(lines_c):
            line_bytes[i] = blob[q * w : q * w + width].rstrip() + b"\n"
    # glonass frequency numbers per slot
    slots: dict[int, int] = {}
    gsel = known & (system == SYSTEMS["GLONASS"])
    for s_, k_ in zip(sat[gsel], glo[gsel], strict=True):
        slots.setdefault(int(s_), int(k_))

    head = _obs_header(header, types, slots, ep_t)
    out = [head.encode()]
    line_epoch = line_key >> 12
    starts = np.searchsorted(line_epoch, np.arange(len(ep_t)), side="left")
    ends = np.searchsorted(line_epoch, np.arange(len(ep_t)), side="right")
    for e, t in enumerate(ep_t):
        ts = int(round(t * 1e7))
        days, rem = divmod(ts, 86400 * 10**7)
        d = _GPS_EPOCH + dt.timedelta(days=days)
        hh, rem = divmod(rem, 3600 * 10**7)
        mm, rem = divmod(rem, 60 * 10**7)
        sec = f"{rem // 10**7:2d}.{rem % 10**7:07d}"
        n_sat = ends[e] - starts[e]
        out.append(f"> {d.year:4d} {d.month:02d} {d.day:02d} {hh:02d} {mm:02d} {sec}  0{n_sat:3d}\n".encode())
        out.extend(line_bytes[starts[e] : ends[e]])
    _replace(path, b"".join(out))
    return stats


def _lock_restarted(system: np.ndarray, prn: np.ndarray, signal: np.ndarray, epoch: np.ndarray, ep_t: np.ndarray,
                    locktime: np.ndarray | None, rows: np.ndarray) -> np.ndarray:
    """Rows whose lock time grew less than the time since the signal's previous row: the receiver lost
    lock in between (a slip or a re-acquisition), RINEX LLI bit 0 — the rule of RTKLIB's NovAtel
    decoder (novatel.c, decode_rangeb: lockt − lockt_prev + 0.05 ≤ Δt). False without lock times."""
    out = np.zeros(len(rows), dtype=bool)
    if locktime is None or not len(rows):
        return out
    lock = np.asarray(locktime, dtype=np.float64)[rows]
    t = ep_t[epoch]
    order = np.lexsort((t, signal, prn, system))
    same = np.zeros(len(rows), dtype=bool)
    s_o, p_o, g_o = system[order], prn[order], signal[order]
    same[1:] = (s_o[1:] == s_o[:-1]) & (p_o[1:] == p_o[:-1]) & (g_o[1:] == g_o[:-1])
    d_lock = np.diff(lock[order], prepend=np.nan)
    d_t = np.diff(t[order], prepend=np.nan)
    restarted = same & np.isfinite(d_lock) & (d_lock + 0.05 <= d_t)
    out[order] = restarted
    return out


def _obs_header(h: dict, types: dict[str, list[str]], slots: dict[int, int], ep_t: np.ndarray) -> str:
    lines = [_label(f"{3.04:9.2f}{'':11}{'OBSERVATION DATA':<20}{'M':<20}", "RINEX VERSION / TYPE")]
    now = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%d %H%M%S UTC")
    lines.append(_label(f"{h.get('program', 'insgnss simulate'):<20.20}{h.get('run_by', ''):<20.20}{now:<20}",
                        "PGM / RUN BY / DATE"))  # fmt: skip
    lines += _comments(h.get("comments", []))
    lines.append(_label(h.get("marker_name", "SIM"), "MARKER NAME"))
    if h.get("marker_number"):
        lines.append(_label(h["marker_number"], "MARKER NUMBER"))
    lines.append(_label(f"{h.get('observer', ''):<20.20}{h.get('agency', ''):<40.40}", "OBSERVER / AGENCY"))
    lines.append(_label(f"{h.get('receiver_number', ''):<20.20}{h.get('receiver_type', 'SIMULATED'):<20.20}"
                        f"{h.get('receiver_version', ''):<20.20}", "REC # / TYPE / VERS"))  # fmt: skip
    lines.append(_label(f"{h.get('antenna_number', ''):<20.20}{h.get('antenna_type', ''):<20.20}", "ANT # / TYPE"))
    xyz = h.get("approx_position_xyz_m", (0.0, 0.0, 0.0))
    lines.append(_label("".join(f"{float(v):14.4f}" for v in xyz), "APPROX POSITION XYZ"))
    hen = h.get("antenna_delta_hen_m", (0.0, 0.0, 0.0))
    lines.append(_label("".join(f"{float(v):14.4f}" for v in hen), "ANTENNA: DELTA H/E/N"))
    for c in _SYS_ORDER:
        if c not in types:
            continue
        t = types[c]
        for k in range(0, len(t), 13):
            chunk = "".join(f" {x}" for x in t[k : k + 13])
            lines.append(_label((f"{c}  {len(t):3d}" if k == 0 else " " * 6) + chunk, "SYS / # / OBS TYPES"))
    lines.append(_label("DBHZ", "SIGNAL STRENGTH UNIT"))
    interval = h.get("interval_s")
    if interval is None and len(ep_t) > 1:
        interval = float(np.median(np.diff(ep_t)))
    if interval:
        lines.append(_label(f"{interval:10.3f}", "INTERVAL"))
    for lab, t in (("TIME OF FIRST OBS", ep_t[0] if len(ep_t) else 0.0), ("TIME OF LAST OBS", ep_t[-1] if len(ep_t)
                                                                           else 0.0)):  # fmt: skip
        d = _calendar(round(t, 7))
        sec = d.second + d.microsecond * 1e-6
        lines.append(_label(f"{d.year:6d}{d.month:6d}{d.day:6d}{d.hour:6d}{d.minute:6d}{sec:13.7f}     GPS", lab))
    for c in _SYS_ORDER:
        for x in types.get(c, []):
            if x[0] == "L":
                lines.append(_label(f"{c} {x}", "SYS / PHASE SHIFT"))
    if "R" in types:
        items = sorted(slots.items())
        for k in range(0, max(len(items), 1), 8):
            chunk = "".join(f"R{s:02d} {f:2d} " for s, f in items[k : k + 8])
            lines.append(_label((f"{len(items):3d} " if k == 0 else "    ") + chunk, "GLONASS SLOT / FRQ #"))
        lines.append(_label(" C1C    0.000 C1P    0.000 C2C    0.000 C2P    0.000", "GLONASS COD/PHS/BIS"))
    if len(ep_t):
        lines.append(_label(f"{_leap_at(float(ep_t[0])):6d}", "LEAP SECONDS"))
    lines.append(_label("", "END OF HEADER"))
    return "\n".join(x.rstrip() for x in lines) + "\n"


# ============================================================================== navigation


def _d19(v: float) -> str:
    if v is None or not math.isfinite(v):
        return " " * 19
    s = f"{v:19.12E}"
    return s if len(s) == 19 else f"{v:19.11E}"[:19]


def _record(head: str, vals: list[float]) -> list[str]:
    """A navigation record: every field written, an unknown one blank (not cut off the line's end:
    readers that count a record's fields by its length, e.g. georinex, need them all)."""
    out = [head + "".join(_d19(v) for v in vals[:3])]
    for k in range(3, len(vals), 4):
        out.append("    " + "".join(_d19(v) for v in vals[k : k + 4]))
    return out


def _epoch_str(t: float) -> str:
    d = _calendar(round(t))
    return f"{d.year:4d} {d.month:02d} {d.day:02d} {d.hour:02d} {d.minute:02d} {d.second:02d}"


def write_rinex_nav(path: Path, eph: Mapping | None, glonass_eph: Mapping | None = None, iono=None,
                    program: str = "insgnss simulate", comments: list[str] | None = None) -> dict:
    """Write ``gnss/ephemeris`` (+ ``gnss/glonass_ephemeris``, + Klobuchar ``iono``: a mapping
    with ``alpha``/``beta`` or a group with those attrs) as a RINEX 3.04 mixed navigation file."""
    lines = [_label(f"{3.04:9.2f}{'':11}{'N: GNSS NAV DATA':<20}{'M: MIXED':<20}", "RINEX VERSION / TYPE")]
    now = dt.datetime.now(dt.timezone.utc).strftime("%Y%m%d %H%M%S UTC")
    lines.append(_label(f"{program:<20.20}{'':<20}{now:<20}", "PGM / RUN BY / DATE"))
    lines += _comments(comments or [])
    if iono is not None:
        src = getattr(iono, "attrs", iono)
        for name, key in (("GPSA", "alpha"), ("GPSB", "beta")):
            vals = list(src[key])
            lines.append(_label(f"{name} " + "".join(f"{float(v):12.4E}" for v in vals[:4]), "IONOSPHERIC CORR"))
    records: list[tuple[float, list[str]]] = []
    counts: dict[str, int] = {}
    t_first = math.inf
    if eph is not None and len(np.asarray(eph["prn"])):
        cols = {k: np.asarray(eph[k]) for k in ("system", "prn", "toe", "toc", "t_oe", "t_oc", "af0", "af1", "af2",
                                                "crs", "crc", "cus", "cuc", "cis", "cic", "delta_n", "m0", "e",
                                                "sqrt_a", "omega0", "i0", "omega", "omega_dot", "idot", "tgd", "iode",
                                                "iodc", "health", "ura_m", "fit_interval_h")}  # fmt: skip
        tgd2 = _col(eph, "tgd2")
        src = _col(eph, "nav_source")
        for i in range(len(cols["prn"])):
            r = {k: v[i] for k, v in cols.items()}
            sysc = SYSTEM_TO_LETTER.get(int(r["system"]))
            if sysc not in ("G", "J", "E", "C"):
                continue
            sv = int(r["prn"]) - PRN_OFFSET.get(sysc, 0)
            toe = float(r["toe"])
            t_oe, t_oc = float(r["t_oe"]), float(r["t_oc"])
            t_first = min(t_first, t_oc)
            g2 = float(tgd2[i]) if tgd2 is not None else math.nan
            if sysc == "C":
                week = round((t_oe - BDT_GPS_S - toe) / 604800.0) - BDT_GPS_WEEK
                epoch = t_oc - BDT_GPS_S
            else:
                week = round((t_oe - toe) / 604800.0)
                epoch = t_oc
            fit = float(r["fit_interval_h"])
            o5_2, o5_4 = (2.0 if sysc in "GJ" else math.nan), (0.0 if sysc in "GJ" else math.nan)
            if sysc == "E":
                o5_2 = 258.0 if src is not None and int(src[i]) == NAV_SOURCES["FNAV"] else 517.0
                o6 = [float(r["ura_m"]), float(r["health"]), float(r["tgd"]), g2]
                o7 = [toe, math.nan]
            elif sysc == "C":
                o6 = [float(r["ura_m"]), float(r["health"]), float(r["tgd"]), g2]
                o7 = [toe, float(r["iodc"])]
            else:
                o6 = [float(r["ura_m"]), float(r["health"]), float(r["tgd"]), float(r["iodc"])]
                if sysc == "J":
                    fit = 0.0 if fit == 2.0 else (1.0 if math.isfinite(fit) else math.nan)
                o7 = [toe, fit]
            vals = [float(r["af0"]), float(r["af1"]), float(r["af2"]),
                    float(r["iode"]), float(r["crs"]), float(r["delta_n"]), float(r["m0"]),
                    float(r["cuc"]), float(r["e"]), float(r["cus"]), float(r["sqrt_a"]),
                    toe, float(r["cic"]), float(r["omega0"]), float(r["cis"]),
                    float(r["i0"]), float(r["crc"]), float(r["omega"]), float(r["omega_dot"]),
                    float(r["idot"]), o5_2, float(week), o5_4, *o6, *o7]  # fmt: skip
            records.append((t_oc, _record(f"{sysc}{sv:02d} {_epoch_str(epoch)}", vals)))
            counts[sysc] = counts.get(sysc, 0) + 1
    leap = None
    if glonass_eph is not None and len(np.asarray(glonass_eph["prn"])):
        g = {k: np.asarray(glonass_eph[k]) for k in ("prn", "glo_freq", "t_b", "r_e", "v_e", "a_e", "tau_n",
                                                      "gamma_n", "health", "age_d")}  # fmt: skip
        leap = _leap_at(float(g["t_b"][0]))
        for i in range(len(g["prn"])):
            t_utc = float(g["t_b"][i]) - leap
            t_first = min(t_first, float(g["t_b"][i]))
            r, v, a = g["r_e"][i] / 1e3, g["v_e"][i] / 1e3, g["a_e"][i] / 1e3
            vals = [-float(g["tau_n"][i]), float(g["gamma_n"][i]), t_utc % 604800.0,
                    r[0], v[0], a[0], float(g["health"][i]), r[1], v[1], a[1], float(g["glo_freq"][i]),
                    r[2], v[2], a[2], float(g["age_d"][i])]  # fmt: skip
            records.append((float(g["t_b"][i]), _record(f"R{int(g['prn'][i]):02d} {_epoch_str(t_utc)}", vals)))
            counts["R"] = counts.get("R", 0) + 1
    if leap is None and math.isfinite(t_first):
        leap = _leap_at(t_first)
    if leap is not None:
        lines.append(_label(f"{leap:6d}", "LEAP SECONDS"))
    lines.append(_label("", "END OF HEADER"))
    # records keep the order of the tables (later rows win among equal t_oe, as select_ephemeris reads them)
    body = [ln for _, rec in records for ln in rec]
    text = "\n".join([*lines, *body]) + "\n"
    _replace(path, text.encode())
    return {"records": counts}
