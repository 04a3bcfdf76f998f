"""Reading Zarr arrays so that a damaged file is reported, not raised as a codec traceback.

A chunk whose bytes were cut short or overwritten fails deep in the codec pipeline ("RuntimeError:
Zstd decompression error"), a broken ``zarr.json`` in the JSON parser. The readers of the
prediction sets and the stores go through :func:`read` and :func:`node`, which turn any such
failure into one :class:`DamagedFileError` naming the file on disk: for a chunk, the chunk file
itself (found by reading the selection chunk by chunk once the whole read failed), so the user
knows what to rebuild. The CLI prints it as one ``error:`` line and exits with code 2.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import zarr

from dogma_bench.errors import DogmaBenchError

__all__ = ["DamagedFileError", "read", "node", "file_of"]


class DamagedFileError(DogmaBenchError):
    """A file of a store or prediction set cannot be decoded (damaged, cut short, or not what it claims)."""


def file_of(item, key: str = "zarr.json") -> str:
    """The path of ``key`` (a chunk key or ``zarr.json``) of a Zarr array or group: a local file
    path where the store is a folder, else ``<store>/<path>/<key>``."""
    store = item.store
    root = getattr(store, "root", None)
    if root is not None:
        return str(Path(root) / item.path / key)
    return f"{store}/{item.path}/{key}".replace("//", "/")


def _reason(err: Exception) -> str:
    text = str(err).splitlines()[0][:160] if str(err) else ""
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _chunk_ranges(array: zarr.Array, selection) -> list[tuple[slice, ...]]:
    """The storage chunks (shards where the array has them) that ``selection`` may touch; only a
    leading slice narrows the search, anything else scans every chunk."""
    shape = array.shape
    chunk = array.shards or array.chunks
    grid = [range(math.ceil(n / max(c, 1))) for n, c in zip(shape, chunk)]
    first = selection[0] if isinstance(selection, tuple) and selection else selection
    if grid and isinstance(first, slice):
        start, stop, _ = first.indices(shape[0])
        grid[0] = range(start // chunk[0], max(math.ceil(stop / chunk[0]), start // chunk[0] + 1))
    return [tuple(slice(i * c, min((i + 1) * c, n)) for i, c, n in zip(index, chunk, shape))
            for index in itertools.product(*grid)]


def _damaged_chunk(array: zarr.Array, selection) -> str | None:
    chunk = array.shards or array.chunks
    for region in _chunk_ranges(array, selection):
        try:
            array[region]
        except Exception:  # noqa: BLE001 - any failure of this one chunk marks it
            coords = tuple(r.start // max(c, 1) for r, c in zip(region, chunk))
            return file_of(array, array.metadata.encode_chunk_key(coords))
    return None


def read(array: zarr.Array, selection=Ellipsis, what: str = "", fix: str = "") -> np.ndarray:
    """``array[selection]``, or :class:`DamagedFileError` naming the damaged chunk file.

    Args:
        array: an open Zarr array.
        selection: what to read (any Zarr selection).
        what: the thing the array belongs to, for the message (e.g. ``prediction set 'p.zarr'``).
        fix: what to do about it, for the message.
    """
    try:
        return array[selection]
    except DogmaBenchError:
        raise
    except Exception as err:  # noqa: BLE001 - every codec and I/O failure is reported the same way
        where = _damaged_chunk(array, selection) or file_of(array, "c/...")
        raise DamagedFileError(_message(where, what, err, fix)) from None


def node(parent: zarr.Group, key: str, what: str = "", fix: str = ""):
    """``parent[key]`` (an array or group), or :class:`DamagedFileError` naming its ``zarr.json``."""
    try:
        return parent[key]
    except KeyError:
        raise
    except DogmaBenchError:
        raise
    except Exception as err:  # noqa: BLE001 - a broken zarr.json fails in many ways
        raise DamagedFileError(_message(file_of(parent, f"{key}/zarr.json"), what, err, fix)) from None


def _message(where: str, what: str, err: Exception, fix: str) -> str:
    owner = f" of {what}" if what else ""
    return (f"{where}{owner} cannot be read ({_reason(err)}): the file is damaged or cut short"
            + (f"; {fix}" if fix else ""))
