"""The compiled table reader (decode/fastfloat.py): bit-identical to np.loadtxt on every value it
accepts, bails on everything else; and the text readers give the same tables and reports with it
as with the loadtxt path alone."""

from __future__ import annotations

import io
from decimal import Decimal

import numpy as np
import pytest

from insgnss_cli.decode import text
from insgnss_cli.decode.fastfloat import BAILED, FULL, parse_table

WEEK = 2300


def _parse(src: str, sep: str | None = None, allowed: tuple[int, ...] = (1,), room: int | None = None
           ) -> tuple[int, int, np.ndarray]:
    raw = src.encode("latin-1")
    out = np.full(room if room is not None else len(raw) + 1, np.nan)
    n, ncols = parse_table(np.frombuffer(raw, np.uint8), -1 if sep is None else ord(sep),
                           np.array(allowed, np.int64), out)
    return n, ncols, out[: max(n, 0) * max(ncols, 0)]


def _loadtxt(src: str, sep: str | None = None) -> np.ndarray:
    return np.loadtxt(io.BytesIO(src.encode("latin-1")), dtype=np.float64, delimiter=sep, comments=None,
                      ndmin=2, encoding="latin-1")


def _values(rng: np.random.Generator, n: int) -> np.ndarray:
    """Doubles of every magnitude the fast path takes and beyond, both signs, zeros and integers."""
    mag = 10.0 ** rng.uniform(-30, 30, n) * rng.uniform(1, 10, n)
    v = np.where(rng.random(n) < 0.5, -mag, mag)
    v[::17] = np.round(v[::17] * 1e-20)  # integers (and zeros of both signs)
    v[::29] = -0.0
    v[::31] = rng.integers(-(2**53), 2**53, len(v[::31])).astype(np.float64)  # 15-16 digit integers
    return v


def _styles(rng: np.random.Generator, v: np.ndarray) -> dict[str, list[str]]:
    def significands(lo: int, hi: int) -> list[str]:  # integers of lo to hi digits
        return [str(int(rng.integers(10 ** (int(d) - 1), 10 ** int(d), dtype=np.uint64)))
                for d in rng.integers(lo, hi + 1, len(v))]

    w, w_short, w_long = significands(1, 19), significands(1, 15), significands(15, 19)
    zeros = rng.integers(0, 26, len(v))
    q = rng.integers(-25, 26, len(v))  # decimal exponents around ±22
    k = rng.integers(0, 20, len(v))  # where the point goes
    signs = rng.choice(["", "-", "+"], len(v))
    return {
        "%.17g": [f"{x:.17g}" for x in v],
        "%.9f": [f"{x:.9f}" for x in v],
        "%.6e": [f"{x:.6e}" for x in v],
        "%.10E": [f"{x:.10E}" for x in v],
        "repr": [repr(float(x)) for x in v],
        "+%.15g": [f"{x:+.15g}" for x in v],
        "fixed, many zeros": [f"{s}{a[:c]}.{a[c:]}{'0' * z}"  # trailing zeros, then leading ones
                              for s, a, c, z in zip(signs, w_short, k, zeros, strict=True)]
        + [f"{s}0.{'0' * z}{a}" for s, a, z in zip(signs, w_short, zeros, strict=True)],
        "w e q": [f"{s}{a}e{b}" for s, a, b in zip(signs, w, q, strict=True)],
        "w, point, e q": [f"{s}{a[:c]}.{a[c:]}E{b:+03d}" for s, a, b, c in zip(signs, w, q, k, strict=True)],
        "15-19 digits": [f"{s}{a[:c]}.{a[c:]}" for s, a, c in zip(signs, w_long, k, strict=True)],
    }


STYLES = ["%.17g", "%.9f", "%.6e", "%.10E", "repr", "+%.15g", "fixed, many zeros", "w e q", "w, point, e q",
          "15-19 digits"]


@pytest.mark.parametrize("style", STYLES)
def test_every_accepted_value_is_bit_identical_to_loadtxt(style) -> None:
    rng = np.random.default_rng(STYLES.index(style))
    fields = _styles(rng, _values(rng, 3000))[style]
    expected = _loadtxt("\n".join(fields))[:, 0]
    for field, want in zip(fields, expected, strict=True):
        n, ncols, got = _parse(field)
        if n == BAILED:
            assert not _exact_fast_path(field), field
            continue
        assert (n, ncols) == (1, 1), field
        assert got.tobytes() == np.float64(want).tobytes(), (field, got[0], want)


