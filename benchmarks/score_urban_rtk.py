"""Score runs of configs/urban-rtk.yaml (carrier phase inside the filter) against the simulated truth,
with the issue-24 figures beside the GNSS-only RTK engine on the same trial.

    python benchmarks/score_urban_rtk.py out/urban-rtk [out/urban-rtk-ukf ...] --trial build/urban-rtk
        [--rtk build/urban-rtk/rtk.h5] [--json scores.json]

``--trial`` is the folder ``insgnss simulate configs/scenarios/urban-rtk-drive.yaml`` wrote (trial.h5,
truth.h5, scenario.yaml: its outages). ``--rtk`` is a trial with /gnss/rtk (``insgnss rtk TRIAL -o
FILE``); without it the engine runs here with the run's own ``rtk:`` settings. Per run, over the
rover's GNSS epochs (the forward filter's row at or after each epoch; tests/carrier_trials.py):

* fixed / float / no-carrier fractions (of every rover epoch, outages included) and the same for
  ``insgnss rtk``;
* horizontal RMS over the fixed epochs (and over every epoch) of the solution (the IMU point) and of its
  antenna point r + C_b_e l; wrong fixes: fixed epochs whose antenna point is > 5 cm (3D) from the true
  antenna (the IMU point's count beside: it adds the attitude error × the lever arm);
* re-fix after each outage: the epochs after it up to the first fixed one (1 = fixed at the first
  epoch back, as report.json carrier.refix_epochs counts), their median (an outage never re-fixed
  before the next counts as infinite, where report.json leaves it out), and the GNSS-only figures;
* position NEES (3 dof, the solution's 3×3 block) inside its two-sided 95 % χ² interval: fraction
  of the fixed epochs;
* smoothed horizontal RMS over the same fixed epochs and over every epoch.

Targets (issue 24): horizontal RMS ≤ 2 cm, no wrong fix, fixed fraction ≥ GNSS-only + 10 points,
median re-fix ≤ 2 epochs, NEES ≥ 90 %, smoothed ≤ 1 cm. Exit status 1 when a run misses one.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import h5py
import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from insgnss_cli.commands.rtk import rtk_config  # noqa: E402
from insgnss_cli.evaluate.metrics import nees_consistency  # noqa: E402
from insgnss_cli.nav import earth  # noqa: E402
from insgnss_cli.pipeline.rtk import run_trial  # noqa: E402
from insgnss_cli.store import Trial  # noqa: E402
from tests.carrier_trials import (  # noqa: E402
    CARRIER_FIXED,
    CARRIER_FLOAT,
    antenna_truth_e,
    epoch_scores,
    refix_epochs,
    solution_columns,
    truth_reference,
)

WRONG_FIX_M = 0.05


def _rms(x: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else None


def _fractions(status: np.ndarray) -> dict:
    n = len(status)
    return {"epochs": n, "fixed": int((status == CARRIER_FIXED).sum()),
            "fixed_fraction": float(np.mean(status == CARRIER_FIXED)),
            "float_fraction": float(np.mean(status == CARRIER_FLOAT)),
            "none_fraction": float(np.mean((status != CARRIER_FIXED) & (status != CARRIER_FLOAT)))}


def _median(values: list[int | None]) -> float | None:
    """Median re-fix; an outage never re-fixed counts as infinitely long."""
    v = [np.inf if x is None else x for x in values]
    return float(np.median(v)) if v else None


def gnss_only(trial: Path, truth: Path, windows: list[tuple[float, float]], lever: list[float], rtk_trial: Path | None,
              rtk_settings: dict) -> dict:
    """The RTK engine alone on the same trial: /gnss/rtk of ``rtk_trial``, else computed here."""
    if rtk_trial is not None:
        g = Trial(rtk_trial)["gnss/rtk"].columns
        t, status = np.asarray(g["t"]), np.asarray(g["status"])
        r_e = earth.geodetic_to_ecef(np.asarray(g["lat"]), np.asarray(g["lon"]), np.asarray(g["h"]))
        source = f"{rtk_trial} /gnss/rtk"
    else:
        sets = [f"rtk.{k}={json.dumps(v)}" for k, v in rtk_settings.items()]
        res = run_trial(Trial(trial), rtk_config(sets), "kinematic")
        t, status, r_e = np.asarray(res.columns["t"]), np.asarray(res.columns["status"]), res.r_e
        source = "insgnss rtk (computed here, the run's rtk: settings)"
    status = np.where(status == CARRIER_FIXED, CARRIER_FIXED, np.where(status == CARRIER_FLOAT, CARRIER_FLOAT, 0))
    fixed = status == CARRIER_FIXED
    err = r_e - antenna_truth_e(truth, t, lever)
    refix = refix_epochs(t, fixed, windows)
    out = {"source": source, **_fractions(status), "refix_epochs": refix, "refix_median_epochs": _median(refix)}
    lat, lon, _ = earth.ecef_to_geodetic(r_e[fixed]) if fixed.any() else (np.zeros(0), np.zeros(0), None)
    enu = np.einsum("nij,nj->ni", earth.C_e_l(lat, lon), err[fixed]) if fixed.any() else np.zeros((0, 3))
    out["horizontal_rms_fixed_m"] = _rms(np.hypot(enu[:, 0], enu[:, 1]))
    out["wrong_fixes"] = int((np.linalg.norm(err[fixed], axis=1) > WRONG_FIX_M).sum())
    return out


def score_run(run_dir: Path, trial: Path, truth: Path, windows: list[tuple[float, float]], lever: list[float]) -> dict:
    """The filter's figures of one run folder: at the IMU point (the solution) and, for the wrong fixes,
    at the antenna (the fixed point; the IMU point adds its attitude error × the lever arm)."""
    epochs = Trial(trial)["gnss/epochs"]["t"]
    reference = truth_reference(truth)
    forward = solution_columns(run_dir, "forward")
    fwd = epoch_scores(forward, reference, epochs)
    ant = epoch_scores(forward, truth_reference(truth, lever), epochs, lever)
    fixed = fwd.status == CARRIER_FIXED
    report = json.loads((run_dir / "report.json").read_text())
    out = {"run": str(run_dir), "filter": report["filter"], **_fractions(fwd.status),
           "horizontal_rms_fixed_m": _rms(fwd.horizontal_m[fixed]),
           "horizontal_max_fixed_m": float(np.max(fwd.horizontal_m[fixed])) if fixed.any() else None,
           "antenna_horizontal_rms_fixed_m": _rms(ant.horizontal_m[fixed]),
           "wrong_fixes": int((np.linalg.norm(ant.pos_enu_m[fixed], axis=1) > WRONG_FIX_M).sum()),
           "imu_point_beyond_5cm_fixed": int((np.linalg.norm(fwd.pos_enu_m[fixed], axis=1) > WRONG_FIX_M).sum()),
           "horizontal_rms_m": _rms(fwd.horizontal_m[np.isfinite(fwd.horizontal_m)])}
    refix = refix_epochs(epochs, fixed, windows)
    out.update(refix_epochs=refix, refix_median_epochs=_median(refix))
    nees = nees_consistency(fwd.nees_pos[fixed], 3)
    out.update(nees_position_fraction_fixed=nees.fraction_within, nees_position_mean_fixed=nees.mean)
    with h5py.File(run_dir / "solution.h5", "r") as f:
        smoothed = bool(f.attrs.get("smoothed", False))
    if smoothed:
        sm = epoch_scores(solution_columns(run_dir, "solution"), reference, epochs)
        out["smoothed_horizontal_rms_fixed_m"] = _rms(sm.horizontal_m[fixed])
        out["smoothed_horizontal_rms_m"] = _rms(sm.horizontal_m[np.isfinite(sm.horizontal_m)])
    out["report_carrier"] = report.get("carrier")
    return out


def verdicts(run: dict, gnss: dict) -> dict[str, bool | None]:
    """The issue's targets, each true when met (None: does not apply, a trial without outages)."""
    med = run["refix_median_epochs"] if run["refix_epochs"] else None
    return {"horizontal RMS over fixed <= 2 cm": (run["horizontal_rms_fixed_m"] or np.inf) <= 0.02,
            "no wrong fix (> 5 cm)": run["wrong_fixes"] == 0,
            "fixed fraction >= GNSS-only + 10 points": run["fixed_fraction"] >= gnss["fixed_fraction"] + 0.10,
            "median re-fix <= 2 epochs": None if not run["refix_epochs"] else med is not None and med <= 2,
            "position NEES inside 95 % on >= 90 % of fixed": run["nees_position_fraction_fixed"] >= 0.90,
            "smoothed horizontal RMS <= 1 cm": (run.get("smoothed_horizontal_rms_fixed_m") or np.inf) <= 0.01}


