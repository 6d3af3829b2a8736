"""Usability issue: progress, config documentation, report schema, and the surprises fixed at
their source (σ floor, stale stored SPP, processing window, gap times, satellites per epoch,
comparison inset, sweep best point, run_hash.txt of process, reasons of "—" cells)."""

from __future__ import annotations

import io
import json
import math
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from insgnss_cli import progress as prog
from insgnss_cli.commands.cli import app
from insgnss_cli.config import load_config
from insgnss_cli.convert import Sources, convert
from insgnss_cli.evaluate import metrics, plots, report
from insgnss_cli.evaluate.report_schema import report_schema
from insgnss_cli.nav import earth

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs"
OUTAGE = [100.0, 130.0]


@pytest.fixture(scope="module")
def trial_h5(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("trial") / "sample.h5"
    convert(Sources(novatel=[SAMPLE / "receiver.gps", SAMPLE / "span.gps"], adis=SAMPLE / "imu.adis"), path)
    return path


def _config(folder: Path, trial: Path, name: str = "run", **extra) -> Path:
    data = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
    data.update({"trial": str(trial), "output": {"dir": f"out/{name}", "rate_hz": 50, "plots": False}}, **extra)
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def demo_run(trial_h5, tmp_path_factory):
    """The demo config with one outage, run once through pipeline.run with a progress callback."""
    from insgnss_cli.pipeline import run

    folder = tmp_path_factory.mktemp("run")
    cfg_path = _config(folder, trial_h5, gnss={**yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())["gnss"],
                                               "outages": [OUTAGE]})
    cfg, data = load_config(cfg_path)
    calls = []

    def progress(t_done, t_total, updates):
        import time

        calls.append((time.monotonic(), t_done, t_total, updates))

    res = run(cfg, yaml.safe_dump(data), progress)
    return cfg, res, calls


# ------------------------------------------------------------------------- 1 progress and JIT note
def test_progress_callback_is_rate_limited_and_ends_at_the_total(demo_run):
    _, res, calls = demo_run
    assert calls, "the filter loop never reported progress"
    t_wall = [c[0] for c in calls]
    assert all(b - a >= 0.09 for a, b in zip(t_wall[:-2], t_wall[1:-1], strict=True))  # ≤ ~10 per second
    last = calls[-1]
    assert last[1] == pytest.approx(last[2]) and last[3] == res.report["updates"]
    assert all(0.0 <= c[1] <= c[2] for c in calls)


def test_progress_is_quiet_without_a_terminal_and_draws_on_one():
    with prog.process_progress(enabled=False) as cb:
        assert cb is None
    with prog.bytes_progress(100, enabled=False) as cb:
        assert cb is None
    from rich.console import Console

    buf = io.StringIO()
    console = Console(file=buf, force_terminal=True, width=100)
    with prog.process_progress(console, enabled=True) as cb:
        cb(50.0, 100.0, 10)
    with prog.bytes_progress(2048, console, enabled=True) as cb:
        cb(1024)
    assert "filter" in buf.getvalue() and "decode" in buf.getvalue()


def test_compile_note_only_when_numba_compiles(demo_run):
    """The note comes at the first kernel numba compiles inside the block, once; kernels from the
    cache (the demo run filled it) and compiles outside the block print nothing."""
    import numba
    import numpy as np

    from insgnss_cli.nav.earth import ecef_to_geodetic

    out = io.StringIO()  # not a terminal
    with prog.compile_note(out):
        ecef_to_geodetic(np.array([[6378137.0, 0.0, 0.0]]))  # cached by the demo run: loaded, not compiled
        assert out.getvalue() == ""

        @numba.njit
        def fresh(x):
            return x + 1

        @numba.njit
        def fresh_too(x):
            return x * 2

        assert fresh(1) == 2 and fresh_too(2) == 4  # two compiles: one note
    assert out.getvalue() == "note: compiling kernels, once per install\n"

    @numba.njit
    def after(x):
        return x - 1

    assert after(1) == 0 and out.getvalue().count("note:") == 1  # outside the block: nothing
    assert prog.compile_note_text(True) == "compiling kernels, once per install"


