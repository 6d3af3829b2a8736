"""insgnss — GNSS/INS post-processing for MEMS IMUs.

Conventions (docs/conventions.md), used by every module:

* Units: SI inside the code (m, s, rad, m/s, rad/s). Human units (deg, deg/√h, mg, ppm) appear
  only in YAML configs and reports and are converted once, in ``config.py``.
* Time: GPS time as float64 seconds since the GPS epoch (1980-01-06 00:00:00 GPST),
  ``t = week * 604800 + seconds_of_week``. Week/seconds-of-week exist only at the edges
  (decoders, writers, reports).
* Frames: e = ECEF (WGS84), mechanization frame; l = local level ENU (reports); NED only where an
  input format uses it. b = body/vehicle frame: x right, y forward, z up (SPAN vehicle frame).
  Raw IMU data is in the IMU's own frame; ``C_imu_b`` (configurable) rotates it into b.
* Names carry frame and direction: ``C_b_e`` rotates a body vector into ECEF, ``v_e`` is the
  velocity in ECEF, ``omega_ie_e`` the Earth rate expressed in ECEF.
* Attitude for reports: roll, pitch, heading (azimuth, clockwise from north) in degrees.
"""

__version__ = "0.1.0"

from insgnss_cli import numba_cache as _numba_cache  # noqa: E402  (before any module imports numba)

_numba_cache.configure()

GPS_WEEK_S = 604800.0