def _fmt(x, unit: str = "", scale: float = 1.0) -> str:
    return "—" if x is None else f"{x * scale:.2f}{unit}" if isinstance(x, float) else str(x)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders of configs/urban-rtk.yaml")
    ap.add_argument("--trial", type=Path, default=ROOT / "build" / "urban-rtk", help="the simulate output folder")
    ap.add_argument("--rtk", type=Path, default=None, help="a trial with /gnss/rtk (insgnss rtk -o)")
    ap.add_argument("--json", type=Path, default=None, help="write the scores here")
    args = ap.parse_args(argv)
    trial, truth = args.trial / "trial.h5", args.trial / "truth.h5"
    sc = yaml.safe_load((args.trial / "scenario.yaml").read_text())
    t0 = float(Trial(trial)["imu"]["t"][0])
    windows = [(t0 + a, t0 + b) for a, b in sc["gnss"]["outages"]]
    with h5py.File(args.runs[0] / "solution.h5", "r") as f:
        rtk_settings = (yaml.safe_load(f.attrs["config"]) or {}).get("rtk") or {}
    gnss = gnss_only(trial, truth, windows, sc["gnss"]["lever_arm_m"], args.rtk, rtk_settings)
    print(f"GNSS only ({gnss['source']}): fixed {gnss['fixed']} of {gnss['epochs']} epochs "
          f"({100 * gnss['fixed_fraction']:.1f} %), horizontal RMS over fixed "
          f"{_fmt(gnss['horizontal_rms_fixed_m'], ' cm', 100)}, wrong fixes {gnss['wrong_fixes']}, "
          f"re-fix after the outages {gnss['refix_epochs']} epochs (median {_fmt(gnss['refix_median_epochs'])})")
    scores, failed = {"gnss_only": gnss, "runs": []}, 0
    for run_dir in args.runs:
        r = score_run(run_dir, trial, truth, windows, sc["gnss"]["lever_arm_m"])
        r["targets"] = verdicts(r, gnss)
        scores["runs"].append(r)
        f = r["filter"]
        print(f"{f['kind'].upper()} {f['coupling'].upper()} {f['states']} ({run_dir}): fixed {r['fixed']} of "
              f"{r['epochs']} ({100 * r['fixed_fraction']:.1f} %, float {100 * r['float_fraction']:.1f} %), "
              f"horizontal RMS over fixed {_fmt(r['horizontal_rms_fixed_m'], ' cm', 100)} (max "
              f"{_fmt(r['horizontal_max_fixed_m'], ' cm', 100)}; every epoch "
              f"{_fmt(r['horizontal_rms_m'], ' cm', 100)}), "
              f"antenna {_fmt(r['antenna_horizontal_rms_fixed_m'], ' cm', 100)}, wrong fixes (antenna > 5 cm) "
              f"{r['wrong_fixes']} (IMU point > 5 cm: {r['imu_point_beyond_5cm_fixed']}), re-fix "
              f"{r['refix_epochs']} epochs (median {_fmt(r['refix_median_epochs'])}), position NEES inside 95 % on "
              f"{100 * r['nees_position_fraction_fixed']:.1f} % of fixed (mean {r['nees_position_mean_fixed']:.2f}), "
              f"smoothed horizontal RMS over fixed {_fmt(r.get('smoothed_horizontal_rms_fixed_m'), ' cm', 100)} / "
              f"all epochs {_fmt(r.get('smoothed_horizontal_rms_m'), ' cm', 100)}")
        for name, ok in r["targets"].items():
            print(f"  {'n/a ' if ok is None else 'met ' if ok else 'MISS'} {name}")
            failed += ok is False
    if args.json:
        args.json.write_text(json.dumps(scores, indent=1, default=float))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
