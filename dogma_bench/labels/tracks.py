"""Tracks from per-frame rectangles: association, gap joining, refinement, plausibility.

1. Association frame by frame: every track still alive (seen within ``max_gap`` frames) predicts
   its centre with constant velocity; detections are assigned by the Hungarian algorithm
   (``scipy.optimize.linear_sum_assignment``) on centre distance, gated by what ``max_speed``
   allows over the gap; the rest start new tracks. A track unseen for a few frames (a car behind a
   parked car) is joined when it reappears where it should be. Tracks that follow pieces of one
   car (its faces come and go) are then joined into one (:func:`_merge_pieces`).
2. Refinement over the whole track (``docs/labels.md``): one size for all its frames from the
   regions' footprints (second moments pooled over the track for objects seen whole, the
   ``size_percentile`` of the spans for those seen as one or two faces), each box placed so that
   its face toward the sensor lies on the region's edge there, heading from the motion of the
   placed boxes (for large objects over a longer window, turned onto the region's sides:
   :func:`_snap_heading`), velocity from the smoothed centres. Short gaps are filled by interpolation.
   Without the regions (rectangles only) the rectangles' own extents are used.
3. Bridging (``bridge.py``): fragments whose motion agrees from both sides of a longer gap are
   joined before refinement; the hidden frames are filled along a spline and marked ``occluded``.
4. Plausibility: tracks shorter than ``min_frames``, faster than ``max_speed``, that never move
   more than ``min_travel`` or whose regions have a median below ``min_cells`` (flicker of
   static structure) are dropped; with a moving ego also those whose cells' filter velocity
   variance stays above ``max_velocity_variance`` (structure the driving rig sees flicker).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from dogma_bench import detmath
from dogma_bench.labels.boxes import nb_axes, nb_extent, nb_span, region_box
from dogma_bench.labels.bridge import BridgeRule, bridge_fragments, fill_gaps

__all__ = ["TrackRule", "label_tracks", "LABEL_COLUMNS"]

LABEL_COLUMNS = ["frame", "track_id", "x", "y", "width", "length", "yaw", "vx", "vy", "occluded"]


@dataclass(frozen=True)
class TrackRule:
    """Association and refinement parameters (metres, seconds, frames)."""

    max_speed: float = 15.0  # m/s: the gate, and the plausibility limit
    gate_margin: float = 1.0  # m added to the gate
    max_gap: int = 6  # frames a track may stay unseen and still be continued
    min_frames: int = 5  # detections a track needs to be kept
    min_travel: float = 0.8  # m a track must move (first to farthest position) to be kept
    min_cells: float = 4.0  # median cells of a track's regions (flicker along a wall is one to three cells)
    size_percentile: float = 75.0  # of the per-frame spans of objects larger than small_cells
    small_cells: float = 3.0  # cells: objects whose footprint is below this both ways are sized by the median
    min_width: float = 0.4  # m: the narrowest road user (a face seen edge-on says nothing of its depth)
    min_length: float = 0.25  # m: the shortest (a pedestrian's depth)
    min_fill: float = 0.5  # share of its span's rectangle a region covers to count as seen whole
    min_heading_speed: float = 0.5  # m/s: below this the heading comes from the rectangles
    smooth_frames: int = 5  # moving-average window of the centres
    heading_frames: int = 11  # moving-average window of the centres the heading is taken from
    max_velocity_variance: float = 1.0  # m²/s²: median filter velocity variance of a track's cells (moving ego)
    large_size_percentile: float = 85.0  # of the spans of large objects (their headings now hold: the spans are tight)
    large_heading_frames: int = 31  # the window for large objects (a car's pieces make its centre jump)
    snap_degrees: float = 20.0  # degrees: a large object's heading turns onto its region's sides within this
    piece_distance: float = 0.8  # m: regions of two tracks this close in a frame may be pieces of one object
    piece_share: float = 0.6  # share of their common frames in which they must be that close
    piece_span: float = 1.8  # m: one of the two must span this much (a car, if only its end: pedestrians never)
    max_object_length: float = 5.8  # m: the union of the pieces may not be longer than the longest road user
    max_object_width: float = 2.4  # m: nor wider than the widest


def _associate(dets: list[np.ndarray], dt: float, rule: TrackRule) -> list[list[tuple[int, np.ndarray]]]:
    tracks: list[list[tuple[int, np.ndarray]]] = []
    alive: list[int] = []
    for t, frame in enumerate(dets):
        alive = [k for k in alive if t - tracks[k][-1][0] <= rule.max_gap]
        assigned = set()
        if alive and len(frame):
            pred = []
            gates = []
            for k in alive:
                (t1, b1) = tracks[k][-1]
                vel = np.zeros(2)
                if len(tracks[k]) >= 2:
                    (t0, b0) = tracks[k][-2]
                    vel = (b1[:2] - b0[:2]) / ((t1 - t0) * dt)
                gap = t - t1
                pred.append(b1[:2] + vel * gap * dt)
                gates.append(rule.max_speed * gap * dt * 0.5 + rule.gate_margin + 0.5 * max(b1[3], 0.0))
            pred = np.asarray(pred)
            cost = np.linalg.norm(pred[:, None, :] - frame[None, :, :2], axis=-1)
            big = 1e6
            masked = np.where(cost <= np.asarray(gates)[:, None], cost, big)
            rows, cols = linear_sum_assignment(masked)
            for r, c in zip(rows, cols):
                if masked[r, c] < big:
                    tracks[alive[r]].append((t, frame[c]))
                    assigned.add(c)
        for c in range(len(frame)):
            if c not in assigned:
                tracks.append([(t, frame[c])])
                alive.append(len(tracks) - 1)
    return tracks


def _span(pts: np.ndarray) -> float:
    """Largest extent (m) of cell centres ``[n, 2]``: the longest side of their bounding box."""
    return float(np.ptp(pts, axis=0).max()) if len(pts) > 1 else 0.0


def _pieces_of_one(a: np.ndarray, b: np.ndarray, rule: TrackRule) -> bool:
    """Whether two regions' cell centres ``[n, 2]`` (m) of one frame may be pieces of one object:
    within ``piece_distance`` of each other, and together no larger than a car (along the union's
    principal axes, so that a diagonal car is measured along itself)."""
    gap = a[:, None, :] - b[None, :, :]
    if (gap * gap).sum(axis=-1).min() > rule.piece_distance * rule.piece_distance:
        return False
    d = np.vstack([a, b])
    d = d - d.mean(axis=0)
    x, y = d[:, 0], d[:, 1]
    # the principal axis of a 2 x 2 scatter in closed form (no LAPACK: the same bits on any CPU)
    s, c = detmath.sincos(0.5 * detmath.arctan2(2.0 * (x * y).sum(), (x * x).sum() - (y * y).sum()))
    ext = np.array([np.ptp(x * c + y * s), np.ptp(y * c - x * s)])
    return bool(ext.max() <= rule.max_object_length and ext.min() <= rule.max_object_width)


def _merge_pieces(tracks: list[list[tuple[int, np.ndarray]]], regions: dict, resolution: float, blur: float,
                  rule: TrackRule) -> tuple[list[list[tuple[int, np.ndarray]]], dict]:
    """Join tracks that follow pieces of one car (docs/labels.md).

    A car's dynamic cells often come in pieces (the faces seen at a grazing angle flicker, a
    slow car's front and back faces are dynamic and its side is not), which the association
    follows as separate tracks. Two tracks are one object when, in at least ``piece_share`` of
    the frames both are seen, their regions are within ``piece_distance`` of each other and
    their union is no larger than a car, and one of them spans ``piece_span`` (so that two
    pedestrians walking side by side are never joined). Joined tracks take, per frame, the
    union of their regions; ``regions`` gains the unions (keyed ``(frame, -k)``).
    """
    n = len(tracks)
    if n < 2:
        return tracks, regions
    pts = [{t: regions[(t, int(b[6]))] for t, b in tr} for tr in tracks]
    span = np.array([np.median([_span(p) for p in d.values()]) for d in pts])
    parent = list(range(n))

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if max(span[i], span[j]) < rule.piece_span:
                continue
            common = pts[i].keys() & pts[j].keys()
            if not common:
                continue
            close = sum(_pieces_of_one(pts[i][t], pts[j][t], rule) for t in common)
            if close >= rule.piece_share * len(common):
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    if len(groups) == n:
        return tracks, regions
    regions = dict(regions)
    out = []
    key = 0
    for members in groups.values():
        if len(members) == 1:
            out.append(tracks[members[0]])
            continue
        frames = sorted(set().union(*(pts[m].keys() for m in members)))
        merged = []
        for t in frames:
            u = np.vstack([pts[m][t] for m in members if t in pts[m]])
            key += 1
            regions[(t, -key)] = u
            merged.append((t, np.array([*region_box(u, resolution, blur), len(u), -key], dtype=np.float64)))
        out.append(merged)
    return out, regions


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    if len(values) < 3 or window < 2:
        return values
    pad = window // 2
    padded = np.pad(values, ((pad, pad), (0, 0)), mode="edge")
    kernel = np.ones(window) / window
    # a sum over sliding windows, not np.convolve: that one runs on BLAS's dot, whose rounding differs by CPU
    return (np.lib.stride_tricks.sliding_window_view(padded, window, axis=0) * kernel).sum(axis=-1)


def _track_sizes(points: list[np.ndarray], yaw: np.ndarray, resolution: float, rule: TrackRule, blur: float,
                 span_blur: float, percentile: float | None = None):
    """One ``(width, length)`` for a track from its regions' footprints along and across ``yaw``.

    Per frame, a region that fills at least ``rule.min_fill`` of its span's rectangle is seen
    whole: its extents are the footprint's second moments less ``blur`` on each side; a sparser
    one (one or two faces: an I or an L) gives its spans less ``span_blur``. Objects below
    ``small_cells`` cells both ways (a pedestrian) and objects mostly seen whole take the median
    over the track; the others the ``size_percentile`` (the largest consistent extent seen: the
    far faces show only now and then).
    """
    ext = np.empty((len(points), 2))
    moment_sq = np.empty((len(points), 2))  # squared footprint moments, pooled over the track
    filled = np.empty(len(points), bool)
    flat, starts = _packed(points)
    _frame_sizes(flat, starts, np.asarray(yaw, dtype=np.float64), float(resolution), float(rule.min_fill), float(blur),
                 float(span_blur), ext, moment_sq, filled)
    # seen whole: the second moments pooled over the frames (the root of a mean, unbiased where a
    # median of per-frame roots is not)
    whole = filled if filled.any() else np.ones(len(points), bool)
    length, width = np.sqrt(moment_sq[whole].mean(axis=0)) - 2 * blur
    # small or not by all the frames: a car's few filled frames may be a corner of it
    if np.sqrt(moment_sq.mean(axis=0)).max() - 2 * blur >= rule.small_cells * resolution and filled.mean() < 0.5:
        length, width = np.percentile(ext, percentile or rule.size_percentile, axis=0)
    # no road user is thinner than this: a region one cell thick is a face, its depth unseen
    return max(float(width), rule.min_width), max(float(length), rule.min_length)


def _anchored_centres(points: list[np.ndarray], yaw: np.ndarray, sensor: np.ndarray, width: float, length: float,
                      resolution: float, blur: float) -> np.ndarray:
    """Per frame ``[n, 2]``: the box of the track's size placed on the region's footprint.

    Along each axis the face toward the sensor is the footprint's edge on that side less
    ``blur``; the box is laid from there away from the sensor. The far face is seen only where
    the axis runs across the line of sight, so the placement is blended with the footprint's
    middle by how much the axis points at the sensor (``|cos|`` of the angle between them).
    """
    out = np.empty((len(points), 2))
    flat, starts = _packed(points)
    _anchor_frames(flat, starts, np.asarray(yaw, dtype=np.float64), np.ascontiguousarray(sensor, dtype=np.float64),
                   float(width), float(length), float(resolution), float(blur), out)
    return out


def _packed(points: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Regions ``[n_i, 2]`` as one array ``[sum n_i, 2]`` and their starts ``[len + 1]``."""
    starts = np.zeros(len(points) + 1, np.int64)
    np.cumsum([len(p) for p in points], out=starts[1:])
    return np.ascontiguousarray(np.concatenate(points), dtype=np.float64), starts


