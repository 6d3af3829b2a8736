"""``insgnss allan`` outputs and command: allan.json, the ``imu:`` YAML block, allan.png, and the
static span of a trial to analyse (the analysis itself is :mod:`allan`)."""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from insgnss_cli.calibrate.allan import (
    FLICKER,
    M_S_RT_S_TO_M_S_RT_H,
    MIN_FIT_TAU_S,
    MIN_SPAN_S,
    MS2_TO_MG,
    RAD_RT_S_TO_DEG_RT_H,
    RAD_S_RT_S_TO_DEG_H_RT_H,
    RAD_S_TO_DEG_H,
    AllanResult,
    AxisFit,
    analyse,
    check_static,
    detect_static_span,
)
from insgnss_cli.errors import InputError


# ------------------------------------------------------------------ output
def _r(x: float | None, digits: int = 4) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{digits}g}")


def _sensor_json(fits: list[AxisFit], gyro: bool) -> dict:
    if gyro:
        names = ("arw_deg_rt_h", "bias_instability_deg_h", "rrw_deg_h_rt_h", "gauss_markov_sigma_deg_h")
        f_white, f_bias, f_rrw = RAD_RT_S_TO_DEG_RT_H, RAD_S_TO_DEG_H, RAD_S_RT_S_TO_DEG_H_RT_H
    else:
        names = ("vrw_m_s_rt_h", "bias_instability_mg", "rrw_m_s2_rt_s", "gauss_markov_sigma_mg")
        f_white, f_bias, f_rrw = M_S_RT_S_TO_M_S_RT_H, MS2_TO_MG, 1.0

    def col(attr: str, factor: float) -> list:
        return [_r(getattr(f, attr) * factor) if getattr(f, attr) is not None else None for f in fits]

    wn, bn, kn, gn = names
    return {
        "axes": ["x", "y", "z"],
        wn: col("white", f_white), f"{wn}_sigma": col("white_sigma", f_white),
        f"{wn}_fit_tau_s": [list(f.white_tau) if f.white_tau else None for f in fits],
        bn: col("bias_instability", f_bias), f"{bn}_sigma": col("bias_instability_sigma", f_bias),
        "bias_instability_tau_s": [_r(f.bias_instability_tau) for f in fits],
        "bias_instability_is_upper_bound": [f.bias_upper_bound for f in fits],
        kn: col("rrw", f_rrw), f"{kn}_sigma": col("rrw_sigma", f_rrw),
        "rrw_fit_tau_s": [list(f.rrw_tau) if f.rrw_tau else None for f in fits],
        "rrw_status": ["fitted" if f.rrw is not None else "not reached" for f in fits],
        gn: col("gm_sigma", f_bias), f"{gn}_sigma": col("gm_sigma_sigma", f_bias),
        "gauss_markov_tau_s": col("gm_tau", 1.0), "gauss_markov_tau_s_sigma": col("gm_tau_sigma", 1.0),
        "gauss_markov_determined": [f.gm_ok for f in fits],
    }  # fmt: skip


def _bias_pair(fits: list[AxisFit], factor: float) -> tuple[float, float, str]:
    """(σ, T, how) for the imu: block: the Gauss–Markov fit of the axis with the largest σ_GM, or
    σ = B and T = τ(min) of the axis with the largest B when no axis has a determined fit."""
    ok = [i for i, f in enumerate(fits) if f.gm_ok]
    if ok:
        i = max(ok, key=lambda j: fits[j].gm_sigma)
        return fits[i].gm_sigma * factor, fits[i].gm_tau, f"Gauss-Markov fit, axis {'xyz'[i]}"
    i = max(range(3), key=lambda j: fits[j].bias_instability)
    return (
        fits[i].bias_instability * factor,
        fits[i].bias_instability_tau,
        f"sigma = Allan bias instability, tau = tau at the ADEV minimum, axis {'xyz'[i]} (no Gauss-Markov fit)",
    )


def _choose_preset(arw_deg_rt_h: float | None, sensor: str) -> str:
    from insgnss_cli.simulate.imu import PRESETS

    if "16488" in sensor or arw_deg_rt_h is None:
        return "adis16488"
    return min(PRESETS, key=lambda p: abs(math.log(PRESETS[p]["gyro"]["arw_deg_rt_h"] / arw_deg_rt_h)))


