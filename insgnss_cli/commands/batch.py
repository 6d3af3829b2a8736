"""Run many configurations: a local process pool or an existing Dask distributed cluster.

A :class:`Job` is (name, config mapping, config folder). The mapping is validated where the job
runs, so that one bad configuration becomes one error string and never stops the others; a job
returns the report dict of its run or a one-line error. Results come back in job order, whatever
order the workers finish in.

Local runs use a :class:`concurrent.futures.ProcessPoolExecutor` (``--workers``, default
``os.cpu_count()``; how its workers start: :func:`_pool_context`; the workers share the cores for
the UKF's threaded sigma-point loop, :mod:`insgnss_cli.threads`); ``--workers 1`` runs in this
process, one after another. With
``--scheduler tcp://HOST:PORT`` the jobs go to a running Dask cluster through
:class:`dask.distributed.Client` (optional extra ``insgnss[dask]``); the workers need insgnss
installed and must see the configs' input files under the same paths.

After a successful run, ``output.dir/run_hash.txt`` holds :func:`run_hash` of the configuration
(its validated content, the SHA-256 of its input files and the insgnss version), so that
:func:`current_report` can tell whether ``output.dir/report.json`` is still the result of it.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from insgnss_cli import __version__, threads
from insgnss_cli.config import Config, TextSource, apply_overrides, resolve_paths
from insgnss_cli.errors import InputError
from insgnss_cli.store import input_record
from insgnss_cli.yamlio import parse_model

RUN_HASH_FILE = "run_hash.txt"


@dataclass(frozen=True)
class Job:
    """One configuration to run: a name, the config mapping, the folder its relative paths resolve against."""

    name: str
    config: dict[str, Any]
    folder: str


@dataclass(frozen=True)
class Outcome:
    """What a job gave: its report, or the one-line error; ``wall_s`` as measured by the worker."""

    name: str
    report: dict | None
    error: str | None
    wall_s: float

    @property
    def ok(self) -> bool:
        return self.report is not None


OnDone = Callable[[int, Outcome], None]


# ---------------------------------------------------------------------------------------------
# configurations and their hashes


def config_from_mapping(mapping: dict[str, Any], folder: str | Path, where: str) -> Config:
    """Validate a config mapping (as :func:`config.load_config` does for a file); paths resolve against ``folder``."""
    return resolve_paths(parse_model(Config, mapping, where), Path(folder))


def with_values(data: dict[str, Any], values: dict[str, Any]) -> dict[str, Any]:
    """``data`` with dotted config keys set to values (:func:`apply_overrides`, each value written as YAML)."""
    return apply_overrides(data, [f"{k}={yaml.safe_dump(v, default_flow_style=True, width=1 << 30)}"
                                  for k, v in values.items()])


def trial_files(cfg: Config) -> list[Path]:
    """The trial file, or the source files of a trial given as sources."""
    t = cfg.trial
    if isinstance(t, Path):
        return [t]
    texts = [s.path for s in (t.imu_text, t.gnss_text, t.reference_file) if s is not None]
    return [Path(p) for p in [*t.novatel, t.adis, *texts] if p is not None]


def input_files(cfg: Config) -> list[Path]:
    """Every file a run reads: :func:`trial_files` and a reference file, when one is configured."""
    ref = cfg.reference
    ref_file = ref.path if isinstance(ref, TextSource) else ref if isinstance(ref, Path) else None
    return trial_files(cfg) + ([Path(ref_file)] if ref_file is not None else [])


def file_hashes(files: list[Path]) -> list[str]:
    """SHA-256 of each file (:func:`store.input_record`: remembered while the file stays the same, so
    a run hashes each input once); a missing file is an InputError."""
    out = []
    for p in files:
        if not p.is_file():
            raise InputError("no such file", str(p))
        out.append(input_record(p)["sha256"])
    return out


def run_hash(cfg: Config) -> str:
    """Hash of what a run depends on: validated config content, input file hashes, insgnss version."""
    payload = {
        "insgnss": __version__,
        "config": cfg.model_dump(mode="json", exclude={"compare"}),
        "inputs": file_hashes(input_files(cfg)),
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def current_report(cfg: Config) -> dict | None:
    """``output.dir/report.json`` when its stored run hash matches ``cfg`` and its inputs now, else None."""
    out = cfg.output.dir
    try:
        stored = (out / RUN_HASH_FILE).read_text(encoding="utf-8").strip()
        if stored != run_hash(cfg):
            return None
        with open(out / "report.json", encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError, InputError):
        return None


# ---------------------------------------------------------------------------------------------
# one job


def one_line(exc: BaseException) -> str:
    """A one-line error message: InputError as is, anything else prefixed with its type."""
    text = " ".join(str(exc).split()) or "(no message)"
    return text if isinstance(exc, InputError) else f"{type(exc).__name__}: {text}"


def run_job(name: str, config: dict[str, Any], folder: str | Path) -> dict | str:
    """Validate and run one configuration; the report dict, or a one-line error string."""
    from insgnss_cli.pipeline import run

    try:
        cfg = config_from_mapping(config, folder, "")  # the caller lists errors under the job name
        (cfg.output.dir / RUN_HASH_FILE).unlink(missing_ok=True)
        report = run(cfg, yaml.safe_dump(config, sort_keys=False)).report
        (cfg.output.dir / RUN_HASH_FILE).write_text(run_hash(cfg) + "\n", encoding="utf-8")
        return report
    except Exception as exc:  # a failing configuration never stops the others
        return one_line(exc)


def _timed(job: Job) -> tuple[dict | str, float]:
    t = time.perf_counter()
    with threads.running_job():
        result = run_job(job.name, job.config, job.folder)
    return result, time.perf_counter() - t


def _outcome(job: Job, result: tuple[dict | str, float]) -> Outcome:
    value, wall = result
    if isinstance(value, dict):
        return Outcome(job.name, value, None, wall)
    return Outcome(job.name, None, value, wall)


# ---------------------------------------------------------------------------------------------
# many jobs


@contextmanager
def progress_bar(console: Console | None, total: int) -> Iterator[OnDone | None]:
    """A rich progress bar advanced by each finished run (nothing without a console)."""
    if console is None:
        yield None
        return
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as bar:
        task = bar.add_task("running", total=total)

        def done(_: int, o: Outcome) -> None:
            bar.update(task, advance=1, description=f"{'done' if o.ok else 'FAILED'}: {o.name}")

        yield done


def run_jobs(
    jobs: Sequence[Job], workers: int | None = None, scheduler: str | None = None, console: Console | None = None
) -> list[Outcome]:
    """Run every job; outcomes in job order. With a ``console``, a progress bar shows the finished ones."""
    if workers is not None and workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    if not jobs:
        return []
    if scheduler:
        return _run_dask(jobs, scheduler, console)
    workers = min(workers or os.cpu_count() or 1, len(jobs))
    if workers == 1:
        with progress_bar(console, len(jobs)) as on_done:
            return _collect(jobs, range(len(jobs)), int, lambda i: _timed(jobs[i]), on_done)
    return _run_pool(jobs, workers, console)


def _pool_context() -> multiprocessing.context.BaseContext:
    """How pool workers start: forked from this process while it runs a single thread (on Linux), so
    they inherit the imported pipeline; else from a fork server, a clean process that imported the
    pipeline once (so that no thread of this process, e.g. a Dask client, is forked); else spawned."""
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and threading.active_count() == 1:
        return multiprocessing.get_context("fork")
    if "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(["insgnss_cli.pipeline"])
        return ctx
    return multiprocessing.get_context("spawn")


def _collect(jobs: Sequence[Job], done: Iterable, index_of: Callable[[Any], int],
             result_of: Callable[[Any], tuple[dict | str, float]], on_done: OnDone | None) -> list[Outcome]:
    """Outcomes in job order from futures arriving in any order."""
    outcomes: list[Outcome] = [Outcome(job.name, None, "not run", 0.0) for job in jobs]
    for fut in done:
        i = index_of(fut)
        try:
            outcomes[i] = _outcome(jobs[i], result_of(fut))
        except Exception as exc:  # a worker died or the cluster lost the task: that job fails, not the batch
            outcomes[i] = Outcome(jobs[i].name, None, f"worker failed: {one_line(exc)}", 0.0)
        if on_done:
            on_done(i, outcomes[i])
    return outcomes


def _run_pool(jobs: Sequence[Job], workers: int, console: Console | None) -> list[Outcome]:
    import insgnss_cli.pipeline  # noqa: F401 — forked workers inherit it

    ctx = _pool_context()
    running = ctx.Value("i", 0)  # jobs running now: the workers divide the cores by it (threads.budget)
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=threads.share_cores,
                             initargs=(running, os.cpu_count() or 1)) as pool:
        futures = {pool.submit(_timed, job): i for i, job in enumerate(jobs)}  # workers start before the bar's thread
        with progress_bar(console, len(jobs)) as on_done:
            return _collect(jobs, as_completed(futures), futures.__getitem__, Future.result, on_done)


def _run_dask(jobs: Sequence[Job], scheduler: str, console: Console | None) -> list[Outcome]:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_as_completed
    except ImportError:
        raise InputError("needs dask[distributed]: pip install 'insgnss[dask]'", "--scheduler") from None
    try:
        client = Client(scheduler, timeout="10s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot connect to the Dask scheduler {scheduler!r}: {one_line(exc)}",
                         "--scheduler") from None
    with client, progress_bar(console, len(jobs)) as on_done:
        futures = [client.submit(_timed, job, pure=False) for job in jobs]
        index = {f.key: i for i, f in enumerate(futures)}
        done = dask_as_completed(futures, loop=client.loop)
        return _collect(jobs, done, lambda f: index[f.key], lambda f: f.result(), on_done)
