"""``insgnss score BATCH.yaml``: every config on every trial, each report checked against thresholds.

The batch file (paths relative to it)::

    trials:                      # trial .h5 paths or globs, or mappings of sources (as a config's trial:)
      - data/*.h5
      - {name: sample, novatel: [sample_logs/receiver.gps, sample_logs/span.gps], adis: sample_logs/imu.adis}
    configs: [configs/demo.yaml, configs/ekf-tc-17.yaml]   # each run with trial=<that trial>
    thresholds:                  # metric path (dotted report.json keys), optional [index], <= < >= >, number
      - rms.position_enu_m[0] <= 1.0
      - rms.attitude_deg.heading < 1
      - outage_horizontal_drift_rms_m <= 5
    overrides: ["gnss.outages=[[333, 363]]"]   # --set overrides for every run (optional)
    output_dir: score_out        # runs in <output_dir>/<trial>/<config>/; scorecard files here
    junit: junit.xml             # JUnit XML file name, relative to output_dir
    plots: false                 # per-run plots (off by default: scoring needs the numbers only)

Writes ``scorecard.json``, ``scorecard.md`` and the JUnit XML (one testcase per trial × config ×
threshold, a testsuite per run; a run that fails is a failed case per threshold, with its one-line
error). Everything in them is deterministic except the ``wall_s`` / ``time`` timings.
"""

from __future__ import annotations

import glob
import math
import operator
import os
import time
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated

from pydantic import AfterValidator, BaseModel, ConfigDict, Field
from rich.console import Console

from insgnss_cli.commands.batch import Job, Outcome, run_jobs, with_values
from insgnss_cli.config import Config, TrialSources, resolve_paths
from insgnss_cli.errors import InputError
from insgnss_cli.evaluate.report import report_value, to_json_safe
from insgnss_cli.evaluate.thresholds import split_threshold
from insgnss_cli.runhash import trial_files
from insgnss_cli.store import atomic_path
from insgnss_cli.yamlio import load_model

OPERATORS = {"<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt}


# ---------------------------------------------------------------------------------------------
# thresholds


@dataclass(frozen=True)
class Check:
    threshold: str
    value: float | None
    passed: bool
    message: str


@dataclass(frozen=True)
class Threshold:
    """``path[index] op limit``, e.g. ``rms.position_enu_m[0] <= 1.0``."""

    text: str
    path: str
    index: int | None
    op: str
    limit: float

    @property
    def metric(self) -> str:
        return self.path if self.index is None else f"{self.path}[{self.index}]"

    def value(self, report: dict) -> float | None:
        """The metric's number in a report (None when absent, null or not a number)."""
        try:
            v = report_value(report, self.path)
            v = v[self.index] if self.index is not None else v
        except (KeyError, ValueError, IndexError, TypeError):
            return None
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        return float(v) if ok else None

    def check(self, report: dict) -> Check:
        v = self.value(report)
        if v is None:
            stat = self.path.split(".")[0] in STATISTIC_KEYS
            present = _present(report, self.path)
            if present and stat and not (report.get("evaluation") or {}).get("epochs"):
                why = "no reference: the run had no epochs to compare with a reference trajectory"
            elif present:
                why = "is null or not a number in report.json"
            else:
                why = "no such metric in report.json"
            return Check(self.text, None, False, f"{self.metric}: {why}")
        passed = OPERATORS[self.op](v, self.limit)
        verdict = "meets" if passed else "fails"
        return Check(self.text, v, passed, f"{self.metric} = {v:.6g} {verdict} {self.op} {self.limit:g}")


# Top-level report.json keys besides the error statistics (evaluate.report.build_report); extend
# when the report gains a block, or thresholds on it are refused up front as "no such metric".
REPORT_KEYS = ("filter", "outages", "outage_horizontal_drift_rms_m", "timing", "nees", "evaluation",
               "innovations", "gating", "health", "alignment", "gnss", "smoother", "smoothed", "visibility_windows",
               "update_counts", "updates", "imu", "reference_available")
# what report.json's ``smoothed`` block holds (output.SMOOTHED_FIELDS)
SMOOTHED_KEYS = ("rms", "max", "p95", "outages", "outage_horizontal_drift_rms_m", "nees", "evaluation")
STATISTIC_KEYS = ("rms", "max", "p95")


def _present(report: dict, path: str) -> bool:
    node: object = report
    for part in path.split("."):
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list):
            return True
        else:
            return False
    return True


