"""Processing configuration (``insgnss process CONFIG.yaml``): pydantic models, one per stage.

Human units live only here (keys carry them: ``arw_deg_rt_h``, ``lever_arm_m``); :func:`resolve`
converts them once into SI for the pipeline. Every model forbids unknown keys. Relative paths
resolve against the config file's folder. ``--set key.path=value`` overrides are parsed as YAML.
"""

from __future__ import annotations

import copy
import math
import os
import re
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from insgnss_cli.errors import InputError
from insgnss_cli.estimation.process import ProcessNoise
from insgnss_cli.estimation.states import ALLOWED, layout
from insgnss_cli.simulate.imu import G0, PRESETS

DEG = math.pi / 180.0
C_LIGHT = 299792458.0


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


MAX_LEVER_ARM_M = 100.0  # a lever arm longer than this is a unit or sign slip, not a vehicle


def _check_lever_arm(v: tuple[float, float, float]) -> tuple[float, float, float]:
    if any(abs(x) > MAX_LEVER_ARM_M for x in v):
        raise ValueError(f"each component must be within ±{MAX_LEVER_ARM_M:g} m (metres, body frame)")
    return v


def filter_state_count(states: int, coupling: str, consider_scale_factors: bool,
                       consider_misalignment: bool = False, estimate: tuple[str, ...] = ()) -> int:
    """n of the UKF: the error states plus the consider states carried in P (and the estimated parameters)."""
    return layout(states, coupling, consider_scale_factors, consider_misalignment=consider_misalignment,
                  estimate=tuple(estimate)).n


def kappa_problem(alpha: float, kappa: float, n: int) -> str | None:
    """Why a UKF κ is unusable: λ = α²(n+κ) − n must keep n + λ = α²(n+κ) > 0 (None when fine)."""
    if n + kappa <= 0:
        lam = alpha**2 * (n + kappa) - n
        return (f"kappa {kappa:g} gives n + λ = {n + lam:g} ≤ 0 with n = {n} states "
                f"(λ = α²(n+κ) − n): kappa must be > {-n}")
    return None


class TextSource(_Strict):
    path: Path = Field(description="Text file; relative to the config file's folder. Example: data/imu.txt")
    format: str = Field(description=(
        "Its format: IMU kf-gins | rtklibexplorer (a raw CSV needs its RTKLIB time tag FILE.csv.tag beside it; the "
        "converted _sf.csv does not); GNSS kf-gins | rtklib-pos; reference kf-gins-nav | rtklib-pos. Example: "
        "rtklib-pos"))


class TrialSources(_Strict):
    """The inputs `convert` takes; `process` converts them first (cached by input hashes)."""

    novatel: list[Path] = Field(default_factory=list, description=(
        "NovAtel OEM4/6/7 logs (binary or ASCII), u-blox UBX or RINEX files, recognised by content; several make "
        "one trial. Example: [receiver.gps, span.gps]"))
    adis: Path | None = Field(None, description=(
        "ADIS16488 raw frame file (docs/adis16488-frames.md); replaces the NovAtel IMU. Example: imu.adis"))
    imu_text: TextSource | None = Field(None, description=(
        "IMU text file with its format (kf-gins | rtklibexplorer); replaces the logs' IMU"))
    gnss_text: TextSource | None = Field(None, description=(
        "GNSS solution text file with its format (kf-gins | rtklib-pos): /gnss/pos, /gnss/vel"))
    reference_file: TextSource | None = Field(None, description=(
        "Reference trajectory text file with its format (kf-gins-nav | rtklib-pos): /reference"))
    gps_week: int | None = Field(None, description=(
        "GPS week (full, not modulo 1024) for text files that carry seconds of week only; default: the first "
        "decoded log's week. Example: 2200"))
    imu_type: str | None = Field(None, description=(
        "NovAtel IMU type for RAWIMU/RAWIMUS logs, which do not carry it (scale factors). Example: ADIS16488"))


class UkfCfg(_Strict):
    alpha: float = Field(0.5, gt=0, le=1, description=(
        "Scaled UKF α (1): spread of the sigma points around the mean, 0 < α ≤ 1 (thesis §3.2). Example: 0.5"))
    beta: float = Field(2.0, ge=0, description=(
        "Scaled UKF β (1): prior knowledge of the distribution, 2 is optimal for a Gaussian. Example: 2"))
    kappa: float = Field(0.0, description=(
        "Scaled UKF κ (1): secondary scaling, λ = α²(n+κ) − n; n + κ must stay > 0. Example: 0"))


class EstimateSigmaCfg(_Strict):
    lever_arm_m: float = Field(0.5, gt=0, description=(
        "Initial σ of the estimated antenna lever-arm correction (filter.estimate: lever_arm), m per body axis. "
        "Example: 0.5"))
    time_offset_s: float = Field(0.1, gt=0, description=(
        "Initial σ of the estimated IMU time-offset correction (filter.estimate: time_offset), s. Example: 0.1"))
    mounting_deg: float = Field(1.0, gt=0, description=(
        "Initial σ of the estimated body-to-vehicle mounting rotation (filter.estimate: mounting), deg per axis. "
        "Example: 1"))


