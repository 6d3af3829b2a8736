"""u-blox UBX binary logs → trial groups (RXM-RAWX, RXM-SFRBX, NAV-PVT, NAV-TIMELS, ESF-RAW/MEAS).

Framing, Fletcher-8 checksums and the high-rate messages are decoded with numpy over the whole
file (pyubx2 parses field by field in Python, ~0.7 MB/s here, far below the 20 MB/s target; the
tests use it to cross-check this decoder). Navigation pages are decoded by
:mod:`insgnss_cli.gnss.navbits`. Layouts: u-blox F9 HPG 1.32 Interface Description
(UBX-22008968), §3.x UBX-RXM-RAWX / -SFRBX, UBX-NAV-PVT, UBX-ESF-RAW / -MEAS.

Mapping (see also the report's ``mapping`` entry):

* RXM-RAWX → ``gnss/obs`` + ``gnss/epochs``: t = week·604800 + rcvTow (receiver time, GPS scale);
  signal = RINEX 3 code from (gnssId, sigId) (:data:`SIGNALS`); ``psr`` = prMes (NaN when
  trkStat.prValid is clear), ``psr_std`` = 0.01·2^prStd m; ``adr`` = −cpMes (NovAtel ADR sign:
  ADR = −carrier phase; NaN when cpValid is clear or cpStd = 15, "invalid": counted in the
  report's ``doubted``), ``adr_std`` = 0.004·cpStd cycles (NaN for 15);
  ``doppler`` = doMes Hz (RINEX sign); ``locktime`` ms → s; ``status`` = trkStat;
  ``code_lock`` = prValid, ``phase_lock`` = cpValid, ``parity_known`` = halfCyc (half-cycle
  ambiguity resolved), ``half_cycle_added`` = subHalfCyc. GLONASS ``prn`` = slot (svId 255 =
  unknown slot: skipped and counted), ``glo_freq`` = freqId − 7.
* NAV-PVT → ``gnss/pos``/``gnss/vel``: the receiver's own solution; σ_E = σ_N = hAcc/√2,
  σ_U = vAcc; ``sol_type`` = fixType + 10·carrSoln (3 = 3-D, 13 = 3-D RTK float, 23 = 3-D RTK
  fixed); ``sol_status`` 0 when gnssFixOK else 1; velocity NED → ENU, σ = sAcc/√3 per axis.
* ESF-RAW (ESF-MEAS when the log has no ESF-RAW) → ``imu``: see :func:`_assemble_imu`.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from insgnss_cli import GPS_WEEK_S
from insgnss_cli.errors import InputError
from insgnss_cli.gnss import navbits
from insgnss_cli.gnss.signals import carrier_frequencies_hz
from insgnss_cli.paths import check_input_file
from insgnss_cli.schema import SYSTEM_NAMES, SYSTEMS, Group, make_group
from insgnss_cli.timing import monotonic_mask

DEG = math.pi / 180.0
SYNC1, SYNC2 = 0xB5, 0x62

MESSAGES = {
    (0x02, 0x15): "RXM-RAWX", (0x02, 0x13): "RXM-SFRBX", (0x01, 0x07): "NAV-PVT", (0x01, 0x26): "NAV-TIMELS",
    (0x10, 0x03): "ESF-RAW", (0x10, 0x02): "ESF-MEAS", (0x10, 0x10): "ESF-STATUS", (0x10, 0x14): "ESF-ALG",
    (0x10, 0x15): "ESF-INS", (0x01, 0x03): "NAV-STATUS", (0x01, 0x35): "NAV-SAT", (0x01, 0x43): "NAV-SIG",
    (0x01, 0x20): "NAV-TIMEGPS", (0x01, 0x21): "NAV-TIMEUTC", (0x01, 0x14): "NAV-HPPOSLLH",
    (0x01, 0x3C): "NAV-RELPOSNED", (0x0A, 0x04): "MON-VER", (0x0A, 0x09): "MON-HW", (0x05, 0x01): "ACK-ACK",
    (0x05, 0x00): "ACK-NAK", (0x06, 0x8A): "CFG-VALSET", (0x06, 0x8B): "CFG-VALGET", (0x0D, 0x03): "TIM-TM2",
}  # fmt: skip
_KNOWN_CLASSES = {0x01, 0x02, 0x04, 0x05, 0x06, 0x09, 0x0A, 0x0B, 0x0D, 0x10, 0x13, 0x21, 0x27, 0x28, 0x29}

# u-blox gnssId → schema system code
GNSS_IDS = {0: SYSTEMS["GPS"], 1: SYSTEMS["SBAS"], 2: SYSTEMS["GALILEO"], 3: SYSTEMS["BEIDOU"],
            5: SYSTEMS["QZSS"], 6: SYSTEMS["GLONASS"], 7: SYSTEMS["NAVIC"]}  # fmt: skip
_GNSS_NAMES = {0: "GPS", 1: "SBAS", 2: "GALILEO", 3: "BEIDOU", 4: "IMES", 5: "QZSS", 6: "GLONASS", 7: "NAVIC"}

# (gnssId, sigId) → RINEX 3 code observation type (F9 interface description, "Signal
# identifiers" table; RINEX 3.05/4.00 Tables 4–10 for the attribute letters).
SIGNALS: dict[tuple[int, int], str] = {
    (0, 0): "C1C", (0, 3): "C2L", (0, 4): "C2S", (0, 6): "C5I", (0, 7): "C5Q",  # L1 C/A, L2 CL/CM, L5 I/Q
    (1, 0): "C1C",  # SBAS L1 C/A
    (2, 0): "C1C", (2, 1): "C1B", (2, 3): "C5I", (2, 4): "C5Q", (2, 5): "C7I", (2, 6): "C7Q",
    (2, 8): "C6B", (2, 9): "C6C", (2, 10): "C6A",  # Galileo E1 C/B, E5a I/Q, E5b I/Q, E6 B/C/A
    (3, 0): "C2I", (3, 1): "C2I", (3, 2): "C7I", (3, 3): "C7I", (3, 4): "C6I", (3, 10): "C6I",  # B1I/B2I/B3I D1/D2
    (3, 5): "C1P", (3, 6): "C1D", (3, 7): "C5P", (3, 8): "C5D",  # B1C pilot/data, B2a pilot/data
    (5, 0): "C1C", (5, 1): "C1Z", (5, 4): "C2S", (5, 5): "C2L", (5, 8): "C5I", (5, 9): "C5Q",
    (5, 12): "C1E",  # QZSS L1 C/A, L1S, L2 CM/CL, L5 I/Q, L1C/B (RINEX 4)
    (6, 0): "C1C", (6, 2): "C2C",  # GLONASS L1 OF, L2 OF
    (7, 0): "C5A",  # NavIC L5 A
}  # fmt: skip

_RAWX_MEAS = np.dtype([
    ("prMes", "<f8"), ("cpMes", "<f8"), ("doMes", "<f4"), ("gnssId", "u1"), ("svId", "u1"), ("sigId", "u1"),
    ("freqId", "u1"), ("locktime", "<u2"), ("cno", "u1"), ("prStdev", "u1"), ("cpStdev", "u1"),
    ("doStdev", "u1"), ("trkStat", "u1"), ("reserved", "u1"),
])  # fmt: skip
_RAWX_HEAD = np.dtype([("rcvTow", "<f8"), ("week", "<u2"), ("leapS", "i1"), ("numMeas", "u1"),
                       ("recStat", "u1"), ("version", "u1"), ("reserved", "u1", 2)])  # fmt: skip
_NAV_PVT = np.dtype([
    ("iTOW", "<u4"), ("year", "<u2"), ("month", "u1"), ("day", "u1"), ("hour", "u1"), ("min", "u1"),
    ("sec", "u1"), ("valid", "u1"), ("tAcc", "<u4"), ("nano", "<i4"), ("fixType", "u1"), ("flags", "u1"),
    ("flags2", "u1"), ("numSV", "u1"), ("lon", "<i4"), ("lat", "<i4"), ("height", "<i4"), ("hMSL", "<i4"),
    ("hAcc", "<u4"), ("vAcc", "<u4"), ("velN", "<i4"), ("velE", "<i4"), ("velD", "<i4"), ("gSpeed", "<i4"),
    ("headMot", "<i4"), ("sAcc", "<u4"), ("headAcc", "<u4"), ("pDOP", "<u2"), ("flags3", "<u2"),
    ("reserved", "u1", 4), ("headVeh", "<i4"), ("magDec", "<i2"), ("magAcc", "<u2"),
])  # fmt: skip

# ESF data types (F9 HPS interface description, "ESF measurement data types")
_GYRO = {14: 0, 13: 1, 5: 2}  # gyro x, y, z: 2^-12 deg/s
_ACCEL = {16: 0, 17: 1, 18: 2}  # accel x, y, z: 2^-10 m/s^2
_GYRO_TEMP = 12  # 1e-2 degC
GYRO_SCALE = 2.0**-12 * DEG
ACCEL_SCALE = 2.0**-10


# ---------------------------------------------------------------------------------------------
# Framing


def _checksums(buf: np.ndarray, s: np.ndarray, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fletcher-8 (CK_A, CK_B) over buf[s:e] for many ranges at once, in wrapping uint8 arithmetic:
    CK_A = Σ b_k, CK_B = Σ (e − k)·b_k = e·CK_A − Σ k·b_k (all mod 256)."""
    c1 = np.zeros(len(buf) + 1, dtype=np.uint8)
    np.cumsum(buf, dtype=np.uint8, out=c1[1:])
    k = np.resize(np.arange(256, dtype=np.uint8), len(buf))
    k *= buf
    c2 = np.zeros(len(buf) + 1, dtype=np.uint8)
    np.cumsum(k, dtype=np.uint8, out=c2[1:])
    a = c1[e] - c1[s]
    b = (e & 0xFF).astype(np.uint8) * a - (c2[e] - c2[s])
    return a, b