def _exact_fast_path(field: str) -> bool:
    """Clinger's rule on the exact decimal value: significand w <= 2^53 and |q| <= 22 once the
    trailing zeros are moved into q (zero always)."""
    _, digits, q = Decimal(field).as_tuple()
    w = int("".join(map(str, digits)))
    while w and w % 10 == 0:
        w //= 10
        q += 1
    return w == 0 or (w <= 2**53 and -22 <= q <= 22)


def test_signs_zeros_and_exact_edges() -> None:
    cases = ["-0.0", "-0", "+0", "0e-999999", "-0.000e+5", "+1.5", "1.", ".5", "-.5e1", "9007199254740992",
             "9007199254740992000", "1e22", "1e-22", "900719925474099.1", "0.0000000000000000001234",
             "1.0000000000000000000000000000", "-1234567890123456000000e-28", "3.0e0000000000000000000001"]
    n, ncols, got = _parse("\n".join(cases))
    assert (n, ncols) == (len(cases), 1)
    assert got.tobytes() == _loadtxt("\n".join(cases))[:, 0].tobytes()
    assert np.signbit(got[:2]).all() and not np.signbit(got[2:4]).any() and np.signbit(got[4])


@pytest.mark.parametrize("src", ["nan", "-inf", "inf", "1e400", "1e23", "1e-23", "0x10", "1.2.3", "--1", "+-1", "-",
                                 "+", ".", "", "1e", "1e+", "e5", "1_000", "1,5", "1 2", "1\n2 3", "1\n\n2",
                                 "1\n   \n2", "1\r2", "1\r", "\xa01", "9007199254740993",
                                 "12345678901234567891", "1.0000000000000000001"])
def test_bails(src) -> None:
    assert _parse(src)[0] == BAILED


@pytest.mark.parametrize("src, sep, allowed", [
    ("1,2,\n", ",", (3,)), ("1,,3\n", ",", (3,)), (",2,3\n", ",", (3,)), ("1 2,3\n", ",", (2,)),
    ("1,2\n3,4,5\n", ",", (2, 3)), ("1 2 3\n", None, (2, 4)), ("1;2\n", ",", (2,)), ("1,2\n\n", ",", (2,)),
])
def test_bails_on_fields_and_columns(src, sep, allowed) -> None:
    assert _parse(src, sep, allowed)[0] == BAILED


def test_full_output_is_reported_not_overrun() -> None:
    n, line, _ = _parse("1 2\n3 4\n5 6\n", allowed=(2,), room=5)
    assert (n, line) == (FULL, 2)


@pytest.mark.parametrize("sep", [None, ","])
def test_tables_with_spacing_and_line_ends_match_loadtxt(sep) -> None:
    rng = np.random.default_rng(5)
    rows = rng.normal(0, 1, (400, 5)) * 10.0 ** rng.integers(-4, 5, (400, 5))
    pad = [" ", "  ", "\t", " \t "]
    lines = []
    for i, r in enumerate(rows):
        fields = [f"{x:.{rng.integers(1, 9)}{'ef'[i % 2]}}" for x in r]
        joined = (pad[i % 4] + (sep or "") + pad[(i + 1) % 4]).join(fields) if sep else pad[i % 4].join(fields)
        lines.append(pad[(i + 2) % 4] * (i % 3 == 0) + joined + " " * (i % 5 == 0) + "\r" * (i % 7 == 1))
    src = "\n".join(lines)  # CR LF on some lines, no line end on the last
    n, ncols, got = _parse(src, sep, (4, 5))
    assert (n, ncols) == (400, 5)
    assert got.tobytes() == _loadtxt(src, sep).ravel().tobytes()


# ---- the readers: the same tables and reports with the compiled reader as with loadtxt alone ----

@pytest.fixture
def fast_blocks(monkeypatch) -> list:
    """What each block given to the compiled reader gave (its line count, or None: bailed)."""
    got: list = []
    real = text._parse_fast
    monkeypatch.setattr(text, "_parse_fast", lambda *a: got.append(real(*a)) or got[-1])
    return got


def _read_both(monkeypatch, read):
    fast = read()
    with monkeypatch.context() as m:
        m.setattr(text, "_fast_sep", lambda layout: None)
        slow = read()
    return fast, slow


def _assert_same(fast, slow) -> None:
    (g_fast, r_fast), (g_slow, r_slow) = fast, slow
    assert r_fast == r_slow and g_fast.attrs == g_slow.attrs and g_fast.columns.keys() == g_slow.columns.keys()
    for key, column in g_slow.columns.items():
        assert g_fast[key].tobytes() == column.tobytes(), key