def imu_yaml_block(res: AllanResult, sensor: str, span: tuple[float, float], trial_name: str) -> str:
    """The ``imu:`` block for a process config (keys and units of ``insgnss_cli.config.ImuCfg``)."""
    arw = [f.white * RAD_RT_S_TO_DEG_RT_H for f in res.gyro if f.white is not None]
    vrw = [f.white * M_S_RT_S_TO_M_S_RT_H for f in res.accel if f.white is not None]
    gs, gt, ghow = _bias_pair(res.gyro, RAD_S_TO_DEG_H)
    as_, at, ahow = _bias_pair(res.accel, MS2_TO_MG)
    preset = _choose_preset(max(arw) if arw else None, sensor)
    lines = [
        f"# insgnss allan {trial_name}: static span {span[0]:.1f}-{span[1]:.1f} s; worst (largest) axis of each figure",
        "imu:",
        f"  preset: {preset}  # keys not set here (turn-on bias, scale factors) come from the preset",
    ]
    if arw:
        lines.append(f"  arw_deg_rt_h: {_r(max(arw), 3)}")
    else:
        lines.append("  # arw_deg_rt_h: no -1/2 slope region found (preset value applies)")
    if vrw:
        lines.append(f"  vrw_m_s_rt_h: {_r(max(vrw), 3)}")
    else:
        lines.append("  # vrw_m_s_rt_h: no -1/2 slope region found (preset value applies)")
    lines += [
        f"  gyro_bias_sigma_deg_h: {_r(gs, 3)}  # {ghow}",
        f"  gyro_bias_tau_s: {_r(gt, 3)}",
        f"  accel_bias_sigma_mg: {_r(as_, 3)}  # {ahow}",
        f"  accel_bias_tau_s: {_r(at, 3)}",
    ]
    return "\n".join(lines) + "\n"


