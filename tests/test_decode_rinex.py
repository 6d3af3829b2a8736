"""RINEX 2/3 observation and navigation reader, and the RINEX 3.04 writer (round trip).

Golden values are read off the files' text (the line is quoted next to each); signal counts of the
RINEX 3 files come from a deliberately naive line-by-line reference count below, not the reader.
"""

from __future__ import annotations

import datetime as dt
import gzip
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from insgnss_cli.decode.rinex import read_rinex, sniff_rinex
from insgnss_cli.encode.rinex import write_rinex_nav, write_rinex_obs
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.ephemeris import nominal_gps_ephemeris
from insgnss_cli.gnss.signals import carrier_frequency_hz
from insgnss_cli.schema import NAV_SOURCES, SYSTEMS, make_group
from tests.conftest import shared_file

GEONET_O = "rinex-samples/geonet-0759/07590920.05o"
GEONET_N = "rinex-samples/geonet-0759/07590920.05n"
TWTF = "rinex-samples/gnss-lib-py/TWTF00TWN_R_20232490000_01D_30S_MO.rnx"
BRDC = "rinex-samples/gnss-lib-py/BRDC00WRD_S_20230730000_01D_MN.rnx"
PIXEL6 = "rinex-samples/gnss-lib-py/pixel6.23o"
MIXED = "rinex-samples/gnss-lib-py/rinex_obs_mixed_types.20o"
LETTER = {"G": "GPS", "R": "GLONASS", "E": "GALILEO", "C": "BEIDOU", "J": "QZSS", "S": "SBAS"}


def gps_s(*ymdhms: float) -> float:
    y, mo, d, h, mi = (int(v) for v in ymdhms[:5])
    return (dt.datetime(y, mo, d, h, mi) - dt.datetime(1980, 1, 6)).total_seconds() + ymdhms[5]


def row(obs, system: int, prn: int, signal: bytes, epoch: int = 0) -> dict:
    sel = np.flatnonzero((obs["system"] == system) & (obs["prn"] == prn) & (obs["signal"] == signal)
                         & (obs["epoch"] == epoch))  # fmt: skip
    assert len(sel) == 1, (system, prn, signal, epoch, len(sel))
    return {k: v[sel[0]] for k, v in obs.columns.items()}


def reference_counts_v3(path: Path) -> tuple[int, Counter]:
    """Naive count of (system, signal) rows: a row per signal with a non-blank C, L or D field."""
    lines = path.read_text(encoding="latin-1").splitlines()
    types: dict[str, list[str]] = {}
    i, cur = 0, None
    while "END OF HEADER" not in lines[i]:
        if lines[i][60:].strip() == "SYS / # / OBS TYPES":
            if lines[i][0] != " ":
                cur = lines[i][0]
                types[cur] = []
            types[cur] += lines[i][7:60].split()
        i += 1
    counts: Counter = Counter()
    epochs = 0
    for ln in lines[i + 1 :]:
        if ln.startswith(">"):
            epochs += 1
        elif ln[:1] in types and ln[1:3].strip().isdigit():
            fields = [(t, ln[3 + 16 * j : 17 + 16 * j]) for j, t in enumerate(types[ln[0]])]
            present = {t[1:] for t, f in fields if t[0] in "CLD" and f.strip()}
            for ba in present:
                counts[(LETTER[ln[0]], "C" + ba)] += 1
    return epochs, counts


def reader_counts(report: dict) -> Counter:
    return Counter({(s, sig): n for s, d in report["observations"]["per_system"].items()
                    for sig, n in d["signals"].items()})  # fmt: skip


# ============================================================================== RINEX 2


