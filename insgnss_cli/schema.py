"""The trial data model: groups, their columns, dtypes, units and frames (docs/conventions.md).

Decoders produce, and the store writes and reads, :class:`Group` objects whose column names are
the ones declared here. Nothing else in the code invents column names for trial data.

Angles are stored in radians (SI); reports convert to degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SCHEMA_VERSION = 1


@dataclass(frozen=True)
class Column:
    dtype: str
    units: str
    width: int = 0  # 0 = one value per row, k = k values per row (N×k)
    frame: str = ""
    required: bool = True


# Satellite systems (codes shared by /gnss/obs and /gnss/ephemeris).
SYSTEMS = {"GPS": 0, "GLONASS": 1, "SBAS": 2, "GALILEO": 3, "BEIDOU": 4, "QZSS": 5, "NAVIC": 6, "OTHER": 7}
SYSTEM_NAMES = {v: k for k, v in SYSTEMS.items()}

# /gnss/ephemeris nav_source codes: which broadcast message a Keplerian row came from.
NAV_SOURCES = {"LNAV": 0, "CNAV": 1, "INAV": 2, "FNAV": 3, "D1": 4, "D2": 5, "CNAV1": 6, "RINEX": 7}

# Navigation columns shared by a reference trajectory and a filter solution.
_NAV: dict[str, Column] = {
    "t": Column("f8", "s GPS"),
    "lat": Column("f8", "rad"),
    "lon": Column("f8", "rad"),
    "h": Column("f8", "m ellipsoidal"),
    "v_enu": Column("f8", "m/s", 3, "enu"),
    "roll": Column("f8", "rad"),
    "pitch": Column("f8", "rad"),
    "heading": Column("f8", "rad"),
}

GROUPS: dict[str, dict[str, Column]] = {
    "imu": {
        "t": Column("f8", "s GPS"),
        "dtheta": Column("f8", "rad", 3, "imu"),
        "dvel": Column("f8", "m/s", 3, "imu"),
        "temperature": Column("f4", "degC", required=False),
    },
    # NovAtel CORRIMUDATA/CORRIMUS/IMURATECORRIMUS: increments already corrected by the SPAN
    # filter for sensor errors, gravity and Earth rotation, in the vehicle frame (a second source).
    "imu_corrected": {
        "t": Column("f8", "s GPS"),
        "dtheta": Column("f8", "rad", 3, "vehicle"),
        "dvel": Column("f8", "m/s", 3, "vehicle"),
        "samples": Column("i4", "IMU samples accumulated in the row"),
    },
    "gnss/obs": {
        "epoch": Column("i4", "index"),
        "t": Column("f8", "s GPS"),
        "system": Column("u1", "code (schema.SYSTEMS)"),
        "prn": Column("u2", "PRN or slot"),
        "glo_freq": Column("i1", "GLONASS frequency number"),
        "signal": Column("S8", "RINEX 3 code observation type of the signal, e.g. C1C (gnss.signals)"),
        "freq_hz": Column("f8", "Hz, carrier frequency of the signal", required=False),
        "psr": Column("f8", "m"),
        "psr_std": Column("f4", "m"),
        "doppler": Column("f8", "Hz"),
        "adr": Column("f8", "cycles"),
        "adr_std": Column("f4", "cycles"),
        "cn0": Column("f4", "dB-Hz"),
        "locktime": Column("f4", "s"),
        "status": Column("u4", "NovAtel channel tracking status bits"),
        "phase_lock": Column("?", "bool"),
        "code_lock": Column("?", "bool"),
        "parity_known": Column("?", "bool"),
        "half_cycle_added": Column("?", "bool"),
    },
    "gnss/epochs": {
        "t": Column("f8", "s GPS"),
        "offset": Column("i8", "row of /gnss/obs"),
        "count": Column("i4", "rows"),
    },
    "gnss/ephemeris": {
        "system": Column("u1", "code (schema.SYSTEMS)"),
        "prn": Column("u2", "PRN"),
        "week": Column("i4", "GPS week (full)"),
        "toe": Column("f8", "s of week"),
        "toc": Column("f8", "s of week"),
        "t_oe": Column("f8", "s GPS"),
        "t_oc": Column("f8", "s GPS"),
        "af0": Column("f8", "s"),
        "af1": Column("f8", "s/s"),
        "af2": Column("f8", "s/s^2"),
        "crs": Column("f8", "m"),
        "crc": Column("f8", "m"),
        "cus": Column("f8", "rad"),
        "cuc": Column("f8", "rad"),
        "cis": Column("f8", "rad"),
        "cic": Column("f8", "rad"),
        "delta_n": Column("f8", "rad/s"),
        "m0": Column("f8", "rad"),
        "e": Column("f8", "1"),
        "sqrt_a": Column("f8", "m^0.5"),
        "omega0": Column("f8", "rad"),
        "i0": Column("f8", "rad"),
        "omega": Column("f8", "rad"),
        "omega_dot": Column("f8", "rad/s"),
        "idot": Column("f8", "rad/s"),
        "tgd": Column("f8", "s"),
        "iode": Column("i4", "issue of data"),
        "iodc": Column("i4", "issue of data"),
        "health": Column("i4", "SV health bits"),
        "ura_m": Column("f8", "m"),
        "fit_interval_h": Column("f8", "h"),
        # second group delay: Galileo BGD(E5b,E1) (tgd = BGD(E5a,E1)), BeiDou TGD2 (B2I; tgd = TGD1 B1I)
        "tgd2": Column("f8", "s", required=False),
        "nav_source": Column("u1", "message: see schema.NAV_SOURCES", required=False),
    },
    # GLONASS broadcast ephemerides (ICD 5.1 §4.4): the satellite state vector at t_b in PZ-90.11
    # (taken as WGS84: the frames agree to a few cm, below the broadcast accuracy), one row per (slot, t_b).
    "gnss/glonass_ephemeris": {
        "prn": Column("u2", "slot number (1-24)"),
        "glo_freq": Column("i1", "frequency channel number k (-7..6)"),
        "t_b": Column("f8", "s GPS (reference epoch, converted from GLONASS time)"),
        "r_e": Column("f8", "m", 3, "ecef"),
        "v_e": Column("f8", "m/s", 3, "ecef"),
        "a_e": Column("f8", "m/s^2 (luni-solar)", 3, "ecef"),
        "tau_n": Column("f8", "s (satellite clock: t_GLO = t_sv + tau_n - gamma_n (t_sv - t_b))"),
        "gamma_n": Column("f8", "1 (relative frequency offset)"),
        "health": Column("i4", "B_n health flag (0 = healthy)"),
        "age_d": Column("i4", "E_n age of the data (days)"),
    },
    "gnss/pos": {
        "t": Column("f8", "s GPS"),
        "lat": Column("f8", "rad"),
        "lon": Column("f8", "rad"),
        "h": Column("f8", "m ellipsoidal"),
        "sigma_enu": Column("f8", "m", 3, "enu"),
        "nsats": Column("i2", "satellites used"),
        "sol_type": Column("i2", "NovAtel position type / RTKLIB Q"),
        "sol_status": Column("i2", "NovAtel solution status (0 = computed)"),
    },
    "gnss/vel": {
        "t": Column("f8", "s GPS"),
        "v_enu": Column("f8", "m/s", 3, "enu"),
        "sigma_v_enu": Column("f8", "m/s", 3, "enu", required=False),
        "latency": Column("f4", "s"),
        "sol_type": Column("i2", "NovAtel velocity type"),
        "sol_status": Column("i2", "NovAtel solution status (0 = computed)"),
    },
    "gnss/spp": {
        "t": Column("f8", "s GPS (epoch time tag corrected by the receiver clock bias)"),
        "lat": Column("f8", "rad"),
        "lon": Column("f8", "rad"),
        "h": Column("f8", "m ellipsoidal"),
        "v_enu": Column("f8", "m/s", 3, "enu"),
        "sigma_enu": Column("f8", "m", 3, "enu"),
        "sigma_v_enu": Column("f8", "m/s", 3, "enu"),
        "clock_bias_m": Column("f8", "m"),
        "clock_drift_m_s": Column("f8", "m/s"),
        "gdop": Column("f8", "1"),
        "pdop": Column("f8", "1"),
        "hdop": Column("f8", "1"),
        "vdop": Column("f8", "1"),
        "n_used": Column("i2", "satellites used"),
        "n_excluded": Column("i2", "satellites excluded by FDE"),
        "status": Column("i1", "code, see the group's status_names attribute"),
        # per-system satellites used, and the inter-system biases of GLONASS, Galileo, BeiDou, QZSS
        # relative to the reference clock (GPS when used, else the first system present; the
        # group's reference_system attribute); NaN for a system absent at the epoch
        "n_used_gps": Column("i2", "GPS satellites used", required=False),
        "n_used_glonass": Column("i2", "GLONASS satellites used", required=False),
        "n_used_galileo": Column("i2", "Galileo satellites used", required=False),
        "n_used_beidou": Column("i2", "BeiDou satellites used", required=False),
        "n_used_qzss": Column("i2", "QZSS satellites used", required=False),
        "isb_m": Column("f8", "m (GLONASS, Galileo, BeiDou, QZSS minus the reference clock)", 4, required=False),
    },
    # ---- a base station's observations (RTK/PPK; insgnss convert --base): the rover's layout ----
    "base/obs": {},  # the /gnss/obs columns (filled below)
    "base/epochs": {},  # the /gnss/epochs columns (filled below)
    # one row: the base antenna's reference point; attrs: source (given | rinex-header | rtcm-1005 |
    # spp-average), and for an averaged SPP the epochs averaged and the scatter
    "base/position": {
        "r_e": Column("f8", "m", 3, "ecef"),
        "sigma_m": Column("f8", "m (1 sigma per axis of the position's source; 0 when given)"),
    },
    # carrier-phase solution (insgnss rtk): RTKLIB's Q codes in status
    "gnss/rtk": {
        "t": Column("f8", "s GPS (rover epoch time tag)"),
        "lat": Column("f8", "rad"),
        "lon": Column("f8", "rad"),
        "h": Column("f8", "m ellipsoidal"),
        "v_enu": Column("f8", "m/s", 3, "enu", required=False),
        "status": Column("u1", "RTKLIB Q: 1 fixed, 2 float, 4 DGPS, 5 single"),
        "ns": Column("u1", "satellites used"),
        "ratio": Column("f4", "1 (ambiguity ratio test; 0 when not fixed)"),
        "sigma_enu": Column("f4", "m", 3, "enu"),
        "age_s": Column("f4", "s (age of the base observations used)"),
    },
    "reference": {
        **_NAV,
        "status": Column("i2", "INS status"),
        "sigma_pos_enu": Column("f4", "m", 3, "enu", required=False),
        "sigma_v_enu": Column("f4", "m/s", 3, "enu", required=False),
        "sigma_rph": Column("f4", "rad", 3, required=False),
    },
    # ---- solution files (insgnss process) ----
    "solution": {
        **_NAV,
        # σ's, correlations and sensor errors in float32 (7 digits; the filter keeps P in float32
        # rows too): a 1 h 200 Hz solution at 50 Hz is 33 MB in memory instead of 50
        "sigma_pos_enu": Column("f4", "m", 3, "enu"),
        "sigma_v_enu": Column("f4", "m/s", 3, "enu"),
        "sigma_rph": Column("f4", "rad", 3),
        # correlation coefficients (ρ01, ρ02, ρ12) of the same 3×3 covariance blocks
        "corr_pos_enu": Column("f4", "1", 3, "enu", required=False),
        "corr_v_enu": Column("f4", "1", 3, "enu", required=False),
        "corr_rph": Column("f4", "1", 3, required=False),
        "gyro_bias": Column("f4", "rad/s", 3, "imu"),
        "accel_bias": Column("f4", "m/s^2", 3, "imu"),
        "gyro_scale": Column("f4", "1 (fraction)", 3, "imu", required=False),
        "accel_scale": Column("f4", "1 (fraction)", 3, "imu", required=False),
        "clock_bias": Column("f8", "m", required=False),
        "clock_drift": Column("f8", "m/s", required=False),
        # estimated parameters (filter.estimate): configured value + estimated correction, and 1σ
        "lever_arm": Column("f8", "m", 3, "body", required=False),
        "sigma_lever_arm": Column("f8", "m", 3, "body", required=False),
        "imu_time_offset": Column("f8", "s (imu.time_offset_s convention)", required=False),
        "sigma_imu_time_offset": Column("f8", "s", required=False),
        "mounting": Column("f8", "rad (rotation vector, v_vehicle = (I - [mu x]) v_body)", 3, "body", required=False),
        "sigma_mounting": Column("f8", "rad", 3, "body", required=False),
        "n_sats": Column("i2", "satellites used in the last update"),
        "gnss_available": Column("?", "GNSS update allowed (not in an outage)"),
        "carrier_status": Column("u1", "gnss.carrier: 1 fixed, 2 float, 0 no carrier update (last carrier epoch)",
                                 required=False),
    },
    "forward": {},  # the forward run of a smoothed solution: the /solution columns (filled below)
    "solution/innovations": {
        "t": Column("f8", "s GPS"),
        "kind": Column("S8", "pos_e/pos_n/pos_u/vel_e/vel_n/vel_u/psr/dopp/ddphase/ddcode/tdcp"),
        "prn": Column("i2", "PRN (TC) or -1"),
        "value": Column("f8", "m or m/s"),
        "sigma": Column("f8", "m or m/s (sqrt of HPH^T+R)"),
        "normalized": Column("f8", "1"),
        "accepted": Column("?", "passed the chi-square gate"),
    },
}


GROUPS["forward"] = GROUPS["solution"]
GROUPS["base/obs"] = GROUPS["gnss/obs"]
GROUPS["base/epochs"] = GROUPS["gnss/epochs"]


@dataclass
class Group:
    """Columns of one trial group (all of equal length) plus group attributes."""

    name: str
    columns: dict[str, np.ndarray]
    attrs: dict[str, object] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]


def empty_columns(group: str) -> dict[str, np.ndarray]:
    """Zero-length arrays with the declared dtypes and widths of every required column."""
    out = {}
    for name, col in GROUPS[group].items():
        if col.required:
            shape = (0, col.width) if col.width else (0,)
            out[name] = np.zeros(shape, dtype=col.dtype)
    return out


def make_group(group: str, attrs: dict | None = None, **columns: np.ndarray) -> Group:
    """Build a group, casting every column to its declared dtype and checking names and lengths."""
    spec = GROUPS[group]
    unknown = set(columns) - set(spec)
    if unknown:
        raise KeyError(f"{group}: undeclared columns {sorted(unknown)}")
    missing = [n for n, c in spec.items() if c.required and n not in columns]
    if missing:
        raise KeyError(f"{group}: missing columns {missing}")
    cast = {}
    n = None
    for name, arr in columns.items():
        col = spec[name]
        a = np.asarray(arr).astype(col.dtype, copy=False)
        if col.width and (a.ndim != 2 or a.shape[1] != col.width):
            a = a.reshape(-1, col.width)
        if n is None:
            n = len(a)
        elif len(a) != n:
            raise ValueError(f"{group}/{name}: {len(a)} rows, expected {n}")
        cast[name] = a
    return Group(group, cast, dict(attrs or {}))
