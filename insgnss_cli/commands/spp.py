"""``insgnss spp``: GNSS-only single-point solution of a trial, written into it (or a copy)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from insgnss_cli.decode import EPHEMERIS_INPUTS, RAW_OBSERVATION_INPUTS
from insgnss_cli.errors import InputError
from insgnss_cli.gnss.spp import SppConfig, SppResult, spp_batch
from insgnss_cli.schema import SYSTEM_NAMES, make_group
from insgnss_cli.store import Trial, replace_group


def run_spp(trial: Trial, config: SppConfig | None = None) -> SppResult:
    """SPP + Doppler velocity for every epoch of the trial's /gnss/obs."""
    for name in ("gnss/obs", "gnss/epochs"):
        if name not in trial:
            raise InputError(f"trial has no /{name}: SPP needs raw observations ({RAW_OBSERVATION_INPUTS}) and "
                             f"broadcast ephemerides ({EPHEMERIS_INPUTS})", str(trial.path))
    if "gnss/ephemeris" not in trial and "gnss/glonass_ephemeris" not in trial:
        raise InputError("trial has no /gnss/ephemeris (nor /gnss/glonass_ephemeris): SPP needs broadcast "
                         f"ephemerides ({EPHEMERIS_INPUTS})", str(trial.path))
    iono = trial.groups.get("gnss/iono")
    alpha = np.asarray(iono.attrs["alpha"]) if iono is not None else None
    beta = np.asarray(iono.attrs["beta"]) if iono is not None else None
    eph = trial["gnss/ephemeris"].columns if "gnss/ephemeris" in trial else None
    glo = trial["gnss/glonass_ephemeris"].columns if "gnss/glonass_ephemeris" in trial else None
    return spp_batch(trial["gnss/obs"].columns, trial["gnss/epochs"].columns, eph, alpha, beta, config, glo)


def spp_settings(config: SppConfig | None) -> dict:
    """The settings an SPP ran with, as stored in /gnss/spp's ``settings`` attribute (JSON) and
    compared by ``process`` with its config (gnss.elevation_mask_deg, sigma_zenith_m,
    doppler_sigma_m_s, cn0_weighting, systems, signals): ``systems`` None = every system with
    observations and an ephemeris, ``signals`` None = the default signal of each system."""
    c = config or SppConfig()
    signals = None if not c.signals else {
        SYSTEM_NAMES.get(k, str(k)): v.decode() for k, v in sorted(c.signals.items())}
    return {"mask_deg": round(float(np.degrees(c.elevation_mask_rad)), 9), "sigma_zenith_m": float(c.sigma_zenith_m),
            "doppler_sigma_m_s": float(c.sigma_doppler_zenith_m_s), "cn0_weighting": bool(c.cn0_weighting),
            "systems": None if c.systems is None else [SYSTEM_NAMES.get(x, str(x)) for x in c.systems],
            "signals": signals}


def write_spp(trial_path: Path, result: SppResult, out: Path | None = None, iono_default: bool = False,
              config: SppConfig | None = None) -> Path:
    """Add /gnss/spp to the trial (replacing an older one), atomically; or to a copy at ``out``.
    The group's ``settings`` attribute (JSON, :func:`spp_settings` of ``config``) lets ``process``
    tell whether the stored solution was made with its settings."""
    import json

    dest = Path(out) if out is not None else Path(trial_path)
    group = make_group("gnss/spp", {"status_names": {str(k): v for k, v in result.status_names.items()},
                                    "klobuchar": "default parameters" if iono_default else "IONUTC",
                                    "reference_system": SYSTEM_NAMES.get(result.reference_system, "?"),
                                    "isb_systems": "GLONASS,GALILEO,BEIDOU,QZSS",
                                    "settings": json.dumps(spp_settings(config), sort_keys=True)},
                       **result.columns)
    return replace_group(trial_path, dest, group)
