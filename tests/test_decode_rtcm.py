"""RTCM 3 base streams: MSM4/MSM7 (GPS, GLONASS, Galileo, BeiDou) and 1005/1006, decoded against values
encoded here.

The encoder below writes the frames bit by bit from RTCM 10403.3 (MSM header Table 3.5-78,
satellite data 3.5-79/80, signal data 3.5-81..86, 1005/1006 Table 3.5-5/6) with CRC-24Q from
pyrtcm's helper; expected values are computed from the integers written, not by the decoder.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_file
from test_base_input import BASE, BASE_XYZ, ROVER, rinex2_text_values
from test_hostile_inputs import check_stderr, run

from insgnss_cli.decode.rtcm import lock_time_s, read_rtcm
from insgnss_cli.decode.sniff import sniff_rtcm
from insgnss_cli.gnss.signals import carrier_frequency_hz
from insgnss_cli.schema import SYSTEMS
from insgnss_cli.store import Trial

C = 299_792_458.0
MS_M = C * 1e-3
WEEK = 2250
SIG_ID = {"GPS": {"1C": 2, "2W": 10, "5Q": 23, "reserved": 1}, "GLONASS": {"1C": 2, "2C": 8},
          "GALILEO": {"1C": 2, "7Q": 15}, "BEIDOU": {"2I": 2, "6I": 8}}  # fmt: skip
MSM_NUMBER = {("GPS", 4): 1074, ("GPS", 7): 1077, ("GLONASS", 4): 1084, ("GLONASS", 7): 1087,
              ("GALILEO", 4): 1094, ("GALILEO", 7): 1097, ("BEIDOU", 4): 1124, ("BEIDOU", 7): 1127}


def _pack(fields: list[tuple[int, int]]) -> bytes:
    v = n = 0
    for value, width in fields:
        assert -(1 << width) < value < (1 << width), (value, width)
        v = (v << width) | (value & ((1 << width) - 1))
        n += width
    pad = (-n) % 8
    return (v << pad).to_bytes((n + pad) // 8, "big")


def frame(payload: bytes) -> bytes:
    from pyrtcm.rtcmhelpers import calc_crc24q

    head = bytes([0xD3, len(payload) >> 8, len(payload) & 0xFF])
    return head + payload + calc_crc24q(head + payload).to_bytes(3, "big")


def station_frame(r_e, number: int = 1006, station: int = 7, height_m: float = 1.5) -> bytes:
    x, y, z = (round(v / 1e-4) for v in r_e)
    f = [(number, 12), (station, 12), (0, 6), (1, 1), (0, 1), (0, 1), (0, 1), (x, 38), (0, 1), (0, 1), (y, 38),
         (0, 2), (z, 38)]
    if number == 1006:
        f.append((round(height_m / 1e-4), 16))
    return frame(_pack(f))


def msm_frame(system: str, level: int, epoch_fields: list[tuple[int, int]], cells: list[dict]) -> tuple[bytes, list]:
    """One MSM frame of ``cells`` (prn, sig, psr_m, phase_m, rate_m_s, cn0, lock, half, ext); returns the
    frame and, per cell, the physical values the written integers stand for."""
    sats = sorted({c["prn"] for c in cells})
    sigs = sorted({SIG_ID[system][c["sig"]] for c in cells}, key=int)
    by = {(c["prn"], SIG_ID[system][c["sig"]]): c for c in cells}
    f = [(MSM_NUMBER[(system, level)], 12), (7, 12), *epoch_fields, (0, 1), (0, 3), (0, 7), (0, 2), (0, 2),
         (0, 1), (0, 3), (sum(1 << (64 - p) for p in sats), 64), (sum(1 << (32 - s) for s in sigs), 32)]
    f += [(1 if (p, s) in by else 0, 1) for p in sats for s in sigs]
    rough, rough_rate = {}, {}
    for p in sats:
        first = next(by[(p, s)] for s in sigs if (p, s) in by)
        r1024 = round(first["psr_m"] / MS_M * 1024)
        rough[p] = (r1024 // 1024, r1024 % 1024)
        rough_rate[p] = round(first.get("rate_m_s", 0.0))
    f += [(rough[p][0], 8) for p in sats]
    if level == 7:
        f += [(by[(p, sigs[0])].get("ext", 0) if (p, sigs[0]) in by else 0, 4) for p in sats]
    f += [(rough[p][1], 10) for p in sats]
    if level == 7:
        f += [(rough_rate[p], 14) for p in sats]
    order = [(p, s) for p in sats for s in sigs if (p, s) in by]
    res_psr, res_phase = (2.0**-29, 2.0**-31) if level == 7 else (2.0**-24, 2.0**-29)
    expect = []
    fine_psr, fine_phase = [], []
    for p, s in order:
        c = by[(p, s)]
        r_ms = rough[p][0] + rough[p][1] / 1024
        ip = None if c.get("psr_invalid") else round((c["psr_m"] / MS_M - r_ms) / res_psr)
        iph = round((c["phase_m"] / MS_M - r_ms) / res_phase)
        fine_psr.append(ip)
        fine_phase.append(iph)
        e = {"psr_m": math.nan if ip is None else (r_ms + ip * res_psr) * MS_M,
             "phase_m": (r_ms + iph * res_phase) * MS_M}
        if level == 7:
            e["rate_m_s"] = rough_rate[p] + round((c["rate_m_s"] - rough_rate[p]) / 1e-4) * 1e-4
            e["cn0"] = round(c["cn0"] * 16) / 16
        else:
            e["cn0"] = float(round(c["cn0"]))
        expect.append(e)
    w_psr, w_phase = (20, 24) if level == 7 else (15, 22)
    f += [(-(1 << (w_psr - 1)) if v is None else v, w_psr) for v in fine_psr]
    f += [(v, w_phase) for v in fine_phase]
    f += [(by[k]["lock"], 10 if level == 7 else 4) for k in order]
    f += [(int(by[k].get("half", 0)), 1) for k in order]
    f += [(round(by[k]["cn0"] * 16) if level == 7 else round(by[k]["cn0"]), 10 if level == 7 else 6) for k in order]
    if level == 7:
        f += [(round((by[k]["rate_m_s"] - rough_rate[k[0]]) / 1e-4), 15) for k in order]
    return frame(_pack(f)), list(zip(order, expect, strict=True))


def _cell(prn, sig, psr, lam, lock, cn0=44.3, rate=-512.3456, half=0, ext=0, cycles_off=0.37):
    """A cell whose phase range sits a fraction of a cycle off the pseudorange (MSM phase ranges are near it)."""
    return {"prn": prn, "sig": sig, "psr_m": psr, "phase_m": psr + cycles_off * lam, "rate_m_s": rate, "cn0": cn0,
            "lock": lock, "half": half, "ext": ext}


def test_lock_time_tables():
    # Table 3.5-74 (DF402) and 3.5-75 (DF407), a few rows
    np.testing.assert_array_equal(lock_time_s([0, 1, 2, 15], False), [0.0, 0.032, 0.064, 524.288])
    np.testing.assert_allclose(lock_time_s([0, 63, 64, 95, 96, 127, 128, 704], True),
                               np.array([0, 63, 64, 126, 128, 252, 256, 67108864]) * 1e-3)


def test_msm4_msm7_every_system(tmp_path):
    sow = 345_600.5  # Friday 00:00:00.5 GPS
    lam = {("GPS", "1C"): C / carrier_frequency_hz(SYSTEMS["GPS"], "C1C"),
           ("GPS", "2W"): C / carrier_frequency_hz(SYSTEMS["GPS"], "C2W"),
           ("GALILEO", "1C"): C / carrier_frequency_hz(SYSTEMS["GALILEO"], "C1C"),
           ("GALILEO", "7Q"): C / carrier_frequency_hz(SYSTEMS["GALILEO"], "C7Q"),
           ("BEIDOU", "2I"): C / carrier_frequency_hz(SYSTEMS["BEIDOU"], "C2I"),
           ("GLONASS", "1C"): C / carrier_frequency_hz(SYSTEMS["GLONASS"], "C1C", -3),
           ("GLONASS", "2C"): C / carrier_frequency_hz(SYSTEMS["GLONASS"], "C2C", -3)}  # fmt: skip
    tow_ms = round(sow * 1000)
    leap = 18
    glo_tod_ms = round((sow % 86400 + 3 * 3600 - leap) * 1000)  # UTC(SU) = UTC + 3 h
    glo_day = int(sow // 86400)
    blob = b""
    expected = {}
    specs = [
        ("GPS", 7, [(tow_ms, 30)], [_cell(3, "1C", 21_345_678.123, lam[("GPS", "1C")], lock=300),
                                    _cell(3, "2W", 21_345_681.987, lam[("GPS", "2W")], lock=300, half=1),
                                    _cell(17, "1C", 24_000_111.5, lam[("GPS", "1C")], lock=40, rate=77.25)]),
        ("GALILEO", 4, [(tow_ms, 30)], [_cell(11, "1C", 25_111_222.333, lam[("GALILEO", "1C")], lock=9, cn0=39.6),
                                        _cell(11, "7Q", 25_111_224.0, lam[("GALILEO", "7Q")], lock=9, cn0=41.2)]),
        ("BEIDOU", 7, [(tow_ms - 14_000, 30)], [_cell(22, "2I", 37_654_321.9, lam[("BEIDOU", "2I")], lock=500)]),
        ("GLONASS", 7, [(glo_day, 3), (glo_tod_ms, 27)],
         [_cell(5, "1C", 20_222_333.444, lam[("GLONASS", "1C")], lock=200, ext=-3 + 7),
          _cell(5, "2C", 20_222_335.5, lam[("GLONASS", "2C")], lock=200, ext=-3 + 7)]),
    ]
    for system, level, ep, cells in specs:
        fr, exp = msm_frame(system, level, ep, cells)
        blob += fr
        for (prn, sig_id), e in exp:
            sig = next(k for k, v in SIG_ID[system].items() if v == sig_id)
            expected[(SYSTEMS[system], prn, f"C{sig}")] = (e, level, lam[(system, sig)])
    blob += station_frame(BASE_XYZ, 1006, height_m=1.234)
    blob += frame(_pack([(1019, 12), (0, 12)]))  # a GPS ephemeris message: counted, not decoded
    path = tmp_path / "base.rtcm3"
    path.write_bytes(blob)
    assert sniff_rtcm(blob[:4096])
    groups, rep = read_rtcm(path, WEEK)
    obs, ep = groups["gnss/obs"], groups["gnss/epochs"]
    assert len(ep) == 1 and ep["t"][0] == WEEK * 604800.0 + sow  # every system on the same GPS epoch
    assert len(obs) == len(expected) == 8
    for i in range(len(obs)):
        key = (int(obs["system"][i]), int(obs["prn"][i]), obs["signal"][i].decode())
        e, level, lam_i = expected[key]
        assert obs["psr"][i] == pytest.approx(e["psr_m"], abs=1e-6), key
        assert obs["adr"][i] == pytest.approx(-e["phase_m"] / lam_i, abs=1e-6), key
        assert obs["cn0"][i] == pytest.approx(e["cn0"], abs=1e-5), key
        if level == 7:
            assert obs["doppler"][i] == pytest.approx(-e["rate_m_s"] / lam_i, abs=1e-6), key
        else:
            assert np.isnan(obs["doppler"][i]), key
    glo = obs["system"] == SYSTEMS["GLONASS"]
    assert set(obs["glo_freq"][glo]) == {-3}
    half = (obs["prn"] == 3) & (obs["signal"] == b"C2W")
    assert not obs["parity_known"][half].any() and obs["parity_known"][~half].all()
    gal = obs["system"] == SYSTEMS["GALILEO"]
    np.testing.assert_allclose(obs["locktime"][gal], 2.0 ** (9 + 4) * 1e-3)  # DF402 = 9 → 8.192 s
    assert rep["station"]["r_e"] == pytest.approx(list(BASE_XYZ), abs=1e-4)
    assert rep["station"]["antenna_height_m"] == pytest.approx(1.234, abs=1e-4)
    assert any("1019 ×1" in w for w in rep["warnings"])


def test_glonass_msm4_frequency_numbers_from_1020(tmp_path):
    """MSM4 carries no GLONASS frequency number: slot 5's comes from its 1020 (DF040 = k + 7), slot 6 has none."""
    lam5 = C / carrier_frequency_hz(SYSTEMS["GLONASS"], "C1C", 2)
    fr, exp = msm_frame("GLONASS", 4, [(5, 3), (round(3600.0 * 1000), 27)],
                        [_cell(5, "1C", 20_500_000.25, lam5, lock=7), _cell(6, "1C", 21_000_000.5, lam5, lock=7)])
    eph_1020 = frame(_pack([(1020, 12), (5, 6), (2 + 7, 5), (0, 360 - 23)]))
    path = tmp_path / "g.rtcm3"
    path.write_bytes(eph_1020 + fr)
    groups, rep = read_rtcm(path, WEEK)
    obs = groups["gnss/obs"]
    s5, s6 = obs["prn"] == 5, obs["prn"] == 6
    assert obs["glo_freq"][s5][0] == 2
    assert obs["adr"][s5][0] == pytest.approx(-exp[0][1]["phase_m"] / lam5, abs=1e-6)
    assert np.isnan(obs["adr"][s6][0]) and np.isfinite(obs["psr"][s6][0])
    assert any("1 GLONASS rows without a frequency number" in w for w in rep["warnings"]), rep["warnings"]
    assert any("1020 ×1" in w for w in rep["warnings"])  # its orbit is still not decoded: said