def metric_problem(path: str, index: int | None) -> str | None:
    """Why a threshold's metric can never exist in a report.json (None when it may)."""
    from insgnss_cli.evaluate.report import COMPONENTS, QUANTITIES

    parts = path.split(".")
    top = parts[0]
    if top == "smoothed" and len(parts) > 1:  # the smoothed run's fields: smoothed.rms.position_enu_m
        if parts[1] not in SMOOTHED_KEYS:
            return f"no such metric {path!r}: smoothed holds {', '.join(SMOOTHED_KEYS)}"
        return metric_problem(".".join(parts[1:]), index)
    if top in STATISTIC_KEYS:
        if len(parts) < 2 or parts[1] not in QUANTITIES:
            return (f"no such metric {path!r}: {top}.<quantity> with quantity one of "
                    f"{', '.join(QUANTITIES)}")
        comps = COMPONENTS.get(parts[1])
        if len(parts) > 3 or (len(parts) == 3 and (comps is None or parts[2] not in comps)):
            return f"no such metric {path!r}: {parts[1]} has " + (
                f"components {', '.join(comps)}" if comps else "no components")
        if index is not None and (comps is None or len(parts) == 3 or index >= len(comps)):
            return f"no such metric {path}[{index}]: index out of range"
        return None
    if top not in REPORT_KEYS:
        return (f"no such metric {path!r} (report.json has {', '.join(STATISTIC_KEYS)}.<quantity>, "
                f"{', '.join(REPORT_KEYS[:6])}, ...)")
    return None


def parse_threshold(text: str) -> Threshold:
    """Parse ``metric[index] op number`` (no eval); ValueError with the expected form otherwise."""
    return Threshold(" ".join(text.split()), *split_threshold(text))


# ---------------------------------------------------------------------------------------------
# the batch file


def _valid_threshold(text: str) -> str:
    t = parse_threshold(text)
    why = metric_problem(t.path, t.index)
    if why:
        raise ValueError(why)
    return text


class SourcesTrial(TrialSources):
    """A trial given as its sources (as a config's ``trial:``), with an optional name."""

    name: str | None = None


class Batch(BaseModel):
    model_config = ConfigDict(extra="forbid")

    trials: list[str | SourcesTrial] = Field(min_length=1)
    configs: list[Path] = Field(min_length=1)
    thresholds: list[Annotated[str, AfterValidator(_valid_threshold)]] = Field(min_length=1)
    overrides: list[str] = Field(default_factory=list)
    output_dir: Path = Path("score_out")
    junit: Path = Path("junit.xml")
    plots: bool = False

    def out_dir(self, folder: Path) -> Path:
        return self.output_dir if self.output_dir.is_absolute() else folder / self.output_dir


@dataclass(frozen=True)
class TrialSpec:
    """A trial's name (its folder in output_dir) and its config ``trial:`` value (absolute paths)."""

    name: str
    value: str | dict


def _glob(entry: str, folder: Path, where: str) -> list[Path]:
    pattern = Path(entry) if Path(entry).is_absolute() else folder / entry
    if glob.has_magic(entry):
        found = sorted(Path(p) for p in glob.glob(str(pattern), recursive=True))
        if not found:
            raise InputError(f"trials: no file matches {entry!r}", where)
        return found
    if not pattern.is_file():
        raise InputError(f"trials: no such file {str(pattern)!r}", where)
    return [pattern]


def _unique(names: list[str], what: str, where: str) -> None:
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{what}: two named {dup[0]!r}, give them distinct names", where)