class FilterCfg(_Strict):
    kind: Literal["ekf", "ukf"] = Field("ekf", description=(
        "Filter: ekf (error-state EKF) or ukf (scaled UKF on the same error state). Example: ukf"))
    coupling: Literal["lc", "tc"] = Field("lc", description=(
        "lc: loosely coupled (GNSS position/velocity); tc: tightly coupled (pseudorange and range rate per "
        "satellite). Example: tc"))
    states: int = Field(15, description=(
        "Error states of the thesis layout: 15 or 27 with lc, 17 or 29 with tc (27/29 add turn-on biases and "
        "scale factors). Example: 27"))
    ukf: UkfCfg = Field(default_factory=UkfCfg, description="UKF scaling parameters (filter.kind = ukf)")
    covariance_dt_s: float = Field(0.02, gt=0, le=1.0, description=(
        "Step of the covariance propagation, s (the mechanization runs at the IMU rate). Example: 0.02"))
    gate_probability: float | None = Field(0.9999, gt=0, lt=1, description=(
        "χ² innovation gate: an update whose normalized innovation squared exceeds this quantile is rejected (TC:"
        " per satellite row); null = no gate. Example: 0.9999"))
    gate_max_rejections: int = Field(5, ge=0, description=(
        "After this many rejected epochs in a row the next one is applied without the gate (GNSS trusted again). "
        "Example: 5"))
    max_position_sigma_m: float = Field(1.0e4, gt=0, description=(
        "A horizontal position σ above this (m) stops the run as diverged (exit 3). Example: 10000"))
    # 15/17 states: carry the IMU model's scale-factor errors in P as Schmidt-Kalman consider
    # states (never estimated, estimation/states.py) so that P knows about them; false = the
    # plain 15/17-state filter of the thesis, which is overconfident after turns
    consider_scale_factors: bool = Field(True, description=(
        "15/17 states: carry the IMU model's scale-factor errors in P as Schmidt-Kalman consider states (never "
        "estimated) so that P knows about them; false = the plain thesis filter, overconfident after turns. "
        "Example: true"))
    consider_misalignment: bool = Field(False, description=(
        "Any variant: carry the IMU axis misalignment (6 accelerometer + 6 gyro off-diagonal couplings, σ from "
        "imu.*_misalignment_deg) in P as consider states, so that P knows the attitude errors they cause after "
        "turns; costs 12 more states in P. Example: false"))
    estimate: list[Literal["lever_arm", "time_offset", "mounting"]] = Field(default_factory=list, description=(
        "Parameters to estimate as extra error states, any variant: lever_arm (antenna lever-arm correction to "
        "gnss.lever_arm_m, body frame, m), time_offset (correction to imu.time_offset_s, same sign: IMU time = "
        "tag + offset, s), mounting (small rotation from the body frame to the vehicle frame of the NHC, "
        "v_vehicle = (I − [μ×]) v_body, rad; observable only with constraints.nhc, and not about the forward "
        "axis). Values and σ's go into the solution and report.json 'estimated'. Example: [lever_arm, time_offset]"))
    estimate_sigma: EstimateSigmaCfg = Field(default_factory=EstimateSigmaCfg, description=(
        "Initial σ's of the estimated parameters (filter.estimate)"))

    @model_validator(mode="after")
    def _states_match_coupling(self) -> FilterCfg:
        if len(set(self.estimate)) != len(self.estimate):
            raise ValueError(f"estimate lists a parameter twice: {self.estimate}")
        if self.states not in ALLOWED[self.coupling]:
            raise ValueError(
                f"states {self.states} does not fit coupling {self.coupling!r} "
                f"(lc: 15 or 27, tc: 17 or 29)"
            )
        if self.kind == "ukf":
            n = filter_state_count(self.states, self.coupling, self.consider_scale_factors,
                                   self.consider_misalignment, tuple(self.estimate))
            why = kappa_problem(self.ukf.alpha, self.ukf.kappa, n)
            if why:
                raise ValueError(f"ukf.{why}")
        return self


class ImuCfg(_Strict):
    """IMU error model for the filter. Unset keys come from the preset (same table as the simulator)."""

    preset: Literal["adis16488", "tactical", "navigation"] = Field("adis16488", description=(
        "IMU error model the unset keys come from (same table as the simulator). Example: adis16488"))
    arw_deg_rt_h: float | None = Field(None, gt=0, description=(
        "Angle random walk, deg/√h (gyro white noise; 1 deg/√h = 1/60 deg/√s). Example: 0.26 (ADIS16488)"))
    vrw_m_s_rt_h: float | None = Field(None, gt=0, description=(
        "Velocity random walk, m/s/√h (accelerometer white noise). Example: 0.029 (ADIS16488)"))
    gyro_bias_sigma_deg_h: float | None = Field(None, gt=0, description=(
        "In-run gyro bias: steady-state σ of the first-order Gauss-Markov process, deg/h per axis. Example: 5.1"))
    gyro_bias_tau_s: float | None = Field(None, ge=1.0, description=(
        "Correlation time of the in-run gyro bias, s; at least 1 s, which the covariance step (filter.covariance_dt_s "
        "≤ 1 s) resolves: a faster process is white noise (arw_deg_rt_h). Example: 500"))
    accel_bias_sigma_mg: float | None = Field(None, gt=0, description=(
        "In-run accelerometer bias: Gauss-Markov σ, mg (1 mg = 9.80665e-3 m/s²) per axis. Example: 0.1"))
    accel_bias_tau_s: float | None = Field(None, ge=1.0, description=(
        "Correlation time of the in-run accelerometer bias, s; at least 1 s (as gyro_bias_tau_s; faster: "
        "vrw_m_s_rt_h). Example: 500"))
    gyro_turn_on_sigma_deg_h: float | None = Field(None, ge=0, description=(
        "Turn-on gyro bias σ, deg/h per axis (constant per run: its own state with 27/29 states, added to the "
        "bias σ with 15/17). Example: 720"))
    accel_turn_on_sigma_mg: float | None = Field(None, ge=0, description=(
        "Turn-on accelerometer bias σ, mg per axis. Example: 16"))
    gyro_scale_sigma_ppm: float | None = Field(None, ge=0, description=(
        "Gyro scale-factor error σ, ppm (1e-6) per axis. Example: 10000"))
    accel_scale_sigma_ppm: float | None = Field(None, ge=0, description=(
        "Accelerometer scale-factor error σ, ppm per axis. Example: 5000"))
    gyro_misalignment_deg: float | None = Field(None, ge=0, description=(
        "Gyro axis misalignment σ per off-diagonal coupling, degrees (used with filter.consider_misalignment). "
        "Example: 0.05"))
    accel_misalignment_deg: float | None = Field(None, ge=0, description=(
        "Accelerometer axis misalignment σ per off-diagonal coupling, degrees. Example: 0.035"))
    scale_tau_h: float = Field(10.0, ge=0.001, description=(
        "Correlation time of the scale-factor errors, hours (thesis: 10 h); at least 0.001 h (3.6 s, as "
        "gyro_bias_tau_s). Example: 10"))
    mounting_rpy_deg: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description=(
        "Rotation from the IMU axes to the body axes (body: x right, y forward, z up), [roll, pitch, yaw] in "
        "degrees, the same sequence as the vehicle attitude: C_imu_b = R_z(−yaw) R_x(pitch) R_y(roll), v_body = "
        "C_imu_b · v_imu (frames.euler_to_C_b_l). Signs: yaw > 0 turns the IMU's y axis clockwise seen from above"
        " (towards body x); pitch > 0 raises the IMU's y axis (nose up); roll > 0 tilts the IMU's z axis towards "
        "body x. Example: [0, 0, -90] for an IMU with x forward, y left, z up"))
    time_offset_s: float = Field(0.0, ge=-10.0, le=10.0, description=(
        "Added to the IMU time tags, s (latency between IMU and GNSS time; > 0 moves the IMU data later; "
        "within ±10 s — a value in ms belongs divided by 1000). Example: 0.005"))


class PeriodicOutages(_Strict):
    first_s: float = Field(ge=0, description=(
        "Start of the first outage, s after the trial's first IMU sample. Example: 90"))
    every_s: float = Field(gt=0, description="Period of the outages, s (start to start). Example: 60")
    length_s: float = Field(gt=0, description="Length of each outage, s (shorter than every_s). Example: 10")

    @model_validator(mode="after")
    def _length(self) -> PeriodicOutages:
        if self.length_s >= self.every_s:
            raise ValueError(f"length_s ({self.length_s}) must be shorter than every_s ({self.every_s})")
        return self