def test_geonet_rinex2_obs_golden():
    groups, rep = read_rinex(shared_file(GEONET_O))
    obs, ep = groups["gnss/obs"], groups["gnss/epochs"]
    assert rep["version"] == 2.10 and rep["kind"] == "obs"
    assert rep["header"]["marker_name"] == "0759"
    assert rep["header"]["receiver"]["type"] == "TRIMBLE 5700"
    assert rep["header"]["interval_s"] == 30.0
    # " -3976219.5082  3382372.5671  3652512.9849                  APPROX POSITION XYZ"
    assert rep["approx_position_xyz_m"] == [-3976219.5082, 3382372.5671, 3652512.9849]
    assert ep.attrs["approx_position_xyz_m"] == [-3976219.5082, 3382372.5671, 3652512.9849]
    # " 05  4  2  0  0  0.0000000  0  8G 3G 7G 8G11G19G20G24G28"   (first epoch)
    # " 05  4  2  0 59 30.0050000  0  9G 1G 4G 7G11G19G20G23G24G28" (last epoch)
    assert len(ep) == 120 and rep["epochs"]["count"] == 120
    assert ep["t"][0] == gps_s(2005, 4, 2, 0, 0, 0.0)
    assert ep["t"][-1] == pytest.approx(gps_s(2005, 4, 2, 0, 59, 30.005), abs=1e-6)
    assert ep["count"][0] == 16 and ep["offset"][1] == 16
    # the file's three "                            4  1" events (header records in the body)
    assert rep["epochs"]["events"] == {"flag 4": 3}
    assert rep["skipped"] == {}
    # L1 C1 L2 P2 → C1C (L1 + C1) and C2W (L2 + P2); counted by a naive scan of the text: 948 / 924
    assert rep["observations"]["per_system"]["GPS"]["signals"] == {"C1C": 948, "C2W": 924}
    # G03, first epoch: "  55923622.160    24767686.375    43647388.2424   24767684.8224"
    g03 = row(obs, SYSTEMS["GPS"], 3, b"C1C")
    assert g03["psr"] == 24767686.375 and g03["adr"] == -55923622.160
    assert g03["phase_lock"] and g03["code_lock"] and g03["parity_known"]
    assert np.isnan(g03["doppler"]) and np.isnan(g03["cn0"]) and np.isnan(g03["locktime"])
    assert g03["freq_hz"] == 1575.42e6 and g03["t"] == ep["t"][0]
    g03l2 = row(obs, SYSTEMS["GPS"], 3, b"C2W")
    assert g03l2["psr"] == 24767684.822 and g03l2["adr"] == -43647388.242 and g03l2["freq_hz"] == 1227.60e6


def test_geonet_rinex2_nav_golden():
    groups, rep = read_rinex(shared_file(GEONET_N))
    eph = groups["gnss/ephemeris"]
    assert rep["kind"] == "nav" and rep["records"] == {"GPS": 162} and len(eph) == 162
    # "    1.1180D-08  1.4900D-08 -5.9600D-08 -5.9600D-08          ION ALPHA"
    # "    8.8060D+04  1.6380D+04 -1.9660D+05 -1.3110D+05          ION BETA"
    iono = groups["gnss/iono"].attrs
    assert iono["alpha"] == [1.118e-08, 1.49e-08, -5.96e-08, -5.96e-08]
    assert iono["beta"] == [8.806e04, 1.638e04, -1.966e05, -1.311e05]
    # " 1 05  4  2  2  0  0.0 3.966595977540D-04 1.705302565820D-12 0.000000000000D+00"
    # "    1.400000000000D+02-5.218750000000D+01 4.026596389650D-09 2.871534990340D+00"
    # "   -2.676621079440D-06 5.957618006510D-03 4.174187779430D-06 5.153636478420D+03"
    # "    5.256000000000D+05 1.061707735060D-07-2.493184817740D+00-9.313225746150D-08"
    # "   -8.571785642400D-12 1.000000000000D+00 1.316000000000D+03 0.000000000000D+00"
    # "    1.000000000000D+00 0.000000000000D+00-3.259629011150D-09 3.960000000000D+02"
    e = {k: v[0] for k, v in eph.columns.items()}
    assert e["prn"] == 1 and e["system"] == SYSTEMS["GPS"]
    assert e["af0"] == 3.966595977540e-04 and e["sqrt_a"] == 5.153636478420e03 and e["e"] == 5.957618006510e-03
    assert e["crs"] == -52.1875 and e["iode"] == 140 and e["iodc"] == 396 and e["week"] == 1316
    assert e["toe"] == 525600.0 and e["t_oe"] == 1316 * 604800.0 + 525600.0
    assert e["t_oc"] == gps_s(2005, 4, 2, 2, 0, 0.0) and e["toc"] == 6 * 86400 + 7200
    assert e["tgd"] == -3.259629011150e-09 and e["ura_m"] == 1.0 and e["health"] == 0
    assert e["nav_source"] == NAV_SOURCES["RINEX"]


# ============================================================================== RINEX 3