def resolve_trials(batch: Batch, folder: Path, where: str) -> list[TrialSpec]:
    """Trial files (globs expanded, sorted, de-duplicated) named by their path below the common
    folder; source trials by their ``name`` or their first file's folder."""
    patterns = [e for e in batch.trials if isinstance(e, str)]
    files = list(dict.fromkeys(p.resolve() for e in patterns for p in _glob(e, folder, where)))
    base = Path(os.path.commonpath([p.parent for p in files])) if files else folder
    specs = [TrialSpec(str(p.relative_to(base).with_suffix("")), str(p)) for p in files]
    for e in (e for e in batch.trials if not isinstance(e, str)):
        cfg = resolve_paths(Config(trial=TrialSources(**e.model_dump(exclude={"name"}))), folder)
        inputs = trial_files(cfg)
        if not inputs:
            raise InputError("trials: a trial given as sources needs input files (novatel, adis, ...)", where)
        specs.append(TrialSpec(e.name or inputs[0].parent.name, cfg.trial.model_dump(mode="json", exclude_none=True)))
    _unique([s.name for s in specs], "trials", where)
    return specs


# ---------------------------------------------------------------------------------------------
# running


@dataclass(frozen=True)
class Case:
    """One run of the batch: a config on a trial."""

    trial: str
    config: str
    job: Job
    out_dir: Path


def plan(batch: Batch, folder: Path, where: str) -> list[Case]:
    """Every config on every trial (trial-major order); configs are validated here (InputError)."""
    from insgnss_cli.config import load_config

    trials = resolve_trials(batch, folder, where)
    paths = [p if p.is_absolute() else folder / p for p in batch.configs]
    _unique([p.stem for p in paths], "configs", where)
    loaded = [(p, load_config(p, batch.overrides)[1]) for p in paths]
    out = batch.out_dir(folder)
    cases = []
    for t in trials:
        for path, data in loaded:
            run_dir = out / t.name / path.stem
            mapping = with_values(data, {"trial": t.value, "output.dir": str(run_dir), "output.plots": batch.plots})
            cases.append(Case(t.name, path.stem, Job(f"{t.name} / {path.stem}", mapping, str(path.resolve().parent)),
                              run_dir))
    return cases


def checks_of(outcome: Outcome, thresholds: list[Threshold]) -> list[Check]:
    """Every threshold on a run's report; a failed run fails each one with its error."""
    if not outcome.ok:
        return [Check(t.text, None, False, f"run failed: {outcome.error}") for t in thresholds]
    return [t.check(outcome.report) for t in thresholds]


# ---------------------------------------------------------------------------------------------
# scorecard


def scorecard(batch_path: Path, cases: list[Case], outcomes: list[Outcome], thresholds: list[Threshold],
              out_dir: Path, wall_s: float) -> dict:
    """The scorecard.json content."""
    runs = []
    for case, o in zip(cases, outcomes, strict=True):
        health = (o.report or {}).get("health", {})
        diverged = o.ok and health.get("verdict") == "diverged"  # a diverged run fails whatever its figures
        error = ("filter health: diverged (" + "; ".join(health.get("messages", [])) + ")") if diverged else o.error
        runs.append({"trial": case.trial, "config": case.config, "output_dir": os.path.relpath(case.out_dir, out_dir),
                     "status": "diverged" if diverged else "ok" if o.ok else "failed", "error": error,
                     "wall_s": o.wall_s, "checks": [asdict(c) for c in checks_of(o, thresholds)]})
    checks = [c for r in runs for c in r["checks"]]
    failed = sum(not c["passed"] for c in checks)
    diverged_runs = sum(r["status"] == "diverged" for r in runs)
    summary = {"runs": len(runs), "runs_failed": sum(r["status"] != "ok" for r in runs), "cases": len(checks),
               "passed": len(checks) - failed, "failed": failed, "runs_diverged": diverged_runs}
    return to_json_safe({
        "batch": str(batch_path), "thresholds": [t.text for t in thresholds],
        "trials": list(dict.fromkeys(c.trial for c in cases)), "configs": list(dict.fromkeys(c.config for c in cases)),
        "runs": runs, "summary": summary, "passed": failed == 0 and diverged_runs == 0, "wall_s": wall_s,
    })  # type: ignore[return-value]  # fmt: skip


def _cell(check: dict) -> str:
    if check["value"] is None:
        return "✗ n/a"
    return f"{check['value']:.4g} {'✓' if check['passed'] else '✗'}"


