"""HDF5 trial and solution files (docs/conventions.md).

Files are written to a temporary name in the destination folder and renamed when complete, so a
crash never leaves a partial file under the final name. Every dataset carries ``units`` (and
``frame`` where it applies); the root carries ``schema_version``, ``created_by`` and, per input,
its name, size and SHA-256. Writing the same groups twice gives identical datasets.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np

from insgnss_cli import __version__
from insgnss_cli.errors import InputError
from insgnss_cli.schema import GROUPS, SCHEMA_VERSION, Group


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


_RECORDS: dict[tuple, dict] = {}  # input_record per (file identity, size, modification time), this process


def input_record(path: Path) -> dict:
    """Name, size and SHA-256 of an input file, for the trial's provenance attributes.

    Kept for the process while the file's identity, size and modification time stay the same:
    ``process`` with text sources hashes its inputs for the cache key and ``convert`` again for
    the provenance (an 88 MB IMU text: 0.2 s each)."""
    p = Path(path)
    st = p.stat()
    key = (os.fspath(p.resolve()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    if key not in _RECORDS:
        _RECORDS[key] = {"name": p.name, "size": st.st_size, "sha256": sha256_file(p)}
    return dict(_RECORDS[key])


@contextmanager
def atomic_path(dest: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``dest``; rename it onto ``dest`` only if the block succeeds."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    clean_stale_temps(dest)
    fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.{os.getpid()}.", suffix=".tmp", dir=dest.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; final files get the usual permissions
    try:
        yield Path(tmp)
        os.replace(tmp, dest)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def clean_stale_temps(dest: Path) -> list[Path]:
    """Remove temporaries of ``dest`` left by a killed writer (``.NAME.<pid>.<random>.tmp`` whose
    process no longer runs); a live writer's temporary is left alone. Returns the removed paths."""
    dest = Path(dest)
    removed = []
    prefix = f".{dest.name}."
    try:
        entries = list(os.scandir(dest.parent))
    except OSError:
        return removed
    for e in entries:
        name = e.name
        if not (name.startswith(prefix) and name.endswith(".tmp")):
            continue
        pid_text = name[len(prefix):].split(".", 1)[0]
        if pid_text.isdigit() and pid_alive(int(pid_text)):
            continue
        try:
            os.unlink(e.path)
            removed.append(Path(e.path))
        except OSError:
            pass
    return removed


def pid_alive(pid: int) -> bool:
    """Whether a process of this id runs (ours counts; one we may not signal counts too)."""
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _attr_value(v: object) -> object:
    if isinstance(v, (dict, list, tuple)) and not (
        isinstance(v, (list, tuple)) and v and all(isinstance(x, (int, float)) for x in v)
    ):
        return json.dumps(v, sort_keys=True)
    return v


def write_groups(f: h5py.File, groups: dict[str, Group]) -> None:
    """Write groups into an open HDF5 file, with units/frame attributes from the schema."""
    for name in sorted(groups):
        g = groups[name]
        grp = f.require_group(name)
        for k, v in sorted(g.attrs.items()):
            grp.attrs[k] = _attr_value(v)
        for col, arr in g.columns.items():
            ds = grp.create_dataset(col, data=arr, **_storage(arr))
            _column_attrs(ds, name, col, g.attrs.get("_units", {}))


def _storage(arr: np.ndarray) -> dict:
    # Sensor samples (float mantissas) barely compress; only integer/flag columns are gzipped.
    compress = arr.size > 4096 and arr.dtype.kind in "iub"
    return {"compression": "gzip" if compress else None, "shuffle": compress}


def _column_attrs(ds: h5py.Dataset, group: str, col: str, units: dict) -> None:
    """A dataset's ``units`` (and ``frame``) from the schema, else from the group's ``_units``."""
    c = GROUPS.get(group, {}).get(col)
    if c is not None:
        ds.attrs["units"] = c.units
        if c.frame:
            ds.attrs["frame"] = c.frame
    elif col in units:
        ds.attrs["units"] = units[col]


