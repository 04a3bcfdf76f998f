"""``run_sequence``: a simulated sequence's scans -> measurement grids -> the filter."""

from __future__ import annotations

import numpy as np
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from dogma_bench.dogma.filter import CHANNELS, DogmaFilter
from dogma_bench.dogma.params import FilterParams, params_for_preset
from dogma_bench.dogma.sensor_model import MASS_EPS, SensorModel, measurement_grid
from dogma_bench.grid import PRESETS, GridSpec
from dogma_bench.scan import ScanSequence
from dogma_bench.geometry import rasterize_box

__all__ = ["run_sequence", "iter_sequence", "iter_states", "ego_motion_between", "ego_mask"]


def ego_motion_between(previous_pose, pose) -> tuple[float, float, float]:
    """The filter's ``ego_motion`` from one ego world pose to the next.

    The grid frame is centred on the ego with axes east and north (docs/conventions.md), so the
    new frame's origin sits at the ego's displacement and the axes do not turn.
    """
    return (float(pose[0] - previous_pose[0]), float(pose[1] - previous_pose[1]), 0.0)


def ego_mask(seq: ScanSequence, grid: GridSpec, frame: int) -> np.ndarray:
    """Cells covered by the ego's own body (grown by half a cell), bool ``[rows, cols]``."""
    mask = np.zeros(grid.shape, dtype=bool)
    rig = seq.rig
    yaw = float(seq.ego_poses[frame, 2])
    rasterize_box(mask, grid, 0.0, 0.0, rig.ego_width + grid.resolution, rig.ego_length + grid.resolution, yaw)
    return mask


def iter_states(scans, ego_poses: np.ndarray, dt: float, grid: GridSpec, params: FilterParams, model: SensorModel | None = None,
                seed: int = 0, unknown_masks=None):
    """The DOGMa over any scans: ``scans`` yields each frame's list of :class:`ScanFrame`,
    ``ego_poses`` ``[T, 3]`` the ego world poses; ``unknown_masks`` (optional) yields per frame a
    boolean ``[rows, cols]`` of cells to measure as unknown. Yields ``(frame, state)``."""
    dogma = DogmaFilter(grid, params, seed=seed)
    masks = iter(unknown_masks) if unknown_masks is not None else None
    for t, frame_scans in enumerate(scans):
        pose = ego_poses[t]
        m_occ, m_free = measurement_grid(frame_scans, grid, model, ego_pose=pose)
        if masks is not None:
            body = next(masks)
            m_occ[body] = MASS_EPS
            m_free[body] = MASS_EPS
        motion = None if t == 0 else ego_motion_between(ego_poses[t - 1], pose)
        yield t, dogma.step(m_occ, m_free, dt, ego_motion=motion)


def iter_sequence(
    sim_sequence: ScanSequence,
    grid: GridSpec | None = None,
    params: FilterParams | None = None,
    model: SensorModel | None = None,
    seed: int = 0,
):
    """Yield ``(frame, state)`` per frame, state float32 ``[7, rows, cols]`` (constant memory).

    Arguments as for :func:`run_sequence`.
    """
    seq = sim_sequence
    grid = grid or seq.grid
    if params is None:
        name = next((k for k, v in PRESETS.items() if v == grid), None)
        params = params_for_preset(name) if name else FilterParams()
    scans = (seq.scan(t) for t in range(seq.frames))
    bodies = (ego_mask(seq, grid, t) for t in range(seq.frames))
    yield from iter_states(scans, seq.ego_poses, seq.dt, grid, params, model, seed, bodies)


def run_sequence(
    sim_sequence: ScanSequence,
    grid: GridSpec | None = None,
    params: FilterParams | None = None,
    model: SensorModel | None = None,
    seed: int = 0,
    progress: bool | None = None,
) -> np.ndarray:
    """Run the DOGMa over a simulated sequence.

    Args:
        sim_sequence: from :func:`dogma_bench.sim.simulate`.
        grid: the grid (default: the recipe's preset).
        params: filter parameters (default: the preset's, else ``FilterParams()``).
        model: inverse sensor model (default ``SensorModel()``).
        seed: the filter's seed.
        progress: show a progress bar (default: for sequences of more than 20 frames).

    Returns:
        float32 ``[T, 7, rows, cols]`` in :data:`CHANNELS` order. Cells under the ego's own body
        are measured as unknown (its corner scanners see the body, which is not the scene).
    """
    seq = sim_sequence
    grid = grid or seq.grid
    out = np.empty((seq.frames, len(CHANNELS), grid.rows, grid.cols), np.float32)
    show = progress if progress is not None else seq.frames > 20
    with Progress(TextColumn("DOGMa"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), disable=not show, transient=True) as bar:
        task = bar.add_task("frames", total=seq.frames)
        for t, state in iter_sequence(seq, grid, params, model, seed):
            out[t] = state
            bar.advance(task)
    return out
