"""Commands that bring data in: convert, info, spp, simulate (registered in commands/cli.py)."""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.table import Table

from insgnss_cli.commands.app import console, err_console


def convert(
    novatel_logs: list[Path] = typer.Argument(
        None, help="Receiver logs, recognised by content: NovAtel OEM4/6/7 (binary or ASCII), RINEX 2/3 obs/nav "
        "(plain, gzip, Hatanaka), u-blox UBX, RTCM 3; several files make one trial."
    ),
    output: Path = typer.Option(..., "-o", "--output", help="Trial file to write (HDF5)."),
    adis: Path | None = typer.Option(None, "--adis", help="ADIS16488 raw frame file (docs/adis16488-frames.md)."),
    imu_text: Path | None = typer.Option(None, "--imu-text", help="IMU text file (needs --imu-format). An "
                                         "rtklibexplorer raw CSV needs its RTKLIB time tag FILE.csv.tag beside it."),
    imu_format: str | None = typer.Option(None, "--imu-format", help="kf-gins (7 columns, space- or comma-"
                                          "separated) | rtklibexplorer (raw CSV + .tag, or the converted _sf.csv)"),
    gnss_text: Path | None = typer.Option(None, "--gnss-text", help="GNSS solution text file."),
    gnss_format: str | None = typer.Option(None, "--gnss-format", help="kf-gins | rtklib-pos"),
    reference: Path | None = typer.Option(None, "--reference", help="Reference trajectory file."),
    reference_format: str | None = typer.Option(None, "--reference-format", help="kf-gins-nav | rtklib-pos"),
    gps_week: int | None = typer.Option(
        None, "--gps-week", help="GPS week for text files that carry seconds of week only."
    ),
    imu_type: str | None = typer.Option(
        None, "--imu-type", help="NovAtel IMU type for RAWIMU/RAWIMUS logs (which do not carry it), e.g. ADIS16488."
    ),
    base: list[Path] = typer.Option(
        None, "--base", help="A base station's file (RTK/PPK), any format the rover's may be (RINEX obs/nav, UBX, "
        "NovAtel, RTCM 3): its observations go to /base/obs, its ephemerides join the trial's. Repeat for several."
    ),
    base_position: str | None = typer.Option(
        None, "--base-position", help="Base antenna position X,Y,Z (ECEF m). Default: RTCM 1005/1006 of the base "
        "stream, else its RINEX header's APPROX POSITION XYZ, else the average of its own SPP (with a warning)."
    ),
    base_position_llh: str | None = typer.Option(
        None, "--base-position-llh", help="Base antenna position LAT_DEG,LON_DEG,H_M (WGS84, ellipsoidal height)."
    ),
) -> None:
    """Decode logs into an HDF5 trial (docs/conventions.md). Unusable parts are counted, never merged."""
    from insgnss_cli.convert import Sources
    from insgnss_cli.convert import convert as run_convert

    src = Sources(
        novatel=list(novatel_logs or []), adis=adis, imu_text=imu_text, imu_format=imu_format,
        gnss_text=gnss_text, gnss_format=gnss_format, reference_file=reference,
        reference_format=reference_format, gps_week=gps_week, imu_type=imu_type, base=list(base or []),
        base_position=base_position, base_position_llh=base_position_llh,
    )
    from insgnss_cli.paths import check_output_file

    check_output_file(output, src.files())
    from insgnss_cli.progress import bytes_progress

    with bytes_progress(sum(p.stat().st_size for p in src.files() if p.is_file()), err_console) as advance:
        res = run_convert(src, output, advance)
    for w in res.warnings:
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    counts = ", ".join(f"/{k} {len(v)}" for k, v in sorted(res.groups.items()) if len(v))
    console.print(f"wrote {output}: {counts}", highlight=False, soft_wrap=True)


