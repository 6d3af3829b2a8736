"""A base station's observations in a trial (``insgnss convert --base``; RTK/PPK, issue 23).

The base files are decoded by the same readers as the rover's (RINEX obs/nav, UBX, NovAtel,
RTCM 3, recognised by content) and stored as ``/base/obs`` and ``/base/epochs`` (the columns of
``/gnss/obs`` and ``/gnss/epochs``); their broadcast ephemerides join the trial's (one row per
system, satellite and reference time). ``/base/position`` holds one row: the base antenna's
ECEF position ``r_e`` and its 1σ ``sigma_m``, from the first of these sources that has one:

1. ``given``: ``--base-position X,Y,Z`` (ECEF m) or ``--base-position-llh LAT_DEG,LON_DEG,H_M``
   (WGS84, ellipsoidal height); σ 0;
2. ``rtcm-1005``: the station's antenna reference point of RTCM 3 message 1005/1006 in the base
   stream (what the operator entered: a survey or an autonomous average), σ :data:`RTCM_SIGMA_M`;
3. ``rinex-header``: ``APPROX POSITION XYZ`` of the base's RINEX header (approximate by name:
   often metres off), σ :data:`HEADER_SIGMA_M`;
4. ``spp-average``: the mean of the base's own single-point fixes; σ = √(floor² + scatter²) with
   floor :data:`SPP_AVERAGE_FLOOR_M` (an SPP's bias from the broadcast orbits, clocks and
   atmosphere models does not average out, and its errors are correlated over minutes, so the
   scatter is not divided by √n). Fixes that scatter more than :data:`SPP_STATIC_SCATTER_M`
   (horizontal, 1σ) are not a static station: an error asking for ``--base-position``.

Sources 2–4 come with a ``warning:`` line saying how far off they can be.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from insgnss_cli.errors import InputError
from insgnss_cli.nav.earth import ecef_to_geodetic, geodetic_to_ecef
from insgnss_cli.schema import Group, make_group

# a base antenna lies on the ground: heights outside this are a wrong unit or a damaged value (m)
BASE_HEIGHT_LIMITS_M = (-1.0e3, 1.0e4)
RTCM_SIGMA_M = 1.0  # 1005/1006 say what the operator entered; nothing in the message says how good
HEADER_SIGMA_M = 5.0  # "approximate position" (RINEX 3.04 Table A2): receivers write their own SPP
SPP_AVERAGE_FLOOR_M = 3.0  # bias of a broadcast-ephemeris SPP (orbit/clock, iono/tropo model errors)
COMMON_EPOCH_TOL_S = 0.5  # a rover epoch has a base epoch when their tags are this close
SPP_STATIC_SCATTER_M = 30.0  # horizontal SPP scatter (1σ per axis) beyond which the base is not static
SPP_AVERAGE_MAX_EPOCHS = 1000  # epochs (spread over the span) an averaged SPP uses: a day at 1 Hz in seconds

BASE_GROUPS = ("base/obs", "base/epochs", "base/position")


def _numbers(text: str, option: str) -> list[float]:
    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise InputError(f"expected three comma-separated numbers, got {text!r}", option)
    return vals


def physical_problem(r_e: np.ndarray) -> str | None:
    """Why an ECEF base position cannot be one (None when it can): its height above the WGS84
    ellipsoid outside :data:`BASE_HEIGHT_LIMITS_M`."""
    r_e = np.asarray(r_e, dtype=float)
    if not float(np.linalg.norm(r_e)) > 6.0e6:  # the geodetic conversion needs a point away from the centre
        return (f"{float(np.linalg.norm(r_e)) / 1e3:.1f} km from the Earth's centre, outside the physical range of "
                "a base antenna (ECEF metres expected)")
    lat, lon, h = ecef_to_geodetic(r_e)
    lo, hi = BASE_HEIGHT_LIMITS_M
    if not (lo <= float(h) <= hi):
        return (f"{float(h) / 1e3:.1f} km above the WGS84 ellipsoid, outside the physical range of a base antenna "
                f"({lo / 1e3:g} … {hi / 1e3:g} km; ECEF metres expected)")
    return None


def given_position(xyz: str | None, llh: str | None) -> tuple[np.ndarray, dict] | None:
    """The ``--base-position`` / ``--base-position-llh`` option as (r_e, attrs), None when neither."""
    if xyz is not None and llh is not None:
        raise InputError("give --base-position or --base-position-llh, not both")
    if xyz is not None:
        r_e = np.array(_numbers(xyz, "--base-position"))
        attrs = {"source": "given", "given_as": "ecef_m"}
        where = "--base-position"
    elif llh is not None:
        lat_deg, lon_deg, h_m = _numbers(llh, "--base-position-llh")
        if abs(lat_deg) > 90.0 or abs(lon_deg) > 360.0:
            raise InputError(f"latitude {lat_deg:g}° / longitude {lon_deg:g}° outside ±90° / ±360°",
                             "--base-position-llh")
        r_e = np.asarray(geodetic_to_ecef(math.radians(lat_deg), math.radians(lon_deg), h_m), dtype=float)
        attrs = {"source": "given", "given_as": "llh_deg_m", "llh_deg_m": [lat_deg, lon_deg, h_m]}
        where = "--base-position-llh"
        lo, hi = BASE_HEIGHT_LIMITS_M
        if not (lo <= h_m <= hi):
            raise InputError(f"height {h_m:g} m outside the physical range of a base antenna ({lo:g} … {hi:g} m "
                             f"above the WGS84 ellipsoid)", where)
    else:
        return None
    problem = physical_problem(r_e)
    if problem:
        raise InputError(problem, where)
    return r_e, attrs


def _span(t: np.ndarray) -> str:
    from insgnss_cli.timing import describe_gps_time

    return f"{describe_gps_time(float(t[0]))} … {describe_gps_time(float(t[-1]))} ({len(t)} epochs)"


def common_epochs(t_rover: np.ndarray, t_base: np.ndarray) -> int:
    """Rover epochs with a base epoch within :data:`COMMON_EPOCH_TOL_S`."""
    i = np.clip(np.searchsorted(t_base, t_rover), 1, len(t_base) - 1) if len(t_base) > 1 else np.zeros(
        len(t_rover), dtype=np.int64)
    near = np.abs(t_base[i] - t_rover)
    if len(t_base) > 1:
        near = np.minimum(near, np.abs(t_base[i - 1] - t_rover))
    return int(np.count_nonzero(near <= COMMON_EPOCH_TOL_S))


def _spp_average(obs: Group, epochs: Group, groups: dict[str, Group]) -> tuple[np.ndarray, float, dict]:
    """Mean of the base's own SPP fixes (with the trial's ephemerides), its σ and what it averaged."""
    from insgnss_cli.gnss.spp import has_fix, spp_batch
    from insgnss_cli.nav.earth import C_e_l

    eph = groups.get("gnss/ephemeris")
    glo = groups.get("gnss/glonass_ephemeris")
    if eph is None and glo is None:
        raise InputError("no base position: none given (--base-position), none in the base stream (RTCM 1005/1006) "
                         "or its RINEX header, and no broadcast ephemerides to compute one (add a navigation file)")
    iono = groups.get("gnss/iono")
    alpha = np.asarray(iono.attrs["alpha"]) if iono is not None and "alpha" in iono.attrs else None
    beta = np.asarray(iono.attrs["beta"]) if iono is not None and "beta" in iono.attrs else None
    obs_cols, ep_cols = _every_kth_epoch(obs.columns, epochs.columns, SPP_AVERAGE_MAX_EPOCHS)
    res = spp_batch(obs_cols, ep_cols, eph.columns if eph is not None else None, alpha, beta, None,
                    glo.columns if glo is not None else None)
    fix = has_fix(res.columns["status"]) & np.all(np.isfinite(res.r_e), axis=1)
    n = int(fix.sum())
    if n == 0:
        raise InputError(f"no base position: none given (--base-position), none in the base stream or header, and "
                         f"no single-point fix in its {len(epochs)} epochs")
    r = res.r_e[fix]
    mean = r.mean(axis=0)
    lat, lon, _ = ecef_to_geodetic(mean)
    d_l = (r - mean) @ np.asarray(C_e_l(float(lat), float(lon))).T  # ECEF offsets → ENU (eq. 2.18), one per row
    scatter_enu = d_l.std(axis=0) if n > 1 else np.zeros(3)
    if max(scatter_enu[:2]) > SPP_STATIC_SCATTER_M:
        raise InputError(f"no base position: the base's own single-point fixes scatter E/N/U {scatter_enu[0]:.0f}/"
                         f"{scatter_enu[1]:.0f}/{scatter_enu[2]:.0f} m over {n} epochs (more than "
                         f"{SPP_STATIC_SCATTER_M:g} m: not a static station, or bad data); give --base-position")
    scatter_m = float(np.sqrt(np.mean(scatter_enu**2)))
    sigma = math.sqrt(SPP_AVERAGE_FLOOR_M**2 + scatter_m**2)
    info = {"epochs_averaged": n, "epochs": int(len(epochs)), "epochs_tried": int(len(ep_cols["t"])),
            "scatter_enu_m": [float(v) for v in scatter_enu]}
    return mean, sigma, info


def _every_kth_epoch(obs: dict, epochs: dict, max_epochs: int) -> tuple[dict, dict]:
    """At most ``max_epochs`` epochs spread evenly over the span (all when fewer), their rows renumbered."""
    n = len(epochs["t"])
    if n <= max_epochs:
        return obs, epochs
    keep = np.unique(np.linspace(0, n - 1, max_epochs).round().astype(np.int64))
    off, cnt = np.asarray(epochs["offset"])[keep], np.asarray(epochs["count"])[keep]
    new_off = np.concatenate(([0], np.cumsum(cnt)[:-1]))
    rows = np.repeat(off - new_off, cnt) + np.arange(int(cnt.sum()))
    cols = {k: np.asarray(v)[rows] for k, v in obs.items()}
    cols["epoch"] = np.repeat(np.arange(len(keep)), cnt)
    return cols, {"t": np.asarray(epochs["t"])[keep], "offset": new_off, "count": cnt}


def _header_position(epochs: Group) -> np.ndarray | None:
    xyz = epochs.attrs.get("approx_position_xyz_m")
    if xyz is None:
        return None
    r = np.asarray(xyz, dtype=float)
    return r if r.shape == (3,) and np.all(np.isfinite(r)) and np.linalg.norm(r) > 0 else None


def base_position(obs: Group, epochs: Group, station: dict | None, given: tuple[np.ndarray, dict] | None,
                  groups: dict[str, Group]) -> tuple[Group, list[str]]:
    """``/base/position`` from the first source that has one (module docstring), and its warnings.
    ``station``: the RTCM 1005/1006 of the base stream (decode.rtcm's report entry)."""
    warnings: list[str] = []
    if given is not None:
        r_e, attrs = given
        return make_group("base/position", attrs, r_e=r_e[None, :], sigma_m=[0.0]), warnings
    if station is not None:
        r_e = np.asarray(station["r_e"], dtype=float)
        problem = physical_problem(r_e)
        if problem is None:
            warnings.append(f"base position from RTCM {station['message']} in the base stream: the station's own "
                            f"antenna reference point as its operator entered it (a survey good to mm, or an "
                            f"autonomous average metres off; σ taken as {RTCM_SIGMA_M:g} m); give --base-position "
                            f"when it is known")
            attrs = {"source": "rtcm-1005", "message": int(station["message"]),
                     "station_id": int(station["station_id"]), "antenna_height_m": float(station["antenna_height_m"])}
            return make_group("base/position", attrs, r_e=r_e[None, :], sigma_m=[RTCM_SIGMA_M]), warnings
        warnings.append(f"base stream's RTCM {station['message']} station position ignored: {problem}")
    hdr = _header_position(epochs)
    if hdr is not None:
        problem = physical_problem(hdr)
        if problem is None:
            warnings.append(f"base position from the RINEX header's APPROX POSITION XYZ ({hdr[0]:.3f}, {hdr[1]:.3f}, "
                            f"{hdr[2]:.3f}) m: approximate by definition, often metres off (σ taken as "
                            f"{HEADER_SIGMA_M:g} m); give --base-position for carrier-phase work")
            attrs = {"source": "rinex-header", "read_from": str(epochs.attrs.get("source", "RINEX"))}
            return make_group("base/position", attrs, r_e=hdr[None, :], sigma_m=[HEADER_SIGMA_M]), warnings
        warnings.append(f"base RINEX header's APPROX POSITION XYZ ignored: {problem}")
    mean, sigma, info = _spp_average(obs, epochs, groups)
    sc = info["scatter_enu_m"]
    tried = "" if info["epochs_tried"] == info["epochs"] else f" spread over the {info['epochs']}"
    warnings.append(f"base position from the average of its own single-point fixes ({info['epochs_averaged']} of "
                    f"{info['epochs_tried']} epochs{tried}, scatter E/N/U {sc[0]:.1f}/{sc[1]:.1f}/{sc[2]:.1f} m): "
                    f"typically a few metres off (σ taken as {sigma:.1f} m); give --base-position for carrier-phase "
                    f"work")
    return make_group("base/position", {"source": "spp-average", **info}, r_e=mean[None, :], sigma_m=[sigma]), warnings


def decode_base(files: list[Path], given: tuple[np.ndarray, dict] | None, rover: dict[str, Group],
                decode: Callable[[list[Path]], tuple[dict[str, Group], dict, list[str]]]
                ) -> tuple[dict[str, Group], dict, list[str]]:
    """Decode the base files (``decode``: the rover's readers on these files) into the ``/base``
    groups and the ephemerides to merge into the trial's; returns (groups, report, warnings).

    ``rover`` are the rover's decoded groups: its ``/gnss/epochs`` must share an epoch with the base's.
    """
    from insgnss_cli.decode.merge import merge_ephemerides

    names = ", ".join(Path(p).name for p in files)
    parts, report, warnings = decode(files)
    obs, epochs = parts.pop("gnss/obs", None), parts.pop("gnss/epochs", None)
    if obs is None or epochs is None or not len(obs) or not len(epochs):
        raise InputError("no GNSS observations in the base files", names)
    r_ep = rover.get("gnss/epochs")
    if r_ep is None or not len(r_ep):
        raise InputError("--base needs the rover's GNSS observations (none in the rover inputs)")
    t_r, t_b = np.asarray(r_ep["t"]), np.asarray(epochs["t"])
    n_common = common_epochs(t_r, t_b)
    if n_common == 0:
        raise InputError(f"rover and base have no common epoch (within {COMMON_EPOCH_TOL_S:g} s): rover "
                         f"{_span(t_r)}, base {_span(t_b)}", names)
    report["common_epochs"] = n_common
    out = {"base/obs": Group("base/obs", obs.columns, obs.attrs),
           "base/epochs": Group("base/epochs", epochs.columns, epochs.attrs)}
    stations = [rep["station"] for rep in report.get("rtcm", {}).values() if "station" in rep]
    kept = {k: parts.pop(k) for k in ("gnss/ephemeris", "gnss/glonass_ephemeris", "gnss/iono") if k in parts}
    dropped = [f"/{k} ({len(g)} rows)" for k, g in sorted(parts.items()) if len(g)]
    if dropped:
        warnings.append(f"base files' {', '.join(dropped)} not kept (a trial keeps the base's observations, "
                        f"navigation data and position only)")
    merged = {**rover, **{k: g for k, g in kept.items() if k not in rover}}
    for k in ("gnss/ephemeris", "gnss/glonass_ephemeris"):
        if k in kept and k in rover:
            merged[k] = merge_ephemerides(rover[k], kept[k])
    pos, pos_warnings = base_position(obs, epochs, stations[-1] if stations else None, given, merged)
    out["base/position"] = pos
    report["position"] = {"source": pos.attrs["source"], "r_e": [float(v) for v in pos["r_e"][0]],
                          "sigma_m": float(pos["sigma_m"][0])}
    out.update({k: merged[k] for k in kept})
    return out, report, warnings + pos_warnings