def test_invalid_values_cycle_slips_and_damaged_frames(tmp_path):
    lam = C / carrier_frequency_hz(SYSTEMS["GPS"], "C1C")
    blob = b""
    for k, lock in enumerate((60, 61, 3)):  # the lock time drops at the third epoch: a cycle slip
        cells = [_cell(8, "1C", 22_000_000.0 + k, lam, lock=lock), _cell(9, "1C", 23_000_000.0 + k, lam, lock=60)]
        if k == 1:
            cells[1]["psr_invalid"] = True
        fr, _ = msm_frame("GPS", 7, [(round((100.0 + k) * 1000), 30)], cells)
        blob += fr
    fr, _ = msm_frame("GPS", 4, [(103_000, 30)], [_cell(8, "reserved", 22_000_003.0, lam, lock=3)])
    blob += fr  # only a signal ID 10403.3 leaves undefined: skipped with a warning, no epoch
    bad = bytearray(blob[: len(blob) // 3])
    bad[10] ^= 0xFF  # a damaged first frame: CRC fails, skipped and counted
    path = tmp_path / "b.rtcm"
    path.write_bytes(bytes(bad) + blob[len(blob) // 3 :])
    groups, rep = read_rtcm(path, WEEK)
    obs = groups["gnss/obs"]
    assert rep["bad_checksum"] >= 1 and len(groups["gnss/epochs"]) == 2
    g8 = obs["prn"] == 8
    np.testing.assert_array_equal(obs["phase_lock"][g8], [True, False])
    g9 = obs["prn"] == 9
    assert np.isnan(obs["psr"][g9][0]) and np.isfinite(obs["adr"][g9][0])
    assert any("1 MSM cells of a satellite or signal ID" in w for w in rep["warnings"]), rep["warnings"]


def test_not_rtcm(tmp_path):
    assert not sniff_rtcm(b"\xd3\x00\x13" + bytes(30))
    rinex = shared_file(ROVER + "o").read_bytes()[:4096]
    assert not sniff_rtcm(rinex)
    p = tmp_path / "x.rtcm"
    p.write_bytes(b"\xd3\x00\x05hello\x00\x00\x00")
    with pytest.raises(Exception, match="no RTCM 3 frame"):
        read_rtcm(p, WEEK)


def rtcm_from_rinex(out: Path, with_station: bool) -> int:
    """3040's GPS L1 C/A and L2 P(Y) as MSM7 (1077) frames, one per epoch, + a 1005; returns the cells."""
    vals = rinex2_text_values(shared_file(BASE + "o"))
    lam = {"1C": C / carrier_frequency_hz(SYSTEMS["GPS"], "C1C"), "2W": C / carrier_frequency_hz(SYSTEMS["GPS"], "C2W")}
    epochs: dict = {}
    for (sod, prn, typ), v in vals.items():
        epochs.setdefault(sod, {}).setdefault(prn, {})[typ] = v
    sow0 = 518400.0  # 2005-04-02 00:00 GPST: Saturday
    blob = station_frame(BASE_XYZ, 1005) if with_station else b""
    n = 0
    for sod in sorted(epochs):
        cells = []
        for prn, d in sorted(epochs[sod].items()):
            for sig, code, phase in (("1C", "C1", "L1"), ("2W", "P2", "L2")):
                if code in d and phase in d:
                    # MSM phase ranges lie near the pseudorange: shift the RINEX phase by whole cycles
                    shift = round((d[code] - d[phase] * lam[sig]) / lam[sig])
                    cells.append({"prn": prn, "sig": sig, "psr_m": d[code], "phase_m": (d[phase] + shift) * lam[sig],
                                  "rate_m_s": 0.0, "cn0": 45.0, "lock": 600, "ext": 0})
        fr, _ = msm_frame("GPS", 7, [(round((sow0 + sod) * 1000), 30)], cells)
        blob += fr
        n += len(cells)
    out.write_bytes(blob)
    return n


def test_convert_base_rtcm_stream_with_1005(capsys, tmp_path):
    """3040 as an RTCM MSM7 stream: /base/obs has the file's pseudoranges to MSM7 resolution (2^-29 ms ≈ 0.56 mm)
    and its phases to whole cycles; /base/position from the 1005, the week from the rover."""
    n = rtcm_from_rinex(tmp_path / "3040.rtcm3", with_station=True)
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), shared_file(ROVER + "n"),
                       "--base", tmp_path / "3040.rtcm3", "-o", tmp_path / "t.h5")
    assert code == 0, err
    warnings = check_stderr(err, code)
    assert any("RTCM 1005" in w for w in warnings), warnings
    t = Trial(tmp_path / "t.h5")
    pos = t["base/position"]
    assert pos.attrs["source"] == "rtcm-1005" and pos["r_e"][0] == pytest.approx(BASE_XYZ, abs=1e-4)
    obs = t["base/obs"]
    assert len(obs) == n and len(t["base/epochs"]) == 120
    vals = rinex2_text_values(shared_file(BASE + "o"))
    sod = np.round(np.asarray(obs["t"]) % 86400.0, 4)
    names = {b"C1C": ("C1", "L1"), b"C2W": ("P2", "L2")}
    d_psr, d_frac = [], []
    for s, p, sig, psr, adr in zip(sod, obs["prn"], obs["signal"], obs["psr"], obs["adr"], strict=True):
        c, ph = names[bytes(sig)]
        d_psr.append(psr - vals[(float(s), int(p), c)])
        dc = -adr - vals[(float(s), int(p), ph)]
        d_frac.append(dc - round(dc))
    assert np.max(np.abs(d_psr)) <= 2.0**-30 * MS_M + 1e-6
    assert np.max(np.abs(d_frac)) < 1e-3


def test_rtcm_base_without_week_or_station(capsys, tmp_path):
    rtcm_from_rinex(tmp_path / "3040.rtcm3", with_station=False)
    code, _, err = run(capsys, "convert", tmp_path / "3040.rtcm3", "-o", tmp_path / "t.h5")
    assert code == 2 and "--gps-week" in err
    code, _, err = run(capsys, "convert", tmp_path / "3040.rtcm3", "--gps-week", "1316", "-o", tmp_path / "r.h5")
    assert code == 0, err  # an RTCM stream as the rover's observations
    ep = Trial(tmp_path / "r.h5")["gnss/epochs"]
    assert len(ep) == 120 and ep["t"][0] == 1316 * 604800.0 + 518400.0
    code, _, err = run(capsys, "convert", shared_file(ROVER + "o"), shared_file(ROVER + "n"),
                       "--base", tmp_path / "3040.rtcm3", "-o", tmp_path / "t.h5")
    assert code == 0, err  # no 1005 and no header: the averaged SPP, warned
    assert "single-point fixes" in err
    assert Trial(tmp_path / "t.h5")["base/position"].attrs["source"] == "spp-average"


def test_fuzz_mutated_stream_keeps_every_intact_frame(tmp_path):
    """Seeded mutations of an MSM7 stream (bit flips, garbage, cuts): never anything but InputError, and
    the epochs of the frames the mutation did not touch come out with identical values."""
    from insgnss_cli.errors import InputError

    full = tmp_path / "full.rtcm3"
    rtcm_from_rinex(full, with_station=False)
    data = full.read_bytes()
    starts = [0]
    while starts[-1] < len(data):
        starts.append(starts[-1] + (((data[starts[-1] + 1] & 3) << 8) | data[starts[-1] + 2]) + 6)
    data = data[: starts[20]]  # 20 epochs keep the test fast
    starts = starts[:21]
    ref, _ = read_rtcm_bytes(tmp_path, data)
    rng = np.random.default_rng(23)
    for case in range(40):
        buf = bytearray(data)
        k = int(rng.integers(0, 20))
        a, b = starts[k], starts[k + 1]
        how = case % 3
        if how == 0:  # one bit flipped in frame k
            i = int(rng.integers(a, b))
            buf[i] ^= 1 << int(rng.integers(0, 8))
        elif how == 1:  # garbage inserted inside frame k
            i = int(rng.integers(a + 1, b))
            buf[i:i] = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
        else:  # the stream cut inside frame k
            del buf[int(rng.integers(a + 1, b)) :]
        try:
            got, rep = read_rtcm_bytes(tmp_path, bytes(buf))
        except InputError:
            continue
        lost = set(range(k, 20)) if how == 2 else {k}
        t_ref = ref["gnss/epochs"]["t"]
        kept_t = [t for j, t in enumerate(t_ref) if j not in lost]
        got_t = list(got["gnss/epochs"]["t"]) if got else []
        assert set(kept_t) <= set(got_t), (case, how, k)
        for t in kept_t:
            a_rows = ref["gnss/obs"]["t"] == t
            b_rows = got["gnss/obs"]["t"] == t
            for col in ("prn", "signal", "psr", "adr", "cn0"):
                np.testing.assert_array_equal(ref["gnss/obs"][col][a_rows], got["gnss/obs"][col][b_rows])


def read_rtcm_bytes(tmp_path: Path, data: bytes):
    p = tmp_path / "m.rtcm3"
    p.write_bytes(data)
    return read_rtcm(p, 1316)
