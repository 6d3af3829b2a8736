"""report.json contract, report.md layout, comparison tables, console table and plots."""

from __future__ import annotations

import json

import numpy as np
import pytest
from matplotlib.figure import Figure
from rich.console import Console

from insgnss_cli.evaluate import metrics, plots, report
from insgnss_cli.evaluate.metrics import ErrorSeries
from insgnss_cli.nav import earth

T0 = 1.4e9
FILTER = {"kind": "ekf", "coupling": "lc", "states": 15}
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RNG = np.random.default_rng(7)


def _errors(n: int = 200, east: float = 1.0, attitude: bool = False) -> ErrorSeries:
    """1 Hz errors from T0 + 10 s: constant east and north position error, a ramp in up."""
    t = T0 + 10.0 + np.arange(float(n))
    pos = np.column_stack([np.full(n, east), np.full(n, -2.0), 0.01 * np.arange(n)])
    vel = np.column_stack([np.full(n, 0.1), np.full(n, 0.2), np.zeros(n)])
    att = np.radians(np.tile([0.1, -0.2, 1.5], (n, 1))) if attitude else np.full((n, 3), np.nan)
    ones = np.ones((n, 3))
    return ErrorSeries(t, pos, vel, att, 2.0 * ones, 0.1 * ones, np.radians(ones), float(t[0]))


def _report(errors: ErrorSeries, **kw) -> dict:
    drifts = metrics.outage_drift(errors, [(T0 + 60, T0 + 70), (T0 + 5000, T0 + 5010)])
    return report.build_report(
        FILTER, errors, drifts, {"data_s": 3600.0, "wall_s": 4.0}, kw.pop("extra", None), t0=T0, **kw
    )


def _is_num(x: object) -> bool:
    return isinstance(x, float | int) and not isinstance(x, bool)


def test_report_json_contract_types_and_nulls(tmp_path):
    rep = _report(_errors(), extra={"alignment": {"method": "coarse", "heading_deg": 12.0}})
    json_path, md_path = report.write_report(rep, tmp_path)
    text = json_path.read_text()
    loaded = json.loads(text)
    assert loaded == rep and text == json.dumps(rep, sort_keys=True, indent=2) + "\n" and "NaN" not in text

    assert loaded["filter"] == FILTER and type(loaded["filter"]["states"]) is int
    for section, key in (("rms", "position_enu_m"), ("rms", "velocity_enu_m_s"), ("max", "position_enu_m")):
        assert len(loaded[section][key]) == 3 and all(_is_num(v) for v in loaded[section][key])
    assert loaded["rms"]["attitude_deg"] == [None, None, None]  # the reference has no attitude
    assert loaded["rms"]["position_enu_m"][:2] == pytest.approx([1.0, 2.0])
    assert loaded["max"]["position_enu_m"][2] == pytest.approx(1.99)

    first, empty = loaded["outages"]
    assert {"start_s", "end_s", "max_horizontal_drift_m", "max_vertical_drift_m"} <= set(first)
    assert (first["start_s"], first["end_s"]) == (60.0, 70.0)  # relative to t0
    assert first["max_horizontal_drift_m"] == pytest.approx(np.sqrt(5.0))
    assert first["max_vertical_drift_m"] == pytest.approx(0.6)
    assert empty["max_horizontal_drift_m"] is None and empty["max_vertical_drift_m"] is None and empty["note"]
    assert loaded["outage_horizontal_drift_rms_m"] == pytest.approx(np.sqrt(5.0))
    assert loaded["timing"] == {"data_s": 3600.0, "wall_s": 4.0, "realtime_factor": 900.0}
    assert loaded["alignment"]["method"] == "coarse"
    assert loaded["nees"]["attitude"]["mean"] is None and loaded["nees"]["position"]["dof"] == 3

    md = md_path.read_text()
    for label, _ in report.TABLE_ROWS:
        assert f"| {label} |" in md
    assert md.index("East position (m)") < md.index("Heading (deg)") < md.index("3D position (m)")
    assert "## GNSS outages" in md and "| 1 | 60.0000 | 70.0000 |" in md