@numba.njit(cache=True)
def _frame_sizes(flat, starts, yaw, resolution, min_fill, blur, span_blur, ext, moment_sq, filled):
    """Per frame of :func:`_track_sizes`: the extents ``ext``, the squared moments and whether the
    region fills its span (the array forms' arithmetic, see ``labels.boxes``)."""
    for i in range(yaw.shape[0]):
        pts = flat[starts[i]:starts[i + 1]]
        s, c = detmath.nb_sincos(yaw[i])
        along, across = nb_axes(pts, s, c)
        a_lo, a_hi = nb_span(along, s, c, resolution)
        b_lo, b_hi = nb_span(across, s, c, resolution)
        span_a, span_b = a_hi - a_lo, b_hi - b_lo
        filled[i] = pts.shape[0] * (resolution * resolution) >= min_fill * span_a * span_b
        e_a, e_b = nb_extent(along, resolution), nb_extent(across, resolution)
        moment_sq[i, 0], moment_sq[i, 1] = e_a * e_a, e_b * e_b
        if filled[i]:
            ext[i, 0], ext[i, 1] = np.sqrt(moment_sq[i, 0]) - 2 * blur, np.sqrt(moment_sq[i, 1]) - 2 * blur
        else:
            ext[i, 0], ext[i, 1] = span_a - span_blur, span_b - span_blur


