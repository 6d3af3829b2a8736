"""What a run depends on, as one hash: the validated config, the content of every input file and
the insgnss version. ``process`` writes it into ``output.dir/run_hash.txt``; ``compare``,
``sweep-alpha`` and ``score`` reuse a run folder whose stored hash still matches.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from insgnss_cli import __version__
from insgnss_cli.config import Config, TextSource
from insgnss_cli.errors import InputError
from insgnss_cli.store import input_record

RUN_HASH_FILE = "run_hash.txt"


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
