"""Property test over every numeric config key (issue 25): at its legal bounds, at 0 where 0 is
legal, at the smallest positive float and at a huge value, `process` ends with exit 0, 2 or 3 and
a one-line reason — never a traceback — and "diverged" (exit 3) only where the data truly cannot
be followed (:data:`MAY_DIVERGE`, each with its reason).

The keys are enumerated from the pydantic schema (config.py), so a new key is covered the day it
is added. Every (key, value) case runs once, in process (the CLI's own config loading and error
classes), on a 36 s simulated drive, with the variant rotated through EKF/UKF × LC/TC × 15/27
(17/29) states × smoother on/off; the four prior σ's of the issue (scale factors, turn-on biases)
set to 0 run on the full variant matrix. The simulated IMU has no turn-on bias and no scale-factor
error, so "this error is zero" is true for it and those runs must be healthy.
"""

from __future__ import annotations

import json
import math
import types
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydantic import BaseModel

from insgnss_cli.config import Config, load_config
from insgnss_cli.errors import FilterDivergence, InputError

SCENARIO = {
    "seed": 20261224,
    "start": {"lat_deg": 45.0703, "lon_deg": 7.6869, "h_m": 240.0, "heading_deg": 40.0, "gps_week": 2300,
              "sow_s": 345600.0},
    "motion": [{"kind": "static", "duration_s": 13}, {"kind": "accelerate", "to_speed_m_s": 8, "duration_s": 4},
               {"kind": "turn", "rate_deg_s": 18, "duration_s": 5}, {"kind": "cruise", "duration_s": 3},
               {"kind": "turn", "rate_deg_s": -18, "duration_s": 5}, {"kind": "stop", "duration_s": 4},
               {"kind": "static", "duration_s": 2}],
    "imu": {"rate_hz": 50, "preset": "adis16488",  # ADIS16488 noise and in-run bias; no turn-on bias, no scale error
            "errors": {"gyro": {"turn_on_bias_deg_h": 0.0, "scale_factor_ppm": 0.0},
                       "accel": {"turn_on_bias_mg": 0.0, "scale_factor_ppm": 0.0}}},
    "gnss": {"rate_hz": 1, "lever_arm_m": [0.0, 0.0, 1.0], "signals": ["L1CA"], "mask_deg": 10},
    "reference": {"rate_hz": 10},
    "outputs": {"adis": True, "rawimusx": False, "trial": True, "rinex": False},
}
DURATION_S = 36.0

VARIANTS = (  # (kind, coupling, states, smoother): the rotation of the key × value cases (UKF: 3× the time)
    ("ekf", "lc", 15, True), ("ekf", "tc", 17, False), ("ukf", "lc", 27, True), ("ekf", "lc", 27, False),
    ("ekf", "tc", 29, True), ("ekf", "lc", 15, False), ("ukf", "tc", 17, True), ("ekf", "tc", 17, True),
)
FULL_MATRIX = tuple((k, c, n, True) for k in ("ekf", "ukf") for c, ns in (("lc", (15, 27)), ("tc", (17, 29)))
                    for n in ns)  # smoothed: the forward pass runs too
ZERO_PRIOR_KEYS = ("imu.gyro_scale_sigma_ppm", "imu.accel_scale_sigma_ppm", "imu.gyro_turn_on_sigma_deg_h",
                   "imu.accel_turn_on_sigma_mg")

TINY = math.ulp(0.0)  # the smallest positive float, 5e-324
HUGE = 1.0e12
HUGE_INT = 10**9

