"""Is this store the benchmark? Its content is checked, not what its ``zarr.json`` claims.

A store's root ``zarr.json`` states a fingerprint and each sequence group's states a digest;
anyone can write any of them. Before an entry is ranked, :func:`verify_store`

1. recomputes the fingerprint from the header fields and the recorded sequence digests
   (:func:`dogma_bench.store.fingerprint.store_fingerprint`) and compares *that* with the published
   fingerprints (a tiny store claiming the benchmark's fingerprint fails here), and
2. re-hashes every array of the scored split's sequences from its chunks and compares each
   sequence with its recorded digest (a chunk altered after the build fails here).

The other splits are covered by step 1 only: their data is never read for a score. Step 2 reads
the scored split once (benchmark-small's test split: 10 sequences, about 0.5 GiB decoded;
``docs/leaderboard.md`` gives the time), one chunk row at a time, its size checked against the
memory budget before it is read.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import zarr

from dogma_bench import damage
from dogma_bench.errors import DogmaBenchError
from dogma_bench.limits import check_budget
from dogma_bench.store.fingerprint import ArrayHasher, fingerprint_header, sequence_digest, store_fingerprint
from dogma_bench.store.read import Store

__all__ = ["StoreVerdict", "verify_store", "content_fingerprint", "check_split_digests", "rehash_sequence"]


@dataclass
class StoreVerdict:
    """What the content of a store says it is.

    ``fingerprint``: recomputed from the header and the recorded digests (None where they are
    missing or malformed); ``problems``: every way the store differs from what it states, one line
    each (empty: the content is what the store says); ``is_benchmark``: the recomputed fingerprint
    is a published one and there are no problems.
    """

    fingerprint: str | None
    problems: list[str] = field(default_factory=list)
    is_benchmark: bool = False


def content_fingerprint(store: Store) -> tuple[str | None, list[str]]:
    """The fingerprint recomputed from ``store``'s header fields and recorded sequence digests, and the
    problems found doing so (a missing digest, malformed header, a claimed fingerprint that differs)."""
    where = f"store {store.path!r}"
    try:
        header = fingerprint_header(dict(store.attrs))
        digests = {}
        for seq in store.sequences:
            digest = store.group(seq).attrs.get("digest")
            if not isinstance(digest, str):
                return None, [f"{where}: sequence {seq!r} has no recorded digest (an unfinished build): run the build again"]
            digests[seq] = digest
        fingerprint = store_fingerprint(header, digests)
    except DogmaBenchError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        return None, [f"{where}: its root attributes are malformed ({type(err).__name__}: {err}); rebuild the store"]
    claimed = store.fingerprint
    if claimed != fingerprint:
        return fingerprint, [f"{where}: its zarr.json states the fingerprint {str(claimed)[:12]}…, but its header and "
                             f"sequence digests give {fingerprint[:12]}…: the stated fingerprint is not the content's"]
    return fingerprint, []


def _arrays(group: zarr.Group, prefix: str = ""):
    """Every array under ``group`` as ``(path inside the sequence, array)`` (the arrays a digest covers)."""
    for name, array in group.arrays():
        yield prefix + name, array
    for name, sub in group.groups():
        yield from _arrays(sub, f"{prefix}{name}/")


def _array_digest(array: zarr.Array, what: str, fix: str) -> str:
    """:func:`dogma_bench.store.fingerprint.stored_array_digest`, one chunk row at a time, each row's
    size checked against the memory budget and each read reported as a damaged file if it fails."""
    hasher = ArrayHasher()
    if array.ndim == 0 or array.shape[0] == 0:
        hasher.update(damage.read(array, Ellipsis, what, fix))
        return hasher.hexdigest()
    step = max(int(array.chunks[0]), 1)
    row_bytes = step * math.prod(int(n) for n in array.shape[1:]) * np.dtype(array.dtype).itemsize
    check_budget(row_bytes, f"{what}: array {array.path!r} read {step} rows of {list(array.shape)} at a time",
                 "rebuild the store with the toolkit's chunking")
    for start in range(0, array.shape[0], step):
        hasher.update(damage.read(array, slice(start, start + step), what, fix))
    return hasher.hexdigest()


def rehash_sequence(store: Store, seq: str) -> str:
    """A sequence's digest recomputed from every array stored in it (read-only)."""
    what, fix = f"store {store.path!r}", "rebuild the store (dogma-bench check names every damaged sequence)"
    entries = {path: (str(array.dtype), tuple(array.shape), _array_digest(array, what, fix))
               for path, array in _arrays(store.group(seq))}
    return sequence_digest(entries)


def check_split_digests(store: Store, split: str) -> list[str]:
    """One problem per sequence of ``split`` whose arrays, re-hashed, do not give its recorded digest."""
    problems = []
    for seq in store.split(split):
        recorded = store.group(seq).attrs.get("digest")
        if rehash_sequence(store, seq) != recorded:
            problems.append(f"store {store.path!r}: the data of {split} sequence {seq!r} does not match its recorded "
                            "digest (changed after the build); rebuild the store or copy it again")
    return problems


def verify_store(store: Store, split: str, published: tuple[str, ...]) -> StoreVerdict:
    """Check that ``store`` holds what it states (:func:`content_fingerprint`, then
    :func:`check_split_digests` of ``split`` where the header and digests could be read), and
    whether that is one of the ``published`` fingerprints."""
    fingerprint, problems = content_fingerprint(store)
    if fingerprint is not None:
        problems += check_split_digests(store, split)
    return StoreVerdict(fingerprint, problems, is_benchmark=not problems and fingerprint in published)