GnssSystemName = Literal["GPS", "GLONASS", "GALILEO", "BEIDOU", "QZSS"]


class VisibilityWindow(_Strict):
    """Within [start_s, end_s) (seconds after the first IMU sample) only the ``max_satellites``
    highest-elevation satellites are used (a simulated urban canyon on real data): by TC and by
    the SPP that LC (gnss.source = spp) and the TC clock initialisation use."""

    start_s: float = Field(ge=0, description="Window start, s after the trial's first IMU sample. Example: 300")
    end_s: float = Field(gt=0, description="Window end (exclusive), s after the trial's first IMU sample. Example: 325")
    max_satellites: int = Field(ge=0, description=(
        "Satellites kept inside the window: the highest-elevation ones. Example: 3"))

    @model_validator(mode="after")
    def _order(self) -> VisibilityWindow:
        if self.end_s <= self.start_s:
            raise ValueError(f"visibility window [{self.start_s}, {self.end_s}] ends before it starts")
        return self


class GnssCfg(_Strict):
    source: Literal["bestpos", "spp", "text", "rtk"] = Field("bestpos", description=(
        "LC position/velocity source: bestpos (the receiver's BESTPOS/BESTVEL or NAV-PVT in /gnss/pos), spp (this"
        " project's single-point solution of /gnss/obs), text (a converted RTKLIB/KF-GINS solution) or rtk (the "
        "carrier-phase solution against the trial's base: its /gnss/rtk when made with this config's rtk: "
        "settings, else computed; fixed and float epochs with their σ's, position only). Example: spp"))
    # Raw observations (TC, and the SPP of source = spp): the systems used (default: every system
    # of GPS/GLONASS/GALILEO/BEIDOU/QZSS with observations and an ephemeris; SBAS never) and the
    # code signal per system (RINEX 3 code, default gnss.signals.DEFAULT_SIGNAL; when a system's
    # default is absent from the trial another code signal of it is taken and report.gnss says so)
    systems: list[GnssSystemName] | None = Field(None, description=(
        "GNSS systems of the raw observations used (TC and source = spp); null = every one of "
        "GPS/GLONASS/GALILEO/BEIDOU/QZSS with observations and an ephemeris (SBAS never). Example: [GPS, GALILEO]"))
    signals: dict[GnssSystemName, str] = Field(default_factory=dict, description=(
        "Code signal per system (RINEX 3 observation code); unset systems use gnss.signals.DEFAULT_SIGNAL (C1C; "
        "BeiDou C2I), or another code signal of the system when that is absent (report.gnss says so). Example: "
        "{BEIDOU: C6I}"))
    visibility: list[VisibilityWindow] = Field(default_factory=list, description=(
        "Windows in which only the N highest-elevation satellites are used (a simulated urban canyon on real "
        "data). Example: [{start_s: 300, end_s: 325, max_satellites: 3}]"))
    # TC inter-system bias (one state per extra system): random walk with this PSD [m²/s]; the
    # default 1e-4 m²/s lets an ISB wander 1 cm/√s (0.1 m in 100 s): the ISB is a hardware and
    # system-time offset that changes slowly, but it also absorbs the signal's code bias
    isb_psd_m2_s: float = Field(1.0e-4, gt=0, description=(
        "TC inter-system bias (one state per extra system): random-walk PSD, m²/s (1e-4: 1 cm/√s). Example: 1e-4"))
    lever_arm_m: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description=(
        "GNSS antenna phase centre relative to the IMU (body origin) in the body frame, m: [x right, y forward, z"
        " up]; antenna = IMU + C_b · lever. Example: [0.0, 0.4, 1.3] (40 cm ahead, 1.3 m above)"))
    outages: list[tuple[float, float]] | PeriodicOutages = Field(default_factory=list, description=(
        "Simulated GNSS outages: GNSS measurements inside [start, end) are not used. Windows [start_s, end_s] in "
        "s after the trial's first IMU sample, or a periodic pattern {first_s, every_s, length_s}. Example: "
        "[[300, 330]]"))
    pos_sigma_floor_m: float = Field(0.005, gt=0, description=(
        "Smallest position σ per ENU axis taken from the source, m (smaller σ's are raised to it; "
        "report.gnss.sigma_floor_raised counts them). The default 5 mm leaves RTK fixed σ's alone. Example: 0.005"))
    vel_sigma_floor_m_s: float = Field(0.02, gt=0, description=(
        "Smallest velocity σ per ENU axis, m/s (counted in report.gnss.sigma_floor_raised). Example: 0.02"))
    vel_sigma_default_m_s: float = Field(0.1, gt=0, description=(
        "Velocity σ per ENU axis when the source gives none, m/s. Example: 0.1"))
    # When the velocity source gives no σ (NovAtel BESTVEL): σ_v per ENU axis = this ratio × the
    # position σ of the same epoch. A receiver's Doppler velocity and code position come from the
    # same satellites with the same elevation weighting, so their covariances share the DOP and
    # differ by the ratio of the range-rate to the pseudorange noise (σ_rr / σ_ρ at zenith, e.g.
    # from the receiver's data sheet). None: vel_sigma_default_m_s on every axis.
    vel_sigma_per_pos_sigma: float | None = Field(None, gt=0, description=(
        "When the velocity source gives no σ (BESTVEL): σ_v per ENU axis = this ratio × the position σ of the "
        "same epoch (same satellites and DOP; σ_rr/σ_ρ at zenith); null = vel_sigma_default_m_s. Example: 0.0424"))
    # Time-correlated position errors (multipath): a loosely coupled filter takes the epochs as
    # independent, so over many epochs it averages away more error than there is. With the share
    # f of the position error variance that is first-order Gauss-Markov with correlation time τ,
    # the variance of a long average is Σ_k ρ_k = 1 + 2fρ/(1 − ρ) times the white-noise value
    # (ρ = exp(−Δt/τ), Δt the epoch interval); R_pos is scaled by that factor. None: white.
    pos_error_tau_s: float | None = Field(None, gt=0, description=(
        "Correlation time of the position errors (multipath), s: R_pos is scaled by 1 + 2fρ/(1 − ρ), ρ = "
        "exp(−Δt/τ), f = pos_error_correlated_fraction; null = white errors. Example: 1.0"))
    pos_error_correlated_fraction: float = Field(1.0, gt=0, le=1, description=(
        "Share f of the position error variance that is time-correlated with pos_error_tau_s (1). Example: 0.5"))
    use_velocity: bool = Field(True, description="LC: use the GNSS velocity as well as the position. Example: true")
    height: Literal["ellipsoidal", "msl"] = Field("ellipsoidal", description=(
        "Height of the LC position input (gnss.source bestpos/text, e.g. a trial.gnss_text .pos): ellipsoidal, or "
        "msl (above mean sea level; converted with h = H + gnss.geoid_undulation_m). Example: msl"))
    geoid_undulation_m: float | None = Field(None, description=(
        "Geoid undulation N, m, for gnss.height msl (RTKLIB prints it as the difference of its ellipsoidal and "
        "geodetic height outputs). Example: 36.7"))
    # The velocity refers to this long before its time tag: RTKLIB's kinematic filter reports a
    # velocity that lags its position (drive_0708: 0.125 s, from position differences).
    velocity_latency_s: float = Field(0.0, ge=0, le=1.0, description=(
        "The velocity refers to this long before its time tag, s (RTKLIB kinematic: 0.125 s); it is applied at "
        "its validity time. Example: 0.125"))
    # tightly coupled (thesis §2.1.4.7, §4.3.2.2)
    elevation_mask_deg: float = Field(10.0, ge=0, lt=90, description=(
        "Elevation mask of TC and of this run's SPP, degrees above the local horizon. Example: 15"))
    sigma_zenith_m: float = Field(6.0, ge=0.001, description=(
        "Pseudorange σ at zenith, m: σ = σ_z / sin(elevation) (TC and SPP); at least 1 mm. Example: 6.0"))
    doppler_sigma_m_s: float = Field(0.1, ge=0.0001, description=(
        "Range-rate (Doppler) σ at zenith, m/s, scaled by 1/sin(elevation) like the pseudorange; at least "
        "0.1 mm/s. Example: 0.1"))
    cn0_weighting: bool = Field(False, description=(
        "Scale the variances by C/N0 as well (10^((45 − C/N0)/10)). Example: false"))
    use_doppler: bool = Field(True, description="TC: use the range rates as well as the pseudoranges. Example: true")
    carrier: Literal["none", "tdcp", "rtk"] = Field("none", description=(
        "TC: carrier-phase updates inside the filter. none; tdcp: time-differenced phase between successive "
        "epochs as a relative-position update (rover only, a cloned position state); rtk: double-differenced "
        "phase and code against the trial's base with ambiguity states in the filter, resolved by LAMBDA on "
        "the filter's covariance and held (the rtk: section's signals, σ's, AR and slip settings). Example: rtk"))
    tdcp_sigma_m: float = Field(0.01, ge=0.0001, description=(
        "gnss.carrier tdcp: σ of one satellite's time-differenced phase at zenith, m (both epochs' noise, "
        "multipath change and atmosphere change), / sin(elevation); at least 0.1 mm. Example: 0.01"))
    carrier_fix_max_sigma_m: float = Field(0.02, gt=0, description=(
        "gnss.carrier rtk: an epoch counts as fixed (carrier_status 1) when the validated fix leaves the antenna "
        "position σ (3D) within this, m; a partial fix of wide-lane-like combinations (σ a few cm) is held but "
        "reported float. Stricter than rtk.fix_max_sigma_m (0.05, the GNSS-only engine's): inside the INS a "
        "partial fix after an outage or a canyon is the rule, and a 'fixed' epoch should be cm-level. "
        "Example: 0.02"))
    carrier_slip_sigma: float = Field(6.0, gt=0, description=(
        "gnss.carrier: a phase row whose innovation exceeds this many σ of the INS-predicted value is a cycle "
        "slip: its ambiguity restarts (rtk) or the satellite's pair is dropped (tdcp). Example: 6"))
    clock_h0: float = Field(2e-19, gt=0, le=1e-12, description=(
        "Receiver oscillator Allan variance coefficient h0 (s): clock bias PSD c²h0/2 (TCXO: 2e-19; at most 1e-12, "
        "σ_y(1 s) ≈ 7e-7, beyond any receiver clock; larger would swamp the covariance in double precision). "
        "Example: 2e-19"))
    clock_h_2: float = Field(2e-20, gt=0, le=1e-12, description=(
        "Receiver oscillator Allan variance coefficient h−2 (1/s): clock drift PSD 2π²c²h−2 (TCXO: 2e-20; at most "
        "1e-12, as clock_h0). Example: 2e-20"))

    _lever = field_validator("lever_arm_m")(classmethod(lambda cls, v: _check_lever_arm(v)))

    @field_validator("signals")
    @classmethod
    def _signal_codes(cls, v):
        for name, code in v.items():
            if not re.fullmatch(r"C[1-9][A-Z]", code):
                raise ValueError(f"{name}: {code!r} is not a RINEX 3 code observation type (e.g. C1C, C6I)")
        return v

    @field_validator("outages")
    @classmethod
    def _windows(cls, v):
        if isinstance(v, list):
            for a, b in v:
                if b <= a:
                    raise ValueError(f"outage [{a}, {b}] ends before it starts")
        return v


