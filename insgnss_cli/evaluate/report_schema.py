"""The JSON Schema of report.json (``insgnss process --print-report-schema``), written by hand.

report.json keeps its vectors as plain lists (``rms.position_enu_m`` = ``[east, north, up]``);
this schema says the order and the unit of every vector: each list property carries
``x-order`` (the component names in order) and ``x-unit``, and its ``description`` says both.
Numbers that could not be computed are ``null`` (no reference, no reference attitude, no
outages; report.md and the HTML report say which). Extra keys may be added beside the ones
listed (``additionalProperties`` is open), the listed ones are never renamed (DESIGN §5).
"""

from __future__ import annotations

from typing import Any

SCHEMA_ID = "https://insgnss.invalid/schemas/report.json"
NUM = {"type": ["number", "null"]}
INT = {"type": "integer"}


def _num(description: str, unit: str | None = None) -> dict:
    return {**NUM, "description": description + (f" [{unit}]" if unit else ""), **({"x-unit": unit} if unit else {})}


def vector(order: tuple[str, ...], unit: str, what: str) -> dict:
    """A fixed-length list of numbers (or nulls) with its component order and unit."""
    return {"type": "array", "items": NUM, "minItems": len(order), "maxItems": len(order),
            "x-order": list(order), "x-unit": unit,
            "description": f"{what}: [{', '.join(order)}] in {unit}"}


ENU = ("east", "north", "up")
RPH = ("roll", "pitch", "heading")


def _statistics(name: str) -> dict:
    return {
        "type": "object",
        "description": f"{name} of the errors solution − reference after evaluation.skip_s (null: no reference)",
        "required": ["position_enu_m", "velocity_enu_m_s", "attitude_deg"],
        "properties": {
            "position_enu_m": vector(ENU, "m", f"{name} position error in local ENU"),
            "velocity_enu_m_s": vector(ENU, "m/s", f"{name} velocity error in local ENU"),
            "attitude_deg": vector(RPH, "deg", f"{name} attitude error (heading clockwise from north; null: "
                                               "no reference attitude)"),
            "position_horizontal_m": _num(f"{name} horizontal position error", "m"),
            "position_3d_m": _num(f"{name} 3D position error", "m"),
            "velocity_3d_m_s": _num(f"{name} 3D velocity error", "m/s"),
        },
    }


def _nees_block() -> dict:
    return {
        "type": "object",
        "description": "NEES of one 3×3 block (full covariance) after evaluation.skip_s",
        "properties": {
            "dof": INT,
            "epochs": INT,
            "mean": _num("mean NEES (ideal: dof)"),
            "mean_bounds": vector(("lower", "upper"), "1", "95 % bounds of the mean NEES"),
            "interval": vector(("lower", "upper"), "1", "two-sided χ²(dof) interval at `confidence`"),
            "confidence": _num("probability of the interval"),
            "fraction_within": _num("fraction of epochs inside the interval (ideal: confidence)"),
        },
    }


def _outage() -> dict:
    return {
        "type": "object",
        "required": ["start_s", "end_s", "max_horizontal_drift_m", "max_vertical_drift_m", "samples"],
        "properties": {
            "start_s": _num("outage start, s after the trial's first IMU sample (evaluation.t0)", "s"),
            "end_s": _num("outage end, s after the trial's first IMU sample", "s"),
            "max_horizontal_drift_m": _num("largest horizontal error inside the outage", "m"),
            "max_vertical_drift_m": _num("largest vertical error inside the outage", "m"),
            "samples": INT,
            "note": {"type": "string", "description": "why a drift is missing (e.g. no reference in the outage)"},
        },
    }


def _run_fields() -> dict[str, Any]:
    """The fields a forward run and its smoothed view share."""
    return {
        "rms": _statistics("RMS"),
        "max": _statistics("largest absolute value"),
        "p95": _statistics("95th percentile of the absolute value"),
        "outages": {"type": "array", "items": _outage(), "description": "one entry per GNSS outage window"},
        "outage_horizontal_drift_rms_m": _num("RMS over the outages of their largest horizontal error "
                                              "(null: no outages or no reference in them)", "m"),
        "nees": {"type": "object", "description": "NEES per block: position, velocity, attitude",
                 "additionalProperties": _nees_block()},
        "evaluation": {
            "type": "object",
            "properties": {
                "skip_s": _num("convergence time left out of the statistics (output.skip_s)", "s"),
                "epochs": INT, "epochs_total": INT,
                "t0": _num("GPS time of the trial's first IMU sample; every *_s time in the report is relative "
                           "to it", "s"),
            },
        },
    }