def test_report_statistics_skip_and_innovations():
    n = 7
    innov = {
        "t": T0 + 10.0 + np.arange(float(n)),
        "kind": np.array([b"pos_e"] * 4 + [b"pos_n"] * 3, dtype="S8"),
        "prn": np.full(n, -1),
        "value": np.zeros(n),
        "sigma": np.ones(n),
        "normalized": np.ones(n),
        "accepted": np.array([True, False, True, True, True, True, False]),
    }
    rep = _report(_errors(attitude=True), skip_s=100.0, innovations=innov)
    assert rep["rms"]["attitude_deg"] == pytest.approx([0.1, 0.2, 1.5])
    assert rep["evaluation"]["epochs"] == 100 and rep["max"]["position_enu_m"][2] == pytest.approx(1.99)
    assert rep["p95"]["position_enu_m"][2] == pytest.approx(np.percentile(0.01 * np.arange(100, 200), 95))
    assert rep["rms"]["position_3d_m"] == pytest.approx(np.sqrt(5.0 + np.mean((0.01 * np.arange(100, 200)) ** 2)))
    # skip_s counts from the first solution epoch (T0 + 10): all innovations fall in the skipped part
    assert rep["gating"] == {"tested": 0, "accepted": 0, "rejected": 0}
    rep = _report(_errors(attitude=True), innovations=innov)
    assert rep["gating"] == {"tested": 7, "accepted": 5, "rejected": 2}
    assert rep["innovations"]["pos_e"]["accepted_fraction"] == pytest.approx(0.75)
    with pytest.raises(ValueError, match="rms"):
        _report(_errors(), extra={"rms": {}})


def test_skip_past_the_end_says_nothing_was_evaluated(tmp_path):
    """output.skip_s longer than the run: every statistic is null and report.json's reasons, the md
    cells, the console and the HTML report's null cells say that skip_s exceeds the run — not "no
    reference velocity" or "not available"."""
    from insgnss_cli.evaluate.reasons import null_reason

    rep = _report(_errors(attitude=True), skip_s=500.0)
    assert rep["evaluation"]["epochs"] == 0 and rep["rms"]["position_enu_m"] == [None] * 3
    why = "nothing evaluated: output.skip_s = 500 s exceeds the run (199.0 s of solution compared with the reference)"
    assert rep["reasons"] == {"rms": why, "max": why, "p95": why, "nees": why}
    _, md_path = report.write_report(rep, tmp_path)
    md = md_path.read_text()
    assert md.count(f"— ({why})") >= 3 * len(report.TABLE_ROWS)
    tables = md[: md.index("## GNSS outages")]  # outage drift is not subject to skip_s
    assert "no reference" not in tables and "not available" not in tables
    for path in ("rms.velocity_enu_m_s", "max.attitude_deg", "p95.position_enu_m", "nees"):
        assert null_reason(rep, path) == why
        assert null_reason({k: rep[k] for k in ("rms", "max", "p95", "nees")}, path, parent=rep) == why  # smoothed
    console = Console(width=400, record=True)
    console.print(report.rich_table(rep))
    assert "exceeds the run" in console.export_text()
    assert "reasons" not in _report(_errors(attitude=True), skip_s=100.0)


def test_report_without_reference_is_all_null():
    rep = report.build_report(FILTER, None, [], {"data_s": 10.0, "wall_s": 0.0}, t0=T0)
    assert rep["rms"]["position_enu_m"] == [None] * 3 and rep["max"]["position_enu_m"] == [None] * 3
    assert rep["outages"] == [] and rep["outage_horizontal_drift_rms_m"] is None
    assert rep["timing"]["realtime_factor"] is None
    json.dumps(rep, allow_nan=False)