class RtkCfg(_Strict):
    """Carrier-phase relative positioning (``insgnss rtk``; gnss.source: rtk). GPS, Galileo, BeiDou and
    QZSS ambiguities are fixed; GLONASS is used float-only (no inter-frequency bias calibration)."""

    mode: Literal["kinematic", "static"] = Field("kinematic", description=(
        "Rover dynamics: kinematic (random-walk position moved by the velocity of its last two positions) or "
        "static (one position for the whole run); insgnss rtk --mode overrides it. Example: kinematic"))
    frequencies: Literal["l1", "l1+l2", "l1+l5", "l1+l2+l5"] = Field("l1+l2+l5", description=(
        "Carrier slots used: L1/E1/B1I, L2/E5b/B2I, L5/E5a/B2a (default: every one tracked by both receivers); "
        "rover and base must track the same signal code in a slot (L2C against L2P is refused with a warning). "
        "Example: l1+l2"))
    systems: list[GnssSystemName] = Field(["GPS", "GALILEO", "BEIDOU", "QZSS"], description=(
        "Systems used; double differences are formed within each system (GLONASS float-only). Example: [GPS, "
        "GALILEO]"))
    elevation_mask_deg: float = Field(10.0, ge=0, lt=90, description=(
        "Elevation mask (at the base), degrees. Example: 15"))
    ar_elevation_mask_deg: float = Field(15.0, ge=0, lt=90, description=(
        "Ambiguities of satellites below this elevation stay float (used, not fixed; RTKLIB pos2-arelmask), "
        "degrees. Example: 15"))
    max_age_s: float = Field(30.0, gt=0, description=(
        "Largest time between a rover epoch and the base epoch used with it (age of corrections), s; rover epochs "
        "without a base epoch this close fall back to single-point positions (status 5), counted. Example: 30"))
    sigma_phase_m: float = Field(0.003, gt=0, description=(
        "Phase σ per receiver, constant part a of σ² = a² + b²/sin²(el), m. Example: 0.003"))
    sigma_phase_el_m: float = Field(0.003, ge=0, description=(
        "Phase σ per receiver, elevation part b of σ² = a² + b²/sin²(el), m. Example: 0.003"))
    sigma_phase_baseline_m_per_10km: float = Field(0.005, ge=0, description=(
        "Phase σ per receiver growing with the baseline (residual ionosphere and troposphere), m per 10 km, added "
        "in quadrature (RTKLIB stats-errphasebl). Example: 0.005"))
    code_phase_ratio: float = Field(100.0, gt=0, description=(
        "Code σ over phase σ (RTKLIB stats-errratio). Example: 100"))
    sigma_ambiguity_init_cycles: float = Field(30.0, gt=0, description=(
        "Initial σ of a new single-differenced ambiguity, cycles. Example: 30"))
    ambiguity_noise_cycles_rt_s: float = Field(1e-4, ge=0, description=(
        "Random walk of the float ambiguities, cycles/√s. Example: 1e-4"))
    position_noise_m_rt_s: float = Field(10.0, ge=0, description=(
        "Kinematic rover: random walk of the position about its constant-velocity prediction, m/√s per axis. "
        "Example: 10"))
    initial_position_sigma_m: float = Field(30.0, gt=0, description=(
        "σ per axis of the first position (the rover's SPP), m. Example: 30"))
    ratio_threshold: float = Field(3.0, ge=1, description=(
        "Ratio test: second-best over best squared norm of the LAMBDA candidates must reach this. Example: 3"))
    min_success_rate: float = Field(0.99, ge=0, lt=1, description=(
        "Smallest bootstrapped success rate of the decorrelated ambiguities for a fix (Teunissen 1998). "
        "Example: 0.99"))
    min_fix_ambiguities: int = Field(4, ge=1, description=(
        "Fewest double-differenced ambiguities in a fixed set (full or partial). Example: 4"))
    partial_ar: bool = Field(True, description=(
        "When the full set fails, drop the lowest-elevation ambiguities one by one and try again. Example: true"))
    partial_ar_max_drops: int = Field(8, ge=0, description=(
        "Most ambiguities partial AR drops before giving up the epoch. Example: 8"))
    fix_guard_p: float = Field(1e-10, gt=0, lt=1, description=(
        "Wrong-fix guard: a fix whose ambiguity residual (â − ǎ)ᵀQ⁻¹(â − ǎ) exceeds the χ² quantile of this "
        "tail probability (its jump from the float solution) is refused; small, because the float covariance "
        "ignores time-correlated multipath and ionosphere (1e-4 refused 60 % of the right fixes of a simulated "
        "10 km drive). Example: 1e-10"))
    fix_guard_floor_cycles: float = Field(0.03, ge=0, description=(
        "Wrong-fix guard: σ added to each ambiguity of the jump test, cycles — the float after fix-and-hold "
        "believes the held ambiguities to a few thousandths of a cycle, and unmodelled carrier multipath of a "
        "few mm then grew the test's χ² along a drive until every right fix was refused (0: the float "
        "covariance alone). Example: 0.03"))
    fix_guard_sigma: float = Field(4.0, gt=0, description=(
        "Wrong-fix guard: a fix leaving a DD phase residual beyond this many σ is refused. Example: 4"))
    fix_and_hold: bool = Field(True, description=(
        "Feed fixed ambiguities back into the float filter (σ hold_sigma_cycles). Example: true"))
    hold_sigma_cycles: float = Field(0.03, gt=0, description=(
        "σ of the fix-and-hold pseudo-measurements, cycles. Example: 0.03"))
    fix_max_sigma_m: float = Field(0.05, gt=0, description=(
        "A validated fix whose position σ (3D) is above this is output as float (a partial set that fixes too "
        "little), though held, m. Example: 0.05"))
    iono_estimate_above_km: float | None = Field(5.0, ge=0, description=(
        "Estimate a single-differenced slant ionosphere per satellite (random walk) when the baseline is longer "
        "than this, km; null: never (the ionosphere is left to cancel). Example: 5"))
    iono_sigma_m_per_10km: float = Field(0.03, gt=0, description=(
        "Initial σ of a satellite's single-differenced ionosphere (at its L1/E1/B1 carrier), m per 10 km of "
        "baseline (at least 1 mm). Example: 0.03"))
    iono_noise_m_rt_s_per_10km: float = Field(2e-4, ge=0, description=(
        "Random walk of the single-differenced ionosphere, m/√s per 10 km of baseline. Example: 2e-4"))
    reject_sigma: float = Field(30.0, gt=0, description=(
        "A DD phase innovation beyond this many σ of its prediction resets that ambiguity (a slip the tests "
        "missed). Example: 30"))
    max_gap_s: float = Field(120.0, gt=0, description=(
        "A phase arc interrupted longer than this restarts its ambiguity, s. Example: 120"))
    slip_gf_m: float = Field(0.05, gt=0, description=(
        "Cycle slip: jump of the geometry-free phase combination between epochs, m. Example: 0.05"))
    slip_mw_cycles: float = Field(5.0, gt=0, description=(
        "Cycle slip: departure of the Melbourne–Wübbena combination from its arc mean, wide-lane cycles. "
        "Example: 5"))
    slip_doppler_cycles: float = Field(5.0, gt=0, description=(
        "Cycle slip: phase change minus the Doppler-integrated change (epoch median removed), cycles. Example: 5"))
    slip_doppler_max_gap_s: float = Field(2.0, gt=0, description=(
        "Longest epoch gap over which the Doppler slip test is applied, s. Example: 2"))
    slip_noise_sigmas: float = Field(6.0, gt=0, description=(
        "The geometry-free, Melbourne–Wübbena and Doppler thresholds are raised per satellite to this many robust "
        "σ of their test quantity over the series (noisy code or phase). Example: 6"))
    base_check_m: float | None = Field(30.0, gt=0, description=(
        "Refuse a base position farther than this from the base's own single-point solution (median), m; null "
        "turns the check off. Example: 30"))

    def settings(self, mode: str | None = None):
        """The engine's SI settings (``gnss.rtk.engine.RtkSettings``)."""
        from insgnss_cli.gnss.rtk.engine import RtkSettings
        from insgnss_cli.gnss.rtk.resolve import ArSettings
        from insgnss_cli.gnss.rtk.slips import SlipThresholds
        from insgnss_cli.schema import SYSTEMS

        return RtkSettings(
            mode=mode or self.mode, frequencies=self.frequencies, systems=tuple(SYSTEMS[x] for x in self.systems),
            elevation_mask_rad=math.radians(self.elevation_mask_deg),
            ar_elevation_mask_rad=math.radians(self.ar_elevation_mask_deg), max_age_s=self.max_age_s,
            sigma_phase_m=self.sigma_phase_m, sigma_phase_el_m=self.sigma_phase_el_m,
            sigma_phase_baseline_m_per_10km=self.sigma_phase_baseline_m_per_10km,
            code_phase_ratio=self.code_phase_ratio, sigma_amb0_cycles=self.sigma_ambiguity_init_cycles,
            q_amb_cycles_rt_s=self.ambiguity_noise_cycles_rt_s, q_pos_m_rt_s=self.position_noise_m_rt_s,
            sigma_pos0_m=self.initial_position_sigma_m, reject_sigma=self.reject_sigma, max_gap_s=self.max_gap_s,
            fix_and_hold=self.fix_and_hold, hold_sigma_cycles=self.hold_sigma_cycles,
            fix_max_sigma_m=self.fix_max_sigma_m,
            iono_estimate_above_m=None if self.iono_estimate_above_km is None else self.iono_estimate_above_km * 1e3,
            iono_sigma_m_per_10km=self.iono_sigma_m_per_10km,
            iono_noise_m_rt_s_per_10km=self.iono_noise_m_rt_s_per_10km,
            ar=ArSettings(self.ratio_threshold, self.min_success_rate, self.min_fix_ambiguities, self.partial_ar,
                          self.partial_ar_max_drops, self.fix_guard_p, self.fix_guard_sigma,
                          self.fix_guard_floor_cycles),
            slips=SlipThresholds(self.slip_gf_m, self.slip_mw_cycles, self.slip_doppler_cycles,
                                 self.slip_doppler_max_gap_s, self.slip_noise_sigmas),
            base_check_m=self.base_check_m)


