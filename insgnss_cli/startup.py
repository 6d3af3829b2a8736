"""Start-up without the cyclic garbage collector's rescans.

A command's start allocates some hundred thousand objects that live until it ends: the modules it
imports and numba's type registries (built at the first compiled call). Each time Python's
collector runs, it walks the objects of the generations it collects, and the oldest generation is
all of them: on ``process`` the collections of the start-up took 0.14 s (two full collections
walking numba's registries). :func:`quiet_gc` pauses the collector over such a stretch and then
freezes what it made (``gc.freeze``: kept, and never scanned again); objects made afterwards are
collected as usual. At exit they are unfrozen, so that the interpreter's last collection frees
them as it would have (extension modules check at their end that their objects were freed).
"""

from __future__ import annotations

import atexit
import gc
from collections.abc import Iterator
from contextlib import contextmanager

_UNFREEZE_AT_EXIT: list[bool] = []  # registered once per process


@contextmanager
def quiet_gc() -> Iterator[None]:
    """Pause the cyclic collector over a stretch that makes long-lived objects only (imports,
    registries), then freeze them out of later collections; nested use keeps the outer pause."""
    if not _UNFREEZE_AT_EXIT:
        atexit.register(gc.unfreeze)
        _UNFREEZE_AT_EXIT.append(True)
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        if was_enabled:
            gc.enable()
