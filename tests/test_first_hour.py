"""Issue 28, the first hour with one's own data: each surprise a new user met, reproduced with the
command that showed it, and the behaviour now (results never deleted, MSL heights and self-scoring
said, messages that name the key in the config's time base, the verdict first, paths typed on the
command line meaning where they were typed)."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml

from insgnss_cli.convert import Sources, convert
from insgnss_cli.nav.earth import geodetic_to_ecef
from insgnss_cli.pipeline.reference import reference_is_input
from tests.conftest import shared_file, write_config

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs"


@dataclass
class Ran:
    exit_code: int
    output: str  # stdout and stderr
    stdout: str


def cli(*args: str, cwd: Path | None = None) -> Ran:
    """``insgnss ARGS`` as a user runs it (the console entry point turns errors into one line)."""
    res = subprocess.run([sys.executable, "-m", "insgnss_cli", *args], capture_output=True, text=True,
                         cwd=cwd or ROOT)
    return Ran(res.returncode, res.stdout + res.stderr, res.stdout)


@pytest.fixture(scope="module")
def trial(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("hour") / "sample.h5"
    convert(Sources(novatel=[SAMPLE / "receiver.gps", SAMPLE / "span.gps"], adis=SAMPLE / "imu.adis"), path)
    return path


def _config(folder: Path, trial: Path, out: str = "out", **sections) -> Path:
    """The demo config on the first 150 s of the sample drive, forward only, plots off."""
    data = yaml.safe_load((ROOT / "configs" / "demo.yaml").read_text())
    data.update({"trial": str(trial), "processing": {"end_s": 150.0}, "smoother": {"enabled": False},
                 "output": {"dir": out, "rate_hz": 10, "plots": False}})
    return write_config(folder / "run.yaml", data, sections)


def _one_line_error(res: Ran, *words: str) -> str:
    assert res.exit_code == 2, res.output
    msg = res.output.strip()
    assert "Traceback" not in msg and len(msg.splitlines()) == 1, msg
    for w in words:
        assert w in msg, msg
    return msg


# 1 ------------------------------------------------------------------ results never deleted
def test_process_into_a_sweep_folder_is_refused_and_the_sweep_survives(trial, tmp_path):
    cfg = _config(tmp_path, trial, filter={"kind": "ukf"}, processing={"end_s": 100.0})
    res = cli("sweep-alpha", str(cfg), "--alpha", "1,0.5", "--workers", "1")
    assert res.exit_code == 0, res.output
    out = tmp_path / "out"
    before = sorted(p.name for p in out.iterdir())
    assert {"table.json", "table.md"} <= set(before) and any(n.startswith("alpha_") for n in before)
    res = cli("process", str(cfg))
    _one_line_error(res, "sweep-alpha", "table.json", "2 run folders", "choose another output.dir")
    assert sorted(p.name for p in out.iterdir()) == before  # nothing deleted, nothing half-written


def test_process_replaces_its_own_earlier_run(trial, tmp_path):
    cfg = _config(tmp_path, trial, processing={"end_s": 100.0})
    for _ in range(2):
        res = cli("process", str(cfg))
        assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "report.json").is_file()


# 2, 3 --------------------------------------------------------------- heights and self-scoring
def test_msl_reference_without_its_declaration_is_said(trial, tmp_path):
    # the reference 25 m up, as an MSL file read as ellipsoidal sits N below: a constant of a geoid
    # undulation's size, said once per run (forward and smoothed evaluations alike)
    cfg = _config(tmp_path, trial, reference={"path": "trial", "datum_offset_enu_m": [0.0, 0.0, 25.0]},
                  smoother={"enabled": True})
    res = cli("process", str(cfg))
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    note = [w for w in report["warnings"] if w.startswith("height:")]
    assert len(note) == 1 and "MSL" in note[0], report["warnings"]
    assert abs(float(note[0].split("constant ")[1].split(" m")[0]) + 25.0) < 1.0, note[0]
    assert "reference.height: msl" in res.output


def test_a_declared_msl_reference_is_not_doubted(trial, tmp_path):
    # the walk's case: reference.height msl given; what offset remains is the reference's datum, not
    # an undeclared MSL height
    cfg = _config(tmp_path, trial, reference={"path": "trial", "height": "msl", "geoid_undulation_m": 25.0})
    res = cli("process", str(cfg))
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert not [w for w in report.get("warnings", []) if w.startswith("height:")]


def test_a_correct_reference_gives_no_height_warning(trial, tmp_path):
    res = cli("process", str(_config(tmp_path, trial)))
    assert res.exit_code == 0, res.output
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert not [w for w in report.get("warnings", []) if w.startswith("height:")]


def test_gnss_height_msl_needs_its_undulation(trial, tmp_path):
    res = cli("process", str(_config(tmp_path, trial, gnss={"height": "msl"})))
    _one_line_error(res, "gnss.geoid_undulation_m")


def test_reference_equal_to_the_filter_input_is_recognised():
    t = 1.4e9 + np.arange(50.0)
    lat, lon, h = np.full(50, 0.7), np.full(50, 0.2), 100.0 + np.arange(50.0)
    ref = {"t": t, "lat": lat, "lon": lon, "h": h}
    r = geodetic_to_ecef(lat, lon, h)
    assert "own GNSS input" in reference_is_input(ref, t, r)
    assert reference_is_input(ref, t, r + [0.0, 0.0, 0.01]) is None  # 1 cm apart: another solution
    assert reference_is_input(ref, t + 0.5, r) is None  # other epochs


def test_drive_scored_against_its_own_gnss_input_says_so(tmp_path):
    shared_file("rtklibexplorer-gnss-imu/drive_0708/gnss_1934_sf.pos")
    res = cli("process", str(ROOT / "configs" / "rtklibexplorer-drive.yaml"),
                              "--set", "processing.end_s=120", "--set", "smoother.enabled=false",
                              "--set", "output.plots=false", "--set", f"output.dir={tmp_path / 'drive'}")
    assert res.exit_code == 0, res.output
    assert "own GNSS input" in res.output and "gnss.outages" in res.output


# 4 ------------------------------------------------------------------ alignment messages
def test_a_set_static_alignment_that_moves_names_the_keys_in_config_time(trial, tmp_path):
    cfg = _config(tmp_path, trial, alignment={"mode": "static", "static_span_s": 120.0},
                  processing={"start_s": 10.0, "end_s": 200.0})
    msg = _one_line_error(cli("process", str(cfg)), "alignment.static_span_s",
                          "alignment.mode: kinematic", "10.0–130.0 s")
    assert "1391" not in msg  # no absolute GPS seconds


def test_a_set_min_speed_never_reached_names_the_keys(trial, tmp_path):
    cfg = _config(tmp_path, trial, alignment={"mode": "static", "min_speed_m_s": 40.0})
    _one_line_error(cli("process", str(cfg)), "alignment.min_speed_m_s", "alignment.heading_deg")


def test_default_alignment_gives_way_on_a_walk_with_a_warning(tmp_path):
    walk = ROOT / "configs" / "rtklibexplorer-walk-tc.yaml"
    shared_file("rtklibexplorer-gnss-imu/walk_0827/gnss_1730.ubx")
    data = yaml.safe_load(walk.read_text())
    del data["alignment"]  # a new user's config: the defaults (static over 60 s, heading at 5 m/s)
    for k in ("imu_text", "reference_file"):
        data["trial"][k]["path"] = str((walk.parent / data["trial"][k]["path"]).resolve())
    data["trial"]["novatel"] = [str((walk.parent / p).resolve()) for p in data["trial"]["novatel"]]
    data.update({"filter": {"kind": "ekf", "coupling": "lc", "states": 15}, "processing": {"end_s": 60.0},
                 "smoother": {"enabled": False}, "output": {"dir": str(tmp_path / "walk"), "plots": False}})
    cfg = tmp_path / "walk.yaml"
    cfg.write_text(yaml.safe_dump(data))
    res = cli("process", str(cfg))
    assert res.exit_code in (0, 3), res.output
    report = json.loads((tmp_path / "walk" / "report.json").read_text())
    assert report["alignment"]["mode"] == "kinematic"
    said = " ".join(report["warnings"])
    assert "aligned kinematically" in said and "heading σ ≤ 3°" in said and "alignment.mode" in said


# 7 ------------------------------------------------------------------ units and ranges
def test_outages_outside_the_data_are_refused_with_the_unit_hint(trial, tmp_path):
    cfg = _config(tmp_path, trial, gnss={"outages": [[100000.0, 130000.0]]})  # 100–130 s, in ms
    _one_line_error(cli("process", str(cfg)), "gnss.outages", "outside the data",
                    "0–150.0 s", "ms")


def test_processing_window_after_the_data_names_the_trial_span(trial, tmp_path):
    cfg = _config(tmp_path, trial, processing={"start_s": 5000.0, "end_s": None})
    _one_line_error(cli("process", str(cfg)), "processing", "5000–end s", "span 0–")


def test_a_time_offset_in_ms_is_warned_about(trial, tmp_path):
    cfg = _config(tmp_path, trial, imu={"time_offset_s": 5.0})
    res = cli("process", str(cfg))
    assert res.exit_code in (0, 3), res.output
    assert "imu.time_offset_s = 5 s is large" in res.output and "ms" in res.output


# 6 ------------------------------------------------------------------ messages without internals
def test_tc_without_raw_observations_says_what_gives_them_and_leaves_no_folder(tmp_path):
    t = tmp_path / "ins_only.h5"
    convert(Sources(novatel=[SAMPLE / "span.gps"], adis=SAMPLE / "imu.adis"), t)
    cfg = _config(tmp_path, t, out=str(tmp_path / "tc"), filter={"coupling": "tc", "states": 17})
    data = yaml.safe_load(cfg.read_text())
    data["trial"] = {"novatel": [str(SAMPLE / "span.gps")], "adis": str(SAMPLE / "imu.adis")}  # converted: .cache
    cfg.write_text(yaml.safe_dump(data))
    msg = _one_line_error(cli("process", str(cfg)), "pseudoranges", "RXM-RAWX", "RINEX")
    assert ".cache" not in msg and not (tmp_path / "tc").exists()


def test_rtk_source_without_a_base_names_the_key_not_the_cache(tmp_path):
    res = cli("process", str(ROOT / "configs" / "demo.yaml"), "--set", "gnss.source=rtk",
              "--set", f"output.dir={tmp_path / 'rtk'}")
    msg = _one_line_error(res, "gnss.source: rtk", "/base/obs", "--base")
    assert ".cache" not in msg and not (tmp_path / "rtk").exists()


# 8 ------------------------------------------------------------------ the console
def test_console_states_the_verdict_first_and_one_timing_story(trial, tmp_path):
    res = cli("process", str(_config(tmp_path, trial)))
    assert res.exit_code == 0, res.output
    assert res.stdout.lstrip().startswith("health: ok")
    md = (tmp_path / "out" / "report.md").read_text()
    line = next(x for x in res.output.splitlines() if x.startswith("wrote "))
    sentence = line.split("files; ", 1)[1]
    assert sentence + "." in md  # the same figures in the same words
    assert "the whole command with start-up" in sentence and "× real time" in sentence


# 9 ------------------------------------------------------------------ paths
def test_set_paths_resolve_against_the_current_directory(trial, tmp_path):
    cfg_dir = tmp_path / "configs"
    cfg_dir.mkdir()
    cfg = _config(cfg_dir, trial)
    work = tmp_path / "work"
    work.mkdir()
    res = cli("process", str(cfg), "--set", "output.dir=mine", cwd=work)
    assert res.exit_code == 0, res.output
    assert (work / "mine" / "report.json").is_file() and not (cfg_dir / "mine").exists()


def test_config_doc_has_one_section_per_key():
    heads = [ln for ln in (ROOT / "docs" / "config.md").read_text().splitlines() if ln.startswith("## ")]
    assert len(heads) == len(set(heads))
    assert sum(h == "## `reference`" for h in heads) == 1 and sum("`reference`" in h for h in heads) == 2


# 10 ----------------------------------------------------------------- small texts
def test_sweep_says_forward_and_does_not_crown_a_noise_level_winner():
    from insgnss_cli.commands import batch, sweep

    def rep(north):
        return {"rms": {"position_enu_m": [0.3, north, 0.0], "velocity_enu_m_s": [0.1, 0.1, 0.0],
                        "attitude_deg": [0.1, 0.2, 0.3]}}

    points = sweep.grid([1.0, 0.5], [2.0], [0.0])
    close = [batch.Outcome("α=1", rep(0.4), None, 1.0), batch.Outcome("α=0.5", rep(0.4006), None, 1.0)]
    markdown, table = sweep.sweep_table(points, close)
    assert markdown.startswith("Forward (filter) solution") and table["solution"] == "forward"
    assert "no α is clearly better" in markdown and table["best"]["distinct"] is False
    apart = [batch.Outcome("α=1", rep(0.4), None, 1.0), batch.Outcome("α=0.5", rep(0.45), None, 1.0)]
    markdown, table = sweep.sweep_table(points, apart)
    assert "no α is clearly better" not in markdown and table["best"]["distinct"] is True


def test_help_names_every_reader():
    res = cli("--help")
    assert res.exit_code == 0 and all(w in res.output for w in ("u-blox", "RINEX", "NovAtel", "RTCM"))


def test_kml_descriptions_use_english_ordinals():
    from insgnss_cli.encode.maps import ordinal

    assert [ordinal(n) for n in (2, 3, 4, 11, 12, 13, 21, 22, 101, 111)] == [
        "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd", "101st", "111th"]


def test_messages_name_normalised_paths(trial, tmp_path):
    (tmp_path / "configs").mkdir()
    cfg = _config(tmp_path / "configs", trial, out="../out")
    res = cli("process", str(cfg))
    assert res.exit_code == 0, res.output
    assert f"wrote {tmp_path / 'out'}:" in res.output and "/../" not in res.output

