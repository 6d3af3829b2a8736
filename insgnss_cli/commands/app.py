"""The Typer application, its consoles and what several command modules share (commands/cli.py
registers the commands on it, in the order ``--help`` lists them)."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.console import Console

from insgnss_cli import __version__

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="GNSS/INS post-processing: decode NovAtel, u-blox UBX, RINEX, RTCM 3, ADIS16488 and text logs; RTK; run "
    "EKF/UKF loosely/tightly coupled filters and smoothers; report RMS against a reference.",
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


def load_config(config: Path, overrides: list[str] | None = None):
    """:func:`insgnss_cli.config.load_config`, imported when a command needs it (start-up time)."""
    from insgnss_cli.config import load_config as load

    return load(config, overrides)


WORKERS_HELP = "Local worker processes (default: the CPU count; 1 runs in this process, one after another)."
SCHEDULER_HELP = ("Run on an existing Dask cluster instead: its scheduler address, e.g. tcp://HOST:8786 "
                   "(needs insgnss\\[dask]; workers must see the input files under the same paths).")
SET_HELP = "Override a config key for every run: --set gnss.outages='[[300, 330]]' (value parsed as YAML). Repeatable."