def plot_allan(path: Path, res: AllanResult, title: str) -> Path:
    """Log-log ADEV plot: gyro (deg/h) and accel (mg) panels, ±u bands, the fitted −½ / +½ lines
    and the bias-instability points; written atomically with the Agg canvas."""
    from matplotlib.figure import Figure

    from insgnss_cli.evaluate.plots import DPI
    from insgnss_cli.store import atomic_path

    fig = Figure(figsize=(11, 4.8))
    colors = ("tab:blue", "tab:orange", "tab:green")
    panels = ((res.gyro, 0, RAD_S_TO_DEG_H, "gyro ADEV [deg/h]"), (res.accel, 3, MS2_TO_MG, "accel ADEV [mg]"))
    for p, (fits, j0, factor, ylabel) in enumerate(panels):
        ax = fig.add_subplot(1, 2, p + 1)
        for i, f in enumerate(fits):
            y = res.adev[:, j0 + i] * factor
            c = colors[i]
            ax.loglog(res.tau, y, color=c, lw=1.2, label="xyz"[i])
            ax.fill_between(res.tau, y * (1 - res.u), y * (1 + res.u), color=c, alpha=0.15, lw=0)
            if f.white is not None:  # the fitted line, a decade beyond its fit range
                tt = res.tau[res.tau <= 10.0 * f.white_tau[1]]
                ax.loglog(tt, f.white * factor / np.sqrt(tt), color=c, lw=0.8, ls="--")
            if f.rrw is not None:
                tt = res.tau[res.tau >= f.rrw_tau[0] / 10.0]
                ax.loglog(tt, f.rrw * factor * np.sqrt(tt / 3.0), color=c, lw=0.8, ls=":")
            ax.plot(
                f.bias_instability_tau,
                f.bias_instability * FLICKER * factor,
                marker="v" if f.bias_upper_bound else "o",
                ms=7,
                mfc="none",
                mec=c,
                mew=1.5,
            )
        ax.set_xlabel("τ [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="both", lw=0.3)
        ax.set_title(
            ("gyro" if p == 0 else "accel") + ": −½ fit dashed, +½ fit dotted, ○ minimum (B·0.664)", fontsize="small"
        )
        ax.legend(fontsize="x-small", loc="upper right")
    fig.suptitle(title, fontsize="medium")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return path


def result_json(res: AllanResult, span: dict, sensor: str, imu_yaml: str, trial_name: str) -> dict:
    return {
        "trial": trial_name,
        "sensor": sensor,
        "span": span,
        "sample_rate_hz": _r(1.0 / res.tau0, 6),
        "n_samples": res.n,
        "tau_range_s": [_r(float(res.tau[0])), _r(float(res.tau[-1]))],
        "method": ("overlapping Allan deviation of the integrated increments, 10 tau per decade up to N/5 samples; "
                   "ARW/VRW: -1/2 line through the tau with local slope within 0.1 of -1/2 (sigma at tau=1 s); "
                   "bias instability: curve minimum / 0.664; RRW: +1/2 line, K = sigma(tau) sqrt(3/tau); "
                   "_sigma: from the ADEV relative uncertainty 1/sqrt(2(N/m-1)), fitted points taken as "
                   "fully correlated"),
        "units": {"arw": "deg/sqrt(h)", "gyro bias instability, Gauss-Markov sigma": "deg/h",
                  "gyro rrw": "deg/h/sqrt(h)", "vrw": "m/s/sqrt(h)", "accel bias instability, Gauss-Markov sigma": "mg",
                  "accel rrw": "m/s^2/sqrt(s)", "tau, span": "s (span: after the trial's first IMU sample)",
                  "curves": "gyro deg/h, accel mg"},
        "gyro": _sensor_json(res.gyro, True),
        "accel": _sensor_json(res.accel, False),
        "imu_yaml_choice": ("worst (largest) axis of ARW/VRW; Gauss-Markov (sigma, tau) of the axis with the "
                            "largest sigma"),
        "imu_yaml": imu_yaml,
        "curves": {
            "tau_s": [float(x) for x in res.tau],
            "relative_uncertainty": [float(x) for x in res.u],
            "gyro_adev_deg_h": [[float(v) for v in res.adev[:, j] * RAD_S_TO_DEG_H] for j in range(3)],
            "accel_adev_mg": [[float(v) for v in res.adev[:, j] * MS2_TO_MG] for j in range(3, 6)],
        },
    }  # fmt: skip


# ------------------------------------------------------------------ command
def load_span(trial_path: Path, start_s: float | None, end_s: float | None):
    """(t, dtheta, dvel, span dict, sensor) of the static span of a trial's /imu."""
    # the same checks as store.Trial, but only /imu is read (a trial's GNSS and reference are not needed)
    from insgnss_cli.store import _open

    with _open(Path(trial_path), "trial") as f:
        if "imu" not in f or "t" not in f["imu"]:
            raise InputError("trial has no /imu group", str(trial_path))
        g = f["imu"]
        t = g["t"][()]
        dtheta, dvel = g["dtheta"][()], g["dvel"][()]
        sensor = g.attrs.get("sensor", "")
        sensor = sensor.decode() if isinstance(sensor, bytes) else str(sensor)
    if t.size < 3:
        raise InputError(f"/imu has {t.size} samples", str(trial_path))
    t0 = float(t[0])
    detected = start_s is None and end_s is None
    if detected:
        a, b = detect_static_span(t, dtheta, dvel)
    else:
        a = 0.0 if start_s is None else float(start_s)
        b = float(t[-1] - t0) if end_s is None else float(end_s)
        if not b > a:
            raise InputError(f"--end ({b:g} s) must be after --start ({a:g} s)")
        if a < 0 or b > t[-1] - t0 + 1e-6:
            raise InputError(f"span {a:g}–{b:g} s is outside the IMU data (0–{t[-1] - t0:.1f} s)")
    sel = (t - t0 >= a - 1e-9) & (t - t0 <= b + 1e-9)
    ts, th, tv = t[sel], dtheta[sel], dvel[sel]
    length = float(ts[-1] - ts[0]) if ts.size > 1 else 0.0
    what = "longest static span found" if detected else "static span"
    if length < MIN_SPAN_S:
        raise InputError(
            f"{what} ({a:.1f}–{b:.1f} s) is {length:.1f} s long: the bias-instability fit needs tau up to "
            f"{MIN_FIT_TAU_S:g} s, i.e. at least {MIN_SPAN_S:g} s of static IMU data"
        )
    if not detected:
        check_static(ts, th, tv, t0)
    span = {"start_s": _r(float(ts[0] - t0), 7), "end_s": _r(float(ts[-1] - t0), 7), "duration_s": _r(length, 7),
            "detected": detected, "t0_gps_s": t0}  # fmt: skip
    return ts, th, tv, span, sensor


def run_allan(trial_path: Path, start_s: float | None, end_s: float | None, out_dir: Path) -> dict:
    """``insgnss allan``: allan.json, allan.png and imu.yaml in ``out_dir`` (built in a temporary
    sibling folder and renamed at the end). Returns the allan.json content."""
    trial_path, out_dir = Path(trial_path), Path(out_dir)
    t, dtheta, dvel, span, sensor = load_span(trial_path, start_s, end_s)
    res = analyse(t, dtheta, dvel)
    name = trial_path.name
    yaml_text = imu_yaml_block(res, sensor, (span["start_s"], span["end_s"]), name)
    out = result_json(res, span, sensor, yaml_text, name)

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    tmp.chmod(0o755)
    try:
        (tmp / "allan.json").write_text(json.dumps(out, indent=1) + "\n")
        (tmp / "imu.yaml").write_text(yaml_text)
        plot_allan(
            tmp / "allan.png",
            res,
            f"Allan deviation: {name}, {span['start_s']:.0f}–{span['end_s']:.0f} s, {1.0 / res.tau0:.0f} Hz",
        )
        for p in tmp.iterdir():
            p.chmod(0o644)
        if out_dir.exists():
            shutil.rmtree(out_dir) if out_dir.is_dir() else out_dir.unlink()
        os.replace(tmp, out_dir)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    return out
