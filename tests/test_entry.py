"""The console entry (cli.entry): it ends the process without the interpreter's teardown, so check what
must survive that: exit statuses, everything written to the standard streams, and the exit handlers."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT

ENTRY = "import sys; from insgnss_cli.commands.cli import entry; sys.argv = ['insgnss', *sys.argv[1:]]; entry()"


def _run(code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_output_and_exit_handlers_survive_the_quick_exit():
    """A handler registered before the command runs after it, and what it prints (after the help text,
    which goes to a pipe: block-buffered) reaches the reader whole, with status 0."""
    code = "import atexit; atexit.register(lambda: print('handler ran')); " + ENTRY
    res = _run(code, "--help")
    assert res.returncode == 0, res.stderr
    assert "process" in res.stdout and "sweep-alpha" in res.stdout
    assert res.stdout.rstrip().endswith("handler ran")


def test_a_running_thread_is_waited_for():
    """A non-daemon thread still working when the command returns finishes first (the interpreter's
    own exit waits for it too)."""
    code = ("import threading, time; threading.Thread(target=lambda: (time.sleep(0.5), print('thread done'))).start(); "
            + ENTRY)
    res = _run(code, "--help")
    assert res.returncode == 0 and res.stdout.rstrip().endswith("thread done")


def test_bad_input_keeps_status_2_and_one_line(tmp_path):
    res = _run(ENTRY, "process", str(tmp_path / "missing.yaml"))
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("insgnss: error:") and "missing.yaml" in lines[0]
    assert "Traceback" not in res.stderr


def test_usage_error_status_and_message():
    res = _run(ENTRY, "process", "--no-such-option")
    assert res.returncode == 2
    assert "no-such-option" in res.stderr and "Traceback" not in res.stderr
