"""``insgnss calibrate CONFIG.yaml``: estimate the IMU–GNSS time offset, the GNSS velocity
latency, the IMU mounting, the antenna lever arm and the IMU's driving noise from the trial
itself; write ``calibration.json`` and ``calibrated.yaml`` (the config with the values filled in)
into ``output.dir`` (built in a temporary sibling and swapped in: rundir.run_folder).

Order (each step uses the ones before): moving-speed threshold (3 m/s for a car, from the GNSS
velocity σ below car speeds: kinematics.motion) → velocity latency (GNSS only) → gross mounting
(IMU vs GNSS accelerations, multiples of 90°; on a walk by the acceleration directions, which
also give the fine yaw) → IMU time offset (in the gross body frame) → filter runs without the
NHC for the residual misalignment (pitch, yaw), iterated until the correction is below
``MIS_CONVERGED_DEG`` (at most ``MAX_RUNS``; without enough straight motion the direction yaw
stands) → lever arm from the last run → noise from the static span. The methods are in
kinematics.py, mounting.py, lever.py and noise.py (console lines: summary.py); docs/calibration.md.
GNSS outages configured are ignored here (every fix is used); everything else of the config
(filter, alignment, ZUPT) is kept for the internal runs, which write into a temporary folder.
"""

from __future__ import annotations

import copy
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np
import yaml

from insgnss_cli.calibrate import kinematics as kin_mod
from insgnss_cli.calibrate.lever import SIGMA_BOUND_M, lever_arm
from insgnss_cli.calibrate.mounting import (
    CONVERGE_S,
    MIN_STRAIGHT_S,
    C_of_rpy,
    apply_misalignment,
    gross_mounting,
    misalignment,
    nearest_90,
    rpy_deg,
    same_forward_axis,
)
from insgnss_cli.calibrate.noise import static_noise
from insgnss_cli.config import Config, ReferenceCfg, TextSource, TrialSources
from insgnss_cli.errors import InputError

MIS_CONVERGED_DEG = 0.05
MAX_RUNS = 4
SEED = 20261218


def _r(x, digits: int = 4):
    if x is None:
        return None
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_r(v, digits) for v in x]
    x = float(x)
    return float(f"{x:.{digits}g}") if math.isfinite(x) else None


def _entry(value, sigma, unit: str, method: str, observable, config_value, note: str = "", **extra) -> dict:
    return {"value": _r(value, 6), "sigma": _r(sigma, 3), "unit": unit, "method": method,
            "observable": observable, "config_value": _r(config_value, 6), "note": note, **extra}


def _run_cfg(base: Config, rpy: list[float], offset: float, latency: float, lever, out: Path) -> Config:
    c = base.model_copy(deep=True)
    c.imu.mounting_rpy_deg = tuple(float(a) for a in rpy)
    c.imu.time_offset_s = float(offset)
    c.gnss.velocity_latency_s = float(latency)
    c.gnss.lever_arm_m = tuple(float(x) for x in lever)
    c.gnss.outages = []
    c.constraints.nhc.enabled = False  # the NHC would force the misalignment it is to measure
    c.output.dir = out
    c.output.plots = False
    c.output.rate_hz = None  # every IMU sample (the lever-arm windows integrate the increments)
    c.smoother.enabled = True
    return c