def test_twtf_rinex3_every_declared_signal():
    path = shared_file(TWTF)
    groups, rep = read_rinex(path)
    obs, ep = groups["gnss/obs"], groups["gnss/epochs"]
    n_epochs, ref = reference_counts_v3(path)
    assert reader_counts(rep) == ref
    assert {s for s, _ in ref} == {"GPS", "GLONASS", "GALILEO", "BEIDOU", "QZSS", "SBAS"}
    # every declared signal that carries data in the file is decoded
    declared = {(s, sig) for s, sigs in rep["declared_signals"].items() for sig in sigs}
    assert set(ref) <= declared
    # "> 2023 09 06 00 00  0.0000000  0 45" ... "> 2023 09 06 00 02  0.0000000  0 45"
    assert len(ep) == n_epochs == 5
    assert ep["t"][0] == gps_s(2023, 9, 6, 0, 0, 0.0) and ep["t"][-1] == gps_s(2023, 9, 6, 0, 2, 0.0)
    # "C01  36675141.169 7 190977074.18307        35.617 7        45.500    36675141.235 7 147675632.37707 ..."
    c01 = row(obs, SYSTEMS["BEIDOU"], 1, b"C2I")
    assert (c01["psr"], c01["adr"], c01["doppler"], c01["cn0"]) == (36675141.169, -190977074.183, 35.617, 45.5)
    assert c01["freq_hz"] == 1561.098e6
    assert row(obs, SYSTEMS["BEIDOU"], 1, b"C7I")["psr"] == 36675141.235
    # "R02  22218084.283 7 118559929.54107     -3509.002 7        42.000 ..."; header " R02 -4"
    r02 = row(obs, SYSTEMS["GLONASS"], 2, b"C1C")
    assert r02["psr"] == 22218084.283 and r02["glo_freq"] == -4 and r02["freq_hz"] == 1602e6 - 4 * 0.5625e6
    # "J02  36263624.214 6 190566695.81006      -365.635 6        40.500 ..." → QZSS PRN 194
    assert row(obs, SYSTEMS["QZSS"], 194, b"C1C")["doppler"] == -365.635
    assert set(np.unique(obs["prn"][obs["system"] == SYSTEMS["SBAS"]])) >= {132, 134, 137, 143, 144}


@pytest.mark.parametrize("rel", [PIXEL6, MIXED])
def test_phone_files_decode_every_signal(rel):
    path = shared_file(rel)
    groups, rep = read_rinex(path)
    n_epochs, ref = reference_counts_v3(path)
    assert reader_counts(rep) == ref
    assert len(groups["gnss/epochs"]) == n_epochs
    declared = {(s, sig) for s, sigs in rep["declared_signals"].items() for sig in sigs}
    assert declared == set(ref)  # every system and signal of the header has data
    assert rep["skipped"] == {} and "anomalies" not in rep


def test_pixel6_golden():
    groups, rep = read_rinex(shared_file(PIXEL6))
    obs = groups["gnss/obs"]
    # "> 2023 11 07 23 43 15.0002755  0 19"
    assert groups["gnss/epochs"]["t"][0] == pytest.approx(gps_s(2023, 11, 7, 23, 43, 15.0002755), abs=1e-6)
    # "G08  21969142.67927     -9916.83327       212.34427        43.95227  21968977.79325 ..."
    g08 = row(obs, SYSTEMS["GPS"], 8, b"C1C")
    assert (g08["psr"], g08["adr"], g08["doppler"]) == (21969142.679, 9916.833, 212.344)
    assert g08["cn0"] == np.float32(43.952)
    assert row(obs, SYSTEMS["GPS"], 8, b"C5Q")["psr"] == 21968977.793
    # " 6 R01  1 R02 -4 R03  5 R12 -1 R13 -2 R21  4    GLONASS SLOT / FRQ #" (columns shifted by one)
    assert rep["header"]["glonass_slots"] == {"1": 1, "2": -4, "3": 5, "12": -1, "13": -2, "21": 4}


