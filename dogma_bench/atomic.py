"""Atomic replacement of files and folders: write beside the target, then rename onto it.

A reader sees the old content or the new, never half of either, and a failed write leaves the
old content untouched: what every writer of outputs (checkpoints, prediction sets, recordings,
leaderboard entries, markers) needs. ``os.replace`` is atomic for files on one file system; a
folder target is removed just before the rename, the one moment it is absent.
"""

from __future__ import annotations

import os
import shutil
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

__all__ = ["replacing", "write_text_atomic"]


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; write the file or folder there.

    When the block ends normally the temporary is renamed onto ``path`` (replacing a file or a
    folder); when it raises, the temporary is removed and ``path`` is left as it was.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    _remove(tmp)
    try:
        yield tmp
    except BaseException:
        _remove(tmp)
        raise
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    os.replace(tmp, path)


def write_text_atomic(path: str | Path, text: str) -> None:
    """Replace the text file ``path`` with ``text`` (UTF-8) atomically."""
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
