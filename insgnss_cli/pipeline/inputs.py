"""Stage 1 — inputs: the trial (a file, or the configured sources converted into a cached trial) and
the IMU increments in the body frame (processing window, time offset, mounting rotation, short gaps
bridged, long ones refused).

Takes: the config. Returns: the :class:`Trial` and (t, dθ, Δv, info) in the body frame.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np

from insgnss_cli.config import Config, TrialSources
from insgnss_cli.convert import Sources, convert, decode_warnings
from insgnss_cli.errors import InputError
from insgnss_cli.nav.frames import euler_to_C_b_l
from insgnss_cli.store import Trial, input_record

DEG = math.pi / 180.0
MAX_BRIDGED_GAP_S = 0.05
MAX_RATE_RAD_S = 100.0  # 5 700 deg/s: beyond the range of any IMU (tactical gyros reach ±2 000 deg/s)
MAX_SPECIFIC_FORCE_M_S2 = 10_000.0  # about 1 000 g: beyond any IMU's accelerometers (high-g MEMS: ±200 g)
LARGE_TIME_OFFSET_S = 1.0  # an IMU time offset beyond this is more likely a unit slip than a clock


def load_trial(cfg: Config) -> Trial:
    """The trial file, or the sources converted into a cached trial (keyed by input hashes)."""
    if isinstance(cfg.trial, Path):
        return Trial(cfg.trial)
    src = _sources(cfg.trial)
    key = hashlib.sha256(json.dumps([input_record(p) for p in src.files()] +
                                    [src.gps_week, src.imu_type, src.imu_format, src.gnss_format,
                                     src.reference_format], sort_keys=True).encode()).hexdigest()[:16]
    cached = cfg.output.dir / ".cache" / f"trial-{key}.h5"
    if not cached.exists():
        convert(src, cached)
    return Trial(cached)


def source_warnings(cfg: Config, trial: Trial) -> list[str]:
    """What decoding the configured sources dropped or doubted (convert's warning, from the trial's
    decode report: also when the converted trial came from the cache); none for a trial file, whose
    convert said it."""
    return [] if isinstance(cfg.trial, Path) else decode_warnings(trial.decode_report)


def _sources(t: TrialSources) -> Sources:
    return Sources(
        novatel=list(t.novatel), adis=t.adis,
        imu_text=t.imu_text.path if t.imu_text else None, imu_format=t.imu_text.format if t.imu_text else None,
        gnss_text=t.gnss_text.path if t.gnss_text else None, gnss_format=t.gnss_text.format if t.gnss_text else None,
        reference_file=t.reference_file.path if t.reference_file else None,
        reference_format=t.reference_file.format if t.reference_file else None,
        gps_week=t.gps_week, imu_type=t.imu_type,
    )  # fmt: skip


ZERO_RUN_SAMPLES = 10  # consecutive samples with all six increments exactly 0 that are doubted


def _longest_zero_run(dth: np.ndarray, dv: np.ndarray) -> tuple[int, int] | None:
    """(first index, length) of the longest run of at least :data:`ZERO_RUN_SAMPLES` samples whose six
    increments are all exactly 0, or None. One zero axis, or one zero sample, is a legal reading."""
    zero = ~(dth.any(axis=1) | dv.any(axis=1))
    if np.count_nonzero(zero) < ZERO_RUN_SAMPLES:
        return None
    edges = np.diff(np.concatenate(([0], zero.view(np.int8), [0])))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    i = int(np.argmax(ends - starts))
    return (int(starts[i]), int(ends[i] - starts[i])) if ends[i] - starts[i] >= ZERO_RUN_SAMPLES else None


def imu_in_body(trial: Trial, cfg: Config) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """IMU increments rotated into the body frame; short gaps bridged, long ones refused."""
    imu = trial["imu"]
    t, dth, dv = imu["t"] + cfg.imu.time_offset_s, imu["dtheta"], imu["dvel"]
    window: dict = {}
    if abs(cfg.imu.time_offset_s) > LARGE_TIME_OFFSET_S:
        window["warnings"] = [f"imu.time_offset_s = {cfg.imu.time_offset_s:g} s is large for an IMU time offset "
                              "(typically milliseconds to 0.1 s): the value is in seconds — was it meant in ms?"]
    if len(t) and (cfg.processing.start_s is not None or cfg.processing.end_s is not None):
        t_trial0 = float(t[0])
        a, b = cfg.processing.bounds(t_trial0)
        cut = (t >= a) & (t <= b)
        window.update({"trial_t0": t_trial0, "processing_window_s": [cfg.processing.start_s or 0.0,
                                                                     cfg.processing.end_s],
                       "samples_cut": int((~cut).sum())})
        if cut.sum() < 100:
            end = "end" if cfg.processing.end_s is None else f"{cfg.processing.end_s:g}"
            raise InputError(f"the processing window {cfg.processing.start_s or 0.0:g}–{end} s holds only "
                             f"{int(cut.sum())} IMU samples; the trial's IMU data span 0–{t[-1] - t_trial0:.1f} s "
                             "(seconds after its first IMU sample)", "processing")
        t, dth, dv = t[cut], dth[cut], dv[cut]
    finite = np.isfinite(dth).all(axis=1) & np.isfinite(dv).all(axis=1)
    interval = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    with np.errstate(invalid="ignore", over="ignore"):  # (the non-finite rows are counted apart)
        # squared norms row by row (einsum: no N×3 temporary of squares)
        absurd = finite & ((np.einsum("ij,ij->i", dth, dth) > (MAX_RATE_RAD_S * interval) ** 2)
                           | (np.einsum("ij,ij->i", dv, dv) > (MAX_SPECIFIC_FORCE_M_S2 * interval) ** 2))
    range_note = (f" (|ω| > {MAX_RATE_RAD_S:g} rad/s or |f| > {MAX_SPECIFIC_FORCE_M_S2:g} m/s² over the nominal "
                  "interval: a damaged value or a wrong unit)")
    dropped = [(drop, what, note) for drop, what, note in (  # the decoders drop non-finite samples already
        (~finite, "a non-finite increment", ""), (absurd, "an increment beyond any IMU's range", range_note))
        if drop.any()]
    for drop, what, note in dropped:  # dropped; the gap they leave is bridged or refused below
        k = int(np.argmax(drop))
        window.setdefault("warnings", []).append(
            f"imu: {int(drop.sum())} samples with {what}{note} dropped (first at t = {t[k] - t[0]:.3f} s); "
            "the gap they leave is bridged or refused like any other")
    bad = ~finite | absurd
    if bad.any():  # (else the trial's arrays themselves: no copy of the increments)
        t, dth, dv = t[~bad], dth[~bad], dv[~bad]
    zero_run = _longest_zero_run(dth, dv)
    if zero_run is not None:
        k, n = zero_run
        window.setdefault("warnings", []).append(
            f"imu: {n} samples in a row ({t[k + n - 1] - t[k]:.3f} s from t = {t[k] - t[0]:.3f} s) have every "
            "increment exactly 0 — an accelerometer under gravity never reads 0 on all axes: a sensor dropout "
            "filled with zeros? Kept as they are (the solution drifts over them)")
    if len(t) < 100:
        raise InputError(f"only {len(t)} IMU samples", str(trial.path))
    if any(cfg.imu.mounting_rpy_deg):
        r, p, y = (a * DEG for a in cfg.imu.mounting_rpy_deg)
        C_imu_b = euler_to_C_b_l(r, p, y)  # IMU axes → body axes, same angle sequence as attitude
        dth, dv = dth @ C_imu_b.T, dv @ C_imu_b.T
    dt = np.diff(t)
    nominal = float(np.median(dt))
    gap = np.flatnonzero(dt > 1.9 * nominal)
    big = gap[dt[gap] > MAX_BRIDGED_GAP_S]
    if big.size:
        k = int(big[0])
        left = " and ".join(f"{int(d.sum())} samples with {w}" for d, w, _ in dropped)
        why = f" (left by {left})" if left else ""
        raise InputError(f"IMU gap of {dt[k]:.3f} s{why} (nominal interval {nominal:.4f} s) cannot be bridged",
                         f"{trial.path} at t = {t[k] - t[0]:.3f} s")
    if gap.size:  # the sample after a short gap holds one interval: scale it to the gap (rate × gap)
        scale = dt[gap] / nominal
        dth, dv = dth.copy(), dv.copy()
        dth[gap + 1] *= scale[:, None]
        dv[gap + 1] *= scale[:, None]
    return t, np.ascontiguousarray(dth), np.ascontiguousarray(dv), {"bridged_gaps": int(gap.size),
                                                                      "rate_hz": 1.0 / nominal, **window}
