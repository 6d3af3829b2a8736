"""Scenario files for ``insgnss simulate`` (YAML → validated pydantic models, human units).

Times inside a scenario (outages, canyons) are seconds after the start of the trajectory.
Every model forbids unknown keys, so a typo is an error that names the key.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class StartCfg(_Strict):
    lat_deg: float = Field(ge=-90, le=90)
    lon_deg: float = Field(ge=-180, le=180)
    h_m: float = 0.0
    heading_deg: float = 0.0
    gps_week: int = Field(2300, ge=0)
    sow_s: float = Field(345600.0, ge=0, lt=604800)


class PathCfg(_Strict):
    """Truth from an imported path, smoothed (rtklib-pos or kf-gins-nav file)."""

    file: Path
    format: Literal["rtklib-pos", "kf-gins-nav"]
    sigma_m: float = Field(0.05, gt=0)


class ImuCfg(_Strict):
    rate_hz: float = Field(200.0, gt=0, le=2000)
    preset: str = "adis16488"
    # overrides in the units of simulate.imu.HUMAN_KEYS: {gyro: {arw_deg_rt_h: ...}, accel: {...}}
    errors: dict[str, dict[str, float]] = Field(default_factory=dict)
    temperature_c: float = 25.0


class ClockCfg(_Strict):
    bias0_m: float = 30000.0
    drift0_m_s: float = 30.0
    bias_noise_m_rt_s: float = Field(0.1, ge=0)
    drift_noise_m_s_rt_s: float = Field(0.01, ge=0)
    ms_steps: bool = False


class ReceiverErrorsCfg(_Strict):
    """One receiver's own errors (σ's at zenith, divided by sin(el)); multipath of its antenna site."""

    psr_sigma_m: float = Field(0.5, ge=0)
    doppler_sigma_m_s: float = Field(0.03, ge=0)
    adr_sigma_cycles: float = Field(0.01, ge=0)
    multipath_sigma_m: float = Field(0.5, ge=0)  # code multipath, Gauss-Markov
    multipath_tau_s: float = Field(15.0, ge=0)
    # carrier-phase multipath of one reflector (simulate/gnss.py): reflected/direct amplitude at zenith,
    # divided by sin(el), capped at 0.9 (the phase error stays below λ/4); 0 = none
    phase_multipath_alpha: float = Field(0.0, ge=0, le=0.9)
    reflector_height_m: float = Field(1.5, gt=0)  # antenna height above the reflecting surface


class AtmosphereCfg(_Strict):
    """Spatial structure added to Klobuchar and Saastamoinen (simulate/atmosphere.py): what makes the
    rover-base residual grow with the baseline. None: the defaults of simulate/atmosphere.py when the
    scenario has a base station, none (the former model) otherwise."""

    iono_gradient_mm_km: tuple[float, float] | None = None  # vertical L1 delay gradient (east, north)
    iono_field_sigma_m: float | None = Field(None, ge=0)  # correlated vertical L1 delay, 1σ
    iono_field_scale_km: float = Field(150.0, gt=0)  # its correlation length
    iono_field_speed_m_s: float = Field(100.0, ge=0)  # drift of the field (travelling disturbances)
    tropo_gradient_mm_km: tuple[float, float] | None = None  # zenith wet delay gradient (east, north)
    tropo_field_sigma_m: float | None = Field(None, ge=0)
    tropo_field_scale_km: float = Field(50.0, gt=0)


class GnssErrorsCfg(ReceiverErrorsCfg):
    iono: bool = True
    tropo: bool = True
    atmosphere: AtmosphereCfg = Field(default_factory=AtmosphereCfg)


class SlipCfg(_Strict):
    """A carrier-phase cycle slip: at the first epoch at or after ``t_s`` the phase (RINEX L, = −ADR)
    of that signal jumps by ``cycles``, its lock time restarts (LLI bit 0 in RINEX). A half-integer
    ``cycles`` is a half-cycle slip: parity unknown for ``parity_unknown_s`` (RANGE parity-known bit
    clear, LLI bit 1), then the receiver adds the half cycle (half-cycle-added bit set, L +0.5 cycle)."""

    t_s: float = Field(ge=0)
    system: Literal["GPS", "GALILEO", "BEIDOU", "GLONASS"] = "GPS"
    prn: int = Field(ge=1, le=255)
    signal: str = "C1C"  # RINEX 3 code or NovAtel name of one of the system's signals
    cycles: float
    parity_unknown_s: float = Field(6.0, ge=0)  # half-cycle slips only

    @field_validator("cycles")
    @classmethod
    def _cycles(cls, v: float) -> float:
        if v == 0 or (2 * v) != round(2 * v):
            raise ValueError(f"cycles {v}: give a non-zero whole or half number of cycles")
        return v


class RandomSlipsCfg(_Strict):
    """Random slips: a Poisson rate per tracked satellite-signal, sizes uniform in ±[1, max_cycles]."""

    rate_per_h: float = Field(0.0, ge=0)
    max_cycles: int = Field(20, ge=1)
    half_cycle_fraction: float = Field(0.0, ge=0, le=1)  # share of them that are half-cycle slips
    parity_unknown_s: float = Field(6.0, ge=0)


class CanyonCfg(_Strict):
    """An urban-canyon window: keep only the ``max_sats`` highest satellites (all systems together),
    and/or only those above ``mask_deg`` (buildings hide the low sky of every system alike)."""

    start_s: float = Field(ge=0)
    end_s: float
    max_sats: int | None = Field(None, ge=0, le=128)
    mask_deg: float | None = Field(None, ge=0, le=90)

    @model_validator(mode="after")
    def _order(self) -> CanyonCfg:
        if self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        if self.max_sats is None and self.mask_deg is None:
            raise ValueError("a canyon needs max_sats or mask_deg (or both)")
        return self


class AzimuthMaskCfg(_Strict):
    az_from_deg: float
    az_to_deg: float
    el_max_deg: float = Field(ge=0, le=90)


class ConstellationCfg(_Strict):
    planes: int = Field(6, ge=1, le=12)
    per_plane: int = Field(5, ge=1, le=8)
    seed: int = 1


SystemName = Literal["GPS", "GALILEO", "BEIDOU", "GLONASS"]
# Signals the simulator (and the RANGE channel-status encoding) knows per system: RINEX 3 codes, or NovAtel names
SYSTEM_SIGNALS: dict[str, tuple[str, ...]] = {
    "GPS": ("C1C", "C2W", "C2S", "C5Q", "L1CA", "L2PY", "L2CM", "L5Q"),
    "GALILEO": ("C1C", "C5Q", "C7Q", "E1C", "E5AQ", "E5BQ"),
    "BEIDOU": ("C2I", "C7I", "C6I", "B1ID1", "B2ID1", "B3ID1"),
    "GLONASS": ("C1C", "C2C", "L1CA", "L2CA"),
}
DEFAULT_SIGNALS = {"GPS": "C1C", "GALILEO": "C1C", "BEIDOU": "C2I", "GLONASS": "C1C"}


class SystemConstellationCfg(_Strict):
    """A Walker constellation planes/per_plane/phasing (Galileo, BeiDou MEO, GLONASS; 24/3/1 by default),
    plus BeiDou's IGSO and GEO satellites."""

    planes: int = Field(3, ge=1, le=6)
    per_plane: int = Field(8, ge=1, le=12)
    phasing: int = Field(1, ge=0)
    seed: int | None = None  # None: a fixed per-system seed
    igso: int = Field(3, ge=0, le=3)  # BeiDou only
    geo: int = Field(3, ge=0, le=3)  # BeiDou only


