"""Start-up without the cyclic garbage collector's rescans.

A command's start allocates some hundred thousand objects that live until it ends: the modules it
imports and numba's type registries (built at the first compiled call). Each time Python's
collector runs, it walks the objects of the generations it collects, and the oldest generation is
all of them: on ``process`` the collections of the start-up took 0.14 s (two full collections
walking numba's registries). :func:`quiet_gc` pauses the collector over such a stretch and then
freezes what it made (``gc.freeze``: kept, and never scanned again); objects made afterwards are
collected as usual. Each stretch is paused once per process (its name): in a process that runs
many commands or runs (tests, a worker of sweep-alpha) a later pause would freeze the garbage the
runs before left for the collector. At exit they are unfrozen, so that the interpreter's last
collection frees them as it would have (extension modules check at their end that their objects
were freed) — in a process that goes on to that teardown: the console command ends without it
(``cli.entry``).
"""

from __future__ import annotations

import atexit
import gc
from collections.abc import Iterator
from contextlib import contextmanager

_DONE: set[str] = set()  # the stretches already paused in this process


@contextmanager
def quiet_gc(stretch: str) -> Iterator[None]:
    """Pause the cyclic collector over ``stretch``, a part of the start that makes long-lived objects
    only (imports, registries), then freeze them out of later collections; the first time only (a
    later one runs as it is), and a nested one keeps the outer pause."""
    if stretch in _DONE:
        yield
        return
    if not _DONE:
        atexit.register(gc.unfreeze)
    _DONE.add(stretch)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if was_enabled:
            gc.enable()