@numba.njit(cache=True)
def _anchor_frames(flat, starts, yaw, sensor, width, length, resolution, blur, out):
    """Per frame of :func:`_anchored_centres` (the array forms' arithmetic: ``pts.mean(axis=0)``
    of a C-ordered ``[n, 2]`` adds the rows in order)."""
    for i in range(yaw.shape[0]):
        pts = flat[starts[i]:starts[i + 1]]
        n = pts.shape[0]
        s, c = detmath.nb_sincos(yaw[i])  # axes along, across: (c, s), (-s, c)
        along, across = nb_axes(pts, s, c)
        m_x, m_y = 0.0, 0.0
        for j in range(n):
            m_x += pts[j, 0]
            m_y += pts[j, 1]
        v_x, v_y = sensor[i, 0] - m_x / n, sensor[i, 1] - m_y / n
        d_a, d_b = v_x * c + v_y * s, -v_x * s + v_y * c
        norm = max(np.hypot(d_a, d_b), 1e-9)
        d_a, d_b = d_a / norm, d_b / norm
        pos = np.zeros(2)
        for k in range(2):
            proj, size, toward = (along, length, d_a) if k == 0 else (across, width, d_b)
            lo, hi = nb_span(proj, s, c, resolution)  # |cos|+|sin| is the same for both axes
            near = hi - blur if toward > 0 else lo + blur
            anchored = near - np.sign(toward) * size / 2
            pos[k] = abs(toward) * anchored + (1 - abs(toward)) * 0.5 * (lo + hi)
        out[i, 0] = c * pos[0] - s * pos[1]
        out[i, 1] = s * pos[0] + c * pos[1]


