"""Label quality against the simulator's truth (which the paper could not measure)."""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import ndimage

from dogma_bench.conventions import BOX_COLUMNS, CLASSES, MIN_VISIBILITY
from dogma_bench.labels.census import track_gaps
from dogma_bench.metrics import match, orientation_error, rotated_iou

__all__ = ["ASSOCIATION_IOU", "QUALITY_IOUS", "FALSE_CAUSES", "box_quality", "bridged_quality", "cell_scores",
           "false_box_causes", "label_quality", "track_scores"]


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


ASSOCIATION_IOU = 0.1  # the loosest overlap at which a label box is taken to measure a truth box (errors)
QUALITY_IOUS = (0.3, 0.5)
FALSE_CAUSES = ("split", "trail", "lead", "flicker")


def _frame_groups(table: pd.DataFrame) -> dict:
    return {k: v.index.to_numpy() for k, v in table.groupby(["sequence", "frame"], sort=False)}


def _best_overlap(pred: pd.DataFrame, truth: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Per label box: the highest IoU with any truth box of its frame and that truth row's position (-1: none)."""
    best = np.zeros(len(pred))
    where = np.full(len(pred), -1, dtype=np.int64)
    t_groups = _frame_groups(truth)
    pb, tb = pred[list(BOX_COLUMNS)].to_numpy(np.float64), truth[list(BOX_COLUMNS)].to_numpy(np.float64)
    for key, rows in _frame_groups(pred).items():
        trows = t_groups.get(key)
        if trows is None:
            continue
        iou = rotated_iou(pb[rows], tb[trows])
        k = iou.argmax(axis=1)
        best[rows] = iou[np.arange(len(rows)), k]
        where[rows] = np.where(best[rows] > 0, trows[k], -1)
    return best, where


def _truth_best_iou(pred: pd.DataFrame, truth: pd.DataFrame) -> np.ndarray:
    """Per truth box: the highest IoU of any label box of its frame (0 where none overlaps)."""
    best = np.zeros(len(truth))
    p_groups = _frame_groups(pred)
    pb, tb = pred[list(BOX_COLUMNS)].to_numpy(np.float64), truth[list(BOX_COLUMNS)].to_numpy(np.float64)
    for key, trows in _frame_groups(truth).items():
        rows = p_groups.get(key)
        if rows is not None:
            best[trows] = rotated_iou(tb[trows], pb[rows]).max(axis=1)
    return best


def false_box_causes(false: pd.DataFrame, truth: pd.DataFrame, window: int = 15, near: float = 0.6) -> pd.Series:
    """Why each false label box (overlapping no truth box in its frame) is there, one cause per box.

    ``split``: it overlaps a truth box of its frame grown by ``near`` metres on every side (a
    piece of an object split off its main region, or a second box on it); ``trail``: it overlaps
    where a road user was in the ``window`` frames before (the decaying occupancy it left
    behind); ``lead``: where one will be in the next ``window`` frames (a track extended or
    pushed ahead of its object); ``flicker``: none of these (static structure that flickered or
    was uncovered). Checked in this order; returns the causes indexed like ``false``.
    """
    causes = pd.Series("flicker", index=false.index, dtype=object)
    if len(false) == 0:
        return causes
    tb = truth[list(BOX_COLUMNS)].to_numpy(np.float64)
    grown = tb.copy()
    grown[:, 2:4] += 2 * near
    by_seq = {s: g for s, g in truth.groupby("sequence", sort=False)}
    for seq, fb in false.groupby("sequence", sort=False):
        tg = by_seq.get(seq)
        if tg is None:
            continue
        tframes = tg["frame"].to_numpy()
        tpos = tg.index.to_numpy()
        for idx, row in fb.iterrows():
            box = row[list(BOX_COLUMNS)].to_numpy(np.float64)[None]
            f = int(row["frame"])
            same = tpos[tframes == f]
            if len(same) and rotated_iou(box, grown[same]).max() > 0:
                causes[idx] = "split"
                continue
            past = tpos[(tframes < f) & (tframes >= f - window)]
            if len(past) and rotated_iou(box, tb[past]).max() > 0:
                causes[idx] = "trail"
                continue
            future = tpos[(tframes > f) & (tframes <= f + window)]
            if len(future) and rotated_iou(box, tb[future]).max() > 0:
                causes[idx] = "lead"
    return causes


def _error_stats(e: np.ndarray) -> dict:
    if len(e) == 0:
        return {"median": None, "rmse": None}
    return {"median": float(np.median(e)), "rmse": float(np.sqrt(np.mean(np.square(e))))}


def box_quality(boxes: pd.DataFrame, truth: pd.DataFrame, grid_half_extent: float, min_visibility: float = MIN_VISIBILITY) -> dict:
    """Label boxes against truth boxes, per class (the class of the truth box they match) and overall.

    Counted truth: centre inside the grid (``|x|, |y| <= grid_half_extent``, m) and ``visibility >=
    min_visibility``. Per IoU threshold in :data:`QUALITY_IOUS` (greedy matching,
    :func:`dogma_bench.metrics.match`): *recall* = matched counted truth / counted truth;
    *precision* = matched / label boxes counted. A label box matched to a hardly visible or
    outside truth box is not counted (neither right nor wrong), nor an unmatched one whose
    best-overlapping truth box is such; an unmatched label box takes the class of the truth box
    it overlaps most, and one that overlaps no truth box at all in its frame is a *false* box
    (counted in the overall precision only; ``false_share`` = false / counted label boxes; its
    causes by :func:`false_box_causes`).

    Errors (label − truth, so the median is the bias) over the pairs matched at IoU >=
    :data:`ASSOCIATION_IOU`: centre distance (m) and its components along and across the truth
    heading, width and length (m), heading (degrees, modulo 180). ``best_iou``: median over the
    counted truth boxes of the highest IoU of any label box (0 where none overlaps).

    ``boxes``: ``sequence, frame, x, y, width, length, yaw``; ``truth``: those and ``cls``,
    ``visibility``. Returns ``{"classes": {cls: row}, "overall": row, "false": {...}}``.
    """
    missing = [c for c in ("cls", "visibility") if c not in truth.columns]
    if missing:
        raise ValueError(f"truth lacks column(s) {', '.join(missing)}")
    truth_all = truth.reset_index(drop=True)
    inside = ((truth_all["x"].abs() <= grid_half_extent) & (truth_all["y"].abs() <= grid_half_extent)).to_numpy()
    visible = truth_all["visibility"].to_numpy() >= min_visibility
    counted_truth = inside & visible
    cls = truth_all["cls"].astype(str).to_numpy()
    pred = boxes.assign(score=1.0).reset_index(drop=True)
    in_grid = truth_all[inside]  # match() against the truth inside the grid, whatever its visibility
    best, where = _best_overlap(pred, truth_all)
    pred_cls = np.where(where >= 0, cls[np.maximum(where, 0)], "")
    false = where < 0
    classes = [c for c in CLASSES if (cls == c).any() or (pred_cls == c).any()]
    rows = {c: {} for c in [*classes, "overall"]}
    n_truth = {c: int((counted_truth & (cls == c)).sum()) for c in classes}
    n_truth["overall"] = int(counted_truth.sum())
    for c in classes:
        rows[c]["share"] = n_truth[c] / n_truth["overall"] if n_truth["overall"] else 0.0
    rows["overall"]["share"] = 1.0
    for thr in QUALITY_IOUS:
        m = match(pred, in_grid, thr)
        ti = m["truth_index"].to_numpy()
        hit = ti >= 0
        good = hit & counted_truth[np.maximum(ti, 0)]
        # not counted: matched to a hidden/outside truth box, or unmatched on one
        skip = (hit & ~good) | (~hit & (where >= 0) & ~counted_truth[np.maximum(where, 0)])
        label_cls = np.where(good, cls[np.maximum(ti, 0)], pred_cls)
        for c in [*classes, "overall"]:
            sel = ~skip if c == "overall" else (~skip & (label_cls == c))
            tp = int((good & sel).sum())
            n_pred = int(sel.sum())
            rows[c][f"recall@{thr}"] = tp / n_truth[c] if n_truth[c] else None
            rows[c][f"precision@{thr}"] = tp / n_pred if n_pred else None
            if c == "overall":
                rows[c]["label_boxes"] = n_pred
    m = match(pred, in_grid, ASSOCIATION_IOU)
    pairs = m[m["truth_index"].to_numpy() >= 0]
    t = truth_all.loc[pairs["truth_index"].to_numpy()]
    keep = (t["visibility"].to_numpy() >= min_visibility)
    pairs, t = pairs[keep], t[keep]
    dx, dy = pairs["x"].to_numpy() - t["x"].to_numpy(), pairs["y"].to_numpy() - t["y"].to_numpy()
    c_, s_ = np.cos(t["yaw"].to_numpy()), np.sin(t["yaw"].to_numpy())
    errors = {
        "centre": np.hypot(dx, dy), "centre_along": dx * c_ + dy * s_, "centre_across": -dx * s_ + dy * c_,
        "width": pairs["width"].to_numpy() - t["width"].to_numpy(),
        "length": pairs["length"].to_numpy() - t["length"].to_numpy(),
        "heading_deg": np.degrees(orientation_error(pairs["yaw"].to_numpy(), t["yaw"].to_numpy())),
    }
    pair_cls = t["cls"].astype(str).to_numpy()
    truth_best = _truth_best_iou(pred, truth_all)
    for c in [*classes, "overall"]:
        sel = np.ones(len(pair_cls), bool) if c == "overall" else pair_cls == c
        rows[c]["pairs"] = int(sel.sum())
        for name, e in errors.items():
            rows[c][name] = _error_stats(e[sel])
        tsel = counted_truth if c == "overall" else counted_truth & (cls == c)
        rows[c]["best_iou"] = float(np.median(truth_best[tsel])) if tsel.any() else None
        rows[c]["truth_boxes"] = n_truth[c]
    n_counted = rows["overall"]["label_boxes"]
    causes = false_box_causes(pred[false], truth_all)
    rows["overall"]["false_share"] = int(false.sum()) / n_counted if n_counted else 0.0
    return {"classes": {c: rows[c] for c in classes}, "overall": rows["overall"],
            "false": {"boxes": int(false.sum()), **{k: int((causes == k).sum()) for k in FALSE_CAUSES}}}


def _occluded_runs(frames: np.ndarray, occluded: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` frames of each run of consecutive occluded frames of one track."""
    f = frames[occluded]
    if len(f) == 0:
        return []
    breaks = np.flatnonzero(np.diff(f) != 1)
    starts, ends = np.r_[0, breaks + 1], np.r_[breaks, len(f) - 1]
    return [(int(f[a]), int(f[b])) for a, b in zip(starts, ends)]


def _end_truth(box: pd.DataFrame, truth: pd.DataFrame) -> int:
    """The truth ``track_id`` a one-row label box overlaps most in its frame (-1: none)."""
    if len(box) == 0 or len(truth) == 0:
        return -1
    iou = rotated_iou(box[list(BOX_COLUMNS)].to_numpy(np.float64), truth[list(BOX_COLUMNS)].to_numpy(np.float64))[0]
    return int(truth["track_id"].to_numpy()[iou.argmax()]) if iou.max() > 0 else -1


def _between_visible(truth: pd.DataFrame, inside: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Per truth row: in one of its track's occlusion gaps (:func:`dogma_bench.labels.census.track_gaps`:
    hidden inside the grid, a visible frame right before and right after): what a bridge can span."""
    out = np.zeros(len(truth), bool)
    for _, g in truth.groupby(["sequence", "track_id"], sort=False):
        g = g.sort_values("frame")
        idx, frames = g.index.to_numpy(), g["frame"].to_numpy()
        for first, length in track_gaps(frames, inside[idx], hidden[idx]):
            start = int(np.searchsorted(frames, first))
            out[idx[start:start + length]] = True
    return out


def bridged_quality(boxes: pd.DataFrame, truth: pd.DataFrame, grid_half_extent: float,
                    min_visibility: float = MIN_VISIBILITY) -> dict:
    """The ``occluded`` label boxes (carried through a gap, ``dogma_bench/labels/bridge.py``)
    against the hidden truth: truth boxes inside the grid with ``visibility < min_visibility``.

    Per bridge (a run of occluded frames of one label track) the truth track it bridges is the one
    the label boxes on both sides of the gap overlap most; the bridge is *wrong* where the two
    sides name different truth tracks (or none). The hidden truth a right bridge *spans* is that
    track's hidden boxes in the bridge's frames; ``spanned_recall@IoU`` is the share of them the
    bridge's box of that frame overlaps at IoU >= the threshold (the target's figure). Centre
    error (m, median / RMSE) over the bridged boxes of right bridges matched to that truth at IoU
    >= :data:`ASSOCIATION_IOU`. ``false_boxes``: bridged boxes that overlap no truth box at all in
    their frame. ``hidden_recall@IoU``: greedy matching (:func:`dogma_bench.metrics.match`) of
    every hidden truth box against all label boxes (``after``), the label boxes without the
    bridged ones (``before``: what the labels hold without the bridge) and the bridged ones alone;
    ``between_recall@IoU`` the same over the hidden truth between two visible frames of its track
    (``hidden_between_visible``: what a bridge can span; the rest enters or leaves hidden).

    ``boxes``: ``sequence, frame, track_id, occluded`` and the box columns; ``truth`` also
    ``track_id`` and ``visibility``.
    """
    truth_all = truth.reset_index(drop=True)
    inside = ((truth_all["x"].abs() <= grid_half_extent) & (truth_all["y"].abs() <= grid_half_extent)).to_numpy()
    hidden_mask = inside & (truth_all["visibility"].to_numpy() < min_visibility)
    hidden = truth_all[hidden_mask]
    occluded = boxes["occluded"].to_numpy(bool) if "occluded" in boxes.columns else np.zeros(len(boxes), bool)
    pred = boxes.assign(score=1.0).reset_index(drop=True)
    bridged = pred[occluded].reset_index(drop=True)
    between = _between_visible(truth_all, inside, hidden_mask)
    out: dict = {"hidden_truth": int(hidden_mask.sum()), "hidden_between_visible": int(between.sum()),
                 "bridged_boxes": int(len(bridged))}
    for name, sel in (("before", pred[~occluded]), ("after", pred), ("bridged", bridged)):
        for thr in QUALITY_IOUS:
            found = np.zeros(len(truth_all), bool)
            if len(hidden) and len(sel):
                ti = match(sel, hidden, thr)["truth_index"].to_numpy()
                found[ti[ti >= 0]] = True
            out.setdefault(f"hidden_recall@{thr}", {})[name] = float(found[hidden_mask].mean()) if len(hidden) else None
            out.setdefault(f"between_recall@{thr}", {})[name] = float(found[between].mean()) if between.any() else None
    best, _ = _best_overlap(bridged, truth_all) if len(bridged) else (np.zeros(0), None)
    out["false_boxes"] = int((best <= 0).sum())
    t_by_frame = {k: g for k, g in truth_all.groupby(["sequence", "frame"], sort=False)}
    bridges = wrong = 0
    spanned_iou: list[float] = []
    centre: list[float] = []
    for (seq, tid), track in pred.groupby(["sequence", "track_id"], sort=False):
        track = track.sort_values("frame")
        frames, occ = track["frame"].to_numpy(), track["occluded"].to_numpy(bool)
        for f0, f1 in _occluded_runs(frames, occ):
            bridges += 1
            ends = [_end_truth(track[track["frame"] == f], t_by_frame.get((seq, f), truth_all.iloc[:0])) for f in (f0 - 1, f1 + 1)]
            if ends[0] < 0 or ends[0] != ends[1]:
                wrong += 1
                continue
            for f in range(f0, f1 + 1):
                tf = t_by_frame.get((seq, f))
                if tf is None:
                    continue
                tb = tf[(tf["track_id"] == ends[0]).to_numpy()]
                if len(tb) == 0:
                    continue
                lb = track[track["frame"] == f]
                iou = float(rotated_iou(lb[list(BOX_COLUMNS)].to_numpy(np.float64), tb[list(BOX_COLUMNS)].to_numpy(np.float64))[0, 0])
                if hidden_mask[tb.index[0]]:
                    spanned_iou.append(iou)
                if iou >= ASSOCIATION_IOU:
                    centre.append(float(np.hypot(lb["x"].iloc[0] - tb["x"].iloc[0], lb["y"].iloc[0] - tb["y"].iloc[0])))
    spanned = np.asarray(spanned_iou)
    out.update({"bridges": bridges, "wrong_bridges": wrong, "spanned_hidden_truth": int(len(spanned))})
    for thr in QUALITY_IOUS:
        out[f"spanned_recall@{thr}"] = float((spanned >= thr).mean()) if len(spanned) else None
    out["centre"] = _error_stats(np.asarray(centre))
    out["centre"]["pairs"] = len(centre)
    return out


def track_scores(boxes, truth, grid_half_extent: float, min_visibility: float = MIN_VISIBILITY, iou_threshold: float = 0.5) -> dict:
    """How the label tracks follow the truth tracks: CLEAR-MOT counts computed by py-motmetrics.

    Through :func:`dogma_bench.tracking.clear_mot` (the scoring harness's own tracking metrics):
    truth outside the grid is dropped; truth with ``visibility < min_visibility`` is dropped with
    the label boxes matched to it. ``mostly_tracked`` is the *share* of the visible truth tracks
    matched in at least 80 % of their frames (motmetrics' definition). ``boxes`` needs
    ``sequence, frame, track_id`` and the box columns; ``truth`` also ``visibility``.
    """
    from dogma_bench.tracking.metrics import clear_mot

    truth = truth[(truth["x"].abs() <= grid_half_extent) & (truth["y"].abs() <= grid_half_extent)].reset_index(drop=True)
    mot = clear_mot(boxes, truth, iou_threshold=iou_threshold, ignore_visibility=min_visibility)
    tracks = mot["truth_tracks"]
    return {"truth_tracks": tracks, "id_switches": mot["id_switches"], "fragmentations": mot["fragmentations"],
            "mostly_tracked": mot["mostly_tracked"] / tracks if tracks else 0.0, "mota": mot["mota"], "idf1": mot["idf1"],
            "library": mot["library"]}


def label_quality(store, split: str = "test", params=None, progress=None, sequences: int | None = None,
                  stored: bool = False) -> dict:
    """Labels made from the store's DOGMa (in memory, with its ego poses) against its simulator
    truth, with the naive alternative beside them: cell precision/recall/F1, the per-class box
    table of :func:`box_quality`, the label tracks (:func:`track_scores`) and frames/s.

    ``sequences``: only the first this many sequences of the split. ``stored``: score the labels
    stored in the store instead of making them anew (``label_frames_per_s`` is then None)."""
    import time

    from dogma_bench.naive import naive_frame
    from dogma_bench.labels.cells import naive_cells
    from dogma_bench.labels.generate import generate_labels

    grid = store.grid
    cell_counts = {"labels": np.zeros(3), "naive": np.zeros(3)}
    boxes, naive_boxes, truth = [], [], []
    seconds = 0.0
    frames = 0
    for seq in store.split(split)[:sequences]:
        dogma = store.dogma(seq)
        if stored:
            cells, b = store.label_cells(seq), store.label_boxes(seq).drop(columns="sequence")
        else:
            t0 = time.perf_counter()
            cells, b = generate_labels(dogma, grid, store.dt, ego_poses=store.ego_pose(seq), params=params)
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
    out = {"split": split, "frames": frames, "label_frames_per_s": frames / seconds if seconds else None, "stored": stored}
    for name, counts, b in (("labels", cell_counts["labels"], pd.concat(boxes, ignore_index=True)), ("naive", cell_counts["naive"], naive_df)):
        tp, fp, fn = counts
        p = tp / (tp + fp) if tp + fp else 0.0
        r = tp / (tp + fn) if tp + fn else 0.0
        out[name] = {"cells": {"precision": p, "recall": r, "f1": 2 * p * r / (p + r) if p + r else 0.0},
                     "boxes": box_quality(b, truth_df, grid.width / 2)}
        if "track_id" in b.columns:
            out[name]["tracks"] = track_scores(b, truth_df, grid.width / 2)
        if "occluded" in b.columns:
            out[name]["bridged"] = bridged_quality(b, truth_df, grid.width / 2)
    return out
