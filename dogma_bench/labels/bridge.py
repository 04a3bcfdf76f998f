"""Bridging occlusions: label tracks carried through gaps the frame-by-frame association broke.

The association (``tracks._associate``) continues a track unseen for up to ``TrackRule.max_gap``
frames; a road user hidden longer (a pedestrian behind a parked car for seconds) comes back as a
new track. The label generator sees the whole sequence, so it can look at both sides of a gap:

1. Every track *fragment* long and solid enough to be kept on its own (``min_detections``
   detections, median region of ``min_cells``) gets an end state and a start state: position and
   velocity from a straight-line fit to its last / first ``end_frames`` detections seen whole.
2. A pair (earlier fragment ``A``, later fragment ``B``, ``B`` starting after ``A`` ends, the gap
   at most ``max_seconds``) is a candidate when the constant-velocity prediction forward from
   ``A`` lands near ``B``'s start and the one backward from ``B`` lands near ``A``'s end: their
   mean miss within ``gate + gate_rate * gap``, the worse within ``worse_side`` times that (an
   object that turns behind the occluder near one end is predicted well from that end only); the
   speed across the gap is possible and the two fragments have the same size. The path through the gap (a cubic Hermite spline through the two
   end states) must not run over ground the filter saw free: at most ``max_free_share`` of the
   cells under it may have ``P_O < free_below`` (a hidden object sits on unknown cells; one on
   cells seen free would have been seen).
3. The Hungarian algorithm (``scipy.optimize.linear_sum_assignment``) picks the pairs on the
   mean prediction error over the gate, each fragment with at most one successor and one
   predecessor, so chains never overlap in time.

:func:`bridge_fragments` returns the joined detection lists with the gaps they bridged; after
the track is refined :func:`fill_gaps` replaces the straight interpolation in those gaps with the
spline through the refined end states and :func:`label_tracks` marks those boxes ``occluded``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

__all__ = ["BridgeRule", "bridge_fragments", "fill_gaps", "EndState"]

Track = list[tuple[int, np.ndarray]]  # (frame, detection row ``x, y, width, length, yaw, cells, ...``)


@dataclass(frozen=True)
class BridgeRule:
    """Gap-bridging parameters (metres, seconds, frames); ``max_seconds = 0`` turns it off."""

    max_seconds: float = 4.0  # s: the longest gap bridged
    end_frames: int = 10  # detections at each end of a fragment its end state is fitted to
    gate: float = 0.6  # m: how far each side's prediction may miss the other side, at no gap
    gate_rate: float = 0.4  # m per s of gap added to the gate (a walker changes pace and course)
    worse_side: float = 2.0  # the worse of the two predictions may miss by this many gates (a turn near one end)
    min_detections: int = 5  # a fragment needs this many detections to be bridged
    size_margin: float = 0.3  # m the fragments' shorter and longer sides may differ by ...
    size_tolerance: float = 0.35  # ... or this share of the larger, whichever is more
    max_free_share: float = 0.5  # of the cells under the path through the gap seen free
    free_below: float = 0.35  # P_O below which a cell counts as seen free (CellRule's free)
    fill: str = "hermite"  # the hidden frames: "hermite" (spline through the end states) or "linear"
    whole_share: float = 0.6  # a region below this share of its fragment's median cells is partly hidden

    def __post_init__(self) -> None:
        if self.fill not in ("hermite", "linear"):
            raise ValueError(f"fill must be 'hermite' or 'linear', got {self.fill!r}")


@dataclass(frozen=True)
class EndState:
    """Where a fragment starts and ends: frames, fitted positions ``[2]`` (m), velocities ``[2]`` (m/s).

    ``first`` / ``last``: its first and last detection; ``whole_first`` / ``whole_last``: the
    first and last of those seen whole (not partly hidden: an object going behind an occluder
    shrinks to the part still seen, whose middle lags behind it), which the states are fitted at.
    """

    first: int
    last: int
    whole_first: int
    whole_last: int
    start: np.ndarray
    v_start: np.ndarray
    end: np.ndarray
    v_end: np.ndarray
    sides: np.ndarray  # median (shorter, longer) side of its rectangles, m


def _line_fit(frames: np.ndarray, pos: np.ndarray, at: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Position at frame ``at`` and velocity (m/s) of the least-squares line through ``pos`` ``[n, 2]``.

    Written out (means and sums) rather than ``np.polyfit``: its LAPACK solver rounds differently
    per CPU, and the labels must be the same bits everywhere (docs/determinism.md)."""
    if len(frames) < 2:
        return pos[-1].astype(np.float64), np.zeros(2)
    t = (frames - at) * dt
    tm = t.mean()
    dtm = t - tm
    pm = pos.mean(axis=0)
    slope = (dtm[:, None] * (pos - pm)).sum(axis=0) / (dtm * dtm).sum()
    return pm - slope * tm, slope


