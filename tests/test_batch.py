"""Batch commands: compare, sweep-alpha and score on the sample drive; local pool vs Dask cluster.

The generic machinery is tested with EKF configs; the tests named ``test_ukf_*`` need the UKF.
"""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from insgnss_cli import runhash
from insgnss_cli.commands import batch, compare, score, sweep
from insgnss_cli.commands.cli import app
from insgnss_cli.config import load_config
from insgnss_cli.convert import Sources, convert
from insgnss_cli.errors import InputError
from insgnss_cli.evaluate.report import report_value

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs"


# ---------------------------------------------------------------------------------------------
# fixtures and helpers


@pytest.fixture(scope="module")
def trial_h5(tmp_path_factory) -> Path:
    """The sample drive converted once into a trial file."""
    path = tmp_path_factory.mktemp("trial") / "sample.h5"
    convert(Sources(novatel=[SAMPLE / "receiver.gps", SAMPLE / "span.gps"], adis=SAMPLE / "imu.adis"), path)
    return path


def write_config(folder: Path, name: str, template: str, trial: Path | dict, **extra) -> Path:
    """configs/<template> on ``trial``, output in folder/out/<name>, no per-run plots."""
    data = yaml.safe_load((ROOT / "configs" / template).read_text())
    output = {"dir": f"out/{name}", "rate_hz": 50, "plots": False}
    data.update({"trial": trial if isinstance(trial, dict) else str(trial), "output": output}, **extra)
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def invoke(*args: object) -> int:
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


def assert_columns_equal_reports(table: dict, out_dirs: dict[str, Path]) -> None:
    """Every table value is the value in that column's own report.json."""
    assert table["columns"] == list(out_dirs)
    for name, out in out_dirs.items():
        rep = read_json(out / "report.json")
        assert table["filters"][name] == rep["filter"]
        for key, metric in table["metrics"].items():
            assert metric["values"][name] == report_value(rep, key), (name, key)


def without_timings(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: without_timings(v) for k, v in obj.items() if k != "wall_s"}
    if isinstance(obj, list):
        return [without_timings(v) for v in obj]
    return obj


# ---------------------------------------------------------------------------------------------
# batch machinery


def test_run_jobs_keeps_order_and_survives_a_bad_config(trial_h5, tmp_path):
    cfg_path = write_config(tmp_path, "lc", "demo.yaml", trial_h5)
    _, data = load_config(cfg_path)
    jobs = [
        batch.Job(name, batch.with_values(data, {"output.dir": f"out/{name}", "gnss.pos_sigma_floor_m": floor}),
                  str(tmp_path))
        for name, floor in (("a", 0.05), ("bad", "not a number"), ("b", 0.5))
    ]
    outcomes = batch.run_jobs(jobs, workers=2)
    assert [o.name for o in outcomes] == ["a", "bad", "b"]
    assert [o.ok for o in outcomes] == [True, False, True]
    assert "gnss.pos_sigma_floor_m" in outcomes[1].error and "\n" not in outcomes[1].error
    assert (tmp_path / "out" / "a" / runhash.RUN_HASH_FILE).is_file()


def test_run_hash_follows_config_and_input_content(tmp_path):
    trial = tmp_path / "t.h5"
    trial.write_bytes(b"one")
    cfg = batch.config_from_mapping({"trial": "t.h5"}, tmp_path, "cfg")
    h = runhash.run_hash(cfg)
    assert runhash.run_hash(batch.config_from_mapping({"trial": str(trial)}, tmp_path, "cfg")) == h
    assert runhash.run_hash(batch.config_from_mapping({"trial": "t.h5", "filter": {"states": 27}}, tmp_path, "c")) != h
    trial.write_bytes(b"two")
    assert runhash.run_hash(cfg) != h


def test_workers_must_be_positive():
    with pytest.raises(batch.InputError, match="--workers"):
        batch.run_jobs([batch.Job("a", {}, ".")], workers=0)


