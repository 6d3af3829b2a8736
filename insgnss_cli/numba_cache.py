"""Where numba keeps the compiled kernels: a folder per content of this package's sources.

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


def cache_root() -> Path:
    """``$XDG_CACHE_HOME/insgnss/numba`` (default ``~/.cache``), or the temporary folder when that
    cannot be written."""
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "insgnss" / "numba"
    try:
        base.mkdir(parents=True, exist_ok=True)
        if os.access(base, os.W_OK):
            return base
    except OSError:
        pass
    return Path(tempfile.gettempdir()) / f"insgnss-numba-{os.getuid() if hasattr(os, 'getuid') else 'user'}"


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