class AlignmentCfg(_Strict):
    mode: Literal["static", "kinematic", "given", "reference"] = Field("static", description=(
        "static: level on the first static_span_s, heading from the first GNSS velocity ≥ min_speed_m_s (or "
        "heading_deg); kinematic: roll = pitch = 0 (σ ≥ 5°), heading from GNSS velocity; given: "
        "roll_deg/pitch_deg/heading_deg at the first GNSS epoch; reference: position, velocity and attitude from "
        "the reference at the alignment epoch (the first GNSS epoch with a reference attitude; simulation "
        "studies, heading_error_deg perturbs it). Example: static"))
    static_span_s: float = Field(60.0, gt=0, description=(
        "Length of the static leveling span at the start, s (mode static; refused when the IMU moves). Example: "
        "60"))
    min_speed_m_s: float = Field(5.0, gt=0, description=(
        "Heading from the first GNSS velocity at least this fast, m/s (eq. 2.53). Example: 5"))
    roll_deg: float | None = Field(None, description=(
        "Initial roll, degrees (mode given; right side down > 0). Example: 0.5"))
    pitch_deg: float | None = Field(None, description="Initial pitch, degrees (mode given; nose up > 0). Example: -1.2")
    heading_deg: float | None = Field(None, description=(
        "Initial heading, degrees clockwise from north (mode given; with static/kinematic it replaces the GNSS "
        "heading). Example: 90"))
    heading_error_deg: float = Field(0.0, description=(
        "Added to the initial heading, degrees (robustness studies); its size also enters the heading σ. Example:"
        " 10"))
    pos_sigma_m: float | None = Field(None, gt=0, description=(
        "Initial position σ per axis, m; null = the first GNSS fix's σ. Example: 2"))
    vel_sigma_m_s: float = Field(0.3, gt=0, description="Initial velocity σ per axis, m/s. Example: 0.3")
    roll_pitch_sigma_deg: float = Field(1.0, gt=0, description=(
        "Initial roll and pitch σ, degrees (kinematic: at least 5). Example: 1"))
    heading_sigma_deg: float | None = Field(None, gt=0, description=(
        "Initial heading σ, degrees; null = from eq. 2.53 (GNSS heading) or 5. Example: 2"))