# ---------------------------------------------------------------------------------------------
# compare


def test_compare_table_equals_each_report_and_reuses_results(trial_h5, tmp_path):
    lc = write_config(tmp_path, "lc", "demo.yaml", trial_h5)
    tc = write_config(tmp_path, "tc", "ekf-tc-17.yaml", trial_h5)
    out = tmp_path / "cmp"
    assert invoke("compare", lc, tc, "-o", out, "--workers", 2, "--set", "gnss.outages=[[333, 363]]") == 0
    table = read_json(out / "table.json")
    dirs = {"EKF LC 15": tmp_path / "out" / "lc", "EKF TC 17": tmp_path / "out" / "tc"}
    assert_columns_equal_reports(table, dirs)
    assert table["rows"][-2:] == ["outage_horizontal_drift_rms_m", "timing.wall_s"]
    assert all(v is not None for v in table["metrics"]["outage_horizontal_drift_rms_m"]["values"].values())
    assert (out / "table.md").read_text().startswith("| Metric | EKF LC 15 | EKF TC 17 |")
    assert len(list((out / "plots").glob("comparison_*.png"))) == 5
    assert table["reused"] == []

    # unchanged: both reused, nothing run again; a changed config runs again
    stamp = {n: (d / "report.json").stat().st_mtime_ns for n, d in dirs.items()}
    assert invoke("compare", lc, tc, "-o", out, "--set", "gnss.outages=[[333, 363]]") == 0
    assert read_json(out / "table.json")["reused"] == ["EKF LC 15", "EKF TC 17"]
    assert stamp == {n: (d / "report.json").stat().st_mtime_ns for n, d in dirs.items()}
    assert invoke("compare", lc, tc, "-o", out, "--workers", 1) == 0  # outages differ now: both run
    table = read_json(out / "table.json")
    assert table["reused"] == [] and table["metrics"]["outage_horizontal_drift_rms_m"]["values"]["EKF LC 15"] is None
    assert_columns_equal_reports(table, dirs)


def test_compare_matrix_expands_and_fits_states(trial_h5, tmp_path):
    cfg = write_config(tmp_path, "m", "demo.yaml", trial_h5,
                       compare={"filter.coupling": ["lc", "tc"], "gnss.source": ["spp"]})
    assert invoke("compare", cfg, "--workers", 2) == 0
    out = tmp_path / "out" / "m"  # the config's output.dir holds the table; each combination a folder in it
    table = read_json(out / "table.json")
    assert_columns_equal_reports(table, {"EKF LC 15": out / "ekf_lc_15", "EKF TC 17": out / "ekf_tc_17"})
    assert [f["states"] for f in table["filters"].values()] == [15, 17]
    assert len(list((out / "plots").glob("comparison_*.png"))) == 5


def test_matrix_names_and_state_mapping():
    base = {"trial": "x.h5", "filter": {"kind": "ekf", "states": 27}, "gnss": {"source": "spp"}}
    runs = compare.matrix(base, {"filter.kind": ["ekf", "ukf"], "filter.coupling": ["lc", "tc"],
                                 "gnss.pos_sigma_floor_m": [0.1]})
    assert [name for name, _ in runs] == ["EKF LC 27", "EKF TC 29", "UKF LC 27", "UKF TC 29"]
    assert [m["filter"]["states"] for _, m in runs] == [27, 29, 27, 29]
    assert all(m["gnss"]["pos_sigma_floor_m"] == 0.1 for _, m in runs)
    two = compare.matrix(base, {"gnss.pos_sigma_floor_m": [0.1, 1.0]})
    assert [name for name, _ in two] == [f"EKF LC 27, gnss.pos_sigma_floor_m={v}" for v in ("0.1", "1.0")]
    assert compare.slug(two[0][0]) == "ekf_lc_27_gnss.pos_sigma_floor_m_0.1"


