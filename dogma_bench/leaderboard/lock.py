"""One writer at a time on a leaderboard folder: an exclusive lock on ``board/.lock``.

Two ``leaderboard add`` started together both pass the duplicate check before either writes; the
lock, held from that check to the last write (entry, ``README.md``, ``site/``), makes the second
one see the first one's entry. The lock is ``fcntl.flock`` from the standard library (Linux and
macOS; the toolkit runs nowhere else), so no locking package is needed. The kernel releases it
when the process dies, so a killed run never leaves the board locked.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from dogma_bench.errors import DogmaBenchError

__all__ = ["LOCK_NAME", "BoardFolderError", "check_board_folder", "board_lock", "remove_stale_temporaries"]

LOCK_NAME = ".lock"

# boards this thread holds the lock of: submit() takes it and calls add_entry(), which takes it
# again; a second flock on a new descriptor would wait for the first one forever
_held = threading.local()


class BoardFolderError(DogmaBenchError):
    """A leaderboard folder that cannot be used: a file, unwritable, or holding a file where a folder goes."""


def check_board_folder(board: str | Path) -> None:
    """Refuse a board path that is a file, whose ``entries`` or ``site`` is not a folder or whose
    ``README.md`` is not a plain file (a missing board is fine: ``add`` creates it)."""
    board = Path(board)
    if board.exists() and not board.is_dir():
        raise BoardFolderError(f"--board {str(board)!r} is a file, not a leaderboard folder; "
                               "pass the folder that holds entries/ (or a new folder's name)")
    for name, holds in (("entries", "one JSON file per entry"), ("site", "its static site")):
        folder = board / name
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            raise BoardFolderError(f"{str(folder)!r} is not a folder (a file or a link); the leaderboard keeps "
                                   f"{holds} in it: move it away")
    readme = board / "README.md"
    if readme.is_symlink() or (readme.exists() and not readme.is_file()):
        raise BoardFolderError(f"{str(readme)!r} is not a plain file (a folder or a link); the leaderboard writes "
                               "its table there: move it away")


@contextmanager
def board_lock(board: str | Path) -> Iterator[None]:
    """Hold the exclusive lock of ``board`` (created if missing) for the block; re-entrant within a thread."""
    board = Path(board)
    check_board_folder(board)
    key = os.path.realpath(board)
    held: set = getattr(_held, "boards", None) or set()
    _held.boards = held
    if key in held:
        yield
        return
    try:
        board.mkdir(parents=True, exist_ok=True)
        fd = os.open(board / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    except OSError as err:
        raise BoardFolderError(f"cannot write to the leaderboard folder {str(board)!r} ({err.strerror}: "
                               f"{err.filename}); pass a --board you can write to") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        held.add(key)
        try:
            yield
        finally:
            held.discard(key)
    finally:
        os.close(fd)  # releases the lock


def remove_stale_temporaries(board: str | Path) -> None:
    """Remove what a killed writer left (``.<name>.<pid>.tmp`` files and folders of
    :mod:`dogma_bench.atomic`) in ``board`` and ``board/entries``. Call it with the lock held:
    no live writer of this board can own them then."""
    for folder in (Path(board), Path(board) / "entries"):
        if not folder.is_dir():
            continue
        for stale in folder.glob(".*.tmp"):
            if stale.is_dir() and not stale.is_symlink():
                shutil.rmtree(stale, ignore_errors=True)
            else:
                stale.unlink(missing_ok=True)
