"""Folders read from strangers (prediction sets, stores) are read only inside themselves.

Zarr's local store opens whatever a path names: a chunk that is a symbolic link to another
store's truth, or to ``/dev/zero``, is read as if it were part of the folder. Before such a folder
is read, :func:`check_confined` walks it (never following a link) and refuses any link that
resolves outside it and anything that is not a plain file or folder (devices, FIFOs, sockets).
Links that stay inside the folder are allowed.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from dogma_bench.errors import DogmaBenchError

__all__ = ["EscapingPathError", "check_confined", "check_relative_key"]


class EscapingPathError(DogmaBenchError, ValueError):
    """A folder holds a link out of itself, a special file, or names a path outside itself."""


def _inside(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def check_confined(folder: str | Path, what: str, max_depth: int | None = None) -> None:
    """Refuse ``folder`` (``what`` names it in the message: "prediction set 'x.zarr'") when it holds
    a symbolic link resolving outside it, a dangling link, or a file that is not a regular file
    or folder. A folder that is itself a link is resolved first. Non-local paths (``s3://``…)
    pass: an object store has no links. ``max_depth``: check only the entries at most that many
    levels down (1: the folder's own entries), for a reader that checks the deeper parts as it
    reaches them."""
    text = str(folder)
    if "://" in text:
        return
    root = os.path.realpath(text)
    if not os.path.isdir(root):
        return  # the reader reports a missing folder in its own words
    # breadth-first over os.scandir: an entry's type comes with the directory listing (no lstat per
    # file, which made this walk most of a prediction set's opening time)
    level, depth = [root], 0
    while level and (max_depth is None or depth < max_depth):
        deeper = []
        for top in level:
            try:
                with os.scandir(top) as listing:
                    entries = list(listing)
            except OSError:
                continue  # as os.walk did: a folder that cannot be listed cannot be read from either
            for entry in entries:
                try:
                    if entry.is_symlink():
                        _check_link(entry.path, root, what)
                    elif entry.is_dir(follow_symlinks=False):
                        deeper.append(entry.path)
                    elif not entry.is_file(follow_symlinks=False):
                        raise EscapingPathError(f"{what}: {os.path.relpath(entry.path, root)!r} is not a regular file or "
                                                "folder (a device, FIFO or socket); remove it")
                except OSError as err:
                    raise EscapingPathError(f"{what}: cannot read {os.path.relpath(entry.path, root)!r} ({err.strerror})") from None
        level, depth = deeper, depth + 1


def _check_link(full: str, root: str, what: str) -> None:
    """Refuse the link ``full`` unless it resolves to a regular file or folder inside ``root``."""
    relative = os.path.relpath(full, root)
    target = os.path.realpath(full)
    if not _inside(target, root):
        raise EscapingPathError(f"{what}: {relative!r} is a link to {target!r}, outside the folder; "
                                "copy the file in (e.g. cp -rL) instead of linking it")
    if not os.path.exists(target):
        raise EscapingPathError(f"{what}: {relative!r} is a dangling link; remove it")
    mode = os.stat(target).st_mode
    if not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)):
        raise EscapingPathError(f"{what}: {relative!r} is not a regular file or folder "
                                "(a device, FIFO or socket); remove it")


def check_relative_key(key: str, what: str) -> str:
    """``key`` (a name read from a file, used as a path inside a folder) if it stays inside:
    no absolute path, no ``..`` part, no backslash, no empty part, no control character."""
    if (not isinstance(key, str) or not key or key.startswith("/") or "\\" in key
            or any(part in ("", ".", "..") for part in key.split("/")) or any(ord(c) < 32 for c in key)):
        raise EscapingPathError(f"{what}: {key!r} is not a name inside the folder (no leading '/', no '..' or empty "
                                "parts, no backslash or control character)")
    return key