# Keys not probed, with the reason (checked to exist: a renamed key fails the test).
NOT_PROBED = {
    "trial.gps_week": "the trial is a converted .h5 here; the week only dates text sources at conversion",
    "filter.states": "a choice among 15/27 (LC) and 17/29 (TC), covered by the variants",
}
# σ's and noise densities whose huge value (±1e12) says "this sensor or prior carries no information":
# the position σ then runs away (filter.max_position_sigma_m) or the covariance loses its last digits.
NO_INFORMATION = (
    "imu.arw_deg_rt_h", "imu.vrw_m_s_rt_h", "imu.gyro_bias_sigma_deg_h", "imu.accel_bias_sigma_mg",
    "imu.gyro_turn_on_sigma_deg_h", "imu.accel_turn_on_sigma_mg", "imu.gyro_scale_sigma_ppm",
    "imu.accel_scale_sigma_ppm", "imu.gyro_misalignment_deg", "imu.accel_misalignment_deg",
    "gnss.pos_sigma_floor_m", "gnss.vel_sigma_floor_m_s", "gnss.vel_sigma_default_m_s", "gnss.vel_sigma_per_pos_sigma",
    "gnss.sigma_zenith_m", "gnss.doppler_sigma_m_s", "alignment.pos_sigma_m", "alignment.vel_sigma_m_s",
    "alignment.roll_pitch_sigma_deg", "alignment.heading_sigma_deg", "alignment.heading_error_deg",
)
# (key, value) cases where exit 3 is the right answer: the data cannot be followed. Each says why.
MAY_DIVERGE: dict[tuple[str, float], str] = {
    **{(k, v): "a 1e12 σ: no information from that sensor or prior" for k in NO_INFORMATION for v in (HUGE, -HUGE)},
    ("filter.max_position_sigma_m", TINY): "the user's own divergence threshold, below any position σ",
    ("filter.gate_probability", TINY): "a χ² gate that refuses (nearly) every measurement: an unaided run",
    ("imu.mounting_rpy_deg", HUGE): "a rotation (1e12° mod 360°) the IMU is not mounted with",
    ("imu.mounting_rpy_deg", -HUGE): "a rotation (1e12° mod 360°) the IMU is not mounted with",
    ("imu.time_offset_s", 10.0): "a 10 s IMU time offset the data do not have",
    ("imu.time_offset_s", -10.0): "a 10 s IMU time offset the data do not have",
    ("alignment.heading_deg", HUGE): "a given heading (1e12° mod 360°) that is not the vehicle's",
    ("alignment.heading_deg", -HUGE): "a given heading (1e12° mod 360°) that is not the vehicle's",
    ("alignment.roll_deg", HUGE): "a given roll (1e12° mod 360°) that is not the vehicle's",
    ("alignment.roll_deg", -HUGE): "a given roll (1e12° mod 360°) that is not the vehicle's",
    ("alignment.pitch_deg", HUGE): "a given pitch (1e12° mod 360°) that is not the vehicle's",
    ("alignment.pitch_deg", -HUGE): "a given pitch (1e12° mod 360°) that is not the vehicle's",
    ("alignment.min_speed_m_s", TINY): "the heading taken from the GNSS velocity of a standing vehicle (noise)",
    ("gnss.vel_sigma_per_pos_sigma", TINY): "velocity σ at its 0.02 m/s floor: tighter than this receiver's velocity",
    ("gnss.sigma_zenith_m", 0.001): "1 mm pseudoranges from a receiver with 0.7 m code noise (TC)",
    ("gnss.doppler_sigma_m_s", 0.0001): "0.1 mm/s range rates from a receiver with 0.03 m/s Doppler noise (TC)",
}
# Cases that still end in a false "diverged" until a change in pipeline.py (off limits to this
# branch) is applied; test_pending_pipeline_fixes fails (strict xfail) once they pass: then drop them.


@dataclass(frozen=True)
class NumericKey:
    path: str  # dotted config path
    kind: type  # int or float
    width: int  # 0 = scalar, k = tuple of k numbers (every component set to the probe)
    ge: float | None
    gt: float | None
    le: float | None
    lt: float | None
    container: str | None = None  # "list" (a list of models) or "union" (a model in a union)


def _bounds(field) -> dict[str, float | None]:
    out: dict[str, float | None] = {"ge": None, "gt": None, "le": None, "lt": None}
    for m in field.metadata:
        for name in out:
            if hasattr(m, name):
                out[name] = getattr(m, name)
    return out


