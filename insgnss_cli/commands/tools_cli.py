"""Commands on trials and runs: allan, calibrate, export (registered in commands/cli.py)."""

from __future__ import annotations

from pathlib import Path

import typer

from insgnss_cli.commands.app import console, err_console, load_config
from insgnss_cli.errors import InputError


def allan(
    trial: Path = typer.Argument(..., help="Trial file (HDF5) with /imu."),
    output: Path = typer.Option(
        ..., "-o", "--output", help="Output folder (replaced when it exists): allan.json, allan.png, imu.yaml."
    ),
    start: float | None = typer.Option(
        None, "--start",
        help="Start of the static span, s after the first IMU sample (default: the longest still span).",
    ),
    end: float | None = typer.Option(None, "--end", help="End of the static span, s after the first IMU sample."),
) -> None:
    """Allan deviation of the six IMU axes on a static span: ARW/VRW, bias instability, RRW, an imu: block."""
    from insgnss_cli.calibrate.allan_run import run_allan

    out = run_allan(trial, start, end, output)
    g, a, sp = out["gyro"], out["accel"], out["span"]
    console.print(f"wrote {output}: static span {sp['start_s']:.1f}–{sp['end_s']:.1f} s "
                  f"({'detected' if sp['detected'] else 'given'}), {out['sample_rate_hz']:g} Hz, "
                  f"τ {out['tau_range_s'][0]:g}–{out['tau_range_s'][1]:g} s", highlight=False)
    console.print(f"  gyro  x/y/z: ARW {g['arw_deg_rt_h']} deg/√h, bias instability {g['bias_instability_deg_h']} "
                  f"deg/h, RRW {g['rrw_deg_h_rt_h']} deg/h/√h", highlight=False)
    console.print(f"  accel x/y/z: VRW {a['vrw_m_s_rt_h']} m/s/√h, bias instability {a['bias_instability_mg']} mg, "
                  f"RRW {a['rrw_m_s2_rt_s']} m/s²/√s", highlight=False)
    console.print(out["imu_yaml"], highlight=False, markup=False, end="")


def calibrate(
    config: Path = typer.Argument(..., help="Processing config (YAML) whose trial is calibrated."),
    set_: list[str] = typer.Option(None, "--set", help="Override a config key (value parsed as YAML). Repeatable."),
) -> None:
    """Estimate IMU time offset, GNSS velocity latency, IMU mounting, lever arm and IMU noise from the
    data: calibration.json and calibrated.yaml in output.dir (docs/calibration.md)."""
    cfg, data = load_config(config, set_)
    from insgnss_cli.calibrate.run import run_calibration
    from insgnss_cli.calibrate.summary import summary_lines
    from insgnss_cli.paths import check_output_dir

    check_output_dir(cfg.output.dir)
    res = run_calibration(cfg, data, progress=lambda m: err_console.print(f"calibrate: {m}", highlight=False))
    for line in summary_lines(res):
        console.print(line, highlight=False, soft_wrap=True, markup=False)
    for w in res["warnings"]:
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    console.print(f"wrote {cfg.output.dir}: calibration.json, calibrated.yaml", highlight=False)


def export(
    source: Path = typer.Argument(..., help="A process run folder or its solution.h5, or a trial .h5 (for rinex)."),
    format_: str = typer.Option(
        None, "--format", help="kml | geojson | pos | csv for a solution (default: from -o's suffix); rinex for a "
        "trial (the default for one): RINEX 3.04 rover.obs, base.obs and nav.rnx in the -o folder."),
    solution: str = typer.Option(
        None, "--solution", help="forward | smoothed (default: smoothed when the run has it)."),
    output: Path = typer.Option(..., "-o", "--output", help="Output file (a folder for --format rinex)."),
) -> None:
    """Export a run's solution as KML, GeoJSON, RTKLIB .pos or CSV, or a trial's observations and navigation as
    RINEX 3.04 (docs/export-formats.md)."""
    from insgnss_cli.commands.export import export_solution, format_from_suffix
    from insgnss_cli.encode.track import source_kind

    kind = source_kind(source)
    fmt = (format_ or ("rinex" if kind == "trial" else format_from_suffix(output))).lower()
    if kind != "other" and (fmt == "rinex") != (kind == "trial"):  # "other": the reader says what is wrong
        raise InputError(f"--format {fmt} does not apply to a {kind}: --format rinex exports a trial (TRIAL.h5 of "
                         f"insgnss convert), kml, geojson, pos and csv a run's solution", str(source))
    if fmt == "rinex":
        if solution is not None:
            raise InputError("--solution applies to a run's solution, not to a trial's RINEX export")
        from insgnss_cli.commands.export_rinex import export_trial_rinex

        r = export_trial_rinex(source, output)
        for w in r["warnings"]:
            err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
        parts = [f"{name} ({st['epochs']} epochs, {st['rows']} rows)" if "epochs" in st else
                 f"{name} ({sum(st['records'].values())} ephemerides)" for name, st in r["files"].items()]
        console.print(f"wrote {output}: RINEX 3.04 " + ", ".join(parts), highlight=False, soft_wrap=True)
        return
    s = export_solution(source, fmt, solution, output)
    console.print(f"wrote {s['out']}: {s['format']}, {s['solution']} solution, {s['rows_written']} of {s['rows']} "
                  f"epochs over {s['span_s']:.1f} s ({s['bytes'] / 1e6:.1f} MB)", highlight=False)