# ------------------------------------------------------------------------- 2 config documentation
def _properties(schema: dict):
    yield from (("Config", k, v) for k, v in schema["properties"].items())
    for name, d in schema.get("$defs", {}).items():
        yield from ((name, k, v) for k, v in d.get("properties", {}).items())


def test_every_config_property_has_a_description():
    from insgnss_cli.config import Config

    missing = [f"{m}.{k}" for m, k, v in _properties(Config.model_json_schema()) if not v.get("description")]
    assert missing == []


def test_print_schema_carries_the_descriptions():
    out = CliRunner().invoke(app, ["process", "--print-schema"]).output
    schema = json.loads(out)
    mount = schema["$defs"]["ImuCfg"]["properties"]["mounting_rpy_deg"]["description"]
    assert "x right, y forward, z up" in mount and "R_z(−yaw) R_x(pitch) R_y(roll)" in mount


def test_mounting_description_matches_imu_in_body():
    """yaw = −90 maps an IMU with x forward, y left onto the body (x right, y forward), as documented."""
    from insgnss_cli.nav.frames import euler_to_C_b_l

    C = euler_to_C_b_l(0.0, 0.0, math.radians(-90.0))  # imu_in_body: dth @ C.T
    np.testing.assert_allclose(np.array([1.0, 0.0, 0.0]) @ C.T, [0.0, 1.0, 0.0], atol=1e-12)  # IMU x → forward
    np.testing.assert_allclose(np.array([0.0, 1.0, 0.0]) @ C.T, [-1.0, 0.0, 0.0], atol=1e-12)  # IMU y → left
    C = euler_to_C_b_l(0.0, 0.0, math.radians(30.0))
    assert (np.array([0.0, 1.0, 0.0]) @ C.T)[0] > 0  # yaw > 0: the IMU's y axis turns towards body x


def test_committed_config_doc_is_current():
    from insgnss_cli.configdoc import config_markdown

    committed = (ROOT / "docs" / "config.md").read_text(encoding="utf-8")
    assert committed == config_markdown(), "docs/config.md is stale: python -m insgnss_cli.configdoc > docs/config.md"
    assert CliRunner().invoke(app, ["process", "--print-config-doc"]).output == committed
    assert "`processing.start_s`" in committed and "`alignment.mode`" in committed


def test_alignment_reference_takes_position_velocity_and_attitude_from_the_reference():
    from insgnss_cli.config import AlignmentCfg, ImuCfg, imu_errors_si
    from insgnss_cli.estimation.initialize import initialize
    from insgnss_cli.estimation.measurements.lc import LcMeasurement
    from insgnss_cli.estimation.states import layout as state_layout

    lat, lon, h = math.radians(45.0), math.radians(7.0), 200.0
    t_imu = 1.0e9 + np.arange(0.0, 20.0, 0.01)
    dth, dv = np.zeros((len(t_imu), 3)), np.tile([0.0, 0.0, 9.8 * 0.01], (len(t_imu), 1))
    C = earth.C_e_l(lat, lon)
    r_ref = earth.geodetic_to_ecef(lat, lon, h)
    ref_t = t_imu[::10]
    v_ref = np.array([3.0, 4.0, 0.0])  # ENU
    r_track = r_ref + np.outer(ref_t - ref_t[0], C.T @ v_ref)
    rlat, rlon, rh = earth.ecef_to_geodetic(r_track)
    n = len(ref_t)
    reference = {"t": ref_t, "lat": rlat, "lon": rlon, "h": rh, "v_enu": np.tile(v_ref, (n, 1)),
                 "roll": np.full(n, 0.01), "pitch": np.full(n, -0.02), "heading": np.full(n, 0.5)}
    gnss_offset = C.T @ np.array([5.0, -3.0, 2.0])  # the GNSS fix is 6 m off the reference
    meas = [LcMeasurement(float(tm), r_track[round((tm - ref_t[0]) / 0.1)] + gnss_offset,
                          C.T @ np.array([0.0, 0.0, 1.0]), np.eye(3), 0.01 * np.eye(3), 8)
            for tm in (t_imu[0] + 5.0, t_imu[0] + 6.0)]
    lay = state_layout(15, "lc", consider_scale_factors=False)
    lever_ref = np.array([0.0, 1.0, 0.0])
    init = initialize(t_imu, dth, dv, meas, reference, AlignmentCfg(mode="reference"), imu_errors_si(ImuCfg()),
                      lay, np.zeros(3), lever_ref)
    t_k = t_imu[init.k_start]
    r_at = np.array([np.interp(t_k, ref_t, r_track[:, i]) for i in range(3)])
    from insgnss_cli.nav.frames import quat_to_dcm

    expected = r_at - quat_to_dcm(init.nav[6:10]) @ lever_ref
    np.testing.assert_allclose(init.nav[0:3], expected, atol=1e-3)  # not the GNSS fix 6 m away
    np.testing.assert_allclose(C @ init.nav[3:6], v_ref, atol=1e-3)  # the reference velocity, not GNSS (0, 0, 1)
    assert init.info["heading_deg"] == pytest.approx(math.degrees(0.5))
    assert init.info["position_velocity_from"] == "reference"


