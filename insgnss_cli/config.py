"""Processing configuration (``insgnss process CONFIG.yaml``): pydantic models, one per stage.

Human units live only here (keys carry them: ``arw_deg_rt_h``, ``lever_arm_m``); :func:`resolve`
converts them once into SI for the pipeline. Every model forbids unknown keys. Relative paths
resolve against the config file's folder. ``--set key.path=value`` overrides are parsed as YAML.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from insgnss_cli.errors import InputError
from insgnss_cli.estimation.process import ProcessNoise
from insgnss_cli.estimation.states import ALLOWED
from insgnss_cli.simulate.imu import G0, PRESETS

DEG = math.pi / 180.0
C_LIGHT = 299792458.0


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class TextSource(_Strict):
    path: Path
    format: str


class TrialSources(_Strict):
    """The inputs `convert` takes; `process` converts them first (cached by input hashes)."""

    novatel: list[Path] = Field(default_factory=list)
    adis: Path | None = None
    imu_text: TextSource | None = None
    gnss_text: TextSource | None = None
    reference_file: TextSource | None = None
    gps_week: int | None = None
    imu_type: str | None = None


class UkfCfg(_Strict):
    alpha: float = Field(0.5, gt=0, le=1)
    beta: float = Field(2.0, ge=0)
    kappa: float = 0.0


class FilterCfg(_Strict):
    kind: Literal["ekf", "ukf"] = "ekf"
    coupling: Literal["lc", "tc"] = "lc"
    states: int = 15
    ukf: UkfCfg = Field(default_factory=UkfCfg)
    covariance_dt_s: float = Field(0.02, gt=0, le=1.0)
    gate_probability: float | None = Field(0.9999, gt=0, lt=1)
    gate_max_rejections: int = Field(5, ge=0)
    max_position_sigma_m: float = Field(1.0e4, gt=0)
    # 15/17 states: carry the IMU model's scale-factor errors in P as Schmidt-Kalman consider
    # states (never estimated, estimation/states.py) so that P knows about them; false = the
    # plain 15/17-state filter of the thesis, which is overconfident after turns
    consider_scale_factors: bool = True

    @model_validator(mode="after")
    def _states_match_coupling(self) -> FilterCfg:
        if self.states not in ALLOWED[self.coupling]:
            raise ValueError(
                f"states {self.states} does not fit coupling {self.coupling!r} "
                f"(lc: 15 or 27, tc: 17 or 29)"
            )
        return self


class ImuCfg(_Strict):
    """IMU error model for the filter. Unset keys come from the preset (same table as the simulator)."""

    preset: Literal["adis16488", "tactical", "navigation"] = "adis16488"
    arw_deg_rt_h: float | None = Field(None, gt=0)
    vrw_m_s_rt_h: float | None = Field(None, gt=0)
    gyro_bias_sigma_deg_h: float | None = Field(None, gt=0)
    gyro_bias_tau_s: float | None = Field(None, gt=0)
    accel_bias_sigma_mg: float | None = Field(None, gt=0)
    accel_bias_tau_s: float | None = Field(None, gt=0)
    gyro_turn_on_sigma_deg_h: float | None = Field(None, ge=0)
    accel_turn_on_sigma_mg: float | None = Field(None, ge=0)
    gyro_scale_sigma_ppm: float | None = Field(None, ge=0)
    accel_scale_sigma_ppm: float | None = Field(None, ge=0)
    scale_tau_h: float = Field(10.0, gt=0)  # thesis: 10 h
    mounting_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # IMU axes → body axes
    time_offset_s: float = 0.0  # added to the IMU time tags (latency between IMU and GNSS time)


class PeriodicOutages(_Strict):
    first_s: float = Field(ge=0)
    every_s: float = Field(gt=0)
    length_s: float = Field(gt=0)

    @model_validator(mode="after")
    def _length(self) -> PeriodicOutages:
        if self.length_s >= self.every_s:
            raise ValueError(f"length_s ({self.length_s}) must be shorter than every_s ({self.every_s})")
        return self


class GnssCfg(_Strict):
    source: Literal["bestpos", "spp", "text"] = "bestpos"
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # antenna in the body frame (x right, y fwd, z up)
    outages: list[tuple[float, float]] | PeriodicOutages = Field(default_factory=list)
    pos_sigma_floor_m: float = Field(0.05, gt=0)
    vel_sigma_floor_m_s: float = Field(0.02, gt=0)
    vel_sigma_default_m_s: float = Field(0.1, gt=0)  # when the source gives no velocity σ
    # When the velocity source gives no σ (NovAtel BESTVEL): σ_v per ENU axis = this ratio × the
    # position σ of the same epoch. A receiver's Doppler velocity and code position come from the
    # same satellites with the same elevation weighting, so their covariances share the DOP and
    # differ by the ratio of the range-rate to the pseudorange noise (σ_rr / σ_ρ at zenith, e.g.
    # from the receiver's data sheet). None: vel_sigma_default_m_s on every axis.
    vel_sigma_per_pos_sigma: float | None = Field(None, gt=0)
    # Time-correlated position errors (multipath): a loosely coupled filter takes the epochs as
    # independent, so over many epochs it averages away more error than there is. With the share
    # f of the position error variance that is first-order Gauss-Markov with correlation time τ,
    # the variance of a long average is Σ_k ρ_k = 1 + 2fρ/(1 − ρ) times the white-noise value
    # (ρ = exp(−Δt/τ), Δt the epoch interval); R_pos is scaled by that factor. None: white.
    pos_error_tau_s: float | None = Field(None, gt=0)
    pos_error_correlated_fraction: float = Field(1.0, gt=0, le=1)
    use_velocity: bool = True
    # The velocity refers to this long before its time tag: RTKLIB's kinematic filter reports a
    # velocity that lags its position (drive_0708: 0.125 s, from position differences).
    velocity_latency_s: float = Field(0.0, ge=0, le=1.0)
    # tightly coupled (thesis §2.1.4.7, §4.3.2.2)
    elevation_mask_deg: float = Field(10.0, ge=0, lt=90)
    sigma_zenith_m: float = Field(6.0, gt=0)
    doppler_sigma_m_s: float = Field(0.1, gt=0)  # range-rate σ at zenith
    cn0_weighting: bool = False
    use_doppler: bool = True
    clock_h0: float = Field(2e-19, gt=0)  # oscillator Allan variance coefficients (TCXO)
    clock_h_2: float = Field(2e-20, gt=0)

    @field_validator("outages")
    @classmethod
    def _windows(cls, v):
        if isinstance(v, list):
            for a, b in v:
                if b <= a:
                    raise ValueError(f"outage [{a}, {b}] ends before it starts")
        return v


class AlignmentCfg(_Strict):
    mode: Literal["static", "kinematic", "given", "reference"] = "static"
    static_span_s: float = Field(60.0, gt=0)
    min_speed_m_s: float = Field(5.0, gt=0)
    roll_deg: float | None = None
    pitch_deg: float | None = None
    heading_deg: float | None = None
    heading_error_deg: float = 0.0  # added to the initial heading (robustness studies)
    pos_sigma_m: float | None = Field(None, gt=0)  # default: the first GNSS fix's σ
    vel_sigma_m_s: float = Field(0.3, gt=0)
    roll_pitch_sigma_deg: float = Field(1.0, gt=0)
    heading_sigma_deg: float | None = Field(None, gt=0)  # default: from eq. 2.53 (kinematic) or 5°


class NhcCfg(_Strict):
    enabled: bool = False
    rate_hz: float = Field(5.0, gt=0, le=100)
    sigma_m_s: float = Field(0.1, gt=0)
    sigma_vertical_m_s: float | None = Field(None, gt=0)  # vertical row (sigma_m_s: lateral); None: same
    min_speed_m_s: float = Field(2.0, ge=0)


class ZuptCfg(_Strict):
    """Zero-velocity (and zero angular-rate) updates at standstill, detected from the IMU alone."""

    enabled: bool = False
    rate_hz: float = Field(10.0, gt=0, le=100)
    window_s: float = Field(2.0, gt=0)  # trailing detection window
    accel_std_m_s2: float = Field(0.15, gt=0)  # standstill: every specific-force axis spreads less
    gyro_std_deg_s: float = Field(2.0, gt=0)  # ... and every angular-rate axis
    sigma_m_s: float = Field(0.02, gt=0)  # velocity σ of the ZUPT
    zaru: bool = True  # also ω_eb = 0, σ per axis = the window's gyro spread (at least the floor)
    zaru_sigma_floor_deg_s: float = Field(0.02, gt=0)


class ConstraintsCfg(_Strict):
    nhc: NhcCfg = Field(default_factory=NhcCfg)
    zupt: ZuptCfg = Field(default_factory=ZuptCfg)


class OutputCfg(_Strict):
    dir: Path = Path("out")
    rate_hz: float | None = Field(50.0, gt=0)  # None = every IMU sample
    plots: bool = True
    skip_s: float = Field(0.0, ge=0)  # convergence time left out of the statistics
    reference_lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # body frame, solution → reference point


class Config(_Strict):
    trial: Path | TrialSources
    reference: Literal["trial", "none"] | Path | TextSource = "trial"
    filter: FilterCfg = Field(default_factory=FilterCfg)
    imu: ImuCfg = Field(default_factory=ImuCfg)
    gnss: GnssCfg = Field(default_factory=GnssCfg)
    alignment: AlignmentCfg = Field(default_factory=AlignmentCfg)
    constraints: ConstraintsCfg = Field(default_factory=ConstraintsCfg)
    output: OutputCfg = Field(default_factory=OutputCfg)
    compare: dict[str, list[Any]] | None = None  # matrix form for `insgnss compare`


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """``key.path=value`` (value parsed as YAML) applied to a config mapping."""
    out = copy.deepcopy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set needs key.path=value, got {item!r}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise InputError(f"--set {key}: value {raw!r} is not valid YAML") from None
        node = out
        parts = key.strip().split(".")
        for p in parts[:-1]:
            if not isinstance(node.get(p, {}), dict):
                raise InputError(f"--set {key}: {p} is not a mapping")
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return out


def _abs(base: Path, p: Path) -> Path:
    return p if p.is_absolute() else (base / p)


def resolve_paths(cfg: Config, base: Path) -> Config:
    """Relative paths in a config resolve against the config file's folder."""
    c = cfg.model_copy(deep=True)
    if isinstance(c.trial, Path):
        c.trial = _abs(base, c.trial)
    else:
        t = c.trial
        t.novatel = [_abs(base, p) for p in t.novatel]
        t.adis = _abs(base, t.adis) if t.adis else None
        for name in ("imu_text", "gnss_text", "reference_file"):
            src = getattr(t, name)
            if src is not None:
                src.path = _abs(base, src.path)
    if isinstance(c.reference, Path):
        c.reference = _abs(base, c.reference)
    elif isinstance(c.reference, TextSource):
        c.reference.path = _abs(base, c.reference.path)
    c.output.dir = _abs(base, c.output.dir)
    return c