class GroupAppender:
    """Rows added to one group of an open file as a run goes: datasets that grow (chunked by the
    first rows' count, their extent doubled when full: few resizes), cast to the schema's dtypes
    and with its units. :meth:`close` trims them to the rows written and checks the group complete."""

    def __init__(self, f: h5py.File, group: str) -> None:
        self.group, self.spec = group, GROUPS[group]
        self.grp = f.require_group(group)
        # per column: [dataset, rows written, extent, chunk rows, whole chunks written raw]
        self.columns: dict[str, list] = {}

    def append(self, columns: dict[str, np.ndarray]) -> None:
        for name, arr in columns.items():
            # KeyError: an undeclared column; contiguous: a whole block is one chunk written raw (a strided view,
            # e.g. sensor-error columns of the rows, cost h5py's selection path: 45% of a 1 h run's appending)
            a = np.ascontiguousarray(np.asarray(arr).astype(self.spec[name].dtype, copy=False))
            col = self.columns.get(name)
            if col is None:
                storage = _storage(a)
                ds = self.grp.create_dataset(name, shape=a.shape, maxshape=(None, *a.shape[1:]), dtype=a.dtype,
                                             chunks=(max(1, len(a)), *a.shape[1:]), **storage)
                _column_attrs(ds, self.group, name, {})
                col = self.columns[name] = [ds, 0, len(a), max(1, len(a)), storage["compression"] is None]
            ds, start, extent, chunk, raw = col
            stop = start + len(a)
            if stop > extent:
                col[2] = max(stop, 2 * extent)
                ds.resize(col[2], axis=0)
            if raw and len(a) == chunk and start % chunk == 0:
                ds.id.write_direct_chunk((start,) + (0,) * (a.ndim - 1), a)  # a whole chunk: no selection (speed)
            elif len(a):
                ds[start:stop] = a
            col[1] = stop

    def close(self) -> int:
        """The group's row count; every required column there, all of one length."""
        missing = [n for n, c in self.spec.items() if c.required and n not in self.columns]
        if missing:
            raise KeyError(f"{self.group}: missing columns {missing}")
        rows = {name: col[1] for name, col in self.columns.items()}
        if len(set(rows.values())) > 1:
            raise ValueError(f"{self.group}: columns of different lengths {rows}")
        for col in self.columns.values():
            if col[2] != col[1]:
                col[0].resize(col[1], axis=0)
                col[2] = col[1]
        return next(iter(rows.values()))


def replace_group(trial_path: Path, dest: Path, group: Group) -> Path:
    """The trial at ``trial_path`` with ``group`` added (an older one of its name replaced), written
    atomically to ``dest`` (the trial itself when the same path): what ``spp`` and ``rtk`` store."""
    import shutil

    with atomic_path(dest) as tmp:
        shutil.copyfile(trial_path, tmp)
        with h5py.File(tmp, "a") as f:
            if group.name in f:
                del f[group.name]
            write_groups(f, {group.name: group})
    return Path(dest)


def write_trial(dest: Path, groups: dict[str, Group], decode_report: dict, inputs: list[dict]) -> None:
    """Write a complete trial file atomically."""
    with atomic_path(dest) as tmp:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["created_by"] = f"insgnss {__version__}"
            f.attrs["kind"] = "trial"
            f.attrs["inputs"] = json.dumps(inputs, sort_keys=True)
            write_groups(f, groups)
            meta = f.require_group("meta")
            meta.create_dataset("decode_report", data=json.dumps(decode_report, sort_keys=True, default=str))


