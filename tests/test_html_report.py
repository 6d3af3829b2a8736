"""report.html (evaluate/html.py): first screen, interactive plots, tables; rendered by headless Chromium."""

from __future__ import annotations

import copy
import json
import re
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
from cdp import CHROMIUM
from conftest import demo_run  # the one demo run both test files share

from insgnss_cli.errors import InputError
from insgnss_cli.evaluate.html import render_html, write_html_report
from insgnss_cli.evaluate.htmlparts import flatten
from insgnss_cli.evaluate.metrics import ErrorSeries
from insgnss_cli.evaluate.plotdata import PLOTDATA_FILE, bucket_edges, envelope, plot_data, write_plot_data

ROOT = Path(__file__).resolve().parents[1]
# Any reference that would make the page fetch something: src/href/srcset/action/poster, CSS url()/@import.
REMOTE = re.compile(r"""(?:src|href|srcset|action|poster|data)\s*=\s*["']?\s*(?:https?:)?//"""
                    r"""|url\(\s*["']?\s*(?:https?:)?//|@import""", re.IGNORECASE)


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return demo_run(tmp_path_factory)


@pytest.fixture(scope="module")
def demo_html(demo: Path) -> tuple[Path, str]:
    path = write_html_report(demo)
    return path, path.read_text(encoding="utf-8")


def _copy_run(demo: Path, dest: Path, report: dict) -> Path:
    """A run folder with the demo's solution.h5, plot data and plots and the given report.json."""
    dest.mkdir(parents=True)
    shutil.copytree(demo / "plots", dest / "plots")
    shutil.copy(demo / "solution.h5", dest / "solution.h5")
    shutil.copy(demo / PLOTDATA_FILE, dest / PLOTDATA_FILE)
    (dest / "report.json").write_text(json.dumps(report))
    return dest


# ---------------------------------------------------------------------------------------------


