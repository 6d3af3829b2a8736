"""The numba cache folder follows the package sources (insgnss_cli/numba_cache.py)."""

from __future__ import annotations

import os
import subprocess
import sys

from insgnss_cli import numba_cache


def test_key_changes_with_any_source_file_and_only_then(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    (pkg / "nav").mkdir(parents=True)
    (pkg / "kernels.py").write_text("def f():\n    return 1\n")
    (pkg / "nav" / "strapdown.py").write_text("G = 9.8\n")
    monkeypatch.setattr(numba_cache, "PACKAGE", pkg)
    first = numba_cache.sources_key()
    assert numba_cache.sources_key() == first and len(first) == 16
    (pkg / "nav" / "strapdown.py").write_text("G = 9.81\n")  # a callee's file alone changes
    second = numba_cache.sources_key()
    assert second != first
    (pkg / "nav" / "strapdown.py").write_text("G = 9.8\n")
    assert numba_cache.sources_key() == first


def test_a_user_cache_dir_is_kept_and_ours_is_keyed(tmp_path):
    code = "import os, insgnss_cli; print(os.environ['NUMBA_CACHE_DIR'])"
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    ours = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env={**env, "XDG_CACHE_HOME": str(tmp_path)}).stdout.strip()
    assert ours == str(tmp_path / "insgnss" / "numba" / numba_cache.sources_key())
    given = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={**env, "NUMBA_CACHE_DIR": str(tmp_path / "mine")}).stdout.strip()
    assert given == str(tmp_path / "mine")


def test_prune_removes_other_versions_only(tmp_path):
    keep = tmp_path / "0123456789abcdef"
    other = tmp_path / "fedcba9876543210"
    unrelated = tmp_path / "notes"
    for d in (keep, other, unrelated):
        d.mkdir()
    assert numba_cache.prune(keep) == [other]
    assert keep.is_dir() and unrelated.is_dir() and not other.exists()


KERNEL = """
from numba import njit


@njit(cache=True)
def twice(x):
    return x + x
"""

CALL = """
import sys
sys.path.insert(0, {folder!r})
from insgnss_cli import numba_cache
assert numba_cache.lock_cache_files()
import kernel
print("calling", flush=True)
kernel.twice({arg})
print("hits", sum(kernel.twice.stats.cache_hits.values()), "misses", sum(kernel.twice.stats.cache_misses.values()),
      flush=True)
"""


def _call(folder, arg, env):
    return subprocess.Popen([sys.executable, "-c", CALL.format(folder=str(folder), arg=arg)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_cache_saves_wait_for_the_lock_and_keep_every_signature(tmp_path):
    """A kernel saved by one process while another holds the cache folder's lock waits for it,
    and two signatures saved one after the other are both found by a third process."""
    import fcntl
    import time

    (tmp_path / "kernel.py").write_text(KERNEL)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    first = _call(tmp_path, "1.5", env)
    out, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    (index,) = (tmp_path / "cache").rglob("*.nbi")
    before = index.read_bytes()
    with open(index.parent / ".insgnss.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        second = _call(tmp_path, "7", env)  # an int: a second signature
        assert second.stdout.readline().strip() == "calling"
        time.sleep(3.0)  # compiling `twice` takes well under a second; its save must wait
        assert second.poll() is None and index.read_bytes() == before
    out, err = second.communicate(timeout=120)
    assert second.returncode == 0, err
    assert "misses 1" in out and index.read_bytes() != before
    for arg in ("2.5", "3"):
        third = _call(tmp_path, arg, env)
        out, err = third.communicate(timeout=120)
        assert third.returncode == 0, err
        assert "hits 1 misses 0" in out, out


def _cache_files(folder) -> dict:
    return {p: (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*") if p.suffix in (".nbi", ".nbc")}


def test_after_the_warm_up_its_commands_compile_nothing():
    """The install-time warm-up (two processes) leaves every kernel its steps need in the cache:
    the same steps run again in one process compile nothing — no compile event, and no cache file
    written (which also sees kernels compiled in convert's decoding thread). Needs the warm-up run
    on these sources (make venv does; skipped when the cache of this source version is empty)."""
    import pytest

    if not numba_cache.OWNED:
        pytest.skip("NUMBA_CACHE_DIR set by the user: the warm-up's folder is not known")
    from insgnss_cli.warmup import DONE

    folder = numba_cache.OWNED[0]
    if not (folder / DONE).is_file():
        pytest.skip(f"no finished warm-up of these sources in {folder}")
    before = _cache_files(folder)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(folder)}
    code = """
import tempfile
from pathlib import Path
from numba.core import event
from insgnss_cli import warmup

compiled = []

class Note(event.Listener):
    def on_start(self, ev):
        compiled.append(ev.data["dispatcher"].py_func.__module__ + "." + ev.data["dispatcher"].py_func.__qualname__)

    def on_end(self, ev):
        pass

with event.install_listener("numba:compile", Note()), tempfile.TemporaryDirectory() as tmp:
    steps = warmup.warm(Path(tmp), cores=1)
print(len(steps), sorted(set(compiled)))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[-2] == "8 []"
    after = _cache_files(folder)
    assert sorted(str(p) for p in after if before.get(p) != after[p]) == []
