"""``insgnss convert --base``: a base station's observations, navigation data and position in the trial.

Real pair: GEONET 0759 (rover) and 3040 (base), RINEX 2.10, 120 epochs of 30 s
(rinex-samples/README.md: base ECEF (−3978241.958, 3382840.234, 3649900.853) m, its header ~2 m off).
Golden observation values are read from the file text by the small fixed-column reader below
(RINEX 2.11 Table A1: F14.3 + LLI + SSI per 16 columns), not by insgnss.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_file
from test_hostile_inputs import check_stderr, run

from insgnss_cli.convert import Sources, convert
from insgnss_cli.nav.earth import ecef_to_geodetic
from insgnss_cli.store import Trial

ROVER = "rinex-samples/geonet-0759/07590920.05"
BASE = "rinex-samples/geonet-3040/30400920.05"
BASE_XYZ = (-3978241.958, 3382840.234, 3649900.853)
HEADER_XYZ = (-3978242.4348, 3382841.1715, 3649902.7667)  # 3040's APPROX POSITION XYZ line
BASE_ARG = ",".join(f"{v}" for v in BASE_XYZ)


def rinex2_text_values(path: Path) -> dict[tuple[float, int, str], float]:
    """{(seconds of day, PRN, type): value} of a single-system GPS RINEX 2 file (5 values a line)."""
    lines = path.read_text().splitlines()
    end = next(i for i, ln in enumerate(lines) if "END OF HEADER" in ln)
    types = next(ln for ln in lines[:end] if "# / TYPES OF OBSERV" in ln)[6:60].split()
    out: dict = {}
    i = end + 1
    while i < len(lines):
        ep = lines[i]
        if int(ep[26:29]) > 1:  # an event (flag 2-5): the count is of header records that follow
            i += 1 + int(ep[29:32])
            continue
        sod = round(int(ep[9:12]) * 3600 + int(ep[12:15]) * 60 + float(ep[15:26]), 4)
        n = int(ep[29:32])
        sats = ep[32:68]
        i += 1
        while len(sats) < 3 * n:  # continuation lines of the satellite list
            sats += lines[i][32:68]
            i += 1
        for k in range(n):
            prn = int(sats[3 * k + 1 : 3 * k + 3])
            n_lines = (len(types) + 4) // 5
            rec = "".join(ln.ljust(80) for ln in lines[i : i + n_lines])
            i += n_lines
            for j, name in enumerate(types):
                field = rec[80 * (j // 5) + 16 * (j % 5) :][:14]
                if field.strip():
                    out[(sod, prn, name)] = float(field)
    return out


@pytest.fixture(scope="module")
def pair(tmp_path_factory) -> Trial:
    out = tmp_path_factory.mktemp("base") / "rb.h5"
    src = Sources(novatel=[shared_file(ROVER + "o"), shared_file(ROVER + "n")], base=[shared_file(BASE + "o")],
                  base_position=BASE_ARG)
    convert(src, out)
    return Trial(out)


def assert_base_is_the_file(trial: Trial, path: Path, n_epochs: int) -> None:
    """/base/obs holds every code and phase value of the RINEX 2 file ``path``, on its ``n_epochs`` epochs."""
    golden = {k: v for k, v in rinex2_text_values(path).items() if k[2][0] in "CPL"}
    assert len(trial["base/epochs"]) == n_epochs
    obs = trial["base/obs"]
    sod = np.asarray(obs["t"]) % 86400.0
    # RINEX 2 GPS: C1 with L1 → C1C, P2 with L2 → C2W; adr = −(RINEX phase)
    pairs = {b"C1C": ("C1", "L1"), b"C2W": ("P2", "L2")}
    got = {}
    for s, p, code, psr, adr in zip(sod.round(4), obs["prn"], obs["signal"], obs["psr"], obs["adr"], strict=True):
        c, ph = pairs[bytes(code)]
        if math.isfinite(psr):
            got[(float(s), int(p), c)] = float(psr)
        if math.isfinite(adr):
            got[(float(s), int(p), ph)] = -float(adr)
    assert len(golden) > 2000
    assert got.keys() == golden.keys()
    worst = max(abs(got[k] - v) for k, v in golden.items())
    assert worst < 5e-4  # F14.3 resolution: 1 mm / 1e-3 cycle


def test_base_observations_are_the_file_values(pair):
    """GEONET 3040: every L1/C1/L2/P2 value of 30400920.05o, 120 epochs."""
    assert_base_is_the_file(pair, shared_file(BASE + "o"), 120)


def test_yamatogawa_master_as_base(capsys, tmp_path):
    """goGPS yamatogawa: u-blox rover (203 epochs, 1 Hz) and its master (193 epochs, C1 P2 L1 L2 S1 S2)."""
    d = "rinex-samples/gogps-yamatogawa/yamatogawa_"
    code, _, err = run(capsys, "convert", shared_file(d + "rover.obs"), shared_file(d + "rover.nav"),
                       "--base", shared_file(d + "master.obs"), "-o", tmp_path / "y.h5")
    assert code == 0, err
    t = Trial(tmp_path / "y.h5")
    assert_base_is_the_file(t, shared_file(d + "master.obs"), 193)
    assert len(t["gnss/epochs"]) == 203 and t.decode_report["base"]["common_epochs"] == 193
    pos = t["base/position"]  # README: header position (−3749943.5172, 3683398.2394, 3600629.5295) m
    assert pos.attrs["source"] == "rinex-header"
    np.testing.assert_array_equal(pos["r_e"][0], (-3749943.5172, 3683398.2394, 3600629.5295))


def test_ubx_base_and_its_dropped_groups(capsys, tmp_path):
    """A UBX base (here the walk's own log): its RXM-RAWX rows are /base/obs, its NAV-PVT is said to be dropped."""
    ubx = shared_file("rtklibexplorer-gnss-imu/walk_0827/gnss_1730.ubx")
    code, _, err = run(capsys, "convert", ubx, "--base", ubx, "--base-position-llh", "35.0,139.0,50", "-o",
                       tmp_path / "u.h5")
    assert code == 0, err
    warnings = check_stderr(err, code)
    assert any("/gnss/pos (536 rows)" in w and "not kept" in w for w in warnings), warnings
    t = Trial(tmp_path / "u.h5")
    for k in ("t", "system", "prn", "signal", "psr", "adr", "doppler", "cn0", "locktime"):
        np.testing.assert_array_equal(t["base/obs"][k], t["gnss/obs"][k], err_msg=k)
    np.testing.assert_array_equal(t["base/epochs"]["t"], t["gnss/epochs"]["t"])


def test_base_position_given_and_trial_layout(pair):
    pos = pair["base/position"]
    assert pos.attrs["source"] == "given"
    np.testing.assert_array_equal(pos["r_e"][0], BASE_XYZ)
    assert pos["sigma_m"][0] == 0.0
    assert len(pair["gnss/epochs"]) == 120 and len(pair["base/epochs"]) == 120
    assert pair.decode_report["base"]["common_epochs"] == 120


def test_base_navigation_merged_once(tmp_path):
    """The base's nav file joins the rover's ephemerides: rows of both, each (system, PRN, toe) once."""
    rover_only = tmp_path / "r.h5"
    convert(Sources(novatel=[shared_file(ROVER + "o"), shared_file(ROVER + "n")]), rover_only)
    both = tmp_path / "rb.h5"
    convert(Sources(novatel=[shared_file(ROVER + "o"), shared_file(ROVER + "n")],
                    base=[shared_file(BASE + "o"), shared_file(BASE + "n")], base_position=BASE_ARG), both)
    base_nav = tmp_path / "b.h5"
    convert(Sources(novatel=[shared_file(BASE + "n")]), base_nav)
    a, b, m = (Trial(p)["gnss/ephemeris"] for p in (rover_only, base_nav, both))
    keys = {(int(s), int(p), float(t)) for x in (a, b) for s, p, t in zip(x["system"], x["prn"], x["t_oe"],
                                                                            strict=True)}
    got = [(int(s), int(p), float(t)) for s, p, t in zip(m["system"], m["prn"], m["t_oe"], strict=True)]
    assert len(got) == len(set(got)) == len(keys)
    assert set(got) == keys


def test_base_position_from_rinex_header_warns(capsys, tmp_path):
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), shared_file(ROVER + "n"),
                       "--base", shared_file(BASE + "o"), "-o", tmp_path / "t.h5")
    assert code == 0, err
    warnings = check_stderr(err, code)
    assert any("APPROX POSITION XYZ" in w and "metres off" in w for w in warnings), warnings
    pos = Trial(tmp_path / "t.h5")["base/position"]
    assert pos.attrs["source"] == "rinex-header"
    np.testing.assert_array_equal(pos["r_e"][0], HEADER_XYZ)
    assert pos["sigma_m"][0] >= 2.0  # the header is ~2 m off the surveyed position
    assert np.linalg.norm(pos["r_e"][0] - BASE_XYZ) < 3 * pos["sigma_m"][0]


