"""u-blox UBX decoder (decode/ubx.py) and navigation-bit decoding (gnss/navbits.py).

Real data: the rtklibexplorer walk log (golden values from its README and from pyubx2); broken
inputs made from it; GLONASS strings and ESF-RAW frames synthesised here (the walk has neither).
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from insgnss_cli.decode.ubx import read_ubx, sniff_ubx
from insgnss_cli.errors import InputError
from insgnss_cli.gnss import navbits
from insgnss_cli.gnss.ephemeris import C_LIGHT, select_ephemeris, transmit_geometry
from insgnss_cli.nav.earth import geodetic_to_ecef
from insgnss_cli.schema import SYSTEMS
from tests.conftest import shared_file

WALK = "rtklibexplorer-gnss-imu/walk_0827/gnss_1730.ubx"


def ubx_frame(cls: int, mid: int, payload: bytes) -> bytes:
    """A UBX frame with its Fletcher-8 checksum (written out plainly, independent of the decoder)."""
    body = bytes([cls, mid]) + struct.pack("<H", len(payload)) + payload
    a = b = 0
    for x in body:
        a = (a + x) & 0xFF
        b = (b + a) & 0xFF
    return b"\xb5\x62" + body + bytes([a, b])


def frames_of(data: bytes):
    """(offset, class, id, payload length) of every frame, walking sync + length (intact files)."""
    out, i = [], 0
    while True:
        i = data.find(b"\xb5\x62", i)
        if i < 0 or i + 6 > len(data):
            return out
        n = data[i + 4] | data[i + 5] << 8
        out.append((i, data[i + 2], data[i + 3], n))
        i += 8 + n


def refix_checksum(data: bytearray, off: int) -> None:
    n = data[off + 4] | data[off + 5] << 8
    fixed = ubx_frame(data[off + 2], data[off + 3], bytes(data[off + 6:off + 6 + n]))
    data[off:off + 8 + n] = fixed


@pytest.fixture(scope="module")
def walk():
    path = shared_file(WALK)
    groups, report = read_ubx(path)
    return path, groups, report


# ------------------------------------------------------------------------------ real log


def test_walk_golden_counts(walk):
    _, g, r = walk
    assert r["messages"]["RXM-RAWX"]["decoded"] == 536
    assert r["messages"]["RXM-SFRBX"]["decoded"] == 2328
    assert r["messages"]["NAV-PVT"]["decoded"] == 536
    assert r["bad_checksum"] == 0 and r["truncated"] == 0
    ep = g["gnss/epochs"]
    assert len(ep) == 536
    tow = ep["t"] - 2381 * 604800.0
    assert tow[0] == pytest.approx(408639.75, abs=0.005) and tow[-1] == pytest.approx(408773.50, abs=0.005)
    # README: measurements per (gnssId, sigId), u-blox numbering → RINEX codes
    assert r["observations"]["per_signal"] == {
        "GPS C1C": 3842, "GPS C2L": 4115, "GPS C5Q": 3752, "SBAS C1C": 1579,
        "GALILEO C1C": 3199, "GALILEO C5Q": 4032, "GALILEO C6B": 2932,
        "BEIDOU C6I": 5416, "BEIDOU C1P": 4174, "BEIDOU C5P": 4809,
    }  # fmt: skip
    obs = g["gnss/obs"]
    assert len(obs) == sum(r["observations"]["per_signal"].values())
    assert np.all(ep["offset"][1:] == np.cumsum(ep["count"])[:-1])
    l1 = (obs["system"] == SYSTEMS["GPS"]) & (obs["signal"] == b"C1C")
    assert np.allclose(obs["freq_hz"][l1], 1575.42e6)
    assert np.nanmedian(obs["psr"][l1]) == pytest.approx(2.2e7, rel=0.15)
    pos = g["gnss/pos"]
    assert len(pos) == 536 and pos["nsats"][0] == 25
    assert pos["sigma_enu"][0, 0] == pytest.approx(0.014 / math.sqrt(2), abs=0.002)
    assert np.all(pos["sol_type"] % 10 == 3)
    # README: SFRBX pages per system (GPS LNAV 80, Galileo E1-B I/NAV 396, BeiDou D1 on B3I 153), all pass
    nav = r["navigation"]["pages"]
    assert nav["GPS"] == {"decoded": 80, "failed": 0, "fail_reasons": {}}
    assert nav["GALILEO"]["decoded"] == 396 and nav["GALILEO"]["failed"] == 0
    assert nav["BEIDOU"]["decoded"] == 153 and nav["BEIDOU"]["failed"] == 0


def test_walk_rawx_matches_pyubx2(walk):
    pyubx2 = pytest.importorskip("pyubx2")
    path, g, _ = walk
    with open(path, "rb") as f:
        for _, msg in pyubx2.UBXReader(f, protfilter=2):
            if msg.identity == "RXM-RAWX":
                break
    obs, ep = g["gnss/obs"], g["gnss/epochs"]
    n = ep["count"][0]
    assert n == msg.numMeas
    for j in range(n):
        k = f"_{j + 1:02d}"
        assert obs["prn"][j] == getattr(msg, "svId" + k)
        trk = getattr(msg, "trkStat" + k) if hasattr(msg, "trkStat" + k) else None
        pr = getattr(msg, "prMes" + k)
        if np.isfinite(obs["psr"][j]):
            assert obs["psr"][j] == pr
        assert obs["adr"][j] == -getattr(msg, "cpMes" + k) or np.isnan(obs["adr"][j])
        assert obs["doppler"][j] == pytest.approx(getattr(msg, "doMes" + k), rel=1e-7)
        assert obs["cn0"][j] == getattr(msg, "cno" + k)
        assert obs["locktime"][j] == pytest.approx(getattr(msg, "locktime" + k) / 1000.0)
        assert obs["psr_std"][j] == pytest.approx(0.01 * 2 ** getattr(msg, "prStd" + k))
        assert trk is None or obs["code_lock"][j] == bool(getattr(msg, "prValid" + k, obs["code_lock"][j]))


def test_walk_ephemerides_give_consistent_pseudoranges(walk):
    """psr − ρ + c·dt_sv per epoch and system, minus the median (the receiver clock): the
    remainder is iono/tropo/multipath only (metres) when the decoded orbits and clocks are right."""
    _, g, _ = walk
    eph, obs, pos = g["gnss/ephemeris"].columns, g["gnss/obs"].columns, g["gnss/pos"].columns
    systems = set(np.unique(eph["system"]).tolist())
    assert {SYSTEMS["GPS"], SYSTEMS["GALILEO"], SYSTEMS["BEIDOU"]} <= systems
    assert set(eph["nav_source"][eph["system"] == SYSTEMS["GALILEO"]].tolist()) == {2}
    assert set(eph["nav_source"][eph["system"] == SYSTEMS["BEIDOU"]].tolist()) == {4}
    key = np.stack([eph["system"], eph["prn"], eph["iode"], eph["t_oe"]], axis=1)
    assert len(np.unique(key, axis=0)) == len(key)  # one row per (system, prn, iode, toe)
    # BeiDou t_oe = BDT toe + 14 s in GPS seconds; Galileo = GST seconds
    bds = eph["system"] == SYSTEMS["BEIDOU"]
    assert np.allclose((eph["t_oe"][bds] - 14.0) % 604800.0, eph["toe"][bds])
    assert np.all(eph["week"] == 2381)
    r_pos = geodetic_to_ecef(pos["lat"], pos["lon"], pos["h"])
    use = np.isfinite(obs["psr"]) & (
        ((obs["signal"] == b"C1C") & np.isin(obs["system"], [SYSTEMS["GPS"], SYSTEMS["GALILEO"]]))
        | ((obs["signal"] == b"C6I") & (obs["system"] == SYSTEMS["BEIDOU"]))  # D1 clock refers to B3I
    )
    t, sysc, prn, psr = obs["t"][use], obs["system"][use], obs["prn"][use], obs["psr"][use]
    idx, found = select_ephemeris(eph, sysc, prn, t)
    t, sysc, prn, psr, idx = t[found], sysc[found], prn[found], psr[found], idx[found]
    rr = np.column_stack([np.interp(t, pos["t"], r_pos[:, i]) for i in range(3)])
    res = np.empty(len(t))
    for tgd in (True, False):
        sel = (sysc != SYSTEMS["BEIDOU"]) == tgd
        geo = transmit_geometry(eph, idx[sel], t[sel], psr[sel], rr[sel], apply_tgd=tgd)
        res[sel] = psr[sel] - geo.rho + C_LIGHT * geo.clock_bias_s
    key = np.round(t * 1000).astype(np.int64) * 10 + sysc
    _, inv = np.unique(key, return_inverse=True)
    for k in np.unique(inv):
        s = inv == k
        res[s] -= np.median(res[s])
    for code in (SYSTEMS["GPS"], SYSTEMS["GALILEO"], SYSTEMS["BEIDOU"]):
        m = sysc == code
        assert len(np.unique(prn[m])) >= 4
        assert np.sqrt(np.mean(res[m] ** 2)) < 10.0, code
        assert np.abs(res[m]).max() < 40.0, code


def test_walk_galileo_inav_matches_convbin_rinex(walk):
    """Every Galileo I/NAV ephemeris that RTKLIB demo5's convbin wrote from the same log (its RINEX
    3.04 nav, I/NAV records only, in tests/data) is decoded here with the same values: orbit, clock,
    BGDs, SISA and the RINEX health word (word types 1-5, all field positions)."""
    from pathlib import Path

    from insgnss_cli.decode.rinex import read_rinex

    _, g, _ = walk
    ours = g["gnss/ephemeris"].columns
    ref = read_rinex(Path(__file__).parent / "data" / "walk_0827_convbin_galileo_inav.rnx")[0]["gnss/ephemeris"].columns
    assert len(ref["prn"]) == 5
    for k in range(len(ref["prn"])):
        m = np.flatnonzero((ours["system"] == SYSTEMS["GALILEO"]) & (ours["prn"] == ref["prn"][k])
                           & (ours["iode"] == ref["iode"][k]) & (ours["t_oe"] == ref["t_oe"][k]))
        assert len(m) == 1, f"E{ref['prn'][k]:02d} iod {ref['iode'][k]}"
        j = m[0]
        assert ours["health"][j] == ref["health"][k]
        for col in ("t_oc", "af0", "af1", "af2", "crs", "crc", "cus", "cuc", "cis", "cic", "delta_n", "m0", "e",
                    "sqrt_a", "omega0", "i0", "omega", "omega_dot", "idot", "tgd", "tgd2", "ura_m"):
            assert ours[col][j] == pytest.approx(ref[col][k], rel=1e-11, abs=1e-20), col


# Galileo OS SIS ICD v2.0 Table 44ff: I/NAV word types 1-5, (field, bits) in transmission order
INAV_WORDS = {
    1: (("type", 6), ("iod", 10), ("toe", 14), ("m0", 32), ("e", 32), ("sqrt_a", 32), ("reserved", 2)),
    2: (("type", 6), ("iod", 10), ("omega0", 32), ("i0", 32), ("omega", 32), ("idot", 14), ("reserved", 2)),
    3: (("type", 6), ("iod", 10), ("omega_dot", 24), ("delta_n", 16), ("cuc", 16), ("cus", 16), ("crc", 16),
        ("crs", 16), ("sisa", 8)),
    4: (("type", 6), ("iod", 10), ("svid", 6), ("cic", 16), ("cis", 16), ("toc", 14), ("af0", 31), ("af1", 21),
        ("af2", 6), ("spare", 2)),
    5: (("type", 6), ("ai0", 11), ("ai1", 11), ("ai2", 14), ("region", 5), ("bgd_e1e5a", 10), ("bgd_e1e5b", 10),
        ("e5b_hs", 2), ("e1b_hs", 2), ("e5b_dvs", 1), ("e1b_dvs", 1), ("wn", 12), ("tow", 20), ("spare", 23)),
}


def inav_word(wtype: int, **values: int) -> int:
    """A 128-bit I/NAV word from the ICD field table (unset fields 0, all fields unsigned here)."""
    word, used = 0, 0
    for name, bits in INAV_WORDS[wtype]:
        v = wtype if name == "type" else values.get(name, 0)
        assert 0 <= v < 1 << bits, name
        word = (word << bits) | v
        used += bits
    assert used == 128
    return word


@pytest.mark.parametrize("fields, health", [
    ({}, 0), ({"e5b_hs": 1, "e1b_hs": 1}, 130), ({"e1b_dvs": 1}, 1), ({"e5b_dvs": 1}, 64), ({"e1b_hs": 2}, 4),
    ({"e5b_hs": 3}, 384), ({"wn": 2048, "tow": 604799}, 0), ({"wn": 4095, "region": 31, "bgd_e1e5b": 1023}, 0),
])
def test_inav_word5_health_and_validity_bits_at_icd_positions(fields, health):
    """RINEX health word (E1-B DVS bit 0, HS bits 1-2, E5b DVS bit 6, HS bits 7-8) from word type 5;
    neighbouring fields (BGD, GST week ≥ 2048, TOW) never leak into it."""
    words = {k: inav_word(k, iod=77, svid=14, toe=6800, toc=6800) for k in (1, 2, 3, 4)}
    words[5] = inav_word(5, **fields)
    row = navbits.decode_inav(words, 14, t_ref=1440436800.0)
    assert row["health"] == health


def test_walk_e14_inav_health_is_e1b_and_e5b_out_of_service(walk):
    """E14 on the walk: word type 5 says E5b HS = 1 and E1-B HS = 1 (out of service), DVS 0: 130."""
    _, g, _ = walk
    e = g["gnss/ephemeris"].columns
    gal14 = (e["system"] == SYSTEMS["GALILEO"]) & (e["prn"] == 14)
    assert gal14.any() and set(e["health"][gal14].tolist()) == {130}


def test_walk_cpstdev_15_phases_are_invalid_and_counted(walk):
    """RXM-RAWX cpStdev = 15 means "invalid" (u-blox F9 interface description): such a phase is stored
    as no phase (adr NaN, phase_lock False, like a clear cpValid) and named in convert's warning. The
    walk has 8 of them among its cpValid phases (counted independently with pyubx2)."""
    pyubx2 = pytest.importorskip("pyubx2")
    from insgnss_cli.convert import decode_warnings

    path, g, r = walk
    n_invalid = 0
    with open(path, "rb") as f:
        for _, msg in pyubx2.UBXReader(f, protfilter=2):
            if msg.identity == "RXM-RAWX":
                n_invalid += sum(getattr(msg, f"cpValid_{j + 1:02d}") == 1 and getattr(msg, f"cpStd_{j + 1:02d}")
                                 == 15 for j in range(msg.numMeas))
    assert n_invalid == 8
    obs = g["gnss/obs"].columns
    cp_valid_bit = (obs["status"] & 2) == 2
    assert int(cp_valid_bit.sum() - obs["phase_lock"].sum()) == n_invalid
    assert np.array_equal(np.isfinite(obs["adr"]), obs["phase_lock"])
    assert np.isnan(obs["adr_std"][cp_valid_bit & ~obs["phase_lock"]]).all()
    assert "cpStdev 15 = invalid) 8" in decode_warnings({"ubx": {path.name: r}})[0]


# ------------------------------------------------------------------------------ broken inputs


def _sfrbx_offsets(data: bytes, gnss_id: int, sig_id: int) -> list[int]:
    return [o for o, c, i, _ in frames_of(data) if (c, i) == (0x02, 0x13) and data[o + 6] == gnss_id
            and data[o + 8] == sig_id]


@pytest.mark.parametrize("gnss_id, sig_id, system, word, bit", [(0, 0, "GPS", 3, 9), (2, 1, "GALILEO", 2, 17),
                                                                 (3, 4, "BEIDOU", 5, 3)])
def test_flipped_bit_fails_that_page_only(walk, tmp_path, gnss_id, sig_id, system, word, bit):
    path, _, ref = walk
    data = bytearray(path.read_bytes())
    off = _sfrbx_offsets(bytes(data), gnss_id, sig_id)[5]
    p = off + 6 + 8 + 4 * word
    w = int.from_bytes(data[p:p + 4], "little") ^ (1 << bit)
    data[p:p + 4] = w.to_bytes(4, "little")
    refix_checksum(data, off)  # the frame is intact, the navigation bits are not
    f = tmp_path / "flip.ubx"
    f.write_bytes(bytes(data))
    _, r = read_ubx(f)
    before, after = ref["navigation"]["pages"][system], r["navigation"]["pages"][system]
    assert after["failed"] == before["failed"] + 1
    assert after["decoded"] == before["decoded"] - 1
    assert r["messages"]["RXM-SFRBX"]["decoded"] == 2328 and r["bad_checksum"] == 0


def test_bad_checksum_counted_rest_intact(walk, tmp_path):
    path, g, _ = walk
    data = bytearray(path.read_bytes())
    rawx = [o for o, c, i, _ in frames_of(bytes(data)) if (c, i) == (0x02, 0x15)]
    data[rawx[100] + 30] ^= 0x40
    f = tmp_path / "bad.ubx"
    f.write_bytes(bytes(data))
    g2, r = read_ubx(f)
    assert r["bad_checksum"] == 1 and r["bad_checksum_ids"] == {"RXM-RAWX": 1}
    assert r["messages"]["RXM-RAWX"]["decoded"] == 535
    assert len(g2["gnss/epochs"]) == 535 and r["messages"]["NAV-PVT"]["decoded"] == 536
    assert r["messages"]["RXM-SFRBX"]["decoded"] == 2328


def test_cut_file_last_frame_truncated(walk, tmp_path):
    path, _, _ = walk
    data = path.read_bytes()
    last = frames_of(data)[-1]
    f = tmp_path / "cut.ubx"
    f.write_bytes(data[: last[0] + 8 + last[3] // 2])
    _, r = read_ubx(f)
    assert r["truncated"] == 1 and r["bad_checksum"] == 0
    assert r["frames"] == len(frames_of(data)) - 1


def test_nothing_usable_raises(tmp_path):
    junk = tmp_path / "junk.ubx"
    junk.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(InputError) as exc:
        read_ubx(junk)
    assert exc.value.where == str(junk) and "no UBX frame" in str(exc.value)
    ack = tmp_path / "ack.ubx"
    ack.write_bytes(ubx_frame(0x05, 0x01, b"\x06\x8a") * 3)
    with pytest.raises(InputError, match="no usable UBX message"):
        read_ubx(ack)
    empty = tmp_path / "empty.ubx"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty"):
        read_ubx(empty)
    with pytest.raises(InputError, match="no such file"):
        read_ubx(tmp_path / "missing.ubx")


def test_sniff(walk):
    path, _, _ = walk
    assert sniff_ubx(path.read_bytes()[:4096])
    assert sniff_ubx(b"junk" + ubx_frame(0x01, 0x07, bytes(92)))
    assert not sniff_ubx(b"\xaa\x44\x12\x1c" + bytes(100))
    assert not sniff_ubx(b"$GPGGA,1234*00\r\n")
    big = ubx_frame(0x02, 0x15, bytes(16 + 32 * 60))
    assert sniff_ubx(big[:1000])  # a long RAWX cut by the head length


# ------------------------------------------------------------------------------ synthetic frames

WEEK = 2300
TOW0 = 100000.0


def rawx_payload(tow: float, meas: list[tuple]) -> bytes:
    """RXM-RAWX with (prMes, cpMes, doMes, gnssId, svId, sigId, freqId, trkStat) measurements."""
    out = struct.pack("<dHbBBBxx", tow, WEEK, 18, len(meas), 0x01, 1)
    for pr, cp, do, g, sv, sig, fq, trk in meas:
        out += struct.pack("<ddfBBBBHBBBBBx", pr, cp, do, g, sv, sig, fq, 5000, 45, 3, 2, 1, trk)
    return out


def glonass_strings(slot: int, t_b_index: int, values: dict) -> dict[int, int]:
    """Strings 1–5 (85-bit integers, LSB = string bit 1) with the given field values."""

    def put(s: int, first: int, n: int, v: int, sign_mag: bool = False) -> int:
        if sign_mag:
            v = (1 << (n - 1)) | -v if v < 0 else v
        return s | (v & ((1 << n) - 1)) << (first - n)

    def sm(x: float, scale: float) -> int:
        return int(round(x / scale))

    km = 1000.0
    s = {m: put(0, 84, 4, m) for m in range(1, 6)}
    for m, axis in ((1, 0), (2, 1), (3, 2)):
        s[m] = put(s[m], 35, 27, sm(values["r"][axis], 2.0**-11 * km), True)
        s[m] = put(s[m], 64, 24, sm(values["v"][axis], 2.0**-20 * km), True)
        s[m] = put(s[m], 40, 5, sm(values["a"][axis], 2.0**-30 * km), True)
    s[2] = put(s[2], 76, 7, t_b_index)
    s[3] = put(s[3], 79, 11, sm(values["gamma"], 2.0**-40), True)
    s[4] = put(s[4], 80, 22, sm(values["tau"], 2.0**-30), True)
    s[4] = put(s[4], 26, 11, values["n_t"])
    s[4] = put(s[4], 15, 5, slot)
    s[5] = put(s[5], 36, 5, values["n4"])
    return {m: navbits.glonass_encode_check_bits(v) for m, v in s.items()}


def glonass_sfrbx(slot: int, freq_id: int, string: int, frame_no: int) -> bytes:
    bits96 = string << 11
    words = [(bits96 >> 64) & 0xFFFFFFFF, (bits96 >> 32) & 0xFFFFFFFF, bits96 & 0xFFFFFFFF, frame_no << 16]
    return ubx_frame(0x02, 0x13, bytes([6, slot, 0, freq_id, 4, 0, 2, 0]) + struct.pack("<4I", *words))


def _glonass_values():
    return {"r": (12_345_678.5, -9_876_543.0, 19_000_000.0), "v": (1234.5, -2345.25, 345.0),
            "a": (9.3e-7, -1.86e-6, 0.0), "gamma": 1.819e-12, "tau": -6.1e-5, "n_t": 0, "n4": 0}


def test_glonass_strings_decode(tmp_path):
    # GPS time of the frames: week 2300, TOW0; Moscow day of it → t_b index 40 (10:00 MSK)
    t_ref = WEEK * 604800.0 + TOW0
    vals = _glonass_values()
    strings = glonass_strings(5, 40, vals)
    for v in strings.values():
        assert navbits.glonass_string_ok(v)
        for bit in (0, 7, 40, 84):
            assert not navbits.glonass_string_ok(v ^ (1 << bit))
    log = ubx_frame(0x02, 0x15, rawx_payload(TOW0, [(2.1e7, 1.1e8, -500.0, 6, 5, 0, 8, 0x0F)]))
    for m in (1, 2, 3, 4, 5):
        log += glonass_sfrbx(5, 8, strings[m], 7)
    bad = dict(strings)
    bad[3] ^= 1 << 50  # a second satellite whose string 3 is hit: no ephemeris
    for m in (1, 2, 3, 4):
        log += glonass_sfrbx(9, 3, bad[m], 7)
    f = tmp_path / "glo.ubx"
    f.write_bytes(log)
    g, r = read_ubx(f)
    ge = g["gnss/glonass_ephemeris"]
    assert len(ge) == 1 and ge["prn"][0] == 5 and ge["glo_freq"][0] == 1
    assert np.allclose(ge["r_e"][0], vals["r"], atol=0.5)
    assert np.allclose(ge["v_e"][0], vals["v"], atol=1e-3)
    assert np.allclose(ge["a_e"][0], vals["a"], atol=1e-6)
    assert ge["gamma_n"][0] == pytest.approx(vals["gamma"], abs=1e-13)
    assert ge["tau_n"][0] == pytest.approx(vals["tau"], abs=1e-9)
    # t_b = 40 × 15 min Moscow time on the Moscow day of t_ref, → GPS = MSK − 3 h + 18 s
    t_msk = t_ref + 3 * 3600 - 18
    expect = math.floor(t_msk / 86400) * 86400 + 40 * 900 - 3 * 3600 + 18
    assert ge["t_b"][0] == pytest.approx(expect + 86400 * round((t_msk - (expect + 3 * 3600 - 18)) / 86400))
    assert r["navigation"]["pages"]["GLONASS"] == {"decoded": 8, "failed": 1, "fail_reasons": {"Hamming": 1}}
    obs = g["gnss/obs"]
    assert obs["glo_freq"][0] == 1 and obs["freq_hz"][0] == pytest.approx(1602e6 + 0.5625e6)


def test_glonass_day_from_n4_nt():
    vals = dict(_glonass_values(), n4=8, n_t=100)  # 8th four-year interval from 1996: 2024, day 100
    s = glonass_strings(3, 4, vals)
    row = navbits.decode_glonass(s, 0, t_ref=0.0, leap_s=18)
    import datetime as dt

    day = (dt.date(2024, 1, 1) + dt.timedelta(days=99) - dt.date(1980, 1, 6)).days
    assert row["t_b"] == pytest.approx(day * 86400 + 4 * 900 - 3 * 3600 + 18)


def esf_raw_payload(samples: list[tuple[int, tuple, tuple]]) -> bytes:
    out = bytes(4)
    for stag, gyro, acc in samples:
        for typ, val, scale in ((14, gyro[0], 2**-12), (13, gyro[1], 2**-12), (5, gyro[2], 2**-12),
                                (16, acc[0], 2**-10), (17, acc[1], 2**-10), (18, acc[2], 2**-10)):
            raw = int(round(val / scale)) & 0xFFFFFF
            out += struct.pack("<II", raw | typ << 24, stag)
    return out


def test_esf_raw_synthetic(tmp_path):
    """1 Hz RAWX epochs with 10 Hz ESF-RAW messages (sensor ticks of 1 ms) in between."""
    gyro, acc = (1.5, -2.25, 30.0), (0.5, -0.25, 9.80665)  # deg/s, m/s^2
    log = b""
    tick0 = 4_000_000
    for k in range(20):
        log += ubx_frame(0x02, 0x15, rawx_payload(TOW0 + k, [(2.1e7, 1.1e8, -500.0, 0, 5, 0, 0, 0x07)]))
        for j in range(10):
            stag = tick0 + 1000 * k + 100 * j + 20  # measured 20 ms after the epoch
            log += ubx_frame(0x10, 0x03, esf_raw_payload([(stag, gyro, acc)]))
    f = tmp_path / "esf.ubx"
    f.write_bytes(log)
    g, r = read_ubx(f)
    imu = g["imu"]
    assert len(imu) == 199 and r["messages"]["ESF-RAW"]["decoded"] == 200
    dt = np.diff(imu["t"])
    assert np.allclose(dt, 0.1, atol=1e-6)
    assert r["esf"]["tick_s"] == pytest.approx(1e-3, rel=1e-4)
    assert np.allclose(imu["dtheta"], np.radians(gyro) * 0.1, rtol=1e-3)
    assert np.allclose(imu["dvel"], np.asarray(acc) * 0.1, rtol=1e-3)
    # absolute time: within half an epoch of the truth (documented accuracy of the alignment)
    t_true = WEEK * 604800.0 + TOW0 + 0.02 + 0.1 * np.arange(1, 200)
    assert np.all(np.abs(imu["t"] - t_true) < 0.5)


def test_synthetic_frames_are_valid_ubx():
    """pyubx2 (an independent parser) accepts the frames these tests build."""
    pyubx2 = pytest.importorskip("pyubx2")
    msg = pyubx2.UBXReader.parse(ubx_frame(0x10, 0x03, esf_raw_payload([(1000, (1.0, 2.0, 3.0), (0.1, 0.2, 9.8))])))
    assert msg.identity == "ESF-RAW"
    msg = pyubx2.UBXReader.parse(ubx_frame(0x02, 0x15, rawx_payload(TOW0, [(2.1e7, 1.1e8, -500.0, 0, 5, 0, 0, 7)])))
    assert msg.identity == "RXM-RAWX" and msg.svId_01 == 5 and msg.prMes_01 == 2.1e7


def test_nav_pvt_only_uses_week_hint(tmp_path):
    """NAV-PVT without RXM-RAWX: time from iTOW + the week hint; ENU velocity, σ mapping."""
    pl = bytearray(92)
    struct.pack_into("<I", pl, 0, int(TOW0 * 1000))
    struct.pack_into("<HBBBBB", pl, 4, 2024, 2, 3, 4, 5, 6)
    pl[20], pl[21], pl[23] = 3, 0x01 | (2 << 6), 12
    struct.pack_into("<iiii", pl, 24, int(11.5e7), int(48.25e7), 500_000, 450_000)
    struct.pack_into("<IIiii", pl, 40, 20, 30, 1000, -2000, 300)
    struct.pack_into("<I", pl, 68, 60)
    f = tmp_path / "pvt.ubx"
    f.write_bytes(ubx_frame(0x01, 0x07, bytes(pl)))
    g, _ = read_ubx(f, week_hint=WEEK)
    pos, vel = g["gnss/pos"], g["gnss/vel"]
    assert pos["t"][0] == WEEK * 604800.0 + TOW0
    assert pos["lat"][0] == pytest.approx(math.radians(48.25)) and pos["h"][0] == 500.0
    assert pos["sol_type"][0] == 23 and pos["sol_status"][0] == 0
    assert np.allclose(pos["sigma_enu"][0], (0.02 / math.sqrt(2), 0.02 / math.sqrt(2), 0.03))
    assert np.allclose(vel["v_enu"][0], (-2.0, 1.0, -0.3))
