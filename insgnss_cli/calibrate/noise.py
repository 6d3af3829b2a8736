"""IMU driving noise (white part) for ``insgnss calibrate`` from the trial's static span.

The span: the longest still span of the ZUPT stillness detector (calibrate/allan.py
``detect_static_span``; on a car with the engine running the "noise" is mostly vibration). With
at least ``allan.MIN_SPAN_S`` of data the Allan −½ fit of calibrate/allan.py gives ARW/VRW per
axis; on a shorter span (a drive's start, at least ``MIN_STATIC_S``) the white level comes from
the data directly: gyros from the sample scatter, σ of the per-sample rates (linear trend removed)
× √Δt; accelerometers from the overlapping Allan deviation at τ = ``ACCEL_TAU_S`` × √τ
(allan.overlapping_avar), where engine vibration, which is oscillatory and does not random-walk
the velocity, has averaged out. The config value suggested is the worst (largest) axis of each
(as allan.py's imu: block; one number each in the filter). These two rules were checked on one
real drive only (docs/calibration.md): on rtklibexplorer drive_0708 the per-sample accelerometer
scatter (3.4 m/s/√h on the vertical axis) makes the outage drift 45 % worse than the τ = 1 s level.
The span: ``span_s`` when given and still by the alignment's test (calibrate passes the static
alignment span), else the detected one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from insgnss_cli.calibrate import allan
from insgnss_cli.errors import InputError

MIN_STATIC_S = 5.0
ACCEL_TAU_S = 1.0


@dataclass
class Noise:
    arw_deg_rt_h: list[float] | None  # per axis
    vrw_m_s_rt_h: list[float] | None
    span_s: tuple[float, float] | None
    method: str
    note: str

    def summary(self, which: str) -> float | None:
        v = self.arw_deg_rt_h if which == "arw" else self.vrw_m_s_rt_h
        return None if v is None else float(np.max(v))


def _detrended_std(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    A = np.stack((np.ones_like(t), t - t.mean()), axis=1)
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    return np.std(x - A @ coef, axis=0, ddof=2)


def static_noise(t: np.ndarray, dtheta: np.ndarray, dvel: np.ndarray,
                 span_s: tuple[float, float] | None = None) -> Noise:
    if span_s is not None:
        from insgnss_cli.nav.alignment import level

        a, b = span_s
        try:  # the alignment's own stationarity test (block means: vibration passes, motion does not)
            level(t, dtheta, dvel, t_start=float(t[0]) + a, span_s=b - a)
        except InputError:
            span_s = None  # the alignment span moves (or is too short): detect one
    if span_s is None:
        try:
            a, b = allan.detect_static_span(t, dtheta, dvel)
        except InputError as exc:
            return Noise(None, None, None, "static span", f"not observable: {exc}")
    t0 = float(t[0])
    sel = (t - t0 >= a) & (t - t0 <= b)
    sel[0] = False
    ts, th, tv = t[sel], dtheta[sel], dvel[sel]
    length = float(ts[-1] - ts[0]) if len(ts) > 1 else 0.0
    if length < MIN_STATIC_S:
        return Noise(None, None, (a, b), "static span", f"not observable: the longest still span is {length:.1f} s")
    if length >= allan.MIN_SPAN_S:
        res = allan.analyse(ts, th, tv)
        arw = [f.white * allan.RAD_RT_S_TO_DEG_RT_H if f.white else math.nan for f in res.gyro]
        vrw = [f.white * allan.M_S_RT_S_TO_M_S_RT_H if f.white else math.nan for f in res.accel]
        if all(math.isfinite(x) for x in arw + vrw):
            return Noise(arw, vrw, (a, b), "Allan deviation -1/2 fit on the static span", "")
    dt = np.diff(t)[np.flatnonzero(sel) - 1]
    rates_w = th / dt[:, None]
    root_dt = math.sqrt(float(np.median(dt)))
    arw = _detrended_std(ts, rates_w) * root_dt * allan.RAD_RT_S_TO_DEG_RT_H
    tau0 = length / (len(ts) - 1)
    m = max(1, int(round(ACCEL_TAU_S / tau0)))
    if len(ts) < 3 * m:
        m = max(1, len(ts) // 3)
    avar = allan.overlapping_avar(tv, tau0, np.array([m]))[0]
    vrw = np.sqrt(avar * m * tau0) * allan.M_S_RT_S_TO_M_S_RT_H
    return Noise([float(x) for x in arw], [float(x) for x in vrw], (a, b),
                 "gyro: sample scatter on the static span, sigma of the per-sample rates (trend removed) x sqrt(dt); "
                 f"accel: Allan deviation at tau = {m * tau0:.2f} s x sqrt(tau)",
                 f"span of {length:.1f} s (an Allan fit needs {allan.MIN_SPAN_S:g} s): white level only; "
                 "on a moving platform at rest this includes vibration of the vehicle or the hand, not the "
                 "sensor's noise alone")
