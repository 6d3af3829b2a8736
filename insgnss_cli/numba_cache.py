"""numba's runtime set-up: where it keeps the compiled kernels (a folder per content of this
package's sources), and a light way through its BLAS check.

numba checks a cached kernel against the time stamp of the file that defines it, not of the
files whose functions it compiled in: after an update that changes ``nav/strapdown.py`` alone,
the cached ``estimation/kernels.py`` code would still run the old mechanization (or crash on a
changed array layout). Keying the cache folder by a hash of every source file of the package,
the numba version and the Python version makes a changed tree compile afresh, once
(``python -m insgnss_cli.warmup``), and never run stale code. A ``NUMBA_CACHE_DIR`` set by the
user is kept as it is.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def sources_key() -> str:
    """16 hex digits of SHA-256 over the package's .py files (path and content), numba and Python versions."""
    h = hashlib.sha256(sys.version.encode())
    spec = importlib.util.find_spec("numba")  # its version file, read without importing numba (fast)
    version = Path(spec.origin).with_name("_version.py") if spec and spec.origin else None
    if version is not None and version.exists():
        h.update(version.read_bytes())
    for path in sorted(PACKAGE.rglob("*.py")):
        h.update(str(path.relative_to(PACKAGE)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def cache_root(kind: str = "numba") -> Path:
    """``$XDG_CACHE_HOME/insgnss/<kind>`` (default ``~/.cache``), or a folder in the temporary one
    when that cannot be written: compiled kernels (``numba``), compiled report templates."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "insgnss" / kind
    try:
        base.mkdir(parents=True, exist_ok=True)
        if os.access(base, os.W_OK):
            return base
    except OSError:
        pass
    return Path(tempfile.gettempdir()) / f"insgnss-{kind}-{os.getuid() if hasattr(os, 'getuid') else 'user'}"


OWNED: list[Path] = []  # the folder configure() chose (empty when the user set NUMBA_CACHE_DIR)


def configure() -> None:
    """Set ``NUMBA_CACHE_DIR`` (before numba is imported) unless the user set it."""
    if "NUMBA_CACHE_DIR" not in os.environ:
        folder = cache_root() / sources_key()
        os.environ["NUMBA_CACHE_DIR"] = str(folder)
        OWNED.append(folder)


def prune(keep: Path) -> list[Path]:
    """Remove the cache folders of other source versions beside ``keep`` (run by the warm-up)."""
    import shutil

    removed = []
    if keep.parent.is_dir():
        for other in keep.parent.iterdir():
            if other.is_dir() and other != keep and len(other.name) == 16:
                shutil.rmtree(other, ignore_errors=True)
                removed.append(other)
    return removed


def preload_blas() -> bool:
    """Load ``scipy.linalg.cython_blas`` by itself, before numba's first compiled call: numba checks
    that BLAS exists by importing it, which runs all of ``scipy.linalg`` (0.24 s and 13 MB for a
    command that needs only the BLAS entry points). The module is the same extension scipy would
    load; when anything differs from this layout nothing is done and numba imports it as usual."""
    if "scipy.linalg.cython_blas" in sys.modules:
        return False
    try:
        import importlib.machinery

        spec = importlib.util.find_spec("scipy")
        if spec is None or spec.origin is None:
            return False
        found = sorted((Path(spec.origin).parent / "linalg").glob("cython_blas.*"))
        found = [p for p in found if p.suffix in importlib.machinery.EXTENSION_SUFFIXES or
                 any(p.name.endswith(sfx) for sfx in importlib.machinery.EXTENSION_SUFFIXES)]
        if not found:
            return False
        name = "scipy.linalg.cython_blas"
        loader = importlib.machinery.ExtensionFileLoader(name, str(found[0]))
        module = importlib.util.module_from_spec(importlib.util.spec_from_file_location(name, found[0], loader=loader))
        loader.exec_module(module)
        sys.modules[name] = module
        return True
    except (ImportError, OSError):
        return False


def start_numba() -> None:
    """numba's one-time set-up, before the first compiled call and with the collector paused
    (startup.py): the BLAS check (:func:`preload_blas`), then its type and implementation
    registries, which the first compiled call would otherwise build (about 0.25 s, and two full
    collections over the objects it makes), without numba's search for extension packages. When
    numba's layout differs the first call builds them."""
    from insgnss_cli.startup import quiet_gc

    with quiet_gc("numba registries"):
        preload_blas()
        lock_cache_files()
        try:
            from numba.core import entrypoints
            from numba.core.registry import cpu_target

            # numba's search of every installed package for numba extensions (25 ms): the kernels
            # use none, and loading one could only change how they compile
            entrypoints._already_initialized = True
            cpu_target.target_context.refresh()
        except (ImportError, AttributeError):  # another numba layout: the first compiled call does it
            pass


def _locked(method, mode: int):
    """``method`` of numba's cache file object run under ``fcntl.flock(mode)`` on a lock file in
    its cache folder (unlocked when the lock file cannot be opened: a read-only cache)."""
    import fcntl
    import functools

    @functools.wraps(method)
    def call(self, *args):
        try:
            lock = open(os.path.join(self._cache_path, ".insgnss.lock"), "a")
        except OSError:
            return method(self, *args)
        with lock:
            fcntl.flock(lock, mode)
            return method(self, *args)

    return call


def lock_cache_files() -> bool:
    """numba's cache index and data files read and written under a lock, so that processes
    compiling at the same time (the two of the warm-up, workers on a cold cache) keep them
    consistent. numba saves a kernel as: read the index, give a new signature the next free data
    file number, write the index, then the data file; two writers unlocked can give two signatures
    the same number, so one index entry would load the other's machine code. Saves hold the lock
    exclusive, loads shared. False (numba as it is) without ``fcntl`` or with another numba layout."""
    try:
        import fcntl

        from numba.core.caching import IndexDataCacheFile
    except ImportError:
        return False
    if getattr(IndexDataCacheFile, "insgnss_locked", False):
        return True
    if not all(hasattr(IndexDataCacheFile, name) for name in ("save", "load", "_load_index", "_save_index")):
        return False
    IndexDataCacheFile.save = _locked(IndexDataCacheFile.save, fcntl.LOCK_EX)
    IndexDataCacheFile.load = _locked(IndexDataCacheFile.load, fcntl.LOCK_SH)
    IndexDataCacheFile.insgnss_locked = True
    return True