def _find_frames(buf: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """Start offsets and payload lengths of all frames with a valid checksum, walking the file
    so that candidates inside an accepted frame are ignored. Counts rejected candidates."""
    n = len(buf)
    stats = {"bad_checksum": 0, "truncated": 0, "bad_checksum_ids": defaultdict(int)}
    if n < 8:
        stats["truncated"] = int(n >= 2 and buf[0] == SYNC1 and buf[1] == SYNC2)
        return np.zeros(0, np.int64), np.zeros(0, np.int64), stats
    cand = np.flatnonzero((buf[:-1] == SYNC1) & (buf[1:] == SYNC2))
    head_ok = cand + 6 <= n
    length = np.zeros(len(cand), np.int64)
    hc = cand[head_ok]
    length[head_ok] = buf[hc + 4].astype(np.int64) | (buf[hc + 5].astype(np.int64) << 8)
    end = cand + 8 + length
    complete = head_ok & (end <= n)
    valid = np.zeros(len(cand), bool)
    cc = cand[complete]
    if len(cc):
        a, b = _checksums(buf, cc + 2, cc + 6 + length[complete])
        e = cc + 6 + length[complete]
        valid[complete] = (a == buf[e]) & (b == buf[e + 1])
    starts, lens = [], []
    pos = 0
    for c, ok, comp, ln, en in zip(cand.tolist(), valid.tolist(), complete.tolist(), length.tolist(),
                                   end.tolist(), strict=True):
        if c < pos:
            continue
        if ok:
            starts.append(c)
            lens.append(ln)
            pos = en
        elif comp:
            stats["bad_checksum"] += 1
            name = MESSAGES.get((int(buf[c + 2]), int(buf[c + 3])), f"0x{int(buf[c + 2]):02X}-0x{int(buf[c + 3]):02X}")
            stats["bad_checksum_ids"][name] += 1
        else:
            stats["truncated"] += 1
    stats["bad_checksum_ids"] = dict(stats["bad_checksum_ids"])
    return np.asarray(starts, np.int64), np.asarray(lens, np.int64), stats


def _gather(buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Concatenate buf[s:s+len] for many non-overlapping ranges (in order) without an index per byte."""
    lengths = np.asarray(lengths, np.int64)
    if not len(starts) or not lengths.sum():
        return np.zeros(0, np.uint8)
    keep = lengths > 0
    s, ln = np.asarray(starts, np.int64)[keep], lengths[keep]
    if len(s) * 64 > len(buf):  # many ranges: mark them in a mask
        d = np.zeros(len(buf) + 1, np.int8)
        d[s] = 1
        d[s + ln] -= 1
        return buf[np.cumsum(d[:-1], dtype=np.int8).view(bool)]
    return np.concatenate([buf[a:a + b] for a, b in zip(s.tolist(), ln.tolist(), strict=True)])


def _records(buf: np.ndarray, starts: np.ndarray, dtype: np.dtype) -> np.ndarray:
    """Fixed-size records at the given offsets as a structured array."""
    if not len(starts):
        return np.zeros(0, dtype)
    return _gather(buf, starts, np.full(len(starts), dtype.itemsize)).view(dtype)


def sniff_ubx(head: bytes) -> bool:
    """True when ``head`` holds a UBX frame (sync B5 62) with a valid checksum, or starts a UBX
    frame of a known message class longer than ``head``."""
    buf = np.frombuffer(head, dtype=np.uint8)
    starts, _, _ = _find_frames(buf)
    if len(starts):
        return True
    idx = head.find(b"\xb5\x62")
    while 0 <= idx:
        if idx + 6 <= len(head) and head[idx + 2] in _KNOWN_CLASSES:
            length = head[idx + 4] | (head[idx + 5] << 8)
            if idx + 8 + length > len(head) and length < 16384:
                return True
        idx = head.find(b"\xb5\x62", idx + 1)
    return False


# ---------------------------------------------------------------------------------------------
# Decoder


class _Counts:
    def __init__(self) -> None:
        self.messages: dict[str, dict] = defaultdict(lambda: {"decoded": 0, "skipped": 0,
                                                              "skip_reasons": defaultdict(int)})

    def decoded(self, name: str, n: int) -> None:
        self.messages[name]["decoded"] += int(n)

    def skip(self, name: str, reason: str, n: int = 1) -> None:
        if n:
            self.messages[name]["skipped"] += int(n)
            self.messages[name]["skip_reasons"][reason] += int(n)

    def as_dict(self) -> dict:
        return {k: {"decoded": v["decoded"], "skipped": v["skipped"], "skip_reasons": dict(v["skip_reasons"])}
                for k, v in sorted(self.messages.items())}


def read_ubx(path: Path, week_hint: int | None = None) -> tuple[dict[str, Group], dict]:
    """Decode a UBX log into trial groups and a decode report.

    Returns ``(groups, report)``: groups among ``gnss/obs``, ``gnss/epochs``, ``gnss/ephemeris``,
    ``gnss/glonass_ephemeris``, ``gnss/iono``, ``gnss/pos``, ``gnss/vel``, ``imu`` (only
    non-empty ones). ``week_hint`` (full GPS week) places NAV-PVT/ESF times when the log has no
    RXM-RAWX (otherwise the NAV-PVT UTC date is used). Raises InputError (``where`` = the path)
    when the file holds no UBX frame or nothing usable.
    """
    path = check_input_file(path, "u-blox UBX log")
    where = str(path)
    buf = np.fromfile(path, dtype=np.uint8)
    if not len(buf):
        raise InputError("file is empty", where)
    starts, lens, stats = _find_frames(buf)
    if not len(starts):
        raise InputError("no UBX frame with a valid checksum found (not a u-blox UBX log?)", where)
    counts = _Counts()
    key = (buf[starts + 2].astype(np.int64) << 8) | buf[starts + 3]
    frames = {}
    for k in np.unique(key):
        sel = key == k
        name = MESSAGES.get((int(k) >> 8, int(k) & 0xFF), f"0x{int(k) >> 8:02X}-0x{int(k) & 0xFF:02X}")
        frames[name] = (starts[sel], lens[sel])
    report: dict = {"format": "u-blox UBX", "file": path.name, "bytes": int(len(buf)), "frames": int(len(starts)),
                    "bad_checksum": stats["bad_checksum"], "bad_checksum_ids": stats["bad_checksum_ids"],
                    "truncated": stats["truncated"],
                    "unknown_bytes": int(len(buf) - (lens + 8).sum()), "anomalies": []}
    groups: dict[str, Group] = {}

    rawx = _decode_rawx(buf, *frames.get("RXM-RAWX", (np.zeros(0, np.int64),) * 2), counts, report, groups)
    # stream time: GPS time of the latest RAWX epoch at each byte offset (for SFRBX, PVT, ESF)
    epoch_off, epoch_t = rawx
    leap = report.get("rawx", {}).get("leap_seconds")
    timels = frames.get("NAV-TIMELS")
    if timels is not None:
        leap_ls = _decode_timels(buf, *timels, counts)
        leap = leap_ls if leap is None else leap
    pvt_off, pvt_t = _decode_pvt(buf, *frames.get("NAV-PVT", (np.zeros(0, np.int64),) * 2), counts, groups,
                                 epoch_off, epoch_t, week_hint, leap)
    if not len(epoch_t) and len(pvt_t):
        epoch_off, epoch_t = pvt_off, pvt_t
    _decode_sfrbx(buf, *frames.get("RXM-SFRBX", (np.zeros(0, np.int64),) * 2), counts, report, groups,
                  epoch_off, epoch_t, leap)
    _decode_esf(buf, frames, counts, report, groups, epoch_off, epoch_t)
    for name, (s, _) in frames.items():
        if name not in ("RXM-RAWX", "RXM-SFRBX", "NAV-PVT", "NAV-TIMELS", "ESF-RAW", "ESF-MEAS"):
            counts.decoded(name, len(s))
            counts.skip(name, "not used by insgnss", len(s))
    report["messages"] = counts.as_dict()
    report["mapping"] = MAPPING
    if not groups:
        raise InputError(
            "no usable UBX message (RXM-RAWX, RXM-SFRBX ephemerides, NAV-PVT or ESF-RAW/ESF-MEAS) found", where
        )
    return groups, report


MAPPING = {
    "RXM-RAWX": "gnss/obs+gnss/epochs: t=week*604800+rcvTow; psr=prMes (NaN unless prValid); psr_std=0.01*2^prStd;"
                " adr=-cpMes (NovAtel ADR sign; NaN unless cpValid and cpStd < 15); adr_std=0.004*cpStd; doppler=doMes;"
                " cn0=cno; locktime=ms/1000; status=trkStat; code_lock=prValid; phase_lock=cpValid and cpStd < 15;"
                " parity_known=halfCyc; half_cycle_added=subHalfCyc; glo_freq=freqId-7",
    "RXM-SFRBX": "gnss/ephemeris (GPS/QZSS LNAV, Galileo I/NAV E1-B, BeiDou D1/D2), gnss/glonass_ephemeris,"
                 " gnss/iono (GPS LNAV subframe 4 page 18)",
    "NAV-PVT": "gnss/pos (lat/lon rad, h=height, sigma_enu=(hAcc/sqrt2, hAcc/sqrt2, vAcc), nsats=numSV,"
               " sol_type=fixType+10*carrSoln, sol_status=0 if gnssFixOK else 1), gnss/vel (NED->ENU,"
               " sigma=sAcc/sqrt3 per axis, latency 0)",
    "ESF-RAW/ESF-MEAS": "imu: gyro types 14/13/5 (x/y/z, 2^-12 deg/s), accel 16/17/18 (2^-10 m/s^2);"
                        " trapezoidal increments between consecutive samples; sensor time tags mapped to"
                        " GPS time by a linear fit to the stream's GNSS epochs (approximate)",
}


def _stream_time(offsets: np.ndarray, epoch_off: np.ndarray, epoch_t: np.ndarray) -> np.ndarray:
    """GPS time of the latest GNSS epoch before each byte offset (the first epoch before any)."""
    if not len(epoch_t):
        return np.full(len(offsets), np.nan)
    i = np.searchsorted(epoch_off, offsets, side="right") - 1
    return epoch_t[np.clip(i, 0, len(epoch_t) - 1)]


def _clean(name: str, t: np.ndarray, report: dict) -> np.ndarray:
    keep, check = monotonic_mask(t)
    if check.duplicates or check.backwards:
        report["anomalies"].append(
            f"{name}: dropped {check.duplicates} duplicate and {check.backwards} backwards time tags")
    if check.gaps:
        from insgnss_cli.timing import describe_gps_time

        a, b = check.gaps[0]
        report["anomalies"].append(f"{name}: {len(check.gaps)} gaps > 1.9x median interval {check.median_dt:.4g} s, "
                                   f"first after {describe_gps_time(a)}, {b - a:.3f} s long")
    return keep


# ---------------------------------------------------------------------------------------------
# RXM-RAWX


def _decode_rawx(buf, starts, lens, counts: _Counts, report: dict, groups: dict):
    name = "RXM-RAWX"
    if not len(starts):
        return np.zeros(0, np.int64), np.zeros(0)
    p = starts + 6
    head = _records(buf, p, _RAWX_HEAD)
    nmeas = head["numMeas"].astype(np.int64)
    good = lens == 16 + 32 * nmeas
    counts.decoded(name, good.sum())
    counts.skip(name, "length does not match numMeas", int((~good).sum()))
    head, p, nmeas, frame_off = head[good], p[good], nmeas[good], starts[good]
    t = head["week"].astype(np.float64) * GPS_WEEK_S + head["rcvTow"]
    rec = head["recStat"]
    report["rawx"] = {
        "leap_seconds": int(np.asarray(head["leapS"])[rec & 1 == 1][-1]) if np.any(rec & 1) else None,
        "epochs_leap_seconds_valid": int(np.count_nonzero(rec & 1)),
        "epochs_clock_reset": int(np.count_nonzero(rec & 2)),
        "first_rcvTow": float(head["rcvTow"][0]) if len(head) else None,
        "last_rcvTow": float(head["rcvTow"][-1]) if len(head) else None,
        "week": int(head["week"][0]) if len(head) else None,
    }
    keep_ep = _clean(name, t, report)
    n_dropped = int((~keep_ep).sum())
    counts.skip(name, "duplicate or backwards epoch", n_dropped)
    t_all, off_all = t, frame_off
    meas = _gather(buf, p + 16, 32 * nmeas).view(_RAWX_MEAS)
    ep_index = np.repeat(np.arange(len(t)), nmeas)
    gnss, sig = meas["gnssId"].astype(np.int64), meas["sigId"].astype(np.int64)
    sys_code = np.full(len(meas), -1, np.int64)
    for gid, code in GNSS_IDS.items():
        sys_code[gnss == gid] = code
    lut = np.full((8, 16), b"", dtype="S8")
    for (g, s), code in SIGNALS.items():
        lut[g, s] = code.encode()
    signal = lut[np.clip(gnss, 0, 7), np.clip(sig, 0, 15)]
    known = (sys_code >= 0) & (signal != b"") & (sig < 16)
    glo = gnss == 6
    bad_slot = glo & (meas["svId"] == 255)
    use = known & ~bad_slot & keep_ep[ep_index]
    obs_report = {"unknown signal": int((~known).sum()), "GLONASS unknown slot": int((bad_slot & known).sum()),
                  "dropped epoch": int((known & ~bad_slot & ~keep_ep[ep_index]).sum())}
    m = meas[use]
    ep_index, sys_code, signal, glo = ep_index[use], sys_code[use], signal[use], glo[use]
    # renumber epochs over kept epochs
    kept = np.flatnonzero(keep_ep)
    new_index = np.full(len(t), -1, np.int64)
    new_index[kept] = np.arange(len(kept))
    epoch = new_index[ep_index]
    trk = m["trkStat"].astype(np.uint32)
    cp_std = (m["cpStdev"] & 0x0F).astype(np.float64)
    pr_valid, cp_valid = (trk & 1) == 1, (trk & 2) == 2
    # cpStdev 0x0F: "the value is invalid" (F9 HPG 1.32 Interface Description, UBX-RXM-RAWX): no phase
    cp_std_invalid = cp_valid & (cp_std == 15)
    cp_valid &= ~cp_std_invalid
    if cp_std_invalid.any():
        report.setdefault("doubted", {})["RXM-RAWX carrier phases dropped (cpStdev 15 = invalid)"] = int(
            cp_std_invalid.sum())
    glo_freq = np.where(glo, m["freqId"].astype(np.int64) - 7, 0)
    obs_t = t[ep_index]
    freq = carrier_frequencies_hz(sys_code, signal, glo_freq)
    groups["gnss/obs"] = make_group(
        "gnss/obs",
        {"source": "UBX RXM-RAWX", "adr_sign": "adr = -cpMes (NovAtel ADR convention)"},
        epoch=epoch, t=obs_t, system=sys_code, prn=m["svId"], glo_freq=glo_freq, signal=signal, freq_hz=freq,
        psr=np.where(pr_valid, m["prMes"], np.nan),
        psr_std=0.01 * 2.0 ** (m["prStdev"] & 0x0F).astype(np.float64),
        doppler=m["doMes"].astype(np.float64),
        adr=np.where(cp_valid, -m["cpMes"], np.nan),
        adr_std=np.where(cp_std_invalid, np.nan, 0.004 * cp_std),
        cn0=m["cno"], locktime=m["locktime"] / 1000.0, status=trk,
        phase_lock=cp_valid, code_lock=pr_valid, parity_known=(trk & 4) == 4, half_cycle_added=(trk & 8) == 8,
    )  # fmt: skip
    cnt = np.bincount(epoch, minlength=len(kept)) if len(epoch) else np.zeros(len(kept), np.int64)
    groups["gnss/epochs"] = make_group("gnss/epochs", {}, t=t[kept], offset=np.concatenate(([0], np.cumsum(cnt)[:-1]))
                                       if len(kept) else np.zeros(0), count=cnt)
    per_sig: dict[str, int] = {}
    if len(m):
        pairs, n = np.unique(np.rec.fromarrays([sys_code, signal]), return_counts=True)
        per_sig = {f"{SYSTEM_NAMES[int(a)]} {b.decode()}": int(c) for (a, b), c in zip(pairs, n, strict=True)}
    report["observations"] = {"per_signal": per_sig, "skipped": obs_report}
    return off_all[keep_ep], t_all[keep_ep]


# ---------------------------------------------------------------------------------------------
# NAV-PVT / NAV-TIMELS


def _decode_timels(buf, starts, lens, counts: _Counts) -> int | None:
    name = "NAV-TIMELS"
    good = lens == 24
    counts.decoded(name, good.sum())
    counts.skip(name, "length", int((~good).sum()))
    leap = None
    for s in starts[good]:
        p = int(s) + 6
        if buf[p + 23] & 1:  # validCurrLs
            leap = int(np.int8(buf[p + 9]))
    return leap


def _utc_to_gps(rec: np.ndarray, leap: int | None) -> np.ndarray:
    """GPS time from the NAV-PVT UTC date/time fields (fallback when no RXM-RAWX week is known)."""
    days = (np.array([f"{y:04d}-{mo:02d}-{d:02d}" for y, mo, d in zip(rec["year"], rec["month"], rec["day"],
                                                                       strict=True)], dtype="datetime64[D]")
            - np.datetime64("1980-01-06", "D")).astype(np.float64)
    sod = rec["hour"] * 3600.0 + rec["min"] * 60.0 + rec["sec"] + rec["nano"] * 1e-9
    return days * 86400.0 + sod + (navbits.DEFAULT_LEAP_S if leap is None else leap)


def _decode_pvt(buf, starts, lens, counts, groups, epoch_off, epoch_t, week_hint, leap):
    name = "NAV-PVT"
    if not len(starts):
        return np.zeros(0, np.int64), np.zeros(0)
    good = lens == 92
    counts.decoded(name, good.sum())
    counts.skip(name, "length (not the 92-byte protocol ≥ 15 layout)", int((~good).sum()))
    starts = starts[good]
    rec = _records(buf, starts + 6, _NAV_PVT)
    tow = rec["iTOW"] / 1000.0
    if len(epoch_t):
        t_ref = _stream_time(starts, epoch_off, epoch_t)
    elif week_hint is not None:
        t_ref = np.full(len(rec), week_hint * GPS_WEEK_S + 302400.0)
    else:
        t_ref = _utc_to_gps(rec, leap)
    t = tow + GPS_WEEK_S * np.round((t_ref - tow) / GPS_WEEK_S)
    fix_ok = (rec["flags"] & 1) == 1
    usable = rec["fixType"] > 0
    counts.skip(name, "no fix", int((~usable).sum()))
    keep = usable.copy()
    if np.any(keep):
        k2 = np.zeros(len(rec), bool)
        idx = np.flatnonzero(keep)
        k2[idx[monotonic_mask(t[idx])[0]]] = True
        counts.skip(name, "duplicate or backwards time", int(keep.sum() - k2.sum()))
        keep = k2
    r, tt = rec[keep], t[keep]
    if len(r):
        sol_type = r["fixType"].astype(np.int64) + 10 * ((r["flags"] >> 6) & 3)
        status = np.where(fix_ok[keep], 0, 1)
        h_sig = r["hAcc"] / 1000.0 / math.sqrt(2.0)
        groups["gnss/pos"] = make_group(
            "gnss/pos",
            {"source": "UBX NAV-PVT", "sol_type": "fixType + 10*carrSoln (3 = 3D, 13 = RTK float, 23 = RTK fixed)",
             "sigma": "east = north = hAcc/sqrt(2), up = vAcc"},
            t=tt, lat=r["lat"] * 1e-7 * DEG, lon=r["lon"] * 1e-7 * DEG, h=r["height"] / 1000.0,
            sigma_enu=np.column_stack((h_sig, h_sig, r["vAcc"] / 1000.0)), nsats=r["numSV"],
            sol_type=sol_type, sol_status=status,
        )  # fmt: skip
        s_sig = r["sAcc"] / 1000.0 / math.sqrt(3.0)
        groups["gnss/vel"] = make_group(
            "gnss/vel", {"source": "UBX NAV-PVT", "sigma": "sAcc/sqrt(3) per axis"},
            t=tt, v_enu=np.column_stack((r["velE"], r["velN"], -r["velD"].astype(np.float64))) / 1000.0,
            sigma_v_enu=np.column_stack((s_sig, s_sig, s_sig)), latency=np.zeros(len(r)),
            sol_type=sol_type, sol_status=status,
        )  # fmt: skip
    return starts[keep], tt


# ---------------------------------------------------------------------------------------------
# RXM-SFRBX


def _words_u32(buf: np.ndarray, starts: np.ndarray, nwords: int) -> np.ndarray:
    """(N, nwords) uint32 navigation words of SFRBX frames (payload offset 8)."""
    return _gather(buf, starts + 6 + 8, np.full(len(starts), 4 * nwords)).view("<u4").reshape(-1, nwords)


def _decode_sfrbx(buf, starts, lens, counts, report, groups, epoch_off, epoch_t, leap):
    name = "RXM-SFRBX"
    if not len(starts):
        return
    nav = navbits.NavAssembler(leap_s=leap)
    p = starts + 6
    gnss, sv, sig, freq, nw = (buf[p + i].astype(np.int64) for i in range(5))
    good = lens == 8 + 4 * nw
    counts.decoded(name, good.sum())
    counts.skip(name, "length does not match numWords", int((~good).sum()))
    t_ref = _stream_time(starts, epoch_off, epoch_t)
    if not len(epoch_t):
        counts.skip(name, "no GNSS time in the log (no RXM-RAWX or NAV-PVT)", int(good.sum()))
        return
    handled = np.zeros(len(starts), bool)

    def select(gid, sigs, nwords):
        sel = good & (gnss == gid) & np.isin(sig, sigs) & (nw == nwords)
        handled[sel] = True
        return np.flatnonzero(sel)

    # GPS / QZSS LNAV (L1 C/A): 10 words, 30 bits each in bits 29..0
    for gid, sysname in ((0, "GPS"), (5, "QZSS")):
        idx = select(gid, [0], 10)
        if len(idx):
            ok, data = navbits.lnav_parity(_words_u32(buf, starts[idx], 10))
            for j, i in enumerate(idx.tolist()):
                nav.lnav(sysname, int(sv[i]), ok[j], data[j], float(t_ref[i]))
    # Galileo I/NAV on E1-B: 8 words, even part words 0-3, odd part words 4-7 (120 of 128 bits each)
    idx = select(2, [1], 8)
    if len(idx):
        w = _words_u32(buf, starts[idx], 8).astype(object)
        for j, i in enumerate(idx.tolist()):
            even = (int(w[j, 0]) << 88 | int(w[j, 1]) << 56 | int(w[j, 2]) << 24 | int(w[j, 3]) >> 8)
            odd = (int(w[j, 4]) << 88 | int(w[j, 5]) << 56 | int(w[j, 6]) << 24 | int(w[j, 7]) >> 8)
            nav.inav(int(sv[i]), even, odd, float(t_ref[i]))
    # BeiDou D1/D2 on B1I, B2I, B3I: 10 words, 30 bits each
    idx = select(3, [0, 1, 2, 3, 4, 10], 10)
    if len(idx):
        w = _words_u32(buf, starts[idx], 10)
        ok = navbits.bds_word_parity(w)
        for j, i in enumerate(idx.tolist()):
            nav.beidou(int(sv[i]), w[j], ok[j], float(t_ref[i]))
    # GLONASS L1/L2 OF strings: 4 words, string bits 85..1 MSB first in words 0-2 (+ 11 bits of word 2)
    idx = select(6, [0, 2], 4)
    if len(idx):
        w = _words_u32(buf, starts[idx], 4)
        for j, i in enumerate(idx.tolist()):
            slot = int(sv[i])
            if slot == 255:
                counts.skip(name, "GLONASS unknown slot", 1)
                continue
            bits96 = int(w[j, 0]) << 64 | int(w[j, 1]) << 32 | int(w[j, 2])
            nav.glonass_string(slot, int(freq[i]) - 7, bits96 >> 11, int(w[j, 3]) >> 16, float(t_ref[i]))
    rest = good & ~handled
    for gid, sid, n in sorted(set(zip(gnss[rest].tolist(), sig[rest].tolist(), nw[rest].tolist(), strict=True))):
        sel = rest & (gnss == gid) & (sig == sid) & (nw == n)
        label = SIGNALS.get((gid, sid), f"sigId {sid}")
        counts.skip(name, f"{_GNSS_NAMES.get(gid, gid)} {label} navigation message not decoded", int(sel.sum()))
    report["navigation"] = nav.report()
    if nav.ephemeris:
        cols = {k: np.asarray([r.get(k, np.nan) for r in nav.ephemeris]) for k in nav.ephemeris[0]}
        groups["gnss/ephemeris"] = make_group("gnss/ephemeris", {"source": "UBX RXM-SFRBX"}, **cols)
    if nav.glonass:
        cols = {k: np.asarray([r[k] for r in nav.glonass]) for k in nav.glonass[0]}
        groups["gnss/glonass_ephemeris"] = make_group(
            "gnss/glonass_ephemeris",
            {"source": "UBX RXM-SFRBX", "leap_seconds": nav.leap_s if nav.leap_s is not None
             else navbits.DEFAULT_LEAP_S}, **cols)
    gps_iono = [x for x in nav.iono if x[0] == "GPS"]
    if gps_iono:
        _, t, iono = gps_iono[-1]
        groups["gnss/iono"] = Group("gnss/iono", {}, {"alpha": iono["alpha"], "beta": iono["beta"], "t": t,
                                                      "source": "UBX RXM-SFRBX GPS LNAV subframe 4 page 18"})


# ---------------------------------------------------------------------------------------------
# ESF-RAW / ESF-MEAS


def _sign24(x: np.ndarray) -> np.ndarray:
    v = (x & 0xFFFFFF).astype(np.int64)
    return v - ((v & 0x800000) << 1)


def _unwrap(tags: np.ndarray) -> np.ndarray:
    tags = tags.astype(np.int64)
    if not len(tags):
        return tags
    mod = 1 << 24 if tags.max() < (1 << 24) else 1 << 32
    step = np.diff(tags)
    wraps = np.concatenate(([0], np.cumsum(step < -(mod // 2))))
    return tags + wraps * mod


def _decode_esf(buf, frames, counts, report, groups, epoch_off, epoch_t):
    raw = frames.get("ESF-RAW")
    meas = frames.get("ESF-MEAS")
    items = []  # (tag, type, value, message offset)
    source = None
    if raw is not None:
        starts, lens = raw
        good = (lens >= 4) & ((lens - 4) % 8 == 0)
        counts.decoded("ESF-RAW", good.sum())
        counts.skip("ESF-RAW", "length", int((~good).sum()))
        s, ln = starts[good], lens[good]
        n = (ln - 4) // 8
        pairs = _gather(buf, s + 10, ln - 4).view("<u4").reshape(-1, 2)
        items = (pairs[:, 1], pairs[:, 0] >> 24 & 0x3F, _sign24(pairs[:, 0]), np.repeat(s, n))
        source = "ESF-RAW"
        if meas is not None:
            counts.decoded("ESF-MEAS", len(meas[0]))
            counts.skip("ESF-MEAS", "ESF-RAW used", len(meas[0]))
    elif meas is not None:
        starts, lens = meas
        counts.decoded("ESF-MEAS", len(starts))
        p = starts + 6
        flags = buf[p + 4].astype(np.int64) | (buf[p + 5].astype(np.int64) << 8)
        nmeas = (flags >> 11) & 0x1F
        calib = (flags >> 3) & 1
        good = lens == 8 + 4 * nmeas + 4 * calib
        counts.skip("ESF-MEAS", "length", int((~good).sum()))
        s, nm = starts[good], nmeas[good]
        ttag = _gather(buf, s + 6, np.full(len(s), 4)).view("<u4")
        data = _gather(buf, s + 14, 4 * nm).view("<u4")
        items = (np.repeat(ttag, nm), data >> 24 & 0x3F, _sign24(data), np.repeat(s, nm))
        source = "ESF-MEAS"
    if source is None or not len(items[0]):
        return
    tag, dtype_, value, off = items
    report["esf"] = _assemble_imu(tag, dtype_, value, off, epoch_off, epoch_t, source, groups, counts)


def _assemble_imu(tag, dtype_, value, off, epoch_off, epoch_t, source, groups, counts) -> dict:
    """Samples (one per sensor time tag with all six gyro/accel axes) → ``imu`` increments.

    Time: the sensor time tags (unwrapped at 2^24 or 2^32) are mapped to GPS time by a straight
    line ``t = a + b·tag`` fitted to (smallest tag of the messages following each GNSS epoch in the
    stream, that epoch's GPS time); b is snapped to 1 ms or 1 µs per tick when within 1 %. The
    absolute time is an estimate (error up to about one GNSS epoch interval plus the output
    latency; the sample spacing is exact up to the tick); the fit is in the report (``esf``).
    Increments are trapezoids of the rates between consecutive samples (as ``decode/text.py``
    does), in the u-blox sensor frame.
    """
    info: dict = {"source": source}
    if not len(epoch_t):
        counts.skip(source, "no GNSS time in the log to align the sensor time tags", 0)
        info["error"] = "no GNSS epochs: sensor time tags not aligned, imu not written"
        return info
    ut = _unwrap(tag)
    types = np.asarray(dtype_)
    axis_g = np.full(len(types), -1)
    axis_a = np.full(len(types), -1)
    for t_, k in _GYRO.items():
        axis_g[types == t_] = k
    for t_, k in _ACCEL.items():
        axis_a[types == t_] = k
    uniq, inv = np.unique(ut, return_inverse=True)
    gyro = np.full((len(uniq), 3), np.nan)
    acc = np.full((len(uniq), 3), np.nan)
    temp = np.full(len(uniq), np.nan)
    sel = axis_g >= 0
    gyro[inv[sel], axis_g[sel]] = value[sel] * GYRO_SCALE
    sel = axis_a >= 0
    acc[inv[sel], axis_a[sel]] = value[sel] * ACCEL_SCALE
    sel = types == _GYRO_TEMP
    temp[inv[sel]] = value[sel] * 1e-2
    complete = np.all(np.isfinite(gyro), axis=1) & np.all(np.isfinite(acc), axis=1)
    info["samples"] = int(len(uniq))
    info["incomplete_samples"] = int((~complete).sum())
    # message-level fit of tag → GPS time: the first message after each GNSS epoch
    first_item = np.unique(off, return_index=True)[1]
    m_tag, m_off = ut[first_item].astype(np.float64), off[first_item]
    t_stream = _stream_time(m_off, epoch_off, epoch_t)
    after = m_off > epoch_off[0]
    x, y = m_tag[after], t_stream[after]
    if len(x):
        order = np.argsort(y, kind="stable")
        xs, ys = x[order], y[order]
        runs = np.flatnonzero(np.r_[True, ys[1:] != ys[:-1]])
        x_u, y_u = np.minimum.reduceat(xs, runs), ys[runs]
    else:
        x_u, y_u = m_tag[:1], t_stream[:1]
    b = float(np.polyfit(x_u - x_u[0], y_u, 1)[0]) if len(x_u) >= 3 and np.ptp(x_u) > 0 else 1e-3
    for nominal in (1e-3, 1e-6):
        if abs(b / nominal - 1.0) < 0.01:
            b = nominal  # snap to a nominal tick (sensor time tags in ms or µs)
    a = float(np.median(y_u - b * x_u))
    info.update(tick_s=b, offset_s=a, alignment="linear fit: first message after each GNSS epoch ≈ that epoch")
    t = a + b * uniq.astype(np.float64)
    t, gyro, acc, temp = t[complete], gyro[complete], acc[complete], temp[complete]
    keep, _ = monotonic_mask(t)
    t, gyro, acc, temp = t[keep], gyro[keep], acc[keep], temp[keep]
    if len(t) < 2:
        info["error"] = "fewer than two complete samples"
        return info
    dt = np.diff(t)[:, None]
    attrs = {"sensor": "u-blox ESF IMU", "rate_hz": 1.0 / float(np.median(dt)), "source": f"UBX {source}",
             "axes": "u-blox sensor frame (data types x/y/z, no remapping)",
             "time_alignment": "sensor time tag -> GPS by linear fit to the GNSS epochs (approximate)",
             "units_note": "gyro 2^-12 deg/s, accel 2^-10 m/s^2; increments = trapezoid of rates over dt"}
    cols = {"t": t[1:], "dtheta": 0.5 * (gyro[1:] + gyro[:-1]) * dt, "dvel": 0.5 * (acc[1:] + acc[:-1]) * dt}
    if np.all(np.isfinite(temp)):
        cols["temperature"] = temp[1:]
    groups["imu"] = make_group("imu", attrs, **cols)
    return info
