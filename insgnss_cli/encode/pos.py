"""Table exports of a solution, every epoch: RTKLIB ``.pos`` (Q, σ's and correlations as RTKLIB
writes them) and CSV with units (docs/export-formats.md)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from insgnss_cli import GPS_WEEK_S, __version__
from insgnss_cli.encode.track import Track, calendar_strings, degrees
from insgnss_cli.store import atomic_path

# .pos quality: RTKLIB rtklib.h SOLQ_SINGLE = 5, SOLQ_DR = 7 (dead reckoning).
Q_SINGLE, Q_DR = 5, 7


def _signed_sqrt(c: np.ndarray) -> np.ndarray:
    """RTKLIB sqvar: sign(c) × sqrt(|c|) of a covariance."""
    return np.sign(c) * np.sqrt(np.abs(c))


def ned_block(sig: np.ndarray, corr: np.ndarray) -> tuple[np.ndarray, ...]:
    """sdn sde sdu sdne sdeu sdun from ENU σ's and correlations (ρ_en, ρ_eu, ρ_nu)."""
    se, sn, su = sig[:, 0], sig[:, 1], sig[:, 2]
    r = np.nan_to_num(corr, nan=0.0)
    return sn, se, su, _signed_sqrt(r[:, 0] * se * sn), _signed_sqrt(r[:, 1] * se * su), _signed_sqrt(r[:, 2] * sn * su)


def quality(track: Track) -> np.ndarray:
    """RTKLIB Q per epoch: 7 (SOLQ_DR) in outages and GNSS gaps, else 5 (SOLQ_SINGLE)."""
    return np.where(~track.available | track.gap, Q_DR, Q_SINGLE)


