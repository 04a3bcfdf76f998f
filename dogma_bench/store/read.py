"""Reading a store: ``open_store(path)`` and the ``Store`` it returns.

A store may come from a stranger (docs/security.md). Its root attributes are checked when it is
opened (:mod:`dogma_bench.store.attrs`); it is read without following links out of itself: the
root and its ``sequences`` folder are checked when it is opened, each sequence's folder the first
time it is read (:func:`dogma_bench.confined.check_confined`; the whole walk of a 2 GB store takes
seconds, a sequence's milliseconds); and every read is held to the memory budget from the array's
stated shape before it is made (:func:`dogma_bench.limits.check_budget`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import zarr

from dogma_bench import damage
from dogma_bench.confined import check_confined
from dogma_bench.grid import GridSpec
from dogma_bench.limits import check_budget
from dogma_bench.store.attrs import MAX_FRAMES, check_root_attrs
from dogma_bench.store.format import (FORMAT_NAME, FORMAT_VERSION, LABEL_BOX_COLUMNS, LABEL_BOX_DEFAULTS, LABELS_GENERATED,
                                      SEQUENCES, StoreError, check_sequence_id)
from dogma_bench.store.tables import read_table

__all__ = ["Store", "open_store", "is_store", "root_attrs"]


def _looks_local(path: str) -> bool:
    return "://" not in path


def root_attrs(path: str) -> dict | None:
    """The root attributes if ``path`` holds a dogma-bench store, else None."""
    try:
        root = zarr.open_group(path, mode="r")
    except Exception:  # noqa: BLE001 - anything unreadable is "not a store"
        return None
    attrs = dict(root.attrs)
    return attrs if attrs.get("format") == FORMAT_NAME else None


def is_store(path: str) -> bool:
    return root_attrs(path) is not None


def open_store(path: str | Path, keep_open: bool = False) -> "Store":
    """Open a store for reading; a missing, foreign or newer-format path is a ``StoreError``.

    ``keep_open``: the Store keeps every sequence group and array it opens (each open reads and
    parses a ``zarr.json``, milliseconds apiece); only for readers during whose use nothing
    writes the store (scoring), since a kept node does not see later writes."""
    path = str(path)
    if _looks_local(path) and not Path(path).exists():
        raise StoreError(f"store {path!r} does not exist; build one with: dogma-bench build tiny --out {path}")
    attrs = root_attrs(path)
    if attrs is None:
        raise StoreError(f"{path!r} is not a dogma-bench store (no '{FORMAT_NAME}' root attributes)")
    if _looks_local(path):  # the root and the sequences folder; each sequence's folder when it is read
        check_confined(path, f"store {path!r}", max_depth=2)
    version = attrs.get("format_version", 0)
    if isinstance(version, int) and version > FORMAT_VERSION:
        raise StoreError(f"store {path!r} has format version {version}; this toolkit reads up to {FORMAT_VERSION}: upgrade dogma-bench")
    check_root_attrs(f"store {path!r}", attrs)
    return Store(path, attrs, keep_open=keep_open)


def selected_bytes(shape: tuple[int, ...], itemsize: int, selection=Ellipsis) -> int:
    """Bytes that ``array[selection]`` of an array of ``shape`` returns: exact for integers and
    slices, the whole array for anything else (an upper bound)."""
    parts = selection if isinstance(selection, tuple) else (selection,)
    if selection is Ellipsis:
        parts = ()
    if len(parts) > len(shape) or any(p is Ellipsis for p in parts):
        return itemsize * math.prod(shape)
    total = itemsize
    for n, part in zip(shape, (*parts, *[slice(None)] * (len(shape) - len(parts)))):
        if isinstance(part, slice):
            total *= len(range(*part.indices(n)))
        elif not isinstance(part, (int, np.integer)):
            total *= n
    return total


class Store:
    """Read access to a store. Arrays are read lazily; indices follow the file's dimensions."""

    def __init__(self, path: str, attrs: dict, keep_open: bool = False):
        self.path = path
        self.attrs = attrs
        self.root = zarr.open_group(path, mode="r")
        self._confined: set[str] = set()  # sequences whose folder was checked for links out of the store
        self.keep_open = keep_open  # see open_store
        self._groups: dict[str, zarr.Group] = {}
        self._nodes: dict[tuple[str, str], zarr.Array | zarr.Group] = {}

    @property
    def grid(self) -> GridSpec:
        g = self.attrs["grid"]
        return GridSpec(g["rows"], g["cols"], g["resolution"])

    @property
    def channels(self) -> list[str]:
        return list(self.attrs["channels"])

    @property
    def dt(self) -> float:
        return float(self.attrs["dt"])

    @property
    def sequences(self) -> list[str]:
        return list(self.attrs["sequences"])

    @property
    def splits(self) -> dict[str, list[str]]:
        return {k: list(v) for k, v in self.attrs["splits"].items()}

    @property
    def fingerprint(self) -> str | None:
        return self.attrs.get("fingerprint")

    def split(self, name: str) -> list[str]:
        if name not in self.attrs["splits"]:
            raise StoreError(f"unknown split {name!r}; this store has {', '.join(self.attrs['splits'])}")
        return list(self.attrs["splits"][name])

    def group(self, seq: str) -> zarr.Group:
        """The group of sequence ``seq`` (its folder checked for links out of the store the first time)."""
        if seq in self._groups:
            return self._groups[seq]
        check_sequence_id(seq)
        parent = self.root[SEQUENCES] if SEQUENCES in self.root else None
        if parent is None or seq not in parent:
            raise StoreError(f"sequence {seq!r} is not in store {self.path!r}")
        if seq not in self._confined and _looks_local(self.path):
            check_confined(Path(self.path) / SEQUENCES / seq, f"store {self.path!r}, sequence {seq!r}")
            self._confined.add(seq)
        group = parent[seq]
        if self.keep_open:
            self._groups[seq] = group
        return group

    def is_complete(self, seq: str) -> bool:
        try:
            return bool(self.group(seq).attrs.get("complete", False))
        except StoreError:
            return False

    def frames(self, seq: str) -> int:
        """The frames of a sequence, from its ``dogma`` array, whose stated shape must be
        ``[T, channels, rows, cols]`` of this store with at most :data:`MAX_FRAMES` frames."""
        shape = tuple(self.array(seq, "dogma").shape)
        expected = (len(self.channels), self.grid.rows, self.grid.cols)
        if len(shape) != 4 or shape[1:] != expected or not 0 <= shape[0] <= MAX_FRAMES:
            raise StoreError(f"store {self.path!r}: sequence {seq!r} has a dogma array of shape {shape}, not "
                             f"[T <= {MAX_FRAMES}, {', '.join(map(str, expected))}] as the store's grid and channels state; "
                             "rebuild the store")
        return int(shape[0])

    def array(self, seq: str, name: str) -> zarr.Array:
        """Array (or group) ``name`` of a sequence; a broken ``zarr.json`` is a ``DamagedFileError`` naming it."""
        key = (seq, name)
        if key in self._nodes:
            return self._nodes[key]
        node = damage.node(self.group(seq), name, *self._blame())
        if self.keep_open:
            self._nodes[key] = node
        return node

    def read(self, seq: str, name: str, selection=Ellipsis) -> np.ndarray:
        """Values of array ``name`` of a sequence; a damaged chunk is a ``DamagedFileError`` naming its
        file, a selection whose stated size exceeds the memory budget a ``ResourceLimitError``."""
        array = self.array(seq, name)
        check_budget(selected_bytes(tuple(array.shape), array.dtype.itemsize, selection),
                     f"store {self.path!r}: {seq}/{name} of shape {tuple(array.shape)}", "rebuild the store")
        return damage.read(array, selection, *self._blame())

    def _blame(self) -> tuple[str, str]:
        return f"store {self.path!r}", "rebuild the store (dogma-bench check names every damaged sequence)"

    def dogma(self, seq: str, frames=slice(None), dtype=np.float32) -> np.ndarray:
        """DOGMa frames ``[t, 7, rows, cols]`` (float32 by default; float16 on disk)."""
        shape = (self.frames(seq), len(self.channels), self.grid.rows, self.grid.cols)
        check_budget(selected_bytes(shape, np.dtype(dtype).itemsize, frames),
                     f"store {self.path!r}: {seq}/dogma frames {frames} as {np.dtype(dtype).name}", "read fewer frames")
        return np.asarray(self.read(seq, "dogma", frames), dtype=dtype)

    def ego_pose(self, seq: str) -> np.ndarray:
        return self.read(seq, "ego_pose")

    def truth_cells(self, seq: str, frames=slice(None)) -> np.ndarray:
        return self.read(seq, "truth/cells", frames).astype(bool)

    def truth_care(self, seq: str, frames=slice(None)) -> np.ndarray | None:
        """Where truth was annotated, bool ``[t, rows, cols]`` (recorded drives); None: everywhere."""
        group = self.group(seq)
        if "truth" not in group or "care" not in group["truth"]:
            return None
        return self.read(seq, "truth/care", frames).astype(bool)

    def label_cells(self, seq: str, frames=slice(None)) -> np.ndarray:
        return self.read(seq, "labels/cells", frames)

    def truth_boxes(self, seq: str) -> pd.DataFrame:
        df = read_table(self.array(seq, "truth/boxes"), self._blame())
        df.insert(0, "sequence", seq)
        return df

    def label_boxes(self, seq: str) -> pd.DataFrame:
        """The label boxes of ``seq`` (``LABEL_BOX_COLUMNS``; a column an older store lacks reads
        as its ``LABEL_BOX_DEFAULTS`` value: ``occluded`` False)."""
        df = read_table(self.array(seq, "labels/boxes"), self._blame())
        for col, value in LABEL_BOX_DEFAULTS.items():
            if col not in df.columns:
                df[col] = np.full(len(df), value, dtype=LABEL_BOX_COLUMNS[col])
        df.insert(0, "sequence", seq)
        return df

    def labels_status(self, seq: str) -> str:
        return str(self.array(seq, "labels").attrs.get("status", "none"))

    def is_labelled(self, seq: str) -> bool:
        """Whether the sequence has generated labels (not merely none, or unavailable)."""
        return self.labels_status(seq) == LABELS_GENERATED