class NhcCfg(_Strict):
    enabled: bool = Field(False, description=(
        "Non-holonomic constraint: zero lateral and vertical body velocity of a car. Example: true"))
    rate_hz: float = Field(5.0, gt=0, le=100, description="NHC pseudo-measurements per second, Hz. Example: 5")
    sigma_m_s: float = Field(0.1, gt=0, description="σ of the lateral (body x) velocity row, m/s. Example: 0.1")
    sigma_vertical_m_s: float | None = Field(None, gt=0, description=(
        "σ of the vertical (body z) velocity row, m/s; null = sigma_m_s. Example: 0.2"))
    min_speed_m_s: float = Field(2.0, ge=0, description="NHC only above this speed, m/s. Example: 2")


class ZuptCfg(_Strict):
    """Zero-velocity (and zero angular-rate) updates at standstill, detected from the IMU alone."""

    enabled: bool = Field(False, description=(
        "Zero-velocity updates at standstill detected from the IMU alone. Example: true"))
    rate_hz: float = Field(10.0, gt=0, le=100, description="ZUPTs per second while still, Hz. Example: 10")
    window_s: float = Field(2.0, gt=0, description="Trailing detection window, s. Example: 2")
    accel_std_m_s2: float = Field(0.15, gt=0, description=(
        "Standstill: every specific-force axis spreads less than this over the window, m/s² (1σ). Example: 0.15"))
    gyro_std_deg_s: float = Field(2.0, gt=0, description=(
        "... and every angular-rate axis less than this, deg/s (1σ). Example: 2"))
    sigma_m_s: float = Field(0.02, gt=0, description="Velocity σ of the ZUPT per axis, m/s. Example: 0.02")
    zaru: bool = Field(True, description=(
        "Also a zero angular-rate update (ω_eb = 0), σ per axis = the window's gyro spread (at least "
        "zaru_sigma_floor_deg_s). Example: true"))
    zaru_sigma_floor_deg_s: float = Field(0.02, gt=0, description="Smallest ZARU σ, deg/s. Example: 0.02")


class ConstraintsCfg(_Strict):
    nhc: NhcCfg = Field(default_factory=NhcCfg, description="Non-holonomic constraint (vehicle does not slide or jump)")
    zupt: ZuptCfg = Field(default_factory=ZuptCfg, description=(
        "Zero-velocity / zero angular-rate updates at standstill"))


class OutputCfg(_Strict):
    dir: Path = Field(Path("out"), description=(
        "Run folder (replaced as a whole when the run succeeds); relative to the config file's folder. Example: "
        "out/ekf_lc_15"))
    rate_hz: float | None = Field(50.0, ge=0.001, description=(
        "Solution rows per second, Hz (at least 0.001); null = every IMU sample. Example: 50"))
    plots: bool = Field(True, description="Write plots/*.png. Example: false")
    skip_s: float = Field(0.0, ge=0, description=(
        "Convergence time left out of the error, NEES and innovation statistics, s from the first solution row. "
        "Example: 30"))
    reference_lever_arm_m: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description=(
        "Reference point relative to the solution point (IMU) in the body frame, m: [x right, y forward, z up]; "
        "the solution is moved there before comparing. Example: [0, 0.2, 0.1]"))

    _lever = field_validator("reference_lever_arm_m")(classmethod(lambda cls, v: _check_lever_arm(v)))


