"""Rotated-box IoU: the exact area of intersection of two rectangles, compiled with numba.

Boxes follow docs/conventions.md: rows ``(x, y, width, length, yaw)``, centre in metres, ``length``
along the heading ``yaw`` (radians CCW from east), ``width`` across it.

The intersection is Sutherland–Hodgman clipping of one rectangle by the four half-planes of the
other, in a frame centred on the first box (small coordinates, little cancellation far from the
origin). Pairs whose bounding circles do not meet are rejected before any clipping. For a
result that does not depend on argument order, each pair is put in a canonical order first
(lexicographic on its rows), so ``rotated_iou(a, b) == rotated_iou(b, a).T`` bit for bit.
Compiled without fastmath (no reassociation, no fused multiply-add; checked in the generated
code): the arithmetic is the IEEE sequence written here, so the same inputs give the same bits
on every CPU, given the same C library (the cosines and sines, once per box, come from it).
"""

from __future__ import annotations

import numba
import numpy as np

from dogma_bench.conventions import BOX_COLUMNS

__all__ = ["rotated_iou", "validate_boxes", "prepare_boxes", "circles_apart", "clipped_iou", "BOX_COLUMNS"]


_BUFFER = 16  # a convex quadrilateral clipped by 4 half-planes has at most 8 vertices
_PARALLEL_PAIRS = 1 << 16  # matrices at least this large are filled on all cores


def validate_boxes(boxes, name: str = "boxes") -> np.ndarray:
    """``boxes`` as a C-contiguous float64 ``[N, 5]`` array, or ``ValueError`` naming the problem.

    Checks: shape ``[N, 5]`` (an empty 1-D array counts as ``[0, 5]``), every value finite,
    width and length non-negative.
    """
    try:
        arr = np.asarray(boxes, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape [N, 5] (x, y, width, length, yaw): {exc}") from None
    if arr.ndim == 1 and arr.size == 0:
        arr = arr.reshape(0, 5)
    if arr.ndim != 2 or arr.shape[1] != 5:
        raise ValueError(f"{name} must have shape [N, 5] (x, y, width, length, yaw), got {list(arr.shape)}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        raise ValueError(f"{name} has NaN or inf values in {int(bad.sum())} of {len(arr)} rows")
    negative = (arr[:, 2] < 0) | (arr[:, 3] < 0)
    if negative.any():
        raise ValueError(f"{name} has a negative width or length in {int(negative.sum())} of {len(arr)} rows")
    return np.ascontiguousarray(arr)


def rotated_iou(a, b) -> np.ndarray:
    """Intersection over union of every box in ``a`` with every box in ``b``.

    Args:
        a: ``[N, 5]`` boxes ``(x, y, width, length, yaw)``, metres and radians.
        b: ``[M, 5]`` boxes, same layout.

    Returns:
        ``[N, M]`` float64 in [0, 1]. Bitwise-equal rows give exactly 1.0, boxes that do not
        overlap (or only touch) 0.0; a degenerate box (width or length 0) has IoU 0 with
        everything, itself included. Never NaN.

    Raises:
        ValueError: a wrong shape, NaN/inf values or a negative width/length (with the count of
            offending rows).
    """
    a = validate_boxes(a, "a")
    b = validate_boxes(b, "b")
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)), dtype=np.float64)
    pa = prepare_boxes(a)
    pb = prepare_boxes(b)
    if len(a) * len(b) >= _PARALLEL_PAIRS:
        return _iou_matrix_parallel(pa, pb)
    return _iou_matrix(pa, pb)


@numba.njit(cache=True)
def prepare_boxes(boxes):
    """``[N, 8]`` rows ``x, y, width, length, yaw, cos(yaw), sin(yaw), radius`` (the bounding
    circle's, half the diagonal): what every pair needs, computed once per box."""
    n = boxes.shape[0]
    out = np.empty((n, 8))
    for i in range(n):
        for k in range(5):
            out[i, k] = boxes[i, k]
        out[i, 5] = np.cos(boxes[i, 4])
        out[i, 6] = np.sin(boxes[i, 4])
        out[i, 7] = 0.5 * np.sqrt(boxes[i, 2] * boxes[i, 2] + boxes[i, 3] * boxes[i, 3])
    return out


@numba.njit(inline="always")
def circles_apart(xa, ya, ra, xb, yb, rb):
    """The bounding circles do not meet (a relative margin keeps rounding from rejecting an
    overlap). Scalars only: an inlined function taking arrays would pay reference counting
    on every pair, several times the cost of the test."""
    dx = xb - xa
    dy = yb - ya
    reach = ra + rb
    return dx * dx + dy * dy > reach * reach * 1.000001


@numba.njit(inline="always")
def _lex_less(xa, ya, wa, la, ta, xb, yb, wb, lb, tb):
    """Box a sorts before box b (lexicographic over the five values)."""
    if xa != xb:
        return xa < xb
    if ya != yb:
        return ya < yb
    if wa != wb:
        return wa < wb
    if la != lb:
        return la < lb
    return ta < tb