# ------------------------------------------------------------------------- 3 surprises
def test_sigma_floor_leaves_rtk_sigmas_alone_and_counts_what_it_raises():
    from insgnss_cli.config import GnssCfg
    from insgnss_cli.pipeline.gnss import sigma_floor_counts

    g = GnssCfg()
    assert g.pos_sigma_floor_m <= 0.005
    rtk = np.full((10, 3), 0.008)  # cm-level RTK fixed σ's
    c = sigma_floor_counts(g, rtk, np.full((10, 3), 0.05), np.ones(10, bool))
    assert c["position"] == 0 and c["position_of"] == 30 and c["velocity"] == 0
    c = sigma_floor_counts(GnssCfg(pos_sigma_floor_m=0.05, vel_sigma_floor_m_s=0.1), rtk, np.full((10, 3), 0.05),
                           np.r_[np.ones(4, bool), np.zeros(6, bool)])
    assert (c["position"], c["velocity"], c["velocity_of"]) == (30, 12, 12)


def test_report_gnss_says_how_many_sigmas_the_floors_raised(demo_run):
    floors = demo_run[1].report["gnss"]["sigma_floor_raised"]
    assert set(floors) >= {"position", "velocity", "position_of", "velocity_of"} and floors["position_of"] > 0


def test_stored_spp_with_other_settings_is_recomputed(trial_h5, tmp_path):
    from insgnss_cli.commands.spp import run_spp, write_spp
    from insgnss_cli.gnss.spp import SppConfig
    from insgnss_cli.pipeline.observations import process_spp, stored_spp_mismatch
    from insgnss_cli.store import Trial

    path = tmp_path / "with_spp.h5"
    shutil.copyfile(trial_h5, path)
    spp_cfg = SppConfig(elevation_mask_rad=math.radians(10.0), sigma_zenith_m=3.0)
    write_spp(path, run_spp(Trial(path), spp_cfg), config=spp_cfg)
    with h5py.File(path) as f:
        stored = json.loads(f["gnss/spp"].attrs["settings"])
    assert stored["sigma_zenith_m"] == 3.0 and stored["mask_deg"] == pytest.approx(10.0) and stored["systems"] is None
    cfg_default, _ = load_config(_config(tmp_path, path, "d", gnss={"source": "spp"}))
    cfg_same, _ = load_config(_config(tmp_path, path, "s", gnss={"source": "spp", "sigma_zenith_m": 3.0}))
    attrs = Trial(path)["gnss/spp"].attrs
    assert stored_spp_mismatch(attrs, cfg_same) is None
    why = stored_spp_mismatch(attrs, cfg_default)
    assert "sigma_zenith_m 3.0 (stored) vs 6.0 (config)" in why
    t = Trial(path)
    t0 = float(t["imu"]["t"][0])
    assert process_spp(t, cfg_same, t0)["spp"] == "trial /gnss/spp"
    t = Trial(path)
    info = process_spp(t, cfg_default, t0)
    assert info["spp"].startswith("computed in process") and "sigma_zenith_m" in info["spp_recomputed_because"]
    assert stored_spp_mismatch({}, cfg_default) is not None  # a group without settings is not trusted


