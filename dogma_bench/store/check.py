"""``info`` and ``check`` of a store: what is in it, and whether all of it is sound."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dogma_bench.store.fingerprint import fingerprint_header, sequence_digest, store_fingerprint, stored_array_digest
from dogma_bench.store.format import CLASS_NAMES, LABEL_BOX_COLUMNS, LABEL_BOX_DEFAULTS, SEQUENCES, TRUTH_BOX_COLUMNS
from dogma_bench.store.read import Store
from dogma_bench.store.versions import version_label

__all__ = ["StoreInfo", "store_info", "check_store", "size_on_disk"]

_FLOAT16_SLACK = 2e-3  # masses are stored as float16: their sum may exceed 1 by rounding


def size_on_disk(path: str) -> int:
    """Bytes of every file of a local store (or what fsspec reports for a URL)."""
    if "://" in path:
        import fsspec

        fs, root = fsspec.core.url_to_fs(path)
        return int(fs.du(root))
    total = 0
    for folder, _, files in os.walk(path):
        total += sum(os.path.getsize(Path(folder) / f) for f in files)
    return total


@dataclass
class StoreInfo:
    path: str
    sequences: int
    complete: int
    frames: int
    splits: dict
    objects: dict
    size_bytes: int
    raw_bytes: int
    fingerprint: str | None
    grid: dict
    labels: dict = field(default_factory=dict)
    version: str = "unpublished data set"  # "benchmark-small v2", or marked as an older version
    labels_version: int | None = None  # the label generation's version (None: before versions were kept)


def store_info(store: Store) -> StoreInfo:
    """Summary of a store: sequences, frames, splits, objects per class, size, fingerprint."""
    frames = complete = 0
    objects = {cls: {"tracks": 0, "boxes": 0} for cls in CLASS_NAMES}
    labels: dict[str, int] = {}
    parent = store.root[SEQUENCES]
    for seq in store.sequences:
        if seq not in parent:
            continue
        attrs = parent[seq].attrs
        if not attrs.get("complete"):
            continue
        complete += 1
        frames += int(attrs.get("frames", 0))
        for cls, counts in attrs.get("objects", {}).items():
            for k in ("tracks", "boxes"):
                objects.setdefault(cls, {"tracks": 0, "boxes": 0})[k] += int(counts.get(k, 0))
        status = store.labels_status(seq)
        labels[status] = labels.get(status, 0) + 1
    g = store.grid
    raw_per_frame = 7 * g.rows * g.cols * 2 + 2 * g.rows * g.cols  # dogma float16 + two uint8 cell arrays
    return StoreInfo(
        path=store.path, sequences=len(store.sequences), complete=complete, frames=frames,
        splits={k: len(v) for k, v in store.splits.items()}, objects=objects, size_bytes=size_on_disk(store.path),
        raw_bytes=raw_per_frame * frames, fingerprint=store.fingerprint, grid=g.to_dict(), labels=labels,
        version=version_label(store.fingerprint), labels_version=store.attrs.get("labels_version"),
    )


def _check_array(problems: list, where: str, array, dtype: str, shape: tuple) -> bool:
    if str(array.dtype) != dtype:
        problems.append(f"{where}: dtype {array.dtype}, expected {dtype}")
        return False
    if tuple(array.shape) != tuple(shape):
        problems.append(f"{where}: shape {tuple(array.shape)}, expected {tuple(shape)}")
        return False
    return True


def _check_sequence(store: Store, seq: str) -> tuple[list[str], dict]:
    """Problems found in one sequence, and the digest entries recomputed from its data."""
    problems: list[str] = []
    entries: dict = {}
    where = f"{SEQUENCES}/{seq}"
    parent = store.root[SEQUENCES]
    if seq not in parent:
        return [f"{where}: missing"], entries
    group = parent[seq]
    if not group.attrs.get("complete"):
        return [f"{where}: incomplete (no completion marker): run the build again to rebuild it"], entries
    g = store.grid
    T = int(group.attrs.get("frames", -1))
    expected = {
        "dogma": ("float16", (T, len(store.channels), g.rows, g.cols)),
        "truth/cells": ("uint8", (T, g.rows, g.cols)),
        "labels/cells": ("uint8", (T, g.rows, g.cols)),
        "ego_pose": ("float64", (T, 3)),
    }
    optional = {"truth/care": ("uint8", (T, g.rows, g.cols))}  # recorded drives: where truth was annotated
    for path, (dtype, shape) in {**expected, **optional}.items():
        try:
            array = group[path]
        except KeyError:
            if path not in optional:
                problems.append(f"{where}/{path}: missing")
            continue
        if not _check_array(problems, f"{where}/{path}", array, dtype, shape):
            continue
        try:
            entries[path] = (dtype, tuple(array.shape), stored_array_digest(array))
            _check_values(problems, f"{where}/{path}", path, array)
        except Exception as err:  # noqa: BLE001 - a corrupted chunk fails to decode
            problems.append(f"{where}/{path}: unreadable ({type(err).__name__}: {err})")
    for table, columns in (("truth/boxes", TRUTH_BOX_COLUMNS), ("labels/boxes", LABEL_BOX_COLUMNS)):
        lengths = set()
        for col, dtype in columns.items():
            path = f"{table}/{col}"
            try:
                array = group[path]
                if str(array.dtype) != dtype:
                    problems.append(f"{where}/{path}: dtype {array.dtype}, expected {dtype}")
                    continue
                lengths.add(array.shape[0])
                entries[path] = (dtype, tuple(array.shape), stored_array_digest(array))
            except KeyError:
                # a column added to the format later: absent (and not in the table's list) in older stores
                listed = group[table].attrs.get("columns", []) if table in group else []
                if not (table == "labels/boxes" and col in LABEL_BOX_DEFAULTS and col not in listed):
                    problems.append(f"{where}/{path}: missing")
            except Exception as err:  # noqa: BLE001
                problems.append(f"{where}/{path}: unreadable ({type(err).__name__}: {err})")
        if len(lengths) > 1:
            problems.append(f"{where}/{table}: columns of different lengths {sorted(lengths)}")
    if not problems and sequence_digest(entries) != group.attrs.get("digest"):
        problems.append(f"{where}: content does not match its digest (data changed after it was written)")
    return problems, entries


def _check_values(problems: list, where: str, path: str, array) -> None:
    if path == "dogma":
        for start in range(array.shape[0]):
            frame = array[start].astype(np.float32)
            if not np.isfinite(frame).all():
                problems.append(f"{where}: frame {start} has {int((~np.isfinite(frame)).sum())} NaN or inf values")
                return
            occ, free = frame[0], frame[1]
            if occ.min() < 0 or free.min() < 0 or occ.max() > 1 or free.max() > 1 or (occ + free).max() > 1 + _FLOAT16_SLACK:
                problems.append(f"{where}: frame {start} has masses outside [0, 1] or m_occ + m_free > 1")
                return
            if frame[4].min() < 0 or frame[5].min() < 0:
                problems.append(f"{where}: frame {start} has negative velocity variances")
                return
    elif path == "labels/cells":
        values = np.unique(array[...])
        if not set(values.tolist()) <= {0, 1, 2}:
            problems.append(f"{where}: values {sorted(set(values.tolist()) - {0, 1, 2})} are not 0, 1 or 2")
    elif path in ("truth/cells", "truth/care"):
        values = np.unique(array[...])
        if not set(values.tolist()) <= {0, 1}:
            problems.append(f"{where}: values other than 0 and 1")
    elif path == "ego_pose" and not np.isfinite(array[...]).all():
        problems.append(f"{where}: non-finite poses")


def check_store(store: Store, progress=None) -> list[str]:
    """Every problem found (empty list: the store is sound), each naming sequence and array."""
    problems: list[str] = []
    digests = {}
    for seq in store.sequences:
        found, _ = _check_sequence(store, seq)
        problems += found
        if not found:
            digests[seq] = store.group(seq).attrs["digest"]
        if progress:
            progress(seq)
    splits = store.splits
    listed = [s for v in splits.values() for s in v]
    if sorted(listed) != sorted(store.sequences):
        problems.append("root: the splits do not cover every sequence exactly once")
    if len(digests) == len(store.sequences):
        expected = store_fingerprint(fingerprint_header(store.attrs), digests)
        if store.fingerprint is None:
            problems.append("root: no fingerprint (the build did not finish): run the build again")
        elif store.fingerprint != expected:
            problems.append(f"root: fingerprint {store.fingerprint[:12]}… does not match the content ({expected[:12]}…)")
    return problems
