"""Track consistency beyond the paper: does a track survive an occlusion, and does its box keep
its size along the track?

Matching: in every frame, predicted boxes are matched greedily to *all* truth boxes (hidden ones
included) by :func:`dogma_bench.metrics.match` at ``iou_threshold``; a truth box's predicted id in
that frame is the ``track_id`` of the prediction matched to it.

Occlusion event: a run of at least ``min_hidden_frames`` consecutive frames (consecutive frame
numbers of one truth track) with ``visibility < hidden_visibility``, after which the track is
visible (``>= hidden_visibility``) again in a later frame. For each event:

- ``matched_before``: the truth box was matched in some frame before the run;
- ``last_id_before``: the predicted id at the last such match (frame ``last_match_before``);
- ``first_id_after``: the predicted id at the first match from the run's first frame onwards
  (frame ``first_match_after``; a match while hidden counts: a tracker that keeps the object
  through the occlusion loses no frame);
- ``survived``: both exist and are equal (the object was re-acquired with the same id);
- ``frames_lost``: ``first_match_after − last_match_before − 1``; NaN when either is missing.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dogma_bench.conventions import MIN_VISIBILITY
from dogma_bench.metrics import match

__all__ = ["OCCLUSION_COLUMNS", "occlusion_survival", "occlusion_summary", "size_spread"]

OCCLUSION_COLUMNS = ["sequence", "track_id", "first_hidden_frame", "hidden_frames", "matched_before", "last_match_before",
                     "last_id_before", "first_match_after", "first_id_after", "survived", "frames_lost"]


def _matched_ids(pred_tracks: pd.DataFrame, truth: pd.DataFrame, iou_threshold: float) -> np.ndarray:
    """Per truth row (positional), the predicted ``track_id`` matched to it, -1 if none."""
    truth = truth.reset_index(drop=True)
    out = np.full(len(truth), -1, np.int64)
    if not len(pred_tracks) or not len(truth):
        return out
    pred = pred_tracks.reset_index(drop=True)
    pred = pred if "score" in pred.columns else pred.assign(score=1.0)
    m = match(pred, truth, iou_threshold)
    hit = m["matched"].to_numpy()
    out[m["truth_index"].to_numpy(np.int64)[hit]] = pred["track_id"].to_numpy(np.int64)[hit]
    return out


def occlusion_survival(pred_tracks: pd.DataFrame, truth: pd.DataFrame, iou_threshold: float = 0.5,
                       hidden_visibility: float = MIN_VISIBILITY, min_hidden_frames: int = 3) -> pd.DataFrame:
    """One row per truth occlusion event (module docstring), columns :data:`OCCLUSION_COLUMNS`.

    ``truth`` needs ``sequence, frame, track_id, x, y, width, length, yaw, visibility``;
    ``pred_tracks`` the same box columns with its own ``track_id`` (``score`` optional).
    """
    if "visibility" not in truth.columns:
        raise ValueError("truth has no visibility column: occlusion events need simulator truth")
    truth = truth.reset_index(drop=True)
    ids = _matched_ids(pred_tracks, truth, iou_threshold)
    t = truth[["sequence", "frame", "track_id", "visibility"]].assign(pred_id=ids)
    t = t.sort_values(["sequence", "track_id", "frame"], kind="stable")
    seqs, tids = t["sequence"].to_numpy(), t["track_id"].to_numpy()
    all_frames, all_pid = t["frame"].to_numpy(np.int64), t["pred_id"].to_numpy(np.int64)
    all_hidden = t["visibility"].to_numpy() < hidden_visibility
    # one slice per (sequence, track) of the sorted rows: a groupby's per-group column reads were most of this
    new_group = np.ones(len(t), bool)
    new_group[1:] = (seqs[1:] != seqs[:-1]) | (tids[1:] != tids[:-1])
    starts = np.flatnonzero(new_group)
    rows = []
    for lo, hi in zip(starts, [*starts[1:], len(t)]):
        seq, tid = seqs[lo], tids[lo]
        frames, hidden, pid = all_frames[lo:hi], all_hidden[lo:hi], all_pid[lo:hi]
        # runs of hidden frames with consecutive frame numbers
        start = 0
        n = len(frames)
        while start < n:
            if not hidden[start]:
                start += 1
                continue
            end = start
            while end + 1 < n and hidden[end + 1] and frames[end + 1] == frames[end] + 1:
                end += 1
            length = end - start + 1
            if length >= min_hidden_frames and (~hidden[end + 1:]).any():
                before = np.flatnonzero(pid[:start] >= 0)
                after = start + np.flatnonzero(pid[start:] >= 0)
                lb = int(frames[before[-1]]) if len(before) else None
                fa = int(frames[after[0]]) if len(after) else None
                id_b = int(pid[before[-1]]) if len(before) else None
                id_a = int(pid[after[0]]) if len(after) else None
                rows.append({
                    "sequence": seq, "track_id": int(tid), "first_hidden_frame": int(frames[start]), "hidden_frames": int(length),
                    "matched_before": lb is not None, "last_match_before": lb, "last_id_before": id_b,
                    "first_match_after": fa, "first_id_after": id_a,
                    "survived": bool(id_b is not None and id_a is not None and id_b == id_a),
                    "frames_lost": float(fa - lb - 1) if lb is not None and fa is not None else np.nan,
                })
            start = end + 1
    return pd.DataFrame(rows, columns=OCCLUSION_COLUMNS)


def occlusion_summary(events: pd.DataFrame) -> dict:
    """``events``: counts, ``survival`` (share of the events matched before the occlusion that kept
    their id), ``refound`` (share re-found at all) and ``mean_frames_lost`` (over re-found events)."""
    chance = events[events["matched_before"].astype(bool)] if len(events) else events
    lost = chance["frames_lost"].dropna() if len(chance) else pd.Series(dtype=float)
    return {
        "events": int(len(events)), "events_matched_before": int(len(chance)),
        "survived": int(chance["survived"].sum()) if len(chance) else 0,
        "survival": float(chance["survived"].mean()) if len(chance) else None,
        "refound": float(chance["frames_lost"].notna().mean()) if len(chance) else None,
        "mean_frames_lost": float(lost.mean()) if len(lost) else None,
    }


def size_spread(pred_tracks: pd.DataFrame, truth: pd.DataFrame, iou_threshold: float = 0.5, min_frames: int = 5) -> dict:
    """Mean over predicted tracks matched to truth in at least ``min_frames`` frames of the standard
    deviation (ddof 1) of width and of length over all of that track's boxes (m)."""
    ids = _matched_ids(pred_tracks, truth, iou_threshold)
    seq_of = truth.reset_index(drop=True)["sequence"].astype(str).to_numpy()[ids >= 0]
    counts = pd.DataFrame({"sequence": seq_of, "track_id": ids[ids >= 0]}).value_counts()
    good = counts[counts >= min_frames].index
    if not len(good):
        return {"tracks": 0, "width_std": None, "length_std": None, "min_frames": min_frames}
    pred = pred_tracks.assign(sequence=pred_tracks["sequence"].astype(str))
    spread = pred.groupby(["sequence", "track_id"]).agg(width=("width", "std"), length=("length", "std"))
    spread = spread.loc[spread.index.intersection(good)]
    return {"tracks": int(len(spread)), "width_std": float(spread["width"].mean()), "length_std": float(spread["length"].mean()),
            "min_frames": min_frames}