def test_brdc_rinex3_nav_golden():
    groups, rep = read_rinex(shared_file(BRDC))
    eph, glo = groups["gnss/ephemeris"], groups["gnss/glonass_ephemeris"]
    # record start lines per system in the file text: E 38, C 4, G 4, J 4, R 6
    assert rep["records"] == {"GALILEO": 38, "BEIDOU": 4, "GPS": 4, "QZSS": 4, "GLONASS": 6}
    assert len(eph) == 50 and len(glo) == 6

    def first(system):
        i = np.flatnonzero(eph["system"] == system)[0]
        return {k: v[i] for k, v in eph.columns.items()}

    # "G02 2023 03 14 02 00 00-6.145141087472e-04 2.842170943040e-12 0.000000000000e+00"
    # "     1.800000000000e+05 ..." (toe) ; "    -2.071514858337e-10 0.000000000000e+00 2.253000000000e+03 ..."
    # "     2.000000000000e+00 0.000000000000e+00-1.769512891769e-08 1.000000000000e+01"
    # "     9.999000000000e+08 6.000000000000e+00"
    g = first(SYSTEMS["GPS"])
    assert g["prn"] == 2 and g["af0"] == -6.145141087472e-04 and g["t_oe"] == 2253 * 604800.0 + 180000.0
    assert g["tgd"] == -1.769512891769e-08 and g["iodc"] == 10 and g["fit_interval_h"] == 6.0 and g["ura_m"] == 2.0
    # "E01 2023 03 13 23 50 00-1.646194141358e-05 ..."; "     3.120000000000e+00 0.000000000000e+00
    #  2.328306436539e-10 2.328306436539e-10" (SISA, health, BGD E5a/E1, BGD E5b/E1)
    e = first(SYSTEMS["GALILEO"])
    assert e["prn"] == 1 and e["af0"] == -1.646194141358e-05 and e["iode"] == 31 and e["ura_m"] == 3.12
    assert e["t_oe"] == 2253 * 604800.0 + 172200.0 and e["t_oc"] == gps_s(2023, 3, 13, 23, 50, 0.0)
    assert e["tgd"] == 2.328306436539e-10 and e["tgd2"] == 2.328306436539e-10 and np.isnan(e["fit_interval_h"])
    # "C05 2023 03 14 00 00 00-3.640399081632e-04 ..."; "     1.728000000000e+05 ..." (toe, BDT);
    # "    3.432285825624e-10                    8.970000000000e+02" (BDT week 897)
    # "     2.000000000000e+00 1.000000000000e+00 0.000000000000e+00-9.400000000000e-09"
    c = first(SYSTEMS["BEIDOU"])
    assert c["prn"] == 5 and c["toe"] == 172800.0 and c["t_oe"] == (897 + 1356) * 604800.0 + 172800.0 + 14.0
    assert c["t_oc"] == gps_s(2023, 3, 14, 0, 0, 14.0) and c["week"] == 2253
    assert c["tgd"] == 0.0 and c["tgd2"] == -9.4e-09 and c["health"] == 1
    # "J02 2023 03 14 01 00 00-1.165084540844e-06 ..." ; "     4.000000000000e+00 0.000000000000e+00
    #  0.000000000000e+00 9.610000000000e+02"
    j = first(SYSTEMS["QZSS"])
    assert j["prn"] == 194 and j["af0"] == -1.165084540844e-06 and j["iodc"] == 961 and j["ura_m"] == 4.0
    # "R02 2023 03 14 00 15 00-2.314336597919e-05 0.000000000000e+00 1.728000000000e+05"
    # "     1.433783544922e+04-1.395797729492e+00 0.000000000000e+00 0.000000000000e+00"
    # "    -6.566218261719e+03 2.361273765564e+00-9.313225746155e-10-4.000000000000e+00"
    r = {k: v[0] for k, v in glo.columns.items()}
    assert r["prn"] == 2 and r["glo_freq"] == -4 and r["tau_n"] == 2.314336597919e-05
    assert r["t_b"] == gps_s(2023, 3, 14, 0, 15, 18.0)  # UTC + 18 leap seconds
    assert r["r_e"][0] == pytest.approx(1.433783544922e07, abs=1e-6)
    assert r["v_e"][1] == pytest.approx(2.361273765564e03, abs=1e-9)
    assert r["a_e"][1] == pytest.approx(-9.313225746155e-07, abs=1e-18)


# ============================================================================== round trip


def synthetic_obs(n_epochs: int = 20, seed: int = 5):
    rng = np.random.default_rng(seed)
    sats = [(SYSTEMS["GPS"], 3, [b"C1C", b"C2W", b"C5Q"]), (SYSTEMS["GPS"], 17, [b"C1C", b"C2W"]),
            (SYSTEMS["GLONASS"], 4, [b"C1C", b"C2C"]), (SYSTEMS["GALILEO"], 11, [b"C1C", b"C7Q"]),
            (SYSTEMS["BEIDOU"], 22, [b"C2I", b"C6I"]), (SYSTEMS["QZSS"], 194, [b"C1C"]),
            (SYSTEMS["SBAS"], 131, [b"C1C"])]  # fmt: skip
    rows = [(s, p, sig) for s, p, sigs in sats for sig in sigs]
    n = len(rows) * n_epochs
    system = np.tile([r[0] for r in rows], n_epochs)
    prn = np.tile([r[1] for r in rows], n_epochs)
    signal = np.tile(np.array([r[2] for r in rows], dtype="S8"), n_epochs)
    epoch = np.repeat(np.arange(n_epochs), len(rows))
    t_ep = 2250 * 604800.0 + 3600.0 + np.arange(n_epochs) * 1.0 + 0.25
    psr = np.round(rng.uniform(1.9e7, 4e7, n), 3)
    adr = np.round(-psr / 0.19 + rng.normal(0, 1e3, n), 3)
    adr[::7] = np.round(rng.uniform(-1e5, 1e5, len(adr[::7])), 3)
    dop = np.round(rng.uniform(-4000, 4000, n), 3)
    cn0 = np.round(rng.uniform(20, 55, n), 3).astype(np.float32)
    psr[5::13] = np.nan  # phase without code
    adr[3::11] = np.nan  # code without phase
    dop[4::9] = np.nan
    cn0[2::5] = np.nan
    has_l = np.isfinite(adr)
    phase_lock = has_l & (rng.random(n) > 0.1)
    parity = ~has_l | (rng.random(n) > 0.1)
    glo_freq = np.where(system == SYSTEMS["GLONASS"], 6, 0)
    freq = np.array([carrier_frequency_hz(int(s), bytes(g), int(k)) for s, g, k in zip(system, signal, glo_freq,
                                                                                      strict=True)])  # fmt: skip
    nanf = np.full(n, np.nan, np.float32)
    obs = make_group(
        "gnss/obs", {}, epoch=epoch, t=t_ep[epoch], system=system, prn=prn, glo_freq=glo_freq, signal=signal,
        freq_hz=freq, psr=psr, psr_std=nanf, doppler=dop, adr=adr, adr_std=nanf, cn0=cn0, locktime=nanf,
        status=np.zeros(n, np.uint32), phase_lock=phase_lock, code_lock=np.isfinite(psr), parity_known=parity,
        half_cycle_added=np.zeros(n, bool),
    )  # fmt: skip
    epochs = make_group("gnss/epochs", {}, t=t_ep, offset=np.arange(n_epochs) * len(rows),
                        count=np.full(n_epochs, len(rows)))  # fmt: skip
    return obs, epochs


