"""Rectangles from the dynamic cells of one frame.

Connected regions of dynamic cells (8-neighbourhood, ``scipy.ndimage.label``) whose occupancy
is high (``P_O > min_occupancy``: the filter leaves a decaying trail behind movers) become one
rectangle each. Orientation from shapely's minimum-area rotated rectangle of the region's cell
centres; extents from the spread of the cell centres along and across that orientation plus one
cell (a cell count would make a one-cell pedestrian a third of its size).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy import ndimage

from dogma_bench.grid import GridSpec

__all__ = ["BoxRule", "frame_boxes"]

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class BoxRule:
    """Thresholds of the per-frame rectangle fitting.

    Attributes:
        min_occupancy: ``P_O`` a dynamic cell needs to join a region (0.8).
        min_cells: smallest region (2 cells).
        pad_cells: added to the spread of the cell centres along each axis, in cells (a region's
            outer cells hold its edges somewhere inside them).
        join_cells: regions closer than this many cells are one object (0; joining by one cell
            measured: box sizes and heading better, 0.17 / 0.14 m and 8.5 deg RMSE, but recall 0.45
            instead of 0.49 as neighbouring pedestrians merge).
    """

    min_occupancy: float = 0.8
    min_cells: int = 2
    pad_cells: float = 0.0
    join_cells: int = 0


def _orientation(px: np.ndarray, py: np.ndarray) -> float:
    """Heading of the long side of the minimum-area rectangle around the points (radians)."""
    if len(px) < 3:
        return float(np.arctan2(py[-1] - py[0], px[-1] - px[0])) if len(px) == 2 else 0.0
    rect = shapely.MultiPoint(np.column_stack([px, py])).minimum_rotated_rectangle
    if rect.geom_type != "Polygon":
        coords = np.asarray(rect.coords)
        return float(np.arctan2(coords[-1, 1] - coords[0, 1], coords[-1, 0] - coords[0, 0]))
    c = np.asarray(rect.exterior.coords)[:3]
    e1, e2 = c[1] - c[0], c[2] - c[1]
    edge = e1 if np.hypot(*e1) >= np.hypot(*e2) else e2
    return float(np.arctan2(edge[1], edge[0]))


def frame_boxes(labels: np.ndarray, p_occ: np.ndarray, grid: GridSpec, rule: BoxRule | None = None) -> np.ndarray:
    """Rectangles ``[K, 6]`` rows ``(x, y, width, length, yaw, cells)`` of one frame's dynamic regions.

    ``labels`` uint8 ``[rows, cols]`` (2 = dynamic), ``p_occ`` float ``[rows, cols]``.
    """
    rule = rule or BoxRule()
    mask = (labels == 2) & (p_occ > rule.min_occupancy)
    joined = ndimage.binary_dilation(mask, structure=_EIGHT, iterations=rule.join_cells) if rule.join_cells else mask
    regions, n = ndimage.label(joined, structure=_EIGHT)
    regions[~mask] = 0
    if n == 0:
        return np.zeros((0, 6))
    xs, ys = grid.cell_centers()
    out = []
    for k, sl in enumerate(ndimage.find_objects(regions), start=1):
        cells = regions[sl] == k
        count = int(cells.sum())
        if count < rule.min_cells:
            continue
        px, py = xs[sl][cells], ys[sl][cells]
        yaw = _orientation(px, py)
        c, s = np.cos(yaw), np.sin(yaw)
        along = px * c + py * s
        across = -px * s + py * c
        a_mid = 0.5 * (along.max() + along.min())
        b_mid = 0.5 * (across.max() + across.min())
        # at least one cell across: a region one cell thick still has a width
        length = max(along.max() - along.min() + rule.pad_cells * grid.resolution, grid.resolution)
        width = max(across.max() - across.min() + rule.pad_cells * grid.resolution, grid.resolution)
        x = a_mid * c - b_mid * s
        y = a_mid * s + b_mid * c
        if width > length:  # keep length along the heading axis
            width, length, yaw = length, width, yaw + np.pi / 2
        out.append((x, y, width, length, yaw, count))
    return np.asarray(out, dtype=np.float64).reshape(-1, 6)