def test_base_position_llh_given(capsys, tmp_path):
    lat, lon, h = ecef_to_geodetic(np.array(BASE_XYZ))
    arg = f"{math.degrees(lat):.10f},{math.degrees(lon):.10f},{h:.4f}"
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), "--base", shared_file(BASE + "o"),
                       "--base", shared_file(BASE + "n"), "--base-position-llh", arg, "-o", tmp_path / "t.h5")
    assert code == 0, err
    pos = Trial(tmp_path / "t.h5")["base/position"]
    assert pos.attrs["source"] == "given" and pos["sigma_m"][0] == 0.0
    assert np.linalg.norm(pos["r_e"][0] - BASE_XYZ) < 1e-3  # 1e-10° ≈ 1e-5 m, 1e-4 m in height


@pytest.mark.parametrize("max_epochs", [1000, 40])
def test_base_position_from_spp_average(capsys, tmp_path, monkeypatch, max_epochs):
    """No header position (zeros, as many writers leave it): the base's own SPP averaged, within its σ·3
    (all 120 epochs, or 40 spread over them as a long base file would be)."""
    from insgnss_cli import basestation

    monkeypatch.setattr(basestation, "SPP_AVERAGE_MAX_EPOCHS", max_epochs)
    text = shared_file(BASE + "o").read_text().splitlines(keepends=True)
    zero = f"{0.0:14.4f}" * 3
    text = [f"{zero:<60}APPROX POSITION XYZ\n" if "APPROX POSITION XYZ" in ln else ln for ln in text]
    base = tmp_path / "3040_nohdr.05o"
    base.write_text("".join(text))
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), shared_file(ROVER + "n"), "--base", base,
                       "-o", tmp_path / "t.h5")
    assert code == 0, err
    warnings = check_stderr(err, code)
    n = min(max_epochs, 120)
    assert any("single-point fixes" in w and f"of {n} epochs" in w for w in warnings), warnings
    pos = Trial(tmp_path / "t.h5")["base/position"]
    assert pos.attrs["source"] == "spp-average" and pos.attrs["epochs_tried"] == n
    assert pos.attrs["epochs_averaged"] > 0.9 * n
    sigma = float(pos["sigma_m"][0])
    assert sigma >= 3.0
    err_m = float(np.linalg.norm(pos["r_e"][0] - BASE_XYZ))
    assert err_m < 3 * math.sqrt(3) * sigma, (err_m, sigma)


