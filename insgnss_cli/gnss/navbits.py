"""Broadcast navigation messages from raw words: checks and decoding into ephemeris rows.

Input is the bit content as receivers deliver it (e.g. u-blox UBX-RXM-SFRBX), one page,
subframe or string at a time; output rows use the column names of ``schema.GROUPS``
(``gnss/ephemeris``, ``gnss/glonass_ephemeris``) in SI units. Times are GPS seconds since the GPS
epoch (``t_oe``/``t_oc``/``t_b``); ``toe``/``toc`` stay in the system's own seconds of week.

* GPS / QZSS LNAV (IS-GPS-200 §20.3.2, parity §20.3.5.2 Table 20-XIV; IS-QZSS-PNT): ten 30-bit
  words per subframe, parity checked per word, subframes 1–3 decoded by
  :func:`insgnss_cli.gnss.subframes.decode_lnav`, subframe 4 page 18 → Klobuchar α/β and Δt_LS.
* Galileo I/NAV on E1-B (Galileo OS SIS ICD §4.3.2, §4.3.5): even + odd page parts, CRC-24Q
  over the 196 page bits, word types 1–5 → Keplerian ephemeris, clock, BGDs, health; GST week
  + 1024 = GPS week, GST seconds = GPS seconds.
* BeiDou D1 (MEO/IGSO) and D2 (GEO) (BDS-SIS-ICD-B1I 3.0 §5.1.3 BCH(15,11,1), §5.2 D1
  subframes 1–3, §5.3 D2 subframe 1 pages 1–10): BDT = GPST − 14 s, BDT week + 1356 = GPS week.
* GLONASS L1/L2 OF strings 1–5 (ICD GLONASS 5.1 §4.4, Hamming code §4.7): state vector at t_b
  (Moscow time, 15-min index) → GPS time with N_T/N_4 (or a reference time) and leap seconds.

Bit fields are read with 0-based positions from the first transmitted bit of the page, subframe
or string ("ICD bit n" = position n − 1), most significant bit first.
"""

from __future__ import annotations

import datetime as _dt
import math
import re
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from insgnss_cli import GPS_WEEK_S
from insgnss_cli.gnss.subframes import URA_NOMINAL_M, _field, decode_lnav
from insgnss_cli.schema import NAV_SOURCES, SYSTEMS

SC = 3.1415926535898  # semicircle → rad (value of π in the GPS/Galileo/BeiDou ICDs)
BDT_MINUS_GPST_S = -14.0  # BDS-SIS-ICD §4.2: BDT = GPST − 14 s
BDT_WEEK_OFFSET = 1356  # BDT week 0 starts at GPS week 1356 (2006-01-01)
GST_WEEK_OFFSET = 1024  # Galileo OS SIS ICD §5.1.2: GST week 0 = GPS week 1024
DEFAULT_LEAP_S = 18  # GPS − UTC since 2017-01-01 (used when the log gives no leap seconds)
BEIDOU_GEO_PRNS = frozenset((1, 2, 3, 4, 5, 59, 60, 61, 62, 63))


def _bits(value: int, total: int, pos: int, n: int, signed: bool = False) -> int:
    """Bits ``pos .. pos+n-1`` (0 = MSB of a ``total``-bit integer), two's complement if signed."""
    v = (value >> (total - pos - n)) & ((1 << n) - 1)
    if signed and v >> (n - 1):
        v -= 1 << n
    return v


def _join(value: int, total: int, parts: tuple[tuple[int, int], ...], signed: bool = False) -> int:
    """A field split over several places (MSB part first)."""
    v, n = 0, 0
    for pos, k in parts:
        v = (v << k) | _bits(value, total, pos, k)
        n += k
    if signed and v >> (n - 1):
        v -= 1 << n
    return v


def _sign_mag(value: int, total: int, pos: int, n: int) -> int:
    """GLONASS sign-magnitude field (ICD GLONASS §4.4: the MSB is the sign, 1 = negative)."""
    mag = _bits(value, total, pos + 1, n - 1)
    return -mag if _bits(value, total, pos, 1) else mag


def _near(sow: float, t_ref: float, week_offset_s: float = 0.0) -> float:
    """GPS time of a seconds-of-week value (plus a fixed system offset) nearest ``t_ref``."""
    t = sow + week_offset_s
    return t + GPS_WEEK_S * round((t_ref - t) / GPS_WEEK_S)


def _parity_fold(x: np.ndarray) -> np.ndarray:
    x = x ^ (x >> 16)
    x = x ^ (x >> 8)
    x = x ^ (x >> 4)
    x = x ^ (x >> 2)
    x = x ^ (x >> 1)
    return x & 1


# ---------------------------------------------------------------------------------------------
# GPS / QZSS LNAV