def _open(path: Path, kind: str) -> h5py.File:
    p = Path(path)
    if p.is_dir():
        raise InputError(f"is a directory, expected a {kind} .h5 file", str(p))
    if not p.exists():
        raise InputError("no such file", str(p))
    try:
        f = h5py.File(p, "r")
    except PermissionError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", str(p)) from None
    except OSError:
        raise InputError(f"not an HDF5 {kind} file (or a damaged/truncated one)", str(p)) from None
    try:
        found, version = f.attrs.get("kind"), int(f.attrs.get("schema_version", -1))
    except (TypeError, ValueError, OSError):
        f.close()
        raise InputError(f"HDF5 file has an unreadable schema_version (not an insgnss {kind}?)", str(p)) from None
    if isinstance(found, bytes):
        found = found.decode(errors="replace")
    if found != kind:
        f.close()
        raise InputError(f"HDF5 file is not an insgnss {kind} (attribute kind={found!r})", str(p))
    if version > SCHEMA_VERSION:
        f.close()
        raise InputError(f"written by a newer insgnss (schema {version})", str(p))
    return f


def _read_attrs(obj: h5py.HLObject) -> dict:
    out = {}
    for k, v in obj.attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        if isinstance(v, str) and v[:1] in "[{":
            try:
                v = json.loads(v)
            except json.JSONDecodeError:
                pass
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def read_groups(f: h5py.File) -> dict[str, Group]:
    """Every group of an open file with all its columns read (solution files, tests)."""
    out: dict[str, Group] = {}

    def visit(name: str, obj: h5py.HLObject) -> None:
        if isinstance(obj, h5py.Group) and name != "meta":
            cols = {k: v[()] for k, v in obj.items() if isinstance(v, h5py.Dataset)}
            if cols or obj.attrs:
                out[name] = Group(name, cols, _read_attrs(obj))

    f.visititems(visit)
    return out


class _LazyGroup(Group):
    """A trial group whose columns are read from the file on first use (:class:`Trial`): the
    attributes and the dataset shapes and dtypes are read when the trial is opened (and the time
    and observation-index columns, for the checks, then dropped); a column when it is first used."""

    def __init__(self, name: str, attrs: dict, shapes: dict[str, tuple], dtypes: dict[str, np.dtype],
                 loaded: dict[str, np.ndarray], path: Path) -> None:
        self.name, self.attrs, self.shapes, self.dtypes = name, attrs, shapes, dtypes
        self._loaded, self._path = loaded, path

    @property
    def columns(self) -> dict[str, np.ndarray]:
        missing = [c for c in self.shapes if c not in self._loaded]
        if missing:
            self._loaded.update(read_columns(self._path, self.name, missing))
        return self._loaded

    def __len__(self) -> int:
        shape = next(iter(self.shapes.values()), ())
        return shape[0] if shape else 0

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._loaded and key in self.shapes:
            self._loaded.update(read_columns(self._path, self.name, [key]))
        return self._loaded[key]

    def forget(self) -> None:
        """Drop the columns read so far (they are read again when used)."""
        self._loaded.clear()

    def read(self, columns: list[str] | None = None, step: int = 1) -> dict[str, np.ndarray]:
        """Columns (default: all) of every ``step``-th row, read from the file without keeping them."""
        names = list(self.shapes) if columns is None else [c for c in columns if c in self.shapes]
        if step <= 1:
            return {c: self[c] for c in names}
        held = {c: self._loaded[c][::step] for c in names if c in self._loaded}
        return {**held, **read_columns(self._path, self.name, [c for c in names if c not in held], step)}


def read_columns(path: Path, group: str, names: list[str], step: int = 1) -> dict[str, np.ndarray]:
    """Datasets of one group (every ``step``-th row), cast to the schema's dtypes."""
    spec = GROUPS.get(group, {})
    out = {}
    try:
        with h5py.File(path, "r") as f:
            for c in names:
                ds = f[group][c]
                out[c] = ds[()] if step <= 1 else ds[::step]
    except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        raise InputError(f"unreadable HDF5 content ({type(exc).__name__}: {exc})", f"{path}:/{group}") from None
    for c, a in out.items():
        if c in spec:
            out[c] = _cast(a, np.dtype(spec[c].dtype), f"{path}:/{group}/{c}")
    return out


def _cast(a: np.ndarray, want: np.dtype, where: str) -> np.ndarray:
    if want.kind == "f" and a.dtype.kind == "f":
        return a.astype(want, copy=False)
    if a.dtype == want:
        return a
    try:
        return a.astype(want)
    except (ValueError, TypeError, OverflowError):
        raise InputError(f"values of dtype {a.dtype} cannot be read as {want}", where) from None