def _members(annotation) -> tuple:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def numeric_keys(model: type[BaseModel] = Config, prefix: str = "", container: str | None = None):
    """Every int/float leaf (and fixed tuple of floats) of the config schema."""
    for name, field in model.model_fields.items():
        path = prefix + name
        members = _members(field.annotation)
        for m in members:
            origin = typing.get_origin(m)
            if isinstance(m, type) and issubclass(m, BaseModel):
                yield from numeric_keys(m, path + ".", container or ("union" if len(members) > 1 else None))
            elif origin is list and typing.get_args(m) and isinstance(typing.get_args(m)[0], type) and issubclass(
                    typing.get_args(m)[0], BaseModel):
                yield from numeric_keys(typing.get_args(m)[0], path + ".", "list")
        nums = [m for m in members if m in (int, float)]
        tuples = [m for m in members if typing.get_origin(m) is tuple and set(typing.get_args(m)) == {float}]
        if nums:
            yield NumericKey(path, nums[0], 0, **_bounds(field), container=container)
        elif tuples:
            yield NumericKey(path, float, len(typing.get_args(tuples[0])), **_bounds(field), container=container)


def probe_values(key: NumericKey) -> list:
    """Lower and upper bound (the nearest legal value of an open one), 0 where legal, the smallest
    positive value, a huge one (and its negative where there is no lower bound), deduplicated."""
    if key.kind is int:
        cands = [key.ge, key.gt + 1 if key.gt is not None else None, key.le,
                 key.lt - 1 if key.lt is not None else None, 0, 1, HUGE_INT]
        cands += [-HUGE_INT] if key.ge is None and key.gt is None else []
    else:
        cands = [key.ge, math.nextafter(key.gt, math.inf) if key.gt is not None else None, key.le,
                 math.nextafter(key.lt, -math.inf) if key.lt is not None else None, 0.0, TINY, HUGE]
        cands += [-HUGE] if key.ge is None and key.gt is None else []
    out = []
    for v in cands:
        if v is not None and v not in out:
            out.append(key.kind(v))
    return out


# Templates for the models whose other fields have no default (a case sets one field of them)
TEMPLATES = {
    "gnss.visibility": {"start_s": 20.0, "end_s": 28.0, "max_satellites": 3},
    "gnss.outages": {"first_s": 18.0, "every_s": 8.0, "length_s": 3.0},
    "reference": {"path": "trial"},
}


def override(key: NumericKey, value) -> str:
    """The --set string of one case (a whole list item / union mapping for fields inside one)."""
    v = [value] * key.width if key.width else value
    if key.container is None:
        return f"{key.path}={json.dumps(v)}"
    parent, leaf = key.path.rsplit(".", 1)
    item = {**TEMPLATES[parent], leaf: v}
    return f"{parent}={json.dumps([item] if key.container == 'list' else item)}"


@pytest.fixture(scope="module")
def base_config(tmp_path_factory) -> Path:
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario

    d = tmp_path_factory.mktemp("bounds")
    run_scenario(Scenario.model_validate(SCENARIO), d / "sim", d / "sim")
    base = {"trial": str(d / "sim" / "trial.h5"), "reference": "trial",
            "filter": {"kind": "ekf", "coupling": "lc", "states": 15}, "imu": {"preset": "adis16488"},
            "gnss": {"source": "bestpos", "lever_arm_m": [0.0, 0.0, 1.0], "sigma_zenith_m": 1.0,
                     "doppler_sigma_m_s": 0.05},  # the simulated receiver's: code 0.5 m + multipath 0.5 m
            "alignment": {"mode": "static", "static_span_s": 12.0},
            "output": {"dir": str(d / "out"), "plots": False, "rate_hz": 10}}
    path = d / "base.yaml"
    path.write_text(yaml.safe_dump(base))
    return path


def run_case(config: Path, sets: list[str], out: Path) -> tuple[int, str]:
    """(exit status, one-line message) of `insgnss process config --set ...`, in process."""
    from insgnss_cli.pipeline import run

    try:
        cfg, data = load_config(config, [*sets, f"output.dir={json.dumps(str(out))}"])
        report = run(cfg, yaml.safe_dump(data, sort_keys=False)).report
    except FilterDivergence as exc:
        return 3, str(exc)
    except InputError as exc:
        return 2, str(exc)
    health = report["health"]
    if health["verdict"] == "diverged":
        return 3, "; ".join(health["messages"])
    return 0, health["verdict"]


def _variant_sets(v: tuple) -> list[str]:
    kind, coupling, states, smoother = v
    return [f"filter.kind={kind}", f"filter.coupling={coupling}", f"filter.states={states}",
            f"smoother.enabled={'true' if smoother else 'false'}"]