def write_pos(track: Track, out: Path) -> dict:
    """RTKLIB solution file (lat/lon/height, GPST calendar time, with velocity columns)."""
    n = len(track)
    times = np.char.replace(np.char.replace(calendar_strings(track.t), "-", "/"), "T", " ")
    lat, lon, h = degrees(track.col("lat")), degrees(track.col("lon")), track.col("h")
    q, ns = quality(track), track.col("n_sats", fill=0).astype(np.int64)
    pos = ned_block(track.col("sigma_pos_enu", 3), track.col("corr_pos_enu", 3, 0.0))
    v = track.col("v_enu", 3)
    vel = ned_block(track.col("sigma_v_enu", 3), track.col("corr_v_enu", 3, 0.0))
    age = np.nan_to_num(track.age, nan=0.0)
    week0 = int(track.t[0] // GPS_WEEK_S)
    week1 = int(track.t[-1] // GPS_WEEK_S)
    f = track.attrs.get("report_filter") or {}
    mode = (f"INS/GNSS {str(f.get('kind', '?')).upper()} {str(f.get('coupling', '?')).upper()} "
            f"{f.get('states', '?')} states, {track.name} solution")
    head = [
        f"% program   : insgnss {__version__} (insgnss export)",
        f"% inp file  : {track.source} (/{track.group})",
        f"% obs start : {times[0]} GPST (week{week0:04d} {track.t[0] - week0 * GPS_WEEK_S:8.1f}s)",
        f"% obs end   : {times[-1]} GPST (week{week1:04d} {track.t[-1] - week1 * GPS_WEEK_S:8.1f}s)",
        f"% pos mode  : {mode}",
        "% Q rule    : 5 (single) while GNSS updates are allowed and arriving; 7 (dead reckoning) in "
        "outages and when no GNSS update was accepted for longer than "
        + (f"{track.gap_limit_s:.1f} s" if track.gap_limit_s is not None else "(no update times in the file)"),
        "% age(s)    : seconds since the last accepted GNSS update (0 when unknown)",
        "%",
    ]
    write_pos_lines(out, head, track.t, lat, lon, h, q, ns, pos, age, np.zeros(n), v, vel)
    return {"dr_epochs": int(np.count_nonzero(q == Q_DR))}


POS_COLUMNS = [
    "% (lat/lon/height=WGS84/ellipsoidal,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,7:dr,ns=# of satellites)",
    "%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  "
    "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio    vn(m/s)    ve(m/s)    vu(m/s)      sdvn     sdve     sdvu"
    "    sdvne    sdveu    sdvun",
]


def write_pos_lines(out: Path, head: list[str], t: np.ndarray, lat_deg: np.ndarray, lon_deg: np.ndarray,
                    h: np.ndarray, q: np.ndarray, ns: np.ndarray, pos: tuple[np.ndarray, ...], age: np.ndarray,
                    ratio: np.ndarray, v_enu: np.ndarray, vel: tuple[np.ndarray, ...]) -> None:
    """An RTKLIB .pos file (atomically): ``head`` lines, the column header, one line per epoch.
    ``pos``/``vel``: sdn sde sdu sdne sdeu sdun (:func:`ned_block`), v_enu (N, 3)."""
    times = np.char.replace(np.char.replace(calendar_strings(t), "-", "/"), "T", " ")
    with atomic_path(out) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as fh:
        fh.write("\n".join([*head, *POS_COLUMNS]) + "\n")
        for i in range(len(t)):
            fh.write(
                f"{times[i]} {lat_deg[i]:14.9f} {lon_deg[i]:14.9f} {h[i]:10.4f} {q[i]:3d} {ns[i]:3d}"
                f" {pos[0][i]:8.4f} {pos[1][i]:8.4f} {pos[2][i]:8.4f}"
                f" {pos[3][i]:8.4f} {pos[4][i]:8.4f} {pos[5][i]:8.4f}"
                f" {age[i]:6.2f} {ratio[i]:6.1f}"
                f" {v_enu[i, 1]:10.5f} {v_enu[i, 0]:10.5f} {v_enu[i, 2]:10.5f}"
                f" {vel[0][i]:9.5f} {vel[1][i]:8.5f} {vel[2][i]:8.5f}"
                f" {vel[3][i]:8.5f} {vel[4][i]:8.5f} {vel[5][i]:8.5f}\n"
            )


CSV_COLUMNS = (
    "t_gps_s,week,sow_s,time_utc,lat_deg,lon_deg,h_m,v_e_m_s,v_n_m_s,v_u_m_s,roll_deg,pitch_deg,heading_deg,"
    "sigma_e_m,sigma_n_m,sigma_u_m,sigma_h_m,sigma_v_e_m_s,sigma_v_n_m_s,sigma_v_u_m_s,"
    "sigma_roll_deg,sigma_pitch_deg,sigma_heading_deg,corr_en,corr_eu,corr_nu,"
    "gyro_bias_x_deg_h,gyro_bias_y_deg_h,gyro_bias_z_deg_h,accel_bias_x_m_s2,accel_bias_y_m_s2,accel_bias_z_m_s2,"
    "n_sats,gnss_available,gnss_age_s"
)


def write_csv(track: Track, out: Path) -> dict:
    """CSV, one row per epoch, header naming the units; NaN cells are empty."""
    n = len(track)
    week = np.floor(track.t / GPS_WEEK_S).astype(np.int64)
    sow = track.t - week * GPS_WEEK_S
    iso = calendar_strings(track.t, utc=True)
    sp, sv = track.col("sigma_pos_enu", 3), track.col("sigma_v_enu", 3)
    cols: list[tuple[np.ndarray, str]] = [
        (track.t, "{:.3f}"), (week, "{:d}"), (sow, "{:.3f}"), (np.char.add(iso, "Z"), "{}"),
        (degrees(track.col("lat")), "{:.9f}"), (degrees(track.col("lon")), "{:.9f}"), (track.col("h"), "{:.4f}"),
        *((track.col("v_enu", 3)[:, k], "{:.5f}") for k in range(3)),
        *((degrees(track.col(a)), "{:.6f}") for a in ("roll", "pitch", "heading")),
        *((sp[:, k], "{:.5f}") for k in range(3)), (track.sigma_h, "{:.5f}"),
        *((sv[:, k], "{:.5f}") for k in range(3)),
        *((degrees(track.col("sigma_rph", 3)[:, k]), "{:.6f}") for k in range(3)),
        *((track.col("corr_pos_enu", 3)[:, k], "{:.5f}") for k in range(3)),
        *((degrees(track.col("gyro_bias", 3)[:, k]) * 3600.0, "{:.4f}") for k in range(3)),
        *((track.col("accel_bias", 3)[:, k], "{:.6f}") for k in range(3)),
        (track.col("n_sats", fill=-1).astype(np.int64), "{:d}"), (track.available.astype(np.int64), "{:d}"),
        (track.age, "{:.3f}"),
    ]
    assert len(cols) == len(CSV_COLUMNS.split(","))
    text_cols = []
    for arr, fmt in cols:
        if arr.dtype.kind == "f":
            text_cols.append([fmt.format(x) if math.isfinite(x) else "" for x in arr.tolist()])
        else:
            text_cols.append([fmt.format(x) for x in arr.tolist()])
    with atomic_path(out) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(CSV_COLUMNS + "\n")
        for i in range(n):
            fh.write(",".join(c[i] for c in text_cols) + "\n")
    return {}


