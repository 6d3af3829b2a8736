"""Thin Typer commands (docs/conventions.md). Work happens in the modules they call.

Every user-caused error (:class:`InputError`) ends as one line on stderr and exit status 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from insgnss_cli import __version__
from insgnss_cli.errors import InputError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="GNSS/INS post-processing: decode NovAtel and ADIS16488 logs, run EKF/UKF LC/TC filters, report RMS.",
    pretty_exceptions_enable=False,
)
console = Console(width=None if sys.stdout.isatty() else 140)
err_console = Console(stderr=True)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"insgnss {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """insgnss command line."""


@app.command()
def convert(
    novatel_logs: list[Path] = typer.Argument(
        None, help="Receiver logs, recognised by content: NovAtel OEM4/6/7 (binary or ASCII), RINEX 2/3 obs/nav "
        "(plain, gzip, Hatanaka), u-blox UBX; several files make one trial."
    ),
    output: Path = typer.Option(..., "-o", "--output", help="Trial file to write (HDF5)."),
    adis: Path | None = typer.Option(None, "--adis", help="ADIS16488 raw frame file (docs/adis16488-frames.md)."),
    imu_text: Path | None = typer.Option(None, "--imu-text", help="IMU text file."),
    imu_format: str | None = typer.Option(None, "--imu-format", help="kf-gins | rtklibexplorer"),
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
) -> None:
    """Decode logs into an HDF5 trial (docs/conventions.md). Unusable parts are counted, never merged."""
    from insgnss_cli.convert import Sources
    from insgnss_cli.convert import convert as run_convert

    src = Sources(
        novatel=list(novatel_logs or []), adis=adis, imu_text=imu_text, imu_format=imu_format,
        gnss_text=gnss_text, gnss_format=gnss_format, reference_file=reference,
        reference_format=reference_format, gps_week=gps_week, imu_type=imu_type,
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


@app.command()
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


@app.command()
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


@app.command()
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


def load_config(config: Path, overrides: list[str] | None = None):
    """:func:`insgnss_cli.config.load_config`, imported when a command needs it (start-up time)."""
    from insgnss_cli.config import load_config as load

    return load(config, overrides)


@app.command()
def process(
    config: Path = typer.Argument(None, help="Processing config (YAML); see configs/."),
    set_: list[str] = typer.Option(
        None, "--set", help="Override a config key: --set filter.states=27 (value parsed as YAML). Repeatable."
    ),
    print_schema: bool = typer.Option(False, "--print-schema", help="Print the config's JSON Schema and exit."),
    print_report_schema: bool = typer.Option(
        False, "--print-report-schema", help="Print the JSON Schema of report.json (order and unit of every "
        "vector) and exit."),
    print_config_doc: bool = typer.Option(
        False, "--print-config-doc", help="Print the config reference (docs/config.md) and exit."),
) -> None:
    """Run one filter on a trial: solution.h5, report.json, report.md and plots/ in output.dir."""
    import yaml

    from insgnss_cli.config import Config

    if print_schema:
        typer.echo(json.dumps(Config.model_json_schema(), indent=2))
        return
    if print_report_schema:
        from insgnss_cli.evaluate.report_schema import report_schema

        typer.echo(json.dumps(report_schema(), indent=2, ensure_ascii=False))
        return
    if print_config_doc:
        from insgnss_cli.configdoc import config_markdown

        typer.echo(config_markdown(), nl=False)
        return
    if config is None:
        raise InputError("give a CONFIG.yaml (or --print-schema)")
    cfg, data = load_config(config, set_)
    from insgnss_cli.paths import check_output_dir

    check_output_dir(cfg.output.dir)
    from insgnss_cli.evaluate.report import rich_table, smoothed_view
    from insgnss_cli.pipeline import run
    from insgnss_cli.progress import announce_compilation, process_progress

    announce_compilation()
    with process_progress(err_console) as progress:
        res = run(cfg, yaml.safe_dump(data, sort_keys=False), progress)
    smoothed = smoothed_view(res.report)
    console.print(rich_table(res.report, "forward" if smoothed else ""))
    if smoothed is not None:
        console.print(rich_table(smoothed, "smoothed"))
    t = res.report["timing"]
    wall = t.get("command_s") or t["wall_s"]  # the whole command, start-up included
    console.print(f"wrote {res.out_dir}: {len(res.files)} files; {t['data_s']:.0f} s of data in {wall:.2f} s "
                  f"({t['data_s'] / wall:.0f}× real time; filter loop {t['loop_s']:.2f} s)", highlight=False)
    for w in res.report.get("warnings", []):  # what the run dropped or doubted (report.json warnings)
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    health = res.report["health"]
    if health["verdict"] != "ok":
        for m in health["messages"]:
            err_console.print(f"[yellow]warning:[/yellow] {m}", highlight=False, soft_wrap=True)
        err_console.print(f"[yellow]warning:[/yellow] filter health: {health['verdict']} (report.json health)",
                          highlight=False, soft_wrap=True)
    if health["verdict"] == "diverged":
        raise typer.Exit(3)


_WORKERS_HELP = "Local worker processes (default: the CPU count; 1 runs in this process, one after another)."
_SCHEDULER_HELP = ("Run on an existing Dask cluster instead: its scheduler address, e.g. tcp://HOST:8786 "
                   "(needs insgnss\\[dask]; workers must see the input files under the same paths).")
_SET_HELP = "Override a config key for every run: --set gnss.outages='[[300, 330]]' (value parsed as YAML). Repeatable."


@app.command("sweep-alpha")
def sweep_alpha(
    config: Path = typer.Argument(..., help="Processing config (YAML); it is run as a UKF (filter.kind=ukf)."),
    alpha: str = typer.Option(..., "--alpha", help="UKF α values, comma-separated (0 < α ≤ 1): 1,0.75,0.5,0.25,0.1"),
    beta: str | None = typer.Option(None, "--beta", help="UKF β values, comma-separated (default: filter.ukf.beta)."),
    kappa: str | None = typer.Option(None, "--kappa", help="UKF κ values, comma-separated (default: filter.ukf.kappa)"),
    workers: int | None = typer.Option(None, "--workers", help=_WORKERS_HELP),
    scheduler: str | None = typer.Option(None, "--scheduler", help=_SCHEDULER_HELP),
    set_: list[str] = typer.Option(None, "--set", help=_SET_HELP),
) -> None:
    """Run the UKF over the α × β × κ grid and tabulate the thesis Table 5.5 metrics per point.

    Each point runs into output.dir/alpha_<a>_beta_<b>_kappa_<k>/.
    output.dir gets table.md, table.json and plots/sweep_alpha.png:
    East/North position and velocity RMS, roll, pitch and heading RMS per point,
    and the best point: smallest horizontal position RMS (ties: heading RMS).
    A point that fails is listed with its error, the others still run;
    exit status 1 then.
    """
    from insgnss_cli.commands.sweep import check_points, grid, parse_values
    from insgnss_cli.commands.sweep import sweep_alpha as run_sweep
    from insgnss_cli.paths import check_output_dir

    cfg, data = load_config(config, set_)
    ukf = cfg.filter.ukf
    points = grid(parse_values(alpha, "--alpha"), parse_values(beta, "--beta") if beta else [ukf.beta],
                  parse_values(kappa, "--kappa") if kappa else [ukf.kappa])
    check_points(points, cfg)
    check_output_dir(cfg.output.dir)
    res = run_sweep(cfg, data, config.resolve().parent, points, workers, scheduler, err_console)
    console.print(res.markdown, markup=False, highlight=False)
    console.print(f"wrote {res.out_dir}: {len(res.files)} files", highlight=False)
    if not all(o.ok for o in res.outcomes):
        raise typer.Exit(1)


@app.command()
def compare(
    configs: list[Path] = typer.Argument(
        ..., help="Processing configs (YAML); a compare: matrix (key: \\[values]) expands to every combination."
    ),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Folder for table.md, table.json and plots/ (default: the common parent folder "
        "of the runs' output dirs)."
    ),
    force: bool = typer.Option(False, "--force", help="Run every configuration again, even with an up-to-date report."),
    workers: int | None = typer.Option(None, "--workers", help=_WORKERS_HELP),
    scheduler: str | None = typer.Option(None, "--scheduler", help=_SCHEDULER_HELP),
    set_: list[str] = typer.Option(None, "--set", help=_SET_HELP),
) -> None:
    """Run several filters and compare them in one table (thesis Table 5.3 layout) and one set of plots.

    Columns are named after the filter: EKF LC 15, UKF TC 17, ...
    A run whose output.dir holds a report.json of the same config and inputs
    (run_hash.txt) is reused, not run again (--force runs it anyway).
    Writes table.md and table.json (RMS errors, outage drift, wall time)
    and plots/comparison_*.png.
    A configuration that fails is listed with its error, the others still run;
    exit status 1 then.
    """
    from insgnss_cli.commands.compare import compare as run_compare

    if output is not None:
        from insgnss_cli.paths import check_output_dir

        check_output_dir(output)
    res = run_compare(configs, set_, output, workers, scheduler, force, err_console)
    console.print(res.markdown, markup=False, highlight=False)
    for note in res.notes:
        err_console.print(f"[yellow]note:[/yellow] {note}", highlight=False, soft_wrap=True)
    console.print(f"wrote {res.out_dir}: {len(res.files)} files ({len(res.reused)} runs reused)", highlight=False)
    if not all(o.ok for o in res.outcomes):
        raise typer.Exit(1)


@app.command()
def score(
    batch: Path = typer.Argument(..., help="Batch file (YAML): trials (paths, globs or sources), configs, thresholds."),
    workers: int | None = typer.Option(None, "--workers", help=_WORKERS_HELP),
    scheduler: str | None = typer.Option(None, "--scheduler", help=_SCHEDULER_HELP),
    output_dir: Path | None = typer.Option(
        None, "-o", "--output-dir", help="Runs and scorecard go here instead of the batch's output_dir."
    ),
) -> None:
    """Run every config on every trial and check each report against the thresholds.

    A threshold reads 'metric.path\\[index] OP number' with OP one of <= < >= >,
    e.g. 'rms.position_enu_m\\[0] <= 1.0' or 'outage_horizontal_drift_rms_m <= 5'.
    Writes scorecard.json, scorecard.md and a JUnit XML file into output_dir:
    one testcase per trial × config × threshold.
    Exit status 1 when a threshold or a run fails, 2 on bad input, 0 otherwise.
    """
    from insgnss_cli.commands.score import score as run_score

    if output_dir is not None:
        from insgnss_cli.paths import check_output_dir

        check_output_dir(output_dir)
    res = run_score(batch, workers, scheduler, output_dir, err_console)
    s = res.card["summary"]
    console.print(f"{'PASSED' if res.passed else 'FAILED'}: {s['passed']} of {s['cases']} cases passed "
                  f"({s['runs_failed']} of {s['runs']} runs failed); wrote {', '.join(map(str, res.files))}",
                  highlight=False, soft_wrap=True)
    if not res.passed:
        raise typer.Exit(1)


@app.command()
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
    from insgnss_cli.calibrate.allan import run_allan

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


@app.command()
def calibrate(
    config: Path = typer.Argument(..., help="Processing config (YAML) whose trial is calibrated."),
    set_: list[str] = typer.Option(None, "--set", help="Override a config key (value parsed as YAML). Repeatable."),
) -> None:
    """Estimate IMU time offset, GNSS velocity latency, IMU mounting, lever arm and IMU noise from the
    data: calibration.json and calibrated.yaml in output.dir (docs/calibration.md)."""
    cfg, data = load_config(config, set_)
    from insgnss_cli.calibrate.run import run_calibration
    from insgnss_cli.paths import check_output_dir

    check_output_dir(cfg.output.dir)
    res = run_calibration(cfg, data, progress=lambda m: err_console.print(f"calibrate: {m}", highlight=False))
    for key, e in res["estimates"].items():
        sig = e["sigma"]
        shown = "not observable" if e["observable"] in (False, [False, False, False]) else f"{e['value']} ± {sig}"
        note = f"  {e['note']}" if e["note"] else ""
        console.print(f"  {key}: {shown} {e['unit']} (config: {e['config_value']}){note}", highlight=False,
                      soft_wrap=True)
    for w in res["warnings"]:
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    console.print(f"wrote {cfg.output.dir}: calibration.json, calibrated.yaml", highlight=False)


@app.command()
def export(
    source: Path = typer.Argument(..., help="A process run folder, or its solution.h5."),
    format_: str = typer.Option(None, "--format", help="kml | geojson | pos | csv (default: from -o's suffix)."),
    solution: str = typer.Option(
        None, "--solution", help="forward | smoothed (default: smoothed when the run has it)."),
    output: Path = typer.Option(..., "-o", "--output", help="Output file."),
) -> None:
    """Export a run's solution as KML, GeoJSON, RTKLIB .pos or CSV (docs/export-formats.md)."""
    from insgnss_cli.commands.export import export_solution, format_from_suffix

    fmt = format_ or format_from_suffix(output)
    s = export_solution(source, fmt, solution, output)
    console.print(f"wrote {s['out']}: {s['format']}, {s['solution']} solution, {s['rows_written']} of {s['rows']} "
                  f"epochs over {s['span_s']:.1f} s ({s['bytes'] / 1e6:.1f} MB)", highlight=False)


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


