"""Training access: a torch ``Dataset`` of windows of consecutive frames from a store.

Each item is a window of ``window`` frames of one sequence: the DOGMa channels (all seven, the
two masses as in the paper's second experiment, or any list of channel names), the label cells
and the label boxes of those frames. The store is opened lazily in each process, so the dataset
works with ``DataLoader(num_workers > 0)``; use :func:`collate_windows` to batch the boxes.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from dogma_bench.choices import CHANNEL_SETS, OCCLUDED_LABELS
from dogma_bench.conventions import MIN_VISIBILITY
from dogma_bench.limits import check_budget
from dogma_bench.store.attrs import frame_bytes
from dogma_bench.store.format import StoreError
from dogma_bench.store.read import Store, open_store

__all__ = ["DogmaWindows", "collate_windows", "CHANNEL_SETS", "OCCLUDED_LABELS"]


class DogmaWindows(Dataset):
    """Windows of ``window`` consecutive frames, every ``stride`` frames, of one split.

    Items are dicts: ``x`` float32 ``[T, C, rows, cols]``, ``cells`` uint8 ``[T, rows, cols]``
    (label cells), ``boxes`` float32 ``[K, 6]`` rows ``(t, x, y, width, length, yaw)`` with ``t``
    the frame within the window, ``sequence`` and ``start`` (first frame).

    ``boxes="truth"``: ``boxes`` are the simulator's truth boxes visible enough to be scored
    (visibility ≥ 0.3, docs/scoring-protocol.md) and ``ignored`` ``[J, 6]`` the others, which
    scoring ignores; ``truth_cells`` adds ``truth_cells`` bool ``[T, rows, cols]``.
    ``hidden_horizon`` (truth boxes only): ``hidden`` ``[H, 6]`` holds the ignored boxes whose
    track was visible enough to be scored at most that many frames before (and ``ignored`` the
    rest), the objects a memory can still know of.

    ``occluded`` (label boxes): the boxes the labels carried through an occlusion go to
    ``ignored`` (``"ignore"``, as hidden truth is) or to ``boxes`` (``"positive"``: a model with
    memory is asked to keep hidden objects).
    """

    def __init__(self, path: str, split: str = "train", window: int = 8, stride: int | None = None,
                 channels: str | Sequence[str] = "all", truth_cells: bool = False, boxes: str = "labels",
                 hidden_horizon: int = 0, occluded: str = "ignore"):
        if boxes not in ("labels", "truth"):
            raise ValueError(f"boxes must be 'labels' or 'truth', got {boxes!r}")
        if occluded not in OCCLUDED_LABELS:
            raise ValueError(f"occluded must be one of {', '.join(OCCLUDED_LABELS)}, got {occluded!r}")
        self.occluded = occluded
        store = open_store(path)
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be a positive number of frames, got {window!r}")
        stride = window if stride is None else stride
        if isinstance(stride, bool) or not isinstance(stride, int) or stride < 1:
            raise ValueError(f"stride must be a positive number of frames, got {stride!r}")
        names = CHANNEL_SETS[channels] if isinstance(channels, str) and channels in CHANNEL_SETS else channels
        if isinstance(names, str):
            raise ValueError(f"channels {channels!r}: use 'all', 'masses' or a list of channel names")
        unknown = [c for c in names if c not in store.channels]
        if unknown or not names:
            raise ValueError(f"unknown channels {unknown}; the store has {', '.join(store.channels)}")
        grid = store.grid
        check_budget(window * frame_bytes(grid.rows, grid.cols, len(names)),
                     f"store {str(path)!r}: a window of {window} frames of {grid.rows} × {grid.cols} cells", "use a shorter --window")
        self.path = str(path)
        self.window = window
        self.channel_names = tuple(names)
        self.channel_index = [store.channels.index(c) for c in names]
        self.truth_cells = truth_cells
        self.box_source = boxes
        if isinstance(hidden_horizon, bool) or not isinstance(hidden_horizon, int) or hidden_horizon < 0:
            raise ValueError(f"hidden_horizon must be a non-negative number of frames, got {hidden_horizon!r}")
        if hidden_horizon and boxes != "truth":
            raise ValueError("hidden_horizon needs boxes='truth' (the visibility is the truth's)")
        self.hidden_horizon = hidden_horizon
        self.items: list[tuple[str, int]] = []
        for seq in store.split(split):
            if not store.is_complete(seq):
                raise StoreError(f"sequence {seq} of {path!r} is incomplete; finish the build first")
            frames = store.frames(seq)
            self.items += [(seq, start) for start in range(0, frames - window + 1, stride)]
        self._store: Store | None = None
        self._boxes: dict[str, object] = {}

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_store"] = None  # each worker process opens its own
        state["_boxes"] = {}
        return state

    @property
    def store(self) -> Store:
        if self._store is None:
            self._store = open_store(self.path)
        return self._store

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, i: int) -> dict:
        return self.read(i)

    def read(self, i: int, rows: slice | None = None, cols: slice | None = None) -> dict:
        """Item ``i``, optionally only the cells ``[rows, cols]`` of every frame (a crop).

        A crop is selected in the zarr read itself, per channel, so that neither the window's
        whole float16 frames nor their float32 copy is ever held in memory: at the paper scale a
        whole 8-frame window is 0.18 GB as float32, a 96² crop of it 2 MB (``python -m benchmarks
        loader`` measures both). Boxes stay in the whole grid's frame, as for a whole item.
        """
        seq, start = self.items[i]
        return self.read_frames(seq, start, self.window, rows, cols)

    def read_frames(self, seq: str, start: int, length: int, rows: slice | None = None,
                    cols: slice | None = None) -> dict:
        """Frames ``start … start + length − 1`` of ``seq`` as an item (what :meth:`read` gives for a
        window), for training that walks a sequence window after window."""
        frames = slice(start, start + length)
        rows = slice(None) if rows is None else rows
        cols = slice(None) if cols is None else cols
        dogma = self.store.group(seq)["dogma"]
        if len(self.channel_index) == dogma.shape[1] and self.channel_index == list(range(dogma.shape[1])):
            x = dogma[frames, :, rows, cols].astype(np.float32)
        else:  # one read per channel: a fancy index would read every channel
            x = np.stack([dogma[frames, c, rows, cols] for c in self.channel_index], axis=1).astype(np.float32)
        item = {
            "x": torch.from_numpy(x),
            "cells": torch.from_numpy(np.asarray(self.store.label_cells(seq, (frames, rows, cols)))),
            "sequence": seq,
            "start": start,
        }
        if seq not in self._boxes:
            self._boxes[seq] = self.store.label_boxes(seq) if self.box_source == "labels" else _with_hidden_age(
                self.store.truth_boxes(seq))
        boxes = self._boxes[seq]
        in_window = boxes[(boxes["frame"] >= start) & (boxes["frame"] < start + length)]
        if self.box_source == "truth":
            visible = in_window["visibility"].to_numpy() >= MIN_VISIBILITY
            remembered = ~visible & (in_window["hidden_age"].to_numpy() <= self.hidden_horizon)
            item["ignored"] = _box_table(in_window[~visible & ~remembered], start)
            if self.hidden_horizon:
                item["hidden"] = _box_table(in_window[remembered], start)
            in_window = in_window[visible]
        elif self.occluded == "ignore":
            hidden = in_window["occluded"].to_numpy(bool)
            item["ignored"] = _box_table(in_window[hidden], start)
            in_window = in_window[~hidden]
        item["boxes"] = _box_table(in_window, start)
        if self.truth_cells:
            item["truth_cells"] = torch.from_numpy(self.store.truth_cells(seq, (frames, rows, cols)))
        return item


def _with_hidden_age(boxes):
    """Truth boxes with ``hidden_age``: frames since the track was last visible enough to be scored
    (0 when it is now; a large number when it never was)."""
    boxes = boxes.sort_values(["track_id", "frame"], kind="stable").copy()
    seen = boxes["frame"].where(boxes["visibility"] >= MIN_VISIBILITY)
    last_seen = seen.groupby(boxes["track_id"]).ffill()
    boxes["hidden_age"] = (boxes["frame"] - last_seen).fillna(np.iinfo(np.int32).max).astype(np.int64)
    return boxes.sort_index()


def _box_table(boxes, start: int) -> torch.Tensor:
    """Rows ``(t, x, y, width, length, yaw)`` float32 ``[K, 6]``, ``t`` counted from ``start``."""
    table = np.column_stack([boxes["frame"].to_numpy() - start, boxes[["x", "y", "width", "length", "yaw"]].to_numpy()])
    return torch.from_numpy(table.astype(np.float32).reshape(-1, 6))


def collate_windows(batch: list[dict]) -> dict:
    """Stack windows into a batch: ``x`` ``[B, T, C, r, c]``, ``cells`` ``[B, T, r, c]``; ``boxes``
    stays a list of ``[K_i, 6]`` tensors (their counts differ)."""
    out = {"x": torch.stack([b["x"] for b in batch]), "cells": torch.stack([b["cells"] for b in batch]),
           "boxes": [b["boxes"] for b in batch], "sequence": [b["sequence"] for b in batch],
           "start": torch.tensor([b["start"] for b in batch])}
    if "truth_cells" in batch[0]:
        out["truth_cells"] = torch.stack([b["truth_cells"] for b in batch])
    return out
