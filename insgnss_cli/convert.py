"""``insgnss convert``: every supported input → one trial file.

Precedence when several inputs provide the same group: an explicitly given IMU (``--adis``,
``--imu-text``), GNSS (``--gnss-text``) or reference (``--reference``) file replaces what the
NovAtel logs carry for that group; the replaced messages are reported as skipped. Base-station
files (``--base``) are decoded by the same readers into ``/base/*`` (:mod:`insgnss_cli.basestation`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from insgnss_cli.decode.merge import merge_ephemerides
from insgnss_cli.decode.screen import screen_observations
from insgnss_cli.errors import InputError
from insgnss_cli.schema import Group
from insgnss_cli.store import input_record, write_trial


@dataclass
class Sources:
    """The inputs of one trial (the same fields as ``convert``'s options and a config's ``trial:``)."""

    novatel: list[Path] = field(default_factory=list)
    adis: Path | None = None
    imu_text: Path | None = None
    imu_format: str | None = None
    gnss_text: Path | None = None
    gnss_format: str | None = None
    reference_file: Path | None = None
    reference_format: str | None = None
    gps_week: int | None = None
    imu_type: str | None = None
    base: list[Path] = field(default_factory=list)  # a base station's receiver files (RTK/PPK)
    base_position: str | None = None  # "X,Y,Z" ECEF m
    base_position_llh: str | None = None  # "LAT_DEG,LON_DEG,H_M"

    def files(self) -> list[Path]:
        extra = [self.adis, self.imu_text, self.gnss_text, self.reference_file]
        return [Path(p) for p in [*self.novatel, *extra, *self.base] if p is not None]


@dataclass
class ConvertResult:
    groups: dict[str, Group]
    report: dict
    warnings: list[str]


EPHEMERIS_GROUPS = ("gnss/ephemeris", "gnss/glonass_ephemeris")


def sniff(path: Path) -> str:
    """What a receiver log is, by content: ``ubx``, ``rinex``, ``rtcm`` or ``novatel`` (anything else is
    left to the NovAtel decoder, which names what it is not)."""
    if not path.is_file():
        return "novatel"  # the NovAtel decoder says what is wrong with the path
    with open(path, "rb") as f:
        head = f.read(4096)
    from insgnss_cli.decode.ubx import sniff_ubx

    if sniff_ubx(head):
        return "ubx"
    from insgnss_cli.decode.sniff import sniff_rinex, sniff_rtcm

    try:
        if sniff_rinex(head) is not None:
            return "rinex"
    except InputError:
        return "rinex"  # a damaged RINEX file: its reader says what is wrong
    if sniff_rtcm(head):
        return "rtcm"
    return "novatel"


def _gps_week(src: Sources, groups: dict[str, Group]) -> int | None:
    """GPS week for text inputs in seconds of week: ``--gps-week``, else the first decoded log's week."""
    if src.gps_week is not None:
        return src.gps_week
    for name in ("imu", "gnss/pos", "gnss/epochs", "reference"):
        if name in groups and len(groups[name]):
            return int(groups[name]["t"][0] // 604800)
    return None


def _size(p) -> int:
    try:
        return Path(p).stat().st_size
    except OSError:
        return 0


def decode_sources(src: Sources, progress=None) -> ConvertResult:
    """Decode all inputs into trial groups and one decode report (nothing is written).
    ``progress(n_bytes)`` is called after each input file with its size."""
    if not src.files():
        raise InputError("no input files given")
    if (src.base_position is not None or src.base_position_llh is not None) and not src.base:
        raise InputError("--base-position/--base-position-llh need --base (the base station's files)")
    if src.base and not (src.novatel or src.adis or src.imu_text or src.gnss_text or src.reference_file):
        raise InputError("--base needs the rover's files too")
    given = None
    if src.base_position is not None or src.base_position_llh is not None:  # checked before any decoding
        from insgnss_cli.basestation import given_position  # (numba with it: not for a convert without a base)

        given = given_position(src.base_position, src.base_position_llh)
    done = progress or (lambda n: None)
    report: dict = {}
    groups: dict[str, Group] = {}
    kinds = {Path(p): sniff(Path(p)) for p in src.novatel}
    native = [p for p, k in kinds.items() if k == "novatel"]
    if native:  # the NovAtel decoder (and its layouts, LNAV subframes) only for NovAtel logs
        from insgnss_cli.decode.imu_types import imu_type_from_name
        from insgnss_cli.decode.novatel import NovatelDecoder

        override = imu_type_from_name(src.imu_type) if src.imu_type else None
        dec = NovatelDecoder(override)
        for p in native:
            dec.add_file(Path(p))
            done(_size(p))
        groups.update(dec.groups())
        report["novatel"] = dec.report.as_dict()

    def replace(name: str, group: Group, source: str) -> None:
        if name in EPHEMERIS_GROUPS and name in groups:  # broadcast orbits of several files add up
            groups[name] = merge_ephemerides(groups[name], group)
            return
        if name in groups:
            report.setdefault("replaced", []).append(
                f"/{name} from {groups[name].attrs.get('source', 'an earlier input')} replaced by {source}"
            )
        groups[name] = group

    # RTCM last: its MSM time tags need the week the other inputs carry
    for p, kind in sorted(kinds.items(), key=lambda item: item[1] == "rtcm"):
        if kind == "novatel":
            continue
        if kind == "ubx":
            from insgnss_cli.decode.ubx import read_ubx

            parts, rep = read_ubx(p, src.gps_week)
        elif kind == "rtcm":
            from insgnss_cli.decode.rtcm import read_rtcm

            parts, rep = read_rtcm(p, _gps_week(src, groups))
        else:
            from insgnss_cli.decode.rinex import read_rinex

            parts, rep = read_rinex(p)
        if "gnss/obs" in parts:  # the same physical limits for every raw-GNSS reader
            rep["doubted"] = screen_observations(parts["gnss/obs"].columns)
        for name, grp in parts.items():
            replace(name, grp, f"{kind} {p.name}")
        report.setdefault(kind, {})[p.name] = rep
        done(_size(p))

    if src.adis is not None or src.imu_text or src.gnss_text or src.reference_file:
        from insgnss_cli.decode import adis, text  # only needed for these inputs
    week = _gps_week(src, groups)
    if src.adis is not None:
        imu, rep = adis.read_adis_frames(Path(src.adis))
        replace("imu", imu, "ADIS16488 frames")
        report["adis"] = rep
        done(_size(src.adis))
    if src.imu_text is not None:
        imu, rep = text.read_imu_text(Path(src.imu_text), src.imu_format, week)
        replace("imu", imu, f"{src.imu_format} IMU text")
        report["imu_text"] = rep
        done(_size(src.imu_text))
    if src.gnss_text is not None:
        parts, rep = text.read_gnss_text(Path(src.gnss_text), src.gnss_format, week)
        for name, grp in parts.items():
            replace(name, grp, f"{src.gnss_format} GNSS text")
        report["gnss_text"] = rep
        done(_size(src.gnss_text))
    if src.reference_file is not None:
        ref, rep = text.read_reference_text(Path(src.reference_file), src.reference_format)
        replace("reference", ref, f"{src.reference_format} reference")
        report["reference_file"] = rep
        done(_size(src.reference_file))
    if not any(len(g) for g in groups.values()):
        raise InputError("no usable data in the inputs (" + ", ".join(p.name for p in src.files()) + ")")
    warnings = decode_warnings(report)
    if src.base:
        from insgnss_cli.basestation import decode_base

        def decode(files: list[Path]) -> tuple[dict[str, Group], dict, list[str]]:
            res = decode_sources(Sources(novatel=list(files), gps_week=_gps_week(src, groups),
                                         imu_type=src.imu_type), progress)
            return res.groups, res.report, [f"base: {w}" for w in res.warnings]

        base_groups, report["base"], base_warnings = decode_base(src.base, given, groups, decode)
        groups.update(base_groups)
        warnings += base_warnings
    return ConvertResult(groups, report, warnings)


_ANOMALY_KEYS = ("bad_crc", "resyncs", "bytes_skipped", "truncated", "time_nonfinite", "time_outliers", "nonfinite",
                 "outliers", "duplicates", "time_backwards", "backwards",
                 "counter_jumps", "delta_fallback", "sys_e_flag_nonzero")


def decode_warnings(report: dict) -> list[str]:
    """One summary line for everything that was dropped, rejected or looked wrong (of a decode report)."""
    parts = []
    nov = report.get("novatel", {})
    if nov.get("rejected_frames"):
        parts.append(f"{nov['rejected_frames']} NovAtel frames failed CRC or were cut")
    if nov.get("unknown_bytes"):
        parts.append(f"{nov['unknown_bytes']} bytes between messages not decodable")
    skipped = {k: v["skipped"] for k, v in nov.get("messages", {}).items()
               if v["skipped"] and set(v["skip_reasons"]) != {"not used by insgnss"}}
    if skipped:
        def why(k: str) -> str:
            r = {w: n for w, n in nov["messages"][k]["skip_reasons"].items() if w != "not used by insgnss"}
            return " (" + ", ".join(f"{w}: {n}" for w, n in sorted(r.items())) + ")" if r else ""
        parts.append("skipped " + ", ".join(f"{v} {k}{why(k)}" for k, v in sorted(skipped.items())))
    parts += nov.get("anomalies", [])
    parts += report.get("replaced", [])
    for kind in ("ubx", "rinex", "rtcm"):
        for name, rep in report.get(kind, {}).items():
            parts += [f"{name}: {w}" for w in rep.get("warnings", []) + rep.get("anomalies", [])]
            counts = {k: rep[k] for k in ("bad_checksum", "truncated", "bytes_skipped", "skipped_records")
                      if rep.get(k)}
            counts.update({why: v["count"] if isinstance(v, dict) else v
                           for why, v in {**rep.get("skipped", {}), **rep.get("doubted", {})}.items()})
            failed = {s: v["failed"] for s, v in rep.get("navigation", {}).get("pages", {}).items() if v["failed"]}
            if failed:
                counts["navigation pages failing parity/CRC"] = sum(failed.values())
            if counts:
                parts.append(f"{name}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    for key in ("adis", "imu_text", "gnss_text", "reference_file"):
        rep = report.get(key)
        if rep:
            counts = {k: rep[k] for k in _ANOMALY_KEYS if rep.get(k)}
            counts.update({f"skipped {k}": v for k, v in rep.get("skipped", {}).items()
                           if v and k not in ("comment", "blank")})
            if rep.get("gaps"):
                from insgnss_cli.timing import describe_gps_time

                a, b = rep["gaps"][0]
                counts["gaps"] = f"{len(rep['gaps'])} (first after {describe_gps_time(a)}, {b - a:.3f} s long)"
            if counts:
                parts.append(f"{rep.get('file', key)}: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    return ["; ".join(parts)] if parts else []


def convert(src: Sources, out: Path, progress=None) -> ConvertResult:
    """Decode the inputs and write the trial atomically to ``out``.

    The inputs' SHA-256 (provenance) is computed in a second thread while the first decodes
    (hashlib releases the GIL), so hashing adds no wall time on a multi-core machine.
    """
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=1) as pool:
        hashing = pool.submit(lambda: [input_record(p) for p in src.files() if Path(p).is_file()])
        res = decode_sources(src, progress)
        inputs = hashing.result()
    write_trial(Path(out), res.groups, res.report, inputs)
    return res