# IS-GPS-200 Table 20-XIV: source data bits d1..d24 entering each parity bit D25..D30, and
# whether D29* (0) or D30* (1) of the previous word enters it.
_LNAV_PARITY = (
    (0, (1, 2, 3, 5, 6, 10, 11, 12, 13, 14, 17, 18, 20, 23)),
    (1, (2, 3, 4, 6, 7, 11, 12, 13, 14, 15, 18, 19, 21, 24)),
    (0, (1, 3, 4, 5, 7, 8, 12, 13, 14, 15, 16, 19, 20, 22)),
    (1, (2, 4, 5, 6, 8, 9, 13, 14, 15, 16, 17, 20, 21, 23)),
    (1, (1, 3, 5, 6, 7, 9, 10, 14, 15, 16, 17, 18, 21, 22, 24)),
    (0, (3, 5, 6, 8, 9, 10, 11, 13, 15, 19, 22, 23, 24)),
)
_LNAV_MASKS = tuple((prev, sum(1 << (24 - d) for d in ds)) for prev, ds in _LNAV_PARITY)


def lnav_parity(words: np.ndarray, receiver_complemented: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Parity check of LNAV subframes (IS-GPS-200 §20.3.5.2, Table 20-XIV).

    ``words``: (N, 10) integers, each a 30-bit word in bits 29..0. The word before word 1 is
    word 10 of the previous subframe, whose D29/D30 are 0 by design (§20.3.5.2, t bits).

    ``receiver_complemented`` (u-blox RXM-SFRBX): the receiver has already complemented the
    *whole* 30-bit word (data and parity bits) when D30* of the transmitted previous word was 1,
    so the data bits are the source bits d1..d24 and the transmitted word is rebuilt word by word
    to recover D29*/D30*. Otherwise the words are as transmitted (D1..D30). Returns ``(ok, data)``:
    per-word parity result (N, 10) and the 24 source data bits per word, (N, 10) uint32.
    """
    w = np.asarray(words, dtype=np.uint64).reshape(-1, 10) & 0x3FFFFFFF
    ok = np.ones(w.shape, dtype=bool)
    data = np.empty(w.shape, dtype=np.uint64)
    d29p = np.zeros(len(w), dtype=np.uint64)
    d30p = np.zeros(len(w), dtype=np.uint64)
    for j in range(10):
        x = w[:, j]
        if receiver_complemented:
            d = (x >> 6) & 0xFFFFFF
            tx = x ^ (d30p * 0x3FFFFFFF)  # the word as transmitted
        else:
            tx = x
            d = ((x >> 6) & 0xFFFFFF) ^ (d30p * 0xFFFFFF)
        for k, (which, mask) in enumerate(_LNAV_MASKS):
            p = _parity_fold(d & mask) ^ (d30p if which else d29p)
            ok[:, j] &= p == ((tx >> (5 - k)) & 1)
        data[:, j] = d
        d29p, d30p = (tx >> 1) & 1, tx & 1
    return ok, data.astype(np.uint32)


def lnav_subframe_bytes(data24: np.ndarray) -> bytes:
    """Ten 24-bit source data words → the 30-byte parity-free subframe of ``gnss.subframes``."""
    return b"".join(int(d).to_bytes(3, "big") for d in data24)


def decode_lnav_iono(sf4: bytes) -> dict | None:
    """Klobuchar α/β and Δt_LS from subframe 4 page 18 (SV ID 56; IS-GPS-200 §20.3.3.5.1.6-7,
    Figure 20-1 sheet 8), or None for another page."""
    if _field(sf4, 63, 6) != 56:
        return None
    a = [_field(sf4, b, 8, signed=True) for b in (69, 77, 91, 99)]
    b = [_field(sf4, b, 8, signed=True) for b in (107, 121, 129, 137)]
    return {
        "alpha": [a[0] * 2.0**-30, a[1] * 2.0**-27, a[2] * 2.0**-24, a[3] * 2.0**-24],
        "beta": [b[0] * 2.0**11, b[1] * 2.0**14, b[2] * 2.0**16, b[3] * 2.0**16],
        "leap_s": _field(sf4, 241, 8, signed=True),
    }


# ---------------------------------------------------------------------------------------------
# Galileo I/NAV

_CRC24Q_POLY = 0x1864CFB


def _crc24q_table() -> list[int]:
    table = []
    for i in range(256):
        c = i << 16
        for _ in range(8):
            c <<= 1
            if c & 0x1000000:
                c ^= _CRC24Q_POLY
        table.append(c & 0xFFFFFF)
    return table


_CRC24Q = _crc24q_table()


def crc24q(data: bytes) -> int:
    """CRC-24Q (Galileo OS SIS ICD §4.3.3, also RTCM 3 / SBAS), MSB first, initial value 0."""
    crc = 0
    for b in data:
        crc = ((crc << 8) & 0xFFFFFF) ^ _CRC24Q[(crc >> 16) ^ b]
    return crc


def inav_page(even: int, odd: int) -> tuple[int | None, str]:
    """One E1-B I/NAV nominal page from its even and odd parts (120 bits each, as integers).

    Galileo OS SIS ICD Table 38/39: even part = even/odd (0), page type, data k (112 bits), tail;
    odd part = even/odd (1), page type, data j (16 bits), reserved/OSNMA (40), SAR (22),
    spare (2), CRC (24), SSP (8), tail (6). The CRC covers the even part's first 114 bits and
    the odd part's first 82 bits. Returns ``(word, "")`` with the 128-bit data word (word type in
    its first 6 bits), or ``(None, reason)``.
    """
    if _bits(even, 120, 0, 1) != 0 or _bits(odd, 120, 0, 1) != 1:
        return None, "even/odd page order"
    if _bits(even, 120, 1, 1) or _bits(odd, 120, 1, 1):
        return None, "alert page"
    covered = (_bits(even, 120, 0, 114) << 82) | _bits(odd, 120, 0, 82)  # 196 bits
    if crc24q(covered.to_bytes(25, "big")) != _bits(odd, 120, 82, 24):  # 4 leading zero bits pad
        return None, "CRC-24Q"
    return (_bits(even, 120, 2, 112) << 16) | _bits(odd, 120, 2, 16), ""


def _sisa_m(index: int) -> float:
    """Galileo SISA index → metres (Galileo OS SIS ICD §5.1.12, Table 89); 255 = NAPA → NaN."""
    if index < 50:
        return index * 0.01
    if index < 75:
        return 0.5 + (index - 50) * 0.02
    if index < 100:
        return 1.0 + (index - 75) * 0.04
    if index < 126:
        return 2.0 + (index - 100) * 0.16
    return math.nan


def decode_inav(words: dict[int, int], prn: int, t_ref: float) -> dict:
    """A ``gnss/ephemeris`` row from I/NAV word types 1–5 (128-bit integers keyed by type).

    Galileo OS SIS ICD §4.3.5 Tables 40–43. ``t_ref`` (GPS s, e.g. the receiver time of the
    page) places t_oe/t_oc within half a week. Raises ValueError when the IODnav of words 1–4
    differ (a data-set change between the words).
    """
    w1, w2, w3, w4, w5 = (words[k] for k in (1, 2, 3, 4, 5))
    iod = [_bits(w, 128, 6, 10) for w in (w1, w2, w3, w4)]
    if len(set(iod)) != 1:
        raise ValueError(f"E{prn:02d}: IODnav mismatch {iod}")
    svid = _bits(w4, 128, 16, 6)
    if svid != prn:
        raise ValueError(f"E{prn:02d}: word 4 SVID {svid}")
    toe = _bits(w1, 128, 16, 14) * 60.0
    toc = _bits(w4, 128, 54, 14) * 60.0
    # word type 5 (ICD Table 44): type 6, ai0 11, ai1 11, ai2 14, region flags 5, BGD(E1,E5a) 10 (bit 47),
    # BGD(E1,E5b) 10 (57), E5b HS 2 (67), E1-B HS 2 (69), E5b DVS 1 (71), E1-B DVS 1 (72), WN 12 (73), TOW 20
    e5b_hs, e1b_hs = _bits(w5, 128, 67, 2), _bits(w5, 128, 69, 2)
    e5b_dvs, e1b_dvs = _bits(w5, 128, 71, 1), _bits(w5, 128, 72, 1)
    t_oe = _near(toe, t_ref)
    row = {
        "system": SYSTEMS["GALILEO"], "prn": prn,
        "toe": toe, "toc": toc, "t_oe": t_oe, "t_oc": _near(toc, t_oe),
        "week": int(t_oe // GPS_WEEK_S),
        "m0": _bits(w1, 128, 30, 32, True) * 2.0**-31 * SC,
        "e": _bits(w1, 128, 62, 32) * 2.0**-33,
        "sqrt_a": _bits(w1, 128, 94, 32) * 2.0**-19,
        "omega0": _bits(w2, 128, 16, 32, True) * 2.0**-31 * SC,
        "i0": _bits(w2, 128, 48, 32, True) * 2.0**-31 * SC,
        "omega": _bits(w2, 128, 80, 32, True) * 2.0**-31 * SC,
        "idot": _bits(w2, 128, 112, 14, True) * 2.0**-43 * SC,
        "omega_dot": _bits(w3, 128, 16, 24, True) * 2.0**-43 * SC,
        "delta_n": _bits(w3, 128, 40, 16, True) * 2.0**-43 * SC,
        "cuc": _bits(w3, 128, 56, 16, True) * 2.0**-29,
        "cus": _bits(w3, 128, 72, 16, True) * 2.0**-29,
        "crc": _bits(w3, 128, 88, 16, True) * 2.0**-5,
        "crs": _bits(w3, 128, 104, 16, True) * 2.0**-5,
        "ura_m": _sisa_m(_bits(w3, 128, 120, 8)),
        "cic": _bits(w4, 128, 22, 16, True) * 2.0**-29,
        "cis": _bits(w4, 128, 38, 16, True) * 2.0**-29,
        "af0": _bits(w4, 128, 68, 31, True) * 2.0**-34,
        "af1": _bits(w4, 128, 99, 21, True) * 2.0**-46,
        "af2": _bits(w4, 128, 120, 6, True) * 2.0**-59,
        "tgd": _bits(w5, 128, 47, 10, True) * 2.0**-32,  # BGD(E1,E5a)
        "tgd2": _bits(w5, 128, 57, 10, True) * 2.0**-32,  # BGD(E1,E5b)
        # RINEX 3 Galileo health layout: E1B DVS (bit 0), E1B HS (1-2), E5b DVS (6), E5b HS (7-8)
        "health": e1b_dvs | (e1b_hs << 1) | (e5b_dvs << 6) | (e5b_hs << 7),
        "iode": iod[0], "iodc": iod[0],
        "fit_interval_h": 4.0,
        "nav_source": NAV_SOURCES["INAV"],
    }  # fmt: skip
    return row


# ---------------------------------------------------------------------------------------------
# BeiDou D1 / D2


def _bch15_syndrome_table() -> np.ndarray:
    """Remainder of every 15-bit word modulo g(x) = x^4 + x + 1 (BDS-SIS-ICD §5.1.3)."""
    v = np.arange(1 << 15, dtype=np.int64)
    r = v.copy()
    for bit in range(14, 3, -1):
        r = np.where((r >> bit) & 1, r ^ (0b10011 << (bit - 4)), r)
    return (r & 0xF).astype(np.uint8)


_BCH15 = _bch15_syndrome_table()


def bds_word_parity(words: np.ndarray) -> np.ndarray:
    """BCH(15,11,1) check of BeiDou D1/D2 words (de-interleaved, 30 bits in bits 29..0).

    Word 1: 15 unprotected bits (preamble, Rev), then 11 information + 4 parity bits.
    Words 2–10: two codewords, 11 + 11 information bits followed by 4 + 4 parity bits.
    Returns (N, 10) bools.
    """
    w = np.asarray(words, dtype=np.int64).reshape(-1, 10) & 0x3FFFFFFF
    ok = np.empty(w.shape, dtype=bool)
    first = w[:, 0] & 0x7FFF
    ok[:, 0] = _BCH15[first] == 0
    rest = w[:, 1:]
    cw1 = (((rest >> 19) & 0x7FF) << 4) | ((rest >> 4) & 0xF)
    cw2 = (((rest >> 8) & 0x7FF) << 4) | (rest & 0xF)
    ok[:, 1:] = (_BCH15[cw1] == 0) & (_BCH15[cw2] == 0)
    return ok


def bds_frame_int(words) -> int:
    """Ten 30-bit words → one 300-bit integer (parity bits kept, ICD bit positions)."""
    v = 0
    for x in words:
        v = (v << 30) | (int(x) & 0x3FFFFFFF)
    return v


def bds_subframe_id(words) -> int:
    return (int(words[0]) >> 12) & 0x7  # FraID, ICD bits 16-18


def bds_d2_page(words) -> int:
    return (int(words[1]) >> 14) & 0xF  # Pnum, ICD bits 43-46 (D2 subframe 1)


def _bds_ura(index: int) -> float:
    return URA_NOMINAL_M[index] if index < 15 else math.nan


def _bds_times(row: dict, week_bdt: int, sow_bdt: float, toe: float, toc: float, t_ref: float) -> None:
    """t_oe/t_oc in GPS seconds: BDT + 14 s, BDT week + 1356, week nearest the transmit time."""
    t_tx = (week_bdt + BDT_WEEK_OFFSET) * GPS_WEEK_S + sow_bdt - BDT_MINUS_GPST_S
    t_tx += 8192 * GPS_WEEK_S * round((t_ref - t_tx) / (8192 * GPS_WEEK_S))  # 13-bit week rollover
    t_oe = _near(toe - BDT_MINUS_GPST_S, t_tx)
    row.update(toe=toe, toc=toc, t_oe=t_oe, t_oc=_near(toc - BDT_MINUS_GPST_S, t_oe), week=int(t_oe // GPS_WEEK_S))


def decode_bds_d1(sf: dict[int, int], prn: int, t_ref: float) -> dict:
    """``gnss/ephemeris`` row from D1 subframes 1–3 (300-bit integers keyed by FraID).

    BDS-SIS-ICD-B1I 3.0 §5.2.4 (Figures 5-5 to 5-7). Raises ValueError on inconsistent SOW,
    toe ≠ toc, or subframe IDs.
    """
    s1, s2, s3 = sf[1], sf[2], sf[3]
    b = lambda s, *parts, signed=False: _join(s, 300, parts, signed)  # noqa: E731
    sow = [b(s, (18, 8), (30, 12)) for s in (s1, s2, s3)]
    if sow[1] != sow[0] + 6 or sow[2] != sow[1] + 6:
        raise ValueError(f"C{prn:02d}: D1 SOW sequence {sow}")
    toc = b(s1, (73, 9), (90, 8)) * 8.0
    toe = ((b(s2, (290, 2)) << 15) | b(s3, (42, 10), (60, 5))) * 8.0
    if toc != toe:
        raise ValueError(f"C{prn:02d}: D1 toe {toe} != toc {toc}")
    row = {
        "system": SYSTEMS["BEIDOU"], "prn": prn,
        "health": b(s1, (42, 1)), "iodc": b(s1, (43, 5)), "ura_m": _bds_ura(b(s1, (48, 4))),
        "tgd": b(s1, (98, 10), signed=True) * 1e-10,  # TGD1 (B1I)
        "tgd2": b(s1, (108, 4), (120, 6), signed=True) * 1e-10,  # TGD2 (B2I)
        "af2": b(s1, (214, 11), signed=True) * 2.0**-66,
        "af0": b(s1, (225, 7), (240, 17), signed=True) * 2.0**-33,
        "af1": b(s1, (257, 5), (270, 17), signed=True) * 2.0**-50,
        "iode": b(s1, (287, 5)),
        "delta_n": b(s2, (42, 10), (60, 6), signed=True) * 2.0**-43 * SC,
        "cuc": b(s2, (66, 16), (90, 2), signed=True) * 2.0**-31,
        "m0": b(s2, (92, 20), (120, 12), signed=True) * 2.0**-31 * SC,
        "e": b(s2, (132, 10), (150, 22)) * 2.0**-33,
        "cus": b(s2, (180, 18), signed=True) * 2.0**-31,
        "crc": b(s2, (198, 4), (210, 14), signed=True) * 2.0**-6,
        "crs": b(s2, (224, 8), (240, 10), signed=True) * 2.0**-6,
        "sqrt_a": b(s2, (250, 12), (270, 20)) * 2.0**-19,
        "i0": b(s3, (65, 17), (90, 15), signed=True) * 2.0**-31 * SC,
        "cic": b(s3, (105, 7), (120, 11), signed=True) * 2.0**-31,
        "omega_dot": b(s3, (131, 11), (150, 13), signed=True) * 2.0**-43 * SC,
        "cis": b(s3, (163, 9), (180, 9), signed=True) * 2.0**-31,
        "idot": b(s3, (189, 13), (210, 1), signed=True) * 2.0**-43 * SC,
        "omega0": b(s3, (211, 21), (240, 11), signed=True) * 2.0**-31 * SC,
        "omega": b(s3, (251, 11), (270, 21), signed=True) * 2.0**-31 * SC,
        "fit_interval_h": 2.0,
        "nav_source": NAV_SOURCES["D1"],
    }  # fmt: skip
    _bds_times(row, b(s1, (60, 13)), float(sow[0]), toe, toc, t_ref)
    return row


def decode_bds_d2(pages: dict[int, int], prn: int, t_ref: float) -> dict:
    """``gnss/ephemeris`` row from D2 subframe 1 pages 1 and 3–10 (GEO satellites).

    BDS-SIS-ICD-B1I 3.0 §5.3.3 (Figure 5-10; page 2 carries no ephemeris). Raises ValueError
    on an inconsistent SOW sequence or toe ≠ toc.
    """
    b = lambda s, *parts, signed=False: _join(s, 300, parts, signed)  # noqa: E731
    p = pages
    sow = {k: b(p[k], (18, 8), (30, 12)) for k in (1, 3, 4, 5, 6, 7, 8, 9, 10)}
    for k in (4, 5, 6, 7, 8, 9, 10):
        if sow[k] != sow[k - 1] + 3:
            raise ValueError(f"C{prn:02d}: D2 SOW sequence {sorted(sow.items())}")
    if sow[3] != sow[1] + 6:
        raise ValueError(f"C{prn:02d}: D2 SOW sequence {sorted(sow.items())}")
    toc = b(p[1], (77, 5), (90, 12)) * 8.0
    toe = b(p[7], (80, 2), (90, 15)) * 8.0
    if toc != toe:
        raise ValueError(f"C{prn:02d}: D2 toe {toe} != toc {toc}")

    def split(hi_page, hi_parts, lo_page, lo_parts, signed=True):
        """A field whose MSBs are on one page and LSBs on the next (signed by its MSB part)."""
        hi = _join(p[hi_page], 300, hi_parts, signed)
        return hi * (1 << sum(n for _, n in lo_parts)) + _join(p[lo_page], 300, lo_parts)

    row = {
        "system": SYSTEMS["BEIDOU"], "prn": prn,
        "health": b(p[1], (46, 1)), "iodc": b(p[1], (47, 5)), "ura_m": _bds_ura(b(p[1], (60, 4))),
        "tgd": b(p[1], (102, 10), signed=True) * 1e-10,
        "tgd2": b(p[1], (120, 10), signed=True) * 1e-10,
        "af0": b(p[3], (100, 12), (120, 12), signed=True) * 2.0**-33,
        "af1": split(3, ((132, 4),), 4, ((46, 6), (60, 12))) * 2.0**-50,
        "af2": b(p[4], (72, 10), (90, 1), signed=True) * 2.0**-66,
        "iode": b(p[4], (91, 5)),
        "delta_n": b(p[4], (96, 16), signed=True) * 2.0**-43 * SC,
        "cuc": split(4, ((120, 14),), 5, ((46, 4),)) * 2.0**-31,
        "m0": b(p[5], (50, 2), (60, 22), (90, 8), signed=True) * 2.0**-31 * SC,
        "cus": b(p[5], (98, 14), (120, 4), signed=True) * 2.0**-31,
        "e": split(5, ((124, 10),), 6, ((46, 6), (60, 16)), signed=False) * 2.0**-33,
        "sqrt_a": b(p[6], (76, 6), (90, 22), (120, 4)) * 2.0**-19,
        "cic": split(6, ((124, 10),), 7, ((46, 6), (60, 2))) * 2.0**-31,
        "cis": b(p[7], (62, 18), signed=True) * 2.0**-31,
        "i0": split(7, ((105, 7), (120, 14)), 8, ((46, 6), (60, 5))) * 2.0**-31 * SC,
        "crc": b(p[8], (65, 17), (90, 1), signed=True) * 2.0**-6,
        "crs": b(p[8], (91, 18), signed=True) * 2.0**-6,
        "omega_dot": split(8, ((109, 3), (120, 16)), 9, ((46, 5),)) * 2.0**-43 * SC,
        "omega0": b(p[9], (51, 1), (60, 22), (90, 9), signed=True) * 2.0**-31 * SC,
        "omega": split(9, ((99, 13), (120, 14)), 10, ((46, 5),)) * 2.0**-31 * SC,
        "idot": b(p[10], (51, 1), (60, 13), signed=True) * 2.0**-43 * SC,
        "fit_interval_h": 2.0,
        "nav_source": NAV_SOURCES["D2"],
    }  # fmt: skip
    _bds_times(row, b(p[1], (64, 13)), float(sow[1]), toe, toc, t_ref)
    return row


# ---------------------------------------------------------------------------------------------
# GLONASS


def _glonass_hamming_sets() -> tuple[list[int], int]:
    """Check-bit masks of the GLONASS string Hamming code (ICD GLONASS 5.1 §4.7).

    A string has bits 85 (idle, 0) … 9 (data) and 8 … 1 (check bits β1..β8). Data bits b9..b85
    sit, in order, at the non-power-of-two positions 3, 5, 6, 7, 9, … of a Hamming(84) code;
    β_k (k = 1..7) is the parity of the data bits whose position has bit k−1 set, β8 makes the
    parity of the whole string even. Masks are over an 85-bit integer whose LSB is bit 1.
    """
    positions = [p for p in range(3, 85) if p & (p - 1)]
    masks = [0] * 7
    for j, pos in enumerate(positions[:77]):
        bit = 9 + j  # string bit number
        for k in range(7):
            if pos >> k & 1:
                masks[k] |= 1 << (bit - 1)
    for k in range(7):
        masks[k] |= 1 << k  # β_{k+1} is string bit k+1
    return masks, (1 << 85) - 1


_GLO_MASKS, _GLO_ALL = _glonass_hamming_sets()


def glonass_string_ok(s: int) -> bool:
    """Hamming check of one GLONASS string (85-bit integer, LSB = string bit 1). Strings with
    any detected error are rejected (no single-bit correction: strings repeat every 30 s)."""
    return all(bin(s & m).count("1") % 2 == 0 for m in _GLO_MASKS) and bin(s & _GLO_ALL).count("1") % 2 == 0


def glonass_string_number(s: int) -> int:
    return (s >> 80) & 0xF  # bits 84..81


def glonass_encode_check_bits(s: int) -> int:
    """Set the eight check bits of a string whose data bits 85..9 are filled (tests, simulation)."""
    s &= ~0xFF
    for k, m in enumerate(_GLO_MASKS):
        if bin(s & m).count("1") % 2:
            s |= 1 << k
    if bin(s).count("1") % 2:
        s |= 1 << 7
    return s


def _glo_field(s: int, first: int, n: int, sign_mag: bool = False) -> int:
    """Field occupying string bits ``first`` .. ``first − n + 1`` (ICD numbering, 85 = first sent)."""
    pos = 85 - first  # 0-based from the MSB of the 85-bit string
    return _sign_mag(s, 85, pos, n) if sign_mag else _bits(s, 85, pos, n)


_GPS_EPOCH = _dt.date(1980, 1, 6)
_GLO_EPOCH = _dt.date(1996, 1, 1)


def decode_glonass(strings: dict[int, int], freq_k: int, t_ref: float, leap_s: int | None) -> dict:
    """``gnss/glonass_ephemeris`` row from strings 1–4 (and 5 when present), ICD GLONASS 5.1 Table 4.5.

    t_b is a 15-minute index into the Moscow day (UTC + 3 h). The day is N_T of the four-year
    interval N_4 (string 5) when available, else the Moscow day nearest ``t_ref``; GPS time =
    UTC + ``leap_s`` (default 18 s). Position km·2^-11, velocity km/s·2^-20, acceleration
    km/s²·2^-30 → SI. Raises ValueError on a t_b mismatch-free but inconsistent set (string
    numbers, slot 0).
    """
    s1, s2, s3, s4 = (strings[k] for k in (1, 2, 3, 4))
    km = 1000.0
    r = [_glo_field(s, 35, 27, True) * 2.0**-11 * km for s in (s1, s2, s3)]
    v = [_glo_field(s, 64, 24, True) * 2.0**-20 * km for s in (s1, s2, s3)]
    a = [_glo_field(s, 40, 5, True) * 2.0**-30 * km for s in (s1, s2, s3)]
    t_b = _glo_field(s2, 76, 7) * 900.0
    gamma = _glo_field(s3, 79, 11, True) * 2.0**-40
    ln3 = _glo_field(s3, 65, 1)
    tau = _glo_field(s4, 80, 22, True) * 2.0**-30
    age = _glo_field(s4, 53, 5)
    n_t = _glo_field(s4, 26, 11)
    slot = _glo_field(s4, 15, 5)
    bn = _glo_field(s2, 80, 3)
    if slot == 0:
        raise ValueError("GLONASS string 4: slot number 0")
    leap = DEFAULT_LEAP_S if leap_s is None else leap_s
    msk_minus_gps = 3 * 3600.0 - leap  # t_MSK = t_GPS − leap + 3 h
    n4 = _glo_field(strings[5], 36, 5) if 5 in strings else 0
    if n4 and n_t:
        day = _GLO_EPOCH + _dt.timedelta(days=(n4 - 1) * 1461 + (n_t - 1))
        day_start_msk = (day - _GPS_EPOCH).days * 86400.0  # Moscow midnight on a GPS-aligned count
        t = day_start_msk + t_b - msk_minus_gps
    else:
        t_msk_ref = t_ref + msk_minus_gps
        day_start = math.floor(t_msk_ref / 86400.0) * 86400.0
        t = day_start + t_b
        t += 86400.0 * round((t_msk_ref - t) / 86400.0)
        t -= msk_minus_gps
    return {
        "prn": slot, "glo_freq": freq_k, "t_b": t, "r_e": r, "v_e": v, "a_e": a,
        "tau_n": tau, "gamma_n": gamma, "health": int(bn >> 2 | ln3), "age_d": age,
    }  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Stream assembler


def _reason(exc: Exception) -> str:
    """A count key from an error message: the text after the satellite name, without numbers."""
    text = str(exc).split(": ", 1)[-1]
    return re.sub(r"\s+", " ", re.sub(r"[-\d\[\]{}(),.:=!]+", " ", text)).strip() or "invalid"


@dataclass
class NavCounts:
    decoded: int = 0
    failed: int = 0
    reasons: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def fail(self, reason: str) -> None:
        self.failed += 1
        self.reasons[reason] += 1


@dataclass
class NavAssembler:
    """Collects pages/subframes/strings per satellite and emits rows when a set is complete.

    ``pages[system]`` counts pages that passed (``decoded``) or failed their check (``failed``,
    with reasons); ``sets`` counts complete sets that failed to decode.
    """

    ephemeris: list = field(default_factory=list)
    glonass: list = field(default_factory=list)
    iono: list = field(default_factory=list)
    leap_s: int | None = None
    pages: dict[str, NavCounts] = field(default_factory=lambda: defaultdict(NavCounts))
    sets: dict[str, NavCounts] = field(default_factory=lambda: defaultdict(NavCounts))
    _lnav: dict = field(default_factory=dict)
    _inav: dict = field(default_factory=dict)
    _d1: dict = field(default_factory=dict)
    _d2: dict = field(default_factory=dict)
    _glo: dict = field(default_factory=dict)
    _seen: set = field(default_factory=set)

    def _emit(self, row: dict) -> None:
        key = (row["system"], row["prn"], row["iode"], row["t_oe"])
        if key not in self._seen:
            self._seen.add(key)
            self.ephemeris.append(row)

    # GPS / QZSS ------------------------------------------------------------------------
    def lnav(self, system_name: str, prn: int, ok: np.ndarray, data24: np.ndarray, t_ref: float) -> None:
        """One LNAV subframe: per-word parity results and source data words."""
        counts = self.pages[system_name]
        if not ok.all():
            counts.fail(f"parity (word {int(np.argmin(ok)) + 1})")
            return
        if (int(data24[0]) >> 16) != 0x8B:
            counts.fail("preamble")
            return
        sf = lnav_subframe_bytes(data24)
        sid = (int(data24[1]) >> 2) & 7
        if not 1 <= sid <= 5:
            counts.fail(f"subframe ID {sid}")
            return
        counts.decoded += 1
        if sid == 4:
            iono = decode_lnav_iono(sf)
            if iono is not None:
                self.iono.append((system_name, t_ref, iono))
                self.leap_s = iono["leap_s"]
            return
        if sid == 5:
            return
        buf = self._lnav.setdefault((system_name, prn), {})
        if sid == 1:
            buf.clear()
        buf[sid] = sf
        if sid == 3 and 1 in buf and 2 in buf:
            week_ref = int(t_ref // GPS_WEEK_S)
            try:
                row = decode_lnav(buf[1], buf[2], buf[3], prn, week_ref)
            except ValueError as exc:
                self.sets[system_name].fail(_reason(exc))
                return
            row["system"] = SYSTEMS[system_name]
            row["tgd2"] = math.nan
            row["nav_source"] = NAV_SOURCES["LNAV"]
            self.sets[system_name].decoded += 1
            self._emit(row)

    # Galileo ---------------------------------------------------------------------------
    def inav(self, prn: int, even: int, odd: int, t_ref: float) -> None:
        counts = self.pages["GALILEO"]
        word, reason = inav_page(even, odd)
        if word is None:
            if reason == "alert page":
                counts.decoded += 1
            else:
                counts.fail(reason)
            return
        counts.decoded += 1
        wtype = word >> 122
        if not 1 <= wtype <= 5:
            return
        buf = self._inav.setdefault(prn, {})
        buf[wtype] = word
        if len(buf) == 5:
            iods = {_bits(buf[k], 128, 6, 10) for k in (1, 2, 3, 4)}
            if len(iods) != 1:
                return  # a data-set change in progress: wait for the remaining words
            try:
                row = decode_inav(buf, prn, t_ref)
            except ValueError as exc:
                self.sets["GALILEO"].fail(_reason(exc))
                buf.clear()
                return
            self.sets["GALILEO"].decoded += 1
            self._emit(row)
            del buf[1], buf[2], buf[3], buf[4]  # word 5 (clock-independent) is reused

    # BeiDou ----------------------------------------------------------------------------
    def beidou(self, prn: int, words, ok: np.ndarray, t_ref: float) -> None:
        counts = self.pages["BEIDOU"]
        if not ok.all():
            counts.fail(f"BCH (word {int(np.argmin(ok)) + 1})")
            return
        if (int(words[0]) >> 19) & 0x7FF != 0x712:
            counts.fail("preamble")
            return
        counts.decoded += 1
        sid = bds_subframe_id(words)
        frame = bds_frame_int(words)
        if prn in BEIDOU_GEO_PRNS:
            if sid != 1:
                return
            page = bds_d2_page(words)
            buf = self._d2.setdefault(prn, {})
            if page == 1:
                buf.clear()
            buf[page] = frame
            if page == 10 and all(k in buf for k in (1, 3, 4, 5, 6, 7, 8, 9)):
                self._finish(decode_bds_d2, buf, prn, t_ref)
                buf.clear()
            return
        if not 1 <= sid <= 3:
            return
        buf = self._d1.setdefault(prn, {})
        if sid == 1:
            buf.clear()
        buf[sid] = frame
        if sid == 3 and 1 in buf and 2 in buf:
            self._finish(decode_bds_d1, buf, prn, t_ref)
            buf.clear()

    def _finish(self, fn, buf, prn, t_ref) -> None:
        try:
            row = fn(buf, prn, t_ref)
        except ValueError as exc:
            self.sets["BEIDOU"].fail(_reason(exc))
            return
        self.sets["BEIDOU"].decoded += 1
        self._emit(row)

    # GLONASS ---------------------------------------------------------------------------
    def glonass_string(self, slot: int, freq_k: int, string: int, frame_id: int, t_ref: float) -> None:
        """One string (85-bit integer, LSB = string bit 1); ``frame_id`` changes with the frame
        (strings 1–4 of one frame form a set; string 5's N_4 is kept across frames)."""
        counts = self.pages["GLONASS"]
        if not glonass_string_ok(string):
            counts.fail("Hamming")
            return
        m = glonass_string_number(string)
        if not 1 <= m <= 15:
            counts.fail(f"string number {m}")
            return
        counts.decoded += 1
        if m > 5:
            return
        state = self._glo.setdefault(slot, {"frame": None, "strings": {}})
        if m == 5:
            state["n4"] = string
            return
        if state["frame"] != frame_id:
            state["frame"], state["strings"] = frame_id, {}
        state["strings"][m] = string
        s = state["strings"]
        if m != 4 or not all(k in s for k in (1, 2, 3)):
            return
        if _glo_field(s[1], 84, 4) != 1 or _glo_field(s[2], 84, 4) != 2:
            return
        full = {**s, 5: state["n4"]} if "n4" in state else dict(s)
        try:
            row = decode_glonass(full, freq_k, t_ref, self.leap_s)
        except ValueError as exc:
            self.sets["GLONASS"].fail(_reason(exc))
            return
        key = ("GLO", row["prn"], row["t_b"])
        if key not in self._seen:
            self._seen.add(key)
            self.sets["GLONASS"].decoded += 1
            self.glonass.append(row)

    def report(self) -> dict:
        return {
            "pages": {k: {"decoded": v.decoded, "failed": v.failed, "fail_reasons": dict(v.reasons)}
                      for k, v in sorted(self.pages.items())},
            "ephemeris_sets": {k: {"decoded": v.decoded, "failed": v.failed, "fail_reasons": dict(v.reasons)}
                               for k, v in sorted(self.sets.items())},
        }