# columns read when a trial is opened: what the data checks of validate_groups need
_EAGER = ("t", "offset", "count", "epoch")


def scan_groups(f: h5py.File, path: Path) -> dict[str, Group]:
    """The groups of an open trial, lazily: attributes, shapes and dtypes now, data on use."""
    out: dict[str, Group] = {}

    def visit(name: str, obj: h5py.HLObject) -> None:
        if isinstance(obj, h5py.Group) and name != "meta":
            sets = {k: v for k, v in obj.items() if isinstance(v, h5py.Dataset)}
            if sets or obj.attrs:
                eager = {k: v[()] for k, v in sets.items() if k in _EAGER}
                out[name] = _LazyGroup(name, _read_attrs(obj), {k: v.shape for k, v in sets.items()},
                                       {k: v.dtype for k, v in sets.items()}, eager, path)

    f.visititems(visit)
    return out


def _castable(have: np.dtype, want: np.dtype) -> bool:
    """Whether stored data of dtype ``have`` may stand for a schema column of dtype ``want``."""
    if want.kind == "S":
        return have.kind in "SU"
    if want.kind == "b":
        return have.kind in "bui"
    if want.kind in "iu":
        return have.kind in "biu"
    return have.kind in "biuf"


def _layout(g: Group) -> tuple[dict[str, tuple], dict[str, np.dtype]]:
    """Shapes and dtypes of a group's columns, without reading a lazy group's data."""
    if isinstance(g, _LazyGroup):
        return g.shapes, g.dtypes
    cols = {c: np.asarray(a) for c, a in g.columns.items()}
    return {c: a.shape for c, a in cols.items()}, {c: a.dtype for c, a in cols.items()}


def _column(g: Group, name: str) -> np.ndarray | None:
    return g[name] if name in _layout(g)[0] else None


def validate_groups(groups: dict[str, Group], where: str) -> None:
    """Check every schema group read from a file; InputError naming the dataset otherwise.

    Required columns present, dtypes castable (read columns cast to the schema's), widths, equal
    lengths, time columns ``t`` finite and non-decreasing, /gnss/epochs consistent with /gnss/obs
    (and /base/epochs with /base/obs).
    """
    for name, g in groups.items():
        spec = GROUPS.get(name)
        shapes, dtypes = _layout(g)
        if spec is None or not shapes:
            continue  # not a schema group, or attribute-only (written by another tool): nothing to read
        missing = [c for c, col in spec.items() if col.required and c not in shapes]
        if missing:
            raise InputError(f"dataset missing (the trial is damaged; convert again): {', '.join(missing)}",
                             f"{where}:/{name}")
        n = None
        held = g._loaded if isinstance(g, _LazyGroup) else g.columns
        for c, shape in shapes.items():
            col = spec.get(c)
            ds = f"{where}:/{name}/{c}"
            if col is None:
                continue
            want = np.dtype(col.dtype)
            if not _castable(dtypes[c], want):
                raise InputError(f"dtype {dtypes[c]} does not fit the schema's {want}", ds)
            shape_ok = (len(shape) == 2 and shape[1] == col.width) if col.width else len(shape) == 1
            if not shape_ok:
                expect = f"(N, {col.width})" if col.width else "(N,)"
                raise InputError(f"shape {shape}, expected {expect}", ds)
            if n is None:
                n, first = shape[0], c
            elif shape[0] != n:
                raise InputError(f"{shape[0]} rows but /{name}/{first} has {n}", ds)
            if c in held:
                held[c] = _cast(np.asarray(held[c]), want, ds)
        t = held.get("t")
        if t is not None and len(t):
            ds = f"{where}:/{name}/t"
            bad = ~np.isfinite(t)
            if bad.any():
                raise InputError(f"{int(bad.sum())} non-finite time tags (first at row {int(np.argmax(bad))})", ds)
            back = np.flatnonzero(np.diff(t) < 0)
            if back.size:
                raise InputError(f"time goes backwards at row {int(back[0]) + 1} ({back.size} times)", ds)
    for rx in ("gnss", "base"):  # the rover's observations and a base station's (the same layout)
        obs, ep = groups.get(f"{rx}/obs"), groups.get(f"{rx}/epochs")
        if obs is None or ep is None or not len(obs) or not len(ep):
            continue
        off, cnt = _column(ep, "offset"), _column(ep, "count")
        if off is not None and cnt is not None and len(off):
            if (off < 0).any() or (cnt < 0).any() or int((off + cnt).max()) > len(obs):
                raise InputError(f"offsets/counts point outside /{rx}/obs ({len(obs)} rows)", f"{where}:/{rx}/epochs")
        e = _column(obs, "epoch")
        if e is not None and len(e) and (int(e.min()) < 0 or int(e.max()) >= len(ep)):
            raise InputError(f"epoch index outside /{rx}/epochs ({len(ep)} rows)", f"{where}:/{rx}/obs/epoch")


