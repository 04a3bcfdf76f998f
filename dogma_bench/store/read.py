"""Reading a store: ``open_store(path)`` and the ``Store`` it returns."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import zarr

from dogma_bench import damage

from dogma_bench.grid import GridSpec
from dogma_bench.store.format import FORMAT_NAME, FORMAT_VERSION, LABELS_GENERATED, SEQUENCES, StoreError, check_sequence_id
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


def open_store(path: str | Path) -> "Store":
    """Open a store for reading; a missing, foreign or newer-format path is a ``StoreError``."""
    path = str(path)
    if _looks_local(path) and not Path(path).exists():
        raise StoreError(f"store {path!r} does not exist; build one with: dogma-bench build tiny --out {path}")
    attrs = root_attrs(path)
    if attrs is None:
        raise StoreError(f"{path!r} is not a dogma-bench store (no '{FORMAT_NAME}' root attributes)")
    if attrs.get("format_version", 0) > FORMAT_VERSION:
        raise StoreError(f"store {path!r} has format version {attrs['format_version']}; this toolkit reads up to {FORMAT_VERSION}: upgrade dogma-bench")
    return Store(path, attrs)


class Store:
    """Read access to a store. Arrays are read lazily; indices follow the file's dimensions."""

    def __init__(self, path: str, attrs: dict):
        self.path = path
        self.attrs = attrs
        self.root = zarr.open_group(path, mode="r")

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
        check_sequence_id(seq)
        parent = self.root[SEQUENCES] if SEQUENCES in self.root else None
        if parent is None or seq not in parent:
            raise StoreError(f"sequence {seq!r} is not in store {self.path!r}")
        return parent[seq]

    def is_complete(self, seq: str) -> bool:
        try:
            return bool(self.group(seq).attrs.get("complete", False))
        except StoreError:
            return False

    def frames(self, seq: str) -> int:
        return int(self.array(seq, "dogma").shape[0])

    def array(self, seq: str, name: str) -> zarr.Array:
        """Array (or group) ``name`` of a sequence; a broken ``zarr.json`` is a ``DamagedFileError`` naming it."""
        return damage.node(self.group(seq), name, *self._blame())

    def read(self, seq: str, name: str, selection=Ellipsis) -> np.ndarray:
        """Values of array ``name`` of a sequence; a damaged chunk is a ``DamagedFileError`` naming its file."""
        return damage.read(self.array(seq, name), selection, *self._blame())

    def _blame(self) -> tuple[str, str]:
        return f"store {self.path!r}", "rebuild the store (dogma-bench check names every damaged sequence)"

    def dogma(self, seq: str, frames=slice(None), dtype=np.float32) -> np.ndarray:
        """DOGMa frames ``[t, 7, rows, cols]`` (float32 by default; float16 on disk)."""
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
        return group["truth/care"][frames].astype(bool)

    def label_cells(self, seq: str, frames=slice(None)) -> np.ndarray:
        return self.read(seq, "labels/cells", frames)

    def truth_boxes(self, seq: str) -> pd.DataFrame:
        df = read_table(self.array(seq, "truth/boxes"), self._blame())
        df.insert(0, "sequence", seq)
        return df

    def label_boxes(self, seq: str) -> pd.DataFrame:
        df = read_table(self.array(seq, "labels/boxes"), self._blame())
        df.insert(0, "sequence", seq)
        return df

    def labels_status(self, seq: str) -> str:
        return str(self.group(seq)["labels"].attrs.get("status", "none"))

    def is_labelled(self, seq: str) -> bool:
        """Whether the sequence has generated labels (not merely none, or unavailable)."""
        return self.labels_status(seq) == LABELS_GENERATED
