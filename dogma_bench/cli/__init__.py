"""The ``dogma-bench`` command line: a thin typer layer over the package's functions.

Each command group lives in its own module and registers itself on :data:`app`.

:func:`main` is the one place where a failure becomes what the user sees: one line on stderr
starting with ``error:`` and no traceback, whatever the command and whatever the input
(``docs/security.md``):

* a user error (:class:`~dogma_bench.errors.DogmaBenchError`): its message, exit code 2;
* an ``OSError`` (disk full, permission denied, read-only file system, a file where a folder is
  needed, …): the file it names and what to do, exit code 2;
* a ``MemoryError`` (or an allocator's "can't allocate memory" / "out of memory", as torch
  reports it): what ran out and how to bound it (``DOGMA_BENCH_MEMORY_BUDGET``), exit code 2;
* an error of a library decoding an input (zarr, numcodecs, JSON, pickle, zip, TOML, pandas…,
  by its type or by where it was raised; torch's checkpoint loader) that a reader did not turn
  into a message itself: the inputs named on the command line that may be damaged, exit code 2;
* anything else is a bug (or an input nobody checks yet): ``error: internal error (<type>:
  <message>) …; please report it``, exit code **1**, so that scripts and tests can tell a bug
  from a refused input.

Usage errors (unknown options, bad values) keep typer's own message and exit code 2. With the
environment variable ``DOGMA_BENCH_TRACEBACK=1`` every failure is raised with its traceback
instead, for debugging.
"""

from __future__ import annotations

import errno
import json
import os
import re
import struct
import sys

import typer.main

from dogma_bench.cli.app import app
from dogma_bench.cli import demo as _demo  # noqa: F401  (registers the command)
from dogma_bench.cli import dogma as _dogma  # noqa: F401  (registers the command)
from dogma_bench.cli import evaluate as _evaluate  # noqa: F401  (registers the commands)
from dogma_bench.cli import labels as _labels  # noqa: F401  (registers the command)
from dogma_bench.cli import models as _models  # noqa: F401  (registers the commands)
from dogma_bench.cli import scene as _scene  # noqa: F401  (registers the command)
from dogma_bench.cli import store as _store  # noqa: F401  (registers the commands)
from dogma_bench.cli import view as _view  # noqa: F401  (registers the command)
from dogma_bench.errors import DogmaBenchError
from dogma_bench.limits import ENV_VAR as MEMORY_BUDGET_VAR
from dogma_bench.untrusted_text import one_line

__all__ = ["app", "main", "describe_failure", "TRACEBACK_VAR", "EXIT_REFUSED", "EXIT_INTERNAL"]

#: set to 1 to see the traceback of any failure instead of its one line
TRACEBACK_VAR = "DOGMA_BENCH_TRACEBACK"
#: exit code of a refused input (a user error, an unreadable or damaged file, no space, no memory)
EXIT_REFUSED = 2
#: exit code of an internal error (a bug)
EXIT_INTERNAL = 1
#: top-level packages whose exceptions mean "this input cannot be decoded"
_DECODING_LIBRARIES = frozenset({"zarr", "numcodecs", "json", "pickle", "_pickle", "zipfile", "tomllib", "tomli",
                                 "pandas", "pyarrow", "PIL", "msgpack", "crc32c", "safetensors", "google", "yaml"})
_DECODING_ERRORS = (json.JSONDecodeError, UnicodeDecodeError, EOFError, struct.error)
_TORCH_LOADING = frozenset({"torch.serialization", "torch._weights_only_unpickler"})
_LONGEST_MESSAGE = 2000
_TEMPORARY = re.compile(r"(?<![^/])\.([^/]+)\.\d+\.tmp(?:\.old)?(?=/|$)")
# errno -> (what happened, what to do)
_OS_ADVICE = {
    errno.ENOSPC: ("no space left on the device", "free space there or write the output to another disk"),
    errno.EDQUOT: ("the disk quota is exceeded", "free space there or write the output to another disk"),
    errno.EFBIG: ("the file is too large for the file system", "write the output to another file system"),
    errno.EROFS: ("the file system is read-only", "write the output to a writable folder"),
    errno.EACCES: ("permission denied", "choose a path this user may read or write, or change its permissions"),
    errno.EPERM: ("operation not permitted", "choose a path this user may read or write, or change its permissions"),
    errno.ENOENT: ("no such file or folder", "check the path"),
    errno.ENOTDIR: ("a part of the path is a file, not a folder", "check the path"),
    errno.EISDIR: ("it is a folder where a file is needed", "name a file"),
    errno.EEXIST: ("it already exists", "choose a new path or remove it"),
    errno.ENOTEMPTY: ("the folder is not empty", "choose a new path or empty it"),
    errno.ENAMETOOLONG: ("the name is too long", "choose a shorter path"),
    errno.EMFILE: ("too many open files", "raise the limit (ulimit -n) and run it again"),
    errno.ENFILE: ("too many open files on the system", "close other programs and run it again"),
    errno.EIO: ("an input/output error (a failing disk or network file system)", "check the disk and run it again"),
    errno.ELOOP: ("too many levels of symbolic links", "check the path for a link loop"),
    errno.ENXIO: ("no such device", "name a regular file"),
}


class _InputEnded(Exception):
    """An ``EOFError`` from a command (a file cut short), carried past click, which would print
    "Aborted!" for it as if a prompt had been closed."""