def run_calibration(cfg: Config, data: dict, out_dir: Path | None = None, progress=None) -> dict:
    """Calibrate from the trial of ``cfg`` (validated, paths resolved); ``data`` is the config
    mapping (after overrides) written back as calibrated.yaml. Returns calibration.json's content."""
    from insgnss_cli.pipeline import run as run_pipeline
    from insgnss_cli.pipeline.gnss import gnss_measurements
    from insgnss_cli.pipeline.inputs import imu_in_body, load_trial
    from insgnss_cli.rundir import run_folder

    say = progress or (lambda msg: None)
    out_dir = Path(out_dir if out_dir is not None else cfg.output.dir)
    rng = np.random.default_rng(SEED)
    warnings: list[str] = []
    trial = load_trial(cfg)
    base = cfg.model_copy(deep=True)
    base.trial = Path(trial.path)  # the (cached) trial file: the runs convert nothing
    imu = trial["imu"]
    t_raw, dth_raw, dv_raw = np.asarray(imu["t"]), np.asarray(imu["dtheta"]), np.asarray(imu["dvel"])
    if len(t_raw) < 100:
        raise InputError(f"only {len(t_raw)} IMU samples", str(trial.path))
    t0, span = float(t_raw[0]), float(t_raw[-1] - t_raw[0])
    no_outages = base.model_copy(deep=True)
    no_outages.gnss.outages = []
    meas, _ = gnss_measurements(trial, no_outages, t0, span)
    track = kin_mod.gnss_track(meas)
    mot = kin_mod.motion(track)
    still = f"nothing moves (fewer than {kin_mod.MIN_EPOCHS} GNSS epochs above {mot.min_speed_m_s:.2g} m/s)"
    est: dict[str, dict] = {}

    # ---- GNSS velocity latency
    say("velocity latency")
    vl = kin_mod.velocity_latency(track, rng)
    cfg_lat = cfg.gnss.velocity_latency_s
    if vl is None:
        latency, lat_ok = cfg_lat, False
        est["gnss.velocity_latency_s"] = _entry(None, None, "s", "velocity vs differenced positions", False, cfg_lat,
                                                "not observable: too few moving epochs with a velocity")
    else:
        latency = min(max(vl.value, 0.0), 1.0)
        lat_ok = vl.observable
        note = vl.note or ("the GNSS velocity refers to its time tag minus the latency" +
                           ("; negative lag clipped to 0" if vl.value < 0 else ""))
        est["gnss.velocity_latency_s"] = _entry(
            latency, vl.sigma, "s", "lag L minimising |v_reported(tag) - v_from_positions(tag - L)|^2 over moving "
            "epochs (positions differenced at midpoints, linear interpolation), parabolic minimum, bootstrap sigma "
            "over 20 blocks", lat_ok, cfg_lat, note, raw_value=_r(vl.value, 6), epochs=vl.n,
            sigma_curvature=_r(vl.sigma_curvature, 3))
        if not lat_ok:
            latency = cfg_lat
    kin = kin_mod.gnss_kinematics(track, latency, min_speed_m_s=mot.min_speed_m_s)
    moving = int(kin_mod.moving_mask(kin).sum())
    ii = kin_mod.ImuIntegrals(t_raw, dth_raw, dv_raw)

    # ---- gross mounting
    say("gross mounting")
    C_cfg = C_of_rpy(cfg.imu.mounting_rpy_deg)
    gross = gross_mounting(ii, dv_raw, kin if moving >= kin_mod.MIN_EPOCHS else None, C_cfg,
                           shift=cfg.imu.time_offset_s)
    cfg_gross = nearest_90(C_cfg)
    gross_rpy = rpy_deg(gross.C)
    gross_differs = gross.yaw_observable and not np.allclose(gross.C, cfg_gross)  # warned below, with the value
    if not gross_differs and gross.up_observable and not np.allclose(gross.C[2], cfg_gross[2]):
        warnings.append(f"imu.mounting_rpy_deg {list(cfg.imu.mounting_rpy_deg)} does not put gravity on the body "
                        f"z axis: the data's up axis is row {np.round(gross.C[2]).tolist()} of the IMU axes")

    # ---- IMU time offset
    say("time offset")
    lever_cfg = np.asarray(cfg.gnss.lever_arm_m, dtype=float)
    # scanned in the frame turned by the direction yaw when that decided: a turn mixes f_x and f_y
    C_lag = gross.C_fine if gross.by_directions else gross.C
    to = kin_mod.time_offset(ii, kin, C_lag, rng, lever_cfg) if moving >= kin_mod.MIN_EPOCHS else None
    cfg_off = cfg.imu.time_offset_s
    if to is None:
        offset, off_ok = cfg_off, False
        est["imu.time_offset_s"] = _entry(None, None, "s", "IMU vs GNSS kinematics lag scan", False, cfg_off,
                                          f"not observable: {still}")
    else:
        off_ok = to.observable
        offset = to.value if off_ok else cfg_off

    # ---- noise
    say("noise")
    al = cfg.alignment
    nz = static_noise(t_raw, dth_raw, dv_raw, (1.0, al.static_span_s - 1.0) if al.mode == "static" else None)
    from insgnss_cli.simulate.imu import PRESETS

    pre = PRESETS[cfg.imu.preset]
    cfg_arw = cfg.imu.arw_deg_rt_h if cfg.imu.arw_deg_rt_h is not None else pre["gyro"]["arw_deg_rt_h"]
    cfg_vrw = cfg.imu.vrw_m_s_rt_h if cfg.imu.vrw_m_s_rt_h is not None else pre["accel"]["vrw_m_s_rt_h"]
    span_info = {"static_span_s": _r(list(nz.span_s), 6) if nz.span_s else None}
    for key, which, per_axis, cfg_v, unit in (("imu.arw_deg_rt_h", "arw", nz.arw_deg_rt_h, cfg_arw, "deg/sqrt(h)"),
                                              ("imu.vrw_m_s_rt_h", "vrw", nz.vrw_m_s_rt_h, cfg_vrw, "m/s/sqrt(h)")):
        v = nz.summary(which)
        est[key] = _entry(v, None, unit, nz.method + "; worst (largest) axis", v is not None, cfg_v,
                          nz.note, per_axis=_r(per_axis), **span_info)

    arw_run = est["imu.arw_deg_rt_h"]["value"] if est["imu.arw_deg_rt_h"]["observable"] else None
    vrw_run = est["imu.vrw_m_s_rt_h"]["value"] if est["imu.vrw_m_s_rt_h"]["observable"] else None
    if arw_run is not None:
        base.imu.arw_deg_rt_h = float(arw_run)  # the internal runs use the measured noise
    if vrw_run is not None:
        base.imu.vrw_m_s_rt_h = float(vrw_run)

    # ---- filter runs: residual misalignment, lever arm
    lever = lever_cfg.copy()
    runs: list[dict] = []
    C_cur = gross.C_fine if gross.by_directions else gross.C
    mis_total = None
    lev = None
    mis_note = ""
    run_error = None
    offset_joint = None
    if moving < kin_mod.MIN_EPOCHS:
        run_error = f"{still}: nothing to compare"
    tmp_root = Path(tempfile.mkdtemp(prefix=".calibrate-", dir=out_dir.parent if out_dir.parent.is_dir() else None))
    try:
        for i in range(MAX_RUNS if run_error is None else 0):
            say(f"filter run {i + 1}")
            rc = _run_cfg(base, rpy_deg(C_cur), offset, latency, lever, tmp_root / f"run{i + 1}")
            try:
                res = run_pipeline(rc, "")
            except InputError as exc:
                run_error = f"the filter run failed: {exc}"
                break
            sol = res.solution
            t_start = float(np.asarray(sol["t"])[0])
            mis = misalignment(sol, t_start, mot.min_speed_m_s)
            t_b, dth_b, dv_b, _ = imu_in_body(trial, rc)
            lev = lever_arm(sol, t_b, dv_b, track, t_start, dth_b, latency)
            runs.append({"run": i + 1, "mounting_rpy_deg": _r(rpy_deg(C_cur), 6), "lever_arm_m": _r(lever, 4),
                         "misalignment_pitch_deg": _r(mis.pitch_deg), "misalignment_yaw_deg": _r(mis.yaw_deg),
                         "straight_driving_s": _r(mis.straight_s), "lateral_velocity_rms_m_s": _r(mis.lateral_rms_m_s),
                         "lever_arm_estimate_m": _r(lev.value), "lever_arm_sigma_m": _r(lev.sigma, 3),
                         "outage_free_position_rms_m": _r(res.report.get("rms", {}).get("position_enu_m")),
                         "health": res.report.get("health", {}).get("verdict")})
            if not mis.observable:
                mis_note = (f"{mis.straight_s:.0f} s of straight {mot.travel} above {mot.min_speed_m_s:.2g} m/s "
                            f"after the first {CONVERGE_S:g} s; the body-frame velocity direction needs "
                            f"{MIN_STRAIGHT_S:g} s")
                if not gross.by_directions:
                    mis_note = "not observable: " + mis_note
                break
            C_cur = apply_misalignment(C_cur, mis.pitch_deg, mis.yaw_deg)
            mis_total = mis
            new_lever = np.where(lev.observable, lev.value, lever)
            new_offset = offset
            if off_ok and lev.time_offset_correction_sigma_s < 0.02:
                # estimated jointly with the lever arm (a forward lever arm and a time offset look alike)
                new_offset = offset + lev.time_offset_correction_s
                offset_joint = (new_offset, lev.time_offset_correction_sigma_s)
            done = abs(mis.pitch_deg) < MIS_CONVERGED_DEG and abs(mis.yaw_deg) < MIS_CONVERGED_DEG and \
                np.all(np.abs(new_lever - lever) < 0.02) and abs(new_offset - offset) < 0.005
            lever, offset = new_lever, new_offset
            if done:
                break
    finally:
        import shutil

        shutil.rmtree(tmp_root, ignore_errors=True)

    if to is not None:
        value, sigma, how = to.value, to.sigma, "lag scan"
        if offset_joint is not None:
            value, sigma, how = offset_joint[0], offset_joint[1], "regression joint with the lever arm"
        est["imu.time_offset_s"] = _entry(
            value, sigma, "s", "IMU time = tag + offset; the offset minimising the residual of the body-frame "
            "f_x, f_y, omega_z (gross mounting; turned by the direction yaw when that decided it) against the GNSS "
            "lateral and "
            "along-track acceleration and -heading rate (antenna lever-arm terms of the configured lever arm "
            f"included) from {kin.source}, same averaging kernel on both sides, {kin_mod.HIGHPASS_S:g} s "
            "high-pass, lags +-1 s by 0.01 s, parabolic minimum, bootstrap sigma over 20 blocks; then refined with the "
            "lever arm in its windowed regression (time-offset column -v, -a)", off_ok, cfg_off,
            to.note or f"value from the {how}", epochs=to.n, sigma_curvature=_r(to.sigma_curvature, 3),
            lag_scan_value=_r(to.value, 6), lag_scan_sigma=_r(to.sigma, 3),
            joint_value=_r(offset_joint[0], 6) if offset_joint else None,
            joint_sigma=_r(offset_joint[1], 3) if offset_joint else None,
            gnss_accel_noise_m_s2=_r(kin.accel_noise, 3))


    # ---- mounting entry
    fine_only = gross.by_directions and mis_total is None  # the acceleration directions' yaw alone
    mount_ok = bool(gross.yaw_observable and (mis_total is not None or fine_only))
    final_rpy = same_forward_axis(C_cur, gross_rpy[1]) if mount_ok else rpy_deg(C_cur)
    mis_v = C_cur @ gross.C.T  # vehicle frame in the gross body frame (the misalignment as a whole)
    from insgnss_cli.nav.frames import C_b_l_to_euler

    mr, mp, my = (math.degrees(float(a)) for a in C_b_l_to_euler(mis_v.T))
    my = (my + 180.0) % 360.0 - 180.0
    sig_rpy = [math.nan, math.nan, math.nan]
    if mis_total is not None:
        sig_rpy = [mis_total.sigma_pitch_deg, math.nan, mis_total.sigma_yaw_deg]
    elif fine_only:
        sig_rpy = [math.nan, math.nan, gross.fine.sigma_deg]
        why = mis_note or run_error or "no filter run"
        mis_note = (f"yaw from the directions of the horizontal accelerations ({gross.fine.yaw_deg:+.1f} deg from "
                    f"the gross rotation, sigma {gross.fine.sigma_deg:.1f} deg); pitch not estimated: the "
                    f"filter-run misalignment was not observable ({why})")
    if run_error and not mount_ok:
        mis_note = f"not observable: {run_error}"
    gross_note = ("gross rotation observable" if gross.yaw_observable else
                  "gross rotation about the vertical not observable (no motion or no clear best candidate); "
                  "the up axis from gravity" + (" is observable" if gross.up_observable else " is not clear either"))
    fine = gross.fine
    est["imu.mounting_rpy_deg"] = _entry(
        final_rpy if mount_ok else None, sig_rpy if mount_ok else None, "deg",
        "gross: the signed axis permutation (24 proper ones) whose body-frame specific force matches the GNSS "
        "lateral/along-track accelerations and puts gravity on +z (when that match is too noisy, as on a walk: "
        "the multiple of 90 deg nearest to the least-squares rotation between the horizontal IMU and GNSS "
        "accelerations); misalignment: median direction of the body-frame velocity of a filter run without NHC "
        f"while going straight (speed > {mot.min_speed_m_s:.2g} m/s, |yaw rate| < 3 deg/s), iterated, or, "
        "without enough of that, the yaw of that least-squares rotation; sigma: bootstrap over 10 s blocks "
        "(pitch -> sigma[0], yaw -> sigma[2]; roll about the forward axis is not observable and is kept)",
        mount_ok, list(cfg.imu.mounting_rpy_deg),
        mis_note or gross_note,
        gross={"mounting_rpy_deg": _r(gross_rpy, 6), "up_observable": gross.up_observable,
               "yaw_observable": gross.yaw_observable, "cost": _r(gross.cost),
               "runner_up_cost": _r(gross.runner_up_cost),
               "up_axis_angle_deg": _r(gross.up_angle_deg), "moving_epochs": gross.n_moving,
               "candidates": gross.candidates, "config_gross_rpy_deg": _r(rpy_deg(cfg_gross), 6),
               "config_agrees": bool(np.allclose(gross.C, cfg_gross)), "decided_by_directions": gross.by_directions,
               "acceleration_mounting_rpy_deg": _r(rpy_deg(gross.C_fine), 6) if gross.C_fine is not None else None,
               "acceleration_yaw_deg": _r(fine.yaw_deg) if fine else None,
               "acceleration_yaw_sigma_deg": _r(fine.sigma_deg, 3) if fine else None,
               "acceleration_correlation": _r(fine.correlation, 3) if fine else None},
        misalignment_deg={"pitch": _r(mp) if mount_ok and not fine_only else None, "yaw": _r(my) if mount_ok else None,
                          "roll": _r(mr) if mount_ok else None,
                          "sigma_pitch": _r(sig_rpy[0], 3) if mount_ok else None,
                          "sigma_yaw": _r(sig_rpy[2], 3) if mount_ok else None})

    # ---- lever arm entry
    lever_method = ("windowed regression r_gnss - D_imu = r0 + v0 tau + a0 tau^2/2 + C_b^l l over 10 s windows "
                    "(D_imu: the IMU increments integrated with the attitude and accelerometer bias of the last filter "
                    "run; r0, v0, a0 per window eliminated), weighted by the GNSS sigmas; sigma = max(formal x "
                    "a-posteriori factor, bootstrap over windows)")
    if lev is None or not np.any(lev.observable):
        why = run_error or "the attitude does not change enough inside the windows (turns for x/y, pitch/roll for z)"
        est["gnss.lever_arm_m"] = _entry(
            lev.value if lev is not None else None, lev.sigma if lev is not None else None, "m", lever_method,
            [False, False, False], list(lever_cfg), f"not observable: {why}",
            condition_number=_r(lev.condition_number) if lev is not None else None,
            sigma_bound_m=SIGMA_BOUND_M)
        lever_final = lever_cfg
    else:
        lever_final = np.where(lev.observable, lev.value, lever_cfg)
        axes = [a for a, ok in zip("xyz", lev.observable, strict=True) if not ok]
        note = (f"axis {', '.join(axes)} not observable (sigma above {SIGMA_BOUND_M:g} m): the config value is kept"
                if axes else "all axes observable")
        est["gnss.lever_arm_m"] = _entry(
            lev.value, lev.sigma, "m", lever_method, [bool(x) for x in lev.observable], list(lever_cfg), note,
            condition_number=_r(lev.condition_number), sigma_formal=_r(lev.sigma_formal, 3),
            sigma_bootstrap=_r(lev.sigma_bootstrap, 3), windows=lev.windows, fixes=lev.fixes,
            residual_rms_m=_r(lev.residual_rms_m, 3), sigma_bound_m=SIGMA_BOUND_M,
            written=_r(lever_final, 4))

    # ---- outputs
    written = {}
    if off_ok:
        written["imu.time_offset_s"] = round(offset, 4)
    if lat_ok:
        written["gnss.velocity_latency_s"] = round(latency, 4)
    if mount_ok:
        written["imu.mounting_rpy_deg"] = [round(a, 3) for a in final_rpy]
    elif gross.yaw_observable and not np.allclose(gross.C, cfg_gross):
        written["imu.mounting_rpy_deg"] = [round(a, 3) for a in gross_rpy]
    if lev is not None and np.any(lev.observable):
        written["gnss.lever_arm_m"] = [round(float(x), 3) for x in lever_final]
    for key in ("imu.arw_deg_rt_h", "imu.vrw_m_s_rt_h"):
        if est[key]["observable"]:
            written[key] = float(f"{est[key]['value']:.3g}")
    if gross_differs:
        how = "from the directions of" if gross.by_directions else "IMU specific force vs"
        warnings.insert(0, f"imu.mounting_rpy_deg {list(cfg.imu.mounting_rpy_deg)} is not the data's gross mounting: "
                        f"the IMU axes map to the body axes as {[round(a, 1) for a in gross_rpy]} deg ({how} the "
                        f"GNSS horizontal accelerations); write imu.mounting_rpy_deg: "
                        f"{written['imu.mounting_rpy_deg']} (calibrated.yaml carries it)")
    result = {
        "kind": "calibration",
        "trial": str(trial.path),
        "note": ("estimates from the trial itself; 'config_value' is the value of the config it replaces; "
                 "'written' lists what calibrated.yaml carries (the config's value is kept for anything not "
                 "observable)"),
        "estimates": est,
        "written": written,
        "warnings": warnings,
        "runs": runs,
        "gnss_kinematics_source": kin.source,
        "platform": mot.platform,
        "moving_speed_m_s": _r(mot.min_speed_m_s, 3),
        "moving_gnss_epochs": moving,
    }
    calibrated = calibrated_mapping(data, written, cfg, out_dir)
    with run_folder(out_dir, kind="calibrate") as tmp:
        (tmp / "calibration.json").write_text(json.dumps(result, indent=1, allow_nan=False) + "\n")
        (tmp / "calibrated.yaml").write_text(
            "# insgnss calibrate: the config with the calibrated values filled in (calibration.json)\n"
            + yaml.safe_dump(calibrated, sort_keys=False, allow_unicode=True))
    return result