def _heading(centre: np.ndarray, moving: np.ndarray, fallback: np.ndarray, dt: float, rule: TrackRule,
             window: int | None = None) -> np.ndarray:
    """Heading per frame (rad) from the motion of the centres ``[n, 2]`` smoothed over
    ``heading_frames``; frames not ``moving`` take that of the nearest moving frame, and a track
    that never moves keeps ``fallback``."""
    if not moving.any() or len(centre) < 2:
        return fallback
    hv = np.gradient(_smooth(centre, window or rule.heading_frames), dt, axis=0)
    heading = detmath.arctan2(hv[:, 1], hv[:, 0])
    idx = np.flatnonzero(moving)
    nearest = idx[np.abs(np.arange(len(centre))[:, None] - idx[None, :]).argmin(axis=1)]
    return np.where(moving, heading, heading[nearest])


def _face_heading(pts: np.ndarray, yaw: float, rule: TrackRule) -> float:
    """The heading (rad) within ``snap_degrees`` of ``yaw`` whose rectangle hugs the region's cell
    centres ``[n, 2]`` (m) closest: each cell's distance to the nearest side of the bounding
    rectangle at that heading, summed (the closeness criterion of L-shape fitting).

    A car's region is its visible faces (an L or an I), whose sides are the car's axes to a
    degree or two, where the motion of its fragments' centres wanders by ten degrees and more.
    A minimum-area rectangle does not do: around a thin L it often lies along the diagonal.
    Searched in whole degrees (a closed form needs the corner, which an I does not have).
    """
    theta = yaw + np.radians(np.arange(-rule.snap_degrees, rule.snap_degrees + 1.0))
    s, c = detmath.sincos(theta)
    along = pts[:, :1] * c + pts[:, 1:] * s  # [n, angles]
    across = -pts[:, :1] * s + pts[:, 1:] * c
    def edge(proj: np.ndarray) -> np.ndarray:
        return np.minimum(proj - proj.min(axis=0), proj.max(axis=0) - proj)
    cost = np.minimum(edge(along), edge(across)).sum(axis=0)
    return float(theta[np.argmin(cost)])


