"""A run's judgement of its own health, without a reference: ``ok``, ``degraded`` or ``diverged``.

Figures (all from the filter's own innovations and covariance):

* ``rejected_fraction`` — innovation rows refused by the χ² gate, over all rows tested;
* per measurement kind: the RMS of the normalized innovations (≈ 1 for a consistent filter) and
  their mean (≈ 0; a bias shows a model or mounting error);
* ``max_position_sigma_m`` — the 99th percentile of the horizontal 1σ while GNSS was available
  (σ's growing inside outages are expected and not counted, nor the few rows between an outage's
  end and the first fix after it);
* ``course_minus_heading_deg`` — median of course over ground − heading while moving (faster than
  ``MOVING_M_S`` and than ``COURSE_SIGMA_FACTOR`` × the solution's horizontal velocity σ, i.e. a
  course σ below ~10°: a walk counts), taken about the circular mean so that values around ±180°
  do not split (≈ 0 for a car, within a few tens of degrees for a hand-held unit; a large value
  with bad innovations points at ``imu.mounting_rpy_deg``, and the message gives the mounting
  that turns the forward axis onto the course by the nearest multiple of 90°, composed with the
  configured one: calibrate/mounting.py ``turned_mounting``). Beyond ``MOUNTING_WARN_DEG`` the
  message is given without any other finding too (the verdict unchanged): a tightly coupled run
  can be consistent with any yaw, its heading is then that of the IMU's axes, not the course's.

Thresholds (:data:`LIMITS`): a consistent filter sits far inside ``degraded``; ``diverged`` means
the solution cannot be trusted (the command exits 3).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

LIMITS = {
    # figure: (degraded above, diverged above)
    "rejected_fraction": (0.10, 0.50),
    "rms_normalized": (3.0, 10.0),
    "abs_mean_normalized": (1.0, 5.0),
    "max_position_sigma_m": (10.0, 100.0),
}
MIN_ROWS = 20  # kinds with fewer innovation rows are not judged
MOVING_M_S = 0.5
COURSE_SIGMA_FACTOR = 6.0  # σ_course ≈ σ_v / v: below 1/6 rad ≈ 10°
MOUNTING_HINT_DEG = 20.0  # with a finding: the mounting may be its cause
MOUNTING_WARN_DEG = 45.0  # without one (a TC run can be consistent with any yaw): the heading is not the course's


def _grade(value: float | None, limits: tuple[float, float]) -> int:
    if value is None or not np.isfinite(value):
        return 0
    return 2 if value > limits[1] else 1 if value > limits[0] else 0


def course_minus_heading_deg(solution: Mapping[str, np.ndarray]) -> float | None:
    """Median of (course over ground − heading) while moving, in degrees (None when never moving)."""
    v = np.asarray(solution["v_enu"], dtype=float)
    speed = np.hypot(v[:, 0], v[:, 1])
    moving = speed > MOVING_M_S
    if "sigma_v_enu" in solution:
        sig = np.asarray(solution["sigma_v_enu"], dtype=float)
        moving &= speed > COURSE_SIGMA_FACTOR * np.hypot(sig[:, 0], sig[:, 1])
    if moving.sum() < 10:
        return None
    course = np.arctan2(v[moving, 0], v[moving, 1])
    d = np.angle(np.exp(1j * (course - np.asarray(solution["heading"], dtype=float)[moving])))
    centre = float(np.angle(np.mean(np.exp(1j * d))))
    median = centre + float(np.median(np.angle(np.exp(1j * (d - centre)))))
    return float(np.degrees(np.angle(np.exp(1j * median))))


def assess(innovations: Mapping[str, Mapping] | None, solution: Mapping[str, np.ndarray],
           update_counts: Mapping[str, int], mounting_rpy_deg: Sequence[float] = (0.0, 0.0, 0.0)) -> dict:
    """The ``health`` block of report.json: verdict, figures, and one message per finding;
    ``mounting_rpy_deg`` is the configured ``imu.mounting_rpy_deg`` (the mounting hint turns it)."""
    findings: list[tuple[int, str]] = []
    kinds = {}
    tested = rejected = 0
    for kind, s in (innovations or {}).items():
        tested += s["count"]
        rejected += s["rejected"]
        if s["count"] < MIN_ROWS:
            continue
        rms_n, mean_n = s["rms_normalized"], s["mean_normalized"]
        kinds[kind] = {"rows": s["count"], "rms_normalized": rms_n, "mean_normalized": mean_n,
                       "rejected_fraction": s["rejected"] / s["count"]}
        g = _grade(rms_n, LIMITS["rms_normalized"])
        if g:
            findings.append((g, f"{kind} innovations are {rms_n:.1f}× their predicted σ (RMS of normalized values)"))
        g = _grade(abs(mean_n) if mean_n is not None else None, LIMITS["abs_mean_normalized"])
        if g:
            findings.append((g, f"{kind} innovations are biased (mean {mean_n:+.2f} σ)"))
    rejected_fraction = rejected / tested if tested else None
    g = _grade(rejected_fraction, LIMITS["rejected_fraction"])
    if g:
        findings.append((g, f"{rejected} of {tested} measurement rows rejected by the χ² gate "
                            f"({100 * rejected_fraction:.0f} %)"))
    avail = np.asarray(solution.get("gnss_available", np.ones(len(solution["t"]), bool)), dtype=bool)
    sig = np.asarray(solution["sigma_pos_enu"], dtype=float)
    horiz = np.hypot(sig[avail, 0], sig[avail, 1]) if avail.any() else np.zeros(0)
    max_sigma = float(np.percentile(horiz, 99)) if len(horiz) else None
    g = _grade(max_sigma, LIMITS["max_position_sigma_m"])
    if g:
        findings.append((g, f"horizontal position σ reached {max_sigma:.3g} m while GNSS was available "
                            "(99th percentile)"))
    if update_counts.get("forced_after_streak"):
        findings.append((1, f"{update_counts['forced_after_streak']} updates forced after a streak of rejections"))
    course = course_minus_heading_deg(solution)
    level = max((f[0] for f in findings), default=0)
    messages = [m for _, m in sorted(findings, key=lambda f: -f[0])]
    if course is not None and abs(course) > (MOUNTING_HINT_DEG if level else MOUNTING_WARN_DEG):
        from insgnss_cli.calibrate.mounting import turned_mounting

        # the nearest multiple of 90° (the heading of a run with a wrong mounting is itself doubtful)
        turn = round(course / 90.0) * 90.0 or course
        turned = [round(a, 1) + 0.0 for a in turned_mounting(mounting_rpy_deg, turn)]
        messages.append(f"the heading differs from the course over ground by {course:+.0f}° while moving: the "
                        f"IMU's forward axis may be turned about z; try imu.mounting_rpy_deg: {turned} (the "
                        f"configured {[float(a) for a in mounting_rpy_deg]} turned by {turn:+.0f}°; "
                        "insgnss calibrate estimates the exact value from the data)")
    return {
        "verdict": ("ok", "degraded", "diverged")[level],
        "rejected_fraction": rejected_fraction,
        "rows_tested": tested,
        "max_position_sigma_m": max_sigma,
        "course_minus_heading_deg": course,
        "kinds": kinds,
        "messages": messages,
        "limits": {k: list(v) for k, v in LIMITS.items()},
    }
