"""A tracking-by-detection baseline: constant-velocity Kalman filters and Hungarian association.

Any model's per-frame boxes become tracks, so that every prediction set can be scored with the
tracking metrics (:mod:`dogma_bench.tracking.metrics`). Per sequence, frame by frame:

1. every track's state ``(x, y, vx, vy)`` is predicted one frame ahead (constant velocity,
   white-acceleration process noise);
2. detections with ``score >= min_score`` are associated with the predicted tracks by the
   Hungarian algorithm (``scipy.optimize.linear_sum_assignment``). A pair is admissible when the
   rotated IoU of the predicted box (predicted centre, size and yaw of the track's last detection)
   with the detection is at least ``iou_min`` *or*, as a fallback for tiny boxes (a pedestrian is
   a few cells), their centres are at most ``distance_max`` metres apart. Cost: ``1 − IoU`` for
   pairs admitted by IoU; ``1 + distance / distance_max`` (in [1, 2], so worse than any IoU
   match) for pairs admitted by distance only;
3. matched tracks are updated with the detection's centre (Kalman update) and take its size and
   yaw; unmatched detections start tentative tracks; a tentative track is confirmed after
   ``min_hits`` hits in consecutive frames and dies at its first miss; a confirmed track coasts on its
   prediction through missed frames and dies after more than ``max_age`` consecutive misses
   (so an object hidden for up to ``max_age`` frames is re-acquired with the same id).

Memory: associating one frame compares every live track with every detection. A frame's live
tracks are at most ``max_age + 1`` frames' worth of detections, so a frame of ``n`` boxes costs
up to ``(max_age + 1) · n² ·`` :data:`ASSOCIATION_BYTES_PER_PAIR` bytes; :func:`check_boxes_per_frame`
refuses a table with a frame beyond the memory budget (:mod:`dogma_bench.limits`) before any
tracking (:func:`max_boxes_per_frame`: 4 230 boxes per frame with the default 8 GiB).

Output: the detection rows assigned to confirmed tracks, unchanged (original score, size, yaw),
with an int64 ``track_id`` (numbered from 0 in each sequence in order of birth). With
``backfill`` (default) a track's tentative detections before its confirmation carry its id
too (scoring is offline); without it only detections from confirmation on are output.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

from dogma_bench.limits import check_budget, memory_budget
from dogma_bench.metrics.iou import BOX_COLUMNS, rotated_iou

__all__ = ["TrackerParams", "track_boxes", "ASSOCIATION_BYTES_PER_PAIR", "max_boxes_per_frame", "check_boxes_per_frame"]

_INFEASIBLE = 1e6
#: peak bytes per (track, detection) pair of one frame's association: the float64 IoU, distance
#: and cost matrices, their masks and temporaries (53 measured with tracemalloc) and the
#: assignment's own copy of the cost matrix, rounded up
ASSOCIATION_BYTES_PER_PAIR = 80


@dataclass(frozen=True)
class TrackerParams:
    """Every threshold of :func:`track_boxes`; invalid values raise ``ValueError`` naming the field.

    Attributes:
        min_score: detections with a lower score are ignored (not tracked, not output).
        iou_min: least rotated IoU of predicted track box and detection for a pair to be associated.
        distance_max: a pair is also admissible when the centres are at most this far apart (m),
            the fallback for tiny boxes whose IoU drops to 0 after a small offset.
        min_hits: hits in consecutive frames (the birth frame included) before a track is confirmed.
        max_age: a confirmed track survives up to this many consecutive missed frames, coasting on
            its prediction; one more miss and it dies.
        accel_std: process noise, the standard deviation of the (white) acceleration, m/s².
        position_std: measurement noise, the standard deviation of a detection's centre, m.
        velocity_std: standard deviation of the velocity of a new track (initial velocity 0), m/s.
        backfill: once confirmed, a track's earlier tentative detections are output with its id.
        use_given_ids: input that already has a ``track_id`` column is returned unchanged
            (a model may supply its own track ids, which are then used as given).
    """

    min_score: float = 0.5
    iou_min: float = 0.1
    distance_max: float = 1.0
    min_hits: int = 3
    max_age: int = 5
    accel_std: float = 2.0
    position_std: float = 0.2
    velocity_std: float = 3.0
    backfill: bool = True
    use_given_ids: bool = True

    def __post_init__(self):
        def bad(field, need):
            raise ValueError(f"TrackerParams.{field} must be {need}, got {getattr(self, field)!r}")

        for field in ("min_score", "iou_min"):
            v = getattr(self, field)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0.0 <= v <= 1.0):
                bad(field, "a number in [0, 1]")
        for field in ("distance_max", "accel_std", "position_std", "velocity_std"):
            v = getattr(self, field)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                bad(field, "a finite number >= 0")
        for field in ("position_std", "velocity_std"):
            if getattr(self, field) == 0:
                bad(field, "> 0")
        if isinstance(self.min_hits, bool) or not isinstance(self.min_hits, (int, np.integer)) or self.min_hits < 1:
            bad("min_hits", "an integer >= 1")
        if isinstance(self.max_age, bool) or not isinstance(self.max_age, (int, np.integer)) or self.max_age < 0:
            bad("max_age", "an integer >= 0")
        for field in ("backfill", "use_given_ids"):
            if not isinstance(getattr(self, field), bool):
                bad(field, "True or False")

    def replace(self, **changes) -> "TrackerParams":
        return dataclasses.replace(self, **changes)


def max_boxes_per_frame(max_age: int = TrackerParams.max_age) -> int:
    """The most boxes one frame may hold for its association to fit the memory budget
    (``(max_age + 1) · n²`` pairs of :data:`ASSOCIATION_BYTES_PER_PAIR` bytes)."""
    return math.isqrt(memory_budget() // (ASSOCIATION_BYTES_PER_PAIR * (max_age + 1)))


def check_boxes_per_frame(boxes: pd.DataFrame, what: str, max_age: int = TrackerParams.max_age) -> None:
    """Refuse ``boxes`` (``frame`` and, if several sequences, ``sequence``) when one frame holds more
    boxes than :func:`max_boxes_per_frame`, naming the fullest frame; ``what`` names the table
    (``"prediction set 'p.zarr'"``). Only counts are computed: no pairwise matrix."""
    if not len(boxes):
        return
    keys = ["sequence", "frame"] if "sequence" in boxes.columns else ["frame"]
    counts = boxes.groupby(keys, sort=False).size()
    most = int(counts.max())
    if most <= max_boxes_per_frame(max_age):
        return
    where = counts.idxmax()
    frame = f"sequence {where[0]} frame {where[1]}" if isinstance(where, tuple) else f"frame {where}"
    check_budget((max_age + 1) * most * most * ASSOCIATION_BYTES_PER_PAIR,
                 f"{what}: {most} boxes in {frame} (tracking compares every pair of boxes and tracks in a frame)",
                 f"keep at most {max_boxes_per_frame(max_age)} boxes per frame (a higher score threshold, "
                 f"non-maximum suppression)")


class _Tracks:
    """The live tracks of one sequence: Kalman states ``[n, 4]``, covariances ``[n, 4, 4]``, boxes."""

    def __init__(self, params: TrackerParams, dt: float):
        self.p = params
        self.F = np.array([[1, 0, dt, 0], [0, 1, 0, dt], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
        q = params.accel_std ** 2
        g = np.array([[dt * dt / 2, 0], [0, dt * dt / 2], [dt, 0], [0, dt]])
        self.Q = q * g @ g.T
        self.R = np.eye(2) * params.position_std ** 2
        self.x = np.zeros((0, 4))
        self.P = np.zeros((0, 4, 4))
        self.size = np.zeros((0, 3))  # width, length, yaw of the last detection
        self.hits = np.zeros(0, np.int64)
        self.misses = np.zeros(0, np.int64)
        self.key = np.zeros(0, np.int64)  # internal id (index into the birth list)

    def predict(self):
        self.x = self.x @ self.F.T
        self.P = self.F @ self.P @ self.F.T + self.Q

    def boxes(self) -> np.ndarray:
        return np.column_stack([self.x[:, :2], self.size]) if len(self.x) else np.zeros((0, 5))

    def update(self, rows: np.ndarray, det: np.ndarray):
        """Kalman update of tracks ``rows`` with detections ``det [m, 5]``."""
        if not len(rows):
            return
        P = self.P[rows]
        S = P[:, :2, :2] + self.R
        K = P[:, :, :2] @ np.linalg.inv(S)  # [m, 4, 2]
        innov = det[:, :2] - self.x[rows, :2]
        self.x[rows] += np.einsum("mij,mj->mi", K, innov)
        self.P[rows] = P - K @ P[:, :2, :]
        self.size[rows] = det[:, 2:]

    def birth(self, det: np.ndarray, first_key: int):
        m = len(det)
        x = np.zeros((m, 4))
        x[:, :2] = det[:, :2]
        P = np.zeros((m, 4, 4))
        P[:, 0, 0] = P[:, 1, 1] = self.p.position_std ** 2
        P[:, 2, 2] = P[:, 3, 3] = self.p.velocity_std ** 2
        self.x = np.concatenate([self.x, x])
        self.P = np.concatenate([self.P, P])
        self.size = np.concatenate([self.size, det[:, 2:]])
        self.hits = np.concatenate([self.hits, np.ones(m, np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(m, np.int64)])
        self.key = np.concatenate([self.key, np.arange(first_key, first_key + m)])

    def keep(self, mask: np.ndarray):
        self.x, self.P, self.size = self.x[mask], self.P[mask], self.size[mask]
        self.hits, self.misses, self.key = self.hits[mask], self.misses[mask], self.key[mask]


def _associate(pred: np.ndarray, det: np.ndarray, params: TrackerParams) -> tuple[np.ndarray, np.ndarray]:
    """Hungarian assignment of tracks (predicted boxes) to detections; returns index pairs."""
    if not len(pred) or not len(det):
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    iou = rotated_iou(pred, det)
    dist = np.hypot(pred[:, None, 0] - det[None, :, 0], pred[:, None, 1] - det[None, :, 1])
    by_iou = (iou >= params.iou_min) & (iou > 0)
    by_dist = dist <= params.distance_max
    cost = np.full(iou.shape, _INFEASIBLE)
    if params.distance_max > 0:
        cost = np.where(by_dist, 1.0 + dist / params.distance_max, cost)
    else:
        cost = np.where(by_dist, 1.0, cost)
    cost = np.where(by_iou, 1.0 - iou, cost)
    rows, cols = linear_sum_assignment(cost)
    ok = cost[rows, cols] < _INFEASIBLE
    return rows[ok], cols[ok]


def _track_sequence(df: pd.DataFrame, params: TrackerParams, dt: float) -> np.ndarray:
    """Track ids (``-1``: not output) for the rows of one sequence, in ``df``'s row order."""
    frames = df["frame"].to_numpy(np.int64)
    boxes = df[list(BOX_COLUMNS)].to_numpy(np.float64)
    out = np.full(len(df), -1, np.int64)
    if not len(df):
        return out
    order = np.argsort(frames, kind="stable")
    sorted_frames = frames[order]
    tracks = _Tracks(params, dt)
    born_rows: list[list[int]] = []  # per internal key: its detection rows so far
    public: list[int] = []  # per internal key: its public id (-1 until confirmed)
    next_id = 0
    for f in range(int(sorted_frames[0]), int(sorted_frames[-1]) + 1):
        lo, hi = np.searchsorted(sorted_frames, [f, f + 1])
        idx = order[lo:hi]
        det = boxes[idx]
        tracks.predict()
        t_rows, d_cols = _associate(tracks.boxes(), det, params)
        tracks.update(t_rows, det[d_cols])
        hit = np.zeros(len(tracks.key), bool)
        hit[t_rows] = True
        tracks.hits[hit] += 1
        tracks.misses[hit] = 0
        tracks.misses[~hit] += 1
        for r, c in zip(t_rows, d_cols):
            key = int(tracks.key[r])
            born_rows[key].append(int(idx[c]))
            if public[key] >= 0:
                out[idx[c]] = public[key]
            elif tracks.hits[r] >= params.min_hits:
                public[key] = next_id
                next_id += 1
                out[born_rows[key] if params.backfill else [int(idx[c])]] = public[key]
        confirmed = np.array([public[k] >= 0 for k in tracks.key], bool)
        alive = np.where(confirmed, tracks.misses <= params.max_age, tracks.misses == 0)
        tracks.keep(alive)
        unassigned = np.ones(len(idx), bool)
        unassigned[d_cols] = False
        new = np.flatnonzero(unassigned)  # np.setdiff1d's result, without its sort (a tenth of the tracker's time)
        if len(new):
            first = len(born_rows)
            tracks.birth(det[new], first)
            for c in new:
                born_rows.append([int(idx[c])])
                public.append(-1)
            if params.min_hits <= 1:
                for j, c in enumerate(new):
                    public[first + j] = next_id
                    out[idx[c]] = next_id
                    next_id += 1
    return out