def render_markdown(card: dict) -> str:
    """scorecard.md: one row per run, one column per threshold (value ✓/✗), failed runs listed."""
    s = card["summary"]
    lines = [f"# insgnss scorecard — {'PASSED' if card['passed'] else 'FAILED'}", "",
             f"{s['cases']} cases: {s['passed']} passed, {s['failed']} failed; "
             f"{s['runs']} runs, {s['runs_failed']} of them failed.", "",
             "| Trial | Config | " + " | ".join(f"`{t}`" for t in card["thresholds"]) + " |",
             "|---|---|" + "---:|" * len(card["thresholds"])]
    lines += [f"| {r['trial']} | {r['config']} | " + " | ".join(_cell(c) for c in r["checks"]) + " |"
              for r in card["runs"]]
    errors = [f"- {r['trial']} / {r['config']}: {r['error']}" for r in card["runs"] if r["error"]]
    return "\n".join(lines + (["", "Failed runs:", *errors] if errors else [])) + "\n"


def junit_xml(card: dict) -> ET.ElementTree:
    """JUnit XML: a testsuite per run, a testcase per threshold; failures carry the check's message."""
    s = card["summary"]
    root = ET.Element("testsuites", name="insgnss score", tests=str(s["cases"]), failures=str(s["failed"]),
                      errors="0", time=f"{card['wall_s']:.3f}")
    for r in card["runs"]:
        n_failed = sum(not c["passed"] for c in r["checks"])
        suite = ET.SubElement(root, "testsuite", name=f"{r['trial']} / {r['config']}", tests=str(len(r["checks"])),
                              failures=str(n_failed), errors="0", skipped="0", time=f"{r['wall_s']:.3f}")
        for c in r["checks"]:
            case = ET.SubElement(suite, "testcase", classname=f"insgnss.score.{r['trial']}.{r['config']}",
                                 name=c["threshold"], time="0")
            if not c["passed"]:
                kind = "run" if r["status"] != "ok" else "threshold"
                ET.SubElement(case, "failure", message=c["message"], type=kind).text = c["message"]
    tree = ET.ElementTree(root)
    ET.indent(tree)
    return tree


def write_scorecard(card: dict, out_dir: Path, junit: Path) -> list[Path]:
    """scorecard.json, scorecard.md and the JUnit XML, each written atomically."""
    import json

    junit = junit if junit.is_absolute() else out_dir / junit
    paths = [out_dir / "scorecard.json", out_dir / "scorecard.md", junit]
    texts = [json.dumps(card, indent=2, sort_keys=True, allow_nan=False) + "\n", render_markdown(card)]
    for path, text in zip(paths[:2], texts, strict=True):
        with atomic_path(path) as tmp:
            tmp.write_text(text, encoding="utf-8")
    with atomic_path(junit) as tmp:
        junit_xml(card).write(tmp, encoding="utf-8", xml_declaration=True)
    return paths


@dataclass(frozen=True)
class ScoreResult:
    card: dict
    files: list[Path]

    @property
    def passed(self) -> bool:
        return bool(self.card["passed"])


def score(batch_path: Path, workers: int | None = None, scheduler: str | None = None,
          output_dir: Path | None = None, console: Console | None = None) -> ScoreResult:
    """Run a batch file and write its scorecard; ``output_dir`` replaces the batch's own."""
    batch = load_model(Batch, batch_path)
    if output_dir is not None:
        batch = batch.model_copy(update={"output_dir": output_dir.resolve()})
    folder = batch_path.resolve().parent
    thresholds = [parse_threshold(t) for t in batch.thresholds]
    cases = plan(batch, folder, str(batch_path))
    out = batch.out_dir(folder)
    t0 = time.perf_counter()
    outcomes = run_jobs([c.job for c in cases], workers, scheduler, console)
    card = scorecard(batch_path, cases, outcomes, thresholds, out, time.perf_counter() - t0)
    from insgnss_cli.evaluate.html import write_html_report
    from insgnss_cli.rundir import final_paths, published_files

    with published_files(out, "scorecard.json") as tmp:
        files = write_scorecard(card, tmp, batch.junit)
        files.append(write_html_report(tmp, "table"))
    return ScoreResult(card, final_paths(files, tmp, out))