def report_schema() -> dict:
    """The JSON Schema (draft 2020-12) of report.json."""
    run = _run_fields()
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": "insgnss report.json",
        "description": __doc__.split("\n\n")[1].replace("\n", " "),
        "type": "object",
        "required": ["filter", "rms", "max", "outages", "outage_horizontal_drift_rms_m", "timing"],
        "properties": {
            "filter": {
                "type": "object",
                "required": ["kind", "coupling", "states"],
                "properties": {
                    "kind": {"enum": ["ekf", "ukf"]},
                    "coupling": {"enum": ["lc", "tc"]},
                    "states": {"type": "integer", "description": "error states of the thesis layout: 15/27 (LC), "
                                                                 "17/29 (TC)"},
                    "state_count": {"type": "integer", "description": "states in P: estimated + consider + ISBs"},
                    "consider_states": {"type": "array", "items": {"type": "string"}},
                    "isb_systems": {"type": "array", "items": {"type": "string"}},
                    "estimate": {"type": "array", "items": {"enum": ["lever_arm", "time_offset", "mounting"]},
                                 "description": "filter.estimate (see 'estimated')"},
                    "ukf": {"type": "object", "properties": {"alpha": NUM, "beta": NUM, "kappa": NUM}},
                },
            },
            **run,
            "timing": {
                "type": "object",
                "required": ["data_s", "wall_s", "realtime_factor"],
                "properties": {
                    "data_s": _num("span of data processed", "s"),
                    "wall_s": _num("wall time of the run (trial loaded to solutions written)", "s"),
                    "realtime_factor": _num("data_s / wall_s"),
                    "loop_s": _num("wall time of the filter loop", "s"),
                    "smoother_s": _num("wall time of the backward pass", "s"),
                    "command_s": _num("wall time of the whole command since its process started", "s"),
                    "command_realtime_factor": _num("data_s / command_s"),
                    "threads": INT,
                },
            },
            "smoothed": {"type": "object", "description": "the same statistics for the smoothed solution",
                         "properties": run},
            "reference_available": {"type": "boolean"},
            "warnings": {"type": "array", "items": {"type": "string"},
                         "description": "what the run dropped or doubted (reference epochs outside the physical "
                                        "range, a reference without an epoch in the solution span); the CLI prints "
                                        "them as warning: lines"},
            "carrier": {
                "type": "object",
                "description": "gnss.carrier (tdcp or rtk; absent with none): what the carrier-phase updates did, "
                               "over the carrier epochs of the run (docs/carrier.md)",
                "required": ["mode", "epochs", "fixed_fraction", "float_fraction", "none_fraction"],
                "properties": {
                    "mode": {"enum": ["tdcp", "rtk"]},
                    "epochs": INT, "fixed_epochs": INT, "float_epochs": INT, "ambiguity_resets": INT,
                    "fixed_fraction": _num("epochs with a validated fix whose position σ is within "
                                           "rtk.fix_max_sigma_m (carrier_status 1)"),
                    "float_fraction": _num("epochs with a carrier update and no such fix (carrier_status 2; "
                                           "every TDCP update)"),
                    "none_fraction": _num("epochs without a carrier update (carrier_status 0)"),
                    "slips": {"type": "object", "description": "slips found per test (rover and base): lli, "
                              "locktime, geometry_free, melbourne_wubbena, doppler, ins (the INS prediction)"},
                    "outage_windows_s": {"type": "array", "items": vector(("start", "end"), "s", "outage window")},
                    "refix_s": {"type": "array", "items": NUM, "description": "per outage window: s from its end "
                                "to the first fixed epoch (null: never fixed again)", "x-unit": "s",
                                "x-order": ["one per outage_windows_s entry, in its order"]},
                    "refix_epochs": {"type": "array", "items": {"type": ["integer", "null"]}, "description":
                                     "per outage window: carrier epochs from its end to the first fixed one "
                                     "(1 = the first epoch after it)"},
                    "refix_median_epochs": _num("median of refix_epochs over the re-fixed outages"),
                    "ratio": {"type": "object", "description": "LAMBDA ratio test s2/s1 of the last set tried "
                              "per epoch: median, min, max"},
                },
            },
            "estimated": {
                "type": "object",
                "description": "filter.estimate: final value ± 1σ of each estimated parameter (from the smoothed "
                               "solution when there is one); 'observable' per axis: σ below half the prior σ",
                "properties": {
                    "source": {"enum": ["smoothed", "forward"]},
                    "lever_arm": {"type": "object", "properties": {
                        "value": vector(("x", "y", "z"), "m", "antenna lever arm, body axes (x right, y forward, "
                                                              "z up): gnss.lever_arm_m + estimated correction"),
                        "sigma": vector(("x", "y", "z"), "m", "its 1σ"),
                        "observable": {"type": "array", "items": {"type": "boolean"}}}},
                    "imu_time_offset": {"type": "object", "properties": {
                        "value": _num("imu.time_offset_s + estimated correction (IMU time = tag + offset)", "s"),
                        "sigma": _num("its 1σ", "s"), "observable": {"type": "boolean"}}},
                    "mounting": {"type": "object", "properties": {
                        "value": vector(("x", "y", "z"), "deg", "rotation vector μ from the body to the vehicle "
                                                                "frame of the NHC, body axes: v_vehicle = "
                                                                "(I − [μ×]) v_body"),
                        "sigma": vector(("x", "y", "z"), "deg", "its 1σ"),
                        "observable": {"type": "array", "items": {"type": "boolean"}}}},
                    "notes": {"type": "array", "items": {"type": "string"}},
                },
            },
            "alignment": {
                "type": "object",
                "properties": {
                    "mode": {"enum": ["static", "kinematic", "given", "reference"]},
                    "start_t": _num("GPS time of the alignment epoch", "s"),
                    "gyro_bias_deg_h": vector(("x", "y", "z"), "deg/h", "static gyro bias, body axes"),
                    "initial_sigma": {"type": "object", "properties": {
                        "position_m": vector(("east", "north", "up"), "m", "initial position 1σ (local level)"),
                        "velocity_m_s": _num("initial velocity 1σ per axis", "m/s"),
                        "roll_pitch_deg": _num("initial roll/pitch 1σ", "deg"),
                        "heading_deg": _num("initial heading 1σ", "deg")}},
                },
            },
            "gnss": {
                "type": "object",
                "properties": {
                    "source": {"type": "string"},
                    "epochs": INT, "used": INT, "removed_by_outages": INT,
                    "removed_by_processing_window": INT,
                    "outage_windows_s": {"type": "array", "items": vector(("start", "end"), "s",
                                                                          "outage window after the trial's first "
                                                                          "IMU sample")},
                    "sigma_floor_raised": {
                        "type": "object",
                        "description": "per-axis σ's of the used GNSS solutions raised by gnss.pos_sigma_floor_m / "
                                       "gnss.vel_sigma_floor_m_s",
                        "properties": {"position": INT, "position_of": INT, "position_floor_m": NUM,
                                       "velocity": INT, "velocity_of": INT, "velocity_floor_m_s": NUM},
                    },
                    "spp": {"type": "string", "description": "whose SPP LC/TC used (trial or computed)"},
                    "spp_recomputed_because": {"type": "string"},
                },
            },
            "imu": {"type": "object", "properties": {
                "rate_hz": _num("IMU rate", "Hz"), "bridged_gaps": INT,
                "processing_window_s": vector(("start", "end"), "s", "processing window (processing.start_s/end_s; "
                                                                     "end null = to the last sample)"),
                "trial_t0": _num("GPS time of the trial's first IMU sample", "s")}},
            "innovations": {"type": "object", "description": "per measurement kind (pos_e, vel_n, psr, dopp, ...)",
                            "additionalProperties": {"type": "object", "properties": {
                                "count": INT, "accepted": INT, "rejected": INT, "accepted_fraction": NUM,
                                "mean_normalized": NUM, "rms_normalized": NUM}}},
            "gating": {"type": "object", "properties": {"tested": INT, "accepted": INT, "rejected": INT}},
            "update_counts": {"type": "object", "description": "filter loop counts: tested, rejected, "
                              "forced_after_streak, rows_rejected, ukf_cholesky_repairs, ukf_narrowed_draws",
                              "additionalProperties": INT},
            "visibility_windows": {"type": "array", "items": {"type": "object"},
                                   "description": "errors inside each gnss.visibility window"},
            "health": {"type": "object", "required": ["verdict"], "properties": {
                "verdict": {"enum": ["ok", "degraded", "diverged"]},
                "messages": {"type": "array", "items": {"type": "string"}}}},
            "updates": INT,
            "trial": {"type": "string"},
        },
    }