class SmootherCfg(_Strict):
    """Forward–backward smoothing of the run (RTS for the EKF, unscented RTS for the UKF)."""

    enabled: bool = Field(True, description=(
        "Forward-backward smoothing (RTS for the EKF, unscented RTS for the UKF); solution.h5 then holds both. "
        "Example: true"))
    # grid nodes inside gaps between measurements (outages) longer than this; the output rows
    # between two nodes interpolate the smoothed correction linearly (estimation/smoother.py)
    node_interval_s: float = Field(1.0, ge=0.01, le=60, description=(
        "Grid nodes inside measurement gaps (outages) longer than this, s (at least 0.01, about the covariance "
        "step: closer nodes add memory, not accuracy); rows between nodes interpolate the "
        "smoothed correction. Example: 1"))


class ReferenceCfg(_Strict):
    """The reference with options: ``path`` "trial" (the trial's /reference), a trial file, or a
    text file with ``format``; ``quality``: keep only epochs whose status (RTKLIB Q: 1 fix,
    2 float) is listed; ``height: msl``: the file's heights are above mean sea level, converted to
    ellipsoidal with the geoid undulation N (h = H + N): ``geoid_undulation_m`` when given, else
    the trial's NAV-PVT ellipsoidal height minus the reference height at the same epochs (valid
    when the reference is that receiver's own solution, as rtklibexplorer's ``_sf.pos``);
    ``datum_offset_enu_m``: a constant ENU offset added to the reference positions, or ``spp``:
    the mean of (SPP − reference) over the whole trial (this project's SPP of the configured
    systems and signals, every satellite: a calibration on the same data set)."""

    path: Literal["trial"] | Path = Field("trial", description=(
        "trial (the trial's /reference), a trial file (HDF5) or a text file with format. Example: data/ref.pos"))
    format: str | None = Field(None, description=(
        "Text format of path: kf-gins-nav | rtklib-pos; null = path is a trial. Example: rtklib-pos"))
    quality: list[int] | None = Field(None, description=(
        "Keep only reference epochs with this status (RTKLIB Q: 1 fix, 2 float); null = all. Example: [1]"))
    height: Literal["ellipsoidal", "msl"] = Field("ellipsoidal", description=(
        "Height of the file: ellipsoidal, or msl (converted with h = H + N). Example: msl"))
    geoid_undulation_m: float | None = Field(None, description=(
        "Geoid undulation N, m (height msl); null = from the trial's NAV-PVT ellipsoidal height. Example: 36.7"))
    datum_offset_enu_m: tuple[float, float, float] | Literal["spp"] | None = Field(None, description=(
        "Constant ENU offset added to the reference positions, m [east, north, up], or spp: the mean (SPP − "
        "reference) over the trial; null = none. Example: [0.3, -0.1, 0.0]"))


class ProcessingCfg(_Strict):
    """The span of the trial that is processed: IMU and GNSS data before ``start_s`` and after
    ``end_s`` are cut before the filter (alignment included: a static alignment levels on the
    first ``alignment.static_span_s`` after ``start_s``). Seconds from the trial's first IMU sample
    (after ``imu.time_offset_s``); outage and visibility windows keep that time origin."""

    start_s: float | None = Field(None, ge=0, description=(
        "Start of processing, s after the trial's first IMU sample; null = from the first sample. "
        "Example: 120"))
    end_s: float | None = Field(None, gt=0, description=(
        "End of processing, s after the trial's first IMU sample; null = to the last sample. Example: 3600"))

    @model_validator(mode="after")
    def _order(self) -> ProcessingCfg:
        if self.start_s is not None and self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"processing window [{self.start_s}, {self.end_s}] ends before it starts")
        return self

    def bounds(self, t0: float) -> tuple[float, float]:
        """The window in GPS seconds for a trial whose first IMU sample is at ``t0``."""
        return (t0 + (self.start_s or 0.0), math.inf if self.end_s is None else t0 + self.end_s)


class Config(_Strict):
    trial: Path | TrialSources = Field(description=(
        "The trial: an HDF5 file from insgnss convert, or its sources (converted on first use, cached in "
        "output.dir/.cache by input hashes). Example: trial.h5"))
    reference: Literal["trial", "none"] | Path | TextSource | ReferenceCfg = Field("trial", description=(
        "The reference the solution is compared with: trial (its /reference), none, a trial file, {path, format} "
        "text file, or a mapping with options (ReferenceCfg). Example: trial"))
    filter: FilterCfg = Field(default_factory=FilterCfg, description=(
        "Which filter: kind, coupling, states, UKF scaling, gating"))
    imu: ImuCfg = Field(default_factory=ImuCfg, description="IMU error model and mounting")
    gnss: GnssCfg = Field(default_factory=GnssCfg, description=(
        "GNSS measurements: source, σ's, systems/signals, lever arm, outages"))
    alignment: AlignmentCfg = Field(default_factory=AlignmentCfg, description=(
        "Initial attitude, position, velocity and their σ's"))
    constraints: ConstraintsCfg = Field(default_factory=ConstraintsCfg, description=(
        "Vehicle constraints: NHC, ZUPT/ZARU"))
    output: OutputCfg = Field(default_factory=OutputCfg, description="Where and what to write")
    smoother: SmootherCfg = Field(default_factory=SmootherCfg, description="Forward-backward smoothing")
    processing: ProcessingCfg = Field(default_factory=ProcessingCfg, description=(
        "Start and end time of processing (data outside is cut before the filter)"))
    rtk: RtkCfg = Field(default_factory=RtkCfg, description=(
        "Carrier-phase RTK/PPK against a base station (insgnss rtk)"))
    compare: dict[str, list[Any]] | None = Field(None, description=(
        "insgnss compare only: a matrix of dotted config keys and their values, every combination is run. "
        "Example: {filter.kind: [ekf, ukf]}"))


def apply_overrides(data: dict, overrides: list[str], cli_paths: bool = False) -> dict:
    """``key.path=value`` (value parsed as YAML) applied to a config mapping; ``cli_paths``: the values
    come from a command line, their relative paths resolve against the current directory."""
    out = copy.deepcopy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise InputError(f"--set needs key.path=value, got {item!r}")
        try:
            value = yaml.safe_load(raw)
        except yaml.YAMLError:
            raise InputError(f"--set {key}: value {raw!r} is not valid YAML") from None
        _set_path(out, key.strip(), _cli_paths(key.strip(), value) if cli_paths else value)
    return out


