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
