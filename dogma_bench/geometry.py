"""Planar geometry shared by every stage: rotated boxes (corners, rasterised on a grid), polygon edges, paths.

The layer below the simulator, the filter, the labels and the targets: it knows the grid
(``dogma_bench.grid``) and nothing else of the project.

Boxes follow docs/conventions.md: ``(x, y, width, length, yaw)`` with ``length`` along the heading
``yaw`` (radians CCW from east) and ``width`` across it.
"""

from __future__ import annotations

import numba
import numpy as np

from dogma_bench import detmath
from dogma_bench.grid import GridSpec

__all__ = [
    "box_corners",
    "rasterize_box",
    "rasterize_boxes",
    "polygon_segments",
    "rects_overlap",
    "regular_polygon",
    "resample_path",
    "fillet_path",
    "wrap_angle",
]


def wrap_angle(angle):
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def box_corners(x, y, width, length, yaw) -> np.ndarray:
    """Corners of rotated boxes, counter-clockwise, shape ``[..., 4, 2]`` in metres."""
    x, y, width, length, yaw = np.broadcast_arrays(*map(np.asarray, (x, y, width, length, yaw)))
    s, c = detmath.sincos(yaw)
    hl, hw = length / 2.0, width / 2.0
    # local corners (along, across): front-right, front-left, rear-left, rear-right (CCW)
    along = np.stack([hl, hl, -hl, -hl], axis=-1)
    across = np.stack([-hw, hw, hw, -hw], axis=-1)
    cx = x[..., None] + along * c[..., None] - across * s[..., None]
    cy = y[..., None] + along * s[..., None] + across * c[..., None]
    return np.stack([cx, cy], axis=-1)


def regular_polygon(x: float, y: float, radius: float, sides: int = 8, phase: float = 0.0) -> np.ndarray:
    """A regular polygon (CCW, ``[sides, 2]``) approximating a circle of ``radius`` metres."""
    angles = phase + np.arange(sides) * 2 * np.pi / sides
    s, c = detmath.sincos(angles)
    return np.stack([x + radius * c, y + radius * s], axis=-1)


def polygon_segments(polygon: np.ndarray) -> np.ndarray:
    """Closed polygon ``[K, 2]`` to its edges ``[K, 4]`` as ``(x0, y0, x1, y1)``."""
    polygon = np.asarray(polygon, dtype=np.float64)
    nxt = np.roll(polygon, -1, axis=0)
    return np.concatenate([polygon, nxt], axis=1)


