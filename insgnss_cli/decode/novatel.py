"""NovAtel OEM4/6/7 logs (binary long/short header and ASCII) → trial groups, via novatel-edie.

novatel-edie does the framing, CRC checks, header decoding, field layouts and RANGECMP
decompression. This module only maps decoded fields to the trial data model
(``insgnss_cli.schema``) and collects them column-wise so that per-message Python work stays
small: high-rate messages append the plain field list, everything is converted to numpy at the end.

Time tags: header GPS week + milliseconds; the IMU messages carry their own week/seconds fields.
Messages whose time is not set (week 0) are counted as ``no GPS time`` and skipped.

Fields are read by position (``get_field_values``), not by name: edie's database holds several
definitions of the same log (per firmware, keyed by the header's definition CRC) whose field
*names* differ (``height`` vs ``orthometric_height``, ``prn`` vs ``satellite_id``) while the
field *order* is that of the OEM manual, which is stable.
"""

from __future__ import annotations

import math
import re
from collections import defaultdict
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from insgnss_cli.decode import imu_types
from insgnss_cli.decode.channel_status import decode_channel_status
from insgnss_cli.decode.layouts import payload_dtype, payload_matrix, payload_records
from insgnss_cli.decode.screen import MAX_DOPPLER_HZ, PSR_MAX_M, PSR_MIN_M
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.subframes import decode_lnav
from insgnss_cli.paths import check_input_file
from insgnss_cli.schema import SYSTEMS, Group, make_group
from insgnss_cli.timing import describe_gps_time, gps_time, monotonic_mask

DEG = math.pi / 180.0

# Sync patterns of NovAtel binary frames; an undecodable chunk that starts with one of these is a
# frame that failed its CRC (or was cut), as opposed to bytes between messages.
_SYNCS = (b"\xaa\x44\x12", b"\xaa\x44\x13", b"#", b"%")
_LEGACY_OEM3_SYNC = b"\xaa\x44\x11"
_PCAP_MAGICS = (b"\xd4\xc3\xb2\xa1", b"\xa1\xb2\xc3\xd4", b"\x4d\x3c\xb2\xa1", b"\x0a\x0d\x0d\x0a")


@dataclass
class MessageCount:
    decoded: int = 0
    skipped: int = 0  # decoded but not used (no time set, unusable solution, ...)
    reasons: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def skip(self, reason: str, n: int = 1) -> None:
        self.skipped += n
        self.reasons[reason] += n


@dataclass
class NovatelReport:
    """Per-file and per-message-type accounting for ``/meta/decode_report``."""

    messages: dict[str, MessageCount] = field(default_factory=lambda: defaultdict(MessageCount))
    unknown_ids: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    unknown_bytes: int = 0
    rejected_frames: int = 0  # chunks that start like a frame but failed CRC / were cut
    responses: int = 0
    files: list[dict] = field(default_factory=list)
    anomalies: list[str] = field(default_factory=list)
    truncated: int = 0  # files that end inside a message (or inside its header)
    # values dropped inside otherwise used messages ("RANGE observations: pseudorange ..." → count)
    dropped: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def as_dict(self) -> dict:
        return {
            "messages": {
                k: {"decoded": v.decoded, "skipped": v.skipped, "skip_reasons": dict(v.reasons)}
                for k, v in sorted(self.messages.items())
            },
            "unknown_message_ids": {str(k): v for k, v in sorted(self.unknown_ids.items())},
            "unknown_bytes": self.unknown_bytes,
            "rejected_frames": self.rejected_frames,
            "responses": self.responses,
            "files": self.files,
            "anomalies": self.anomalies,
            "truncated": self.truncated,
            "dropped": dict(self.dropped),
        }


@dataclass
class _Rows:
    """Row accumulators, one list per message family."""

    # high-rate fixed-size logs: message name → decoded class name → payload bytes (bulk-decoded)
    raw_imu: dict[str, dict[str, list]] = field(default_factory=lambda: defaultdict(lambda: defaultdict(list)))
    corr_imu: dict[str, dict[str, list]] = field(default_factory=lambda: defaultdict(lambda: defaultdict(list)))
    ins: dict[str, dict[str, list]] = field(default_factory=lambda: defaultdict(lambda: defaultdict(list)))
    corrimus: list = field(default_factory=list)
    obs: list = field(default_factory=list)  # (t, [obs dicts])
    ephem: list = field(default_factory=list)
    iono: list = field(default_factory=list)
    pos: list = field(default_factory=list)
    vel: list = field(default_factory=list)
    inspvax: list = field(default_factory=list)
    imu_type_from_config: int | None = None


def _header_time(m) -> float | None:
    h = m.header
    return None if h.week == 0 else float(h.week) * 604800.0 + h.milliseconds / 1000.0


def _time_or_skip(m, count: MessageCount) -> float | None:
    """Header GPS time, or None (counted as skipped) when the receiver had not set its time."""
    t = _header_time(m)
    if t is None:
        count.skip("no GPS time")
    return t