@pytest.mark.parametrize(("extra", "needle"), [
    (["--base-position", BASE_ARG, "--base-position-llh", "35,135,50"], "not both"),
    (["--base-position", "1,2"], "three comma-separated numbers"),
    (["--base-position", "1,2,nan"], "three comma-separated numbers"),
    (["--base-position", "1000,2000,3000"], "physical range"),
    (["--base-position", "0,0,0"], "physical range"),  # the Earth's centre: no geodetic height to test
    (["--base-position-llh", "35.7,139.5,1e6"], "physical range"),
    (["--base-position-llh", "135.7,39.5,50"], "outside ±90°"),
])
def test_bad_base_position_options(capsys, tmp_path, extra, needle):
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), "--base", shared_file(BASE + "o"), *extra,
                       "-o", tmp_path / "t.h5")
    assert code == 2
    check_stderr(err, code)
    assert needle in err and "--base-position" in err, err
    assert not (tmp_path / "t.h5").exists()


def test_base_without_common_epoch_names_both_spans(capsys, tmp_path):
    master = shared_file("rinex-samples/gogps-yamatogawa/yamatogawa_master.obs")
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), "--base", master, "-o", tmp_path / "t.h5")
    assert code == 2
    check_stderr(err, code)
    assert "no common epoch" in err and "rover GPS week 1316" in err and "base GPS week 1565" in err, err


def test_base_without_observations(capsys, tmp_path):
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), "--base", shared_file(BASE + "n"),
                       "-o", tmp_path / "t.h5")
    assert code == 2
    check_stderr(err, code)
    assert "no GNSS observations in the base files" in err and "30400920.05n" in err


def test_moving_base_without_position_is_refused(capsys, tmp_path):
    """The sample drive's receiver as a base: its SPP fixes move by hundreds of metres, no average is a position."""
    log = Path(__file__).resolve().parents[1] / "sample_logs" / "receiver.gps"
    code, _, err = run(capsys, "convert", log, "--base", log, "-o", tmp_path / "t.h5")
    assert code == 2
    check_stderr(err, code)
    assert "not a static station" in err and "--base-position" in err
    code, _, err = run(capsys, "convert", log, "--base", log, "--base-position-llh", "45,7,300", "-o",
                       tmp_path / "t.h5")
    assert code == 0, err  # a NovAtel RANGE base with a given position
    t = Trial(tmp_path / "t.h5")
    np.testing.assert_array_equal(t["base/obs"]["psr"], t["gnss/obs"]["psr"])


def test_base_position_without_base(capsys, tmp_path):
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), "--base-position", BASE_ARG,
                       "-o", tmp_path / "t.h5")
    assert code == 2
    assert "need --base" in err


def test_info_shows_the_base(capsys, pair):
    import json

    from insgnss_cli.nav.earth import geodetic_to_ecef

    code, out, err = run(capsys, "info", pair.path, "--json")
    assert code == 0, err
    base = json.loads(out)["base"]
    assert base["n"] == 120 and base["rows"] == len(pair["base/obs"]) and base["systems"] == ["GPS"]
    assert base["signals"] == ["C1C", "C2W"] and base["common_epochs_with_rover"] == 120
    assert base["duration_s"] == pytest.approx(3569.996, abs=1e-6)  # 00:00:00.000 … 00:59:29.996 in the file
    p = base["position"]
    assert p["source"] == "given" and p["sigma_m"] == 0.0 and p["r_e"] == list(BASE_XYZ)
    r = geodetic_to_ecef(math.radians(p["lat_deg"]), math.radians(p["lon_deg"]), p["h_m"])
    assert np.linalg.norm(np.asarray(r) - BASE_XYZ) < 1e-3
    code, out, err = run(capsys, "info", pair.path)
    assert code == 0 and "base position: ECEF (-3978241.958, 3382840.234, 3649900.853) m" in out
    assert "source given" in out and "base: 120 epochs" in out
