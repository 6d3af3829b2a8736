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


# what each kind of folder holds, by the files that mark it (the marker file names its kind; a
# folder from before the marker named it is told by these)
KIND_FILES = {"batch": ("table.json", "scorecard.json"), "calibrate": ("calibration.json",),
              "process": ("report.json", "solution.h5")}
KIND_WORDS = {"batch": "sweep-alpha, compare or score", "calibrate": "calibrate", "process": "process"}


def folder_kind(dest: Path) -> str | None:
    """The kind of insgnss folder ``dest`` is (process, calibrate, batch), or None when it is none."""
    marker = dest / MARKER
    if marker.is_file():
        text = marker.read_text(errors="replace").strip()
        kind = text.rpartition(":")[2].strip() if ":" in text else None
        if kind in KIND_FILES:
            return kind
    names = {p.name for p in dest.iterdir()}
    for kind, files in KIND_FILES.items():  # batch first: its folder also holds the runs' files
        if names & set(files):
            return kind
    return "process" if MARKER in names else None


def check_replaceable(dest: Path, what: str = "output.dir", kind: str = "process") -> None:
    """``dest`` must be absent, empty, or an earlier insgnss folder of the same ``kind`` (never a
    user's folder, never another command's results)."""
    if not dest.exists():
        return
    if not dest.is_dir():
        raise InputError(f"{what} is a file, not a folder", str(dest))
    names = {p.name for p in dest.iterdir()} - {".cache"}
    have = folder_kind(dest) if names else None
    if names and have is None:
        raise InputError(f"{what} exists and holds files that are not an insgnss run "
                         f"({', '.join(sorted(names)[:3])}{', ...' if len(names) > 3 else ''}): choose another folder",
                         str(dest))
    if have is not None and have != kind:
        runs = sum(1 for p in dest.iterdir() if p.is_dir() and folder_kind(p) == "process")
        inside = f", {runs} run folder{'s' if runs != 1 else ''}" if runs else ""
        theirs = ", ".join(sorted(names & set(KIND_FILES[have])))
        raise InputError(f"{what} holds the results of {KIND_WORDS[have]} ({theirs}{inside}); {KIND_WORDS[kind]} "
                         f"would replace the folder and delete them: choose another {what} or remove it", str(dest))
    if not os.access(dest, os.W_OK | os.X_OK):
        raise InputError(f"{what} is not writable", str(dest))


def _prepare(dest: Path, what: str, kind: str, replace: bool = True) -> Path:
    dest = Path(dest)
    if replace:
        check_replaceable(dest, what, kind)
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
    (tmp / MARKER).write_text(f"insgnss run folder: {kind}\n")
    return tmp


@contextmanager
def run_folder(dest: Path, what: str = "output.dir", kind: str = "process") -> Iterator[Path]:
    """Yield a temporary folder to write a whole run of ``kind`` (process, calibrate) into; on
    success it replaces ``dest`` (refused up front when ``dest`` holds another kind's results)."""
    dest = Path(dest)
    tmp = _prepare(dest, what, kind)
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
    tmp = _prepare(dest, what, "batch", replace=False)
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


@contextmanager
def no_leftovers(dest: Path) -> Iterator[None]:
    """A run that fails leaves no folder it made: when ``dest`` did not exist before and holds only the
    trial cache (``.cache``) afterwards, it is removed with it."""
    dest = Path(dest)
    existed = dest.exists()
    try:
        yield
    except BaseException:
        if not existed and dest.is_dir() and {p.name for p in dest.iterdir()} <= {".cache"}:
            shutil.rmtree(dest, ignore_errors=True)
        raise