def test_compare_refuses_two_configs_with_one_output_dir(trial_h5, tmp_path):
    a = write_config(tmp_path, "a", "demo.yaml", trial_h5)
    b = tmp_path / "b.yaml"
    b.write_text(a.read_text())
    with pytest.raises(batch.InputError, match="both write to output.dir"):
        compare.plan([a, b])


# ---------------------------------------------------------------------------------------------
# score


def test_threshold_parser():
    t = score.parse_threshold("  rms.position_enu_m[0]<=1.0 ")
    assert (t.path, t.index, t.op, t.limit) == ("rms.position_enu_m", 0, "<=", 1.0)
    assert t.text == "rms.position_enu_m[0]<=1.0"
    assert score.parse_threshold("outage_horizontal_drift_rms_m > -2.5e-1").limit == -0.25
    for bad in ("rms.x == 1", "__import__('os').system('true') < 1", "rms.x <= 1 or 1", "rms[0][1] < 1", "x < y",
                "1 < rms.x", "rms.x <="):
        with pytest.raises(ValueError, match="is not"):
            score.parse_threshold(bad)
    rep = {"rms": {"position_enu_m": [0.5, 2.0, 1.0]}, "outage_horizontal_drift_rms_m": None}
    assert score.parse_threshold("rms.position_enu_m[0] <= 1").check(rep).passed
    assert not score.parse_threshold("rms.position_enu_m.north < 2").check(rep).passed
    assert score.parse_threshold("rms.position_enu_m[1] >= 2").check(rep).passed
    missing = [score.parse_threshold(s).check(rep) for s in ("outage_horizontal_drift_rms_m <= 5",
                                                               "rms.position_enu_m[7] <= 5", "rms.nope <= 5")]
    assert not any(c.passed for c in missing)
    assert [m for c, m in zip(missing, ("not a number", "no reference", "no such metric"), strict=True)
            if m not in c.message] == []


def _batch(folder: Path, trial_h5: Path, thresholds: list[str], trials: list | None = None) -> Path:
    lc = write_config(folder, "ekf-lc", "demo.yaml", trial_h5)
    tc = write_config(folder, "ekf-tc", "ekf-tc-17.yaml", trial_h5)
    path = folder / "batch.yaml"
    spec = {"trials": trials or [f"{trial_h5.parent}/*.h5"], "configs": [lc.name, tc.name],
            "thresholds": thresholds, "overrides": ["gnss.outages=[[333, 363]]"], "output_dir": "score"}
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


THRESHOLDS = ["rms.position_enu_m[0] <= 0.6",  # fails for LC (0.80 m), passes for TC (0.49 m)
              "rms.position_enu_m.north <= 1.0", "rms.attitude_deg[2] < 1", "outage_horizontal_drift_rms_m <= 10"]


@pytest.fixture(scope="module")
def local_score(trial_h5, tmp_path_factory) -> tuple[Path, int, dict]:
    """The score batch run on the local pool: (batch file, exit code, scorecard.json)."""
    path = _batch(tmp_path_factory.mktemp("score"), trial_h5, THRESHOLDS)
    code = invoke("score", path, "--workers", 2)
    return path, code, read_json(path.parent / "score" / "scorecard.json")


def test_score_marks_exactly_the_failing_case(local_score):
    path, code, card = local_score
    assert code == 1
    assert card["summary"] == {"runs": 2, "runs_failed": 0, "cases": 8, "passed": 7, "failed": 1, "runs_diverged": 0}
    assert card["trials"] == ["sample"] and card["configs"] == ["ekf-lc", "ekf-tc"]
    suites = ET.parse(path.parent / "score" / "junit.xml").getroot()
    assert (suites.get("tests"), suites.get("failures")) == ("8", "1")
    cases = suites.findall("testsuite/testcase")
    failed = [c for c in cases if c.find("failure") is not None]
    assert len(cases) == 8 and len(failed) == 1
    assert (failed[0].get("classname"), failed[0].get("name")) == ("insgnss.score.sample.ekf-lc", THRESHOLDS[0])
    assert "fails <= 0.6" in failed[0].find("failure").get("message")
    md = (path.parent / "score" / "scorecard.md").read_text()
    assert "FAILED" in md and md.count("✗") == 1