def info(
    trial: Path = typer.Argument(..., help="Trial file (HDF5) written by `insgnss convert`."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Time span, rates, message counts, gaps, satellites per epoch and reference coverage of a trial."""
    from insgnss_cli.commands.info import trial_summary
    from insgnss_cli.store import Trial

    summary = trial_summary(Trial(trial))
    if as_json:
        typer.echo(json.dumps(summary, indent=2, sort_keys=True, default=str))
        return
    _print_summary(summary)


def spp(
    trial: Path = typer.Argument(..., help="Trial file (HDF5) with /gnss/obs and /gnss/ephemeris."),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Write a copy of the trial with /gnss/spp here instead of updating TRIAL."
    ),
    mask_deg: float = typer.Option(10.0, "--mask-deg", help="Elevation mask (degrees)."),
    sigma_zenith_m: float = typer.Option(6.0, "--sigma-zenith-m", help="Zenith pseudorange σ (σ = σ_z / sin el)."),
    cn0_weighting: bool = typer.Option(False, "--cn0-weighting", help="Scale variances by C/N0 as well."),
) -> None:
    """GNSS-only single-point position, velocity and clock per epoch (weighted LSQ with FDE)."""
    import math

    import numpy as np

    from insgnss_cli.commands.spp import run_spp, write_spp
    from insgnss_cli.gnss.spp import STATUS_NAMES, SppConfig, has_fix
    from insgnss_cli.paths import check_output_file
    from insgnss_cli.store import Trial

    check_output_file(output if output is not None else trial, [trial] if output is not None else [])
    t = Trial(trial)
    cfg = SppConfig(elevation_mask_rad=math.radians(mask_deg), sigma_zenith_m=sigma_zenith_m,
                    cn0_weighting=cn0_weighting)
    res = run_spp(t, cfg)
    dest = write_spp(trial, res, output, iono_default="gnss/iono" not in t, config=cfg)
    st = res.columns["status"]
    fixes = int(has_fix(st).sum())
    console.print(f"wrote /gnss/spp to {dest}: {fixes} of {len(st)} epochs with a fix", highlight=False)
    for code, n in zip(*np.unique(st, return_counts=True), strict=True):
        console.print(f"  {n:6d}  {STATUS_NAMES[int(code)]}", highlight=False)


def simulate(
    scenario: Path = typer.Argument(..., help="Scenario YAML (motion script or imported path, IMU, GNSS, blockage)."),
    output: Path = typer.Option(..., "-o", "--output", help="Output folder (replaced when it exists)."),
) -> None:
    """Simulate a drive with known truth: NovAtel logs, ADIS16488 frames, truth.h5 and trial.h5."""
    from insgnss_cli.paths import check_output_dir
    from insgnss_cli.simulate.run import run_scenario
    from insgnss_cli.simulate.scenario import Scenario
    from insgnss_cli.yamlio import load_model

    check_output_dir(output)
    sc = load_model(Scenario, scenario)
    summary = run_scenario(sc, output, scenario.resolve().parent)
    console.print(
        f"wrote {output}: {summary['duration_s']:.0f} s, {summary['imu_samples']} IMU samples, "
        f"{summary['gnss_epochs']} GNSS epochs ({summary['sats_min']}–{summary['sats_max']} satellites), "
        f"{summary['spp_fixes']} SPP fixes",
        highlight=False,
    )
    if "base" in summary:
        b = summary["base"]
        console.print(f"base station: {b['epochs']} epochs, {b['baseline_km']:.2f} km from the start; slips injected: "
                      f"rover {summary['slips']['rover']}, base {summary['slips']['base']}", highlight=False)
    for w in summary.get("warnings", []):
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)




def _print_summary(s: dict) -> None:
    console.print(f"[bold]{s['file']}[/bold]  ({s['created_by']}, schema {s['schema_version']})")
    t = Table(title="groups", show_lines=False)
    for col in ("group", "rows", "start week/sow", "duration s", "rate Hz", "dt min/max s", "gaps", "source"):
        t.add_column(col)
    for name, g in s["groups"].items():
        span = f"{g['start_week']}/{g['start_sow']:.3f}" if "start_week" in g else ""
        dur = f"{g['duration_s']:.3f}" if "duration_s" in g else ""
        rate = f"{g['rate_hz']:.2f}" if "rate_hz" in g else ""
        dts = f"{g['dt_min_s']:.4f}/{g['dt_max_s']:.4f}" if "dt_min_s" in g else ""
        t.add_row(name, str(g.get("n", "")), span, dur, rate, dts, str(g.get("gaps", "")), str(g.get("source") or ""))
    console.print(t)
    obs = s["groups"].get("gnss/obs")
    if obs and obs.get("satellites_per_epoch"):
        spe = obs["satellites_per_epoch"]
        console.print(
            f"satellites per epoch: min {spe['min']}, median {spe['median']:g}, max {spe['max']}; "
            f"systems {', '.join(obs['systems'])}; signals {', '.join(obs['signals'])}"
        )
        per = obs.get("satellites_per_epoch_by_system", {})
        if len(per) > 1:
            console.print("  median satellites per epoch by system: " + ", ".join(f"{k} {v:g}" for k, v in per.items()))
    spp = s["groups"].get("gnss/spp", {})
    if spp.get("satellites_used_median"):
        console.print("SPP satellites used (median over fixes): "
                      + ", ".join(f"{k} {v:g}" for k, v in spp["satellites_used_median"].items()), highlight=False)
    base = s.get("base")
    if base:
        if base.get("n"):
            console.print(f"base: {base['n']} epochs from week/sow {base['start_week']}/{base['start_sow']:.3f} over "
                          f"{base['duration_s']:.1f} s ({base.get('common_epochs_with_rover', 0)} in common with the "
                          f"rover); systems {', '.join(base['systems'])}; signals {', '.join(base['signals'])}; median "
                          f"{base['satellites_per_epoch_median']:g} satellites per epoch", highlight=False)
        p = base.get("position")
        if p:
            x, y, z = p["r_e"]
            console.print(f"base position: ECEF ({x:.3f}, {y:.3f}, {z:.3f}) m = {p['lat_deg']:.8f}°, "
                          f"{p['lon_deg']:.8f}°, {p['h_m']:.3f} m; σ {p['sigma_m']:g} m; source {p['source']}",
                          highlight=False)
    if s.get("reference_coverage"):
        console.print(f"reference covers {100 * s['reference_coverage']['fraction_of_imu_span']:.1f}% of the IMU span")
    nov = s["decode_report"].get("novatel")
    if nov:
        m = Table(title="NovAtel messages")
        for col in ("message", "decoded", "skipped", "why"):
            m.add_column(col)
        for name, c in nov["messages"].items():
            why = ", ".join(f"{k} ({v})" for k, v in c["skip_reasons"].items())
            m.add_row(name, str(c["decoded"]), str(c["skipped"]), why)
        for mid, n in nov["unknown_message_ids"].items():
            m.add_row(f"id {mid} (no definition)", "0", str(n), "unknown message")
        console.print(m)
        console.print(
            f"rejected frames (CRC/cut): {nov['rejected_frames']}, undecodable bytes: {nov['unknown_bytes']}"
        )
        for a in nov["anomalies"]:
            console.print(f"[yellow]{a}[/yellow]")


