"""``insgnss export``: a run's solution as KML, GeoJSON, RTKLIB ``.pos`` or CSV (docs/export-formats.md).

The source is a run folder (its ``solution.h5``) or a ``solution.h5`` itself. Which solution:

* ``forward`` — group ``/forward`` when the file has one (smoothed runs), else ``/solution``;
* ``smoothed`` — group ``/solution`` when the root attribute ``smoothed`` is true, else an error;
* default (``None``) — smoothed when the file holds it, else forward.

KML and GeoJSON are decimated to at most :data:`MAX_MAP_POINTS` epochs (:func:`decimation`);
``.pos`` and CSV carry every epoch. Outputs are written atomically (:func:`store.atomic_path`).
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from insgnss_cli import GPS_WEEK_S, __version__
from insgnss_cli.decode.text import LEAP_SECONDS
from insgnss_cli.errors import InputError
from insgnss_cli.store import _open, _read_attrs, atomic_path

FORMATS = ("kml", "geojson", "pos", "csv")
SOLUTIONS = ("forward", "smoothed")
SUFFIXES = {".kml": "kml", ".geojson": "geojson", ".json": "geojson", ".pos": "pos", ".csv": "csv"}
MAX_MAP_POINTS = 20_000  # KML / GeoJSON epochs at most (plus outage boundaries and the last epoch)

# Horizontal σ classes (σ_h = sqrt(σE² + σN²), m): upper bounds, names and KML colours (aabbggrr).
SIGMA_BOUNDS_M = (0.5, 1.0, 2.0, 5.0)
SIGMA_CLASSES = (
    ("sigma_lt_0.5", "σh < 0.5 m", "ff00c000", "#00c000"),
    ("sigma_0.5_1", "0.5 m ≤ σh < 1 m", "ff00e0a0", "#a0e000"),
    ("sigma_1_2", "1 m ≤ σh < 2 m", "ff00e0ff", "#ffe000"),
    ("sigma_2_5", "2 m ≤ σh < 5 m", "ff0080ff", "#ff8000"),
    ("sigma_ge_5", "σh ≥ 5 m", "ff0000ff", "#ff0000"),
)
OUTAGE_STYLE = ("outage", "GNSS outage (gnss_available false: no GNSS update allowed)", "ffff00ff", "#ff00ff")
GAP_STYLE = ("gnss_gap", "no GNSS update for longer than the gap limit (data gap)", "ffffff00", "#00ffff")

# .pos quality: RTKLIB rtklib.h SOLQ_SINGLE = 5, SOLQ_DR = 7 (dead reckoning).
Q_SINGLE, Q_DR = 5, 7
GAP_MIN_S = 2.0  # a GNSS gap: no accepted update for longer than max(GAP_MIN_S, GAP_FACTOR × median interval)
GAP_FACTOR = 2.5

KML_NS = "http://www.opengis.net/kml/2.2"
GX_NS = "http://www.google.com/kml/ext/2.2"

_GPS_EPOCH_MS = np.datetime64("1980-01-06T00:00:00", "ms")


# ---------------------------------------------------------------------------------------------
# time


def _leap_table() -> tuple[np.ndarray, np.ndarray]:
    """GPS times (s) at which GPS − UTC changed, and the new values."""
    starts, values = [], []
    for (y, m, d), v in LEAP_SECONDS:
        day = np.datetime64(f"{y:04d}-{m:02d}-{d:02d}", "s") - np.datetime64("1980-01-06", "s")
        starts.append(day / np.timedelta64(1, "s") + v)  # at UTC midnight of that date GPS already reads UTC + v
        values.append(v)
    return np.asarray(starts), np.asarray(values, dtype=np.float64)


def gps_minus_utc(t_gps: np.ndarray) -> np.ndarray:
    """GPS − UTC in seconds at GPS times ``t_gps`` (IERS leap-second table of decode/text.py)."""
    starts, values = _leap_table()
    idx = np.searchsorted(starts, np.asarray(t_gps, dtype=np.float64), side="right")
    return np.concatenate(([0.0], values))[idx]


def calendar_strings(t: np.ndarray, utc: bool = False) -> np.ndarray:
    """``YYYY-MM-DDTHH:MM:SS.sss`` of GPS seconds (GPST calendar, or UTC with ``utc``), rounded to 1 ms."""
    t = np.asarray(t, dtype=np.float64)
    if utc:
        t = t - gps_minus_utc(t)
    ms = np.round(t * 1000.0).astype(np.int64)
    return np.datetime_as_string(_GPS_EPOCH_MS + ms.astype("timedelta64[ms]"), unit="ms")


# ---------------------------------------------------------------------------------------------
# reading


@dataclass
class Track:
    """One solution of a solution file, in the units the exports write."""

    name: str  # "forward" | "smoothed"
    group: str  # HDF5 group it was read from
    source: Path
    attrs: dict
    cols: dict[str, np.ndarray]
    age: np.ndarray  # seconds since the last accepted GNSS update (NaN: unknown)
    in_gap: np.ndarray  # between accepted GNSS updates further apart than gap_limit_s
    gap_limit_s: float | None

    def __len__(self) -> int:
        return len(self.cols["t"])

    @property
    def t(self) -> np.ndarray:
        return self.cols["t"]

    def col(self, name: str, width: int = 0, fill: float = np.nan) -> np.ndarray:
        """Column ``name``, or ``fill`` of the right shape when the file lacks it."""
        if name in self.cols:
            return np.asarray(self.cols[name])
        return np.full((len(self), width) if width else len(self), fill)

    @property
    def sigma_h(self) -> np.ndarray:
        s = self.col("sigma_pos_enu", 3)
        return np.hypot(s[:, 0], s[:, 1])

    @property
    def available(self) -> np.ndarray:
        return self.col("gnss_available", fill=True).astype(bool)

    @property
    def gap(self) -> np.ndarray:
        """GNSS allowed but no accepted update for longer than the gap limit (a gap in the data)."""
        return self.available & self.in_gap

    def title(self) -> str:
        f = self.attrs.get("report_filter") or {}
        if isinstance(f, dict) and {"kind", "coupling", "states"} <= set(f):
            return f"{str(f['kind']).upper()} {str(f['coupling']).upper()} {f['states']} states ({self.name})"
        return f"insgnss solution ({self.name})"


def solution_file(src: Path) -> Path:
    """``src`` itself (a solution .h5) or ``src/solution.h5`` (a run folder)."""
    p = Path(src)
    if not p.exists():
        raise InputError("no such run folder or solution file", str(p))
    if p.is_dir():
        sol = p / "solution.h5"
        if not sol.is_file():
            raise InputError("not a run folder (no solution.h5 in it)", str(p))
        return sol
    return p


def _group_columns(f: h5py.File, name: str) -> dict[str, np.ndarray]:
    g = f[name]
    return {k: v[()] for k, v in g.items() if isinstance(v, h5py.Dataset)}


def _innovation_times(f: h5py.File, group: str) -> np.ndarray | None:
    """Times of accepted GNSS updates: ``<group>/innovations`` (else forward's, else solution's)."""
    for name in (f"{group}/innovations", "forward/innovations", "solution/innovations"):
        if name in f and "t" in f[name]:
            t = f[name]["t"][()]
            acc = f[name]["accepted"][()].astype(bool) if "accepted" in f[name] else np.ones(len(t), bool)
            return np.unique(t[acc])
    return None


def _age(t: np.ndarray, updates: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Per epoch: seconds since the last accepted update (NaN before the first), whether the epoch lies
    in a GNSS gap, and the gap limit.

    A gap is a stretch between two accepted updates more than the limit apart, or after the last
    update when the age exceeds the limit; the limit is max(GAP_MIN_S, GAP_FACTOR × the median
    update interval). Epochs before the first update are not a gap (initialisation).
    """
    n = len(t)
    if updates is None or len(updates) == 0:
        return np.full(n, np.nan), np.zeros(n, dtype=bool), None
    med = float(np.median(np.diff(updates))) if len(updates) > 1 else GAP_MIN_S
    limit = max(GAP_MIN_S, GAP_FACTOR * med)
    i = np.searchsorted(updates, t + 1e-6, side="right") - 1  # last update at or before t (1 µs slack)
    has_prev = i >= 0
    prev = updates[np.clip(i, 0, None)]
    age = np.where(has_prev, t - prev, np.nan)
    nxt = np.where(i + 1 < len(updates), updates[np.clip(i + 1, None, len(updates) - 1)], np.inf)
    gap = has_prev & (np.where(np.isfinite(nxt), nxt - prev, age) > limit)
    gap &= ~((i + 1 < len(updates)) & (np.abs(t - nxt) < 1e-6))  # an update epoch ends the gap
    return age, gap, limit