def _set(data: dict, dotted: str, value) -> None:
    node = data
    parts = dotted.split(".")
    for p in parts[:-1]:
        if not isinstance(node.get(p), dict):
            node[p] = {}
        node = node[p]
    node[parts[-1]] = value


def _rel(p: Path, dest: Path) -> str:
    try:
        return os.path.relpath(Path(p), dest)
    except ValueError:  # another drive (Windows)
        return str(p)


def calibrated_mapping(data: dict, written: dict, cfg: Config, out_dir: Path) -> dict:
    """The config mapping with the calibrated values, paths re-expressed relative to ``out_dir``
    (where calibrated.yaml lives) and output.dir moved to a sibling ``<name>-process`` (so that
    processing calibrated.yaml does not replace the calibration folder). Key order is kept."""
    out = copy.deepcopy(data)
    for key, value in written.items():
        _set(out, key, value)
    dest = Path(out_dir).resolve()
    if isinstance(cfg.trial, Path):
        out["trial"] = _rel(cfg.trial, dest)
    elif isinstance(cfg.trial, TrialSources) and isinstance(out.get("trial"), dict):
        t = out["trial"]
        if "novatel" in t:
            t["novatel"] = [_rel(p, dest) for p in cfg.trial.novatel]
        if t.get("adis") is not None and cfg.trial.adis is not None:
            t["adis"] = _rel(cfg.trial.adis, dest)
        for name in ("imu_text", "gnss_text", "reference_file"):
            src = getattr(cfg.trial, name)
            if src is not None and isinstance(t.get(name), dict):
                t[name]["path"] = _rel(src.path, dest)
    ref = cfg.reference
    if isinstance(ref, Path):
        out["reference"] = _rel(ref, dest)
    elif isinstance(ref, TextSource) and isinstance(out.get("reference"), dict):
        out["reference"]["path"] = _rel(ref.path, dest)
    elif isinstance(ref, ReferenceCfg) and isinstance(ref.path, Path) and isinstance(out.get("reference"), dict):
        out["reference"]["path"] = _rel(ref.path, dest)
    target = Path(cfg.output.dir)
    _set(out, "output.dir", _rel(target.parent / f"{target.name}-process", dest))
    return out
