"""Commands that run filters: process, sweep-alpha, compare, score (registered in commands/cli.py)."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from insgnss_cli.commands.app import SCHEDULER_HELP, SET_HELP, WORKERS_HELP, console, err_console, load_config
from insgnss_cli.errors import InputError


def process(
    config: Path = typer.Argument(None, help="Processing config (YAML); see configs/."),
    set_: list[str] = typer.Option(
        None, "--set", help="Override a config key: --set filter.states=27 (value parsed as YAML; relative "
        "paths against the current directory). Repeatable."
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

    from insgnss_cli.startup import quiet_gc

    with quiet_gc("config import"):  # its models and numba (imported with it) live to the end (startup.py)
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
    from insgnss_cli.rundir import check_replaceable

    check_output_dir(cfg.output.dir)
    check_replaceable(cfg.output.dir)  # before the run, not after it: another command's results stay
    with quiet_gc("pipeline import"):
        from insgnss_cli.evaluate.report import rich_table, smoothed_view, timing_sentence
        from insgnss_cli.pipeline import run
        from insgnss_cli.progress import compile_note, process_progress

    with process_progress(err_console) as progress, compile_note():  # (the note above a bar, if one)
        res = run(cfg, yaml.safe_dump(data, sort_keys=False), progress, config_path=config.resolve())
    health = res.report["health"]
    colour = {"ok": "green", "degraded": "yellow"}.get(health["verdict"], "red")
    console.print(f"health: [{colour}]{health['verdict']}[/{colour}]"
                  + (f" — {health['messages'][0]}" if health["verdict"] != "ok" and health["messages"] else ""),
                  highlight=False, soft_wrap=True)
    c = res.report.get("carrier")
    if c:  # gnss.carrier: what the phase gave, in one line
        refix = [x for x in c["refix_epochs"] if x is not None]
        console.print(f"carrier {c['mode']}: {c['fixed_fraction']:.1%} of {c['epochs']} epochs fixed, "
                      f"{c['float_fraction']:.1%} float" + (f"; re-fixed after {len(refix)} of "
                      f"{len(c['refix_epochs'])} outages, median {c['refix_median_epochs']:g} epochs"
                      if c["refix_epochs"] and refix else ""), highlight=False, soft_wrap=True)
    smoothed = smoothed_view(res.report)
    console.print(rich_table(res.report, "forward" if smoothed else ""))
    if smoothed is not None:
        console.print(rich_table(smoothed, "smoothed"))
    console.print(f"wrote {res.out_dir}: {len(res.files)} files; {timing_sentence(res.report['timing'])}",
                  highlight=False, soft_wrap=True)
    for w in res.report.get("warnings", []):  # what the run dropped or doubted (report.json warnings)
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    for m in health["messages"]:  # an ok run may carry the mounting hint (evaluate/health.py)
        err_console.print(f"[yellow]warning:[/yellow] {m}", highlight=False, soft_wrap=True)
    if health["verdict"] != "ok":
        err_console.print(f"[yellow]warning:[/yellow] filter health: {health['verdict']} (report.json health)",
                          highlight=False, soft_wrap=True)
    if health["verdict"] == "diverged":
        raise typer.Exit(3)


def sweep_alpha(
    config: Path = typer.Argument(..., help="Processing config (YAML); it is run as a UKF (filter.kind=ukf)."),
    alpha: str = typer.Option(..., "--alpha", help="UKF α values, comma-separated (0 < α ≤ 1): 1,0.75,0.5,0.25,0.1"),
    beta: str | None = typer.Option(None, "--beta", help="UKF β values, comma-separated (default: filter.ukf.beta)."),
    kappa: str | None = typer.Option(None, "--kappa", help="UKF κ values, comma-separated (default: filter.ukf.kappa)"),
    workers: int | None = typer.Option(None, "--workers", help=WORKERS_HELP),
    scheduler: str | None = typer.Option(None, "--scheduler", help=SCHEDULER_HELP),
    set_: list[str] = typer.Option(None, "--set", help=SET_HELP),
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


def compare(
    configs: list[Path] = typer.Argument(
        ..., help="Processing configs (YAML); a compare: matrix (key: \\[values]) expands to every combination."
    ),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Folder for table.md, table.json and plots/ (default: the common parent folder "
        "of the runs' output dirs)."
    ),
    force: bool = typer.Option(False, "--force", help="Run every configuration again, even with an up-to-date report."),
    workers: int | None = typer.Option(None, "--workers", help=WORKERS_HELP),
    scheduler: str | None = typer.Option(None, "--scheduler", help=SCHEDULER_HELP),
    set_: list[str] = typer.Option(None, "--set", help=SET_HELP),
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


def score(
    batch: Path = typer.Argument(..., help="Batch file (YAML): trials (paths, globs or sources), configs, thresholds."),
    workers: int | None = typer.Option(None, "--workers", help=WORKERS_HELP),
    scheduler: str | None = typer.Option(None, "--scheduler", help=SCHEDULER_HELP),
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