def test_processing_window_cuts_imu_and_gnss(trial_h5, tmp_path):
    from insgnss_cli.pipeline.gnss import gnss_measurements
    from insgnss_cli.pipeline.inputs import imu_in_body
    from insgnss_cli.store import Trial

    cfg, _ = load_config(_config(tmp_path, trial_h5, processing={"start_s": 100.0, "end_s": 250.0}))
    trial = Trial(trial_h5)
    t_first = float(trial["imu"]["t"][0])
    t, dth, dv, info = imu_in_body(trial, cfg)
    assert t[0] >= t_first + 100.0 - 1e-6 and t[-1] <= t_first + 250.0 + 1e-6 and len(t) == len(dth) == len(dv)
    assert info["trial_t0"] == t_first and info["processing_window_s"] == [100.0, 250.0]
    meas, ginfo = gnss_measurements(trial, cfg, t_first, float(t[-1] - t_first))
    assert all(t_first + 100.0 <= m.t <= t_first + 250.0 for m in meas)
    assert ginfo["removed_by_processing_window"] > 0
    with pytest.raises(Exception, match="ends before it starts"):
        load_config(_config(tmp_path, trial_h5, "bad", processing={"start_s": 50.0, "end_s": 10.0}))


def test_clean_imu_increments_are_not_copied(trial_h5, tmp_path):
    """Memory: with nothing dropped, no window and no mounting rotation, the run works on the trial's
    own increment arrays (a copy would be 40 MB more at the start of a 1 h 200 Hz run)."""
    from insgnss_cli.pipeline.inputs import imu_in_body
    from insgnss_cli.store import Trial

    cfg, _ = load_config(_config(tmp_path, trial_h5))
    trial = Trial(trial_h5)
    t, dth, dv, info = imu_in_body(trial, cfg)
    if info["bridged_gaps"]:
        pytest.skip("the sample trial has gaps: bridging scales a copy")
    assert np.shares_memory(dth, trial["imu"]["dtheta"]) and np.shares_memory(dv, trial["imu"]["dvel"])
    assert "warnings" not in info


def test_gap_messages_give_week_seconds_of_week_and_utc():
    from insgnss_cli.decode.novatel import NovatelDecoder
    from insgnss_cli.timing import describe_gps_time, gps_time, gps_utc_offset_s

    text = describe_gps_time(float(gps_time(2200, 345600.0)))
    assert text == "GPS week 2200 sow 345600.000 (2022-03-09 23:59:42 UTC)"
    assert gps_utc_offset_s(float(gps_time(1930, 0.0))) == 17  # 2017-01-01 00:00:00 GPST is still 2016 UTC
    assert gps_utc_offset_s(float(gps_time(1930, 60.0))) == 18
    dec = NovatelDecoder(None)
    t = float(gps_time(2200, 1000.0)) + np.r_[np.arange(0.0, 10.0, 0.01), np.arange(12.0, 20.0, 0.01)]
    dec._clean("RAWIMUSX", t)
    msg = next(a for a in dec.report.anomalies if "gaps" in a)
    assert "GPS week 2200 sow 1009.990" in msg and "UTC)" in msg and "2.010 s long" in msg


def test_satellites_per_row_zero_in_outages_and_unused_epochs():
    from insgnss_cli.estimation.loop import satellites_per_row

    sat_t = np.r_[np.arange(0.0, 10.0), np.arange(40.0, 45.0)]  # 1 Hz, outage 10–40 s
    sat_n = np.full(len(sat_t), 7)
    sat_n[3] = 0  # an epoch that updated nothing (rejected)
    rows = np.arange(0.0, 45.0, 0.5)
    n = satellites_per_row(rows, sat_t, sat_n)
    assert n[rows == 2.5] == 7 and n[rows == 3.5] == 0 and n[rows == 9.5] == 7
    assert np.all(n[(rows >= 11.0) & (rows < 40.0)] == 0)  # held count gone after one GNSS interval
    assert n[rows == 41.0] == 7
    assert satellites_per_row(rows, np.zeros(0), np.zeros(0, int)).sum() == 0