def test_comparison_table_columns_equal_the_reports(tmp_path):
    reports = {"ekf_lc": _report(_errors(east=1.0, attitude=True)), "ukf_lc": _report(_errors(east=3.0))}
    reports["ukf_lc"]["filter"]["kind"] = "ukf"
    markdown, table = report.comparison_table(reports)
    assert table["columns"] == ["ekf_lc", "ukf_lc"]
    where = {  # metric key -> (report section, field, component index)
        "rms.position_enu_m.east": ("rms", "position_enu_m", 0),
        "rms.position_enu_m.north": ("rms", "position_enu_m", 1),
        "rms.position_enu_m.up": ("rms", "position_enu_m", 2),
        "rms.velocity_enu_m_s.east": ("rms", "velocity_enu_m_s", 0),
        "rms.velocity_enu_m_s.north": ("rms", "velocity_enu_m_s", 1),
        "rms.velocity_enu_m_s.up": ("rms", "velocity_enu_m_s", 2),
        "rms.attitude_deg.roll": ("rms", "attitude_deg", 0),
        "rms.attitude_deg.pitch": ("rms", "attitude_deg", 1),
        "rms.attitude_deg.heading": ("rms", "attitude_deg", 2),
        "outage_horizontal_drift_rms_m": ("outage_horizontal_drift_rms_m", None, None),
        "timing.wall_s": ("timing", "wall_s", None),
    }
    assert list(table["metrics"]) == list(where)
    for key, (section, field, i) in where.items():
        for name, rep in reports.items():
            expected = rep[section] if field is None else rep[section][field]
            expected = expected if i is None else expected[i]
            assert table["metrics"][key]["values"][name] == expected
    assert table["metrics"]["rms.position_enu_m.east"]["values"] == {"ekf_lc": 1.0, "ukf_lc": 3.0}
    assert table["metrics"]["rms.attitude_deg.roll"]["values"]["ukf_lc"] is None
    lines = markdown.splitlines()
    assert lines[0] == "| Metric | ekf_lc | ukf_lc |" and len(lines) == 2 + len(where)
    assert "| East position RMS (m) | 1.0000 | 3.0000 |" in lines
    md_path, json_path = report.write_table(markdown, table, tmp_path)
    assert json.loads(json_path.read_text()) == table and md_path.read_text() == markdown


def test_rich_table_rows():
    table = report.rich_table(_report(_errors()))
    assert table.row_count == len(report.TABLE_ROWS) and len(table.columns) == 4
    console = Console(record=True, width=140)
    console.print(table)
    text = console.export_text()
    assert "East position (m)" in text and "1.0000" in text and "EKF LC, 15 states" in text


# ---------------------------------------------------------------------------------------------
# plots


def _track(n: int, dt: float, east_offset: float) -> dict:
    t = np.arange(n) * dt
    enu = np.column_stack([100.0 * np.sin(0.02 * t) + east_offset, 100.0 * np.cos(0.02 * t), np.zeros(n)])
    v_enu = 2.0 * np.column_stack([np.cos(0.02 * t), -np.sin(0.02 * t), np.zeros(n)])
    lat0, lon0 = np.radians(45.0), np.radians(7.0)
    lat, lon, h = earth.ecef_to_geodetic(earth.geodetic_to_ecef(lat0, lon0, 200.0) + enu @ earth.C_e_l(lat0, lon0))
    ones = np.ones((n, 3))
    return {
        "t": T0 + t, "lat": lat, "lon": lon, "h": h, "v_enu": v_enu,
        "roll": np.zeros(n), "pitch": np.zeros(n), "heading": np.mod(0.02 * t, 2 * np.pi),
        "sigma_pos_enu": ones, "sigma_v_enu": 0.1 * ones, "sigma_rph": 0.01 * ones,
        "gyro_bias": 1e-5 * RNG.normal(size=(n, 3)), "accel_bias": 1e-3 * RNG.normal(size=(n, 3)),
        "gyro_scale": 1e-4 * ones, "n_sats": np.full(n, 8, dtype=np.int16), "gnss_available": np.ones(n, bool),
    }  # fmt: skip


def _assert_pngs(paths, names):
    assert sorted(p.name for p in paths) == sorted(names)
    for p in paths:
        data = p.read_bytes()
        assert len(data) > 1000 and data[:8] == PNG_MAGIC


