"""The one rule for every command's output: a target that exists and is not empty is refused
unless the caller asks for ``overwrite`` (``--overwrite`` on the command line), and a command
that fails leaves nothing of its own behind.

The writers themselves stay atomic (:mod:`dogma_bench.atomic`) and clean up after themselves;
this module holds the check that every writing command makes before any work, so that each
names the same fix in the same words.
"""

from __future__ import annotations

from pathlib import Path

from dogma_bench.errors import DogmaBenchError

__all__ = ["OutputExistsError", "check_target", "existing_entries"]


class OutputExistsError(DogmaBenchError, ValueError):
    """An output target already holds something and ``--overwrite`` was not given."""


def existing_entries(path: str | Path) -> list[str]:
    """What ``path`` holds: ``[]`` when missing or an empty folder, the entry names of a folder
    (sorted), ``[name]`` for a file."""
    path = Path(path)
    if path.is_dir():
        return sorted(p.name for p in path.iterdir())
    if path.exists() or path.is_symlink():
        return [path.name]
    return []


def check_target(path: str | Path, overwrite: bool, option: str = "--out", kind: str = "file") -> None:
    """Refuse ``path`` when it exists and is not empty, unless ``overwrite``.

    ``kind`` is what the command writes there (``"file"`` or ``"folder"``): a folder where a file
    goes (or the reverse) is refused even with ``overwrite``, since replacing it would throw away
    something of another kind.
    """
    path = Path(path)
    if kind == "file" and path.is_dir():
        raise OutputExistsError(f"{option} {str(path)!r} is a folder; name a file (e.g. {path / 'out'}) instead")
    if kind == "folder" and path.exists() and not path.is_dir():
        raise OutputExistsError(f"{option} {str(path)!r} is a file, not a folder; choose a folder path")
    entries = existing_entries(path)
    if entries and not overwrite:
        what = "already exists" if kind == "file" or not path.is_dir() else \
            f"already holds {len(entries)} entr{'y' if len(entries) == 1 else 'ies'} (e.g. {entries[0]})"
        raise OutputExistsError(f"{option} {str(path)!r} {what}; pass --overwrite to replace it, or choose a new {option}")