def _plot_json(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="plot-data">(.*?)</script>', html, re.S)
    assert m, "no plot data in the page"
    return json.loads(m.group(1))


def test_demo_report_has_summary_tables_plots_config_and_provenance(demo: Path, demo_html: tuple[Path, str]) -> None:
    path, html = demo_html
    assert path == demo / "report.html"
    report = json.loads((demo / "report.json").read_text())
    for text in ("EKF, loosely coupled, 15 states", "East position (m)", "Heading (deg)", "NEES", "Innovations",
                 "GNSS epochs with an update", "Timing", "Real-time factor (run)", "Config used", "SHA-256",
                 "insgnss 0.1.0", "Horizontal position RMS", "Healthy", "GPS week 2300", "2024-02-08 00:00:46 UTC"):
        assert text in html, text
    assert f"{report['rms']['position_enu_m'][0]:.4f}" in html
    assert f"{report['rms']['position_horizontal_m']:.3f} m" in html  # the headline figure, with its unit
    for p in sorted((demo / "plots").rglob("*.png")):  # linked, not loaded
        assert f'href="plots/{p.name}"' in html
    assert "data:image" not in html and "<img" not in html
    assert "lever_arm_m" in html  # the config text stored in solution.h5
    inputs = [line for line in html.splitlines() if "receiver.gps" in line]
    assert inputs and re.search(r"[0-9a-f]{64}", html)  # input file hashes from the trial
    assert not REMOTE.search(html), REMOTE.search(html).group(0)
    # the plot data is the run's plotdata.json, and its error series are the report's errors
    data = _plot_json(html)
    assert data == json.loads((demo / PLOTDATA_FILE).read_text())
    assert data["solution"] == "forward" and "Errors of the forward filter against the reference" in html
    e = np.array(data["pos"]["e"], dtype=float)
    assert np.nanmax(np.abs(e)) == pytest.approx(report["max"]["position_enu_m"][0], abs=1e-3)


def test_header_names_the_run_folder_not_its_temporary_build_folder(demo: Path, tmp_path: Path) -> None:
    """process builds the folder as .<name>.part-<pid> and renames it when complete (rundir.py):
    the page must name the folder the reader finds, not the one it was written in."""
    report = json.loads((demo / "report.json").read_text())
    part = _copy_run(demo, tmp_path / ".drive-1.part-4242", report)
    html = write_html_report(part).read_text()
    header = html[html.index("<header>"):html.index("</header>")]
    assert ".part-" not in header
    assert str(tmp_path / "drive-1") in header


def test_first_screen_names_the_config_file_when_the_run_recorded_it(demo: Path, tmp_path: Path) -> None:
    import h5py

    assert "configs/demo.yaml</dd>" in render_html(demo)  # process records the config it ran
    run = _copy_run(demo, tmp_path / "run", json.loads((demo / "report.json").read_text()))
    with h5py.File(run / "solution.h5", "a") as f:
        del f.attrs["config_path"]  # a run folder from before the path was recorded
    assert "path is not recorded in the run" in render_html(run)
    with h5py.File(run / "solution.h5", "a") as f:
        f.attrs["config_path"] = "/data/drives/2024-02-08/ekf.yaml"
    html = render_html(run)
    assert "<dt>Config</dt><dd>/data/drives/2024-02-08/ekf.yaml</dd>" in html


def test_missing_values_say_why_and_smoothed_and_health_render(demo: Path, tmp_path: Path) -> None:
    report = json.loads((demo / "report.json").read_text())
    report["rms"]["attitude_deg"] = [None, None, None]
    report["max"]["attitude_deg"] = [None, None, None]
    report["reasons"] = {"max.attitude_deg": "no reference attitude (RTKLIB .pos reference)"}
    smoothed = copy.deepcopy(report)
    for k in ("reasons", "alignment", "gnss", "imu", "trial"):
        smoothed.pop(k, None)
    smoothed["rms"]["position_enu_m"] = [0.123456, 0.2, 0.3]
    report["smoothed"] = smoothed
    report["health"] = {"verdict": "degraded", "max_nis": 42.5, "messages": ["NIS above the gate for 12 s"]}
    report["visibility_windows"] = [{"start_s": 10.0, "end_s": 40.0, "max_satellites": 3, "horizontal_rms_m": None}]
    report["some_new_block"] = {"answer": 42}
    run = _copy_run(demo, tmp_path / "run", report)
    html = write_html_report(run).read_text()
    assert "— (no reference attitude)" in html  # inferred: reference present, attitude null
    assert "— (no reference attitude (RTKLIB .pos reference))" in html  # the reason report.json gives
    assert "Smoothed RMS" in html and "0.1235" in html
    assert 'class="verdict degraded"' in html and "NIS above the gate for 12 s" in html and "42.5000" in html
    assert "Visibility cuts" in html and "Max satellites" in html
    assert "some_new_block.answer" in html  # in the collapsed raw fields


def test_carrier_runs_show_the_fix_rate_and_colour_the_track_by_fix_status(demo: Path, tmp_path: Path) -> None:
    n = 4000
    t = 1e9 + np.arange(n) * 0.1
    status = np.full(n, 1)
    status[1000:1003] = 2  # a short float stretch: kept although shorter than a bucket
    status[3000] = 0
    sol = {"t": t, "lat": np.full(n, 0.8) + np.arange(n) * 1e-8, "lon": np.full(n, 0.13), "h": np.full(n, 200.0),
           "sigma_pos_enu": np.full((n, 3), 0.02), "carrier_status": status}
    data = plot_data(sol, None, t[0], buckets=200)
    track = data["track"]
    assert track["status_names"] == ["fixed", "float", "none"]
    st = np.array(track["status"])
    tt = np.array(track["t"])
    assert st.max() == 2 and set(st) == {0, 1, 2}
    assert tt[st == 1].min() <= 100.0 <= tt[st == 1].max() + 0.2 and 299.8 <= tt[st == 2][0] <= 300.0
    assert len(st) <= 202
    report = json.loads((demo / "report.json").read_text())
    report["carrier"] = {"mode": "fix-and-hold", "fixed_fraction": 0.9312, "float_fraction": 0.05}
    html = write_html_report(_copy_run(demo, tmp_path / "run", report)).read_text()
    assert "fix-and-hold" in html and "93.1 % fixed, 5.0 % float" in html


def test_envelope_keeps_every_peak_and_bounds_the_points() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(720_000) / 200.0  # 1 h at 200 Hz
    y = rng.normal(0.0, 0.1, len(t))
    y[400_003] = 50.0  # a one-sample spike inside an outage
    y[100_001] = -7.0  # and one outside
    y[200_000:200_050] = np.nan
    edges = bucket_edges(t, [(2000.0, 2020.0)])
    env = envelope(t, {"y": y}, edges)
    assert len(env["t"]) <= 2 * (len(edges) + 1) and len(env["t"]) <= 13_000
    assert np.all(np.diff(env["t"]) >= 0)
    assert np.nanmax(env["y"]) == 50.0 and np.nanmin(env["y"]) == -7.0
    i = int(np.nanargmax(env["y"]))
    assert abs(env["t"][i] - 2000.015) < 0.2  # inside the outage the buckets are 20× finer
    j = int(np.nanargmin(env["y"]))
    k = np.searchsorted(edges, 500.005, side="right")
    assert edges[k - 1] <= env["t"][j] <= edges[k]  # drawn inside its own bucket
    # every bucket's extremes are those of the data in it
    idx = np.searchsorted(edges, t, side="right")
    b = np.searchsorted(edges, 1234.5, side="right")
    sel = idx == b
    kept = (env["t"] >= t[sel][0]) & (env["t"] <= t[sel][-1])
    assert np.nanmax(env["y"][kept]) == np.nanmax(y[sel]) and np.nanmin(env["y"][kept]) == np.nanmin(y[sel])


def _long_run(demo: Path, dest: Path, hours: float = 1.0, rate_hz: float = 200.0) -> Path:
    """A synthetic run folder of ``hours`` at ``rate_hz`` (solution and errors at every epoch, the
    worst case: a reference at the IMU rate) with the demo's report.json and an outage every 5 min."""
    n = int(hours * 3600 * rate_hz)
    t = 1.4e9 + np.arange(n) / rate_hz
    rng = np.random.default_rng(1)
    phase = np.arange(n) / (rate_hz * 600.0) * 2 * np.pi
    sol = {"t": t, "lat": 0.78 + 2e-4 * np.sin(phase), "lon": 0.13 + 2e-4 * np.cos(phase), "h": np.full(n, 200.0),
           "sigma_pos_enu": np.abs(rng.normal(0.5, 0.1, (n, 3))).astype(np.float32),
           "n_sats": rng.integers(4, 12, n).astype(np.int16), "gnss_available": np.ones(n, bool)}
    windows = [(t[0] + a, t[0] + a + 20.0) for a in np.arange(300.0, hours * 3600 - 30, 300.0)]
    for a, b in windows:
        sol["gnss_available"][(t >= a) & (t < b)] = False
    err = ErrorSeries(t=t, pos_enu=rng.normal(0, 0.3, (n, 3)), vel_enu=rng.normal(0, 0.02, (n, 3)),
                      att=rng.normal(0, 1e-3, (n, 3)), sigma_pos_enu=sol["sigma_pos_enu"],
                      sigma_v_enu=np.full((n, 3), 0.03, np.float32), sigma_rph=np.full((n, 3), 2e-3, np.float32),
                      t_start=float(t[0]))
    dest.mkdir(parents=True)
    report = json.loads((demo / "report.json").read_text())
    (dest / "report.json").write_text(json.dumps(report))
    write_plot_data(plot_data(sol, err, t[0], windows, [(t[0] + 100.0, t[0] + 160.0)]), dest / PLOTDATA_FILE)
    return dest


@pytest.fixture(scope="module")
def long_run(demo: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _long_run(demo, tmp_path_factory.mktemp("long") / "run")


def test_a_one_hour_200hz_report_stays_under_5_mb(long_run: Path) -> None:
    run = long_run
    size = write_html_report(run).stat().st_size
    assert size < 5e6, f"{size / 1e6:.2f} MB"
    data = json.loads((run / PLOTDATA_FILE).read_text())
    assert len(data["outages"]) == 11 and all(len(data[k]["t"]) < 13_000 for k in ("pos", "vel", "att", "state"))
    assert data["visibility"] == [[100.0, 160.0]] and data["outages"][0] == [300.0, 320.0]


def test_a_damaged_plotdata_is_said_and_the_page_still_renders(demo: Path, tmp_path: Path) -> None:
    report = json.loads((demo / "report.json").read_text())
    run = _copy_run(demo, tmp_path / "run", report)
    (run / PLOTDATA_FILE).write_text('{"pos": NaN}')
    html = render_html(run)
    assert "plotdata.json is unreadable" in html and "no interactive plots" in html
    assert 'type="application/json" id="plot-data"' not in html and "Errors against the reference" in html
    (run / PLOTDATA_FILE).unlink()
    assert "no plotdata.json in the run folder: no interactive plots" in render_html(run)


def test_no_reference_run(demo: Path, tmp_path: Path) -> None:
    report = json.loads((demo / "report.json").read_text())
    for stat in ("rms", "max", "p95"):
        report[stat] = {k: (None if not isinstance(v, list) else [None] * len(v)) for k, v in report[stat].items()}
    report["reference_available"] = False
    report["nees"] = {}
    html = write_html_report(_copy_run(demo, tmp_path / "run", report)).read_text()
    assert html.count("— (no reference)") >= 30
    assert "No reference trajectory" in html


def test_table_and_scorecard_folders(demo: Path, tmp_path: Path) -> None:
    cmp = tmp_path / "cmp"
    (cmp / "a").mkdir(parents=True)
    (cmp / "a" / "report.html").write_text("<html></html>")
    shutil.copy(demo / PLOTDATA_FILE, cmp / "a" / PLOTDATA_FILE)
    table = {
        "columns": ["a", "b"], "filters": {"a": {"kind": "ekf", "coupling": "lc", "states": 15}, "b": None},
        "metrics": {"rms.position_enu_m.east": {"label": "East position RMS (m)", "values": {"a": 0.61, "b": None}},
                    "timing.wall_s": {"label": "Wall time (s)", "values": {"a": 4.2, "b": None}}},
        "rows": ["rms.position_enu_m.east", "timing.wall_s"], "errors": {"b": "bad config"}, "reused": [],
        "output_dirs": {"a": "a", "b": "b"}, "criterion": "min horizontal RMS", "best": {"column": "a", "alpha": 1.0},
        "parameters": {"a": {"alpha": 1.0}, "b": {"alpha": 0.5}},
    }
    (cmp / "table.json").write_text(json.dumps(table))
    html = write_html_report(cmp, kind="table").read_text()
    assert "sweep-alpha" in html and "a (best)" in html and "0.6100" in html and "Table 5.5" in html
    assert "— (run failed: bad config)" in html and 'href="a/report.html"' in html
    assert 'class="sortable"' in html and 'data-v="0.61"' in html
    overlay = _plot_json(html)["overlays"][0]  # run a's horizontal error from its plotdata.json
    assert overlay["name"] == "horizontal" and [s["label"] for s in overlay["series"]] == ["a"]
    assert overlay["series"][0]["y"] == json.loads((demo / PLOTDATA_FILE).read_text())["horizontal"]["h"]
    score = tmp_path / "score"
    score.mkdir()
    card = {"batch": "ci.yaml", "thresholds": ["rms.position_enu_m[0] <= 1.0"], "passed": False, "wall_s": 3.0,
            "summary": {"runs": 2, "runs_failed": 1, "cases": 2, "passed": 1, "failed": 1},
            "runs": [{"trial": "t1", "config": "c1", "output_dir": "t1/c1", "status": "ok", "error": None, "wall_s": 1,
                      "checks": [{"threshold": "x", "value": 0.5, "passed": True, "message": ""}]},
                     {"trial": "t2", "config": "c1", "output_dir": "t2/c1", "status": "failed", "error": "boom",
                      "wall_s": 1, "checks": [{"threshold": "x", "value": None, "passed": False,
                                               "message": "run failed: boom"}]}]}
    (score / "scorecard.json").write_text(json.dumps(card))
    html = write_html_report(score, kind="auto").read_text()
    assert "FAILED" in html and "0.5000 ✓" in html and "run failed: boom" in html and 'class="sortable"' in html
    assert "<th>East position RMS ≤ 1 m</th>" in html  # the threshold in words; as written: collapsed
    assert not REMOTE.search(html)


def test_bad_folders_are_input_errors(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no such run folder"):
        render_html(tmp_path / "nope")
    with pytest.raises(InputError, match="no report.json"):
        render_html(tmp_path)
    (tmp_path / "report.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        render_html(tmp_path)
    with pytest.raises(InputError, match="unknown report kind"):
        render_html(tmp_path, kind="pdf")


# ---------------------------------------------------------------------------------------------
# Chromium (DevTools protocol, tests/cdp.py): the first screen, zoom, visible text, speed, no request

chromium_only = pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (Debian package `chromium`); "
                                   "the headless-render checks of report.html need it")


def _selftest(page_file: Path, tmp_path: Path) -> tuple[dict, list[str], float, bytes]:
    """(the page's own read-out, every URL it requested, wall seconds from navigation to ready, a
    screenshot of the first screen) at a 1280×800 viewport (templates/report.js ``__insgnss.selftest``)."""
    from cdp import Page

    with Page(tmp_path / "profile") as page:
        t = time.perf_counter()
        page.open(page_file.resolve().as_uri())
        page.wait_for("window.__insgnss && window.__insgnss.ready")
        wall = time.perf_counter() - t
        shot = page.screenshot()
        out = page.evaluate("window.__insgnss.selftest()")
        return out, page.requests(), wall, shot


def _raw_keys(report: dict) -> set[str]:
    """Every dotted key and every snake_case name of report.json (what a reader should not see)."""
    keys = set()
    for key, _ in flatten(report):
        keys |= {key} if re.search(r"[._]", key) else set()
        keys |= {part for part in re.split(r"[.\[\]]", key) if "_" in part}
    return keys


@chromium_only
def test_first_screen_zoom_visible_text_and_no_request_in_chromium(demo: Path, demo_html: tuple[Path, str],
                                                                   tmp_path: Path) -> None:
    import io

    from PIL import Image

    path, _ = demo_html
    out, requested, _, shot = _selftest(path, tmp_path)
    assert out["viewport"] == [1280, 800]
    img = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"))
    assert img.shape[:2] == (800, 1280) and len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    assert np.abs(img[20, 600].astype(int) - (0x1F, 0x3B, 0x57)).max() < 10  # the header band: the CSS applied
    # the verdict and every headline figure lie inside the first 1280×800 screen
    for probe in ("what", "verdict", "fig-horizontal", "fig-vertical", "fig-outage", "fig-nees"):
        left, top, right, bottom = out["rects"][probe]
        assert 0 <= left < right <= 1280 and 0 <= top < bottom <= 800, (probe, out["rects"][probe])
    assert "Healthy" in out["text"] and "HORIZONTAL POSITION RMS" in out["text"].upper()
    # a scripted zoom on the position-error plot sets its x range and every linked plot's
    assert out["zoom_plot"] == "pos_e"
    (b0, b1), (a0, a1), (w0, w1) = out["before"], out["after"], out["wheel"]
    assert (a0, a1) == pytest.approx(out["asked"], abs=1e-6) and a1 - a0 < 0.3 * (b1 - b0)
    assert all(r == pytest.approx([a0, a1], abs=1e-6) for _, r in out["linked"])
    assert a0 <= w0 < w1 <= a1 and w1 - w0 < 0.9 * (a1 - a0)  # the wheel handler zooms in about the cursor
    assert {"pos_e", "pos_n", "pos_u", "vel_e", "att_h", "horizontal", "sigma"} <= set(out["plots"])
    # no raw report.json key is visible: they are only in the collapsed sections
    report = json.loads((demo / "report.json").read_text())
    text = out["text"]
    seen = sorted(k for k in _raw_keys(report) if re.search(rf"(?<![\w.]){re.escape(k)}(?![\w])", text))
    assert not seen, seen
    assert "Run details (report.json fields)" in text and "ukf_cholesky_repairs" not in text
    # the page asked for nothing but itself
    assert requested and all(u.startswith(("file:", "data:", "about:")) for u in requested), requested


@chromium_only
def test_a_one_hour_report_renders_in_under_3_s(long_run: Path, tmp_path: Path) -> None:
    """The synthetic 1 h 200 Hz run (worst case: errors at every epoch): navigation to the first
    screen drawn, then every plot below it built at once (a reader scrolling builds them one by
    one), wall clock."""
    page = write_html_report(long_run)
    out, requested, wall, _ = _selftest(page, tmp_path)
    assert len(out["pending_at_ready"]) >= 10  # the plots below the first screen wait for the reader
    assert out["page_ms"] < 3000 and out["page_ms"] + out["build_all_ms"] < 3000, (out["page_ms"],
                                                                                   out["build_all_ms"], wall)
    assert out["after"] != out["before"]
    assert all(u.startswith(("file:", "data:", "about:")) for u in requested), requested


@chromium_only
def test_compare_table_sorts_by_a_clicked_column_in_chromium(tmp_path: Path) -> None:
    from cdp import Page

    values = {"a": 0.9, "b": 0.3, "c": None, "d": 0.6}
    table = {"columns": list(values), "filters": {}, "errors": {"c": "bad config"}, "reused": [], "output_dirs": {},
             "metrics": {"rms.position_enu_m.east": {"label": "East position RMS (m)", "values": values}},
             "rows": ["rms.position_enu_m.east"]}
    (tmp_path / "table.json").write_text(json.dumps(table))
    page_file = write_html_report(tmp_path, kind="table")
    order = """(() => { const t = document.querySelector('table.sortable');
        [...t.tHead.rows[0].cells].find(c => c.textContent.startsWith('East position RMS')).click();
        return [...t.tBodies[0].rows].map(r => r.cells[0].textContent); })()"""
    with Page(tmp_path / "profile") as page:
        page.open(page_file.resolve().as_uri())
        page.wait_for("window.__insgnss && window.__insgnss.ready")
        assert page.evaluate(order) == ["b", "d", "a", "c"]  # by value; the failed run (no value) last
        assert page.evaluate(order) == ["a", "d", "b", "c"]  # again: reversed


@chromium_only
def test_print_gives_a4_pages_with_every_plot(demo_html: tuple[Path, str], tmp_path: Path) -> None:
    from cdp import Page

    path, _ = demo_html
    with Page(tmp_path / "profile") as page:
        page.open(path.resolve().as_uri())
        page.wait_for("window.__insgnss && window.__insgnss.ready")
        assert page.evaluate("document.querySelectorAll('.uplot').length") < 12  # below the screen: not yet built
        pdf = page.pdf()
        assert page.evaluate("document.querySelectorAll('.uplot').length") == 12  # printing built them all
    boxes = {tuple(round(float(v)) for v in m.split()) for m in re.findall(rb"/MediaBox\s*\[([^\]]*)\]", pdf)}
    assert boxes == {(0, 0, 595, 842)}  # A4 in points
    pages = len(re.findall(rb"/Type\s*/Page[^s]", pdf))
    assert 3 <= pages <= 12, pages
