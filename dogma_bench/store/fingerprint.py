"""Content hashes: of an array, of a sequence group, of a whole store.

A sequence's digest covers every array and table column in it (path, dtype, shape and the
decoded values in C order), so it is the same however and wherever the sequence was written.
The store fingerprint covers the format version, grid, channels, dt, recipe, seed, splits and
every sequence's digest: the same recipe and seed give the same fingerprint whether built with
1 or 4 workers, serially or on Dask, in one go or resumed after a kill.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
import zarr

from dogma_bench.store.format import SEQUENCES, StoreError
from dogma_bench.store.versions import LABELS_VERSION, find_version

__all__ = ["ArrayHasher", "array_digest", "finalize_store", "fingerprint_header", "restamp_digest", "sequence_digest",
           "store_fingerprint", "stored_array_digest"]


class ArrayHasher:
    """sha256 of an array fed in C-order pieces (e.g. frame by frame)."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()

    def update(self, values: np.ndarray) -> None:
        self._h.update(np.ascontiguousarray(values).tobytes())

    def hexdigest(self) -> str:
        return self._h.hexdigest()


def array_digest(values: np.ndarray) -> str:
    h = ArrayHasher()
    h.update(values)
    return h.hexdigest()


def stored_array_digest(array: zarr.Array) -> str:
    """The digest of a stored array, read one chunk row (first-axis chunk) at a time."""
    h = ArrayHasher()
    if array.ndim == 0 or array.shape[0] == 0:
        h.update(array[...])
        return h.hexdigest()
    step = array.chunks[0]
    for start in range(0, array.shape[0], step):
        h.update(array[start : start + step])
    return h.hexdigest()


def sequence_digest(entries: dict[str, tuple[str, tuple[int, ...], str]]) -> str:
    """Combine ``{path: (dtype, shape, array digest)}`` into one digest (order-independent)."""
    lines = [f"{path}|{dtype}|{list(shape)}|{digest}" for path, (dtype, shape, digest) in sorted(entries.items())]
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()


def store_fingerprint(header: dict, digests: dict[str, str]) -> str:
    """The fingerprint of a store from its defining header and every sequence's digest."""
    payload = {"header": header, "sequences": sorted(digests.items())}
    return hashlib.sha256(json.dumps(payload, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def fingerprint_header(attrs: dict) -> dict:
    """The root attributes that define a store's content (the recipe without its name)."""
    recipe = dict(attrs["recipe"])
    recipe.pop("name", None)
    return {
        "format_version": attrs["format_version"],
        "grid": attrs["grid"],
        "channels": attrs["channels"],
        "dt": attrs["dt"],
        "recipe": recipe,
        "seed": attrs["seed"],
        "sequences": attrs["sequences"],
        "splits": attrs["splits"],
        "source": attrs.get("source", "simulation"),
    }


def restamp_digest(group: zarr.Group, known: dict[str, tuple] | None = None) -> str:
    """Recompute a sequence's digest from every array and table column stored in it.

    ``known``: ``{path: (dtype, shape, digest)}`` of arrays the caller wrote itself and has not
    changed since (what :func:`dogma_bench.store.write.write_sequence` hashed on the way); an
    array of that path, dtype and shape is not read back. Every other array is read and hashed.
    """
    entries = {}
    known = known or {}

    def walk(g: zarr.Group, prefix: str) -> None:
        for name, arr in g.arrays():
            path = prefix + name
            entry = known.get(path)
            if entry is not None and entry[:2] == (str(arr.dtype), tuple(arr.shape)):
                entries[path] = (entry[0], tuple(entry[1]), entry[2])
            else:
                entries[path] = (str(arr.dtype), tuple(arr.shape), stored_array_digest(arr))
        for name, sub in g.groups():
            walk(sub, f"{prefix}{name}/")

    walk(group, "")
    digest = sequence_digest(entries)
    group.attrs["digest"] = digest
    return digest


def finalize_store(root: zarr.Group, ids: list[str]) -> str:
    """Set the fingerprint from every sequence's digest (all must be complete)."""
    digests = {}
    parent = root[SEQUENCES]
    for seq in ids:
        attrs = parent[seq].attrs
        if not attrs.get("complete"):
            raise StoreError(f"sequence {seq} is not complete; run the build again")
        digests[seq] = attrs["digest"]
    fingerprint = store_fingerprint(fingerprint_header(dict(root.attrs)), digests)
    version = find_version(fingerprint)
    # every sequence was labelled by this toolkit before it could be finalised
    root.attrs.update({"fingerprint": fingerprint, "labels_version": LABELS_VERSION,
                       "dataset_version": {"name": version.name, "version": version.version} if version else None})
    return fingerprint
