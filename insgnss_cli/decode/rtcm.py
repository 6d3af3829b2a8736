"""RTCM 3 streams (RTCM 10403.3) → trial observation groups: a base station's MSM4/MSM7 and 1005/1006.

Framing (preamble 0xD3, 10-bit length, CRC-24Q) is checked here, frame by frame, so damaged or
cut frames are counted and skipped; the payloads are parsed by ``pyrtcm`` (fields scaled to
their units, signal IDs mapped to RINEX codes, ``labelmsm=1``). Decoded:

* MSM4 / MSM7 of GPS (1074/1077), GLONASS (1084/1087), Galileo (1094/1097), BeiDou (1124/1127):
  pseudorange = c·(DF397 + DF398 + DF400|DF405) ms, phase range = c·(DF397 + DF398 + DF401|DF406) ms
  (10403.3 §3.5.16), adr = −phase range/λ cycles (the trial's sign: adr = −RINEX phase), Doppler
  = −(DF399 + DF404)/λ (MSM7 only), C/N0 DF403|DF408, lock time from DF402|DF407 (Tables
  3.5-74/75; a lock time that drops marks a cycle slip: phase_lock False), DF420 half-cycle
  ambiguity → parity_known False. Invalid-value codes (DF397 = 255, the most negative fine
  values) leave the observable NaN.
* Time: GPS and Galileo epochs are seconds of the GPS week (DF004, DF248), BeiDou DF427 BDT
  (+14 s), GLONASS DF416 day + DF034 time of day in UTC(SU) (−3 h + leap seconds). MSM carries
  no week: ``gps_week`` (``--gps-week`` or the rover's) places the first epoch; later epochs
  follow it across a week rollover.
* GLONASS FDMA carriers need the frequency number: MSM7's extended satellite info (k + 7), else
  the slot's 1020 ephemeris in the stream (DF040, k + 7); without either (MSM4 alone) the rows keep
  pseudorange and C/N0, and phase and Doppler stay NaN (counted).
* 1005/1006: the antenna reference point (ECEF, DF025-027) and 1006's antenna height → the
  report's ``station`` (``insgnss convert --base`` makes /base/position of it).

Other message types are counted by number and skipped (RTCM ephemerides are not decoded: give
a navigation file).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from insgnss_cli.decode.rinex import BDT_GPS_S
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.signals import carrier_frequency_hz
from insgnss_cli.paths import check_input_file
from insgnss_cli.schema import SYSTEMS, make_group

C_LIGHT = 299_792_458.0  # m/s (IS-GPS-200)
RANGE_PER_MS_M = C_LIGHT * 1e-3
WEEK_S = 604_800.0

# MSM message number → (system, MSM level)
MSM_MESSAGES = {1074: ("GPS", 4), 1077: ("GPS", 7), 1084: ("GLONASS", 4), 1087: ("GLONASS", 7),
                1094: ("GALILEO", 4), 1097: ("GALILEO", 7), 1124: ("BEIDOU", 4), 1127: ("BEIDOU", 7)}
STATION_MESSAGES = (1005, 1006)
GLONASS_EPHEMERIS = 1020  # only its frequency channel number (DF040) is read

# invalid-value codes (10403.3 DF notes) after pyrtcm's scaling: the most negative value of the field
_INVALID = {"DF397": 255, "DF400": -(2**14) * 2.0**-24, "DF401": -(2**21) * 2.0**-29, "DF405": -(2**19) * 2.0**-29,
            "DF406": -(2**23) * 2.0**-31, "DF399": -8192, "DF404": -(2**14) * 1e-4}  # fmt: skip


def lock_time_s(indicator: np.ndarray, msm7: bool) -> np.ndarray:
    """Minimum lock time (s) of DF402 (MSM4, Table 3.5-74) or DF407 (MSM7, Table 3.5-75) indicators."""
    i = np.asarray(indicator, dtype=np.int64)
    if not msm7:
        return np.where(i == 0, 0.0, 2.0 ** (i + 4) * 1e-3)  # 0, 32 ms, 64 ms, … 2^19 ms
    # DF407: i ms below 64, then segments of 32 values whose step doubles: 2^(k+1) ms from v_k on
    k = np.clip((i - 64) // 32, 0, 20)
    v_k = 64 + 32 * (2 ** (k + 1) - 2)  # start value of segment k (ms)
    ms = np.where(i < 64, i, v_k + 2 ** (k + 1) * (i - 64 - 32 * k))
    return np.where(i >= 704, 67108864.0, ms) * 1e-3


def _frames(buf: bytes) -> tuple[list[tuple[int, int]], dict]:
    """(start, payload length) of every frame with a valid CRC-24Q, and the framing counts."""
    from pyrtcm.rtcmhelpers import calc_crc24q

    out, stats = [], {"bad_checksum": 0, "truncated": 0, "bytes_skipped": 0}
    i, n = 0, len(buf)
    while True:
        j = buf.find(b"\xd3", i)
        if j < 0:
            stats["bytes_skipped"] += n - i
            break
        if j + 3 > n:
            stats["bytes_skipped"] += n - i
            break
        length = ((buf[j + 1] & 0x03) << 8) | buf[j + 2]
        if buf[j + 1] & 0xFC:  # six reserved bits are zero
            stats["bytes_skipped"] += j + 1 - i
            i = j + 1
            continue
        end = j + 3 + length + 3
        if end > n:
            stats["truncated"] += 1
            stats["bytes_skipped"] += n - i
            break
        if calc_crc24q(buf[j:end]) != 0:
            stats["bad_checksum"] += 1
            stats["bytes_skipped"] += j + 1 - i
            i = j + 1
            continue
        stats["bytes_skipped"] += j - i
        out.append((j, length))
        i = end
    return out, stats


def _epoch_tow_s(system: str, msg) -> float:
    """Seconds of the GPS week of an MSM epoch time (module docstring)."""
    if system == "GPS":
        return msg.DF004 * 1e-3
    if system == "GALILEO":
        return msg.DF248 * 1e-3
    if system == "BEIDOU":
        return msg.DF427 * 1e-3 + BDT_GPS_S
    return (msg.DF416 % 7) * 86400.0 + msg.DF034 * 1e-3 - 3 * 3600.0  # UTC(SU) − 3 h: UTC; leap seconds later


def _msm_rows(msg, system: str, level: int) -> tuple[dict[str, list], int]:
    """One row per cell (satellite × signal) of an MSM message, raw fields only; and the number of
    cells skipped for a satellite or signal ID that 10403.3 does not define (pyrtcm's "NA")."""
    from pyrtcm import parse_msm

    _, sats, cells = parse_msm(msg)
    by_prn = {s["PRN"]: s for s in sats}
    rows: dict[str, list] = {k: [] for k in ("prn", "signal", "rough_ms", "psr_fine", "phase_fine", "rate", "cn0",
                                             "lock", "half", "ext")}  # fmt: skip
    psr_key, phase_key = ("DF405", "DF406") if level == 7 else ("DF400", "DF401")
    undefined = 0
    for c in cells:
        sig = str(c["CELLSIG"])
        if not (str(c["CELLPRN"]).isdigit() and len(sig) == 2 and sig[0].isdigit() and sig[1].isalpha()):
            undefined += 1
            continue
        s = by_prn[c["CELLPRN"]]
        rows["prn"].append(int(c["CELLPRN"]))
        rows["signal"].append("C" + str(c["CELLSIG"]))
        rough = np.nan if s["DF397"] == _INVALID["DF397"] else s["DF397"] + s["DF398"]
        rows["rough_ms"].append(rough)
        rows["psr_fine"].append(np.nan if c[psr_key] == _INVALID[psr_key] else c[psr_key])
        rows["phase_fine"].append(np.nan if c[phase_key] == _INVALID[phase_key] else c[phase_key])
        if level == 7 and s.get("DF399") != _INVALID["DF399"] and c.get("DF404") != _INVALID["DF404"]:
            rows["rate"].append(s["DF399"] + c["DF404"])
        else:
            rows["rate"].append(np.nan)
        rows["cn0"].append(c["DF408"] if level == 7 else c["DF403"])
        rows["lock"].append(c["DF407"] if level == 7 else c["DF402"])
        rows["half"].append(bool(c["DF420"]))
        rows["ext"].append(int(s.get("DF419", s.get("ExtSatInfo", 15))) if level == 7 else 15)
    return rows, undefined


def read_rtcm(path: Path, gps_week: int | None) -> tuple[dict, dict]:
    """Decode an RTCM 3 file → ``gnss/obs`` + ``gnss/epochs`` groups and a report (``station``:
    the 1005/1006 position). InputError when nothing is decodable or the week is unknown."""
    from pyrtcm import RTCMReader

    path = check_input_file(path, "RTCM 3 stream")
    where = str(path)
    buf = path.read_bytes()
    if not buf:
        raise InputError("file is empty", where)
    frames, stats = _frames(buf)
    if not frames:
        raise InputError("no RTCM 3 frame with a valid CRC-24Q found (not an RTCM 3 stream?)", where)
    report: dict = {"format": "RTCM 3", "file": path.name, "bytes": len(buf), "frames": len(frames), **stats,
                    "messages": {}, "warnings": []}
    parts: list[dict] = []
    stations: list[dict] = []
    glo_k: dict[int, int] = {}  # GLONASS slot → frequency channel number, from 1020
    bad_parse = undefined = 0
    for start, length in frames:
        payload = buf[start + 3 : start + 3 + length]
        number = (payload[0] << 4 | payload[1] >> 4) if length >= 2 else -1
        report["messages"][str(number)] = report["messages"].get(str(number), 0) + 1
        if number not in MSM_MESSAGES and number not in STATION_MESSAGES and number != GLONASS_EPHEMERIS:
            continue
        try:
            msg = RTCMReader.parse(buf[start : start + 6 + length], labelmsm=1)
        except Exception:  # noqa: BLE001 - pyrtcm raises several types for a malformed payload: counted
            bad_parse += 1
            continue
        if number == GLONASS_EPHEMERIS:
            glo_k[int(msg.DF038)] = int(msg.DF040) - 7
            continue
        if number in STATION_MESSAGES:
            stations.append({"message": number, "station_id": int(msg.DF003),
                             "r_e": [float(msg.DF025), float(msg.DF026), float(msg.DF027)],
                             "antenna_height_m": float(getattr(msg, "DF028", 0.0))})
            continue
        system, level = MSM_MESSAGES[number]
        rows, n_undefined = _msm_rows(msg, system, level)
        undefined += n_undefined
        rows["tow"] = [_epoch_tow_s(system, msg)] * len(rows["prn"])
        rows["system"] = [SYSTEMS[system]] * len(rows["prn"])
        rows["level"] = [level] * len(rows["prn"])
        rows["glo_day"] = [int(getattr(msg, "DF416", 0))] * len(rows["prn"])
        if rows["prn"]:
            parts.append(rows)
    if bad_parse:
        report["skipped_records"] = bad_parse
    if undefined:
        report["warnings"].append(f"{undefined} MSM cells of a satellite or signal ID RTCM 10403.3 does not define "
                                  f"skipped")
    unused = {k: v for k, v in report["messages"].items() if int(k) not in MSM_MESSAGES
              and int(k) not in STATION_MESSAGES}
    if unused:
        report["warnings"].append("messages not decoded (RTCM ephemerides and others: give a navigation file): "
                                  + ", ".join(f"{k} ×{v}" for k, v in sorted(unused.items())))
    if stations:
        last = stations[-1]
        spread = max(float(np.linalg.norm(np.subtract(s["r_e"], last["r_e"]))) for s in stations)
        report["station"] = {**last, "messages_seen": len(stations)}
        if spread > 0.01:
            report["warnings"].append(f"station position changes by up to {spread:.3f} m over {len(stations)} "
                                      f"1005/1006 messages: the last one kept")
    groups = _observation_groups(parts, gps_week, glo_k, report, where) if parts else {}
    if not groups and not stations:
        raise InputError("no MSM4/MSM7 observations nor 1005/1006 station messages decoded", where)
    return groups, report


def _observation_groups(parts: list[dict], gps_week: int | None, glo_k: dict[int, int], report: dict,
                        where: str) -> dict:
    from insgnss_cli.timing import gps_utc_offset_s

    if gps_week is None:
        raise InputError("RTCM MSM time tags are seconds of the week only: give --gps-week (or rover data that "
                         "carries the week)", where)
    col = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}
    tow = col["tow"].astype(np.float64)
    glo = col["system"] == SYSTEMS["GLONASS"]
    # place every tag in the week nearest to the previous one (a stream crosses a rollover); GLONASS
    # tags are UTC until the leap seconds (GPS − UTC at the first epoch) are added
    ref = gps_week * WEEK_S + tow[0]
    leap = gps_utc_offset_s(ref)
    period = np.full(len(tow), WEEK_S)
    if glo.any():
        tow = np.where(glo, tow + leap, tow)
        period[glo & (col["glo_day"] == 7)] = 86400.0  # day of week unknown: the time of day only
    # every tag in the period nearest to the first one: a stream may cross a week rollover
    t = ref + np.mod(tow - tow[0] + period / 2, period) - period / 2
    t = np.round(t * 1e3) * 1e-3  # the tags are whole milliseconds
    signal = np.array([s.encode() for s in col["signal"]], dtype="S8")
    ext = col["ext"].astype(np.int64)
    if glo_k:  # MSM4 (or MSM7 without it): the frequency number of the slot's 1020
        from_1020 = np.array([glo_k.get(int(p), -8) + 7 for p in col["prn"]])
        ext = np.where(glo & (ext > 13) & (from_1020 >= 0), from_1020, ext)
    k = np.where(glo & (ext <= 13), ext - 7, 0)
    freq = np.array([carrier_frequency_hz(int(sy), bytes(sg), int(kk))
                     for sy, sg, kk in zip(col["system"], signal, k, strict=True)])
    fdma_unknown = glo & (ext > 13) & np.isin(signal, [b"C1C", b"C1P", b"C2C", b"C2P"])
    freq[fdma_unknown] = np.nan
    if fdma_unknown.any():
        report["warnings"].append(f"{int(fdma_unknown.sum())} GLONASS rows without a frequency number (MSM4 and no "
                                  f"1020 of the slot): phase and Doppler not converted (NaN), pseudorange kept")
    rough = col["rough_ms"].astype(np.float64)
    psr = (rough + col["psr_fine"].astype(np.float64)) * RANGE_PER_MS_M
    wavelength = C_LIGHT / freq
    adr = -(rough + col["phase_fine"].astype(np.float64)) * RANGE_PER_MS_M / wavelength
    doppler = -col["rate"].astype(np.float64) / wavelength
    lock = lock_time_s(col["lock"], msm7=False)
    lock = np.where(col["level"] == 7, lock_time_s(col["lock"], msm7=True), lock)
    order = np.lexsort((signal, col["prn"], col["system"], t))
    t, signal, freq, psr, adr, doppler, lock = (a[order] for a in (t, signal, freq, psr, adr, doppler, lock))
    system, prn, k = col["system"][order], col["prn"][order], k[order]
    cn0, half = col["cn0"][order].astype(np.float64), col["half"][order].astype(bool)
    # a lock time that drops between two epochs of a satellite-signal: the phase restarted (cycle slip)
    key = np.rec.fromarrays([system, prn, signal])
    by_key = np.lexsort((t, signal, prn, system))
    same = np.zeros(len(t), bool)
    same[by_key[1:]] = key[by_key[1:]] == key[by_key[:-1]]
    slip = np.zeros(len(t), bool)
    slip[by_key[1:]] = same[by_key[1:]] & (lock[by_key[1:]] < lock[by_key[:-1]])
    dup = np.zeros(len(t), bool)
    dup[1:] = (t[1:] == t[:-1]) & (key[1:] == key[:-1])
    if dup.any():
        report["warnings"].append(f"{int(dup.sum())} repeated satellite-signal cells in an epoch: the first kept")
    keep = ~dup
    ep_t, epoch = np.unique(t[keep], return_inverse=True)
    counts = np.bincount(epoch, minlength=len(ep_t))
    n = int(keep.sum())
    nanf = np.full(n, np.nan, np.float32)
    has_phase = np.isfinite(adr[keep])
    obs = make_group(
        "gnss/obs", {"source": "RTCM 3 MSM", "adr_sign": "adr = -(phase range / wavelength)"},
        epoch=epoch, t=t[keep], system=system[keep], prn=prn[keep], glo_freq=k[keep], signal=signal[keep],
        freq_hz=freq[keep], psr=psr[keep], psr_std=nanf, doppler=doppler[keep], adr=adr[keep], adr_std=nanf,
        cn0=cn0[keep], locktime=lock[keep], status=np.zeros(n, np.uint32),
        phase_lock=has_phase & ~slip[keep], code_lock=np.isfinite(psr[keep]), parity_known=~half[keep],
        half_cycle_added=np.zeros(n, bool),
    )  # fmt: skip
    epochs = make_group("gnss/epochs", {"source": "RTCM 3 MSM"}, t=ep_t,
                        offset=np.concatenate(([0], np.cumsum(counts)[:-1])), count=counts)
    report["observations"] = {"rows": n, "epochs": len(ep_t), "cycle_slips": int(slip[keep].sum())}
    return {"gnss/obs": obs, "gnss/epochs": epochs}