def rects_overlap(rects: np.ndarray, others: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Separating-axis test of rectangles ``[K, 4, 2]`` against rectangles ``[M, 4, 2]``.

    Returns a boolean ``[K, M]``: True where a pair overlaps or comes closer than ``margin``
    metres along every one of its four separating axes (so a gap below ``margin`` counts as
    contact; with ``margin = 0`` touching edges do not count).
    """
    rects = np.ascontiguousarray(rects, dtype=np.float64)
    others = np.ascontiguousarray(others, dtype=np.float64)
    k, m = rects.shape[0], others.shape[0]
    out = np.zeros((k, m), dtype=bool)
    if k and m:
        _rects_overlap(rects, others, float(margin), out)
    return out


@numba.njit(cache=True)
def _rects_overlap(rects, others, margin, out):
    """:func:`rects_overlap` pair by pair. Compiled: the simulator calls it ~80 times per frame on a
    few boxes each, where NumPy's broadcasting cost more than the arithmetic. Each value is
    computed as the array form computed it (an edge over its length, ``sqrt(x*x + y*y)``; a
    projection ``x*ax + y*ay``; no fused multiply-add), so the decisions are the same."""
    axes = np.empty((4, 2))
    for i in range(rects.shape[0]):
        a = rects[i]
        for j in range(others.shape[0]):
            b = others[j]
            for n in range(2):  # the edges 0->1 and 1->2 of each rectangle
                axes[n, 0] = a[n + 1, 0] - a[n, 0]
                axes[n, 1] = a[n + 1, 1] - a[n, 1]
                axes[n + 2, 0] = b[n + 1, 0] - b[n, 0]
                axes[n + 2, 1] = b[n + 1, 1] - b[n, 1]
            apart = False
            for n in range(4):
                length = np.sqrt(axes[n, 0] * axes[n, 0] + axes[n, 1] * axes[n, 1])
                ax, ay = axes[n, 0] / length, axes[n, 1] / length
                a_lo, a_hi = np.inf, -np.inf
                b_lo, b_hi = np.inf, -np.inf
                for c in range(4):
                    pa = a[c, 0] * ax + a[c, 1] * ay
                    pb = b[c, 0] * ax + b[c, 1] * ay
                    a_lo, a_hi = min(a_lo, pa), max(a_hi, pa)
                    b_lo, b_hi = min(b_lo, pb), max(b_hi, pb)
                gap = max(b_lo - a_hi, a_lo - b_hi)
                if not gap < margin:
                    apart = True
                    break
            out[i, j] = not apart


def fillet_path(points: np.ndarray, radius: float, arc_step: float = 0.2) -> np.ndarray:
    """Replace each interior corner of a polyline by a circular arc of (at most) ``radius``.

    The radius at a corner shrinks so that the arc's tangent points stay within half of
    each adjacent segment. Returns the new polyline ``[M, 2]``.
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 3 or radius <= 0:
        return points
    out = [points[0]]
    for i in range(1, len(points) - 1):
        p_prev, p, p_next = points[i - 1], points[i], points[i + 1]
        d1 = p - p_prev
        d2 = p_next - p
        l1, l2 = np.sqrt(d1[0] * d1[0] + d1[1] * d1[1]), np.sqrt(d2[0] * d2[0] + d2[1] * d2[1])  # no BLAS dot
        if l1 < 1e-9 or l2 < 1e-9:
            continue
        u1, u2 = d1 / l1, d2 / l2
        turn = detmath.arctan2(u1[0] * u2[1] - u1[1] * u2[0], u1[0] * u2[0] + u1[1] * u2[1])  # signed turning angle
        if abs(turn) < 1e-6:
            out.append(p)
            continue
        tangent_len = radius * detmath.tan(abs(turn) / 2)
        limit = 0.5 * min(l1, l2)
        r = radius if tangent_len <= limit else limit / detmath.tan(abs(turn) / 2)
        tangent_len = r * detmath.tan(abs(turn) / 2)
        start = p - u1 * tangent_len
        normal = np.array([-u1[1], u1[0]]) * np.sign(turn)  # towards the arc centre
        centre = start + normal * r
        n = max(2, int(np.ceil(abs(turn) * r / arc_step)) + 1)
        phi0 = detmath.arctan2(start[1] - centre[1], start[0] - centre[0])
        phis = phi0 + np.linspace(0.0, turn, n)
        s, c = detmath.sincos(phis)
        out.extend(np.stack([centre[0] + r * c, centre[1] + r * s], axis=-1))
    out.append(points[-1])
    return np.asarray(out)


def resample_path(points: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Resample a polyline at equal arc length.

    Returns ``(xy [M, 2], s [M], heading [M])``: positions, arc length from the start in
    metres, and the direction of travel in radians (CCW from east).
    """
    points = np.asarray(points, dtype=np.float64)
    seg = np.diff(points, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = np.concatenate([[True], seg_len > 1e-9])
    points = points[keep]
    seg = np.diff(points, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = cum[-1]
    n = max(2, int(np.ceil(total / step)) + 1)
    s = np.linspace(0.0, total, n)
    xy = np.stack([np.interp(s, cum, points[:, 0]), np.interp(s, cum, points[:, 1])], axis=-1)
    # heading of the segment each sample lies on (the last sample takes the last segment's)
    idx = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    heading = detmath.arctan2(seg[idx, 1], seg[idx, 0])
    return xy, s, heading


def rasterize_box(mask: np.ndarray, grid: GridSpec, x: float, y: float, width: float, length: float, yaw: float) -> None:
    """Set ``mask`` (bool ``[rows, cols]``) where a cell centre lies inside the box (grid frame)."""
    rasterize_boxes(mask, grid, np.array([[x, y, width, length, yaw]], dtype=np.float64))


def rasterize_boxes(mask: np.ndarray, grid: GridSpec, boxes: np.ndarray) -> None:
    """:func:`rasterize_box` of each box ``[N, 5]`` ``(x, y, width, length, yaw)`` into one ``mask``."""
    if mask.shape != grid.shape or mask.dtype != np.bool_:
        raise ValueError(f"mask must be bool {grid.shape}, got {mask.dtype} {mask.shape}")
    boxes = np.ascontiguousarray(boxes, dtype=np.float64).reshape(-1, 5)
    if len(boxes):
        reach = 0.5 * np.hypot(boxes[:, 2], boxes[:, 3])  # NumPy's hypot, as the array form
        _rasterize(mask, boxes, reach, float(grid.resolution), grid.width / 2, grid.height / 2)


_INT64_MIN = np.iinfo(np.int64).min


@numba.njit(inline="always")
def _floor_cell(v):
    """``int64(floor(v))`` as NumPy's ``astype`` gives it on x86 (NaN, inf, out of range: the minimum)."""
    f = np.floor(v)
    if not (-9.2e18 < f < 9.2e18):
        return _INT64_MIN
    return np.int64(f)


@numba.njit(cache=True)
def _rasterize(mask, boxes, reach, res, half_w, half_h):
    """:func:`rasterize_box_np` box by box. Compiled: the store's truth cells rasterise every truth
    box of every frame, where NumPy's small arrays cost more than the arithmetic. Each value as the
    array form computes it (``GridSpec.cell_of`` / ``cell_center``; no fused multiply-add)."""
    rows, cols = mask.shape
    for i in range(boxes.shape[0]):
        x, y, width, length, yaw = boxes[i, 0], boxes[i, 1], boxes[i, 2], boxes[i, 3], boxes[i, 4]
        c0 = max(_floor_cell(((x - reach[i]) + half_w) / res), 0)
        r0 = max(_floor_cell(((y - reach[i]) + half_h) / res), 0)
        c1 = min(_floor_cell(((x + reach[i]) + half_w) / res), cols - 1)
        r1 = min(_floor_cell(((y + reach[i]) + half_h) / res), rows - 1)
        if r1 < r0 or c1 < c0:
            continue
        s, c = detmath.nb_sincos(yaw)
        half_length, half_width = length / 2, width / 2
        for r in range(r0, r1 + 1):
            dy = ((r + 0.5) * res - half_h) - y
            for k in range(c0, c1 + 1):
                dx = ((k + 0.5) * res - half_w) - x
                along = dx * c + dy * s
                across = -dx * s + dy * c
                if abs(along) <= half_length and abs(across) <= half_width:
                    mask[r, k] = True


def rasterize_box_np(mask: np.ndarray, grid: GridSpec, x: float, y: float, width: float, length: float, yaw: float) -> None:
    """:func:`rasterize_box` in NumPy operations on the box's cells: the reference the compiled form
    is checked against."""
    reach = 0.5 * np.hypot(width, length)
    r0, c0 = grid.cell_of(x - reach, y - reach)
    r1, c1 = grid.cell_of(x + reach, y + reach)
    r0, c0 = max(int(r0), 0), max(int(c0), 0)
    r1, c1 = min(int(r1), grid.rows - 1), min(int(c1), grid.cols - 1)
    if r1 < r0 or c1 < c0:
        return
    rr, cc = np.meshgrid(np.arange(r0, r1 + 1), np.arange(c0, c1 + 1), indexing="ij")
    cx, cy = grid.cell_center(rr, cc)
    dx, dy = cx - x, cy - y
    s, c = detmath.sincos(yaw)
    along = dx * c + dy * s
    across = -dx * s + dy * c
    inside = (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)
    mask[r0 : r1 + 1, c0 : c1 + 1] |= inside