def track_boxes(boxes: pd.DataFrame, params: TrackerParams = TrackerParams(), dt: float = 0.1) -> pd.DataFrame:
    """Link per-frame boxes into tracks (see the module docstring for the algorithm).

    Args:
        boxes: ``frame, x, y, width, length, yaw, score`` and, if several sequences, ``sequence``
            (tracked separately). With a ``track_id`` column and ``params.use_given_ids`` the
            table is returned unchanged.
        params: the tracker's thresholds.
        dt: seconds between frames (the store's ``dt``; 10 Hz by default).

    Returns:
        The kept rows of ``boxes`` (detections with ``score >= min_score`` assigned to a confirmed
        track; same columns, original index order) with an int64 ``track_id`` column.
    """
    if not isinstance(params, TrackerParams):
        raise TypeError(f"params must be TrackerParams, got {type(params).__name__}")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if "track_id" in boxes.columns and params.use_given_ids:
        return boxes
    missing = [c for c in ("frame", *BOX_COLUMNS, "score") if c not in boxes.columns]
    if missing:
        raise ValueError(f"boxes lack column(s) {', '.join(missing)}")
    df = boxes.drop(columns=["track_id"], errors="ignore")
    df = df[df["score"].to_numpy() >= params.min_score]
    check_boxes_per_frame(df, "the boxes to track", params.max_age)
    ids = np.full(len(df), -1, np.int64)
    if "sequence" in df.columns:
        codes, _ = pd.factorize(df["sequence"], sort=False)
        for code in np.unique(codes):
            rows = np.flatnonzero(codes == code)
            ids[rows] = _track_sequence(df.iloc[rows], params, dt)
    else:
        ids = _track_sequence(df, params, dt)
    out = df[ids >= 0].copy()
    out["track_id"] = ids[ids >= 0].astype(np.int64)
    return out