def _norm(v: np.ndarray) -> float:
    """Length of a 2-vector from exact operations (``np.hypot`` and ``np.linalg.norm`` are not)."""
    return float(np.sqrt(v[0] * v[0] + v[1] * v[1]))


def end_state(track: Track, dt: float, end_frames: int, whole_share: float) -> EndState:
    """The :class:`EndState` of a fragment; detections whose region has fewer than ``whole_share``
    of the fragment's median cells at either end (at most ``end_frames`` of them) are partly hidden."""
    frames = np.array([t for t, _ in track])
    boxes = np.stack([b for _, b in track])
    k = max(2, end_frames)
    whole = boxes[:, 5] >= whole_share * np.median(boxes[:, 5])
    lo = int(np.argmax(whole[:k])) if whole[:k].any() else 0
    hi = len(frames) - 1 - (int(np.argmax(whole[::-1][:k])) if whole[::-1][:k].any() else 0)
    lo, hi = (lo, hi) if hi - lo >= 1 else (0, len(frames) - 1)
    start, v_start = _line_fit(frames[lo:lo + k], boxes[lo:lo + k, :2], int(frames[lo]), dt)
    end, v_end = _line_fit(frames[max(lo, hi - k + 1):hi + 1], boxes[max(lo, hi - k + 1):hi + 1, :2], int(frames[hi]), dt)
    sides = np.median(np.sort(boxes[whole, 2:4], axis=1), axis=0)
    return EndState(int(frames[0]), int(frames[-1]), int(frames[lo]), int(frames[hi]), start, v_start, end, v_end, sides)


