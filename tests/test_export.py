"""insgnss export: KML / GeoJSON / RTKLIB .pos / CSV of a run's solution (insgnss_cli/export.py)."""

from __future__ import annotations

import csv
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import h5py
import numpy as np
import pytest
from conftest import demo_run  # the one demo run both test files share

from insgnss_cli.commands.export import export_solution
from insgnss_cli.decode.text import read_gnss_text, read_reference_text
from insgnss_cli.encode.maps import GX_NS, KML_NS, decimation
from insgnss_cli.encode.pos import Q_DR, Q_SINGLE
from insgnss_cli.encode.track import calendar_strings, gps_minus_utc, read_track
from insgnss_cli.errors import InputError
from insgnss_cli.nav.earth import geodetic_to_ecef
from insgnss_cli.schema import make_group
from insgnss_cli.store import write_groups

ROOT = Path(__file__).resolve().parents[1]
T0 = 1391385600.0  # 2024-02-08 00:00:00 GPST (week 2300)


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return demo_run(tmp_path_factory)


def _columns(n: int, rate: float = 10.0, outage: tuple[float, float] | None = (20.0, 30.0), seed: int = 1) -> dict:
    """A straight drive north-east at 10 Hz with random σ's and correlations."""
    rng = np.random.default_rng(seed)
    t = T0 + 64.0 + np.arange(n) / rate
    s = np.arange(n) / rate
    lat = np.radians(45.07) + 1e-7 * s
    lon = np.radians(7.68) + 1.4e-7 * s
    sig = np.column_stack((0.3 + rng.random(n), 0.3 + rng.random(n), 0.5 + rng.random(n)))
    corr = rng.uniform(-0.9, 0.9, (n, 3))
    avail = np.ones(n, dtype=bool)
    if outage is not None:
        avail[(s >= outage[0]) & (s < outage[1])] = False
    return {
        "t": t, "lat": lat, "lon": lon, "h": 240.0 + 0.01 * s,
        "v_enu": np.column_stack((np.full(n, 7.0), np.full(n, 6.4), 0.01 * np.sin(s))),
        "roll": np.full(n, 0.01), "pitch": np.full(n, -0.02), "heading": np.full(n, 0.8),
        "sigma_pos_enu": sig, "sigma_v_enu": 0.1 * sig, "sigma_rph": np.full((n, 3), 1e-3),
        "corr_pos_enu": corr, "corr_v_enu": -corr,
        "gyro_bias": np.full((n, 3), 1e-5), "accel_bias": np.full((n, 3), 1e-3),
        "n_sats": np.where(avail, 8, 0).astype(np.int16), "gnss_available": avail,
    }


def _innovations(t_updates: np.ndarray) -> dict:
    k = len(t_updates)
    return {"t": t_updates, "kind": np.full(k, b"pos_e", dtype="S8"), "prn": np.full(k, -1, np.int16),
            "value": np.zeros(k), "sigma": np.ones(k), "normalized": np.zeros(k), "accepted": np.ones(k, bool)}