@numba.njit(cache=True)
def clipped_iou(pa, i, pb, j, buf):
    """IoU of prepared box ``pa[i]`` with prepared box ``pb[j]`` (see :func:`prepare_boxes`).

    ``buf`` is ``[4, _BUFFER]`` float64 scratch. Callers test :func:`circles_apart` first;
    this is the exact computation for the pairs that may overlap.
    """
    xa, ya, wa, la, ta, ca, sa = pa[i, 0], pa[i, 1], pa[i, 2], pa[i, 3], pa[i, 4], pa[i, 5], pa[i, 6]
    xb, yb, wb, lb, tb, cb, sb = pb[j, 0], pb[j, 1], pb[j, 2], pb[j, 3], pb[j, 4], pb[j, 5], pb[j, 6]
    if wa <= 0.0 or la <= 0.0 or wb <= 0.0 or lb <= 0.0:
        return 0.0
    if xa == xb and ya == yb and wa == wb and la == lb and ta == tb:
        return 1.0
    if _lex_less(xb, yb, wb, lb, tb, xa, ya, wa, la, ta):  # canonical order: symmetric bits
        xa, ya, wa, la, ca, sa, xb, yb, wb, lb, cb, sb = xb, yb, wb, lb, cb, sb, xa, ya, wa, la, ca, sa
    dx = xb - xa
    dy = yb - ya
    # box P (clipped) centred at the origin, box Q (clipping) at (dx, dy)
    hla, hwa = 0.5 * la, 0.5 * wa
    hlb, hwb = 0.5 * lb, 0.5 * wb
    # P's corners, counter-clockwise: u is the half-length vector, v the half-width vector
    ux, uy = ca * hla, sa * hla
    vx, vy = -sa * hwa, ca * hwa
    px = buf[0]
    py = buf[1]
    qx = buf[2]
    qy = buf[3]
    px[0], py[0] = ux - vx, uy - vy
    px[1], py[1] = ux + vx, uy + vy
    px[2], py[2] = -ux + vx, -uy + vy
    px[3], py[3] = -ux - vx, -uy - vy
    n = 4
    # Q's four half-planes: h - s * ((p - c) . axis) >= 0
    for edge in range(4):
        if edge < 2:
            ax, ay, h = cb, sb, hlb
        else:
            ax, ay, h = -sb, cb, hwb
        s = 1.0 if edge % 2 == 0 else -1.0
        m = 0
        prev = n - 1
        d_prev = h - s * ((px[prev] - dx) * ax + (py[prev] - dy) * ay)
        for k in range(n):
            d_cur = h - s * ((px[k] - dx) * ax + (py[k] - dy) * ay)
            if d_cur >= 0.0:
                if d_prev < 0.0:
                    t = d_prev / (d_prev - d_cur)
                    qx[m] = px[prev] + t * (px[k] - px[prev])
                    qy[m] = py[prev] + t * (py[k] - py[prev])
                    m += 1
                qx[m] = px[k]
                qy[m] = py[k]
                m += 1
            elif d_prev >= 0.0:
                t = d_prev / (d_prev - d_cur)
                qx[m] = px[prev] + t * (px[k] - px[prev])
                qy[m] = py[prev] + t * (py[k] - py[prev])
                m += 1
            prev = k
            d_prev = d_cur
        if m < 3:
            return 0.0
        px, qx = qx, px
        py, qy = qy, py
        n = m
    twice = 0.0
    for k in range(n):
        k1 = k + 1 if k + 1 < n else 0
        twice += px[k] * py[k1] - px[k1] * py[k]
    area_a = wa * la
    area_b = wb * lb
    inter = 0.5 * twice
    inter = min(inter, area_a, area_b)
    if inter <= 0.0:
        return 0.0
    iou = inter / (area_a + area_b - inter)
    return min(iou, 1.0)


@numba.njit(cache=True)
def _iou_matrix(pa, pb):
    out = np.empty((pa.shape[0], pb.shape[0]))
    buf = np.empty((4, _BUFFER))
    for i in range(pa.shape[0]):
        for j in range(pb.shape[0]):
            if circles_apart(pa[i, 0], pa[i, 1], pa[i, 7], pb[j, 0], pb[j, 1], pb[j, 7]):
                out[i, j] = 0.0
            else:
                out[i, j] = clipped_iou(pa, i, pb, j, buf)
    return out


@numba.njit(cache=True, parallel=True)
def _iou_matrix_parallel(pa, pb):
    out = np.empty((pa.shape[0], pb.shape[0]))
    for i in numba.prange(pa.shape[0]):
        buf = np.empty((4, _BUFFER))
        for j in range(pb.shape[0]):
            if circles_apart(pa[i, 0], pa[i, 1], pa[i, 7], pb[j, 0], pb[j, 1], pb[j, 7]):
                out[i, j] = 0.0
            else:
                out[i, j] = clipped_iou(pa, i, pb, j, buf)
    return out
