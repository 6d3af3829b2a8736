"""KF-GINS text files from a simulation (``outputs.kf_gins``): the formats that
:mod:`insgnss_cli.decode.text` reads, so a drive can be run by KF-GINS itself and by ``insgnss``.

* IMU: ``sow Δθx Δθy Δθz [rad] Δvx Δvy Δvz [m/s]``, forward-right-down (FRD) axes, one line per sample;
* GNSS: ``sow lat lon [deg] h [m] σN σE σD [m]`` (KF-GINS's 7-column position file);
* truth/nav: ``week sow lat lon [deg] h [m] vN vE vD [m/s] roll pitch yaw [deg]``.

Increments are written with 11 significant digits (far below any MEMS quantization), times with 9
decimals. Formatting goes block by block (memory stays bounded for hour-long drives).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from insgnss_cli import GPS_WEEK_S
from insgnss_cli.decode.text import C_FRD_TO_RFU

BLOCK_ROWS = 50_000
_DEG = 180.0 / np.pi


def _write_rows(path: Path, rows: np.ndarray, fmt: str) -> None:
    line = fmt + "\n"
    with open(path, "w", encoding="ascii") as f:
        for k in range(0, len(rows), BLOCK_ROWS):
            f.write("".join(line % tuple(r) for r in rows[k: k + BLOCK_ROWS].tolist()))


def _sow(t: np.ndarray) -> np.ndarray:
    return np.mod(t, GPS_WEEK_S)


def write_kf_gins_imu(path: Path, t: np.ndarray, dtheta_b: np.ndarray, dvel_b: np.ndarray) -> None:
    """IMU increments in the body frame (x right, y forward, z up) → KF-GINS IMU text (FRD)."""
    # C_FRD_TO_RFU is its own inverse (a swap of x and y and a sign of z): body → FRD is the same matrix
    rows = np.column_stack((_sow(t), dtheta_b @ C_FRD_TO_RFU.T, dvel_b @ C_FRD_TO_RFU.T))
    _write_rows(path, rows, "%.9f" + " %.10e" * 6)


def write_kf_gins_gnss(path: Path, t: np.ndarray, lat: np.ndarray, lon: np.ndarray, h: np.ndarray,
                       sigma_enu: np.ndarray) -> None:
    """GNSS positions (rad, m) with ENU 1σ → KF-GINS GNSS text (deg, m; σ in north, east, down order)."""
    rows = np.column_stack((_sow(t), lat * _DEG, lon * _DEG, h, sigma_enu[:, 1], sigma_enu[:, 0], sigma_enu[:, 2]))
    _write_rows(path, rows, "%.9f %.10f %.10f %.4f %.4f %.4f %.4f")


def write_kf_gins_nav(path: Path, t: np.ndarray, lat: np.ndarray, lon: np.ndarray, h: np.ndarray,
                      v_enu: np.ndarray, roll: np.ndarray, pitch: np.ndarray, heading: np.ndarray) -> None:
    """A trajectory → KF-GINS truth/nav text. The project's roll/pitch/heading are the same
    physical angles as KF-GINS's FRD Euler angles (text.read_kf_gins_nav says why)."""
    week = np.floor(t / GPS_WEEK_S)
    rows = np.column_stack((week, _sow(t), lat * _DEG, lon * _DEG, h, v_enu[:, 1], v_enu[:, 0], -v_enu[:, 2],
                            roll * _DEG, pitch * _DEG, heading * _DEG))
    _write_rows(path, rows, "%d %.9f %.10f %.10f %.4f %.6f %.6f %.6f %.8f %.8f %.8f")