def _check(outcomes: list[tuple[tuple, tuple, int, str]], allowed: dict) -> None:
    bad = []
    for case, v, code, msg in outcomes:
        if code not in (0, 2, 3) or "\n" in msg or not msg:
            bad.append(f"{case} {v}: exit {code}: {msg!r}")
        elif code == 3 and case not in allowed:
            bad.append(f"{case} {v}: diverged: {msg}")
    assert not bad, f"{len(bad)} of {len(outcomes)} cases:\n" + "\n".join(bad)


def test_every_numeric_key_is_enumerated_and_the_lists_name_real_keys():
    paths = {k.path for k in numeric_keys()}
    assert len(paths) >= 70
    assert set(NOT_PROBED) <= paths and set(ZERO_PRIOR_KEYS) <= paths and set(NO_INFORMATION) <= paths
    assert {k for k, _ in MAY_DIVERGE} <= paths


def _cases():
    """(key, value, --set) of every probe, in schema order."""
    for key in numeric_keys():
        if key.path not in NOT_PROBED:
            for value in probe_values(key):
                yield key, value, override(key, value)


def test_every_numeric_key_at_its_bounds(base_config, tmp_path):
    """Each key × probe value once, the variant rotating (module docstring): never a traceback, a
    one-line message for exit 2 and 3, and exit 3 only where MAY_DIVERGE says why."""
    outcomes = []
    for i, (key, value, setting) in enumerate(_cases()):
        v = VARIANTS[i % len(VARIANTS)]
        code, msg = run_case(base_config, [*_variant_sets(v), setting], tmp_path / f"c{i}")
        outcomes.append(((key.path, float(value)), v, code, msg))
    print(f"{len(outcomes)} cases, exits:", {c: sum(o[2] == c for o in outcomes) for c in (0, 2, 3)})
    _check(outcomes, MAY_DIVERGE)


@pytest.mark.parametrize("key", ZERO_PRIOR_KEYS)
def test_zero_prior_sigma_on_every_variant(base_config, tmp_path, key):
    """A zero prior σ ("this error is known to be zero", true for the simulated IMU) on EKF/UKF ×
    LC/TC × both state counts, smoothed (forward and backward pass): exit 0 every time."""
    outcomes = [((key, 0.0), v, *run_case(base_config, [*_variant_sets(v), f"{key}=0"], tmp_path / f"v{j}"))
                for j, v in enumerate(FULL_MATRIX)]
    assert [(v, code, msg) for _, v, code, msg in outcomes if code != 0] == []


def test_kf_gins_mapped_config_runs_forward_and_smoothed(base_config, tmp_path):
    """The issue's KF-GINS mapping (no turn-on bias: both turn-on σ's 0) with both scale σ's 0 as well:
    every variant, smoothed, exit 0."""
    zero = [f"{k}=0" for k in ZERO_PRIOR_KEYS]
    outcomes = [(("kf-gins", 0.0), v, *run_case(base_config, [*_variant_sets(v), *zero], tmp_path / f"k{j}"))
                for j, v in enumerate(FULL_MATRIX)]
    assert [(v, code, msg) for _, v, code, msg in outcomes if code != 0] == []


def test_position_error_inflation_is_the_variance_of_the_run_mean():
    """gnss.pos_error_tau_s: the factor equals Var(mean of N epochs) / (σ²/N) for a share f of
    Gauss-Markov error (correlation ρ^|i−j|) computed from the full correlation matrix, and stays at
    most 1 + f (N − 1) however long τ is (1e12 s used to give 2e12 and a diverged run)."""
    from types import SimpleNamespace

    from insgnss_cli.pipeline.gnss import position_error_inflation

    t = np.arange(300.0) * 0.5
    for tau in (0.3, 5.0, 400.0, 1e12):
        g = SimpleNamespace(pos_error_tau_s=tau, pos_error_correlated_fraction=0.4)
        rho = np.exp(-0.5 / tau)
        corr = rho ** np.abs(np.subtract.outer(np.arange(300), np.arange(300)))
        direct = 0.6 + 0.4 * corr.sum() / 300.0  # white share + correlated share, relative to σ²/N
        assert position_error_inflation(g, t) == pytest.approx(direct, rel=1e-9)
        assert position_error_inflation(g, t) <= 1.0 + 0.4 * 299 + 1e-9
