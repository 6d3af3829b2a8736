"""The console lines of ``insgnss calibrate``: one per estimate, in words a user of the config
reads (a value without a σ says so, "not observable" carries no unit, no source names), then the
values ``calibrated.yaml`` sets, as they are written in a config."""

from __future__ import annotations

import json
import math

AXES = {"gnss.lever_arm_m": ("x", "y", "z")}


def _num(x) -> str:
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def _vec(v) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]" if isinstance(v, (list, tuple)) else _num(v)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def _sigma_words(key: str, e: dict) -> str:
    """'± σ unit', or the σ's per component that exist, or why there is none."""
    sigma, unit = e["sigma"], e["unit"]
    if key == "imu.mounting_rpy_deg":
        m = e.get("misalignment_deg") or {}
        parts = [f"{name} {m[k]:g} {unit}" for name, k in (("pitch", "sigma_pitch"), ("yaw", "sigma_yaw"))
                 if _finite(m.get(k))]
        if not parts and isinstance(sigma, list) and _finite(sigma[2]):
            parts = [f"yaw {sigma[2]:g} {unit}"]
        return f"(σ {', '.join(parts)}; the other angles kept)" if parts else "(no σ: not estimated)"
    if isinstance(sigma, list):
        names = AXES.get(key, tuple(str(i) for i in range(len(sigma))))
        parts = [f"{n} {s:g}" for n, s, ok in zip(names, sigma, _flags(e, len(sigma)), strict=True)
                 if ok and _finite(s)]
        return f"(σ {', '.join(parts)} {unit})" if parts else "(no σ)"
    if _finite(sigma):
        return f"± {sigma:g} {unit}"
    return "(no σ estimated)"


def _flags(e: dict, n: int) -> list[bool]:
    ok = e["observable"]
    return list(ok) if isinstance(ok, list) else [bool(ok)] * n


def estimate_line(key: str, e: dict) -> str:
    ok = _flags(e, 3)
    if not any(ok):
        shown = "not observable"
    else:
        value = e["value"]
        if isinstance(value, list) and not all(ok):
            value = [v if f else "—" for v, f in zip(value, ok, strict=True)]
        sig = _sigma_words(key, e)
        shown = f"{_vec(value)} {e['unit']} {sig}" if sig.startswith("(") else f"{_vec(value)} {sig}"
    note = e["note"] or ""
    if not any(ok) and note.startswith("not observable: "):  # said once, before the config value
        note = note[len("not observable: "):]
    return f"  {key}: {shown} (config: {_vec(e['config_value'])})" + (f"  {note}" if note else "")


def summary_lines(result: dict) -> list[str]:
    """calibration.json's content (calibrate.run.run_calibration) as console lines."""
    lines = [estimate_line(k, e) for k, e in result["estimates"].items()]
    written = result.get("written") or {}
    if written:
        lines.append("calibrated.yaml sets (the values to put in the config):")
        lines += [f"  {k}: {json.dumps(v)}" for k, v in written.items()]  # exactly as written
    else:
        lines.append("calibrated.yaml sets nothing new: no value was observable")
    return lines