def test_solution_n_sats_is_zero_in_an_outage(demo_run):
    cfg, res, _ = demo_run
    sol = res.solution
    t0 = float(sol["t"][0]) - (float(sol["t"][0]) - res.report["evaluation"]["t0"])
    rel = sol["t"] - t0
    inside = (rel > OUTAGE[0] + 1.5) & (rel < OUTAGE[1])
    assert inside.any() and np.all(sol["n_sats"][inside] == 0)
    assert np.all(sol["n_sats"][(rel > OUTAGE[1] + 2) & (rel < OUTAGE[1] + 20)] > 0)


def _track(n: int, dt: float, east_offset: float, speed: float = 20.0) -> dict:
    t = 1.4e9 + np.arange(n) * dt
    enu = np.column_stack([speed * (t - t[0]) + east_offset, np.zeros(n), np.zeros(n)])
    lat0, lon0 = np.radians(45.0), np.radians(7.0)
    lat, lon, h = earth.ecef_to_geodetic(earth.geodetic_to_ecef(lat0, lon0, 200.0) + enu @ earth.C_e_l(lat0, lon0))
    z = np.zeros(n)
    return {"t": t, "lat": lat, "lon": lon, "h": h, "v_enu": np.tile([speed, 0.0, 0.0], (n, 1)), "roll": z,
            "pitch": z, "heading": np.full(n, np.pi / 2), "sigma_pos_enu": np.ones((n, 3)),
            "sigma_v_enu": np.ones((n, 3)), "sigma_rph": np.ones((n, 3))}


def test_comparison_inset_is_sized_by_the_differences_not_by_time():
    ref = _track(600, 0.1, 0.0)
    a, b = _track(600, 0.1, 0.3), _track(600, 0.1, -0.2)  # 0.3 m and 0.2 m off, at 20 m/s
    a["lat"] = a["lat"].copy()
    runs = {"a": (a, metrics.errors_vs_reference(a, ref)), "b": (b, metrics.errors_vs_reference(b, ref))}
    origin = plots._origin(ref, a)
    ref_enu = plots._enu(ref, origin)
    tracks = {k: plots._enu(s, origin) for k, (s, _) in runs.items()}
    t = float(ref["t"][300])
    centre, half = plots._zoom_box(ref, ref_enu, runs, tracks, t)
    assert 0.25 <= half <= 1.0  # the 0.5 m spread is visible (a 10 s window at 20 m/s would give > 100 m)
    assert abs(centre[0] - ref_enu[300, 0]) < 0.5
    big = _track(600, 0.1, 60.0)
    runs["c"] = (big, metrics.errors_vs_reference(big, ref))
    tracks["c"] = plots._enu(big, origin)
    _, half = plots._zoom_box(ref, ref_enu, runs, tracks, t)
    assert half >= 30.0  # a 60 m difference stays inside


def test_sweep_plot_marks_the_best_point_and_labels_alpha():
    alphas = [1.0, 0.5, 0.1]
    reps = {f"alpha={a}": _report_with_east(1.0 + abs(a - 0.5)) for a in alphas}
    _, table = report.comparison_table(reps)
    fig = plots.sweep_figure(alphas, table)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "α"
    stars = [ln for ln in ax.get_lines() if ln.get_marker() == "*"]
    assert len(stars) == 1 and stars[0].get_xdata()[0] == 0.5
    table["best"] = {"column": "alpha=0.1"}
    stars = [ln for ln in plots.sweep_figure(alphas, table).axes[0].get_lines() if ln.get_marker() == "*"]
    assert stars[0].get_xdata()[0] == 0.1


def _report_with_east(east: float) -> dict:
    n = 50
    t = 1.4e9 + 10.0 + np.arange(float(n))
    pos = np.column_stack([np.full(n, east), np.full(n, 1.0), np.zeros(n)])
    ones = np.ones((n, 3))
    err = metrics.ErrorSeries(t, pos, 0.1 * ones, np.full((n, 3), np.nan), ones, ones, ones, float(t[0]))
    return report.build_report({"kind": "ukf", "coupling": "lc", "states": 15}, err, [], {"data_s": 1.0, "wall_s": 1.0},
                               t0=1.4e9)