def sorted_columns(obs) -> dict[str, np.ndarray]:
    order = np.lexsort((obs["signal"], obs["prn"], obs["system"], obs["epoch"]))
    return {k: v[order] for k, v in obs.columns.items()}


def assert_obs_equal(a, b):
    ca, cb = sorted_columns(a), sorted_columns(b)
    assert set(ca) == set(cb)
    for k in ca:
        if ca[k].dtype.kind == "f":
            np.testing.assert_allclose(ca[k], cb[k], rtol=0, atol=1e-9 if ca[k].dtype == np.float64 else 1e-4,
                                       equal_nan=True, err_msg=k)  # fmt: skip
        else:
            np.testing.assert_array_equal(ca[k], cb[k], err_msg=k)


def test_obs_round_trip_plain_gzip_hatanaka(tmp_path):
    hatanaka = pytest.importorskip("hatanaka")
    obs, epochs = synthetic_obs()
    path = tmp_path / "sim.obs"
    stats = write_rinex_obs(path, obs, epochs, {"marker_name": "SIMX", "approx_position_xyz_m": (1.0, 2.0, 3.0)})
    assert stats["rows"] == len(obs) and stats["overflow_fields"] == 0
    groups, rep = read_rinex(path)
    assert rep["version"] == 3.04 and rep["header"]["marker_name"] == "SIMX" and rep["skipped"] == {}
    assert groups["gnss/epochs"].attrs["approx_position_xyz_m"] == [1.0, 2.0, 3.0]
    assert_obs_equal(obs, groups["gnss/obs"])
    np.testing.assert_array_equal(groups["gnss/epochs"]["t"], epochs["t"])
    np.testing.assert_array_equal(groups["gnss/epochs"]["count"], epochs["count"])

    raw = path.read_bytes()
    (tmp_path / "sim.obs.gz").write_bytes(gzip.compress(raw))
    (tmp_path / "sim.crx").write_bytes(hatanaka.compress(raw, compression="none"))
    (tmp_path / "sim.crx.gz").write_bytes(hatanaka.compress(raw, compression="gz"))
    for name, how in (("sim.obs.gz", "gzip"), ("sim.crx", "hatanaka"), ("sim.crx.gz", "gzip+hatanaka")):
        g2, rep2 = read_rinex(tmp_path / name)
        assert rep2["compression"] == how
        for k, v in groups["gnss/obs"].columns.items():
            np.testing.assert_array_equal(v, g2["gnss/obs"][k], err_msg=f"{name}: {k}")
        assert sniff_rinex((tmp_path / name).read_bytes()[:4096]) == "obs"


def synthetic_nav():
    eph = nominal_gps_ephemeris(2250 * 604800.0 + 7200.0, 2, 4, seed=2)
    n = len(eph["prn"])
    eph["system"] = np.array([0, 0, 3, 3, 4, 4, 5, 0])
    eph["prn"] = np.array([1, 2, 5, 6, 7, 30, 193, 32])
    bds = eph["system"] == SYSTEMS["BEIDOU"]
    eph["toe"] = np.where(bds, (eph["t_oe"] - 14.0) % 604800.0, eph["toe"])
    eph["toc"] = eph["toe"].copy()
    eph["fit_interval_h"] = np.select([eph["system"] == 0, eph["system"] == 5], [4.0, 2.0], np.nan)
    eph["iodc"] = np.where(eph["system"] == 3, eph["iode"], eph["iodc"] + 256)
    eph["tgd2"] = np.where(np.isin(eph["system"], (3, 4)), -3.1e-9, np.nan)
    eph["nav_source"] = np.full(n, NAV_SOURCES["RINEX"])
    eph["health"] = np.array([0, 1, 0, 0, 0, 2, 0, 63])
    glo = make_group("gnss/glonass_ephemeris", {}, prn=[1, 9], glo_freq=[1, -7],
                     t_b=[2250 * 604800.0 + 6318.0, 2250 * 604800.0 + 8118.0],
                     r_e=[[1.2345678e7, -2.1e7, 5.5e6], [-1.0e7, 1.5e7, 1.9e7]],
                     v_e=[[1234.5678, -2345.678, 3000.25], [-1.5, 2.5, -3.5]], a_e=[[1e-6, -2e-6, 0.0], [0, 0, 9.3e-7]],
                     tau_n=[1.2e-5, -3.4e-6], gamma_n=[9.1e-13, 0.0], health=[0, 1], age_d=[0, 3])  # fmt: skip
    return make_group("gnss/ephemeris", {}, **eph), glo


