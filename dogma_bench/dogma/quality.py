"""How good is a DOGMa against the simulator's truth: velocity errors and false velocities.

``seq`` is a :class:`dogma_bench.sim.SimSequence` (its ``truth`` table and ``world`` polygons);
the filter package does not import the simulator, it only reads what a simulation hands it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import shapely
from shapely.geometry import Polygon

from dogma_bench.grid import GridSpec
from dogma_bench.geometry import rasterize_box

__all__ = ["velocity_errors", "static_cells", "static_speed_profile"]


def velocity_errors(seq, states: np.ndarray, grid: GridSpec | None = None, first_frame: int = 20,
                    min_visibility: float = 0.5, min_speed: float = 0.5, min_occupancy: float = 0.5) -> pd.DataFrame:
    """Per visible moving road user and frame: its truth velocity against the mean velocity of
    the occupied cells (``m_occ > min_occupancy``) inside its box.

    Returns a DataFrame with ``frame, track_id, cls, speed, cells, err_east, err_north, error``
    (m/s); rows only where the box holds at least two occupied cells.
    """
    grid = grid or seq.grid
    t = seq.truth
    rows = t[(t["frame"] >= first_frame) & (t["visibility"] > min_visibility) & (np.hypot(t["vx"], t["vy"]) > min_speed)]
    records = []
    for r in rows.itertuples(index=False):
        cells = np.zeros(grid.shape, bool)
        rasterize_box(cells, grid, r.x, r.y, r.width, r.length, r.yaw)
        cells &= states[r.frame, 0] > min_occupancy
        n = int(cells.sum())
        if n >= 2:
            ex = float(states[r.frame, 2][cells].mean() - r.vx)
            ey = float(states[r.frame, 3][cells].mean() - r.vy)
            records.append((r.frame, r.track_id, r.cls, float(np.hypot(r.vx, r.vy)), n, ex, ey, float(np.hypot(ex, ey))))
    return pd.DataFrame.from_records(records, columns=["frame", "track_id", "cls", "speed", "cells", "err_east", "err_north", "error"])


def static_cells(seq, grid: GridSpec | None = None, grow: float = 0.15) -> np.ndarray:
    """Cells whose centre lies within ``grow`` metres of static structure, bool ``[rows, cols]``
    (parked ego: the grid frame is the world frame)."""
    grid = grid or seq.grid
    xs, ys = grid.cell_centers()
    union = shapely.union_all([Polygon(p) for p in seq.world.polygons]).buffer(grow)
    return shapely.contains_xy(union, xs, ys)


def static_speed_profile(seq, states: np.ndarray, threshold: float = 1.0, min_occupancy: float = 0.6) -> np.ndarray:
    """Per frame, the share of occupied static-structure cells whose speed exceeds ``threshold``
    m/s: the false velocities of static structure."""
    static = static_cells(seq)
    speed = np.hypot(states[:, 2], states[:, 3])
    out = []
    for t in range(states.shape[0]):
        seen = static & (states[t, 0] > min_occupancy)
        out.append(float((speed[t][seen] > threshold).mean()) if seen.any() else 0.0)
    return np.asarray(out)