def test_kf_gins_imu_blocks_fast_and_slow_agree(tmp_path, monkeypatch, fast_blocks) -> None:
    """Small blocks: fast blocks, blocks with a comment, a NaN row, blank lines and a bad field mixed;
    long lines first and short ones after, so the row estimate runs short and the table grows."""
    monkeypatch.setattr(text, "CHUNK_BYTES", 4096)
    rng = np.random.default_rng(2)
    n = 3000
    rows = np.column_stack((100000.0 + 0.005 * np.arange(n), rng.normal(0, 1e-4, (n, 3)), rng.normal(0, 1e-3, (n, 3))))
    lines = [f"{r[0]:.3f} " + " ".join(f"{v:.14e}" if i < 600 else f"{v:.3e}" for v in r[1:])
             for i, r in enumerate(rows)]
    lines[1500] = lines[1500].rsplit(" ", 1)[0] + " nan"
    lines[2200:2200] = ["# a comment", "", "  "]
    path = tmp_path / "imu.txt"
    path.write_text("# KF-GINS IMU\n" + "\r\n".join(lines))
    fast, slow = _read_both(monkeypatch, lambda: text.read_kf_gins_imu(path, WEEK))
    _assert_same(fast, slow)
    assert fast[1]["skipped"] == {"non-finite value": 1, "comment": 2, "blank": 2}
    assert sum(s is not None for s in fast_blocks) >= 0.8 * len(fast_blocks) and None in fast_blocks  # both paths


def test_csv_and_pos_readers_fast_and_slow_agree(tmp_path, monkeypatch, fast_blocks) -> None:
    monkeypatch.setattr(text, "CHUNK_BYTES", 2048)
    n = 800
    t = 1.6e9 + 0.01 * np.arange(n)
    csv = tmp_path / "imu_sf.csv"
    csv.write_text("".join(f"{a:.4f}, {0.01 * i:.7f},{-1.0:.7f} ,{0.002:.7f},\t{1e-3:.7f},{2e-3:.7f},{3e-3:.7f},"
                           "0,0,0,0\n" for i, a in enumerate(t)))
    _assert_same(*_read_both(monkeypatch, lambda: text.read_imu_text(csv, "rtklibexplorer")))
    assert len(fast_blocks) > 10 and None not in fast_blocks
    fast_blocks.clear()
    pos = tmp_path / "sol.pos"
    head = "%  GPST          latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  " \
           "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n"
    pos.write_text(head + "".join(f"2020/01/01 00:{i // 6000:02d}:{i % 6000 / 100:06.3f} {30.5 + i * 1e-9:14.9f} "
                                  f"{114.3:14.9f} {20.0 + i * 1e-4:10.4f}   1  12   0.0100   0.0100   0.0200   "
                                  f"0.0000   0.0000   0.0000   0.00   99.9\n" for i in range(n)))
    fast, slow = _read_both(monkeypatch, lambda: text.read_gnss_text(pos, "rtklib-pos"))
    assert fast[1] == slow[1] and len(fast_blocks) > 20 and None not in fast_blocks
    for name in slow[0]:
        _assert_same((fast[0][name], {}), (slow[0][name], {}))


def test_line_ends_and_bare_lf_count_with_mixed_line_ends(tmp_path, monkeypatch) -> None:
    """The rtklibexplorer time-tag fit needs each row's line end and the LFs without CR (counted from
    the LF positions per block): checked against the whole file's bytes."""
    monkeypatch.setattr(text, "CHUNK_BYTES", 1024)
    rows = [f"{0.01 * i:.4f},1,2,3,4,5,{i}" for i in range(3000)]
    path = tmp_path / "imu.csv"
    path.write_bytes(("\r\n".join(rows[:1000]) + "\n" + "\n".join(rows[1000:2000]) + "\r\n"
                      + "\r\n".join(rows[2000:]) + "\r\n").encode())
    tab = text._read_table(path, lambda first, header: text._Layout((7,), ","), need_ends=True)
    raw = path.read_bytes()
    assert tab.lf_only == raw.count(b"\n") - raw.count(b"\r\n") == 1000
    line_ends = np.flatnonzero(np.frombuffer(raw, np.uint8) == 10) + 1
    np.testing.assert_array_equal(tab.ends, line_ends[tab.numbers - 1])
    assert len(tab.data) == 3000 and tab.data[:, 6].tolist() == list(range(3000))