def test_nav_round_trip(tmp_path):
    eph, glo = synthetic_nav()
    iono = {"alpha": [1.1176e-08, 7.4506e-09, -5.9605e-08, -5.9605e-08], "beta": [90112.0, 0.0, -196610.0, -65536.0]}
    path = tmp_path / "sim.nav"
    write_rinex_nav(path, eph, glo, iono)
    assert sniff_rinex(path.read_bytes()[:4096]) == "nav"
    groups, rep = read_rinex(path)
    assert rep["skipped"] == {}
    assert groups["gnss/iono"].attrs["alpha"] == iono["alpha"] and groups["gnss/iono"].attrs["beta"] == iono["beta"]
    for name, src in (("gnss/ephemeris", eph), ("gnss/glonass_ephemeris", glo)):
        got = groups[name]
        assert set(got.columns) == set(src.columns)
        for k, v in src.columns.items():
            if v.dtype.kind == "f":
                np.testing.assert_allclose(got[k], v, rtol=1e-12, atol=1e-300, equal_nan=True, err_msg=k)
            else:
                np.testing.assert_array_equal(got[k], v, err_msg=k)


def test_rinex_events_change_types_power_failure_and_cycle_slips(tmp_path):
    obs, epochs = synthetic_obs(6)
    gps_l1 = obs["system"] == SYSTEMS["GPS"]
    only = {k: v[gps_l1 & (obs["signal"] == b"C1C")] for k, v in obs.columns.items()}
    n_a = int(np.count_nonzero(only["epoch"] < 3))
    a = {k: v[only["epoch"] < 3] for k, v in only.items()}
    ep_a = {"t": epochs["t"][:3], "offset": np.arange(3) * 2, "count": np.full(3, 2)}
    write_rinex_obs(tmp_path / "a.obs", a, ep_a)
    b = {k: v[gps_l1 & (obs["epoch"] >= 3)] for k, v in obs.columns.items()}
    ep_b = {"t": epochs["t"][3:], "offset": np.arange(3) * 5, "count": np.full(3, 5)}
    write_rinex_obs(tmp_path / "b.obs", b, ep_b)
    ta = (tmp_path / "a.obs").read_text().splitlines()
    tb = (tmp_path / "b.obs").read_text().splitlines()
    types_b = [ln for ln in tb if ln.endswith("SYS / # / OBS TYPES")]
    body_b = tb[tb.index(next(ln for ln in tb if ln.endswith("END OF HEADER"))) + 1 :]
    body_a = ta[ta.index(next(ln for ln in ta if ln.endswith("END OF HEADER"))) + 1 :]
    body_a[0] = body_a[0][:31] + "1" + body_a[0][32:]  # first epoch: power failure flag
    sat_line = body_a[1]
    text = ta[: len(ta) - len(body_a)] + body_a
    text += [f"> {'':29}4{len(types_b) + 1:3d}", f"{'new types':<60}COMMENT", *types_b]
    text += [body_b[0][:31] + "6  1", sat_line]  # a cycle-slip record block
    text += body_b
    (tmp_path / "c.obs").write_text("\n".join(text) + "\n")
    groups, rep = read_rinex(tmp_path / "c.obs")
    got = groups["gnss/obs"]
    assert rep["skipped"] == {}
    assert rep["epochs"]["events"] == {"flag 4": 1} and rep["epochs"]["power_failure_flag_1"] == 1
    assert rep["epochs"]["cycle_slip_records_skipped"] == 1
    assert len(groups["gnss/epochs"]) == 6 and len(got) == n_a + len(b["prn"])
    assert set(got["signal"][got["epoch"] < 3]) == {b"C1C"}
    assert set(got["signal"][got["epoch"] >= 3]) == {b"C1C", b"C2W", b"C5Q"}


# ============================================================================== hostile input


