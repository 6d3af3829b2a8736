"""A run's output folder as a whole: complete or absent, never half-written.

``process`` builds its folder in a hidden temporary sibling (``.<name>.part-<pid>``) and swaps it
into place only when every file is written (the previous run's folder is kept until then and its
trial cache ``.cache`` moves over). ``compare``, ``sweep-alpha`` and ``score`` share their folder
with the runs they reuse, so their own files are built the same way and then published into the
folder one entry at a time with their completion marker (``table.json``, ``scorecard.json``)
removed first and written last. Leftovers of a killed run (``.part-``/``.old-`` siblings whose
process is gone) are removed by the next run.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from insgnss_cli.errors import InputError
from insgnss_cli.store import pid_alive

MARKER = ".insgnss-run"  # written into every folder this module builds
# A folder that holds one of these (and no marker) is an earlier insgnss run: it may be replaced.
_RUN_FILES = ("report.json", "solution.h5", "table.json", "scorecard.json")
_STALE = re.compile(r"^\.(?P<name>.+)\.(?:part|old)-(?P<pid>\d+)$")


def clean_stale(dest: Path) -> None:
    """Remove temporary siblings of ``dest`` left by runs that were killed."""
    parent = dest.parent
    if not parent.is_dir():
        return
    for entry in parent.iterdir():
        m = _STALE.match(entry.name)
        if m and m["name"] == dest.name and not pid_alive(int(m["pid"])):
            shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)


def check_replaceable(dest: Path, what: str = "output.dir") -> None:
    """``dest`` must be absent, empty, or an earlier insgnss run folder (never a user's folder)."""
    if not dest.exists():
        return
    if not dest.is_dir():
        raise InputError(f"{what} is a file, not a folder", str(dest))
    names = {p.name for p in dest.iterdir()} - {".cache"}
    if names and MARKER not in names and not names & set(_RUN_FILES):
        raise InputError(f"{what} exists and holds files that are not an insgnss run "
                         f"({', '.join(sorted(names)[:3])}{', ...' if len(names) > 3 else ''}): choose another folder",
                         str(dest))
    if not os.access(dest, os.W_OK | os.X_OK):
        raise InputError(f"{what} is not writable", str(dest))


def _prepare(dest: Path, what: str, replace: bool = True) -> Path:
    dest = Path(dest)
    if replace:
        check_replaceable(dest, what)
    elif dest.exists() and not dest.is_dir():
        raise InputError(f"{what} is a file, not a folder", str(dest))
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise InputError(f"{what}: a parent of the folder is a file", str(dest)) from None
    except PermissionError:
        raise InputError(f"{what}: cannot create the folder (permission denied)", str(dest)) from None
    if not os.access(dest.parent, os.W_OK | os.X_OK):
        raise InputError(f"{what}: the parent folder is not writable", str(dest.parent))
    clean_stale(dest)
    tmp = dest.parent / f".{dest.name}.part-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    (tmp / MARKER).write_text("insgnss run folder\n")
    return tmp


@contextmanager
def run_folder(dest: Path, what: str = "output.dir") -> Iterator[Path]:
    """Yield a temporary folder to write a whole run into; on success it replaces ``dest``."""
    dest = Path(dest)
    tmp = _prepare(dest, what)
    try:
        yield tmp
        if (dest / ".cache").is_dir() and not (tmp / ".cache").exists():
            os.rename(dest / ".cache", tmp / ".cache")  # the converted-trial cache outlives runs
        old = None
        if dest.exists():
            old = dest.parent / f".{dest.name}.old-{os.getpid()}"
            os.rename(dest, old)
        os.rename(tmp, dest)  # between the two renames the folder is absent, never half-written
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


@contextmanager
def published_files(dest: Path, marker: str, what: str = "output folder") -> Iterator[Path]:
    """Yield a temporary folder for a batch command's own files; on success each entry replaces
    its namesake in ``dest`` (which keeps the runs inside it), ``marker`` last."""
    dest = Path(dest)
    tmp = _prepare(dest, what, replace=False)
    try:
        yield tmp
        dest.mkdir(parents=True, exist_ok=True)
        for entry in dest.iterdir():  # leftovers of a publication that was killed
            m = _STALE.match(entry.name)
            if m and not pid_alive(int(m["pid"])):
                shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)
        (dest / marker).unlink(missing_ok=True)  # until the marker is back the folder is not complete
        entries = sorted(tmp.iterdir(), key=lambda p: p.name == marker)
        for entry in entries:
            target = dest / entry.name
            old = None
            if target.exists():
                old = dest / f".{entry.name}.old-{os.getpid()}"
                os.rename(target, old)
            os.rename(entry, target)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink(missing_ok=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def final_folder(folder: Path) -> Path:
    """The folder a temporary one (``.<name>.part-<pid>``, :func:`run_folder`, :func:`published_files`)
    becomes once it is in place; any other folder is itself."""
    folder = Path(folder)
    m = _STALE.match(folder.name)
    return folder.with_name(m["name"]) if m and folder.name.startswith(f".{m['name']}.part-") else folder


def final_paths(files: list[Path], tmp: Path, dest: Path) -> list[Path]:
    """Where files written under ``tmp`` are once the folder is in place at ``dest``."""
    out = []
    for f in files:
        f = Path(f)
        try:
            out.append(Path(dest) / f.relative_to(tmp))
        except ValueError:
            out.append(f)
    return out
