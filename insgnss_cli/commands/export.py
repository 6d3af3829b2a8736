"""``insgnss export``: a run's solution as KML, GeoJSON, RTKLIB ``.pos`` or CSV (docs/export-formats.md);
a trial's observations as RINEX: :mod:`insgnss_cli.commands.export_rinex`.

The source is a run folder (its ``solution.h5``) or a ``solution.h5`` itself. Which solution:

* ``forward`` — group ``/forward`` when the file has one (smoothed runs), else ``/solution``;
* ``smoothed`` — group ``/solution`` when the root attribute ``smoothed`` is true, else an error;
* default (``None``) — smoothed when the file holds it, else forward.

KML and GeoJSON are decimated to at most :data:`MAX_MAP_POINTS` epochs (:func:`decimation`);
``.pos`` and CSV carry every epoch. The writers are in :mod:`insgnss_cli.encode`. Outputs are written
atomically (:func:`store.atomic_path`).
"""

from __future__ import annotations

import os
from pathlib import Path

from insgnss_cli.encode.maps import MAX_MAP_POINTS, write_geojson, write_kml
from insgnss_cli.encode.pos import write_csv, write_pos
from insgnss_cli.encode.track import read_track, solution_file
from insgnss_cli.errors import InputError

FORMATS = ("kml", "geojson", "pos", "csv")  # of a solution; a trial exports as "rinex" (export_rinex.py)
SUFFIXES = {".kml": "kml", ".geojson": "geojson", ".json": "geojson", ".pos": "pos", ".csv": "csv"}


# ---------------------------------------------------------------------------------------------


def format_from_suffix(out: Path) -> str:
    """Export format named by the output's suffix (.kml, .geojson/.json, .pos, .csv)."""
    fmt = SUFFIXES.get(Path(out).suffix.lower())
    if fmt is None:
        raise InputError(f"cannot tell the format from the suffix (give --format {'|'.join(FORMATS)})", str(out))
    return fmt


def _check_out(src_file: Path, out: Path) -> None:
    if str(out).endswith(os.sep) or out.is_dir():
        raise InputError("is a directory, expected an output file name", str(out))
    if out.exists() and out.resolve() == src_file.resolve():
        raise InputError("output would overwrite the source solution file", str(out))
    if out.suffix.lower() == ".h5":
        raise InputError("output must not be an .h5 file (export writes text formats)", str(out))


def export_solution(src: Path, fmt: str, solution: str | None, out: Path,
                    max_points: int = MAX_MAP_POINTS) -> dict:
    """Write the chosen solution of run folder / solution file ``src`` as ``fmt`` to ``out``.

    Returns a summary: format, solution, group, rows (epochs in the file), rows_written (points in
    KML/GeoJSON, epochs in pos/csv), t_start/t_end (GPS s), span_s, bytes and per-format extras.
    """
    fmt = str(fmt).lower()
    if fmt not in FORMATS:
        raise InputError(f"unknown export format {fmt!r} (known: {', '.join(FORMATS)})")
    out_s = os.fspath(out)
    out = Path(out)
    if out_s.endswith(("/", os.sep)):
        raise InputError("is a directory, expected an output file name", out_s)
    src_file = solution_file(Path(src))
    _check_out(src_file, out)
    track = read_track(src_file, solution)
    if fmt == "kml":
        extra = write_kml(track, out, max_points)
    elif fmt == "geojson":
        extra = write_geojson(track, out, max_points)
    elif fmt == "pos":
        extra = write_pos(track, out)
    else:
        extra = write_csv(track, out)
    written = extra.pop("points", len(track))
    t0, t1 = float(track.t[0]), float(track.t[-1])
    return {"format": fmt, "solution": track.name, "group": track.group, "source": str(track.source),
            "out": str(out), "rows": len(track), "rows_written": int(written), "t_start": t0, "t_end": t1,
            "span_s": t1 - t0, "bytes": out.stat().st_size, **extra}