def _variant(tmp_path: Path, rel: str, edit) -> Path:
    lines = shared_file(rel).read_text(encoding="latin-1").splitlines()
    lines = edit(lines)
    p = tmp_path / Path(rel).name
    p.write_text("\n".join(lines) + "\n", encoding="latin-1")
    return p


def _rows(rep, system=None):
    per = rep["observations"]["per_system"]
    return sum(d["rows"] for s, d in per.items() if system in (None, s))


def test_hostile_rinex3(tmp_path):
    _, base = read_rinex(shared_file(TWTF))

    def version(ls):
        ls[0] = "     9.99" + ls[0][9:]
        return ls

    _, rep = read_rinex(_variant(tmp_path, TWTF, version))
    assert rep["version_unknown"] and _rows(rep) == _rows(base) and "unknown RINEX version" in rep["warnings"][0]

    def lying(ls):  # "G   18 C1C L1C ..." → the header claims 4 GPS types: GPS records are longer
        i = next(i for i, ln in enumerate(ls) if ln.startswith("G   18"))
        ls[i] = "G    4" + ls[i][6:]
        return ls

    _, rep = read_rinex(_variant(tmp_path, TWTF, lying))
    assert rep["skipped"]["satellite record longer than the header's observation types"]["count"] == 50
    assert "GPS" not in rep["observations"]["per_system"]
    for s in ("GLONASS", "GALILEO", "BEIDOU", "QZSS", "SBAS"):
        assert _rows(rep, s) == _rows(base, s)

    def cut_epoch(ls):  # "> 2023 09 06 00 00 30.0000000  0 45" cut to "> 2023 09 06 00"
        i = ls.index("> 2023 09 06 00 00 30.0000000  0 45")
        ls[i] = ls[i][:15]
        return ls

    g, rep = read_rinex(_variant(tmp_path, TWTF, cut_epoch))
    assert rep["epochs"]["count"] == 4
    assert rep["skipped"]["damaged epoch line (cut, non-numeric or impossible date/flag)"]["count"] == 1
    assert rep["skipped"]["record of a damaged epoch"]["count"] == 45
    assert _rows(rep) == _rows(base) - 105

    def garbage(ls):
        i = ls.index("> 2023 09 06 00 01  0.0000000  0 45")
        return ls[: i + 3] + ["@@@ garbage \x01\x02 line ###"] + ls[i + 3 :]

    _, rep = read_rinex(_variant(tmp_path, TWTF, garbage))
    assert _rows(rep) == _rows(base) and sum(v["count"] for v in rep["skipped"].values()) == 1

    def non_numeric(ls):  # "C01  36675141.169 7 ..." → "C01  36675X41.169 7 ..."
        i = next(i for i, ln in enumerate(ls) if ln.startswith("C01  36675141.169"))
        ls[i] = ls[i].replace("36675141.169", "36675X41.169", 1)
        return ls

    g, rep = read_rinex(_variant(tmp_path, TWTF, non_numeric))
    assert rep["skipped"]["satellite record with a non-numeric or cut field"]["count"] == 1
    assert _rows(rep) == _rows(base) - 2
    assert not np.any((g["gnss/obs"]["system"] == SYSTEMS["BEIDOU"]) & (g["gnss/obs"]["prn"] == 1)
                      & (g["gnss/obs"]["epoch"] == 0))  # fmt: skip


def test_hostile_rinex2(tmp_path):
    def cut_epoch(ls):  # " 05  4  2  0  0 30.0000000  0  8G 3G ..." → " 05  4  2  0  0 30.00"
        i = next(i for i, ln in enumerate(ls) if ln.startswith(" 05  4  2  0  0 30.0000000"))
        ls[i] = ls[i][:21]
        return ls

    _, rep = read_rinex(_variant(tmp_path, GEONET_O, cut_epoch))
    assert rep["epochs"]["count"] == 119
    assert rep["skipped"]["line outside any epoch (unrecognised)"]["count"] == 9
    assert rep["observations"]["rows"] == 1872 - 16

    def lying(ls):  # "     4    L1    C1    L2    P2    # / TYPES OF OBSERV" → 6 types: 2 lines per satellite
        i = next(i for i, ln in enumerate(ls) if ln.endswith("# / TYPES OF OBSERV"))
        ls[i] = "     6    L1    C1    L2    P2    L5    C5" + ls[i][42:]
        return ls

    with pytest.raises(InputError, match="no usable observations") as exc:
        read_rinex(_variant(tmp_path, GEONET_O, lying))
    assert exc.value.where.startswith(str(tmp_path / "07590920.05o") + ":")

    def short(ls):  # 3 declared types: the 924 records with P2 are longer; the 24 C1-only ones still fit
        i = next(i for i, ln in enumerate(ls) if ln.endswith("# / TYPES OF OBSERV"))
        ls[i] = "     3    L1    C1    L2      " + ls[i][30:]
        return ls

    _, rep = read_rinex(_variant(tmp_path, GEONET_O, short))
    assert rep["skipped"]["satellite record longer than the header's observation types"]["count"] == 924
    assert rep["observations"]["per_system"]["GPS"]["signals"] == {"C1C": 24}


