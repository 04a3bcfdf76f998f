"""Training windows with their targets: DOGMa frames, static targets and anchor targets.

Each item is a window of ``T`` consecutive frames of one sequence (a ``DogmaWindows`` item),
optionally cut to a ``crop`` x ``crop`` square at a random position (the same square for every
frame of the window, drawn from the run's seed, the epoch and the item, so a run is
reproducible), with the targets of :func:`dogma_bench.targets.encode` computed on the cut grid.
Crops let a CPU see many more windows per hour; the network is fully convolutional, so it runs
on the whole grid at prediction time.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from dogma_bench.anchors import Anchors, store_anchors
from dogma_bench.grid import GridSpec
from dogma_bench.store.torch_dataset import DogmaWindows
from dogma_bench.targets import encode

__all__ = ["TargetWindows", "store_anchors", "collate_targets"]


class TargetWindows(Dataset):
    """Windows with targets. Items: ``x`` ``[T, C, r, c]`` float32 and the targets of
    :func:`dogma_bench.models.loss.grid_loss` without the batch axis."""

    def __init__(self, windows: DogmaWindows, grid: GridSpec, anchors: Anchors, crop: int | None = None, seed: int = 0):
        if crop is not None and (isinstance(crop, bool) or not isinstance(crop, int) or crop < 8
                                 or crop > min(grid.rows, grid.cols)):
            raise ValueError(f"crop must be a number of cells from 8 to {min(grid.rows, grid.cols)}, got {crop!r}")
        self.windows, self.grid, self.anchors, self.crop, self.seed = windows, grid, anchors, crop, seed
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.windows)

    def _crop_at(self, index: int) -> tuple[int, int]:
        if self.crop is None:
            return 0, 0
        rng = np.random.default_rng([self.seed, self.epoch, index])
        return (int(rng.integers(0, self.grid.rows - self.crop + 1)), int(rng.integers(0, self.grid.cols - self.crop + 1)))

    def __getitem__(self, index: int) -> dict:
        item = self.windows[index]
        x, cells, boxes = item["x"], item["cells"].numpy(), item["boxes"].numpy().astype(np.float64)
        grid = self.grid
        r0, c0 = self._crop_at(index)
        if self.crop is not None:
            n = self.crop
            x = x[..., r0 : r0 + n, c0 : c0 + n]
            cells = cells[:, r0 : r0 + n, c0 : c0 + n]
            # the cut grid is centred on the cut; move the boxes into its frame
            shift_x = (c0 + n / 2 - grid.cols / 2) * grid.resolution
            shift_y = (r0 + n / 2 - grid.rows / 2) * grid.resolution
            boxes = boxes.copy()
            boxes[:, 1] -= shift_x
            boxes[:, 2] -= shift_y
            grid = GridSpec(n, n, grid.resolution)
        T = x.shape[0]
        per_frame = [encode(boxes[boxes[:, 0] == t, 1:], grid, self.anchors) for t in range(T)]
        targets = {k: torch.from_numpy(np.stack([f[k] for f in per_frame])) for k in per_frame[0]}
        targets["static"] = torch.from_numpy((cells == 1).astype(np.float32))
        return {"x": x.contiguous(), **targets, "sequence": item["sequence"], "start": item["start"], "origin": (r0, c0)}


def collate_targets(batch: list[dict]) -> dict:
    out = {k: torch.stack([b[k] for b in batch]) for k in ("x", "static", "iou", "dw", "dl", "dori", "a_max")}
    out["sequence"] = [b["sequence"] for b in batch]
    out["start"] = [b["start"] for b in batch]
    return out
