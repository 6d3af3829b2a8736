"""Block-wise text reading (decode/text.py): the same rows, counts, line numbers and errors whatever
the block size, and the simulator's KF-GINS text files read back to the simulated values."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import shared_file

from insgnss_cli.decode import text
from insgnss_cli.errors import InputError
from insgnss_cli.simulate.run import run_scenario, simulate
from insgnss_cli.simulate.scenario import Scenario
from insgnss_cli.yamlio import parse_model

WEEK = 2300
SMALL_BLOCK = 256  # bytes: a few lines per block, so every case crosses block boundaries


@pytest.fixture
def small_blocks(monkeypatch):
    monkeypatch.setattr(text, "CHUNK_BYTES", SMALL_BLOCK)


def _imu_lines(n: int, seed: int = 0) -> tuple[np.ndarray, list[str]]:
    rng = np.random.default_rng(seed)
    rows = np.column_stack((100000.0 + 0.005 * np.arange(n), rng.normal(0, 1e-4, (n, 3)), rng.normal(0, 1e-3, (n, 3))))
    return rows, [f"{r[0]:.3f} " + " ".join(repr(float(v)) for v in r[1:]) for r in rows]


def test_blocks_give_exact_values_and_line_numbers(tmp_path, small_blocks) -> None:
    rows, lines = _imu_lines(300)
    body = ["# header", *lines[:100], "", "   ", *lines[100:200], "% a comment in the middle", *lines[200:]]
    path = tmp_path / "imu.txt"
    path.write_text("\r\n".join(body) + "\r\n")  # CR LF line ends too
    imu, report = text.read_kf_gins_imu(path, WEEK)
    assert len(imu) == 300 and report["rows"] == 300 and report["lines_read"] == len(body)
    assert report["skipped"] == {"comment": 2, "blank": 2}
    # repr() round-trips: the parsed values are the very floats written (Python's float())
    np.testing.assert_array_equal(imu["dtheta"], rows[:, 1:4] @ text.C_FRD_TO_RFU.T)
    np.testing.assert_array_equal(imu["t"], WEEK * 604800.0 + np.round(rows[:, 0], 3))


@pytest.mark.parametrize("bad_line, message", [
    ("100001.000 1 2 3 4 5", "expected 7 columns, found 6"),
    ("100001.000 1 2 3 4 5 6 7", "expected 7 columns, found 8"),
    ("100001.000 1 2 x 4 5 6", "not a number in column 4: 'x'"),
    ("100001.000,1,2,3,4,5,6", r"expected 7 columns, found 1 \(whitespace-separated\)"),
])
def test_bad_line_in_a_later_block_is_named(tmp_path, small_blocks, bad_line, message) -> None:
    _, lines = _imu_lines(200)
    lines[150] = bad_line
    path = tmp_path / "imu.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=message) as err:
        text.read_kf_gins_imu(path, WEEK)
    assert err.value.where == f"{path}:151" and "\n" not in str(err.value)


def test_csv_wrong_separator_names_the_expected_one(tmp_path) -> None:
    path = tmp_path / "imu_sf.csv"
    path.write_text("1751000000.0 0 0 1 0 0 0 0 0 0 0\n" * 3)
    with pytest.raises(InputError, match=r"expected 7 or 11 columns, found 1 \(','-separated\)") as err:
        text.read_rtklibexplorer_imu(path)
    assert err.value.where == f"{path}:1"


def test_logger_csv_partial_lines_and_offsets_across_blocks(tmp_path, small_blocks) -> None:
    lines = [f"0.000,0.000,1.000,0.000,0.000,{i % 7:.3f},{1000 + 10 * i}" for i in range(60)]
    raw = ("3,1000\n" + "\n".join(lines) + "\n0.1,0.2").encode()
    path = tmp_path / "imu.csv"
    path.write_bytes(raw)
    tab = text._read_table(path, lambda first, header: text._Layout((7, 11), ",", partial_ends=True), need_ends=True)
    assert tab.skipped == {"partial": 2} and len(tab.data) == 60 and tab.total == 62
    np.testing.assert_array_equal(tab.data[:, 6], 1000 + 10 * np.arange(60))
    ends = np.cumsum([len(s) + 1 for s in raw.decode().split("\n")])
    np.testing.assert_array_equal(tab.ends, ends[1:61])  # byte offset after each complete line
    np.testing.assert_array_equal(tab.numbers, np.arange(2, 62))


def test_rtklib_pos_calendar_times_across_blocks(tmp_path, small_blocks) -> None:
    row = "40.0966268 -105.1474483 1601.474 1 21 0.01 0.02 0.03 0 0 0 0.0 0.0"
    body = "".join(f"2025/07/08 19:34:{s:06.3f} {row}\n" for s in np.arange(0.0, 30.0, 0.25))
    path = tmp_path / "sol.pos"
    path.write_text("%  GPST  latitude(deg) longitude(deg) height(m)\n" + body)
    pos, _, report = text.read_rtklib_pos(path)
    assert len(pos) == 120 and report["duplicates"] == 0
    np.testing.assert_allclose(np.diff(pos["t"]), 0.25, atol=1e-6)


@pytest.mark.parametrize("name, fmt", [("drive_0708/imu_1934.csv", "rtklibexplorer"),
                                       ("walk_0827/imu_1730_sf.csv", "rtklibexplorer"),
                                       ("drive_0708/gnss_1934_sf.pos", "rtklib-pos")])
def test_real_logs_read_the_same_in_small_blocks(monkeypatch, name, fmt) -> None:
    """The logger's raw CSV (cut first/last lines, time tag by byte offset) and an RTKLIB .pos:
    4 kB blocks give the very groups and report of one 2 MB block."""
    path = shared_file(f"rtklibexplorer-gnss-imu/{name}")
    read = text.read_imu_text if fmt == "rtklibexplorer" else text.read_gnss_text
    whole, report = read(path, fmt)
    monkeypatch.setattr(text, "CHUNK_BYTES", 4096)
    blocks, report_blocks = read(path, fmt)
    assert report_blocks == report and path.stat().st_size > 10 * 4096
    a, b = ({"imu": whole}, {"imu": blocks}) if fmt == "rtklibexplorer" else (whole, blocks)
    for g in a:
        assert a[g].attrs == b[g].attrs
        for col, values in a[g].columns.items():
            np.testing.assert_array_equal(b[g][col], values)


# ---------------------------------------------------------------------------------------------
# Simulator: KF-GINS text outputs

SCENARIO = {
    "seed": 3,
    "start": {"lat_deg": 30.5, "lon_deg": 114.3, "h_m": 20.0, "heading_deg": 40.0},
    "motion": [{"kind": "static", "duration_s": 5}, {"kind": "accelerate", "to_speed_m_s": 8, "duration_s": 5},
               {"kind": "turn", "rate_deg_s": 10, "duration_s": 5}],
    "outputs": {"adis": False, "trial": False, "rinex": False, "kf_gins": True},
}


@pytest.fixture(scope="module")
def kf_gins_run(tmp_path_factory):
    sc = parse_model(Scenario, SCENARIO, "test")
    out = tmp_path_factory.mktemp("kfsim") / "run"
    run_scenario(sc, out)
    return out, simulate(sc)


def test_simulated_kf_gins_text_reads_back(kf_gins_run) -> None:
    out, sim = kf_gins_run
    week = int(sim.truth.t[0] // 604800)
    imu, rep = text.read_imu_text(out / "kf_gins_imu.txt", "kf-gins", week)
    assert rep["rows"] == len(sim.truth.t) and not rep["gaps"]
    np.testing.assert_allclose(imu["t"], sim.truth.t, rtol=0, atol=1e-9)  # 9 decimals of the second
    np.testing.assert_allclose(imu["dtheta"], sim.dtheta_b, rtol=1e-10, atol=1e-20)  # 11 significant digits
    np.testing.assert_allclose(imu["dvel"], sim.dvel_b, rtol=1e-10, atol=1e-20)
    groups, _ = text.read_gnss_text(out / "kf_gins_gnss.txt", "kf-gins", week)
    pos, fix = groups["gnss/pos"], sim.spp["status"] < 3
    assert len(pos) == int(np.count_nonzero(fix)) > 10
    np.testing.assert_allclose(pos["lat"], sim.spp["lat"][fix], rtol=0, atol=1e-12)  # 1e-10 deg
    np.testing.assert_allclose(pos["sigma_enu"], sim.spp["sigma_enu"][fix], atol=5e-5)
    ref, _ = text.read_reference_text(out / "kf_gins_truth.nav", "kf-gins-nav")
    k = slice(None, None, 20)  # 200 Hz IMU, 10 Hz reference
    np.testing.assert_allclose(ref["heading"], sim.truth.heading[k], atol=1e-9)
    np.testing.assert_allclose(ref["v_enu"], sim.truth.v_enu[k], atol=1e-6)


def test_input_record_is_kept_only_while_the_file_is_unchanged(tmp_path) -> None:
    import hashlib
    import os

    from insgnss_cli.store import input_record

    path = tmp_path / "imu.txt"
    path.write_bytes(b"1 0 0 0 0 0 0\n")
    first = input_record(path)
    assert first["sha256"] == hashlib.sha256(b"1 0 0 0 0 0 0\n").hexdigest() and input_record(path) == first
    path.write_bytes(b"2 0 0 0 0 0 0\n")  # same size, new content and modification time
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert input_record(path)["sha256"] == hashlib.sha256(b"2 0 0 0 0 0 0\n").hexdigest()
