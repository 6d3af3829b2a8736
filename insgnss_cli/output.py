"""Outputs of one run in ``output.dir``: solution.h5, report.json, report.md, report.html (with the
decimated series of its plots in plotdata.json), plots/*.png."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from insgnss_cli import __version__
from insgnss_cli.config import Config
from insgnss_cli.errors import InputError
from insgnss_cli.estimation.loop import LoopOutput
from insgnss_cli.evaluate.health import assess
from insgnss_cli.evaluate.metrics import errors_vs_reference, outage_drift, visibility_windows_report
from insgnss_cli.evaluate.plotdata import PLOTDATA_FILE, error_plots, plot_data, write_plot_data
from insgnss_cli.evaluate.report import build_report, complete_report, to_json_safe, write_report
from insgnss_cli.schema import SYSTEM_NAMES, make_group
from insgnss_cli.store import GroupAppender, Trial, read_columns, write_groups
from insgnss_cli.timing import process_uptime_s


@dataclass
class Results:
    report: dict
    out_dir: Path
    solution: Mapping[str, np.ndarray]  # the run's solution columns (read from solution.h5 when asked for)
    files: list[Path] = field(default_factory=list)


class SolutionFile:
    """solution.h5 written as the run goes: group ``solution`` (the smoothed solution when there is
    one, else the forward one), group ``forward`` (the forward run, only when smoothed), the
    innovations, the config; root attribute ``smoothed`` says which. Each solution is written
    when it is ready (a forward-only one block by block as the filter makes it: :meth:`append`),
    so that the run holds one at a time (memory), and read back a column at a time (:meth:`columns`)."""

    def __init__(self, path: Path, config_text: str, attrs: dict, smoothed: bool) -> None:
        self.path = Path(path)
        self.f = h5py.File(self.path, "w")
        self.f.attrs["kind"] = "solution"
        self.f.attrs["created_by"] = f"insgnss {__version__}"
        self.f.attrs["config"] = config_text
        self.f.attrs["smoothed"] = smoothed
        self.appending: dict[str, GroupAppender] = {}
        for k, v in attrs.items():
            self.f.attrs[k] = json.dumps(v, default=str) if isinstance(v, (dict, list)) else v

    def write(self, group: str, columns: dict) -> None:
        write_groups(self.f, {group: make_group(group, {}, **columns)})

    def append(self, group: str, columns: dict) -> None:
        """Rows added to a group written as the run goes (store.GroupAppender)."""
        if group not in self.appending:
            self.appending[group] = GroupAppender(self.f, group)
        self.appending[group].append(columns)

    def end(self, group: str) -> int:
        """The row count of a group written by :meth:`append`, checked complete."""
        return self.appending.pop(group).close()

    def columns(self, group: str) -> FileColumns:
        """A group written before, its columns read as they are asked for (:class:`FileColumns`)."""
        self.f.flush()
        return FileColumns.of_group(self.f[group])

    def write_innovations(self, innovations: dict) -> None:
        if len(innovations.get("t", [])):
            inn = dict(innovations)
            inn["kind"] = np.asarray(inn["kind"], dtype="S8")
            self.write("solution/innovations", inn)

    def close(self) -> None:
        self.f.close()


class FileColumns(Mapping):
    """The columns of a solution-file group, each read when first asked for and kept: the evaluation
    and the plots read what they take, not the whole solution (memory). ``names()`` lists them,
    ``read(name)`` reads one: from the open file during the run (:meth:`of_group`), from the closed
    one in output.dir for the Results (:meth:`of_file`: the command line takes none of them, and
    reading the whole solution back cost time and memory, a 4 h run with 200 Hz output rows over 1 GB)."""

    def __init__(self, names: Callable[[], list[str]], read: Callable[[str], np.ndarray]) -> None:
        self._list, self._load = names, read
        self._names: list[str] | None = None
        self._read: dict[str, np.ndarray] = {}

    @classmethod
    def of_group(cls, group: h5py.Group) -> FileColumns:
        return cls(lambda: _datasets(group), lambda name: group[name][()])

    @classmethod
    def of_file(cls, path: Path, group: str) -> FileColumns:
        def names() -> list[str]:
            with h5py.File(path, "r") as f:
                return _datasets(f[group])

        return cls(names, lambda name: read_columns(path, group, [name])[name])

    def _columns(self) -> list[str]:
        if self._names is None:
            self._names = self._list()
        return self._names

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._read:
            if name not in self._columns():
                raise KeyError(name)
            self._read[name] = self._load(name)
        return self._read[name]

    def __contains__(self, name: object) -> bool:
        return name in self._columns()

    def __iter__(self) -> Iterator[str]:
        return iter(self._columns())

    def __len__(self) -> int:
        return len(self._columns())


def _datasets(group: h5py.Group) -> list[str]:
    return [k for k, v in group.items() if isinstance(v, h5py.Dataset)]


SMOOTHED_FIELDS = ("rms", "max", "p95", "outages", "outage_horizontal_drift_rms_m", "nees", "evaluation")
# what plots.plot_smoother_qc takes of the forward run
QC_COLUMNS = ("t", "lat", "lon", "h", "roll", "pitch", "heading")


def _evaluate(solution: dict, reference: dict | None, cfg: Config, t0: float, windows_abs: list,
              warnings: list[str]):
    """Errors against the reference (None without one or without overlap: said in ``warnings``)
    and outage drifts."""
    errors = None
    if reference is not None:
        try:
            errors = errors_vs_reference(solution, reference, cfg.output.reference_lever_arm_m)
        except InputError as exc:
            t = np.asarray(reference["t"], dtype=float)
            span = f"reference {t[0]:.3f} … {t[-1]:.3f} s" if len(t) else "reference empty"
            warnings.append(f"{exc} ({span}, solution {solution['t'][0]:.3f} … "
                            f"{solution['t'][-1]:.3f} s GPS): no error statistics")
    declared = getattr(cfg.reference, "height", "ellipsoidal") == "msl" or cfg.gnss.height == "msl"
    if errors is not None and not declared and not any(w.startswith("height:") for w in warnings):
        note = height_datum_note(errors.pos_enu[:, 2])  # once per run (the first solution evaluated)
        if note is not None:
            warnings.append(note)
    return errors, (outage_drift(errors, windows_abs) if errors is not None else [])


# a constant Up error this large, with a scatter this small beside it, is a height datum
# (MSL against ellipsoidal: |N| ≤ 107 m on Earth), not a filter error
DATUM_OFFSET_MIN_M = 3.0
DATUM_OFFSET_MAX_M = 110.0


def height_datum_note(up_error_m: np.ndarray) -> str | None:
    """A warning when solution − reference heights differ by a constant of a geoid undulation's size
    (one of the two is above mean sea level), None otherwise."""
    up = np.asarray(up_error_m, dtype=float)
    up = up[np.isfinite(up)]
    if len(up) < 10:
        return None
    mean, scatter = float(np.mean(up)), float(np.std(up))
    if not (DATUM_OFFSET_MIN_M <= abs(mean) <= DATUM_OFFSET_MAX_M and scatter < 0.2 * abs(mean)):
        return None
    return (f"height: the solution sits a constant {mean:+.1f} m (scatter {scatter:.1f} m) from the reference, the "
            "size of a geoid undulation: one of them has heights above mean sea level (MSL), the other ellipsoidal — "
            "declare an MSL reference with reference.height: msl and an MSL GNSS input with gnss.height: msl")


class RunOutputs:
    """The run folder of ``process`` (rundir.run_folder: complete or absent), filled in data-flow
    order so that the run holds one solution at a time (memory): :meth:`write_forward` writes the
    forward solution as soon as it exists, :meth:`add_smoothed` evaluates and writes the smoothed
    one, :meth:`add_forward` evaluates the forward one (read back from the file when smoothed),
    :meth:`finish` writes the report, plots and HTML. ``reference`` is set by the caller before
    the evaluations (it is read after the filter loop)."""

    def __init__(self, cfg: Config, config_text: str, out: Path, t0: float, windows_s: list, layout,
                 smoothing: bool, config_path: Path | None = None) -> None:
        self.cfg, self.out, self.t0, self.layout, self.smoothing = cfg, Path(out), t0, layout, smoothing
        self.reference: dict | None = None
        self.warnings: list[str] = []  # report.json warnings (what was dropped or doubted)
        self.windows_abs = [(t0 + a, t0 + b) for a, b in windows_s]
        self.filter_info = {"kind": cfg.filter.kind, "coupling": cfg.filter.coupling, "states": cfg.filter.states}
        if cfg.filter.kind == "ukf":
            self.filter_info["ukf"] = cfg.filter.ukf.model_dump()
        if layout.consider:  # Schmidt-Kalman consider blocks carried in P (estimation/states.py)
            self.filter_info["consider_states"] = sorted(layout.consider)
        attrs = {"report_filter": self.filter_info, "layout": {k: [v.start, v.stop] for k, v in layout.blocks.items()}}
        if config_path is not None:  # named on report.html's first screen
            attrs["config_path"] = str(config_path)
        self.file = SolutionFile(self.out / "solution.h5", config_text, attrs, smoothing)
        self.forward: dict = {}  # what is kept of each solution for the report and plots
        self.smoothed: dict | None = None
        self.plotdata: dict | None = None  # report.html's series of the final solution (plotdata.py)

    def write_forward(self, solution: dict) -> None:
        """Write the forward solution (group ``forward`` when smoothed: then it is not kept)."""
        self._check_rows(len(solution["t"]))
        self.file.write(self._forward_group(), solution)
        self.forward["solution"] = None if self.smoothing else solution

    def append_forward(self, rows: dict) -> None:
        """Rows of the forward solution as the filter makes them (written, not kept: memory); the
        columns that take the whole run follow in :meth:`end_forward`."""
        self.file.append(self._forward_group(), rows)

    def end_forward(self, columns: dict) -> None:
        """The forward solution written by :meth:`append_forward` completed with ``columns`` (read
        back at :meth:`add_forward`)."""
        group = self._forward_group()
        self.file.append(group, columns)
        self._check_rows(self.file.end(group))
        self.forward["solution"] = None

    def _forward_group(self) -> str:
        return "forward" if self.smoothing else "solution"

    def _check_rows(self, n: int) -> None:
        if n < 2:  # output.rate_hz below one row per run: nothing to evaluate, plot or interpolate
            raise InputError(f"{n} solution row(s) at {self.cfg.output.rate_hz:g} Hz; the run needs at least 2 "
                             f"(raise output.rate_hz)", "output.rate_hz")

    def add_smoothed(self, solution: dict) -> None:
        """Evaluate and write the smoothed solution (read back at :meth:`finish`)."""
        cfg = self.cfg
        errors, drifts = _evaluate(solution, self.reference, cfg, self.t0, self.windows_abs, self.warnings)
        self.file.write("solution", solution)
        self.plotdata = {**self._plot_data(solution, errors), "solution": "smoothed"}
        s_report = build_report(self.filter_info, errors, drifts, {}, t0=self.t0, skip_s=cfg.output.skip_s)
        self.smoothed = {"report": {k: s_report[k] for k in SMOOTHED_FIELDS},
                         "visibility": visibility_windows_report(cfg.gnss.visibility, errors, self.t0),
                         "errors": errors if cfg.output.plots else None}

    def add_forward(self, loop: LoopOutput) -> None:
        """Evaluate the forward solution and write the innovations; keep its report part (and the
        solution and its errors only where plots or the returned Results need them)."""
        cfg = self.cfg
        solution = self.forward["solution"]
        if solution is None:  # smoothed, or written as the filter went: read as asked for (memory)
            solution = self.file.columns(self._forward_group())
        errors, drifts = _evaluate(solution, self.reference, cfg, self.t0, self.windows_abs, self.warnings)
        if self.smoothed is None:
            self.plotdata = {**self._plot_data(solution, errors), "solution": "forward"}
        elif errors is not None and self.plotdata is not None:  # the forward run's drift, drawn under the smoothed
            spans = self.windows_abs + self._visibility_abs()
            self.plotdata["forward_horizontal"] = error_plots(errors, self.t0, spans)["horizontal"]
        self.file.write_innovations(loop.innovations)
        innovations = loop.innovations if len(loop.innovations.get("t", [])) else None
        report = build_report(self.filter_info, errors, drifts, {}, t0=self.t0, skip_s=cfg.output.skip_s,
                              innovations=innovations)
        if report.get("reasons"):  # output.skip_s past the end: say so once, not only in every cell
            self.warnings.append(report["reasons"]["rms"])
        report["health"] = to_json_safe(assess(report.get("innovations"), solution, loop.gating,
                                                cfg.imu.mounting_rpy_deg))
        report["visibility_windows"] = visibility_windows_report(cfg.gnss.visibility, errors, self.t0)
        report["reference_available"] = errors is not None
        if self.smoothed is not None:
            report["smoothed"] = self.smoothed["report"]
            for row, s_row in zip(report["visibility_windows"], self.smoothed["visibility"], strict=True):
                row["horizontal_rms_smoothed_m"] = s_row["horizontal_rms_m"]
        plots = cfg.output.plots
        qc = {k: solution[k] for k in QC_COLUMNS} if self.smoothing and plots else None
        self.forward = {"report": report, "solution": qc if self.smoothing else solution,
                        "errors": errors if plots and not self.smoothing else None}

    def _visibility_abs(self) -> list[tuple[float, float]]:
        return [(self.t0 + w.start_s, self.t0 + w.end_s) for w in self.cfg.gnss.visibility]

    def _plot_data(self, solution: dict, errors) -> dict:
        return plot_data(solution, errors, self.t0, self.windows_abs, self._visibility_abs())

    def finish(self, trial: Trial, loop: LoopOutput, alignment: dict, gnss_info: dict, imu_info: dict,
               timing: dict, estimated_of: Callable[[dict], dict | None],
               carrier: dict | None = None) -> tuple[dict, dict, list[Path]]:
        """Report (json/md/html), plots and run hash: (report, the run's solution, files written).
        ``estimated_of(solution)``: report.estimated of the run's solution."""
        cfg, fwd, sm = self.cfg, self.forward, self.smoothed
        # the run's solution read as asked for: from the open file, then from output.dir for the Results
        final = self.file.columns("solution") if sm is not None else fwd["solution"]
        command_s = process_uptime_s()
        timing = {**timing, "realtime_factor": timing["data_s"] / timing["wall_s"] if timing["wall_s"] > 0 else None,
                  "threads": loop.threads, "command_s": command_s,
                  "command_realtime_factor": timing["data_s"] / command_s if command_s else None}
        report = fwd["report"]
        report["filter"]["state_count"] = self.layout.n  # estimated + consider + one ISB per extra GNSS
        report["filter"]["isb_systems"] = [SYSTEM_NAMES[x] for x in self.layout.isb_systems]
        estimated = estimated_of(final)
        if estimated is not None:  # filter.estimate: final value ± σ of each estimated parameter (pipeline)
            report["filter"]["estimate"] = list(cfg.filter.estimate)
            report["estimated"] = estimated
        report = complete_report(report, timing, {"alignment": alignment, "gnss": gnss_info, "imu": imu_info,
                                                  "update_counts": loop.gating, "updates": loop.updates,
                                                  "trial": str(trial.path),
                                                  "warnings": list(dict.fromkeys(self.warnings)),
                                                  **({"carrier": carrier} if carrier is not None else {})})
        out = self.out
        files = [out / "solution.h5", *write_report(report, out)]
        if cfg.output.plots:
            from insgnss_cli.evaluate.plots import plot_run, plot_smoother_qc

            files += plot_run(final, self.reference, (sm or fwd)["errors"], loop.innovations, self.windows_abs,
                              out / "plots", t0=self.t0)
            if sm is not None:
                files.append(plot_smoother_qc(fwd["solution"], final, self.windows_abs, out / "plots", t0=self.t0))
        self.file.close()  # report.html reads and hashes it
        if isinstance(final, FileColumns):  # the columns read so far let go (memory)
            if fwd["solution"] is final:
                fwd["solution"] = None
            final = None
        from insgnss_cli.evaluate.html import write_html_report

        if self.plotdata is not None:
            files.append(write_plot_data(self.plotdata, out / PLOTDATA_FILE))
        files.append(write_html_report(out, "process"))
        files.append(write_run_hash(cfg, out))
        if final is None:
            final = FileColumns.of_file(Path(cfg.output.dir) / "solution.h5", "solution")
        return report, final, files


def write_run_hash(cfg: Config, out: Path) -> Path:
    """``run_hash.txt`` (:func:`runhash.run_hash`: config content, input hashes, version) in the run
    folder, so that ``compare`` and ``score`` reuse a run of ``process`` with the same config
    (:func:`runhash.current_report`)."""
    from insgnss_cli.runhash import RUN_HASH_FILE, run_hash

    path = Path(out) / RUN_HASH_FILE
    path.write_text(run_hash(cfg) + "\n", encoding="utf-8")
    return path


def load_report(out_dir: Path) -> dict:
    with open(Path(out_dir) / "report.json") as f:
        return json.load(f)