def test_process_writes_the_run_hash_compare_checks(demo_run):
    from insgnss_cli import runhash

    cfg, res, _ = demo_run
    assert (res.out_dir / "run_hash.txt").read_text().strip() == runhash.run_hash(cfg)
    assert runhash.current_report(cfg) == json.loads((res.out_dir / "report.json").read_text())


def test_report_json_validates_against_the_published_schema(demo_run):
    jsonschema = pytest.importorskip("jsonschema")
    schema = report_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    rep = json.loads((demo_run[1].out_dir / "report.json").read_text())
    jsonschema.validate(rep, schema, cls=jsonschema.Draft202012Validator)
    assert set(rep) <= set(schema["properties"]), set(rep) - set(schema["properties"])
    bad = json.loads(json.dumps(rep))
    bad["rms"]["position_enu_m"] = [1.0, 2.0]  # a vector with a component missing
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema, cls=jsonschema.Draft202012Validator)


def test_report_schema_gives_order_and_unit_of_every_vector():
    schema = report_schema()
    rms = schema["properties"]["rms"]["properties"]
    for key, order in report.COMPONENTS.items():
        assert rms[key]["x-order"] == list(order)
    assert rms["attitude_deg"]["x-unit"] == "deg" and rms["velocity_enu_m_s"]["x-unit"] == "m/s"

    def arrays(node):
        if isinstance(node, dict):
            if node.get("type") == "array" and node.get("items", {}).get("type") == ["number", "null"]:
                yield node
            for v in node.values():
                yield from arrays(v)
        elif isinstance(node, list):
            for v in node:
                yield from arrays(v)

    vecs = list(arrays(schema))
    assert vecs and all("x-order" in v and "x-unit" in v for v in vecs)
    out = CliRunner().invoke(app, ["process", "--print-report-schema"]).output
    assert json.loads(out) == schema


def test_null_cells_say_why_in_markdown_and_console():
    from rich.console import Console

    no_ref = report.build_report({"kind": "ekf", "coupling": "lc", "states": 15}, None, [],
                                 {"data_s": 1.0, "wall_s": 1.0}, {"reference_available": False}, t0=1.4e9)
    md = report.render_markdown(no_ref)
    assert "| East position (m) | — (no reference) | — (no reference) | — (no reference) |" in md
    assert "Outage horizontal drift RMS: — (no GNSS outages in the run)" in md
    console = Console(record=True, width=200)
    console.print(report.rich_table(no_ref))
    assert "— (no reference)" in console.export_text()
    with_ref = _report_with_east(1.0)  # a reference without attitude
    with_ref["reference_available"] = True
    md = report.render_markdown(with_ref)
    assert "| Roll (deg) | — (no reference attitude) |" in md
    markdown, _ = report.comparison_table({"a": with_ref, "b": {}})
    assert "— (run failed)" in markdown and "— (no reference attitude)" in markdown


def test_runs_of_all_zero_imu_samples_are_doubted_single_zeros_are_legal():
    """A run of ≥ 10 samples with all six increments exactly 0 (a dropout filled with zeros) is found, the
    longest one; a zero axis, a single all-zero sample or a run of 9 is a legal reading."""
    from insgnss_cli.pipeline.inputs import _longest_zero_run

    rng = np.random.default_rng(3)
    dth, dv = rng.normal(0, 1e-4, (1000, 3)), rng.normal(0, 1e-2, (1000, 3)) + [0, 0, 0.049]
    dth[:, 1] = 0.0  # one axis reads exactly 0 throughout
    dth[100], dv[100] = 0.0, 0.0  # one all-zero sample
    dth[200:209], dv[200:209] = 0.0, 0.0  # 9 in a row
    assert _longest_zero_run(dth, dv) is None
    dth[500:512], dv[500:512] = 0.0, 0.0
    dth[700:740], dv[700:740] = 0.0, 0.0
    assert _longest_zero_run(dth, dv) == (700, 40)