def write_solution_file(path: Path, cols: dict, *, smoothed: dict | None = None, updates: np.ndarray | None = None,
                        kind: str = "solution") -> Path:
    """A solution.h5 as output.py writes it; with ``smoothed`` the smoother's layout (solution + forward)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        f.attrs["kind"] = kind
        f.attrs["created_by"] = "insgnss test"
        f.attrs["config"] = "filter: {kind: ekf}\n"
        f.attrs["report_filter"] = json.dumps({"kind": "ekf", "coupling": "lc", "states": 15})
        groups = {"solution": make_group("solution", {}, **(smoothed if smoothed is not None else cols))}
        if smoothed is not None:
            f.attrs["smoothed"] = True
            groups["forward"] = make_group("solution", {}, **cols)
            groups["forward"].name = "forward"
        if updates is not None:
            groups["solution/innovations"] = make_group("solution/innovations", {}, **_innovations(updates))
        write_groups(f, groups)
    return path


@pytest.fixture()
def run_dir(tmp_path: Path) -> Path:
    cols = _columns(600)  # 60 s at 10 Hz, configured outage 20-30 s
    s = cols["t"] - cols["t"][0]
    updates = cols["t"][(np.mod(np.round(s * 10), 10) == 0) & cols["gnss_available"] & ((s < 40) | (s > 48))]
    write_solution_file(tmp_path / "run" / "solution.h5", cols, updates=updates)  # data gap 40-48 s
    return tmp_path / "run"


# ---------------------------------------------------------------------------------------------
# .pos


def _pos_table(path: Path) -> np.ndarray:
    rows = [line.replace("/", " ").replace(":", " ").split() for line in path.read_text().splitlines()
            if not line.startswith("%")]
    return np.array(rows, dtype=float)


def test_pos_reads_back_with_the_projects_rtklib_reader_within_1_mm(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sol.pos"
    summary = export_solution(run_dir, "pos", None, out)
    track = read_track(run_dir)
    assert summary["rows_written"] == len(track) == 600
    head = [line for line in out.read_text().splitlines() if line.startswith("%")]
    assert head[-1].startswith("%  GPST ") and "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio" in head[-1]
    assert "sdvne    sdveu    sdvun" in head[-1]
    ref, report = read_reference_text(out, "rtklib-pos")
    assert report["rows"] == 600 and report["time_system"] == "GPST"
    c = ref.columns
    np.testing.assert_allclose(c["t"], track.t, atol=5e-4, rtol=0)
    a = geodetic_to_ecef(c["lat"], c["lon"], c["h"])
    b = geodetic_to_ecef(track.cols["lat"], track.cols["lon"], track.cols["h"])
    assert np.abs(a - b).max() < 1e-3
    np.testing.assert_allclose(c["v_enu"], track.cols["v_enu"], atol=1e-5, rtol=0)
    np.testing.assert_allclose(c["sigma_pos_enu"], track.cols["sigma_pos_enu"], atol=1e-4, rtol=0)
    groups, _ = read_gnss_text(out, "rtklib-pos")
    np.testing.assert_allclose(groups["gnss/vel"].columns["sigma_v_enu"], track.cols["sigma_v_enu"], atol=1e-5)
    assert set(groups["gnss/pos"].columns["sol_type"]) == {Q_SINGLE, Q_DR}


def test_pos_cross_terms_are_signed_sqrt_of_the_covariances(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sol.pos"
    export_solution(run_dir, "pos", "forward", out)
    d = _pos_table(out)[:, 6:]  # after Y M D h m s
    track = read_track(run_dir)
    s, r = track.cols["sigma_pos_enu"], track.cols["corr_pos_enu"]
    cov_en, cov_eu, cov_nu = r[:, 0] * s[:, 0] * s[:, 1], r[:, 1] * s[:, 0] * s[:, 2], r[:, 2] * s[:, 1] * s[:, 2]
    for col, cov in ((8, cov_en), (9, cov_eu), (10, cov_nu)):  # sdne sdeu sdun
        np.testing.assert_allclose(np.sign(d[:, col]) * d[:, col] ** 2, cov, atol=2e-4)
    sv, rv = track.cols["sigma_v_enu"], track.cols["corr_v_enu"]
    np.testing.assert_allclose(np.sign(d[:, 19]) * d[:, 19] ** 2, rv[:, 0] * sv[:, 0] * sv[:, 1], atol=2e-5)


def test_pos_quality_is_single_with_gnss_and_dead_reckoning_in_outages_and_gaps(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sol.pos"
    export_solution(run_dir, "pos", None, out)
    d = _pos_table(out)
    s = np.round((d[:, 5] + 60 * d[:, 4] + 3600 * d[:, 3]) - (64.0), 3)  # seconds since the first epoch
    q = d[:, 9].astype(int)
    assert set(q[(s > 19.05) & (s < 30)]) == {Q_DR}  # last update at 19 s, configured outage 20-30 s
    assert set(q[(s > 39.05) & (s < 48.95)]) == {Q_DR}  # no update between 39 s and 49 s: a gap
    assert set(q[(s < 18.95) | ((s > 30.05) & (s < 38.95)) | (s > 49.05)]) == {Q_SINGLE}
    age = d[:, 17]
    assert age.max() == pytest.approx(10.9, abs=0.01)  # seconds since the last accepted update


def test_pos_time_is_gpst_calendar_with_milliseconds(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sol.pos"
    export_solution(run_dir, "pos", None, out)
    first = next(line for line in out.read_text().splitlines() if not line.startswith("%"))
    assert first.startswith("2024/02/08 00:01:04.000 ")
    assert calendar_strings(np.array([T0 + 59.9996]))[0] == "2024-02-08T00:01:00.000"  # rounding carries
    assert gps_minus_utc(np.array([T0]))[0] == 18.0 and gps_minus_utc(np.array([0.0]))[0] == 0.0


# ---------------------------------------------------------------------------------------------
# KML / GeoJSON / CSV


def _kml_tracks(path: Path) -> list[ET.Element]:
    root = ET.parse(path).getroot()
    assert root.tag == f"{{{KML_NS}}}kml"
    return root.findall(f".//{{{KML_NS}}}Placemark")


def test_kml_segments_by_sigma_and_outages_as_own_placemarks(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sol.kml"
    summary = export_solution(run_dir, "kml", None, out)
    placemarks = _kml_tracks(out)
    names = [pm.findtext(f"{{{KML_NS}}}name") for pm in placemarks]
    assert any(n.startswith("GNSS outage 1: 20.0–") for n in names)
    assert any(n.startswith("GNSS gap") for n in names)
    styles = {pm.findtext(f"{{{KML_NS}}}styleUrl") for pm in placemarks}
    assert "#outage" in styles and "#gnss_gap" in styles and len(styles) >= 4
    n_points = 0
    for pm in placemarks:
        tr = pm.find(f"{{{GX_NS}}}Track")
        if tr is None:
            continue
        whens = tr.findall(f"{{{KML_NS}}}when")
        coords = tr.findall(f"{{{GX_NS}}}coord")
        assert len(whens) == len(coords) >= 1
        lon, lat, _ = map(float, coords[0].text.split())
        assert 7.6 < lon < 7.8 and 45.0 < lat < 45.1
        assert whens[0].text.endswith("Z")
        n_points += len(coords)
    assert summary["rows_written"] == 600
    assert 600 <= n_points <= 600 + summary["segments"] + summary["outage_segments"] + summary["gap_segments"]
    desc = ET.parse(out).getroot().find(f".//{{{KML_NS}}}Document/{{{KML_NS}}}description").text
    assert "σh" in desc and "epochs" in desc  # the legend


def test_decimation_keeps_at_most_the_limit_plus_outage_ends(run_dir: Path, tmp_path: Path) -> None:
    track = read_track(run_dir)
    idx, step = decimation(track, max_points=100)
    assert step == 6
    assert idx[0] == 0 and idx[-1] == len(track) - 1
    avail = track.available
    edges = np.flatnonzero(np.diff(avail.astype(int)))
    assert set(edges) <= set(idx) and set(edges + 1) <= set(idx)
    n_edges = np.count_nonzero(np.diff(avail.astype(int))) + np.count_nonzero(np.diff(track.gap.astype(int)))
    assert n_edges == 6  # outage 20-30 s; gaps 19-20 s (last update before it) and 39-49 s
    assert len(idx) <= 100 + 1 + 2 * n_edges  # limit, last epoch, outage and gap ends
    summary = export_solution(run_dir, "geojson", None, tmp_path / "d.geojson", max_points=100)
    assert summary["rows_written"] == len(idx) and summary["decimation_step"] == 6


def test_kml_validates_against_the_kml_22_xsd_and_reads_with_fastkml(run_dir: Path, tmp_path: Path) -> None:
    """The OGC KML 2.2 schema with Google's gx extension (the XSDs fastkml ships) accepts the file, so
    element order is the schema's (Document: Style before Schema; Style: IconStyle before LineStyle),
    and fastkml reads back every placemark with its track."""
    etree = pytest.importorskip("lxml.etree")
    fastkml = pytest.importorskip("fastkml")
    out = tmp_path / "sol.kml"
    export_solution(run_dir, "kml", None, out)
    xsd = Path(fastkml.__file__).parent / "schema" / "kml22gx.xsd"  # imports ogckml22.xsd
    schema = etree.XMLSchema(etree.parse(str(xsd)))
    ok = schema.validate(etree.parse(str(out)))
    assert ok, "\n".join(f"line {e.line}: {e.message}" for e in schema.error_log)
    doc = fastkml.KML.parse(out, strict=True, validate=True)
    (document,) = doc.features
    placemarks = [pm for folder in document.features for pm in folder.features]
    assert len(placemarks) == len(_kml_tracks(out))
    assert {s.id for s in document.styles} >= {"outage", "gnss_gap"}


def test_geojson_reads_with_the_geojson_package(run_dir: Path, tmp_path: Path) -> None:
    """The ``geojson`` package accepts the export as valid GeoJSON (RFC 7946) with one LineString and
    one Point per epoch, WGS84 longitude first."""
    geojson = pytest.importorskip("geojson")
    out = tmp_path / "sol.geojson"
    export_solution(run_dir, "geojson", None, out)
    obj = geojson.loads(out.read_text())
    assert isinstance(obj, geojson.FeatureCollection) and obj.is_valid, obj.errors()
    line, *points = obj["features"]
    assert isinstance(line.geometry, geojson.LineString) and len(line.geometry.coordinates) == 600
    assert len(points) == 600 and all(isinstance(p.geometry, geojson.Point) and p.geometry.is_valid for p in points)
    lon, lat, _ = points[0].geometry.coordinates
    assert lon == pytest.approx(7.68, abs=1e-6) and lat == pytest.approx(45.07, abs=1e-6)


def test_geojson_line_and_points_with_properties(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sol.geojson"
    export_solution(run_dir, "geojson", None, out)
    doc = json.loads(out.read_text())
    assert doc["type"] == "FeatureCollection"
    line, *points = doc["features"]
    assert line["geometry"]["type"] == "LineString" and len(line["geometry"]["coordinates"]) == 600
    assert len(points) == 600 and all(p["geometry"]["type"] == "Point" for p in points)
    p = points[250]["properties"]
    for key in ("t_gps_s", "time_utc", "h_m", "sigma_enu_m", "sigma_h_m", "v_enu_m_s", "roll_deg", "pitch_deg",
                "heading_deg", "n_sats", "gnss_available"):
        assert key in p
    assert p["gnss_available"] is False and points[0]["properties"]["gnss_available"] is True
    assert p["time_utc"] == "2024-02-08T00:01:11.000Z"  # 00:01:04 GPST + 25 s, minus GPS-UTC 18 s
    assert p["heading_deg"] == pytest.approx(np.degrees(0.8), abs=1e-4)
    lon, lat, h = points[0]["geometry"]["coordinates"]
    assert lat == pytest.approx(45.07, abs=1e-6) and lon == pytest.approx(7.68, abs=1e-6) and h == 240.0


def test_csv_header_names_units_and_rows_match(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "sol.csv"
    export_solution(run_dir, "csv", None, out)
    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0])[:6] == ["t_gps_s", "week", "sow_s", "time_utc", "lat_deg", "lon_deg"]
    assert len(rows) == 600
    assert rows[0]["week"] == "2300" and float(rows[0]["sow_s"]) == pytest.approx(345664.0)
    assert float(rows[0]["lat_deg"]) == pytest.approx(45.07, abs=1e-9)
    assert rows[250]["gnss_available"] == "0" and rows[0]["gnss_available"] == "1"


# ---------------------------------------------------------------------------------------------
# which solution


def test_forward_and_smoothed_selection(tmp_path: Path) -> None:
    fwd, smo = _columns(50, outage=None), _columns(50, outage=None)
    smo["h"] = smo["h"] + 1.0
    both = write_solution_file(tmp_path / "s" / "solution.h5", fwd, smoothed=smo)
    only = write_solution_file(tmp_path / "f" / "solution.h5", fwd)
    assert read_track(both).name == "smoothed" and read_track(both).group == "solution"
    assert read_track(both, "forward").group == "forward"
    np.testing.assert_allclose(read_track(both, "forward").cols["h"], fwd["h"])
    np.testing.assert_allclose(read_track(both).cols["h"], smo["h"])
    assert read_track(only).name == "forward" and read_track(only, "forward").group == "solution"
    with pytest.raises(InputError, match="not smoothed"):
        export_solution(only.parent, "csv", "smoothed", tmp_path / "x.csv")
    s = export_solution(both, "csv", "smoothed", tmp_path / "y.csv")
    assert s["solution"] == "smoothed" and s["rows"] == 50


def _text_file(path: Path) -> Path:
    path.write_text("not hdf5\n")
    return path


@pytest.mark.parametrize(
    ("make", "fmt", "out", "match"),
    [
        (lambda p: p / "nothing", "kml", "o.kml", "no such"),
        (lambda p: (p / "empty").mkdir() or p / "empty", "kml", "o.kml", "not a run folder"),
        (lambda p: write_solution_file(p / "t" / "solution.h5", _columns(5), kind="trial").parent, "kml", "o.kml",
         "not an insgnss solution"),
        (lambda p: _text_file(p / "bad.h5"), "pos", "o.pos", "not an HDF5"),
        (lambda p: write_solution_file(p / "r" / "solution.h5", _columns(5)).parent, "gpx", "o.gpx", "unknown export"),
        (lambda p: write_solution_file(p / "r" / "solution.h5", _columns(5)).parent, "csv", ".", "is a directory"),
        (lambda p: write_solution_file(p / "r" / "solution.h5", _columns(5)).parent, "csv", "r/solution.h5",
         "overwrite the source"),
    ],
)
def test_bad_input_is_one_line_input_error(tmp_path: Path, make, fmt: str, out: str, match: str) -> None:
    src = make(tmp_path)
    with pytest.raises(InputError, match=match) as exc:
        export_solution(src, fmt, None, tmp_path / out)
    assert "\n" not in str(exc.value)
    assert not list(tmp_path.glob("**/.*.tmp"))  # nothing partial left


# ---------------------------------------------------------------------------------------------
# the demo run


def test_demo_run_exports(demo: Path, tmp_path: Path) -> None:
    summaries = {fmt: export_solution(demo, fmt, None, tmp_path / f"demo.{fmt}") for fmt in ("kml", "geojson",
                                                                                           "pos", "csv")}
    n = summaries["pos"]["rows"]
    assert n > 1000 and summaries["csv"]["rows_written"] == n
    coords = ET.parse(tmp_path / "demo.kml").getroot().findall(f".//{{{GX_NS}}}coord")
    assert len(coords) >= 100
    ref, _ = read_reference_text(tmp_path / "demo.pos", "rtklib-pos")
    track = read_track(demo)
    a = geodetic_to_ecef(ref.columns["lat"], ref.columns["lon"], ref.columns["h"])
    b = geodetic_to_ecef(track.cols["lat"], track.cols["lon"], track.cols["h"])
    assert np.abs(a - b).max() < 1e-3
    assert summaries["geojson"]["rows_written"] <= 20_000 + 50
