"""Atomic replacement of files and folders: write beside the target, then rename onto it.

A reader sees the old content or the new, never half of either, and a failed write (a full
disk, a read-only folder) leaves the old content untouched: what every writer of outputs
(checkpoints, prediction sets, recordings, leaderboard entries, markers) needs. ``os.replace`` is
atomic for files on one file system; a folder target is first renamed aside
(``.<name>.<pid>.tmp.old``), the new one renamed into place, and the old one removed (or renamed
back if the second rename fails): between the two renames, the one moment the target is absent.

The temporary beside ``path`` is named ``.<name>.<pid>.tmp``. A process killed while writing
(SIGKILL, power loss) cannot remove its own; the next write of the same ``path`` removes every
such temporary whose process is no longer alive on this machine (:func:`remove_stale_temporaries`),
and never one of a live process (an old folder set aside by a dead process is renamed back
when the target is missing).
"""

from __future__ import annotations

import os
import re
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["replacing", "write_text_atomic", "temporary_beside", "remove_stale_temporaries"]


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


def _alive(pid: int) -> bool:
    """A process ``pid`` exists on this machine (signal 0 checks without signalling)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, owned by another user
        return True
    except OSError:
        return True  # unknown: keep its temporary
    return True


def remove_stale_temporaries(path: str | Path) -> list[Path]:
    """Remove the temporaries ``.<name>.<pid>.tmp`` beside ``path`` left by processes that are
    no longer alive; returns what was removed. The current process's own temporary and those of
    live processes stay. (A folder shared between machines would need the host in the name: pids
    are only checked on this one.)"""
    path = Path(path)
    parent = path.parent
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(\d+)\.tmp(\.old)?$")
    removed = []
    try:
        names = os.listdir(parent) if parent.is_dir() else []
    except OSError:
        return removed
    for name in names:
        match = pattern.match(name)
        if not match or int(match.group(1)) == os.getpid() or _alive(int(match.group(1))):
            continue
        stale = parent / name
        try:
            if match.group(2) and not (path.exists() or path.is_symlink()):
                os.replace(stale, path)  # killed between its two renames: the old content comes back
                continue
            _remove(stale)
        except FileNotFoundError:  # removed meanwhile by another process cleaning the same output
            continue
        removed.append(stale)
    return removed


def temporary_beside(path: str | Path) -> Path:
    """The path ``.<name>.<pid>.tmp`` beside ``path``, empty: stale temporaries of dead processes
    and this process's own earlier one are removed first."""
    path = Path(path)
    remove_stale_temporaries(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    _remove(tmp)
    return tmp


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; write the file or folder there.

    When the block ends normally the temporary is renamed onto ``path`` (replacing a file or a
    folder); when it raises, the temporary is removed and ``path`` is left as it was.
    """
    path = Path(path)
    tmp = temporary_beside(path)
    try:
        yield tmp
        if path.is_dir() and not path.is_symlink():
            old = tmp.with_name(f"{tmp.name}.old")
            _remove(old)
            os.replace(path, old)
            try:
                os.replace(tmp, path)
            except BaseException:
                os.replace(old, path)
                raise
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    except BaseException:
        _remove(tmp)
        raise


def write_text_atomic(path: str | Path, text: str) -> None:
    """Replace the text file ``path`` with ``text`` (UTF-8) atomically."""
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