def _annotations(annotation: Any) -> list[Any]:
    """The leaf types of an annotation (unions, lists and Literal members flattened)."""
    origin = typing.get_origin(annotation)
    if origin is Literal:
        return [annotation]
    if origin is not None:
        return [leaf for arg in typing.get_args(annotation) for leaf in _annotations(arg)]
    return [annotation]


def _path_field(key: str) -> tuple[bool, set]:
    """(whether the config key ``a.b[i].c`` holds a path, the literal words it takes instead), from
    the schema: the key's annotation contains ``Path``."""
    leaves: list[Any] = [Config]
    for name in (part.split("[")[0] for part in key.split(".")):
        fields = [m.model_fields[name] for m in leaves if isinstance(m, type) and issubclass(m, BaseModel)
                  and name in m.model_fields]
        if not fields:
            return False, set()
        leaves = [leaf for f in fields for leaf in _annotations(f.annotation)]
    words = {w for leaf in leaves if typing.get_origin(leaf) is Literal for w in typing.get_args(leaf)}
    return Path in leaves, words


def _cli_paths(key: str, value: Any) -> Any:
    """A ``--set`` value with its relative paths made absolute against the current directory: paths
    typed on the command line mean where the user typed them (a config file's own paths mean its
    folder, :func:`resolve_paths`). Which keys hold paths comes from the schema."""
    if isinstance(value, dict):
        return {k: _cli_paths(f"{key}.{k}", v) for k, v in value.items()}
    is_path, words = _path_field(key)
    if not is_path:
        return value
    if isinstance(value, list):
        return [_cli_paths(key, v) for v in value]
    if isinstance(value, str) and value not in words and not Path(value).is_absolute():
        return str(Path.cwd() / value)
    return value


_KEY_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[-?\d+\])*)")


def _model_default(path: list[str]) -> Any:
    """The Config default at a dotted key path (None when there is none to index)."""
    model: Any = Config
    value: Any = None
    for name in path:
        fields = getattr(model, "model_fields", None)
        if not fields or name not in fields:
            return None
        f = fields[name]
        value = f.get_default(call_default_factory=True)
        model = type(value) if isinstance(value, BaseModel) else None
    if isinstance(value, BaseModel):
        return value.model_dump(mode="json")
    return list(value) if isinstance(value, (list, tuple)) else value


def _set_path(out: dict, key: str, value: Any) -> None:
    """Set ``a.b[1].c`` = value in a config mapping (lists indexed in place, defaults filled in)."""
    steps: list[str | int] = []
    for part in key.split("."):
        m = _KEY_PART.fullmatch(part)
        if m is None:
            raise InputError(f"--set {key}: {part!r} is not a key (letters, digits, _ and [index])")
        steps.append(m[1])
        steps += [int(i) for i in re.findall(r"-?\d+", m[2])]
    node: Any = out
    names: list[str] = []
    for k, step in enumerate(steps[:-1]):
        nxt = steps[k + 1]
        shown = _shown(steps[: k + 1])
        if isinstance(step, str):
            names.append(step)
            if not isinstance(node, dict):
                raise InputError(f"--set {key}: {_shown(steps[:k]) or 'the config'} is not a mapping")
            child = node.get(step)
            if child is None:
                if isinstance(nxt, int):
                    child = _model_default(names) if all(isinstance(s, str) for s in steps[: k + 1]) else None
                    if not isinstance(child, list):
                        raise InputError(f"--set {key}: {shown} is not a list (set the whole value instead)")
                else:
                    child = {}
                node[step] = child
            elif isinstance(nxt, int) and isinstance(child, tuple):
                child = node[step] = list(child)
            node = child
        else:
            if not isinstance(node, list):
                raise InputError(f"--set {key}: {_shown(steps[:k])} is not a list")
            if not -len(node) <= step < len(node):
                raise InputError(f"--set {key}: index {step} out of range ({_shown(steps[:k])} has {len(node)} items)")
            if isinstance(node[step], tuple):
                node[step] = list(node[step])
            node = node[step]
    last = steps[-1]
    if isinstance(last, str):
        if not isinstance(node, dict):
            raise InputError(f"--set {key}: {_shown(steps[:-1]) or 'the config'} is not a mapping")
        node[last] = value
    else:
        if not isinstance(node, list):
            raise InputError(f"--set {key}: {_shown(steps[:-1])} is not a list")
        if not -len(node) <= last < len(node):
            raise InputError(f"--set {key}: index {last} out of range ({_shown(steps[:-1])} has {len(node)} items)")
        node[last] = value


def _shown(steps: list[str | int]) -> str:
    out = ""
    for s in steps:
        out += f"[{s}]" if isinstance(s, int) else (f".{s}" if out else s)
    return out


def _abs(base: Path, p: Path) -> Path:
    return Path(os.path.normpath(p if p.is_absolute() else base / p))  # no "configs/../out" in messages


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
    elif isinstance(c.reference, ReferenceCfg) and isinstance(c.reference.path, Path):
        c.reference.path = _abs(base, c.reference.path)
    c.output.dir = _abs(base, c.output.dir)
    return c


@dataclass(frozen=True)
class ImuErrorsSI:
    noise: ProcessNoise
    bg_turn_on_sigma: float
    ba_turn_on_sigma: float
    mg_sigma: float = 0.0  # rad, gyro axis misalignment (consider states)
    ma_sigma: float = 0.0  # rad, accelerometer axis misalignment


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
        isb_psd=gnss.isb_psd_m2_s if gnss else 0.0,
    )
    return ImuErrorsSI(
        noise,
        bg_turn_on_sigma=pick(imu.gyro_turn_on_sigma_deg_h, g.get("turn_on_bias_deg_h", 0.0)) * DEG / 3600.0,
        ba_turn_on_sigma=pick(imu.accel_turn_on_sigma_mg, a.get("turn_on_bias_mg", 0.0)) * 1e-3 * G0,
        mg_sigma=pick(imu.gyro_misalignment_deg, g.get("misalignment_deg", 0.0)) * DEG,
        ma_sigma=pick(imu.accel_misalignment_deg, a.get("misalignment_deg", 0.0)) * DEG,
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


def load_config(config: Path, overrides: list[str] | None = None) -> tuple[Config, dict]:
    """A process config: YAML + --set overrides, validated, paths resolved against its folder."""
    from insgnss_cli.yamlio import load_yaml, parse_model

    data = load_yaml(config)
    if not isinstance(data, dict):
        raise InputError("expected a mapping at the top level", str(config))
    data = apply_overrides(data, overrides or [], cli_paths=True)
    return resolve_paths(parse_model(Config, data, str(config)), config.resolve().parent), data
