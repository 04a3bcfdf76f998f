"""2D ray casting against line segments: the nearest hit per ray, exactly.

Written by hand (compiled with numba) because no maintained library casts tens of thousands
of rays against a few hundred moving segments per frame in milliseconds: shapely intersects
one geometry pair at a time, and a BVH library would have to be rebuilt every frame as agents
move. The algorithm is a polar z-buffer: every segment covers an interval of azimuth as seen
from the sensor; only the rays whose angle falls inside that interval are intersected with it,
and each ray keeps its nearest hit. The cost is the number of (segment, covered ray) pairs,
not rays x segments, and the result is the same as the brute-force nearest hit.
"""

from __future__ import annotations

import numba
import numpy as np

from dogma_bench import detmath

__all__ = ["cast_rays", "cast_rays_reference"]

_TWO_PI = 2.0 * np.pi
_ANGLE_PAD = 1e-9  # rad; widen each segment's interval so rays on its ends are tested exactly


@numba.njit(cache=True, nogil=True)
def _cast_kernel(ox, oy, rel, cos_a, sin_a, a0, segs, seg_owner, ray_owner, out):
    n = rel.shape[0]
    for k in range(segs.shape[0]):
        x0 = segs[k, 0] - ox
        y0 = segs[k, 1] - oy
        x1 = segs[k, 2] - ox
        y1 = segs[k, 3] - oy
        ex = x1 - x0
        ey = y1 - y0
        if x0 * y1 - y0 * x1 == 0.0:
            continue  # seen edge-on (the origin lies on the segment's line): no ray can hit it
        p0 = (detmath.nb_atan2(y0, x0) - a0) % _TWO_PI
        p1 = (detmath.nb_atan2(y1, x1) - a0) % _TWO_PI
        d = p1 - p0
        if d > np.pi:
            d -= _TWO_PI
        elif d < -np.pi:
            d += _TWO_PI
        start = p0 if d >= 0.0 else p1
        stop = start + abs(d)
        owner = seg_owner[k]
        # one or two index ranges (the interval may wrap past 2*pi back to 0)
        for part in range(2):
            if part == 0:
                lo = start - _ANGLE_PAD
                hi = min(stop, _TWO_PI) + _ANGLE_PAD
            else:
                if stop <= _TWO_PI - _ANGLE_PAD and start >= _ANGLE_PAD:
                    break
                if stop > _TWO_PI - _ANGLE_PAD:
                    lo = -_ANGLE_PAD
                    hi = stop - _TWO_PI + _ANGLE_PAD
                else:  # start near 0: also test rays just below 2*pi
                    lo = _TWO_PI + start - _ANGLE_PAD
                    hi = _TWO_PI + _ANGLE_PAD
            i0 = np.searchsorted(rel, lo)
            i1 = np.searchsorted(rel, hi, side="right")
            for i in range(i0, i1):
                if owner >= 0 and ray_owner[i] == owner:
                    continue
                dx = cos_a[i]
                dy = sin_a[i]
                denom = dx * ey - dy * ex
                if denom == 0.0:
                    continue
                t = (x0 * ey - y0 * ex) / denom
                if t <= 0.0 or t >= out[i]:
                    continue
                u = (x0 * dy - y0 * dx) / denom
                if u < 0.0 or u > 1.0:
                    continue
                out[i] = t


def cast_rays(
    origin: tuple[float, float],
    angles: np.ndarray,
    segments: np.ndarray,
    limits,
    segment_owner: np.ndarray | None = None,
    ray_owner: np.ndarray | None = None,
) -> np.ndarray:
    """Distance to the nearest segment along each ray from ``origin``.

    Args:
        origin: ray origin ``(x, y)`` in metres.
        angles: ray directions in radians (world frame), shape ``[R]``. Any order; rays
            whose angles are sorted and span less than one turn are cast fastest.
        segments: ``[S, 4]`` rows ``(x0, y0, x1, y1)`` in metres.
        limits: scalar or ``[R]``: the largest distance of interest per ray (metres).
        segment_owner, ray_owner: optional int arrays ``[S]`` and ``[R]``; a ray ignores
            segments with the same non-negative owner (used to test an object's visibility
            without it occluding itself).

    Returns:
        float64 ``[R]``: distance to the nearest hit, or ``limits`` where nothing is hit
        closer than the limit.
    """
    angles = np.asarray(angles, dtype=np.float64)
    segments = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4)
    n = angles.shape[0]
    out = np.array(np.broadcast_to(np.asarray(limits, dtype=np.float64), (n,)))
    if n == 0 or segments.shape[0] == 0:
        return out
    seg_owner = np.full(segments.shape[0], -1, np.int64) if segment_owner is None else np.asarray(segment_owner, np.int64)
    r_owner = np.full(n, -1, np.int64) if ray_owner is None else np.asarray(ray_owner, np.int64)
    a0 = float(angles.min())
    rel = (angles - a0) % _TWO_PI
    order = np.argsort(rel, kind="stable")
    sorted_already = bool(np.all(order == np.arange(n)))
    if not sorted_already:
        rel = rel[order]
        angles_sorted = angles[order]
        out_sorted = out[order]
        r_owner = r_owner[order]
    else:
        angles_sorted = angles
        out_sorted = out
    sin_a, cos_a = detmath.sincos(angles_sorted)
    _cast_kernel(
        float(origin[0]), float(origin[1]), rel, cos_a, sin_a, a0,
        segments, seg_owner, r_owner, out_sorted,
    )
    if sorted_already:
        return out_sorted
    out[order] = out_sorted
    return out


def cast_rays_reference(origin, angles, segments, limits) -> np.ndarray:
    """The plain per-ray loop (each ray against every segment, in NumPy): the baseline the
    benchmark compares :func:`cast_rays` with, and an independent check in the tests."""
    angles = np.asarray(angles, dtype=np.float64)
    segments = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    limits = np.broadcast_to(np.asarray(limits, dtype=np.float64), angles.shape)
    ox, oy = origin
    x0 = segments[:, 0] - ox
    y0 = segments[:, 1] - oy
    ex = segments[:, 2] - segments[:, 0]
    ey = segments[:, 3] - segments[:, 1]
    out = np.empty(len(angles))
    for i, a in enumerate(angles):
        dx, dy = np.cos(a), np.sin(a)
        denom = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (x0 * ey - y0 * ex) / denom
            u = (x0 * dy - y0 * dx) / denom
        ok = (denom != 0) & (t > 0) & (u >= 0) & (u <= 1) & (t < limits[i])
        out[i] = t[ok].min() if ok.any() else limits[i]
    return out
