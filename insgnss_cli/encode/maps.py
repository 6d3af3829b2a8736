"""Map exports of a solution: KML 2.2 (``gx:Track`` segments styled by horizontal σ, outages and
GNSS gaps, in the schema's element order) and GeoJSON (one Feature per epoch), decimated to at most
:data:`MAX_MAP_POINTS` epochs (docs/export-formats.md)."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from insgnss_cli import __version__
from insgnss_cli.encode.track import Track, calendar_strings, degrees
from insgnss_cli.store import atomic_path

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

KML_NS = "http://www.opengis.net/kml/2.2"
GX_NS = "http://www.google.com/kml/ext/2.2"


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
    every = "every epoch" if step == 1 else f"every {ordinal(step)} epoch"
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
    lat, lon, h = degrees(track.col("lat")[sel]), degrees(track.col("lon")[sel]), track.col("h")[sel]
    for a, b, c in zip(lon, lat, h, strict=True):
        _kml_text(tr, f"{{{GX_NS}}}coord", f"{a:.9f} {b:.9f} {c:.3f}")
    ext = ET.SubElement(tr, "ExtendedData")
    sd = ET.SubElement(ext, "SchemaData", schemaUrl="#insgnss_epoch")
    for name, values, digits in (("sigma_h_m", track.sigma_h[sel], 3),
                                 ("heading_deg", degrees(track.col("heading")[sel]), 2),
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
    # KML 2.2 schema order (ogckml22.xsd): a Document's styles (FeatureType) before its Schema
    # (DocumentType), and in a Style IconStyle before LineStyle
    for sid, _, color, _ in STYLES:
        st = ET.SubElement(doc, "Style", id=sid)
        ic = ET.SubElement(st, "IconStyle")
        _kml_text(ic, "color", color)
        _kml_text(ic, "scale", "0.6")
        ls = ET.SubElement(st, "LineStyle")
        _kml_text(ls, "color", color)
        _kml_text(ls, "width", "5" if sid in ("outage", "gnss_gap") else "3")
    schema = ET.SubElement(doc, "Schema", id="insgnss_epoch", name="insgnss_epoch")
    for name, typ, disp in (("sigma_h_m", "float", "σ horizontal (m)"), ("heading_deg", "float", "heading (deg)"),
                            ("n_sats", "int", "satellites used")):
        field = ET.SubElement(schema, f"{{{GX_NS}}}SimpleArrayField", name=name, type=typ)
        _kml_text(field, "displayName", disp)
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
            lon, lat = degrees(track.col("lon")[sel[0]]), degrees(track.col("lat")[sel[0]])
            _kml_text(pt, "coordinates", f"{lon:.9f},{lat:.9f}")
    tree = ET.ElementTree(root)
    with atomic_path(out) as tmp:
        tree.write(tmp, encoding="UTF-8", xml_declaration=True)
    return {"points": int(len(idx)), "decimation_step": step, "segments": n_segments,
            "outage_segments": n_kind["GNSS outage"], "gap_segments": n_kind["GNSS gap"]}


def _epoch_properties(track: Track, i: int, iso: str) -> dict:
    sp, sv, sa = track.col("sigma_pos_enu", 3)[i], track.col("sigma_v_enu", 3)[i], degrees(track.col("sigma_rph", 3)[i])
    v = track.col("v_enu", 3)[i]
    return {
        "t_gps_s": round(float(track.t[i]), 3), "time_utc": iso + "Z", "h_m": _num(track.col("h")[i], 4),
        "sigma_enu_m": [_num(x, 4) for x in sp], "sigma_h_m": _num(math.hypot(sp[0], sp[1]), 4),
        "v_enu_m_s": [_num(x, 4) for x in v], "sigma_v_enu_m_s": [_num(x, 4) for x in sv],
        "roll_deg": _num(degrees(track.col("roll")[i]), 4), "pitch_deg": _num(degrees(track.col("pitch")[i]), 4),
        "heading_deg": _num(degrees(track.col("heading")[i]), 4), "sigma_rph_deg": [_num(x, 4) for x in sa],
        "n_sats": int(track.col("n_sats", fill=-1)[i]), "gnss_available": bool(track.available[i]),
        "gnss_gap": bool(track.gap[i]), "gnss_age_s": _num(track.age[i], 3),
    }


def write_geojson(track: Track, out: Path, max_points: int = MAX_MAP_POINTS) -> dict:
    """RFC 7946 FeatureCollection: the LineString of the track, then one Point per (decimated) epoch."""
    idx, step = decimation(track, max_points)
    lat, lon, h = degrees(track.col("lat")), degrees(track.col("lon")), track.col("h")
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


def ordinal(n: int) -> str:
    """2 → '2nd', 3 → '3rd', 11 → '11th', 21 → '21st'."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"
