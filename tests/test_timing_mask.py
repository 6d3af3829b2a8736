"""timing.monotonic_mask: the rows kept and each reason counted, on series built with known faults; the
shortcut for a series already in order gives what the full cleaning gives."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.timing import monotonic_mask


def _series(n: int = 2000, dt: float = 0.005, gap_at: int | None = None, gap_s: float = 0.0) -> np.ndarray:
    t = 1.4e9 + np.arange(n) * dt + np.random.default_rng(n).normal(0.0, 1e-6, n)
    if gap_at is not None:
        t[gap_at:] += gap_s
    return t


@pytest.mark.parametrize("gap_s", [0.0, 0.05, 3.0], ids=["clean", "short-gap", "long-gap"])
def test_series_in_order_is_cleaned_as_by_the_full_path(gap_s):
    """A NaN in front sends the same series down the full path (outlier runs, running maximum):
    the same rows, median and gaps come out of both."""
    t = _series(gap_at=700 if gap_s else None, gap_s=gap_s)
    keep, check = monotonic_mask(t)
    keep_full, check_full = monotonic_mask(np.concatenate(([np.nan], t)))
    assert keep.all() and np.array_equal(keep_full[1:], keep) and not keep_full[0]
    fast, full = check.as_dict(), check_full.as_dict()
    assert full.pop("nonfinite") == 1 and fast.pop("nonfinite") == 0
    assert fast == full
    assert fast["median_dt_s"] == pytest.approx(0.005, abs=5e-7)  # (times near 1.4e9 s: 2.4e-7 s steps)
    assert len(fast["gaps"]) == (1 if gap_s else 0)
    if gap_s:
        assert fast["gaps"][0] == [float(t[699]), float(t[700])]


def test_faults_are_dropped_and_counted():
    """One duplicate, one step back, one absurd time (week 9999) and a NaN: each dropped and counted,
    every other row kept in file order."""
    t = _series(1000)
    t[100] = t[99]  # duplicate
    t[200] = t[199] - 0.5  # backwards
    t[300] = 1.4e9 + 9999 * 604800.0  # isolated absurd time
    t[400] = np.nan
    keep, check = monotonic_mask(t)
    d = check.as_dict()
    assert (d["duplicates"], d["backwards"], d["outliers"], d["nonfinite"]) == (1, 1, 1, 1)
    assert np.flatnonzero(~keep).tolist() == [100, 200, 300, 400]
    assert np.all(np.diff(t[keep]) > 0)
