"""Tracks from per-frame rectangles: association, gap joining, refinement, plausibility.

1. Association frame by frame: every track still alive (seen within ``max_gap`` frames) predicts
   its centre with constant velocity; detections are assigned by the Hungarian algorithm
   (``scipy.optimize.linear_sum_assignment``) on centre distance, gated by what ``max_speed``
   allows over the gap; the rest start new tracks. A track unseen for a few frames (a car behind a
   parked car) is joined when it reappears where it should be.
2. Refinement over the whole track: one size for all its frames (the ``size_percentile`` of the
   per-frame extents: a partly seen object is at least that big), heading from the track's motion
   where it moves (else the rectangles' own orientation), velocity from the smoothed centres, and
   the box pushed away from the sensor behind its visible side (the rig sees the near side, so
   the far side lies beyond the fitted rectangle). Short gaps are filled by interpolation.
3. Plausibility: tracks shorter than ``min_frames``, faster than ``max_speed`` or that never move
   more than ``min_travel`` are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.optimize import linear_sum_assignment

__all__ = ["TrackRule", "track_boxes", "LABEL_COLUMNS"]

LABEL_COLUMNS = ["frame", "track_id", "x", "y", "width", "length", "yaw", "vx", "vy"]


@dataclass(frozen=True)
class TrackRule:
    """Association and refinement parameters (metres, seconds, frames)."""

    max_speed: float = 15.0  # m/s: the gate, and the plausibility limit
    gate_margin: float = 1.0  # m added to the gate
    max_gap: int = 6  # frames a track may stay unseen and still be continued
    min_frames: int = 5  # detections a track needs to be kept
    min_travel: float = 0.8  # m a track must move (first to farthest position) to be kept
    size_percentile: float = 75.0
    min_heading_speed: float = 0.5  # m/s: below this the heading comes from the rectangles
    smooth_frames: int = 5  # moving-average window of the centres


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


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    if len(values) < 3 or window < 2:
        return values
    pad = window // 2
    padded = np.pad(values, ((pad, pad), (0, 0)), mode="edge")
    kernel = np.ones(window) / window
    return np.stack([np.convolve(padded[:, i], kernel, mode="valid") for i in range(values.shape[1])], axis=1)


def _refine(track: list[tuple[int, np.ndarray]], dt: float, rule: TrackRule) -> pd.DataFrame | None:
    frames = np.array([t for t, _ in track])
    boxes = np.stack([b for _, b in track])
    if len(frames) < rule.min_frames:
        return None
    all_frames = np.arange(frames[0], frames[-1] + 1)
    centre = np.stack([np.interp(all_frames, frames, boxes[:, i]) for i in (0, 1)], axis=1)
    smooth = _smooth(centre, rule.smooth_frames)
    vel = np.gradient(smooth, dt, axis=0) if len(all_frames) > 1 else np.zeros_like(smooth)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    travel = np.max(np.hypot(*(centre - centre[0]).T))
    if speed.max() > rule.max_speed or travel < rule.min_travel:
        return None
    moving = speed > rule.min_heading_speed
    rect_yaw = np.interp(all_frames, frames, np.unwrap(2 * boxes[:, 4]) / 2)
    if moving.any():
        heading = np.arctan2(vel[:, 1], vel[:, 0])
        idx = np.flatnonzero(moving)
        nearest = idx[np.abs(all_frames[:, None] - all_frames[idx][None, :]).argmin(axis=1)]
        yaw = np.where(moving, heading, heading[nearest])
    else:
        yaw = rect_yaw
    # extents per frame along and across the heading (the rectangle's own long side may lie
    # across it: a pedestrian is wider than long), interpolated in gaps
    obs_w = np.interp(all_frames, frames, boxes[:, 2])
    obs_l = np.interp(all_frames, frames, boxes[:, 3])
    swap = np.abs(np.sin(yaw - rect_yaw)) > np.sqrt(0.5)
    obs_w, obs_l = np.where(swap, obs_l, obs_w), np.where(swap, obs_w, obs_l)
    seen = np.isin(all_frames, frames)
    width = float(np.percentile(obs_w[seen], rule.size_percentile))
    length = float(np.percentile(obs_l[seen], rule.size_percentile))
    u = np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
    v = np.stack([-np.sin(yaw), np.cos(yaw)], axis=1)
    out_along = np.sign(np.einsum("nd,nd->n", centre, u)) * np.maximum(length - obs_l, 0.0) / 2
    out_across = np.sign(np.einsum("nd,nd->n", centre, v)) * np.maximum(width - obs_w, 0.0) / 2
    pos = smooth + out_along[:, None] * u + out_across[:, None] * v
    yaw = (yaw + np.pi) % (2 * np.pi) - np.pi
    return pd.DataFrame({"frame": all_frames, "x": pos[:, 0], "y": pos[:, 1], "width": width, "length": length,
                         "yaw": yaw, "vx": vel[:, 0], "vy": vel[:, 1]})


def track_boxes(dets: list[np.ndarray], dt: float, rule: TrackRule | None = None) -> pd.DataFrame:
    """Label boxes of a sequence from its per-frame rectangles (``frame_boxes`` of each frame).

    Returns a DataFrame with ``frame, track_id, x, y, width, length, yaw, vx, vy``.
    """
    rule = rule or TrackRule()
    parts = []
    for track in _associate(dets, dt, rule):
        refined = _refine(track, dt, rule)
        if refined is not None:
            parts.append(refined.assign(track_id=len(parts)))
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype="float64") for c in LABEL_COLUMNS}).astype({"frame": "int32", "track_id": "int64"})
    out = pd.concat(parts, ignore_index=True)[LABEL_COLUMNS]
    return out.astype({"frame": "int32", "track_id": "int64"}).sort_values(["frame", "track_id"], kind="stable").reset_index(drop=True)