def test_score_on_dask_cluster_equals_local_pool(local_score):
    distributed = pytest.importorskip("dask.distributed")
    path, _, card = local_score
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        code = invoke("score", path, "--scheduler", cluster.scheduler_address)
    assert code == 1
    assert without_timings(read_json(path.parent / "score" / "scorecard.json")) == without_timings(card)


def test_score_trial_that_fails_is_a_failed_case(trial_h5, tmp_path):
    broken = tmp_path / "broken.h5"
    broken.write_text("not HDF5")
    path = _batch(tmp_path, trial_h5, THRESHOLDS[1:3], trials=[broken.name])
    assert invoke("score", path, "--workers", 1) == 1
    card = read_json(tmp_path / "score" / "scorecard.json")
    assert card["summary"] == {"runs": 2, "runs_failed": 2, "cases": 4, "passed": 0, "failed": 4, "runs_diverged": 0}
    errors = [f.get("message") for f in ET.parse(tmp_path / "score" / "junit.xml").getroot().iter("failure")]
    assert len(errors) == 4 and all("run failed" in e and "not an HDF5" in e and "\n" not in e for e in errors)


def test_score_bad_batch_exits_2_with_one_line(trial_h5, tmp_path):
    path = _batch(tmp_path, trial_h5, ["rms.position_enu_m[0] = 1"])
    res = subprocess.run([sys.executable, "-m", "insgnss_cli", "score", str(path)], capture_output=True, text=True)
    assert res.returncode == 2
    assert res.stderr.count("\n") == 1 and "thresholds.0" in res.stderr and "Traceback" not in res.stderr


# ---------------------------------------------------------------------------------------------
# sweep-alpha


def test_sweep_grid_names_and_jobs(tmp_path):
    assert sweep.parse_values("1, 0.75,0.5", "--alpha") == [1.0, 0.75, 0.5]
    for bad in ("1,x", "1,1", "", "nan"):
        with pytest.raises(batch.InputError, match="--alpha"):
            sweep.parse_values(bad, "--alpha")
    points = sweep.grid([1.0, 0.5], [2.0], [0.0, 1.0])
    assert [sweep.column_name(p, False, True) for p in points] == ["α=1 κ=0", "α=1 κ=1", "α=0.5 κ=0", "α=0.5 κ=1"]
    assert points[2].dirname == "alpha_0.5_beta_2_kappa_0"
    jobs = sweep.sweep_jobs({"trial": "x.h5", "filter": {"kind": "ekf"}}, tmp_path, tmp_path, points[:2])
    assert jobs[1].config["filter"] == {"kind": "ukf", "ukf": {"alpha": 1.0, "beta": 2.0, "kappa": 1.0}}
    assert jobs[1].config["output"]["dir"] == str(tmp_path / "alpha_1_beta_2_kappa_1")