def read_track(src: Path, solution: str | None = None) -> Track:
    """The chosen solution (``forward``, ``smoothed`` or ``None`` = the best present) of a run/solution file."""
    if solution not in (None, *SOLUTIONS):
        raise InputError(f"unknown solution {solution!r} (known: {', '.join(SOLUTIONS)})")
    path = solution_file(src)
    with _open(path, "solution") as f:
        attrs = _read_attrs(f)
        smoothed = bool(attrs.get("smoothed", False))
        if solution == "smoothed" and not smoothed:
            raise InputError("the run was not smoothed (no smoothed solution; use --solution forward)", str(path))
        name = solution or ("smoothed" if smoothed else "forward")
        group = "solution" if name == "smoothed" else ("forward" if "forward" in f else "solution")
        if group not in f or "t" not in f[group]:
            raise InputError(f"no /{group} group with a time column", str(path))
        cols = _group_columns(f, group)
        updates = _innovation_times(f, group)
    missing = [c for c in ("t", "lat", "lon", "h") if c not in cols]
    if missing:
        raise InputError(f"/{group} lacks {', '.join(missing)}", str(path))
    if len(cols["t"]) == 0:
        raise InputError(f"/{group} is empty (no epochs)", str(path))
    age, gap, limit = _age(cols["t"], updates)
    return Track(name, group, path, attrs, cols, age, gap, limit)


