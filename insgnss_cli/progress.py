"""Progress on a terminal: ``convert`` (bytes of input), ``process`` (data seconds, updates/s, ETA).

A bar is drawn only when stderr is a terminal; in CI and pipes the commands stay quiet (nothing
is printed per update). The one-time JIT compilation of the filter kernels is announced on
stderr whether or not it is a terminal (one line; ``note:`` in front when it is not), because
it takes tens of seconds once per install and looks like a hang otherwise.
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


def kernels_cached() -> bool:
    """True when numba's on-disk cache holds the filter kernel (``kernels.propagate``) for this
    source: its index file (``kernels.propagate-<line>.py<ver>.nbi`` in the folder of numba_cache.py) exists
    and matches the source file's stamp. Unknown (numba internals changed) counts as cached."""
    try:
        from insgnss_cli.estimation import kernels

        cache_file = kernels.propagate._cache._cache_file
        return bool(cache_file._load_index())
    except Exception:  # noqa: BLE001 - a numba without these internals: say nothing
        return True


def compile_note_text(tty: bool) -> str:
    return COMPILE_NOTE if tty else f"note: {COMPILE_NOTE}"


def announce_compilation(stream: TextIO | None = None) -> bool:
    """Print the compile note on stderr when the kernels are not cached; True when printed."""
    stream = sys.stderr if stream is None else stream
    if kernels_cached():
        return False
    print(compile_note_text(stderr_is_tty(stream)), file=stream, flush=True)
    return True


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
