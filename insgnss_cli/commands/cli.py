"""The command line (docs/conventions.md): the commands registered in the order ``--help`` lists
them, and the entry point. The commands are thin: work happens in the modules they call.

Every user-caused error (:class:`InputError`) ends as one line on stderr and exit status 2.
"""

from __future__ import annotations

import os
import sys

from insgnss_cli.commands.app import app, err_console
from insgnss_cli.commands.inputs_cli import convert, info, simulate, spp
from insgnss_cli.commands.rtk_cli import rtk
from insgnss_cli.commands.runs_cli import compare, process, score, sweep_alpha
from insgnss_cli.commands.tools_cli import allan, calibrate, export
from insgnss_cli.errors import InputError

for _name, _command in (("convert", convert), ("info", info), ("spp", spp), ("rtk", rtk), ("simulate", simulate),
                        ("process", process), ("sweep-alpha", sweep_alpha), ("compare", compare), ("score", score),
                        ("allan", allan), ("calibrate", calibrate), ("export", export)):
    app.command(_name)(_command)


def _fail(message: str, code: int = 2) -> None:
    err_console.print(f"insgnss: error: {message}", highlight=False, markup=False, soft_wrap=True)
    sys.exit(code)


def _os_error_message(exc: OSError) -> str:
    """'FILE: permission denied' from any OSError (the file named when the error knows it)."""
    import errno

    what = {errno.ENOSPC: "no space left on the device (disk full)", errno.EACCES: "permission denied",
            errno.EPERM: "operation not permitted", errno.EISDIR: "is a directory",
            errno.ENOTDIR: "a part of the path is not a folder", errno.ENOENT: "no such file or folder",
            errno.EROFS: "read-only file system", errno.EDQUOT: "disk quota exceeded"}.get(
                exc.errno or -1, exc.strerror or str(exc) or type(exc).__name__)
    name = exc.filename if exc.filename is not None else None
    return f"{name}: {what}" if name else what



def main() -> None:
    """Console entry point: every user-caused error becomes one line on stderr and exit status 2.

    InputError, usage errors (unknown option, missing argument: click's own exceptions, here one
    line instead of Typer's box), any OSError (permission, disk full, is a directory), text that is
    not UTF-8 and MemoryError. Anything else is an internal bug and raises.
    """
    # pydantic's search of every installed package for its plugins (25 ms of each command): the
    # config models and Typer's parameter adapters use none (a user's own setting is kept)
    os.environ.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    try:  # Typer ≥ 0.24 carries its own copy of click
        from typer._click.exceptions import ClickException, NoArgsIsHelpError
        from typer.exceptions import Abort
    except ImportError:  # pragma: no cover - older Typer on click
        from click.exceptions import Abort, ClickException, NoArgsIsHelpError

    from insgnss_cli.errors import FilterDivergence

    try:
        rc = app(standalone_mode=False)
    except NoArgsIsHelpError as exc:
        exc.show()
        sys.exit(exc.exit_code)
    except ClickException as exc:
        ctx = getattr(exc, "ctx", None)
        hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
        _fail(" ".join(exc.format_message().split()) + hint, exc.exit_code if exc.exit_code else 2)
    except Abort:
        _fail("aborted", 1)
    except FilterDivergence as exc:  # the filter stopped: no outputs, and batch jobs must notice
        _fail(f"diverged: {exc}", 3)
    except InputError as exc:
        _fail(str(exc))
    except OSError as exc:
        import errno

        if exc.errno == errno.EPIPE:
            sys.exit(1)
        _fail(_os_error_message(exc))
    except UnicodeDecodeError as exc:
        _fail(f"an input text file is not UTF-8 text ({exc.reason} at byte {exc.start})")
    except MemoryError:
        _fail("out of memory (an input too large for this machine?)")
    if isinstance(rc, int) and rc:
        sys.exit(rc)


def entry() -> None:
    """The console command: :func:`main`, the exit handlers (atexit), then the process ends at once
    (``os._exit``). The interpreter's own teardown — freeing every module, numba's registries and
    its compiled code, one by one — took 0.3–0.8 s of each command, for memory the system takes back
    anyway. Nothing is lost: threads still running are waited for and the exit handlers run, as in
    the interpreter's own exit; outputs are written in ``with`` blocks and moved into place complete,
    and the standard streams are flushed here. Other exceptions (bugs) leave as usual."""
    import atexit
    import threading

    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if exc.code is not None and not isinstance(exc.code, int):
            print(exc.code, file=sys.stderr)
    threading._shutdown()  # what the interpreter's exit does first: join non-daemon threads
    atexit._run_exitfuncs()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # a reader that went away (EPIPE) or a full disk: as Python's own exit
        code = code or 1
    os._exit(code)


if __name__ == "__main__":
    entry()