# ---------------------------------------------------------------------------------------------
# decimation and segments


def decimation(track: Track, max_points: int = MAX_MAP_POINTS) -> tuple[np.ndarray, int]:
    """Indices kept for maps, and the step.

    Rule: with N epochs, step k = ceil(N / max_points) (1 when N ≤ max_points); keep every k-th
    epoch from the first, the last epoch, and the first and last epoch of every outage and GNSS
    gap, so outages keep their exact ends. At most max_points + 1 + 2 × (outages + gaps) epochs.
    """
    n = len(track)
    step = max(1, math.ceil(n / max_points))
    keep = np.zeros(n, dtype=bool)
    keep[::step] = True
    keep[-1] = True
    for mask in (~track.available, track.gap):
        edges = np.flatnonzero(np.diff(mask.astype(np.int8)))
        keep[edges] = True
        keep[np.clip(edges + 1, 0, n - 1)] = True
    return np.flatnonzero(keep), step


def classes(track: Track) -> np.ndarray:
    """Per-epoch style index: 0..4 the σ classes, 5 outage, 6 GNSS gap."""
    sh = track.sigma_h
    c = np.digitize(np.nan_to_num(sh, nan=np.inf), SIGMA_BOUNDS_M)
    c = np.where(track.gap, len(SIGMA_CLASSES) + 1, c)
    return np.where(~track.available, len(SIGMA_CLASSES), c)


STYLES = (*SIGMA_CLASSES, OUTAGE_STYLE, GAP_STYLE)


