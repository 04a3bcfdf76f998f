"""``generate_labels``: cell labels and label boxes of a whole DOGMa sequence."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from dogma_bench.grid import GridSpec
from dogma_bench.labels.boxes import BoxRule, frame_boxes
from dogma_bench.labels.cells import CellRule, label_cells, occupancy_probability
from dogma_bench.labels.tracks import TrackRule, track_boxes

__all__ = ["LabelParams", "generate_labels", "labels_from_occupancy"]


@dataclass(frozen=True)
class LabelParams:
    """Every threshold of the label generation, grouped by stage (see each rule's docs)."""

    cells: CellRule = field(default_factory=CellRule)
    boxes: BoxRule = field(default_factory=BoxRule)
    tracks: TrackRule = field(default_factory=TrackRule)


def generate_labels(dogma: np.ndarray, grid: GridSpec, dt: float, ego_poses=None, params: LabelParams | None = None):
    """Labels of one sequence from its whole DOGMa ``[T, 7, rows, cols]``.

    Returns ``(cells uint8 [T, rows, cols], boxes DataFrame)``: cells 0 free/unknown, 1 static,
    2 dynamic; boxes with ``frame, track_id, x, y, width, length, yaw, vx, vy`` (grid frame).
    ``ego_poses`` ``[T, 3]``: a moving ego is not handled yet (the cell rule needs each cell's
    series in a fixed world frame); poses of a parked ego are accepted.
    """
    params = params or LabelParams()
    dogma = np.asarray(dogma)
    if dogma.ndim != 4 or dogma.shape[1] != 7 or dogma.shape[2:] != grid.shape:
        raise ValueError(f"dogma must be [T, 7, {grid.rows}, {grid.cols}], got {dogma.shape}")
    if ego_poses is not None:
        poses = np.asarray(ego_poses, dtype=np.float64)
        if poses.shape != (dogma.shape[0], 3):
            raise ValueError(f"ego_poses must be [T, 3] = [{dogma.shape[0]}, 3], got {poses.shape}")
        if np.abs(poses[:, :2] - poses[0, :2]).max() > grid.resolution / 2:
            raise ValueError("label generation for a moving ego is not implemented yet: the ego moved more than half a cell")
    return labels_from_occupancy(occupancy_probability(dogma), grid, dt, params)


def labels_from_occupancy(p_occ: np.ndarray, grid: GridSpec, dt: float, params: LabelParams | None = None):
    """:func:`generate_labels` from the occupancy probabilities ``[T, rows, cols]`` alone (all the
    rule needs: reading two of the seven channels keeps memory low at paper scale)."""
    params = params or LabelParams()
    cells = label_cells(p_occ, params.cells)
    dets = [frame_boxes(cells[t], p_occ[t], grid, params.boxes) for t in range(p_occ.shape[0])]
    boxes = track_boxes(dets, dt, params.tracks)
    return cells, boxes
