"""Progress on a terminal: ``convert`` (bytes of input), ``process`` (data seconds, updates/s, ETA).

A bar is drawn only when stderr is a terminal; in CI and pipes the commands stay quiet (nothing
is printed per update). The one-time JIT compilation of the filter kernels is announced on
stderr when numba starts it, whether or not stderr is a terminal (one line; ``note:`` in front
when it is not), because it takes tens of seconds once per install and looks like a hang otherwise.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

COMPILE_NOTE = "compiling kernels, once per install"


def stderr_is_tty(stream: TextIO | None = None) -> bool:
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def compile_note_text(tty: bool) -> str:
    return COMPILE_NOTE if tty else f"note: {COMPILE_NOTE}"


@contextmanager
def compile_note(stream: TextIO | None = None) -> Iterator[None]:
    """Within the block, print the compile note on ``stream`` (stderr) at the first kernel numba
    compiles (numba's ``numba:compile`` event: its cache had none for this source, once per install
    or after an update). A run whose kernels all come from the cache prints nothing, nor does one
    that an input error stops before its first compiled call."""
    from numba.core import event

    class CompileNote(event.Listener):
        def __init__(self, out: TextIO) -> None:
            self.out: TextIO | None = out

        def on_start(self, ev: event.Event) -> None:
            if self.out is not None:
                print(compile_note_text(stderr_is_tty(self.out)), file=self.out, flush=True)
                self.out = None  # once per block

        def on_end(self, ev: event.Event) -> None:
            pass

    with event.install_listener("numba:compile", CompileNote(sys.stderr if stream is None else stream)):
        yield


@contextmanager
def _bar(console, enabled: bool | None, columns: Callable[[], tuple]) -> Iterator[object | None]:
    """A transient rich Progress on stderr (or ``console``), or None when stderr is not a terminal
    (``enabled`` overrides the check); ``columns`` builds the extra columns (imported lazily)."""
    if enabled is None:
        enabled = stderr_is_tty()
    if not enabled:
        yield None
        return
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), *columns(), TimeRemainingColumn(),
                  console=console or Console(stderr=True), transient=True) as bar:
        yield bar


def _detail_columns() -> tuple:
    from rich.progress import TextColumn

    return (TextColumn("{task.fields[detail]}"),)


def _byte_columns() -> tuple:
    from rich.progress import DownloadColumn, TransferSpeedColumn

    return DownloadColumn(), TransferSpeedColumn()


@contextmanager
def process_progress(console=None, enabled: bool | None = None) -> Iterator[Callable[[float, float, int], None] | None]:
    """A callback for :func:`estimation.loop.run_filter` ``progress`` that drives a rich bar
    (data seconds done of the total, updates per second of wall time, ETA) — or None when stderr
    is not a terminal (``enabled`` overrides the check)."""
    with _bar(console, enabled, _detail_columns) as bar:
        if bar is None:
            yield None
            return
        task = bar.add_task("filter", total=None, detail="")
        t_wall = time.monotonic()

        def update(t_done_s: float, t_total_s: float, updates: int) -> None:
            wall = max(time.monotonic() - t_wall, 1e-9)
            bar.update(task, completed=t_done_s, total=max(t_total_s, 1e-9),
                       detail=f"{t_done_s:.0f}/{t_total_s:.0f} s of data, {updates / wall:.0f} updates/s")

        yield update


@contextmanager
def bytes_progress(total_bytes: int, console=None,
                   enabled: bool | None = None) -> Iterator[Callable[[int], None] | None]:
    """A callback ``advance(n_bytes)`` for ``convert`` driving a rich bar over the input bytes, or
    None when stderr is not a terminal."""
    with _bar(console, enabled, _byte_columns) as bar:
        if bar is None:
            yield None
            return
        task = bar.add_task("decode", total=max(total_bytes, 1))

        def advance(n_bytes: int) -> None:
            bar.advance(task, n_bytes)

        yield advance