class _Released(Group):
    """A group whose data the run has dropped (Trial.release): using it again is an internal bug."""

    def __init__(self, name: str, where: str) -> None:
        super().__init__(name, {}, {"released": True})
        self.where = where

    def __getitem__(self, key: str) -> np.ndarray:
        raise RuntimeError(f"/{self.name} of {self.where} was released after use (internal error)")


class Trial:
    """A trial read from HDF5: ``groups`` by name, ``decode_report``, ``inputs`` and root attrs.

    Every schema group is validated on opening (:func:`validate_groups`: layout, time columns,
    observation index), so a damaged trial is an InputError naming the dataset, never a traceback
    later; the other columns are read when first used (:class:`_LazyGroup`: a run holds only what
    it uses, and a fast reference can be read thinned, :meth:`Trial.read`).
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        where = str(self.path)
        with _open(self.path, "trial") as f:
            try:
                self.attrs = _read_attrs(f)
                self.groups = scan_groups(f, self.path)
                rep = f["meta/decode_report"][()] if "meta/decode_report" in f else b"{}"
            except (OSError, KeyError, ValueError, TypeError, RuntimeError) as exc:
                raise InputError(f"unreadable HDF5 content ({type(exc).__name__}: {exc})", where) from None
        try:
            if isinstance(rep, np.ndarray) or not isinstance(rep, (bytes, str)):
                raise ValueError("not a string")
            self.decode_report = json.loads(rep.decode() if isinstance(rep, bytes) else rep)
            if not isinstance(self.decode_report, dict):
                raise ValueError("not a JSON object")
        except (ValueError, UnicodeDecodeError) as exc:
            raise InputError(f"not JSON ({exc})", f"{where}:/meta/decode_report") from None
        inputs = self.attrs.get("inputs", [])
        self.inputs = inputs if isinstance(inputs, list) else []
        # results a run derives from this trial (observation selection, datum offset), keyed by the
        # settings they depend on: computed once per trial object, gone with it
        self.derived: dict = {}
        validate_groups(self.groups, where)
        for g in self.groups.values():  # what the checks read is read again when used
            g.forget()

    def release(self, name: str) -> None:
        """Drop a group's data once the run holds what it needs of it (memory); a later access says so."""
        if name in self.groups:
            self.groups[name] = _Released(name, str(self.path))

    def read(self, name: str, columns: list[str] | None = None, step: int = 1) -> dict[str, np.ndarray]:
        """Columns of a group (default: all), every ``step``-th row: a fast reference thinned to the
        output rate is read as such, never whole."""
        g = self[name]
        return g.read(columns, step) if isinstance(g, _LazyGroup) else {
            c: np.asarray(a)[::step] for c, a in g.columns.items() if columns is None or c in columns}

    def __contains__(self, name: str) -> bool:
        return name in self.groups

    def __getitem__(self, name: str) -> Group:
        if name not in self.groups:
            raise InputError(f"trial has no /{name} group", str(self.path))
        return self.groups[name]