def _snap_heading(yaw: np.ndarray, pts: list[np.ndarray], seen: np.ndarray, rule: TrackRule) -> np.ndarray:
    """Per frame, the motion heading ``yaw`` ``[n]`` (rad) turned onto the sides of the region
    (:func:`_face_heading`; ``pts`` the regions of the ``seen`` frames), smoothed over
    ``smooth_frames`` as a unit vector; unseen frames keep the motion heading."""
    out = yaw.copy()
    out[seen] = [_face_heading(p, h, rule) for p, h in zip(pts, yaw[seen])]
    s, c = detmath.sincos(out)
    v = _smooth(np.column_stack([c, s]), rule.smooth_frames)
    return detmath.arctan2(v[:, 1], v[:, 0])


def _velocity_variance(track: list[tuple[int, np.ndarray]], variance: list[np.ndarray]) -> float:
    """Median over a track's frames of its regions' median filter velocity variance (m²/s²)."""
    return float(np.median([variance[t][int(b[6])] for t, b in track]))


def _refine(track: list[tuple[int, np.ndarray]], dt: float, rule: TrackRule, regions=None, sensor=None,
            resolution: float = 0.2, blur: float = 0.0, near_blur: float = 0.0, far_blur: float = 0.0) -> pd.DataFrame | None:
    frames = np.array([t for t, _ in track])
    boxes = np.stack([b for _, b in track])
    if len(frames) < rule.min_frames or np.median(boxes[:, 5]) < rule.min_cells:
        return None
    all_frames = np.arange(frames[0], frames[-1] + 1)
    centre = np.stack([np.interp(all_frames, frames, boxes[:, i]) for i in (0, 1)], axis=1)
    smooth = _smooth(centre, rule.smooth_frames)
    vel = np.gradient(smooth, dt, axis=0) if len(all_frames) > 1 else np.zeros_like(smooth)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    travel = np.max(np.hypot(*(centre - centre[0]).T))
    if speed.max() > rule.max_speed or travel < rule.min_travel:
        return None
    rect_yaw = np.interp(all_frames, frames, np.unwrap(2 * boxes[:, 4]) / 2)
    yaw = _heading(centre, speed > rule.min_heading_speed, rect_yaw, dt, rule)
    seen = np.isin(all_frames, frames)
    if regions is not None:
        pts = [regions[(t, int(b[6]))] for t, b in track]
        large = np.median([_span(p) for p in pts]) >= rule.piece_span
        # twice: the placed boxes move more steadily than the regions' middles (whose visible
        # faces come and go), so the second heading is taken from the first placement's motion
        for _ in range(2):
            width, length = _track_sizes(pts, yaw[seen], resolution, rule, blur, near_blur + far_blur,
                                         rule.large_size_percentile if large else None)
            anchored = _anchored_centres(pts, yaw[seen], sensor[frames], width, length, resolution, near_blur)
            placed = np.stack([np.interp(all_frames, frames, anchored[:, i]) for i in (0, 1)], axis=1)
            if large:  # moving where the centre moves steadily over the long window, not where pieces jump
                w = rule.large_heading_frames
                slow = np.hypot(*np.gradient(_smooth(placed, w), dt, axis=0).T) <= rule.min_heading_speed
                yaw = _snap_heading(_heading(placed, ~slow, yaw, dt, rule, w), pts, seen, rule)
            else:
                yaw = _heading(placed, speed > rule.min_heading_speed, yaw, dt, rule)
        pos = _smooth(placed, rule.smooth_frames)
    else:  # rectangles only: their own extents along and across the heading, pushed behind the visible side
        obs_w = np.interp(all_frames, frames, boxes[:, 2])
        obs_l = np.interp(all_frames, frames, boxes[:, 3])
        swap = np.abs(detmath.sin(yaw - rect_yaw)) > np.sqrt(0.5)
        obs_w, obs_l = np.where(swap, obs_l, obs_w), np.where(swap, obs_w, obs_l)
        width = float(np.percentile(obs_w[seen], rule.size_percentile))
        length = float(np.percentile(obs_l[seen], rule.size_percentile))
        sin_yaw, cos_yaw = detmath.sincos(yaw)
        u = np.stack([cos_yaw, sin_yaw], axis=1)
        v = np.stack([-sin_yaw, cos_yaw], axis=1)
        out_along = np.sign(np.einsum("nd,nd->n", centre, u)) * np.maximum(length - obs_l, 0.0) / 2
        out_across = np.sign(np.einsum("nd,nd->n", centre, v)) * np.maximum(width - obs_w, 0.0) / 2
        pos = smooth + out_along[:, None] * u + out_across[:, None] * v
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    return pd.DataFrame({"frame": all_frames, "x": pos[:, 0], "y": pos[:, 1], "width": width, "length": length,
                         "yaw": yaw, "vx": vel[:, 0], "vy": vel[:, 1]})