def runs(values: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index ranges of equal consecutive values."""
    if len(values) == 0:
        return []
    cut = np.flatnonzero(np.diff(values)) + 1
    starts = np.concatenate(([0], cut))
    ends = np.concatenate((cut, [len(values)]))
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


# ---------------------------------------------------------------------------------------------
# writers


def _deg(a: np.ndarray) -> np.ndarray:
    return np.degrees(np.asarray(a, dtype=np.float64))


def _num(v: float, digits: int) -> float | None:
    return None if not np.isfinite(v) else round(float(v), digits)


def _kml_text(parent: ET.Element, tag: str, text: str) -> ET.Element:
    el = ET.SubElement(parent, tag)
    el.text = text
    return el


def _legend_html(track: Track, cls: np.ndarray, idx: np.ndarray, step: int) -> str:
    counts = np.bincount(cls, minlength=len(STYLES))
    rows = "".join(
        f'<tr><td style="background:{html_c};width:2em"></td><td>{label}</td><td align="right">{counts[i]}</td></tr>'
        for i, (_, label, _, html_c) in enumerate(STYLES) if counts[i] or i < len(SIGMA_CLASSES)
    )
    span = track.t[-1] - track.t[0]
    every = "every epoch" if step == 1 else f"every {step}th epoch"
    return (f"<p>{track.title()} from {track.source.name} (/{track.group}), {len(track)} epochs over "
            f"{span:.1f} s; {len(idx)} drawn ({every}, plus outage ends and the last).</p>"
            f"<p>Track colour = horizontal 1σ σh = √(σE² + σN²) from the filter covariance.</p>"
            f"<table><tr><th></th><th>class</th><th>epochs</th></tr>{rows}</table>"
            f"<p>Altitude: clamped to ground; gx:coord holds the ellipsoidal height (WGS84).</p>"
            f"<p>insgnss {__version__}</p>")


def _kml_track(pm: ET.Element, track: Track, sel: np.ndarray, when: np.ndarray) -> None:
    """gx:Track of epochs ``sel`` (indices into the track) at UTC times ``when`` (one per index)."""
    tr = ET.SubElement(pm, f"{{{GX_NS}}}Track")
    _kml_text(tr, "altitudeMode", "clampToGround")
    for w in when:
        _kml_text(tr, "when", w + "Z")
    lat, lon, h = _deg(track.col("lat")[sel]), _deg(track.col("lon")[sel]), track.col("h")[sel]
    for a, b, c in zip(lon, lat, h, strict=True):
        _kml_text(tr, f"{{{GX_NS}}}coord", f"{a:.9f} {b:.9f} {c:.3f}")
    ext = ET.SubElement(tr, "ExtendedData")
    sd = ET.SubElement(ext, "SchemaData", schemaUrl="#insgnss_epoch")
    for name, values, digits in (("sigma_h_m", track.sigma_h[sel], 3),
                                 ("heading_deg", _deg(track.col("heading")[sel]), 2),
                                 ("n_sats", track.col("n_sats", fill=-1)[sel], 0)):
        arr = ET.SubElement(sd, f"{{{GX_NS}}}SimpleArrayData", name=name)
        for v in values:
            _kml_text(arr, f"{{{GX_NS}}}value", "nan" if not np.isfinite(v) else f"{v:.{digits}f}")


def write_kml(track: Track, out: Path, max_points: int = MAX_MAP_POINTS) -> dict:
    """KML 2.2: gx:Track segments coloured by σ class, outages and gaps as their own placemarks."""
    ET.register_namespace("", KML_NS)
    ET.register_namespace("gx", GX_NS)
    idx, step = decimation(track, max_points)
    cls_all = classes(track)
    cls = cls_all[idx]
    when = calendar_strings(track.t[idx], utc=True)

    def k(tag: str) -> str:
        return f"{{{KML_NS}}}{tag}"

    root = ET.Element(k("kml"))
    doc = ET.SubElement(root, "Document")
    _kml_text(doc, "name", f"insgnss {track.title()}")
    _kml_text(doc, "description", _legend_html(track, cls_all, idx, step))
    schema = ET.SubElement(doc, "Schema", id="insgnss_epoch", name="insgnss_epoch")
    for name, typ, disp in (("sigma_h_m", "float", "σ horizontal (m)"), ("heading_deg", "float", "heading (deg)"),
                            ("n_sats", "int", "satellites used")):
        field = ET.SubElement(schema, f"{{{GX_NS}}}SimpleArrayField", name=name, type=typ)
        _kml_text(field, "displayName", disp)
    for sid, _, color, _ in STYLES:
        st = ET.SubElement(doc, "Style", id=sid)
        ls = ET.SubElement(st, "LineStyle")
        _kml_text(ls, "color", color)
        _kml_text(ls, "width", "5" if sid in ("outage", "gnss_gap") else "3")
        ic = ET.SubElement(st, "IconStyle")
        _kml_text(ic, "color", color)
        _kml_text(ic, "scale", "0.6")
    folders = {"sigma": ET.SubElement(doc, "Folder"), "outage": ET.SubElement(doc, "Folder")}
    _kml_text(folders["sigma"], "name", "Track by horizontal σ")
    _kml_text(folders["outage"], "name", "GNSS outages and gaps")
    n_segments = 0
    n_kind = {"GNSS outage": 0, "GNSS gap": 0}
    for a, b in runs(cls):
        c = int(cls[a])
        sid, label = STYLES[c][0], STYLES[c][1]
        sel_end = min(b + 1, len(idx))  # share the next segment's first point: the line stays continuous
        sel = idx[a:sel_end]
        t0, t1 = track.t[sel[0]] - track.t[0], track.t[sel[-1]] - track.t[0]
        is_outage = c >= len(SIGMA_CLASSES)
        pm = ET.SubElement(folders["outage" if is_outage else "sigma"], "Placemark")
        if is_outage:
            kind = "GNSS outage" if c == len(SIGMA_CLASSES) else "GNSS gap"
            n_kind[kind] += 1
            _kml_text(pm, "name", f"{kind} {n_kind[kind]}: {t0:.1f}–{t1:.1f} s ({t1 - t0:.1f} s)")
        else:
            n_segments += 1
            _kml_text(pm, "name", f"{label}: {t0:.1f}–{t1:.1f} s")
        _kml_text(pm, "description", f"{label}; seconds from the first epoch; {len(sel)} epochs drawn")
        _kml_text(pm, "styleUrl", f"#{sid}")
        _kml_track(pm, track, sel, when[a:sel_end])
        if is_outage:  # a pin at the outage start
            pin = ET.SubElement(folders["outage"], "Placemark")
            _kml_text(pin, "name", f"{kind} {n_kind[kind]} start")
            _kml_text(pin, "styleUrl", f"#{sid}")
            pt = ET.SubElement(pin, "Point")
            _kml_text(pt, "coordinates", f"{_deg(track.col('lon')[sel[0]]):.9f},{_deg(track.col('lat')[sel[0]]):.9f}")
    tree = ET.ElementTree(root)
    with atomic_path(out) as tmp:
        tree.write(tmp, encoding="UTF-8", xml_declaration=True)
    return {"points": int(len(idx)), "decimation_step": step, "segments": n_segments,
            "outage_segments": n_kind["GNSS outage"], "gap_segments": n_kind["GNSS gap"]}


def _epoch_properties(track: Track, i: int, iso: str) -> dict:
    sp, sv, sa = track.col("sigma_pos_enu", 3)[i], track.col("sigma_v_enu", 3)[i], _deg(track.col("sigma_rph", 3)[i])
    v = track.col("v_enu", 3)[i]
    return {
        "t_gps_s": round(float(track.t[i]), 3), "time_utc": iso + "Z", "h_m": _num(track.col("h")[i], 4),
        "sigma_enu_m": [_num(x, 4) for x in sp], "sigma_h_m": _num(math.hypot(sp[0], sp[1]), 4),
        "v_enu_m_s": [_num(x, 4) for x in v], "sigma_v_enu_m_s": [_num(x, 4) for x in sv],
        "roll_deg": _num(_deg(track.col("roll")[i]), 4), "pitch_deg": _num(_deg(track.col("pitch")[i]), 4),
        "heading_deg": _num(_deg(track.col("heading")[i]), 4), "sigma_rph_deg": [_num(x, 4) for x in sa],
        "n_sats": int(track.col("n_sats", fill=-1)[i]), "gnss_available": bool(track.available[i]),
        "gnss_gap": bool(track.gap[i]), "gnss_age_s": _num(track.age[i], 3),
    }


def write_geojson(track: Track, out: Path, max_points: int = MAX_MAP_POINTS) -> dict:
    """RFC 7946 FeatureCollection: the LineString of the track, then one Point per (decimated) epoch."""
    idx, step = decimation(track, max_points)
    lat, lon, h = _deg(track.col("lat")), _deg(track.col("lon")), track.col("h")
    coords = [[round(float(lon[i]), 9), round(float(lat[i]), 9), round(float(h[i]), 4)] for i in idx]
    iso = calendar_strings(track.t[idx], utc=True)
    line = {"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
            "properties": {"name": track.title(), "solution": track.name, "source": track.source.name,
                           "epochs": len(track), "points": len(idx), "decimation_step": step,
                           "t_start_gps_s": float(track.t[0]), "t_end_gps_s": float(track.t[-1]),
                           "height": "ellipsoidal (WGS84), m", "created_by": f"insgnss {__version__}"}}
    points = [{"type": "Feature", "geometry": {"type": "Point", "coordinates": c},
               "properties": _epoch_properties(track, int(i), s)} for i, c, s in zip(idx, coords, iso, strict=True)]
    doc = {"type": "FeatureCollection", "features": [line, *points]}
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(doc, separators=(",", ":"), allow_nan=False) + "\n", encoding="utf-8")
    return {"points": int(len(idx)), "decimation_step": step}


def _signed_sqrt(c: np.ndarray) -> np.ndarray:
    """RTKLIB sqvar: sign(c) × sqrt(|c|) of a covariance."""
    return np.sign(c) * np.sqrt(np.abs(c))


def ned_block(sig: np.ndarray, corr: np.ndarray) -> tuple[np.ndarray, ...]:
    """sdn sde sdu sdne sdeu sdun from ENU σ's and correlations (ρ_en, ρ_eu, ρ_nu)."""
    se, sn, su = sig[:, 0], sig[:, 1], sig[:, 2]
    r = np.nan_to_num(corr, nan=0.0)
    return sn, se, su, _signed_sqrt(r[:, 0] * se * sn), _signed_sqrt(r[:, 1] * se * su), _signed_sqrt(r[:, 2] * sn * su)


def quality(track: Track) -> np.ndarray:
    """RTKLIB Q per epoch: 7 (SOLQ_DR) in outages and GNSS gaps, else 5 (SOLQ_SINGLE)."""
    return np.where(~track.available | track.gap, Q_DR, Q_SINGLE)


def write_pos(track: Track, out: Path) -> dict:
    """RTKLIB solution file (lat/lon/height, GPST calendar time, with velocity columns)."""
    n = len(track)
    times = np.char.replace(np.char.replace(calendar_strings(track.t), "-", "/"), "T", " ")
    lat, lon, h = _deg(track.col("lat")), _deg(track.col("lon")), track.col("h")
    q, ns = quality(track), track.col("n_sats", fill=0).astype(np.int64)
    pos = ned_block(track.col("sigma_pos_enu", 3), track.col("corr_pos_enu", 3, 0.0))
    v = track.col("v_enu", 3)
    vel = ned_block(track.col("sigma_v_enu", 3), track.col("corr_v_enu", 3, 0.0))
    age = np.nan_to_num(track.age, nan=0.0)
    week0 = int(track.t[0] // GPS_WEEK_S)
    week1 = int(track.t[-1] // GPS_WEEK_S)
    f = track.attrs.get("report_filter") or {}
    mode = (f"INS/GNSS {str(f.get('kind', '?')).upper()} {str(f.get('coupling', '?')).upper()} "
            f"{f.get('states', '?')} states, {track.name} solution")
    head = [
        f"% program   : insgnss {__version__} (insgnss export)",
        f"% inp file  : {track.source} (/{track.group})",
        f"% obs start : {times[0]} GPST (week{week0:04d} {track.t[0] - week0 * GPS_WEEK_S:8.1f}s)",
        f"% obs end   : {times[-1]} GPST (week{week1:04d} {track.t[-1] - week1 * GPS_WEEK_S:8.1f}s)",
        f"% pos mode  : {mode}",
        "% Q rule    : 5 (single) while GNSS updates are allowed and arriving; 7 (dead reckoning) in "
        "outages and when no GNSS update was accepted for longer than "
        + (f"{track.gap_limit_s:.1f} s" if track.gap_limit_s is not None else "(no update times in the file)"),
        "% age(s)    : seconds since the last accepted GNSS update (0 when unknown)",
        "%",
    ]
    write_pos_lines(out, head, track.t, lat, lon, h, q, ns, pos, age, np.zeros(n), v, vel)
    return {"dr_epochs": int(np.count_nonzero(q == Q_DR))}


POS_COLUMNS = [
    "% (lat/lon/height=WGS84/ellipsoidal,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,7:dr,ns=# of satellites)",
    "%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  "
    "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio    vn(m/s)    ve(m/s)    vu(m/s)      sdvn     sdve     sdvu"
    "    sdvne    sdveu    sdvun",
]


def write_pos_lines(out: Path, head: list[str], t: np.ndarray, lat_deg: np.ndarray, lon_deg: np.ndarray,
                    h: np.ndarray, q: np.ndarray, ns: np.ndarray, pos: tuple[np.ndarray, ...], age: np.ndarray,
                    ratio: np.ndarray, v_enu: np.ndarray, vel: tuple[np.ndarray, ...]) -> None:
    """An RTKLIB .pos file (atomically): ``head`` lines, the column header, one line per epoch.
    ``pos``/``vel``: sdn sde sdu sdne sdeu sdun (:func:`ned_block`), v_enu (N, 3)."""
    times = np.char.replace(np.char.replace(calendar_strings(t), "-", "/"), "T", " ")
    with atomic_path(out) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write("\n".join([*head, *POS_COLUMNS]) + "\n")
        for i in range(len(t)):
            fh.write(
                f"{times[i]} {lat_deg[i]:14.9f} {lon_deg[i]:14.9f} {h[i]:10.4f} {q[i]:3d} {ns[i]:3d}"
                f" {pos[0][i]:8.4f} {pos[1][i]:8.4f} {pos[2][i]:8.4f}"
                f" {pos[3][i]:8.4f} {pos[4][i]:8.4f} {pos[5][i]:8.4f}"
                f" {age[i]:6.2f} {ratio[i]:6.1f}"
                f" {v_enu[i, 1]:10.5f} {v_enu[i, 0]:10.5f} {v_enu[i, 2]:10.5f}"
                f" {vel[0][i]:9.5f} {vel[1][i]:8.5f} {vel[2][i]:8.5f}"
                f" {vel[3][i]:8.5f} {vel[4][i]:8.5f} {vel[5][i]:8.5f}\n"
            )


CSV_COLUMNS = (
    "t_gps_s,week,sow_s,time_utc,lat_deg,lon_deg,h_m,v_e_m_s,v_n_m_s,v_u_m_s,roll_deg,pitch_deg,heading_deg,"
    "sigma_e_m,sigma_n_m,sigma_u_m,sigma_h_m,sigma_v_e_m_s,sigma_v_n_m_s,sigma_v_u_m_s,"
    "sigma_roll_deg,sigma_pitch_deg,sigma_heading_deg,corr_en,corr_eu,corr_nu,"
    "gyro_bias_x_deg_h,gyro_bias_y_deg_h,gyro_bias_z_deg_h,accel_bias_x_m_s2,accel_bias_y_m_s2,accel_bias_z_m_s2,"
    "n_sats,gnss_available,gnss_age_s"
)


def write_csv(track: Track, out: Path) -> dict:
    """CSV, one row per epoch, header naming the units; NaN cells are empty."""
    n = len(track)
    week = np.floor(track.t / GPS_WEEK_S).astype(np.int64)
    sow = track.t - week * GPS_WEEK_S
    iso = calendar_strings(track.t, utc=True)
    sp, sv = track.col("sigma_pos_enu", 3), track.col("sigma_v_enu", 3)
    cols: list[tuple[np.ndarray, str]] = [
        (track.t, "{:.3f}"), (week, "{:d}"), (sow, "{:.3f}"), (np.char.add(iso, "Z"), "{}"),
        (_deg(track.col("lat")), "{:.9f}"), (_deg(track.col("lon")), "{:.9f}"), (track.col("h"), "{:.4f}"),
        *((track.col("v_enu", 3)[:, k], "{:.5f}") for k in range(3)),
        *((_deg(track.col(a)), "{:.6f}") for a in ("roll", "pitch", "heading")),
        *((sp[:, k], "{:.5f}") for k in range(3)), (track.sigma_h, "{:.5f}"),
        *((sv[:, k], "{:.5f}") for k in range(3)),
        *((_deg(track.col("sigma_rph", 3)[:, k]), "{:.6f}") for k in range(3)),
        *((track.col("corr_pos_enu", 3)[:, k], "{:.5f}") for k in range(3)),
        *((_deg(track.col("gyro_bias", 3)[:, k]) * 3600.0, "{:.4f}") for k in range(3)),
        *((track.col("accel_bias", 3)[:, k], "{:.6f}") for k in range(3)),
        (track.col("n_sats", fill=-1).astype(np.int64), "{:d}"), (track.available.astype(np.int64), "{:d}"),
        (track.age, "{:.3f}"),
    ]
    assert len(cols) == len(CSV_COLUMNS.split(","))
    text_cols = []
    for arr, fmt in cols:
        if arr.dtype.kind == "f":
            text_cols.append([fmt.format(x) if math.isfinite(x) else "" for x in arr.tolist()])
        else:
            text_cols.append([fmt.format(x) for x in arr.tolist()])
    with atomic_path(out) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(CSV_COLUMNS + "\n")
        for i in range(n):
            fh.write(",".join(c[i] for c in text_cols) + "\n")
    return {}


# ---------------------------------------------------------------------------------------------


def format_from_suffix(out: Path) -> str:
    """Export format named by the output's suffix (.kml, .geojson/.json, .pos, .csv)."""
    fmt = SUFFIXES.get(Path(out).suffix.lower())
    if fmt is None:
        raise InputError(f"cannot tell the format from the suffix (give --format {'|'.join(FORMATS)})", str(out))
    return fmt


def _check_out(src_file: Path, out: Path) -> None:
    if str(out).endswith(os.sep) or out.is_dir():
        raise InputError("is a directory, expected an output file name", str(out))
    if out.exists() and out.resolve() == src_file.resolve():
        raise InputError("output would overwrite the source solution file", str(out))
    if out.suffix.lower() == ".h5":
        raise InputError("output must not be an .h5 file (export writes text formats)", str(out))


def export_solution(src: Path, fmt: str, solution: str | None, out: Path,
                    max_points: int = MAX_MAP_POINTS) -> dict:
    """Write the chosen solution of run folder / solution file ``src`` as ``fmt`` to ``out``.

    Returns a summary: format, solution, group, rows (epochs in the file), rows_written (points in
    KML/GeoJSON, epochs in pos/csv), t_start/t_end (GPS s), span_s, bytes and per-format extras.
    """
    fmt = str(fmt).lower()
    if fmt not in FORMATS:
        raise InputError(f"unknown export format {fmt!r} (known: {', '.join(FORMATS)})")
    out_s = os.fspath(out)
    out = Path(out)
    if out_s.endswith(("/", os.sep)):
        raise InputError("is a directory, expected an output file name", out_s)
    src_file = solution_file(Path(src))
    _check_out(src_file, out)
    track = read_track(src_file, solution)
    if fmt == "kml":
        extra = write_kml(track, out, max_points)
    elif fmt == "geojson":
        extra = write_geojson(track, out, max_points)
    elif fmt == "pos":
        extra = write_pos(track, out)
    else:
        extra = write_csv(track, out)
    written = extra.pop("points", len(track))
    t0, t1 = float(track.t[0]), float(track.t[-1])
    return {"format": fmt, "solution": track.name, "group": track.group, "source": str(track.source),
            "out": str(out), "rows": len(track), "rows_written": int(written), "t_start": t0, "t_end": t1,
            "span_s": t1 - t0, "bytes": out.stat().st_size, **extra}
