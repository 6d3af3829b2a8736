"""Broadcast group delays per signal: what a single-frequency user subtracts from the broadcast
satellite clock (GPS/QZSS T_GD, Galileo BGDs, BeiDou TGD1/TGD2)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from insgnss_cli.gnss.signals import DEFAULT_SIGNAL, carrier_frequency_hz
from insgnss_cli.schema import NAV_SOURCES, SYSTEMS


def group_delay_s(
    eph_rows: Mapping[str, np.ndarray], system: np.ndarray | int, signal: bytes | np.ndarray | None = None
) -> np.ndarray:
    """Group delay (s) to subtract from the broadcast clock for a single-frequency user of ``signal``.

    ``eph_rows``: ephemeris columns of the rows in use (``tgd``, optional ``tgd2``, ``nav_source``);
    ``system``: system code(s); ``signal``: RINEX code(s) (one for all rows, or one per row; None:
    each system's :data:`~insgnss_cli.gnss.signals.DEFAULT_SIGNAL`). Δt_SV,signal = Δt_SV − result.

    * GPS/QZSS: the clock refers to the L1/L2 P(Y) ionosphere-free combination; band k gets
      (f_L1/f_k)²·T_GD (IS-GPS-200 §20.3.3.3.3.2: T_GD on L1, γ·T_GD on L2). L5 without the
      CNAV ISCs uses the same scaling (an approximation at the decimetre level).
    * Galileo (OS SIS ICD §5.1.5): ``tgd`` = BGD(E1,E5a), ``tgd2`` = BGD(E1,E5b). E1 uses
      BGD(E1,E5b) with an I/NAV clock and BGD(E1,E5a) with an F/NAV clock (``nav_source``;
      I/NAV when unknown, BGD(E1,E5a) when BGD(E1,E5b) is absent); E5a (f1/f5a)²·BGD(E1,E5a);
      E5b (f1/f5b)²·BGD(E1,E5b); other bands 0.
    * BeiDou (BDS-SIS-ICD §5.2.4.10): the D1/D2 clock refers to B3I: B1I (C2x) TGD1 = ``tgd``,
      B2I (C7x) TGD2 = ``tgd2``, B3I and others 0.
    * GLONASS, SBAS and anything else: 0 (no group delay in the tables).
    """
    tgd = np.asarray(eph_rows["tgd"], dtype=float)
    n = tgd.shape[0] if tgd.ndim else 1
    system = np.broadcast_to(np.asarray(system, dtype=np.int64), (n,))
    tgd2 = np.asarray(eph_rows["tgd2"], dtype=float) if "tgd2" in eph_rows else np.full(n, np.nan)
    nav = np.asarray(eph_rows["nav_source"], dtype=float) if "nav_source" in eph_rows else np.full(n, -1.0)
    if signal is None:
        sig = np.array([DEFAULT_SIGNAL.get(int(s), b"C1C") for s in system], dtype="S8")
    else:
        sig = np.broadcast_to(np.asarray(signal, dtype="S8"), (n,))
    band = np.array([bytes(x)[1:2] for x in sig], dtype="S1") if n else np.zeros(0, "S1")
    out = np.zeros(n)
    gps_like = (system == SYSTEMS["GPS"]) | (system == SYSTEMS["QZSS"])
    f1 = 1575.42e6
    for b in (b"1", b"2", b"5", b"6"):
        sel = gps_like & (band == b)
        if sel.any():
            out[sel] = (f1 / carrier_frequency_hz(SYSTEMS["GPS"], b"C" + b + b"C")) ** 2 * tgd[sel]
    gal = system == SYSTEMS["GALILEO"]
    bgd_e5b = np.where(np.isfinite(tgd2), tgd2, tgd)
    fnav = nav == NAV_SOURCES["FNAV"]
    e1 = gal & (band == b"1")
    out[e1] = np.where(fnav[e1], tgd[e1], bgd_e5b[e1])
    e5a = gal & (band == b"5")
    out[e5a] = (f1 / 1176.45e6) ** 2 * tgd[e5a]
    e5b = gal & (band == b"7")
    out[e5b] = (f1 / 1207.14e6) ** 2 * bgd_e5b[e5b]
    bds = system == SYSTEMS["BEIDOU"]
    b1i = bds & (band == b"2")
    out[b1i] = tgd[b1i]
    b2i = bds & (band == b"7")
    out[b2i] = np.nan_to_num(tgd2[b2i])
    return out
