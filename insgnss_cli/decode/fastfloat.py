"""A compiled reader of plain numeric text tables, bit-identical to ``np.loadtxt`` on what it accepts.

Each field is read with the exact fast path of Clinger (1990, "How to read floating point numbers
accurately", §4; also the first path of Lemire's fast_float): the decimal significand w as an
integer (trailing zeros kept aside, so they never count as digits) and the decimal exponent q from
the point position and the e/E exponent. When w ≤ 2^53 and |q| ≤ 22, w and 10^|q| are exact doubles
and one IEEE multiplication (q ≥ 0) or division (q < 0) is correctly rounded: the double strtod
(Python's ``PyOS_string_to_double``, which ``np.loadtxt`` calls) returns. Anything else — more
digits, a larger exponent, nan/inf, hex, a second point, a lone sign, an unknown byte, an empty
field, a blank line, a bare CR, a column count not allowed or changing — makes the reader bail,
and the caller reads that block the slow way (with its counts and one-line errors).
"""

from __future__ import annotations

import numpy as np
from numba import njit

BAILED = -1  # a line the fast path does not read
FULL = -2  # ``out`` has no room for the next value

_TWO_POW_53 = 1 << 53  # the largest significand that is an exact double with all below it
_POW10 = np.array([float(10**k) for k in range(23)])  # 10^0 .. 10^22: exact doubles (5^22 < 2^53)
_SPACE, _TAB, _LF, _CR = 32, 9, 10, 13


@njit(cache=True)
def parse_table(text: np.ndarray, sep: int, allowed: np.ndarray, out: np.ndarray) -> tuple[int, int]:
    """Read lines of numbers (``text``: uint8 bytes) into ``out`` (flat float64, row after row).

    ``sep``: -1 for runs of spaces/tabs, else the delimiter byte (spaces/tabs allowed around
    fields). Line ends LF or CR LF; the last line may have none. Every line must have the same
    column count, one of ``allowed``. Returns (lines, columns), or (BAILED, line index) when a line
    is not read (an empty text too), or (FULL, line index) when ``out`` has no room.

    One function with the field reader written in: a call per field (the array passed, reference
    counted) cost more than the reading itself.
    """
    n = len(text)
    i = 0
    line = 0
    k = 0
    ncols = -1
    while i < n:
        col = 0
        while True:
            while i < n and (text[i] == _SPACE or text[i] == _TAB):
                i += 1
            if i == n or text[i] == _LF or (text[i] == _CR and i + 1 < n and text[i + 1] == _LF):
                break  # end of line (here only for an empty or whitespace-only line)
            if k == len(out):
                return FULL, line
            # --- the field: [sign] digits [. digits] [e|E [sign] digits] ---
            neg = text[i] == 45
            if neg or text[i] == 43:  # '-' / '+'
                i += 1
            w = 0  # the digits as an integer (< 10^18 < 2^63 when no more than 18 digits)
            first = i
            point = -1
            while i < n:
                c = text[i]
                if 48 <= c <= 57:
                    w = w * 10 + (np.int64(c) - 48)
                elif c == 46 and point < 0:  # '.'
                    point = i
                else:
                    break
                i += 1
            nd = i - first - (point >= 0)
            if nd == 0:
                return BAILED, line
            q = 0 if point < 0 else point + 1 - i  # minus the digits after the point: value = w × 10^q
            if nd > 18:  # (rare) again, without leading zeros and with the trailing zeros moved into q
                w, zeros = 0, 0
                for j in range(first, i):
                    c = text[j]
                    if c == 48:
                        if w != 0:  # (leading zeros are nothing)
                            zeros += 1
                    elif c != 46:
                        while zeros > 0 and w <= _TWO_POW_53:
                            w *= 10
                            zeros -= 1
                        if w > _TWO_POW_53:
                            return BAILED, line
                        w = w * 10 + (np.int64(c) - 48)
                q += zeros
            if i < n and (text[i] == 101 or text[i] == 69):  # 'e' / 'E'
                i += 1
                eneg = i < n and text[i] == 45
                if i < n and (eneg or text[i] == 43):
                    i += 1
                e, j = 0, i
                while j < n and 48 <= text[j] <= 57:
                    if e < 100000:  # bounded: far out of range already (or 0 × 10^that)
                        e = e * 10 + (np.int64(text[j]) - 48)
                    j += 1
                if j == i:
                    return BAILED, line
                i = j
                q += -e if eneg else e
            while (w > _TWO_POW_53 or q < -22) and w != 0 and w % 10 == 0:  # trailing zeros: exact to move
                w //= 10
                q += 1
            ok, value = True, 0.0
            if w == 0:
                value = 0.0
            elif w > _TWO_POW_53:
                ok = False
            elif 0 <= q <= 22:
                value = float(w) * _POW10[q]  # Clinger's fast path: one correctly rounded operation
            elif -22 <= q < 0:
                value = float(w) / _POW10[-q]
            else:
                ok = False
            if neg:
                value = -value
            if not ok:
                return BAILED, line
            out[k] = value
            k += 1
            col += 1
            # --- after the field: a separator or the line end ---
            j = i
            while i < n and (text[i] == _SPACE or text[i] == _TAB):
                i += 1
            if i == n or text[i] == _LF or (text[i] == _CR and i + 1 < n and text[i + 1] == _LF):
                break
            if sep >= 0:
                if text[i] != sep:
                    return BAILED, line
                i += 1
                while i < n and (text[i] == _SPACE or text[i] == _TAB):
                    i += 1
                if i == n or text[i] == _LF or text[i] == _CR:
                    return BAILED, line  # an empty last field
            elif i == j:
                return BAILED, line  # no separator after the number ("1.2.3", "0x10")
        if col == 0:
            return BAILED, line  # blank line
        if ncols < 0:
            for a in allowed:
                if a == col:
                    ncols = col
            if ncols < 0:
                return BAILED, line
        elif col != ncols:
            return BAILED, line
        if i < n:
            i += 2 if text[i] == _CR else 1
        line += 1
    if line == 0:
        return BAILED, 0  # no line at all
    return line, ncols