def test_time_series_helper_shades_the_outages():
    fig = Figure()
    ax = fig.subplots()
    t = np.arange(100.0)
    outages = [(10.0, 20.0), (50.0, 55.5)]
    spans = plots.time_series_axes(ax, {"e": (t, np.sin(t))}, sigma=(t, np.ones(100)), spans=outages, ylabel="m")
    assert spans == outages
    rects = [p for p in ax.patches if p.get_width() < 50]
    assert [(r.get_x(), r.get_x() + r.get_width()) for r in rects] == outages
    assert ax.get_ylabel() == "m"


def test_plot_run_comparison_and_sweep_write_pngs(tmp_path):
    reference = _track(300, 1.0, 0.0)
    sol_a, sol_b = _track(1500, 0.2, 1.0), _track(1500, 0.2, -2.5)
    sol_b["lat"] = sol_b["lat"] + np.where(np.abs(sol_b["t"] - T0 - 200.0) < 5, 1e-5, 0.0)  # 64 m north jump
    err_a, err_b = metrics.errors_vs_reference(sol_a, reference), metrics.errors_vs_reference(sol_b, reference)
    assert abs(plots.worst_stretch({"a": (sol_a, err_a), "b": (sol_b, err_b)}) - (T0 + 200.0)) <= 5.0
    innov = {
        "t": T0 + np.arange(0.0, 299.0), "kind": np.array([b"pos_e", b"vel_n"] * 149 + [b"pos_u"], dtype="S8"),
        "prn": np.full(299, -1), "value": np.zeros(299), "sigma": np.ones(299),
        "normalized": RNG.normal(size=299), "accepted": RNG.uniform(size=299) > 0.1,
    }  # fmt: skip
    outages = metrics.outage_drift(err_a, [(T0 + 60, T0 + 70), (T0 + 120, T0 + 140)])

    run_dir = tmp_path / "run" / "plots"
    written = plots.plot_run(sol_a, reference, err_a, innov, outages, run_dir, t0=T0)
    _assert_pngs(
        written,
        ["trajectory.png", "position_error.png", "velocity_error.png", "attitude_error.png"]
        + ["sensor_errors.png", "innovations.png"],
    )
    assert not list(run_dir.glob("*.tmp"))  # atomic writes leave no temporaries

    cmp_dir = tmp_path / "cmp"
    written = plots.plot_comparison({"a": (sol_a, err_a), "b": (sol_b, err_b)}, reference, cmp_dir, outages, t0=T0)
    names = ["trajectory", "latlon_error", "position_error", "velocity_error", "attitude_error"]
    _assert_pngs(written, [f"comparison_{n}.png" for n in names])

    alphas = [1.0, 0.5, 0.1]
    reps = {f"alpha={a}": _report(_errors(east=1.0 + a)) for a in alphas}
    _, table = report.comparison_table(reps)
    _assert_pngs(plots.plot_sweep(alphas, table, tmp_path / "sweep"), ["sweep_alpha.png"])


def test_markdown_lists_estimated_parameters_and_isbs():
    """filter.estimate values and the TC inter-system biases appear in report.md with their σ,
    an unobservable axis marked as such."""
    from insgnss_cli.evaluate.report import render_markdown

    rep = report.build_report({"kind": "ekf", "coupling": "tc", "states": 17}, None, [],
                              {"data_s": 10.0, "wall_s": 1.0}, t0=0.0)
    rep["estimated"] = {"lever_arm": {"value": [0.5, 1.2, 0.8], "sigma": [0.03, 0.04, 0.4], "unit": "m",
                                      "observable": [True, True, False]}, "notes": ["a note"]}
    rep["gnss"] = {"isb_estimated_m": {"GALILEO": {"value": 2.97, "sigma": 0.075}}}
    md = render_markdown(rep)
    assert "| lever_arm | 0.5 ± 0.03, 1.2 ± 0.04, 0.8 ± 0.4 (not observable) | m |" in md
    assert "| inter-system bias GALILEO | 2.970 ± 0.075 | m |" in md and "- a note" in md