def hermite_path(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, f0: int, f1: int,
                 frames: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``[n, 2]`` (m) and velocities ``[n, 2]`` (m/s) at ``frames`` of the cubic Hermite
    spline from ``p0`` with velocity ``v0`` at frame ``f0`` to ``p1``, ``v1`` at ``f1``.

    The four basis polynomials written out rather than ``scipy.interpolate.CubicHermiteSpline``:
    plain products and sums give the same bits on every CPU (docs/determinism.md)."""
    span = (f1 - f0) * dt
    s = ((np.asarray(frames, dtype=np.float64) - f0) / (f1 - f0))[:, None]
    s2 = s * s
    s3 = s2 * s
    h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2
    pos = h00 * p0 + h10 * span * v0 + h01 * p1 + h11 * span * v1
    d00, d10, d01, d11 = 6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s
    vel = (d00 * p0 + d01 * p1) / span + d10 * v0 + d11 * v1
    return pos, vel


def _free_share(path: np.ndarray, frames: np.ndarray, half_side: float, p_occ: np.ndarray, origin: np.ndarray,
                resolution: float, free_below: float) -> float:
    """Share of the grid cells within ``half_side`` (m, a square) of ``path`` ``[n, 2]`` (world m) at
    ``frames`` whose ``P_O`` is below ``free_below``; ``origin`` ``[T, 2]``: each frame's grid
    centre in the world. 0 where the path leaves the grid."""
    rows, cols = p_occ.shape[1:]
    reach = int(np.floor(half_side / resolution))
    offs = np.arange(-reach, reach + 1)
    free = total = 0
    for f, p in zip(frames, path):
        x, y = p - origin[f]
        c = np.floor((x + cols * resolution / 2) / resolution).astype(np.int64) + offs
        r = np.floor((y + rows * resolution / 2) / resolution).astype(np.int64) + offs
        r, c = r[(r >= 0) & (r < rows)], c[(c >= 0) & (c < cols)]
        if len(r) and len(c):
            cells = p_occ[f][np.ix_(r, c)]
            free += int((cells < free_below).sum())
            total += cells.size
    return free / total if total else 0.0


def bridge_fragments(tracks: list[Track], dt: float, rule: BridgeRule, min_cells: float,
                     max_speed: float, p_occ: np.ndarray | None = None, origin: np.ndarray | None = None,
                     resolution: float = 0.2) -> list[tuple[Track, list[tuple[int, int]]]]:
    """Join the fragments of ``tracks`` across gaps (module docs); returns every track (joined or
    as it was) with the gaps it bridges, ``(last frame seen before, first frame seen after, last
    frame seen whole before, first seen whole after)``.

    ``p_occ`` ``[T, rows, cols]`` (optional): the occupancy probabilities the free-ground check
    reads, ``origin`` ``[T, 2]`` (m) each frame's grid centre in the tracks' frame (the ego's
    displacement; zeros for a parked ego), ``resolution`` m per cell.
    """
    if rule.max_seconds <= 0 or len(tracks) < 2:
        return [(t, []) for t in tracks]
    # each gap: (last frame seen, first frame seen again, last seen whole, first seen whole again)
    eligible = [k for k, t in enumerate(tracks)
                if len(t) >= rule.min_detections and np.median([b[5] for _, b in t]) >= min_cells]
    states = {k: end_state(tracks[k], dt, rule.end_frames, rule.whole_share) for k in eligible}
    max_gap = int(round(rule.max_seconds / dt))
    big = 1e6
    n = len(eligible)
    cost = np.full((n, n), big)
    if origin is None and p_occ is not None:
        origin = np.zeros((p_occ.shape[0], 2))
    for i, a in enumerate(eligible):
        sa = states[a]
        for j, b in enumerate(eligible):
            sb = states[b]
            gap = sb.first - sa.last
            if gap < 1 or gap > max_gap:
                continue
            span = (sb.whole_first - sa.whole_last) * dt  # between the states' frames
            if _norm(sb.start - sa.end) > max_speed * span:
                continue
            tol = np.maximum(rule.size_margin, rule.size_tolerance * np.maximum(sa.sides, sb.sides))
            if (np.abs(sa.sides - sb.sides) > tol).any():
                continue
            gate = rule.gate + rule.gate_rate * span
            err_fwd = _norm(sa.end + sa.v_end * span - sb.start)
            err_bwd = _norm(sb.start - sb.v_start * span - sa.end)
            if 0.5 * (err_fwd + err_bwd) > gate or max(err_fwd, err_bwd) > rule.worse_side * gate:
                continue
            if p_occ is not None and gap > 1:
                hidden = np.arange(sa.last + 1, sb.first)
                path, _ = hermite_path(sa.end, sa.v_end, sb.start, sb.v_start, sa.whole_last, sb.whole_first, hidden, dt)
                half = 0.5 * min(sa.sides[0], sb.sides[0])
                if _free_share(path, hidden, half, p_occ, origin, resolution, rule.free_below) > rule.max_free_share:
                    continue
            cost[i, j] = 0.5 * (err_fwd + err_bwd) / gate
    succ: dict[int, int] = {}
    if n:
        rows, cols = linear_sum_assignment(cost)
        succ = {eligible[r]: eligible[c] for r, c in zip(rows, cols) if cost[r, c] < big}
    has_pred = set(succ.values())
    out = []
    for k in range(len(tracks)):
        if k in has_pred:
            continue
        joined, gaps = list(tracks[k]), []
        while k in succ:
            nxt = succ[k]
            gaps.append((states[k].last, states[nxt].first, states[k].whole_last, states[nxt].whole_first))
            joined += tracks[nxt]
            k = nxt
        out.append((joined, gaps))
    return out


def fill_gaps(boxes: pd.DataFrame, gaps: list[tuple[int, int, int, int]], dt: float, rule: BridgeRule) -> pd.DataFrame:
    """Mark the hidden frames of a refined track's bridged ``gaps`` (:func:`bridge_fragments`)
    ``occluded`` and, with ``rule.fill == "hermite"``, place them and the partly hidden frames
    around them on the spline through the refined states where the object was last and again
    seen whole (positions and velocities from lines fitted to ``end_frames`` refined boxes on
    each side), velocity from the spline; the heading stays the refined one (from the motion
    across the gap). ``boxes``: one track, a row per frame from first to last."""
    boxes = boxes.copy()
    boxes["occluded"] = False
    frames = boxes["frame"].to_numpy()
    pos = boxes[["x", "y"]].to_numpy()
    k = max(2, rule.end_frames)
    for f0, f1, w0, w1 in gaps:
        boxes.loc[(frames > f0) & (frames < f1), "occluded"] = True
        inside = (frames > w0) & (frames < w1)
        if rule.fill != "hermite" or not inside.any():
            continue
        before = (frames <= w0) & (frames > w0 - k)
        after = (frames >= w1) & (frames < w1 + k)
        p0, v0 = _line_fit(frames[before], pos[before], w0, dt)
        p1, v1 = _line_fit(frames[after], pos[after], w1, dt)
        path, vel = hermite_path(p0, v0, p1, v1, w0, w1, frames[inside], dt)
        boxes.loc[inside, "x"], boxes.loc[inside, "y"] = path[:, 0], path[:, 1]
        boxes.loc[inside, "vx"], boxes.loc[inside, "vy"] = vel[:, 0], vel[:, 1]
    return boxes
