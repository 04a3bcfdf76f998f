"""Label quality against the simulator's truth (which the paper could not measure)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from dogma_bench.conventions import MIN_VISIBILITY

__all__ = ["cell_scores", "box_scores", "label_quality", "track_scores"]


def cell_scores(labels: np.ndarray, truth_cells: np.ndarray, tolerance_cells: int = 1) -> dict:
    """Dynamic-cell precision, recall and F1 over the cells labelled occupied (static or dynamic).

    ``labels`` uint8 ``[T, rows, cols]`` (0/1/2), ``truth_cells`` bool of the same shape (a road
    user's box covers the cell centre). A truth cell the labels call free/unknown is not counted:
    no rule can see into cells the DOGMa does not show occupied. A dynamic label within
    ``tolerance_cells`` of a truth cell counts as right: the laser hits a road user's outline, and
    the cell holding that hit may have its centre just outside the box.
    """
    labels = np.asarray(labels)
    truth = np.asarray(truth_cells, dtype=bool)
    if labels.shape != truth.shape or labels.ndim != 3:
        raise ValueError(f"labels {labels.shape} and truth_cells {truth.shape} must both be [T, rows, cols]")
    near = truth
    if tolerance_cells > 0:
        size = 2 * tolerance_cells + 1
        near = ndimage.binary_dilation(truth, structure=np.ones((1, size, size), bool))
    occupied = labels > 0
    dyn = labels == 2
    tp = int((dyn & near).sum())
    fp = int((dyn & ~near).sum())
    fn = int((occupied & ~dyn & truth).sum())  # recall over the exact truth cells
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"precision": precision, "recall": recall, "f1": f1, "tp": tp, "fp": fp, "fn": fn,
            "occupied_cells": int(occupied.sum())}


def box_scores(boxes, truth, grid_half_extent: float, min_visibility: float = MIN_VISIBILITY, iou_threshold: float = 0.5) -> dict:
    """Label boxes against truth boxes: precision and recall at rotated IoU ``iou_threshold``,
    RMSE of width, length, position and orientation over the matched pairs.

    Truth boxes whose centre lies outside the grid are dropped; those with visibility below
    ``min_visibility`` are ignored (a label box matching one is neither right nor wrong).
    ``boxes`` and ``truth`` carry ``sequence, frame, x, y, width, length, yaw``.
    """
    from dogma_bench.metrics import box_rmse, match

    truth = truth[(truth["x"].abs() <= grid_half_extent) & (truth["y"].abs() <= grid_half_extent)].reset_index(drop=True)
    pred = boxes.assign(score=1.0).reset_index(drop=True)
    m = match(pred, truth, iou_threshold)
    visible = truth["visibility"].to_numpy() >= min_visibility
    ignored = set(truth.index[~visible])
    counted = ~m["truth_index"].isin(ignored)
    tp = int((m["matched"] & counted).sum())
    n_pred = int(counted.sum())
    n_truth = int(visible.sum())
    keep = pred[counted.to_numpy()]
    errors = box_rmse(keep, truth[visible].reset_index(drop=True), iou_threshold, score_threshold=0.0) if len(keep) and n_truth else {}
    return {
        "precision": tp / n_pred if n_pred else 0.0, "recall": tp / n_truth if n_truth else 0.0, "matched": tp,
        "label_boxes": n_pred, "truth_boxes": n_truth,
        "rmse": {k: errors.get(k) for k in ("width", "length", "position", "orientation_deg")},
    }


def track_scores(boxes, truth, grid_half_extent: float, min_visibility: float = MIN_VISIBILITY, iou_threshold: float = 0.5) -> dict:
    """How the label tracks follow the truth tracks (CLEAR-MOT style counts).

    Over the frames where a truth track is visible (``visibility >= min_visibility``, inside the
    grid): an *id switch* is a change of the matched label track id between two consecutive
    matched frames; a *fragmentation* is a run of matched frames resuming after unmatched ones.
    ``boxes`` needs ``track_id``; ``truth`` needs ``track_id`` and ``visibility``.
    """
    from dogma_bench.metrics import match

    truth = truth[(truth["x"].abs() <= grid_half_extent) & (truth["y"].abs() <= grid_half_extent)
                  & (truth["visibility"] >= min_visibility)].reset_index(drop=True)
    pred = boxes.assign(score=1.0).reset_index(drop=True)
    m = match(pred, truth, iou_threshold)
    label_id = np.full(len(truth), -1, dtype=np.int64)
    hit = m[m["matched"]]
    label_id[hit["truth_index"].to_numpy(dtype=np.int64)] = pred.loc[hit.index, "track_id"].to_numpy()
    t = truth.assign(label_id=label_id).sort_values(["sequence", "track_id", "frame"], kind="stable")
    switches = fragments = tracks = mostly = 0
    for _, g in t.groupby(["sequence", "track_id"], sort=False):
        tracks += 1
        ids = g["label_id"].to_numpy()
        matched = ids >= 0
        mostly += int(matched.mean() >= 0.8)
        seen = ids[matched]
        switches += int(np.count_nonzero(seen[1:] != seen[:-1]))
        starts = np.flatnonzero(matched & ~np.concatenate([[False], matched[:-1]]))
        fragments += max(len(starts) - 1, 0)
    return {"truth_tracks": tracks, "id_switches": switches, "fragmentations": fragments,
            "mostly_tracked": mostly / tracks if tracks else 0.0}


def label_quality(store, split: str = "test", params=None, progress=None) -> dict:
    """Labels made from the store's DOGMa (in memory) against its simulator truth, with the naive
    alternative beside them: cell precision/recall/F1, box precision/recall and RMSE, frames/s."""
    import time

    import pandas as pd

    from dogma_bench.naive import naive_frame
    from dogma_bench.labels.cells import naive_cells
    from dogma_bench.labels.generate import generate_labels

    grid = store.grid
    cell_counts = {"labels": np.zeros(3), "naive": np.zeros(3)}
    boxes, naive_boxes, truth = [], [], []
    seconds = 0.0
    frames = 0
    for seq in store.split(split):
        dogma = store.dogma(seq)
        t0 = time.perf_counter()
        cells, b = generate_labels(dogma, grid, store.dt, params=params)
        seconds += time.perf_counter() - t0
        frames += dogma.shape[0]
        tc = store.truth_cells(seq)
        for name, lab in (("labels", cells), ("naive", naive_cells(dogma))):
            s = cell_scores(lab, tc)
            cell_counts[name] += [s["tp"], s["fp"], s["fn"]]
        boxes.append(b.assign(sequence=seq))
        naive_boxes += [(seq, t, *nb[:5]) for t in range(dogma.shape[0]) for nb in naive_frame(dogma[t], grid)[1]]
        truth.append(store.truth_boxes(seq))
        if progress:
            progress(seq)
    truth_df = pd.concat(truth, ignore_index=True)
    naive_df = pd.DataFrame(naive_boxes, columns=["sequence", "frame", "x", "y", "width", "length", "yaw"])
    out = {"split": split, "frames": frames, "label_frames_per_s": frames / seconds if seconds else None}
    for name, counts, b in (("labels", cell_counts["labels"], pd.concat(boxes, ignore_index=True)), ("naive", cell_counts["naive"], naive_df)):
        tp, fp, fn = counts
        p = tp / (tp + fp) if tp + fp else 0.0
        r = tp / (tp + fn) if tp + fn else 0.0
        out[name] = {"cells": {"precision": p, "recall": r, "f1": 2 * p * r / (p + r) if p + r else 0.0},
                     "boxes": box_scores(b, truth_df, grid.width / 2)}
        if "track_id" in b.columns:
            out[name]["tracks"] = track_scores(b, truth_df, grid.width / 2)
    return out
