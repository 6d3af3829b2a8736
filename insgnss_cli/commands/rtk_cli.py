"""``insgnss rtk``: the command (registered in commands/cli.py); the work is in commands/rtk.py."""

from __future__ import annotations

from pathlib import Path

import typer

from insgnss_cli.errors import InputError


def rtk(
    trial: Path = typer.Argument(..., help="Trial file (HDF5) with /gnss/obs, /gnss/ephemeris and /base/obs, "
                                 "/base/epochs, /base/position (insgnss convert ROVER --base BASE)."),
    mode: str | None = typer.Option(None, "--mode", help="kinematic | static (default: rtk.mode)."),
    set_: list[str] = typer.Option(None, "--set", help="Override an rtk key: --set rtk.ratio_threshold=2.5 "
                                   "(value parsed as YAML; docs/config.md, rtk section). Repeatable."),
    output: Path | None = typer.Option(
        None, "-o", "--output", help="Write a copy of the trial with /gnss/rtk here instead of updating TRIAL."),
    pos: Path | None = typer.Option(None, "--pos", help="Also write the solution as an RTKLIB .pos file."),
) -> None:
    """Carrier-phase RTK/PPK: double differences, float EKF, LAMBDA fixing; writes /gnss/rtk."""
    import time

    from insgnss_cli.commands.app import console, err_console
    from insgnss_cli.commands.rtk import rtk_config, summary, write_rtk, write_rtk_pos
    from insgnss_cli.paths import check_output_file
    from insgnss_cli.pipeline.rtk import run_trial
    from insgnss_cli.store import Trial

    t0 = time.perf_counter()
    if mode is not None and mode not in ("kinematic", "static"):
        raise InputError(f"--mode must be kinematic or static, got {mode!r}")
    cfg = rtk_config(set_)
    mode = mode or cfg.mode
    check_output_file(output if output is not None else trial, [trial] if output is not None else [])
    if pos is not None:
        check_output_file(pos, [trial])
    tr = Trial(trial)
    res = run_trial(tr, cfg, mode)
    for w in res.warnings:
        err_console.print(f"[yellow]warning:[/yellow] {w}", highlight=False, soft_wrap=True)
    dest = write_rtk(trial, res, cfg, mode, output)
    if pos is not None:
        write_rtk_pos(res, pos, str(trial), f"{mode} (insgnss rtk)", cfg.frequencies)
    s = summary(res)
    data_s = float(res.columns["t"][-1] - res.columns["t"][0]) if s["epochs"] > 1 else 0.0
    wall = time.perf_counter() - t0
    ratio = "—" if s["median_ratio"] is None else f"{s['median_ratio']:.1f}"
    slips = ", ".join(f"{k} {v}" for k, v in s["slips"].items())
    console.print(f"wrote /gnss/rtk to {dest}{f' and {pos}' if pos is not None else ''}: {s['epochs']} epochs, "
                  f"fixed {s['fixed']} ({s['fixed_pct']:.1f}%), float {s['float']} ({s['float_pct']:.1f}%), "
                  f"dgps {s['dgps']}, single {s['single']}, none {s['none']}; median ratio (fixed) {ratio}; "
                  f"slips found: {slips}; {data_s:.0f} s of data in {wall:.2f} s", highlight=False, soft_wrap=True)
