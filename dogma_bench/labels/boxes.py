"""Rectangles from the dynamic cells of one frame.

Connected regions of dynamic cells (8-neighbourhood, ``scipy.ndimage.label``) whose occupancy
is high (``P_O > min_occupancy``: the filter leaves a decaying trail behind movers) become one
rectangle each. Orientation from shapely's minimum-area rotated rectangle of the region's cell
centres. Extents come from the region's *footprint*, each cell taken as the 0.2 m square it is
(the spread of the cell centres is not an object's size: a pedestrian is 2-3 cells across):

- :func:`footprint_extent` — the second moment of the cells' area along an axis, as the length
  of the uniform bar with that moment, ``sqrt(12 var(centres) + 0.6 res**2)``. For a filled region
  this is unbiased at any heading (the extremes of the cells are not: along a diagonal they
  overshoot by up to ``res * (sqrt(2) - 1)``), so it is the size of a region seen whole;
- :func:`footprint_span` — from the outermost cell edge to the other, what a region seen as one
  or two faces (an I or an L) spans.

The DOGMa draws an object wider than it is (the particles' spread and the inverse sensor model
mark cells beyond the outline): ``BoxRule.blur`` is taken off each side, a measured figure
(``docs/labels.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numba
import numpy as np
import shapely
from scipy import ndimage

from dogma_bench import detmath
from dogma_bench.grid import GridSpec

__all__ = ["BoxRule", "frame_boxes", "frame_regions", "region_medians", "footprint_extent", "footprint_span", "region_box"]

_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class BoxRule:
    """Thresholds of the per-frame rectangle fitting.

    Attributes:
        min_occupancy: ``P_O`` a dynamic cell needs to join a region (0.8).
        min_cells: smallest region (2 cells).
        blur: metres taken off each side of a footprint's second-moment extent (the DOGMa's
            occupied region reaches beyond an object's outline; 0 for an ideal raster). 0.08 m.
        near_blur: metres the outermost occupied cell edge lies beyond the object's face toward
            the sensor (taken off that side when placing a box, and off a span). 0.29 m.
        far_blur: the same on the side away from the sensor (taken off a span). 0.07 m.
            The three are measured on benchmark-small's train split (docs/labels.md).
        join_cells: regions closer than this many cells are one object (0; joining by one cell
            measured: box sizes and heading better but recall lower, as neighbouring pedestrians
            merge).
    """

    min_occupancy: float = 0.8
    min_cells: int = 2
    blur: float = 0.08
    near_blur: float = 0.29
    far_blur: float = 0.07
    join_cells: int = 0

    def __post_init__(self) -> None:
        if self.blur < 0 or self.near_blur < 0 or self.min_cells < 1 or self.join_cells < 0:
            raise ValueError(f"BoxRule needs blur >= 0, min_cells >= 1, join_cells >= 0; got {self}")


def _orientation(px: np.ndarray, py: np.ndarray) -> float:
    """Heading of the long side of the minimum-area rectangle around the points (radians)."""
    if len(px) < 3:
        return float(detmath.arctan2(py[-1] - py[0], px[-1] - px[0])) if len(px) == 2 else 0.0
    rect = shapely.MultiPoint(np.column_stack([px, py])).minimum_rotated_rectangle
    if rect.geom_type != "Polygon":
        coords = np.asarray(rect.coords)
        return float(detmath.arctan2(coords[-1, 1] - coords[0, 1], coords[-1, 0] - coords[0, 0]))
    c = np.asarray(rect.exterior.coords)[:3]
    e1, e2 = c[1] - c[0], c[2] - c[1]
    edge = e1 if np.hypot(*e1) >= np.hypot(*e2) else e2
    return float(detmath.arctan2(edge[1], edge[0]))


CELL_VARIANCE_SHARE = 0.6


def footprint_extent(proj: np.ndarray, resolution: float) -> float:
    """Length (m) of the uniform bar with the second moment of the cells' area along an axis.

    ``proj``: the cell centres projected on the axis (m). A square cell's own variance along any
    axis is ``res**2 / 12``; the centres of the cells a box covers spread a little more than the
    box's own area does (the lattice sampling), so only :data:`CELL_VARIANCE_SHARE` of it is added:
    over random placements and headings of rasterised boxes from 0.3 to 5 m that leaves no mean
    bias beyond 0.02 m (``tests/test_labels_boxes_tracks.py``), where the full share overshoots
    by up to 0.03 m on 2-3 cell sides.
    """
    d = proj - proj.mean()
    # np.sum, not a BLAS dot (whose kernel, and so its rounding, differs by CPU); res * res, not libm's pow
    return float(np.sqrt(12.0 * np.sum(d * d) / len(d) + CELL_VARIANCE_SHARE * (resolution * resolution)))


def footprint_span(proj: np.ndarray, yaw_to_grid: float, resolution: float) -> tuple[float, float]:
    """Outermost cell edges ``(lo, hi)`` along an axis at ``yaw_to_grid`` (rad) to the grid's axes.

    A square cell of side ``res`` projects to ``res (|cos| + |sin|)`` on such an axis.
    """
    s, c = detmath.sincos(yaw_to_grid)
    half = 0.5 * resolution * (abs(c) + abs(s))
    return float(proj.min() - half), float(proj.max() + half)


@lru_cache(maxsize=8)
def _centres(grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    return grid.cell_centers()


def frame_regions(labels: np.ndarray, p_occ: np.ndarray, grid: GridSpec, rule: BoxRule | None = None) -> list[np.ndarray]:
    """Cell centres ``[n, 2]`` (m) of each dynamic region of one frame with at least ``min_cells`` cells.

    ``labels`` uint8 ``[rows, cols]`` (2 = dynamic), ``p_occ`` float ``[rows, cols]``.
    """
    xs, ys = _centres(grid)
    return [np.column_stack([xs[sl][cells], ys[sl][cells]]) for sl, cells in _regions(labels, p_occ, rule or BoxRule())]


def _regions(labels: np.ndarray, p_occ: np.ndarray, rule: BoxRule) -> list[tuple[tuple[slice, slice], np.ndarray]]:
    """``(slice, cell mask within it)`` of each region :func:`frame_regions` keeps, in its order."""
    mask = (labels == 2) & (p_occ > rule.min_occupancy)
    joined = ndimage.binary_dilation(mask, structure=_EIGHT, iterations=rule.join_cells) if rule.join_cells else mask
    regions, n = ndimage.label(joined, structure=_EIGHT)
    regions[~mask] = 0
    if n == 0:
        return []
    out = []
    for k, sl in enumerate(ndimage.find_objects(regions), start=1):
        if sl is None:
            continue
        cells = regions[sl] == k
        if int(cells.sum()) >= rule.min_cells:
            out.append((sl, cells))
    return out


def region_medians(labels: np.ndarray, p_occ: np.ndarray, values: np.ndarray, rule: BoxRule | None = None) -> np.ndarray:
    """Median of ``values`` ``[rows, cols]`` over each region of :func:`frame_regions` (same order), ``[K]``."""
    return np.array([float(np.median(values[sl][cells])) for sl, cells in _regions(labels, p_occ, rule or BoxRule())])


def region_box(points: np.ndarray, resolution: float, blur: float = 0.0, yaw: float | None = None) -> tuple:
    """``(x, y, width, length, yaw)`` of one region's cell centres ``[n, 2]`` (m).

    ``yaw`` (rad): the heading to measure along (default: the minimum-area rectangle's long side).
    Centre: the middle of the footprint's span along and across; extents: the footprint's
    second moments (:func:`footprint_extent`) less ``blur`` on each side, at least a tenth of a cell.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    if yaw is None:
        yaw = _orientation(points[:, 0], points[:, 1])
    return _box_at_heading(points, float(yaw), float(resolution), float(blur))


# The label stages measure thousands of small regions per sequence, where NumPy's per-call cost
# was most of the time: the kernels below do per region what footprint_span / footprint_extent /
# region_box do on arrays, operation for operation (NumPy's pairwise sum, ``detmath.nb_sum``;
# sincos from detmath; no fused multiply-add), so the labels are the same to the last bit
# (tests/test_labels_kernels.py checks them against the array forms).


@numba.njit(inline="always")
def nb_span(proj, s, c, resolution):
    """:func:`footprint_span` of ``proj`` along an axis with ``(s, c) = sincos(yaw_to_grid)``."""
    half = 0.5 * resolution * (abs(c) + abs(s))
    return proj.min() - half, proj.max() + half


@numba.njit(inline="always")
def nb_extent(proj, resolution):
    """:func:`footprint_extent` of ``proj`` (1-D float64)."""
    n = proj.shape[0]
    mean = detmath.nb_sum(proj) / n
    sq = np.empty(n)
    for i in range(n):
        d = proj[i] - mean
        sq[i] = d * d
    return np.sqrt(12.0 * detmath.nb_sum(sq) / n + CELL_VARIANCE_SHARE * (resolution * resolution))


@numba.njit(inline="always")
def nb_axes(pts, s, c):
    """Points ``[n, 2]`` along ``(c, s)`` and across ``(-s, c)``: two arrays ``[n]``."""
    n = pts.shape[0]
    along = np.empty(n)
    across = np.empty(n)
    for j in range(n):
        along[j] = pts[j, 0] * c + pts[j, 1] * s
        across[j] = -pts[j, 0] * s + pts[j, 1] * c
    return along, across


@numba.njit(cache=True)
def _box_at_heading(points, yaw, resolution, blur):
    s, c = detmath.nb_sincos(yaw)
    along, across = nb_axes(points, s, c)
    a_lo, a_hi = nb_span(along, s, c, resolution)
    b_lo, b_hi = nb_span(across, s, c, resolution)
    a_mid, b_mid = 0.5 * (a_lo + a_hi), 0.5 * (b_lo + b_hi)
    length = max(nb_extent(along, resolution) - 2 * blur, 0.1 * resolution)
    width = max(nb_extent(across, resolution) - 2 * blur, 0.1 * resolution)
    x = a_mid * c - b_mid * s
    y = a_mid * s + b_mid * c
    if width > length:  # keep length along the heading axis
        return x, y, length, width, yaw + np.pi / 2
    return x, y, width, length, yaw


def frame_boxes(labels: np.ndarray, p_occ: np.ndarray, grid: GridSpec, rule: BoxRule | None = None) -> np.ndarray:
    """Rectangles ``[K, 6]`` rows ``(x, y, width, length, yaw, cells)`` of one frame's dynamic regions.

    ``labels`` uint8 ``[rows, cols]`` (2 = dynamic), ``p_occ`` float ``[rows, cols]``.
    """
    rule = rule or BoxRule()
    out = [(*region_box(pts, grid.resolution, rule.blur), len(pts)) for pts in frame_regions(labels, p_occ, grid, rule)]
    return np.asarray(out, dtype=np.float64).reshape(-1, 6)