def _command(argv: list[str]) -> str:
    """The command named in ``argv`` (``evaluate``, ``leaderboard add``), for messages."""
    words = [a for a in argv if not a.startswith("-")][:2]
    if words[:1] == ["leaderboard"]:
        return " ".join(words)
    return words[0] if words else ""


def _paths_in(argv: list[str]) -> list[str]:
    """The arguments of ``argv`` that name existing files or folders: the inputs a message can blame."""
    found = []
    for arg in argv:
        value = arg.split("=", 1)[1] if arg.startswith("--") and "=" in arg else arg
        if not value.startswith("-") and value not in found and os.path.exists(value):
            found.append(value)
    return found


def _output_in(argv: list[str]) -> str | None:
    for i, arg in enumerate(argv):
        if arg == "--out" and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith("--out="):
            return arg.split("=", 1)[1]
    return None


def _reason(err: BaseException) -> str:
    text = one_line(str(err), 300)
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _describe_os_error(err: OSError, argv: list[str]) -> str:
    happened, fix = _OS_ADVICE.get(err.errno, (err.strerror or type(err).__name__, "check the path and run it again"))
    # a writer's temporary beside its target (dogma_bench.atomic) is named as the target
    names = [_TEMPORARY.sub(r"\1", os.fsdecode(n)) for n in (err.filename, err.filename2) if isinstance(n, (str, bytes, os.PathLike))]
    if names:
        where = " -> ".join(repr(n) for n in names)
        return f"{where}: {happened}; {fix}"
    out = _output_in(argv)
    writing = err.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS)
    where = f" (writing --out {out!r})" if out and writing else ""
    return f"{happened}{where} while running 'dogma-bench {_command(argv)}' ({_reason(err)}); {fix}"


def _out_of_memory(err: BaseException) -> bool:
    if isinstance(err, MemoryError):
        return True
    text = str(err).lower()
    return isinstance(err, RuntimeError) and ("can't allocate memory" in text or "out of memory" in text)


def _frame_modules(err: BaseException) -> list[str]:
    """The modules of the traceback's frames, outermost first."""
    modules, tb = [], err.__traceback__
    while tb is not None:
        modules.append(str(tb.tb_frame.f_globals.get("__name__", "")))
        tb = tb.tb_next
    return modules


def _decoding(err: BaseException) -> bool:
    """``err`` comes from decoding an input: a decoding library's own type, or raised inside one
    (numcodecs raises a plain ``RuntimeError`` for a damaged zstd chunk), or inside torch's loader."""
    if type(err).__module__.split(".")[0] in _DECODING_LIBRARIES or isinstance(err, _DECODING_ERRORS):
        return True
    modules = _frame_modules(err)
    return bool(modules) and (modules[-1].split(".")[0] in _DECODING_LIBRARIES
                              or any(m in _TORCH_LOADING for m in modules))


def describe_failure(err: BaseException, argv: list[str]) -> tuple[str, int]:
    """The one ``error:`` line (without the prefix) and the exit code for a failure of the
    command ``argv``; see the module docstring for the classes of failure."""
    if isinstance(err, _InputEnded) and err.__cause__ is not None:
        err = err.__cause__
    if isinstance(err, DogmaBenchError):
        return one_line(err, _LONGEST_MESSAGE), EXIT_REFUSED
    if _out_of_memory(err):
        detail = f" ({one_line(err, 300)})" if str(err) else ""
        return (f"out of memory while running 'dogma-bench {_command(argv)}'{detail}: an input is larger than this machine "
                f"can hold; set {MEMORY_BUDGET_VAR} below the free memory (e.g. {MEMORY_BUDGET_VAR}=4G) so that such inputs "
                "are refused before they are read, or use a machine with more memory"), EXIT_REFUSED
    if isinstance(err, OSError):
        return one_line(_describe_os_error(err, argv), _LONGEST_MESSAGE), EXIT_REFUSED
    if _decoding(err):
        inputs = ", ".join(repr(p) for p in _paths_in(argv)) or "an input"
        return (f"an input of 'dogma-bench {_command(argv)}' cannot be read ({_reason(err)}): {inputs} may be damaged, cut "
                "short or not what it claims to be; check it (dogma-bench check for a store) or make it again"), EXIT_REFUSED
    return (f"internal error ({_reason(err)}) in 'dogma-bench {_command(argv)}'; this is a bug, or an input it does not "
            f"check yet: please report it with the command line ({TRACEBACK_VAR}=1 shows the traceback)"), EXIT_INTERNAL


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = typer.main.get_command(app)
    invoke = command.invoke

    def invoke_carrying_eof(ctx):
        try:
            return invoke(ctx)
        except EOFError as err:
            raise _InputEnded(str(err)) from err

    command.invoke = invoke_carrying_eof
    try:
        command.main(args=argv, prog_name="dogma-bench", standalone_mode=True)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except SystemExit as exit_:
        return int(exit_.code or 0) if not isinstance(exit_.code, str) else 1
    except Exception as err:  # noqa: BLE001 - the one place every failure becomes one line
        if os.environ.get(TRACEBACK_VAR, "").strip() not in ("", "0"):
            raise err.__cause__ if isinstance(err, _InputEnded) and err.__cause__ is not None else err
        message, code = describe_failure(err, argv)
        print(f"error: {message}", file=sys.stderr)
        return code
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