class GnssCfg(_Strict):
    rate_hz: float = Field(1.0, gt=0, le=20)
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 1.5)  # antenna in the body frame (x right, y fwd, z up)
    # satellite systems simulated (GPS only by default: every GPS-only scenario reproduces bit for bit)
    systems: list[SystemName] = Field(default_factory=lambda: ["GPS"])
    # a list: the GPS signals, as RINEX 3 codes (C1C, C2W, C2S, C5Q) or the NovAtel names L1CA, L2PY, L2CM,
    # L5Q; a mapping: per system ({GPS: [C1C], GALILEO: [C1C, C5Q], BEIDOU: [C2I], GLONASS: [C1C]}).
    # A system without signals gets its default (GPS C1C, Galileo C1C = E1C, BeiDou C2I = B1I, GLONASS C1C)
    signals: list[Literal["C1C", "C2W", "C2S", "C5Q", "L1CA", "L2PY", "L2CM", "L5Q"]] | dict[SystemName, list[str]] = \
        Field(default_factory=lambda: ["C1C"])  # fmt: skip
    # receiver inter-system bias per system (m, added to its code and phase; GPS is the reference)
    isb_m: dict[Literal["GALILEO", "BEIDOU", "GLONASS"], float] = Field(default_factory=dict)
    # Walker geometry of the other systems (GPS: `constellation`)
    constellations: dict[Literal["GALILEO", "BEIDOU", "GLONASS"], SystemConstellationCfg] = Field(default_factory=dict)

    @field_validator("signals")
    @classmethod
    def _signals(cls, v):
        if isinstance(v, dict):
            for system, sigs in v.items():
                bad = [s for s in sigs if s not in SYSTEM_SIGNALS[system]]
                if bad:
                    raise ValueError(f"{system}: unknown signal(s) {bad}; known: {', '.join(SYSTEM_SIGNALS[system])}")
        return v

    def signal_codes(self, system: str = "GPS") -> tuple[bytes, ...]:
        """A system's signals as RINEX 3 codes (gnss.signals)."""
        from insgnss_cli.gnss.signals import NOVATEL_TO_RINEX
        from insgnss_cli.schema import SYSTEMS

        if isinstance(self.signals, dict):
            names = self.signals.get(system, [DEFAULT_SIGNALS[system]])
        else:
            names = list(self.signals) if system == "GPS" else [DEFAULT_SIGNALS[system]]
        return tuple(NOVATEL_TO_RINEX.get((SYSTEMS[system], s), s).encode() for s in names)

    def signals_by_code(self) -> dict[int, tuple[bytes, ...]]:
        """{system code: RINEX codes} of every simulated system."""
        from insgnss_cli.schema import SYSTEMS

        return {SYSTEMS[s]: self.signal_codes(s) for s in self.systems}

    @model_validator(mode="after")
    def _systems(self) -> GnssCfg:
        if not self.systems:
            raise ValueError("systems: give at least one system")
        if len(set(self.systems)) != len(self.systems):
            raise ValueError(f"systems: {self.systems} names a system twice")
        for key, given in (("signals", self.signals if isinstance(self.signals, dict) else {}),
                           ("isb_m", self.isb_m), ("constellations", self.constellations)):
            extra = sorted(set(given) - set(self.systems))
            if extra:
                raise ValueError(f"{key} given for {extra}, which are not in systems {self.systems}")
        return self

    mask_deg: float = Field(10.0, ge=0, le=90)
    constellation: ConstellationCfg = Field(default_factory=ConstellationCfg)
    clock: ClockCfg = Field(default_factory=ClockCfg)
    errors: GnssErrorsCfg = Field(default_factory=GnssErrorsCfg)
    canyons: list[CanyonCfg] = Field(default_factory=list)
    azimuth_masks: list[AzimuthMaskCfg] = Field(default_factory=list)
    outages: list[tuple[float, float]] = Field(default_factory=list)
    slips: list[SlipCfg] = Field(default_factory=list)
    random_slips: RandomSlipsCfg = Field(default_factory=RandomSlipsCfg)

    @field_validator("outages")
    @classmethod
    def _outages(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        return _windows(v, "outage")


def _windows(v: list[tuple[float, float]], what: str) -> list[tuple[float, float]]:
    for a, b in v:
        if b <= a:
            raise ValueError(f"{what} [{a}, {b}] ends before it starts")
    return v


class BaseCfg(_Strict):
    """A static base station observing the same satellites through the same atmosphere (RTK/PPK).

    Its position: exactly one of ``offset_enu_km`` (from the drive's first truth position, in its local
    tangent plane), ``lat_deg``/``lon_deg``/``h_m``, or ``ecef_m``. Times (gaps, slips) are seconds after
    the start of the trajectory, like the rover's."""

    offset_enu_km: tuple[float, float, float] | None = None
    lat_deg: float | None = Field(None, ge=-90, le=90)
    lon_deg: float | None = Field(None, ge=-180, le=180)
    h_m: float | None = None
    ecef_m: tuple[float, float, float] | None = None
    rate_hz: float = Field(1.0, gt=0, le=20)
    mask_deg: float = Field(10.0, ge=0, le=90)
    clock: ClockCfg = Field(default_factory=lambda: ClockCfg(bias0_m=-45000.0, drift0_m_s=-12.0))
    errors: ReceiverErrorsCfg = Field(default_factory=lambda: ReceiverErrorsCfg(
        psr_sigma_m=0.3, adr_sigma_cycles=0.005, multipath_sigma_m=0.3, multipath_tau_s=120.0,
        phase_multipath_alpha=0.05, reflector_height_m=2.0))
    isb_m: dict[Literal["GALILEO", "BEIDOU", "GLONASS"], float] = Field(default_factory=dict)
    gaps: list[tuple[float, float]] = Field(default_factory=list)  # no base data (all satellites re-acquired after)
    slips: list[SlipCfg] = Field(default_factory=list)
    random_slips: RandomSlipsCfg = Field(default_factory=RandomSlipsCfg)

    @field_validator("gaps")
    @classmethod
    def _gaps(cls, v: list[tuple[float, float]]) -> list[tuple[float, float]]:
        return _windows(v, "gap")

    @model_validator(mode="after")
    def _position(self) -> BaseCfg:
        geo = [self.lat_deg, self.lon_deg, self.h_m]
        given = [self.offset_enu_km is not None, any(v is not None for v in geo), self.ecef_m is not None]
        if sum(given) != 1:
            raise ValueError("give the base position as exactly one of offset_enu_km, lat_deg/lon_deg/h_m, ecef_m")
        if given[1] and any(v is None for v in geo):
            raise ValueError("lat_deg, lon_deg and h_m go together")
        return self


class ReferenceCfg(_Strict):
    rate_hz: float = Field(10.0, gt=0, le=200)
    sigma_pos_m: float = 0.02
    sigma_vel_m_s: float = 0.005
    sigma_att_deg: float = 0.01


class OutputsCfg(_Strict):
    adis: bool = True  # imu.adis: the IMU under test as ADIS16488 raw frames
    rawimusx: bool = False  # the same IMU as NovAtel RAWIMUSX (ADIS16488 type) in span.gps
    trial: bool = True  # convert the written logs into trial.h5 (the same code path as `convert`)
    rinex: bool = True  # receiver.obs / receiver.nav: the receiver's observations and ephemerides as RINEX 3.04
    # kf_gins_imu.txt, kf_gins_gnss.txt (the receiver's SPP fixes), kf_gins_truth.nav (at reference.rate_hz):
    # the KF-GINS text formats, for runs of KF-GINS itself and of `convert --imu-text/--gnss-text`
    kf_gins: bool = False


class Scenario(_Strict):
    seed: int = 0
    start: StartCfg
    motion: list[dict[str, Any]] | None = None
    path: PathCfg | None = None
    imu: ImuCfg = Field(default_factory=ImuCfg)
    gnss: GnssCfg = Field(default_factory=GnssCfg)
    reference: ReferenceCfg = Field(default_factory=ReferenceCfg)
    outputs: OutputsCfg = Field(default_factory=OutputsCfg)
    base: BaseCfg | None = None  # a base station (RTK/PPK): base.gps, base.obs, /base in trial.h5

    @model_validator(mode="after")
    def _one_source(self) -> Scenario:
        if (self.motion is None) == (self.path is None):
            raise ValueError("give exactly one of `motion` (a motion script) or `path` (an imported path)")
        return self

    @model_validator(mode="after")
    def _slip_signals(self) -> Scenario:
        from insgnss_cli.gnss.signals import NOVATEL_TO_RINEX
        from insgnss_cli.schema import SYSTEMS

        for where, slips in (("gnss.slips", self.gnss.slips), ("base.slips", self.base.slips if self.base else [])):
            for s in slips:
                if s.system not in self.gnss.systems:
                    raise ValueError(f"{where}: {s.system} is not in gnss.systems {self.gnss.systems}")
                code = NOVATEL_TO_RINEX.get((SYSTEMS[s.system], s.signal), s.signal).encode()
                if code not in self.gnss.signal_codes(s.system):
                    known = [c.decode() for c in self.gnss.signal_codes(s.system)]
                    raise ValueError(f"{where}: {s.system} signal {s.signal} is not simulated (signals: {known})")
        return self