@dataclass(frozen=True)
class ImuErrorsSI:
    noise: ProcessNoise
    bg_turn_on_sigma: float
    ba_turn_on_sigma: float


def imu_errors_si(imu: ImuCfg, gnss: GnssCfg | None = None) -> ImuErrorsSI:
    """Filter noise model in SI from the config (explicit keys over the preset); with ``gnss``,
    the receiver clock PSDs from h0/h-2: S_bias = c²h0/2, S_drift = 2π²c²h-2 (Brown & Hwang)."""
    g, a = PRESETS[imu.preset]["gyro"], PRESETS[imu.preset]["accel"]

    def pick(value, default):
        return default if value is None else value

    noise = ProcessNoise(
        vrw=pick(imu.vrw_m_s_rt_h, a["vrw_m_s_rt_h"]) / 60.0,
        arw=pick(imu.arw_deg_rt_h, g["arw_deg_rt_h"]) * DEG / 60.0,
        ba_sigma=pick(imu.accel_bias_sigma_mg, a["bias_instability_mg"]) * 1e-3 * G0,
        ba_tau_s=pick(imu.accel_bias_tau_s, a["bias_tau_s"]),
        bg_sigma=pick(imu.gyro_bias_sigma_deg_h, g["bias_instability_deg_h"]) * DEG / 3600.0,
        bg_tau_s=pick(imu.gyro_bias_tau_s, g["bias_tau_s"]),
        sa_sigma=pick(imu.accel_scale_sigma_ppm, a.get("scale_factor_ppm", 0.0)) * 1e-6,
        sg_sigma=pick(imu.gyro_scale_sigma_ppm, g.get("scale_factor_ppm", 0.0)) * 1e-6,
        sa_tau_s=imu.scale_tau_h * 3600.0,
        sg_tau_s=imu.scale_tau_h * 3600.0,
        clock_bias_psd=C_LIGHT**2 * gnss.clock_h0 / 2.0 if gnss else 0.0,
        clock_drift_psd=2.0 * math.pi**2 * C_LIGHT**2 * gnss.clock_h_2 if gnss else 0.0,
    )
    return ImuErrorsSI(
        noise,
        bg_turn_on_sigma=pick(imu.gyro_turn_on_sigma_deg_h, g.get("turn_on_bias_deg_h", 0.0)) * DEG / 3600.0,
        ba_turn_on_sigma=pick(imu.accel_turn_on_sigma_mg, a.get("turn_on_bias_mg", 0.0)) * 1e-3 * G0,
    )


def outage_windows(gnss: GnssCfg, span_s: float) -> list[tuple[float, float]]:
    """Outage windows in seconds after the first IMU epoch (absolute list or periodic pattern)."""
    o = gnss.outages
    if isinstance(o, PeriodicOutages):
        out, start = [], o.first_s
        while start < span_s:
            out.append((start, start + o.length_s))
            start += o.every_s
        return out
    return [tuple(w) for w in o]