def test_sweep_table_best_and_failures():
    def rep(e, n, heading):
        return {"rms": {"position_enu_m": [e, n, 0.0], "velocity_enu_m_s": [0.1, 0.1, 0.0],
                        "attitude_deg": [0.1, 0.2, heading]}}

    points = sweep.grid([1.0, 0.5, 0.25, 0.1], [2.0], [0.0])
    outcomes = [batch.Outcome("α=1", rep(3.0, 4.0, 1.0), None, 1.0),       # horizontal 5.0
                batch.Outcome("α=0.5", rep(4.0, 3.0, 0.5), None, 1.0),     # 5.0 too, smaller heading: best
                batch.Outcome("α=0.25", None, "it broke", 0.0),
                batch.Outcome("α=0.1", rep(4.0, 3.00001, 0.1), None, 1.0)]  # within 0.1 mm: a tie, but...
    markdown, table = sweep.sweep_table(points, outcomes)
    assert table["best"]["column"] == "α=0.1" and table["best"]["alpha"] == 0.1  # ...the smallest heading wins
    assert table["rows"] == list(table["metrics"]) == list(sweep.TABLE_5_5)
    assert table["errors"] == {"α=0.25": "it broke"}
    lines = markdown.splitlines()
    assert lines[0].startswith("Forward (filter) solution")
    lines = lines[lines.index("| Metric | α=1 | α=0.5 | α=0.25 | α=0.1 |"):]
    assert [line.split("|")[1].strip() for line in lines[2:9]] == [
        "East position RMS (m)", "North position RMS (m)", "East velocity RMS (m/s)", "North velocity RMS (m/s)",
        "Roll RMS (deg)", "Pitch RMS (deg)", "Heading RMS (deg)"]
    assert "Best: **α=0.1**" in markdown and "- α=0.25: it broke" in markdown
    outcomes[3] = batch.Outcome("α=0.1", rep(4.0, 3.01, 0.1), None, 1.0)  # 6 mm worse: no tie
    assert sweep.sweep_table(points, outcomes)[1]["best"]["column"] == "α=0.5"


# ---------------------------------------------------------------------------------------------
# UKF-dependent


def test_ukf_sweep_alpha_table_and_out_of_range_points(tmp_path):
    sources = {"novatel": [str(SAMPLE / "receiver.gps"), str(SAMPLE / "span.gps")], "adis": str(SAMPLE / "imu.adis")}
    cfg = write_config(tmp_path, "sweep", "demo.yaml", sources)
    with pytest.raises(InputError, match="outside"):  # α = 2 is refused before anything runs
        invoke("sweep-alpha", cfg, "--alpha", "1,0.5,2", "--workers", 2)
    out = tmp_path / "out" / "sweep"
    assert not (out / "table.json").exists()
    assert invoke("sweep-alpha", cfg, "--alpha", "1,0.5", "--workers", 2) == 0
    table = read_json(out / "table.json")
    assert table["columns"] == ["α=1", "α=0.5"]
    assert table["rows"] == list(sweep.TABLE_5_5) and set(table["metrics"]) == set(sweep.TABLE_5_5)
    ok = {"α=1": out / "alpha_1_beta_2_kappa_0", "α=0.5": out / "alpha_0.5_beta_2_kappa_0"}
    for name, d in ok.items():
        rep = read_json(d / "report.json")
        assert rep["filter"]["kind"] == "ukf" and rep["filter"]["ukf"]["alpha"] == table["parameters"][name]["alpha"]
        assert all(m["values"][name] == report_value(rep, k) for k, m in table["metrics"].items())
        assert Path(rep["trial"]).parent == out / ".cache"  # the sources were converted once, for every point
    assert table["best"]["column"] in ok
    md = (out / "table.md").read_text()
    assert f"Best: **{table['best']['column']}**" in md
    assert (out / "plots" / "sweep_alpha.png").stat().st_size > 0
    assert (out / "report.html").stat().st_size > 0


def test_ukf_compare_matrix_of_four_filters(trial_h5, tmp_path):
    cfg = write_config(tmp_path, "four", "ekf-tc-17.yaml", trial_h5,
                       compare={"filter.kind": ["ekf", "ukf"], "filter.coupling": ["lc", "tc"]})
    assert invoke("compare", cfg, "--workers", 2) == 0
    out = tmp_path / "out" / "four"
    names = ["EKF LC 15", "EKF TC 17", "UKF LC 15", "UKF TC 17"]
    assert_columns_equal_reports(read_json(out / "table.json"), {n: out / compare.slug(n) for n in names})