class NovatelDecoder:
    """Decodes any number of NovAtel log files into one set of trial groups."""

    def __init__(self, imu_type_override: int | None = None) -> None:
        import novatel_edie as ne

        ne.disable_internal_logging()
        self._ne = ne
        self._decoder = ne.oem.Decoder()
        self._decompressor = None
        self.report = NovatelReport()
        self.rows = _Rows()
        self._imu_type_override = imu_type_override
        self._handlers: dict[type, Callable] = {}
        # High-rate fixed-size logs: payload bytes are collected per decoded class and bulk-decoded.
        self._bulk_stores = {
            **dict.fromkeys(("RAWIMUSX", "RAWIMUX", "RAWIMUS", "RAWIMU"), self.rows.raw_imu),
            **dict.fromkeys(("CORRIMUDATA", "CORRIMUDATAS", "IMURATECORRIMUS"), self.rows.corr_imu),
            **dict.fromkeys(("INSPVA", "INSPVAS"), self.rows.ins),
        }
        self._bulk_lists: dict[type, list] = {}
        self._bulk_classes: list[tuple[str, type]] = []
        self._by_name: dict[str, Callable] = {
            "CORRIMUS": self._corr_imus,
            "RANGE": self._range,
            "RANGECMP": self._rangecmp,
            "GPSEPHEM": self._gpsephem,
            "RAWEPHEM": self._rawephem,
            "IONUTC": self._ionutc,
            "BESTPOS": self._bestpos,
            "BESTGNSSPOS": self._bestpos,
            "BESTVEL": self._bestvel,
            "BESTGNSSVEL": self._bestvel,
            "INSPVAX": self._inspvax,
            "INSCONFIG": self._insconfig,
        }

    # ---------------------------------------------------------------- files
    def add_file(self, path: Path) -> None:
        """Decode one file. Raises InputError for files that are not NovAtel logs at all."""
        path = check_input_file(path, "NovAtel log file")
        where = str(path)
        with open(path, "rb") as f:
            head = f.read(64)
        if not head:
            raise InputError("file is empty", where)
        if head[:4] in _PCAP_MAGICS:
            raise InputError(
                "is a pcap network capture, not a NovAtel log; extract the TCP/UDP payload "
                "(e.g. `tshark -r FILE -T fields -e data`) and convert that",
                where,
            )
        before = self._decoded_total()
        unknown_before = self.report.unknown_bytes
        parser = self._ne.oem.FileParser(str(path))
        parser.return_unknown_bytes = True
        self._consume(parser, where)
        decoded = self._decoded_total() - before
        unknown = self.report.unknown_bytes - unknown_before
        entry = {"name": path.name, "messages": decoded, "unknown_bytes": unknown}
        cut = _truncated_tail(path)
        if cut is not None:
            self.report.truncated += 1
            entry["truncated"] = cut
            self.report.anomalies.append(f"{path.name}: file ends inside a message ({cut}); that message is lost")
        self.report.files.append(entry)
        if decoded == 0:
            if _LEGACY_OEM3_SYNC in _read_prefix(path):
                raise InputError(
                    "looks like a legacy OEM3 log (sync AA 44 11); only OEM4/6/7 framing is supported",
                    where,
                )
            raise InputError("no NovAtel message found (not a NovAtel OEM4/6/7 log?)", where)

    def _decoded_total(self) -> int:
        self._count_bulk()
        return sum(c.decoded for c in self.report.messages.values())

    def _count_bulk(self) -> None:
        """Bulk-collected logs are counted from their payload lists (no per-message counting)."""
        totals: dict[str, int] = defaultdict(int)
        for name, cls in self._bulk_classes:
            totals[name] += len(self._bulk_lists[cls])
        for name, n in totals.items():
            self.report.messages[name].decoded = n

    def _consume(self, items: Iterable, where: str) -> None:
        ne = self._ne
        unknown_bytes_t = ne.UnknownBytes
        unknown_msg_t = ne.oem.UnknownMessage
        response_t = ne.oem.Response
        report = self.report
        handlers = self._handlers
        bulk = self._bulk_lists
        for m in items:
            payloads = bulk.get(type(m))
            if payloads is not None:  # hot path: high-rate fixed-size logs
                payloads.append(m.to_flattened_binary().payload)
                continue
            h = handlers.get(type(m))
            if h is not None:
                h(m)
                continue
            if isinstance(m, unknown_bytes_t):
                data = m.data
                report.unknown_bytes += len(data)
                if data.startswith(_SYNCS) and len(data) > 3:
                    report.rejected_frames += 1
            elif isinstance(m, unknown_msg_t):
                report.unknown_ids[m.header.message_id] += 1
            elif isinstance(m, response_t):
                report.responses += 1
            else:
                self._register(m)
                self._consume((m,), where)

    def _register(self, m) -> None:
        """Route a message class seen for the first time: bulk list, handler, or counted skip."""
        cls, name = type(m), m.name
        store = self._bulk_stores.get(name)
        if store is not None and payload_dtype(cls.__name__) is not None:
            self._bulk_lists[cls] = store[name][cls.__name__]
            self._bulk_classes.append((name, cls))
        else:
            self._handlers[cls] = self._handler_for(name)

    def _handler_for(self, name: str) -> Callable:
        count = self.report.messages[name]
        target = self._by_name.get(name)
        if target is None:

            def skip(m, count=count):
                count.decoded += 1
                count.skip("not used by insgnss")

            return skip

        def counted(m, count=count, target=target):
            count.decoded += 1
            target(m, count)

        return counted

    # ---------------------------------------------------------------- IMU
    def _corr_imus(self, m, count: MessageCount) -> None:
        if (t := _time_or_skip(m, count)) is None:
            return
        n, wb, fb = m.get_field_values()[:3]
        row = [0, t, *_flat(wb), *_flat(fb), n]
        if not all(math.isfinite(v) and abs(v) < 1e3 for v in row[2:8]):
            count.skip("increment not finite or absurd")
            return
        self.rows.corrimus.append(row)

    def _insconfig(self, m, count: MessageCount) -> None:
        self.rows.imu_type_from_config = int(m.get_field_values()[0])

    # ---------------------------------------------------------------- GNSS
    def _range(self, m, count: MessageCount) -> None:
        if (t := _time_or_skip(m, count)) is None:
            return
        if not _count_fits(m, _RANGE_OBS_BYTES):
            count.skip("observation count exceeds the message length")
            return
        obs = m.to_dict(include_header=False)["obs"]
        if len(obs) > MAX_OBS_PER_EPOCH:
            count.skip(f"more than {MAX_OBS_PER_EPOCH} observations")
            return
        self.rows.obs.append((t, [list(o.values()) for o in obs]))

    def _rangecmp(self, m, count: MessageCount) -> None:
        """Decompress with novatel-edie's RangeDecompressor, then treat as RANGE.

        edie's decompressor only accepts the primary/secondary antenna source bits in the header's
        message-type byte; OEMV receivers also write other values there (this project's sample
        OEMV log uses 2), so the source bits (0–4) are cleared on a copy before decompression.
        """
        ne = self._ne
        if not _count_fits(m, _RANGECMP_OBS_BYTES):
            count.skip("observation count exceeds the message length")
            return
        if self._decompressor is None:
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                self._decompressor = ne.oem.RangeDecompressor()
        frame = bytearray(m.to_binary().message)
        if frame[:3] == b"\xaa\x44\x12":
            frame[6] &= 0xE0
        try:
            out = self._decompressor.decompress(bytes(frame), ne.oem.MetaData(), ne.ENCODE_FORMAT.BINARY)
            rng = self._decoder.decode(out)
        except ne.NovatelEdieException as exc:
            count.skip(f"decompression failed: {type(exc).__name__}")
            return
        self._range(rng, count)

    def _gpsephem(self, m, count: MessageCount) -> None:
        (prn, tow, health, iode1, _iode2, week, _zweek, toe, a, delta_n, m0, ecc, omega, cuc, cus, crc, crs,
         cic, cis, i0, idot, omega0, omega_dot, iodc, toc, tgd, af0, af1, af2, _as, _n, ura_var,
         ) = m.get_field_values()[:32]
        why = _ephemeris_problem(prn, week, toe, toc, a, ecc, (tow, delta_n, m0, omega, cuc, cus, crc, crs, cic,
                                                                cis, i0, idot, omega0, omega_dot, tgd, af0, af1, af2,
                                                                ura_var))
        if why:
            count.skip(why)
            return
        row = {
            "system": SYSTEMS["GPS"], "prn": int(prn), "week": int(week), "toe": float(toe), "toc": float(toc),
            "af0": af0, "af1": af1, "af2": af2, "crs": crs, "crc": crc, "cus": cus, "cuc": cuc, "cis": cis,
            "cic": cic, "delta_n": delta_n, "m0": m0, "e": ecc, "sqrt_a": math.sqrt(a), "omega0": omega0,
            "i0": i0, "omega": omega, "omega_dot": omega_dot, "idot": idot, "tgd": tgd, "iode": int(iode1),
            "iodc": int(iodc), "health": int(health), "ura_m": math.sqrt(max(float(ura_var), 0.0)),
            "fit_interval_h": 4.0,
            "t_oe": _abs_time(int(week), float(toe), float(tow)),
            "t_oc": _abs_time(int(week), float(toc), float(tow)),
        }
        self.rows.ephem.append(row)

    def _rawephem(self, m, count: MessageCount) -> None:
        prn, week, _toe, sf1, sf2, sf3 = m.get_field_values()[:6]
        week_ref = int(week) or int(m.header.week)
        try:
            row = decode_lnav(bytes(sf1), bytes(sf2), bytes(sf3), int(prn), week_ref)
        except ValueError as exc:
            count.skip(f"subframes rejected: {exc}")
            return
        if row is None:
            count.skip("subframes rejected")
            return
        self.rows.ephem.append(row)

    def _ionutc(self, m, count: MessageCount) -> None:
        v = m.get_field_values()
        if not all(math.isfinite(x) for x in v[0:8]):
            count.skip("Klobuchar α/β not finite")
            return
        self.rows.iono.append((list(v[0:4]), list(v[4:8]), _header_time(m)))

    def _bestpos(self, m, count: MessageCount) -> None:
        if (t := _time_or_skip(m, count)) is None:
            return
        # status, type, lat, lon, height (MSL), undulation, datum, σlat, σlon, σh, base, diff age, sol age,
        # #SVs, #soln SVs, ...
        v = m.get_field_values()
        why = _position_problem(v[2], v[3], v[4] + v[5]) or _sigma_problem(v[7:10])
        if why:
            count.skip(why)
            return
        self.rows.pos.append(
            (t, v[2] * DEG, v[3] * DEG, v[4] + v[5], v[8], v[7], v[9], v[14], int(v[1]), int(v[0]))
        )

    def _bestvel(self, m, count: MessageCount) -> None:
        if (t := _time_or_skip(m, count)) is None:
            return
        # status, type, latency, diff age, horizontal speed, track over ground (deg), vertical speed
        status, vtype, latency, _age, hs, track_deg, vs = m.get_field_values()[:7]
        if not all(math.isfinite(x) for x in (latency, hs, track_deg, vs)):
            count.skip("speed, track or latency not finite")
            return
        if not (0.0 <= hs < MAX_SPEED_M_S and abs(vs) < MAX_SPEED_M_S and abs(latency) <= MAX_LATENCY_S):
            count.skip(f"speed outside 0..{MAX_SPEED_M_S:g} m/s or latency beyond {MAX_LATENCY_S:g} s")
            return
        track = track_deg * DEG
        # BESTVEL latency: subtract from the time tag for the velocity's true epoch (OEM7 manual).
        self.rows.vel.append(
            (t - latency, hs * math.sin(track), hs * math.cos(track), vs, latency, int(vtype), int(status))
        )

    # ---------------------------------------------------------------- reference
    def _inspvax(self, m, count: MessageCount) -> None:
        if (t := _time_or_skip(m, count)) is None:
            return
        # status, pos type, lat, lon, height (MSL), undulation, vn, ve, vu, roll, pitch, azimuth,
        # σlat, σlon, σh, σvn, σve, σvu, σroll, σpitch, σazimuth, ...
        v = m.get_field_values()
        why = (_position_problem(v[2], v[3], v[4] + v[5]) or _velocity_problem(v[6:9])
               or _attitude_problem(v[9:12]))
        if why:
            count.skip(why)
            return
        if _sigma_problem(v[12:21]):
            v = list(v)
            v[12:21] = [math.nan] * 9
            self.report.dropped["INSPVAX σ's not finite or negative (set to NaN)"] += 1
        self.rows.inspvax.append(
            [t, v[2], v[3], v[4] + v[5], v[7], v[6], v[8], v[9], v[10], v[11], int(v[0]),
             v[13], v[12], v[14], v[16], v[15], v[17], v[18], v[19], v[20]]
        )

    # ---------------------------------------------------------------- assembly
    def groups(self) -> dict[str, Group]:
        """Assemble everything decoded so far into trial groups (only non-empty ones)."""
        if getattr(self, "_groups", None) is not None:
            return self._groups
        self._count_bulk()
        out: dict[str, Group] = {}
        imu = self._assemble_raw_imu()
        if imu is not None:
            out["imu"] = imu
        corr = self._assemble_corr_imu()
        if corr is not None:
            out["imu_corrected"] = corr
        if self.rows.obs:
            obs, epochs = self._assemble_obs()
            out["gnss/obs"], out["gnss/epochs"] = obs, epochs
        if self.rows.ephem:
            out["gnss/ephemeris"] = _assemble_ephemeris(self.rows.ephem)
        if self.rows.iono:
            alpha, beta, t = self.rows.iono[-1]
            out["gnss/iono"] = Group("gnss/iono", {}, {"alpha": alpha, "beta": beta, "t": t or float("nan")})
        if self.rows.pos:
            out["gnss/pos"] = self._assemble_pos()
        if self.rows.vel:
            out["gnss/vel"] = self._assemble_vel()
        ref = self._assemble_reference()
        if ref is not None:
            out["reference"] = ref
        for what, n in sorted(self.report.dropped.items()):
            self.report.anomalies.append(f"{what}: {n}")
        self._groups = out
        return out

    def _clean(self, name: str, t: np.ndarray) -> np.ndarray:
        keep, check = monotonic_mask(t)
        if check.dropped:
            self.report.anomalies.append(f"{name}: dropped {check.summary()} time tags")
        if check.gaps:
            self.report.anomalies.append(
                f"{name}: {len(check.gaps)} gaps > 1.9× median interval {check.median_dt:.4g} s, "
                f"first after {describe_gps_time(check.gaps[0][0])}, "
                f"{check.gaps[0][1] - check.gaps[0][0]:.3f} s long"
            )
        return keep

    def _assemble_raw_imu(self) -> Group | None:
        if not self.rows.raw_imu:
            return None
        name, rec = self._pick_stream({k: _bulk_records(v) for k, v in self.rows.raw_imu.items()})
        f = [rec[n] for n in rec.dtype.names]
        if name in ("RAWIMUS", "RAWIMU"):  # no status-info/IMU-type fields
            f = [None, None, *f]
        codes = set() if f[1] is None else set(np.unique(f[1]).astype(int).tolist())
        code = self._resolve_imu_type(codes, name)
        it = imu_types.imu_type(code, f"{name} messages")
        t = gps_time(f[2], f[3])
        # Fields 5–10: Z, −Y, X accel then Z, −Y, X gyro in the IMU enclosure frame → x, y, z.
        dvel = np.column_stack((f[7], -f[6].astype(np.float64), f[5])) * it.accel_m_s_per_lsb
        dtheta = np.column_stack((f[10], -f[9].astype(np.float64), f[8])) * it.gyro_rad_per_lsb
        keep = self._clean(name, t)
        t = t[keep]
        rate = 1.0 / float(np.median(np.diff(t))) if len(t) > 1 else it.rate_hz
        return make_group(
            "imu",
            {"sensor": it.name, "imu_type_code": code, "rate_hz": rate, "source": name,
             "axis_mapping": "log fields Z, -Y, X → IMU frame x, y, z"},
            t=t,
            dtheta=dtheta[keep],
            dvel=dvel[keep],
        )

    def _pick_stream(self, streams: dict[str, np.ndarray]) -> tuple[str, np.ndarray]:
        """One IMU stream per group: the message type with most samples; the others are reported."""
        name, rows = max(streams.items(), key=lambda kv: len(kv[1]))
        for other, r in streams.items():
            if other != name:
                self.report.messages[other].skip(f"second IMU stream ({name} used)", len(r))
        return name, rows

    def _resolve_imu_type(self, codes: set[int], name: str) -> int:
        codes.discard(-1)
        if self._imu_type_override is not None:
            return self._imu_type_override
        if len(codes) > 1:
            raise InputError(f"{name} messages report several IMU types {sorted(codes)}", name)
        if codes:
            return codes.pop()
        if self.rows.imu_type_from_config is not None:
            return self.rows.imu_type_from_config
        raise InputError(
            f"{name} carries no IMU type and no INSCONFIG log was found; give --imu-type (e.g. ADIS16488)",
            name,
        )

    def _assemble_corr_imu(self) -> Group | None:
        if not self.rows.corr_imu and not self.rows.corrimus:
            return None
        # columns: week (0 = t already absolute), seconds, 3 angle and 3 velocity increments, samples
        streams = {k: np.hstack((m := _bulk_matrix(v), np.ones((len(m), 1)))) for k, v in self.rows.corr_imu.items()}
        if self.rows.corrimus:
            streams["CORRIMUS"] = np.asarray(self.rows.corrimus, dtype=np.float64)
        name, a = self._pick_stream(streams)
        bad = ~np.all(np.isfinite(a[:, 2:8]) & (np.abs(a[:, 2:8]) < 1e3), axis=1)
        if bad.any() and name != "CORRIMUS":
            self.report.messages[name].skip("increment not finite or absurd", int(bad.sum()))
        a = a[~bad]
        t = np.where(a[:, 0] > 0, gps_time(a[:, 0], a[:, 1]), a[:, 1])
        keep = self._clean(name, t)
        return make_group(
            "imu_corrected",
            {"source": name, "note": "SPAN-corrected increments: sensor errors, gravity and Earth rate removed"},
            t=t[keep],
            dtheta=a[keep, 2:5],
            dvel=a[keep, 5:8],
            samples=a[keep, 8],
        )

    def _assemble_obs(self) -> tuple[Group, Group]:
        epochs_t = np.array([t for t, _ in self.rows.obs])
        keep = self._clean("RANGE", epochs_t)
        rows: list[list] = []
        ep_t, ep_cnt = [], []
        for k, (t, obs) in enumerate(self.rows.obs):
            if not keep[k]:
                continue
            ep_t.append(t)
            ep_cnt.append(len(obs))
            rows.extend(obs)
        # RANGE obs fields: prn, freq, psr, σpsr, adr, σadr, doppler, C/N0, locktime, tracking status
        a = np.asarray(rows, dtype=np.float64).reshape(-1, 10)
        epoch = np.repeat(np.arange(len(ep_t)), ep_cnt)
        a, epoch = self._valid_obs(a, epoch)
        ep_cnt = np.bincount(epoch, minlength=len(ep_t))
        ep_off = np.concatenate(([0], np.cumsum(ep_cnt)[:-1])) if len(ep_t) else np.zeros(0, np.int64)
        status = a[:, 9].astype(np.uint32)
        cs = decode_channel_status(status)
        prn = a[:, 0].astype(np.int64)
        glo = cs["system"] == SYSTEMS["GLONASS"]
        prn = np.where(glo & (prn > 37), prn - 37, prn)  # NovAtel GLONASS PRN = slot + 37
        obs = make_group(
            "gnss/obs",
            {"source": "RANGE/RANGECMP"},
            epoch=epoch,
            t=np.asarray(ep_t)[epoch],
            system=cs["system"],
            prn=prn,
            glo_freq=np.where(glo, a[:, 1] - 7, 0),
            signal=cs["signal"],
            psr=a[:, 2],
            psr_std=a[:, 3],
            doppler=a[:, 6],
            adr=a[:, 4],
            adr_std=a[:, 5],
            cn0=a[:, 7],
            locktime=a[:, 8],
            status=status,
            phase_lock=cs["phase_lock"],
            code_lock=cs["code_lock"],
            parity_known=cs["parity_known"],
            half_cycle_added=cs["half_cycle_added"],
        )
        epochs = make_group("gnss/epochs", {}, t=ep_t, offset=ep_off, count=ep_cnt)
        return obs, epochs

    def _valid_obs(self, a: np.ndarray, epoch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Observations with physical values only: a bad pseudorange (or σ, C/N0, lock time) drops
        the observation, a bad Doppler or carrier phase only that field (NaN); each counted."""
        psr, psr_std, cn0, lock = a[:, 2], a[:, 3], a[:, 7], a[:, 8]
        checks = (
            (~(np.isfinite(psr) & (psr >= PSR_MIN_M) & (psr <= PSR_MAX_M)),
             f"RANGE observations dropped: pseudorange not finite or outside {PSR_MIN_M:g}..{PSR_MAX_M:g} m"),
            (~(np.isfinite(psr_std) & (psr_std >= 0)), "RANGE observations dropped: σ(psr) not finite or negative"),
            (~(np.isfinite(cn0) & (cn0 >= 0) & (cn0 < 100)), "RANGE observations dropped: C/N0 not in 0..100 dB-Hz"),
            (~(np.isfinite(lock) & (lock >= 0)), "RANGE observations dropped: lock time not finite or negative"),
        )
        drop = np.zeros(len(a), dtype=bool)
        for bad, what in checks:
            bad &= ~drop
            if bad.any():
                self.report.dropped[what] += int(bad.sum())
                drop |= bad
        a, epoch = a[~drop], epoch[~drop]
        bad_d = ~(np.isfinite(a[:, 6]) & (np.abs(a[:, 6]) < MAX_DOPPLER_HZ))
        if bad_d.any():
            a[bad_d, 6] = np.nan
            self.report.dropped[f"RANGE Doppler not finite or |D| >= {MAX_DOPPLER_HZ:g} Hz (set to NaN)"] += int(
                bad_d.sum())
        bad_p = ~(np.isfinite(a[:, 4]) & np.isfinite(a[:, 5]) & (a[:, 5] >= 0))
        if bad_p.any():
            a[bad_p, 4:6] = np.nan
            self.report.dropped["RANGE carrier phase not finite (set to NaN)"] += int(bad_p.sum())
        return a, epoch

    def _time_ordered(self, rows: list, name: str) -> np.ndarray:
        """Rows (time first) as a matrix, without duplicate or backwards time tags (reported)."""
        a = np.asarray(rows, dtype=np.float64)
        return a[self._clean(name, a[:, 0])]

    def _assemble_pos(self) -> Group:
        a = self._time_ordered(self.rows.pos, "BESTPOS")
        return make_group(
            "gnss/pos",
            {"source": "BESTPOS"},
            t=a[:, 0], lat=a[:, 1], lon=a[:, 2], h=a[:, 3], sigma_enu=a[:, 4:7],
            nsats=a[:, 7], sol_type=a[:, 8], sol_status=a[:, 9],
        )

    def _assemble_vel(self) -> Group:
        a = self._time_ordered(self.rows.vel, "BESTVEL")
        return make_group(
            "gnss/vel",
            {"source": "BESTVEL"},
            t=a[:, 0], v_enu=a[:, 1:4], latency=a[:, 4], sol_type=a[:, 5], sol_status=a[:, 6],
        )

    def _assemble_reference(self) -> Group | None:
        """INSPVA/INSPVAS rows (highest rate) plus INSPVAX rows, σ's attached where INSPVAX has them."""
        ins = self.rows.ins
        if not ins and not self.rows.inspvax:
            return None
        # INSPVA(S): week, seconds, lat, lon, h, vn, ve, vu, roll, pitch, azimuth, status
        b = np.vstack([_bulk_matrix(v) for v in ins.values()]) if ins else np.zeros((0, 12))
        a = np.column_stack((gps_time(b[:, 0], b[:, 1]), b[:, 2:5], b[:, 6], b[:, 5], b[:, 7:12]))
        bad = _bad_nav_rows(a)
        if bad.any():
            what = "/".join(sorted(ins)) + " rows dropped: position, velocity or attitude not finite or out of range"
            self.report.dropped[what] += int(bad.sum())
            a = a[~bad]
        x = np.asarray(self.rows.inspvax, dtype=np.float64).reshape(-1, 20)
        if len(x):
            extra = ~np.isin(np.round(x[:, 0], 3), np.round(a[:, 0], 3))
            a = np.vstack((a, x[extra, :11]))
        order = np.argsort(a[:, 0], kind="stable")
        a = a[order]
        keep = self._clean("reference (INSPVA*)", a[:, 0])
        a = a[keep]
        sig = np.full((len(a), 9), np.nan)
        if len(x):
            idx = np.searchsorted(a[:, 0], x[:, 0])
            idx = np.clip(idx, 0, len(a) - 1)
            hit = np.abs(a[idx, 0] - x[:, 0]) < 5e-4
            sig[idx[hit]] = x[hit, 11:20]
        sources = "+".join([*sorted(ins), *(["INSPVAX"] if len(x) else [])])
        return make_group(
            "reference",
            {"source": sources},
            t=a[:, 0], lat=a[:, 1] * DEG, lon=a[:, 2] * DEG, h=a[:, 3], v_enu=a[:, 4:7],
            roll=a[:, 7] * DEG, pitch=a[:, 8] * DEG, heading=a[:, 9] * DEG, status=a[:, 10],
            sigma_pos_enu=sig[:, 0:3], sigma_v_enu=sig[:, 3:6], sigma_rph=sig[:, 6:9] * DEG,
        )


# Physical bounds of decoded values (a message outside them is dropped and counted).
MAX_OBS_PER_EPOCH = 1024  # OEM7 tracks at most 555 channels
_RANGE_OBS_BYTES = 44  # one RANGE observation in a binary payload
_RANGECMP_OBS_BYTES = 24
MAX_SPEED_M_S = 1000.0
MAX_LATENCY_S = 10.0
H_MIN_M, H_MAX_M = -1000.0, 1.0e5
EPH_A_MIN_M, EPH_A_MAX_M = 1.0e7, 1.0e8  # GPS: 26 560 km


def _count_fits(m, obs_bytes: int) -> bool:
    """Whether a binary message's leading obs count fits in its payload length (header ``length``)."""
    if m.header.message_type.format.name != "BINARY":
        return True
    try:
        n = int(m.get_field_values()[0]) if obs_bytes == _RANGECMP_OBS_BYTES else len(m.obs)
    except (AttributeError, IndexError, TypeError, ValueError):
        return True
    return 4 + n * obs_bytes <= int(m.header.length)


def _position_problem(lat_deg: float, lon_deg: float, h_m: float) -> str | None:
    if not all(math.isfinite(v) for v in (lat_deg, lon_deg, h_m)):
        return "position not finite"
    if abs(lat_deg) > 90.0:
        return "latitude outside ±90°"
    if abs(lon_deg) > 180.0:
        return "longitude outside ±180°"
    if not H_MIN_M <= h_m <= H_MAX_M:
        return f"height outside {H_MIN_M:g}..{H_MAX_M:g} m"
    return None


def _sigma_problem(sigmas) -> str | None:
    if not all(math.isfinite(v) and v >= 0.0 for v in sigmas):
        return "σ not finite or negative"
    return None


def _velocity_problem(v) -> str | None:
    if not all(math.isfinite(x) and abs(x) < MAX_SPEED_M_S for x in v):
        return f"velocity not finite or beyond {MAX_SPEED_M_S:g} m/s"
    return None


def _attitude_problem(rpy) -> str | None:
    if not all(math.isfinite(x) and abs(x) <= 360.0 for x in rpy):
        return "attitude not finite or beyond ±360°"
    return None


def _bad_nav_rows(a: np.ndarray) -> np.ndarray:
    """Reference rows (t, lat, lon, h deg/m, v_enu, roll, pitch, azimuth deg, ...) with a bad value."""
    ok = np.all(np.isfinite(a[:, 1:10]), axis=1)
    ok &= (np.abs(a[:, 1]) <= 90.0) & (np.abs(a[:, 2]) <= 180.0) & (a[:, 3] >= H_MIN_M) & (a[:, 3] <= H_MAX_M)
    ok &= np.all(np.abs(a[:, 4:7]) < MAX_SPEED_M_S, axis=1) & np.all(np.abs(a[:, 7:10]) <= 360.0, axis=1)
    return ~ok


def _ephemeris_problem(prn, week, toe, toc, a, ecc, others) -> str | None:
    """Why a GPSEPHEM cannot be a GPS orbit (None when it can)."""
    if not all(math.isfinite(float(v)) for v in (toe, toc, a, ecc, *others)):
        return "ephemeris field not finite"
    if not 1 <= int(prn) <= 63:
        return "PRN outside 1..63"
    if not EPH_A_MIN_M <= a <= EPH_A_MAX_M:
        return f"semi-major axis outside {EPH_A_MIN_M:g}..{EPH_A_MAX_M:g} m"
    if not 0.0 <= ecc < 0.5:
        return "eccentricity outside 0..0.5"
    if not (0.0 <= toe < 604800.0 and 0.0 <= toc < 604800.0):
        return "toe/toc outside the week"
    return None


def _truncated_tail(path: Path, window: int = 1 << 16) -> str | None:
    """'cut after N of M bytes' when the file ends inside a NovAtel message, else None.

    The last complete frame with a valid CRC ends at E; a rest after E that starts with a sync is a
    message cut short (binary: shorter than its header-declared length; ASCII: no ``*CRC``).
    """
    import novatel_edie as ne

    size = path.stat().st_size
    with open(path, "rb") as f:
        f.seek(max(0, size - window))
        data = f.read()
    base = max(0, size - window)
    n = len(data)
    end = 0
    starts = []
    for sync in (b"\xaa\x44\x12", b"\xaa\x44\x13"):
        i = data.find(sync)
        while i >= 0:
            starts.append(i)
            i = data.find(sync, i + 1)
    starts.sort()
    for i in starts:
        total = _declared_length(data, i)
        if total is not None and i + total <= n and i >= end:
            body = data[i:i + total - 4]
            if ne.calculate_crc(body) == int.from_bytes(data[i + total - 4:i + total], "little"):
                end = i + total
    rest = data[end:]
    if not rest.strip(b"\r\n\x00 "):
        return None
    last_nl = rest.rfind(b"\n")
    last = rest[last_nl + 1:]
    if last[:1] in (b"#", b"%") and not re.search(rb"\*[0-9a-fA-F]{8}\s*$", last):
        return f"ASCII message cut after {len(last)} bytes (at byte {base + end + last_nl + 1})"
    for i in [i for i in starts if i >= end][-1:]:
        total = _declared_length(data, i)
        have = n - i
        if total is None:
            return f"cut inside a binary header after {have} bytes (at byte {base + i})"
        if have < total:
            return f"cut after {have} of {total} bytes (at byte {base + i})"
    return None


def _declared_length(data: bytes, i: int) -> int | None:
    """Total frame length (header + payload + CRC) declared by the binary header at ``i``, None if cut."""
    if data[i + 2] == 0x13:  # short header: 12 bytes, length u8 at 3
        return 12 + data[i + 3] + 4 if i + 4 <= len(data) else None
    if i + 10 > len(data):
        return None
    return max(int(data[i + 3]), 28) + int.from_bytes(data[i + 8:i + 10], "little") + 4


def _abs_time(week: int, sow: float, tow_transmit: float) -> float:
    """Absolute GPS time of a week-relative epoch, resolving a week rollover against transmit time."""
    t = week * 604800.0 + sow
    dt = sow - tow_transmit
    if dt > 302400.0:
        t -= 604800.0
    elif dt < -302400.0:
        t += 604800.0
    return t


def _assemble_ephemeris(rows: list[dict]) -> Group:
    cols = {k: np.asarray([r[k] for r in rows]) for k in rows[0]}
    # Identical ephemerides repeat in every log period: keep one row per (system, prn, t_oe, iode).
    key = np.stack([cols["system"], cols["prn"], cols["t_oe"], cols["iode"]], axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    return make_group("gnss/ephemeris", {}, **{k: v[first] for k, v in cols.items()})


def _bulk_matrix(blocks: dict[str, list[bytes]]) -> np.ndarray:
    """Bulk-decode the payloads of one log (per definition class) into one float64 matrix."""
    mats = [payload_matrix(cls, payloads) for cls, payloads in blocks.items()]
    return mats[0] if len(mats) == 1 else np.vstack(mats)


def _bulk_records(blocks: dict[str, list[bytes]]) -> np.ndarray:
    """The same as structured records (one definition) or, for mixed definitions, as a matrix view."""
    if len(blocks) == 1:
        cls, payloads = next(iter(blocks.items()))
        return payload_records(cls, payloads)
    m = _bulk_matrix(blocks)
    return np.rec.fromarrays(m.T, names=[f"f{i}" for i in range(m.shape[1])])


def _flat(values: list) -> list:
    """Flatten one level of nested field values (3-vector fields come back as lists)."""
    out = []
    for v in values:
        out.extend(v) if isinstance(v, (list, tuple)) else out.append(v)
    return out


def _read_prefix(path: Path, n: int = 4096) -> bytes:
    with open(path, "rb") as f:
        return f.read(n)


def decode_novatel_files(paths: Iterable[Path], imu_type_override: int | None = None) -> NovatelDecoder:
    """Decode NovAtel log files; the returned decoder holds ``groups()`` and ``report``."""
    dec = NovatelDecoder(imu_type_override)
    for p in paths:
        dec.add_file(Path(p))
    return dec
