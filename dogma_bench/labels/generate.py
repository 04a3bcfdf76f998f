"""``generate_labels``: cell labels and label boxes of a whole DOGMa sequence."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dogma_bench.grid import GridSpec
from dogma_bench.labels.boxes import BoxRule, frame_regions, region_box, region_medians
from dogma_bench.labels.bridge import BridgeRule
from dogma_bench.labels.cells import CellRule, label_cells, occupancy_probability
from dogma_bench.labels.tracks import TrackRule, label_tracks

__all__ = ["LabelParams", "generate_labels", "labels_from_occupancy", "world_cells", "world_shifts"]


@dataclass(frozen=True)
class LabelParams:
    """Every threshold of the label generation, grouped by stage (see each rule's docs)."""

    cells: CellRule = field(default_factory=CellRule)
    boxes: BoxRule = field(default_factory=BoxRule)
    tracks: TrackRule = field(default_factory=TrackRule)
    bridge: BridgeRule = field(default_factory=BridgeRule)


def generate_labels(dogma: np.ndarray, grid: GridSpec, dt: float, ego_poses=None, params: LabelParams | None = None):
    """Labels of one sequence from its whole DOGMa ``[T, 7, rows, cols]``.

    Returns ``(cells uint8 [T, rows, cols], boxes DataFrame)``: cells 0 free/unknown, 1 static,
    2 dynamic; boxes with ``frame, track_id, x, y, width, length, yaw, vx, vy, occluded`` (grid
    frame; velocities over ground; ``occluded``: carried through a gap, unseen in that frame).
    ``ego_poses`` ``[T, 3]`` world poses ``(x, y, yaw)``: with a moving ego the sequence is
    labelled in a world frame and mapped back (:func:`labels_from_occupancy`), and the filter's
    velocity variances (channels 4 and 5) weed out structure seen to flicker.
    """
    params = params or LabelParams()
    dogma = np.asarray(dogma)
    if dogma.ndim != 4 or dogma.shape[1] != 7 or dogma.shape[2:] != grid.shape:
        raise ValueError(f"dogma must be [T, 7, {grid.rows}, {grid.cols}], got {dogma.shape}")
    variance = dogma[:, 4].astype(np.float32) + dogma[:, 5] if ego_poses is not None else None
    return labels_from_occupancy(occupancy_probability(dogma), grid, dt, params, ego_poses=ego_poses, velocity_variance=variance)


def world_shifts(ego_poses, frames: int, grid: GridSpec) -> np.ndarray:
    """The ego's displacement from frame 0 per frame, metres ``[T, 2]`` (east, north).

    The grid frame is centred on the ego with axes east and north (docs/conventions.md), so a
    frame's grid sits in the world at the ego's displacement.
    """
    if ego_poses is None:
        return np.zeros((frames, 2))
    poses = np.asarray(ego_poses, dtype=np.float64)
    if poses.shape != (frames, 3):
        raise ValueError(f"ego_poses must be [T, 3] = [{frames}, 3], got {poses.shape}")
    if not np.isfinite(poses).all():
        raise ValueError("ego_poses hold NaN or inf values")
    return poses[:, :2] - poses[0, :2]


def world_cells(p_occ: np.ndarray, offset: np.ndarray, resolution: float, rule: CellRule) -> np.ndarray:
    """Cell labels of a moving-ego sequence ``[T, rows, cols]``.

    Each frame's ``P_O`` is placed into one world grid at the ego's displacement ``offset``
    ``[T, 2]`` (m) rounded to whole cells (unknown, 0.5, where a frame does not reach), the
    rise-and-fall rule runs over each world cell's series, and the labels are read back.
    """
    T, rows, cols = p_occ.shape
    shift = np.rint(offset[:, ::-1] / resolution).astype(np.int64)  # (north -> row, east -> col)
    shift -= shift.min(axis=0)
    world = np.full((T, rows + shift[:, 0].max(), cols + shift[:, 1].max()), 0.5, dtype=np.float32)
    for t, (r, c) in enumerate(shift):
        world[t, r:r + rows, c:c + cols] = p_occ[t]
    labels = label_cells(world, rule)
    return np.stack([labels[t, r:r + rows, c:c + cols] for t, (r, c) in enumerate(shift)])


def labels_from_occupancy(p_occ: np.ndarray, grid: GridSpec, dt: float, params: LabelParams | None = None, ego_poses=None,
                          velocity_variance: np.ndarray | None = None):
    """:func:`generate_labels` from the occupancy probabilities ``[T, rows, cols]`` alone (all the
    rule needs: reading two of the seven channels keeps memory low at paper scale).

    With a moving ego (``ego_poses`` ``[T, 3]``, world frame) the cell rule runs in a world grid
    (:func:`world_cells`), the rectangles of each frame are found in its own grid and moved into
    the world by the ego's displacement for tracking (the sensor at the ego), and the tracked
    boxes are moved back into each frame's grid. ``velocity_variance`` ``[T, rows, cols]``
    (m²/s², the filter's ``var_v_east + var_v_north``), read only with a moving ego: tracks whose
    regions' median exceeds ``TrackRule.max_velocity_variance`` are dropped (the filter never
    settles on the velocity of structure that a moving rig sees flicker; a mover's it does).
    """
    params = params or LabelParams()
    offset = world_shifts(ego_poses, p_occ.shape[0], grid)
    # a parked ego (within a tenth of a cell) is labelled in its grid as it is
    moving = bool(np.abs(offset).max() > 0.1 * grid.resolution)
    cells = world_cells(p_occ, offset, grid.resolution, params.cells) if moving else label_cells(p_occ, params.cells)
    regions = [frame_regions(cells[t], p_occ[t], grid, params.boxes) for t in range(p_occ.shape[0])]
    if moving:
        regions = [[pts + offset[t] for pts in frame] for t, frame in enumerate(regions)]
    res, blur = grid.resolution, params.boxes.blur
    dets = [np.asarray([(*region_box(pts, res, blur), len(pts)) for pts in frame], dtype=np.float64).reshape(-1, 6)
            for frame in regions]
    variance = None
    if moving and velocity_variance is not None:  # the check that tells a mover from structure a moving rig sees flicker
        variance = [region_medians(cells[t], p_occ[t], velocity_variance[t], params.boxes) for t in range(p_occ.shape[0])]
    boxes = label_tracks(dets, dt, params.tracks, regions=regions, sensor=offset, resolution=res, blur=blur,
                         near_blur=params.boxes.near_blur, far_blur=params.boxes.far_blur, variance=variance,
                         bridge=params.bridge, p_occ=p_occ)
    if moving and len(boxes):
        f = boxes["frame"].to_numpy()
        boxes["x"] -= offset[f, 0]
        boxes["y"] -= offset[f, 1]
    return cells, boxes
