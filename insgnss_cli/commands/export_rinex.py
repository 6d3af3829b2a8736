"""``insgnss export TRIAL.h5 --format rinex -o DIR``: a trial's observations and navigation as RINEX 3.04.

Files written into DIR (docs/export-formats.md), each only when the trial has its data:

* ``rover.obs`` — ``/gnss/obs`` by ``/gnss/epochs``;
* ``base.obs`` — ``/base/obs`` by ``/base/epochs``, APPROX POSITION XYZ = ``/base/position``;
* ``nav.rnx`` — ``/gnss/ephemeris`` + ``/gnss/glonass_ephemeris`` + the Klobuchar ``/gnss/iono``.

The writers are :mod:`insgnss_cli.encode.rinex` (the simulator's): values at RINEX resolution
(F14.3: 1 mm, 1e-3 cycle, 1e-3 Hz, 1e-3 dB-Hz; D19.12 navigation), phase = −``adr``, LLI from
``phase_lock`` / ``parity_known``. What RINEX cannot carry (``psr_std``, ``adr_std``, ``locktime``,
NovAtel status bits) is not written; rows of systems RINEX has no letter for, and values a field
cannot hold, are counted in the summary (the command prints a ``warning:``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from insgnss_cli.errors import InputError
from insgnss_cli.store import Trial

OBS_FILES = {"gnss": "rover.obs", "base": "base.obs"}
NAV_FILE = "nav.rnx"


def _check_dir(out: Path, source: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a directory (--format rinex writes rover.obs, base.obs, nav.rnx into "
                         "a folder)", str(out))
    if out.suffix.lower() == ".h5":
        raise InputError("output must be a folder, not an .h5 file (--format rinex writes text files)", str(out))
    if out.resolve() == source.resolve().parent and any((out / n).resolve() == source.resolve()
                                                        for n in (*OBS_FILES.values(), NAV_FILE)):
        raise InputError("output would overwrite the source trial", str(out))


def _header(trial: Trial, rx: str) -> dict:
    ep = trial[f"{rx}/epochs"]
    name = trial.path.name
    header: dict = {"program": "insgnss export", "marker_name": "BASE" if rx == "base" else "ROVER",
                    "receiver_type": "", "antenna_type": "",
                    "comments": [f"insgnss export --format rinex of {name} (/{rx}/obs, source "
                                 f"{ep.attrs.get('source') or trial[f'{rx}/obs'].attrs.get('source') or 'unknown'})"]}
    if rx == "base" and "base/position" in trial:
        pos = trial["base/position"]
        header["approx_position_xyz_m"] = tuple(float(v) for v in pos["r_e"][0])
        header["comments"].append(f"APPROX POSITION XYZ: /base/position, source {pos.attrs.get('source', '?')}, "
                                  f"sigma {float(pos['sigma_m'][0]):g} m")
    elif "approx_position_xyz_m" in ep.attrs:
        header["approx_position_xyz_m"] = tuple(float(v) for v in ep.attrs["approx_position_xyz_m"])
    if "interval_s" in ep.attrs:
        header["interval_s"] = float(ep.attrs["interval_s"])
    return header


def export_trial_rinex(source: Path, out: Path) -> dict:
    """Write the trial's rover/base observations and navigation as RINEX 3.04 files into folder ``out``.

    Returns {file name: counts} (epochs, rows, rows_not_written, overflow_fields / records per system)
    and ``warnings``."""
    from insgnss_cli.encode.rinex import write_rinex_nav, write_rinex_obs

    source, out = Path(source), Path(out)
    trial = Trial(source)
    _check_dir(out, source)
    jobs = [rx for rx in OBS_FILES if f"{rx}/obs" in trial and f"{rx}/epochs" in trial and len(trial[f"{rx}/epochs"])]
    has_nav = any(g in trial and len(trial[g]) for g in ("gnss/ephemeris", "gnss/glonass_ephemeris"))
    if not jobs and not has_nav:
        raise InputError("the trial has no GNSS observations (/gnss/obs, /base/obs) nor broadcast ephemerides to "
                         "write as RINEX", str(source))
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"files": {}, "warnings": []}
    for rx in jobs:
        obs = trial[f"{rx}/obs"]
        cols = {k: obs[k] for k in ("system", "prn", "signal", "psr", "adr", "doppler", "cn0", "phase_lock",
                                    "parity_known", "glo_freq")}  # fmt: skip
        stats = write_rinex_obs(out / OBS_FILES[rx], cols, trial[f"{rx}/epochs"].columns, _header(trial, rx))
        summary["files"][OBS_FILES[rx]] = stats
        if stats["rows_not_written"]:
            sys_codes = np.unique(np.asarray(obs["system"]))
            summary["warnings"].append(f"{OBS_FILES[rx]}: {stats['rows_not_written']} of {len(obs)} /{rx}/obs rows not "
                                       f"written (a system or satellite number RINEX 3.04 has no code for; systems "
                                       f"present {sys_codes.tolist()})")
        if stats["overflow_fields"]:
            summary["warnings"].append(f"{OBS_FILES[rx]}: {stats['overflow_fields']} values beyond F14.3 (±1e10) left "
                                       f"blank")
    if has_nav:
        eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
        glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
        iono = trial.groups.get("gnss/iono")
        iono = iono if iono is not None and {"alpha", "beta"} <= set(iono.attrs) else None
        stats = write_rinex_nav(out / NAV_FILE, eph, glo, iono, program="insgnss export",
                                comments=[f"insgnss export --format rinex of {source.name}"])
        summary["files"][NAV_FILE] = stats
        written = sum(stats["records"].values())
        n_in = (len(eph["prn"]) if eph is not None else 0) + (len(glo["prn"]) if glo is not None else 0)
        if written < n_in:
            summary["warnings"].append(f"{NAV_FILE}: {n_in - written} of {n_in} ephemeris rows not written (SBAS/NavIC "
                                       f"or unknown systems)")
    return summary