def test_nothing_usable_is_one_input_error(tmp_path):
    cases = {
        "empty.obs": b"",
        "header_only.obs": b"     3.04           OBSERVATION DATA    M                   RINEX VERSION / TYPE\n"
        b"G    4 C1C L1C D1C S1C                                      SYS / # / OBS TYPES\n"
        b"                                                            END OF HEADER\n",
        "no_end.obs": b"     3.04           OBSERVATION DATA    M                   RINEX VERSION / TYPE\n",
        "not_rinex.txt": b"hello world\n" * 10,
        "bad.gz": b"\x1f\x8b\x08\x00garbage",
        "meteo.m": b"     3.04           METEOROLOGICAL DATA                     RINEX VERSION / TYPE\n",
        "nav_empty.nav": b"     3.04           N: GNSS NAV DATA    M: MIXED            RINEX VERSION / TYPE\n"
        b"                                                            END OF HEADER\n",
    }
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(InputError) as exc:
            read_rinex(p)
        assert str(p) in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("rel", [TWTF, GEONET_O, BRDC, GEONET_N])
def test_fuzz_no_traceback(tmp_path, rel):
    raw = shared_file(rel).read_bytes()
    rng = np.random.default_rng(11)
    for k in range(25):
        b = bytearray(raw)
        if k % 3 == 0:
            b = b[: int(rng.integers(0, len(b)))]
        else:
            for i in rng.integers(0, len(b), int(rng.integers(1, 40))):
                b[i] = int(rng.integers(0, 256))
        if k % 4 == 1:  # splice: a chunk repeated elsewhere
            i, j = sorted(rng.integers(0, len(b), 2))
            b = b[:j] + b[i:j] + b[j:]
        p = tmp_path / f"fuzz{k}"
        p.write_bytes(bytes(b))
        try:
            groups, rep = read_rinex(p)
        except InputError:
            continue
        for g in groups.values():
            assert isinstance(len(g), int)


def test_sniff():
    assert sniff_rinex(shared_file(GEONET_O).read_bytes()[:4096]) == "obs"
    assert sniff_rinex(shared_file(BRDC).read_bytes()[:4096]) == "nav"
    assert sniff_rinex(gzip.compress(shared_file(GEONET_N).read_bytes())[:4096]) == "nav"
    assert sniff_rinex(b"\x1f\x8b\x08garbage") is None
    assert sniff_rinex(b"#1 RANGEA,COM1,0,...") is None
    assert sniff_rinex(b"") is None


def test_rinex2_glonass_nav_and_unix_compress(tmp_path):
    # RINEX 2.11 GLONASS navigation, the values of BRDC's first R02 record in RINEX 2 layout
    (tmp_path / "a.23g").write_text(
        "     2.11           G: GLONASS NAV DATA                     RINEX VERSION / TYPE\n"
        "    18                                                      LEAP SECONDS\n"
        "                                                            END OF HEADER\n"
        " 2 23  3 14  0 15  0.0-2.314336597919D-05 0.000000000000D+00 1.728000000000D+05\n"
        "    1.433783544922D+04-1.395797729492D+00 0.000000000000D+00 0.000000000000D+00\n"
        "   -6.566218261719D+03 2.361273765564D+00-9.313225746155D-10-4.000000000000D+00\n"
        "    2.012003320313D+04 1.763606071472D+00-9.313225746155D-10 3.000000000000D+00\n"
    )
    groups, rep = read_rinex(tmp_path / "a.23g")
    r = {k: v[0] for k, v in groups["gnss/glonass_ephemeris"].columns.items()}
    assert rep["records"] == {"GLONASS": 1} and r["prn"] == 2 and r["glo_freq"] == -4 and r["age_d"] == 3
    assert r["t_b"] == gps_s(2023, 3, 14, 0, 15, 18.0) and r["r_e"][2] == pytest.approx(2.012003320313e7, abs=1e-6)
    hatanaka = pytest.importorskip("hatanaka")
    raw = shared_file(GEONET_O).read_bytes()
    (tmp_path / "b.crx.Z").write_bytes(hatanaka.compress(raw, compression="Z"))
    assert sniff_rinex((tmp_path / "b.crx.Z").read_bytes()[:4096]) == "obs"
    groups, rep = read_rinex(tmp_path / "b.crx.Z")
    assert rep["compression"] == "compress+hatanaka" and rep["observations"]["rows"] == 1872
