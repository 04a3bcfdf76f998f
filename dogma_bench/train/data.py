"""Training windows with their targets: DOGMa frames, static targets and anchor targets.

Each item is a window of ``T`` consecutive frames of one sequence (a ``DogmaWindows`` item),
optionally cut to a ``crop`` x ``crop`` square at a random position (the same square for every
frame of the window, drawn from the run's seed, the epoch and the item, so a run is
reproducible), with the targets of :func:`dogma_bench.targets.encode` computed on the cut grid.

``supervision`` chooses what the targets come from: ``labels`` (the automatic labels, the
paper's protocol: label boxes, static and dynamic label cells) or ``truth`` (the simulator's
truth boxes visible enough to be scored, the others ignored; static = occupied (``m_occ`` > 0.5)
outside every road user, dynamic = occupied on one: the classes the segmentation is scored with).
Dynamic cells outside every box are *ignored* by the score terms (``care`` 0), as are the cells of
truth boxes too occluded to be scored.
With a truth horizon (the windows' ``hidden_horizon``), the truth boxes hidden for a bounded time
since their object was last seen are positives too, their cells weighted ``hidden_weight``
(target ``weight``, 1 elsewhere). :meth:`TargetWindows.chunk` gives any run of frames of a
sequence (stateful training walks sequences window after window).
Crops let a CPU see many more windows per hour; the network is fully convolutional, so it runs
on the whole grid at prediction time.
"""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from dogma_bench.anchors import Anchors, store_anchors
from dogma_bench.choices import SUPERVISIONS
from dogma_bench.geometry import rasterize_box
from dogma_bench.grid import GridSpec
from dogma_bench.store.torch_dataset import DogmaWindows
from dogma_bench.targets import encode

__all__ = ["SUPERVISIONS", "TARGETS", "TargetWindows", "store_anchors", "collate_targets"]

#: the target tensors of an item (those of both losses)
TARGETS = ("static", "dynamic", "iou", "dw", "dl", "dori", "a_max", "centre", "care", "weight")


class TargetWindows(Dataset):
    """Windows with targets. Items: ``x`` ``[T, C, r, c]`` float32 and the targets of
    :func:`dogma_bench.models.loss.grid_loss` without the batch axis."""

    def __init__(self, windows: DogmaWindows, grid: GridSpec, anchors: Anchors, crop: int | None = None, seed: int = 0,
                 supervision: str = "labels", hidden_weight: float = 1.0):
        if supervision not in SUPERVISIONS:
            raise ValueError(f"supervision must be one of {', '.join(SUPERVISIONS)}, got {supervision!r}")
        if supervision == "truth" and (windows.box_source != "truth" or not windows.truth_cells
                                       or "m_occ" not in windows.channel_names):
            raise ValueError("truth supervision needs windows with boxes='truth', truth_cells=True and the m_occ channel")
        self.supervision = supervision
        if crop is not None and (isinstance(crop, bool) or not isinstance(crop, int) or crop < 8
                                 or crop > min(grid.rows, grid.cols)):
            raise ValueError(f"crop must be a number of cells from 8 to {min(grid.rows, grid.cols)}, got {crop!r}")
        self.windows, self.grid, self.anchors, self.crop, self.seed = windows, grid, anchors, crop, seed
        self.hidden_weight = float(hidden_weight)
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.windows)

    def _crop_at(self, index: int) -> tuple[int, int]:
        if self.crop is None:
            return 0, 0
        rng = np.random.default_rng([self.seed, self.epoch, index])
        return (int(rng.integers(0, self.grid.rows - self.crop + 1)), int(rng.integers(0, self.grid.cols - self.crop + 1)))

    def sequence_crop(self, sequence: int) -> tuple[int, int]:
        """The crop origin of the ``sequence``-th sequence of the split for this epoch (one per run of it)."""
        if self.crop is None:
            return 0, 0
        rng = np.random.default_rng([self.seed, self.epoch, 1 << 20, sequence])
        return (int(rng.integers(0, self.grid.rows - self.crop + 1)), int(rng.integers(0, self.grid.cols - self.crop + 1)))

    def __getitem__(self, index: int) -> dict:
        seq, start = self.windows.items[index]
        return self.chunk(seq, start, self.windows.window, self._crop_at(index))

    def chunk(self, seq: str, start: int, length: int, origin: tuple[int, int] = (0, 0)) -> dict:
        """Frames ``start … start + length − 1`` of ``seq`` with their targets, cut at ``origin`` (with a crop)."""
        grid = self.grid
        r0, c0 = origin
        n = self.crop
        # only the crop is read from the store (DogmaWindows.read_frames)
        item = self.windows.read_frames(seq, start, length, *((None, None) if n is None else (slice(r0, r0 + n), slice(c0, c0 + n))))
        x, cells, boxes = item["x"], item["cells"].numpy(), item["boxes"].numpy().astype(np.float64)
        ignored = item["ignored"].numpy().astype(np.float64) if "ignored" in item else np.zeros((0, 6))
        hidden = item["hidden"].numpy().astype(np.float64) if "hidden" in item else np.zeros((0, 6))
        if n is not None:
            # the cut grid is centred on the cut; move the boxes into its frame
            shift = np.array([0.0, (c0 + n / 2 - grid.cols / 2) * grid.resolution, (r0 + n / 2 - grid.rows / 2) * grid.resolution,
                              0.0, 0.0, 0.0])
            boxes, ignored, hidden = boxes - shift, ignored - shift, hidden - shift
            grid = GridSpec(n, n, grid.resolution)
        T = x.shape[0]
        per_frame = []
        for t in range(T):
            seen, remembered = boxes[boxes[:, 0] == t, 1:], hidden[hidden[:, 0] == t, 1:]
            frame = encode(np.concatenate([seen, remembered]), grid, self.anchors, ignore=ignored[ignored[:, 0] == t, 1:])
            frame["weight"] = np.ones((grid.rows, grid.cols), np.float32)
            if len(remembered) and self.hidden_weight != 1.0:
                mask, visible = np.zeros((grid.rows, grid.cols), bool), np.zeros((grid.rows, grid.cols), bool)
                for box in remembered:
                    rasterize_box(mask, grid, *box)
                for box in seen:
                    rasterize_box(visible, grid, *box)
                frame["weight"][mask & ~visible] = self.hidden_weight
            per_frame.append(frame)
        targets = {k: torch.from_numpy(np.stack([f[k] for f in per_frame])) for k in per_frame[0]}
        if self.supervision == "labels":
            static, dynamic = cells == 1, cells == 2
        else:
            occupied = x[:, self.windows.channel_names.index("m_occ")].numpy() > 0.5
            road_user = item["truth_cells"].numpy()
            static, dynamic = occupied & ~road_user, occupied & road_user
        targets["static"] = torch.from_numpy(static.astype(np.float32))
        targets["dynamic"] = torch.from_numpy(dynamic.astype(np.float32))
        # a moving object's cells without a box (the labels missed it, or it is not labelled yet)
        # are no background: the score terms leave them out, or hard-negative mining would pick
        # exactly them and teach the network to hide real objects
        targets["care"][torch.from_numpy(dynamic) & (targets["a_max"] == 0)] = 0.0
        return {"x": x.contiguous(), **targets, "sequence": item["sequence"], "start": item["start"], "origin": (r0, c0)}


def collate_targets(batch: list[dict]) -> dict:
    out = {k: torch.stack([b[k] for b in batch]) for k in ("x", *TARGETS)}
    out["sequence"] = [b["sequence"] for b in batch]
    out["start"] = [b["start"] for b in batch]
    return out