def label_tracks(dets: list[np.ndarray], dt: float, rule: TrackRule | None = None, regions: list[list[np.ndarray]] | None = None,
                 sensor: np.ndarray | None = None, resolution: float = 0.2, blur: float = 0.0,
                 near_blur: float = 0.0, far_blur: float = 0.0, variance: list[np.ndarray] | None = None,
                 bridge: BridgeRule | None = None, p_occ: np.ndarray | None = None) -> pd.DataFrame:
    """Label boxes of a sequence from its per-frame rectangles (``frame_boxes`` of each frame).

    ``regions`` (optional): per frame, the cell centres ``[n, 2]`` of each rectangle's region
    (``frame_regions``, same order); with them sizes and centres come from the footprints
    (``resolution`` m per cell, ``blur``, ``near_blur``, ``far_blur`` m: ``BoxRule``) and ``sensor`` ``[T, 2]`` (m, default the
    grid centre) decides which side of each object faces the rig. Without them, from the
    rectangles' own extents.
    ``bridge`` (default :class:`BridgeRule`): how tracks are carried through longer gaps;
    ``p_occ`` ``[T, rows, cols]`` (optional, the grid around ``sensor``): lets the bridge refuse
    paths over ground seen free.
    Returns a DataFrame with ``frame, track_id, x, y, width, length, yaw, vx, vy, occluded``
    (``occluded``: a frame of a bridged gap, the object unseen).
    """
    rule = rule or TrackRule()
    bridge = bridge or BridgeRule()
    lookup = None
    if regions is not None:
        if len(regions) != len(dets) or any(len(r) != len(d) for r, d in zip(regions, dets)):
            raise ValueError("regions must hold one point array per rectangle of every frame")
        lookup = {(t, k): pts for t, frame in enumerate(regions) for k, pts in enumerate(frame)}
        # remember each rectangle's index in its frame through the association
        dets = [np.column_stack([d[:, :6], np.arange(len(d))]) if len(d) else np.zeros((0, 7)) for d in dets]
        sensor = np.zeros((len(dets), 2)) if sensor is None else np.asarray(sensor, dtype=np.float64)
        if sensor.shape != (len(dets), 2):
            raise ValueError(f"sensor must be [T, 2] = [{len(dets)}, 2], got {sensor.shape}")
    parts = []
    tracks = _associate(dets, dt, rule)
    if variance is not None:
        tracks = [tr for tr in tracks if _velocity_variance(tr, variance) <= rule.max_velocity_variance]
    if lookup is not None:
        tracks, lookup = _merge_pieces(tracks, lookup, resolution, blur, rule)
    origin = None if sensor is None else np.asarray(sensor, dtype=np.float64)
    joined = bridge_fragments(tracks, dt, bridge, rule.min_cells, rule.max_speed, p_occ=p_occ, origin=origin,
                              resolution=resolution)
    for track, gaps in joined:
        refined = _refine(track, dt, rule, lookup, sensor, resolution, blur, near_blur, far_blur)
        if refined is not None:
            refined = fill_gaps(refined, gaps, dt, bridge)
            parts.append(refined.assign(track_id=len(parts)))
    if not parts:
        empty = pd.DataFrame({c: pd.Series(dtype="float64") for c in LABEL_COLUMNS})
        return empty.astype({"frame": "int32", "track_id": "int64", "occluded": "bool"})
    out = pd.concat(parts, ignore_index=True)[LABEL_COLUMNS]
    return out.astype({"frame": "int32", "track_id": "int64", "occluded": "bool"}).sort_values(["frame", "track_id"], kind="stable").reset_index(drop=True)