def _fail(message: str, code: int = 2) -> None:
    err_console.print(f"insgnss: error: {message}", highlight=False, markup=False, soft_wrap=True)
    sys.exit(code)


def _os_error_message(exc: OSError) -> str:
    """'FILE: permission denied' from any OSError (the file named when the error knows it)."""
    import errno

    what = {errno.ENOSPC: "no space left on the device (disk full)", errno.EACCES: "permission denied",
            errno.EPERM: "operation not permitted", errno.EISDIR: "is a directory",
            errno.ENOTDIR: "a part of the path is not a folder", errno.ENOENT: "no such file or folder",
            errno.EROFS: "read-only file system", errno.EDQUOT: "disk quota exceeded"}.get(
                exc.errno or -1, exc.strerror or str(exc) or type(exc).__name__)
    name = exc.filename if exc.filename is not None else None
    return f"{name}: {what}" if name else what


from insgnss_cli.commands.rtk_cli import rtk as _rtk  # noqa: E402  (after app and the consoles)

app.command("rtk")(_rtk)


def main() -> None:
    """Console entry point: every user-caused error becomes one line on stderr and exit status 2.

    InputError, usage errors (unknown option, missing argument: click's own exceptions, here one
    line instead of Typer's box), any OSError (permission, disk full, is a directory), text that is
    not UTF-8 and MemoryError. Anything else is an internal bug and raises.
    """
    try:  # Typer ≥ 0.24 carries its own copy of click
        from typer._click.exceptions import ClickException, NoArgsIsHelpError
        from typer.exceptions import Abort
    except ImportError:  # pragma: no cover - older Typer on click
        from click.exceptions import Abort, ClickException, NoArgsIsHelpError

    from insgnss_cli.errors import FilterDivergence

    try:
        rc = app(standalone_mode=False)
    except NoArgsIsHelpError as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except ClickException as exc:
        ctx = getattr(exc, "ctx", None)
        hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
        _fail(" ".join(exc.format_message().split()) + hint, exc.exit_code if exc.exit_code else 2)
    except Abort:
        _fail("aborted", 1)
    except FilterDivergence as exc:  # the filter stopped: no outputs, and batch jobs must notice
        _fail(f"diverged: {exc}", 3)
    except InputError as exc:
        _fail(str(exc))
    except OSError as exc:
        import errno

        if exc.errno == errno.EPIPE:
            sys.exit(1)
        _fail(_os_error_message(exc))
    except UnicodeDecodeError as exc:
        _fail(f"an input text file is not UTF-8 text ({exc.reason} at byte {exc.start})")
    except MemoryError:
        _fail("out of memory (an input too large for this machine?)")
    if isinstance(rc, int) and rc:
        sys.exit(rc)


if __name__ == "__main__":
    main()
