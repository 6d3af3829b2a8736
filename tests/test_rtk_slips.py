"""Cycle-slip tests of gnss/rtk/slips.py on synthetic arcs: each detector fires on its own slip."""

from __future__ import annotations

import numpy as np
import pytest

from insgnss_cli.gnss.rtk.observations import half_cycle_changes
from insgnss_cli.gnss.rtk.slips import SlipThresholds, detect_slips

C = 299792458.0
LAM = np.tile([C / 1575.42e6, C / 1227.60e6, np.nan], (3, 1))  # three GPS satellites, L1 and L2


def _arc(n: int = 60, dt: float = 1.0, seed: int = 0):
    """Three clean arcs: ranges changing by −400…600 m/s, ionosphere drifting slowly, 2 mm-cycle /
    0.2 m noise, plus a receiver clock drifting 30 m/s common to all (the Doppler test removes it)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt
    mu = (LAM[0, :2] / LAM[0, 0]) ** 2
    shape = (n, 3, 3)
    phase, psr, dop = np.full(shape, np.nan), np.full(shape, np.nan), np.full(shape, np.nan)
    for s, rate in enumerate((600.0, -400.0, 150.0)):
        rho = 2.2e7 + (rate + 30.0) * t
        iono = 3.0 + 0.001 * t  # metres at L1
        for f in range(2):
            phase[:, s, f] = (rho - mu[f] * iono) / LAM[0, f] + 1e5 + rng.normal(0, 0.002, n)
            psr[:, s, f] = rho + mu[f] * iono + rng.normal(0, 0.2, n)
            dop[:, s, f] = -(rate + 30.0) / LAM[0, f] + rng.normal(0, 0.05, n)
    return t, phase, psr, dop, np.zeros(shape, bool)


def test_clean_arc_has_no_slip_but_its_start():
    t, ph, p, d, lli = _arc()
    fl = detect_slips(t, ph, p, d, lli, LAM, SlipThresholds())
    assert fl.slip[0, :, :2].all() and not fl.slip[1:].any()
    assert fl.counts == {"lli": 0, "locktime": 0, "geometry_free": 0, "melbourne_wubbena": 0, "doppler": 0}


def test_lli_flag():
    t, ph, p, d, lli = _arc()
    lli[30, 0, 1] = True
    fl = detect_slips(t, ph, p, d, lli, LAM, SlipThresholds())
    assert fl.slip[30, 0, 1] and fl.counts["lli"] == 1


@pytest.mark.parametrize("n1,n2,test", [(1, 0, "geometry_free"), (0, -3, "geometry_free"),
                                        (9, 7, "melbourne_wubbena")])
def test_integer_slips_found(n1, n2, test):
    """One L1 cycle (19 cm of geometry-free jump); a (9, 7) pair leaves the geometry-free combination
    within 2.4 cm (9·λ1 − 7·λ2 ≈ −0.0238 m: under the 5 cm threshold) and is caught by the
    Melbourne–Wübbena combination (2 wide-lane cycles)."""
    t, ph, p, d, lli = _arc()
    ph[40:, 0, 0] += n1
    ph[40:, 0, 1] += n2
    th = SlipThresholds(doppler_cycles=1e9)  # the Doppler test off: each combination alone
    fl = detect_slips(t, ph, p, d, lli, LAM, th if test != "melbourne_wubbena" else
                      SlipThresholds(mw_cycles=1.5, doppler_cycles=1e9))
    assert fl.slip[40, 0, 0] and fl.slip[40, 0, 1]
    assert fl.counts[test] >= 1
    assert not fl.slip[41:].any()


def test_doppler_catches_a_geometry_free_silent_slip():
    """Slips of 77 and 60 cycles leave the geometry-free combination unchanged (77λ1 − 60λ2 ≈ 0.2 mm);
    with the Melbourne–Wübbena test off, the Doppler test finds them (77 and 60 cycles off the
    Doppler-integrated phase change)."""
    t, ph, p, d, lli = _arc()
    ph[25:, 0, 0] += 77
    ph[25:, 0, 1] += 60
    fl = detect_slips(t, ph, p, d, lli, LAM, SlipThresholds(mw_cycles=1e9))
    assert fl.slip[25, 0, 0] and fl.slip[25, 0, 1] and fl.counts["doppler"] == 2
    assert not fl.slip[25, 1:].any()  # the other satellites, after the common clock drift is removed


def test_lock_time_restart_and_saturation():
    t, ph, p, d, lli = _arc()
    lock = np.broadcast_to(t[:, None, None], ph.shape).copy()
    lock[:, 2] = np.minimum(lock[:, 2], 30.0)  # satellite 2: a u-blox lock time saturating: no slip
    lock[20:, 1, 0] = t[20:] - t[20] + 0.4  # satellite 1 L1: tracking restarted between epochs 19 and 20
    fl = detect_slips(t, ph, p, d, lli, LAM, SlipThresholds(), lock)
    assert fl.slip[20, 1, 0] and fl.counts["locktime"] == 1
    assert not fl.slip[1:, 2].any() and not fl.slip[21:].any()


def test_half_cycle_resolution_and_added_flag_restart_the_ambiguity():
    have = np.ones((8, 2, 1), bool)
    half = np.zeros((8, 2, 1), bool)
    added = np.zeros((8, 2, 1), bool)
    half[:3, 0] = True  # satellite 0: parity unknown for 3 epochs, then known
    added[5:, 1] = True  # satellite 1: the receiver adds ½ cycle from epoch 5 on
    have[4, 1] = False  # (a gap before it: the change is still seen against epoch 3)
    ch = half_cycle_changes(have, half, added)
    assert ch[3, 0, 0] and ch[5, 1, 0] and ch.sum() == 2
