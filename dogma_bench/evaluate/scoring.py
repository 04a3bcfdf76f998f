"""Scoring a prediction set: the headline metrics and the breakdowns, from tables and arrays.

Detection truth is every box whose centre lies inside the grid. Boxes that are hardly visible
(``visibility < 0.3``, truth only) are *ignored* in AP and box errors, as KITTI ignores its
"don't care" regions: a prediction that matches one is neither a true nor a false positive. Their
recall is reported in the visibility breakdown, where memory should help. The same rule gives
the per-class and per-range numbers: truth outside the group is ignored, and so is a
prediction that matches it (or, for range rings, whose centre lies outside the ring); an
unmatched prediction counts as a false positive in every class (predictions carry no class).

Segmentation: ROC/AUC of "dynamic" against "static" over the cells labelled static or dynamic.
Against the labels these are ``labels/cells``; against the truth, the occupied cells of the DOGMa
(``m_occ > 0.5``) are dynamic where a road user covers them (``truth/cells``) and static
elsewhere (cells a road user covers but the DOGMa does not see as occupied are not scored, as
label cells that are free or unknown are not).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dogma_bench.conventions import CLASSES
from dogma_bench.evaluate.intervals import (
    REPLICATE_DIGITS,
    Resamples,
    ap_replicates,
    auc_replicates,
    rmse_intervals,
    share_replicates,
)
from dogma_bench.metrics import StreamingAUC, match
from dogma_bench.metrics.ap import ap_from_curve, curve_from_matched
from dogma_bench.metrics.box_errors import best_f1_threshold, rmse_of_matched
from dogma_bench.metrics.distance_ap import (
    DISTANCES,
    TP_DISTANCE,
    DistanceMatcher,
    check_distance,
    distance_ap_of_matches,
    tp_errors_of_matches,
)
from dogma_bench.numbers import finite_or_none
from dogma_bench.protocol import PROTOCOL

__all__ = ["IGNORE_VISIBILITY", "IOU_THRESHOLDS", "RANGE_RINGS", "VISIBILITY_BINS", "SegmentationScores", "score_detections",
           "score_segmentation", "segmentation_labels"]

# the protocol's rules (dogma_bench.protocol), under the names this module has always exported
IGNORE_VISIBILITY = PROTOCOL.min_visibility
RANGE_RINGS = PROTOCOL.range_rings
VISIBILITY_BINS = PROTOCOL.visibility_bins
AUC_BINS = PROTOCOL.auc_bins
IOU_THRESHOLDS = PROTOCOL.iou_thresholds


def _cared(matched: pd.DataFrame, truth: pd.DataFrame, care: np.ndarray, pred_care=None):
    """The match table and truth to score when only truth rows with ``care`` count (others ignored).

    ``matched``: the match of every prediction against every row of ``truth`` (:func:`match` or
    :func:`match_by_distance`). A prediction it pairs with an ignored truth row is dropped (and,
    with ``pred_care``, one outside the group that no cared truth row took). The rows kept are
    the match of the kept predictions against ``truth[care]`` itself: greedy matching gives each
    prediction the best still-free truth row, and the dropped predictions only ever took ignored
    rows, so the kept ones see the same free cared rows in both matchings (and the same ties).
    """
    index = matched["truth_index"].to_numpy(np.int64)
    if isinstance(truth.index, pd.RangeIndex) and truth.index.start == 0 and truth.index.step == 1:
        row = index  # the labels are the positions (score_detections' tables)
    else:
        row = np.where(index >= 0, truth.index.get_indexer(index), -1)
    took = row >= 0
    on_ignored = np.zeros(len(row), bool)
    on_ignored[took] = ~care[row[took]]
    keep = ~on_ignored
    if pred_care is not None:
        keep &= pred_care | (matched["matched"].to_numpy(bool) & took & ~on_ignored)
    return matched[keep], truth[care]


def _ap(matched: pd.DataFrame, truth: pd.DataFrame) -> float | None:
    if len(truth) == 0:
        return None
    return float(ap_from_curve(*curve_from_matched(matched, len(truth))[:2]))


def score_detections(pred: pd.DataFrame, truth: pd.DataFrame, grid_half_extent: float | None = None,
                     iou_threshold: float = PROTOCOL.headline_iou, sequences=None) -> dict:
    """AP (at IoU 0.5 and 0.3), the PR curve, box errors at the operating point, the nuScenes
    distance view, bootstrap intervals, and breakdowns.

    Args:
        pred: ``sequence, frame, x, y, width, length, yaw, score``.
        truth: ``sequence, frame, x, y, width, length, yaw`` and, where known, ``cls``,
            ``visibility`` and ``track_id`` (label boxes have no class or visibility).
        grid_half_extent: half the grid's width (m); truth outside the grid (the protocol's
            ``grid_edge`` rule: centre outside ``|x|, |y| <= this``) is dropped.
        iou_threshold: the IoU of the headline AP and the box errors.
        sequences: the split's sequence ids, the units of the bootstrap (default: those of the
            truth and the predictions); with fewer than two, no intervals are given.

    Every prediction is matched against every truth box once per IoU threshold; each breakdown's
    matching is a restriction of that one (:func:`_cared`).
    """
    truth = truth.reset_index(drop=True)
    pred = pred.reset_index(drop=True)
    if grid_half_extent is not None:
        truth = truth[PROTOCOL.inside_grid(truth["x"], truth["y"], grid_half_extent)].reset_index(drop=True)
    has_vis = "visibility" in truth.columns
    visible = (truth["visibility"] >= IGNORE_VISIBILITY).to_numpy() if has_vis else np.ones(len(truth), bool)
    full = {thr: match(pred, truth, thr) for thr in dict.fromkeys((iou_threshold, *IOU_THRESHOLDS))}
    matched, t = _cared(full[iou_threshold], truth, visible)
    if len(t) == 0:
        raise ValueError("no truth boxes to score against in this split")
    if sequences is None:
        sequences = set(truth["sequence"].astype(str)) | set(pred["sequence"].astype(str))
    resamples = Resamples(sequences)
    precision, recall, thresholds = curve_from_matched(matched, len(t))
    # no predictions at all: AP 0, no operating point, no box errors (reported as None)
    threshold = best_f1_threshold(matched, len(t)) if len(matched) else float("nan")
    errors = rmse_of_matched(matched, t, threshold if len(matched) else 1.0)
    ap = ap_from_curve(precision, recall)
    out = {
        "ap": float(ap),
        "iou_threshold": iou_threshold,
        "truth_boxes": int(len(t)),
        "ignored_truth_boxes": int((~visible).sum()),
        "predicted_boxes": int(len(pred)),
        "operating_score": float(threshold),
        "rmse": {k: errors[k] for k in ("width", "length", "position", "orientation_deg")},
        "bias": {"width": errors["width_bias"], "length": errors["length_bias"]},
        "matched_pairs": int(errors["n"]),
        "pr_curve": {"precision": precision.tolist(), "recall": recall.tolist(), "score": thresholds.tolist()},
    }
    if resamples.usable:
        replicates = ap_replicates(matched, t, resamples)
        out["ap_interval"] = resamples.interval(replicates)
        pairs = matched[matched["matched"].to_numpy() & (matched["score"].to_numpy(np.float64) >= threshold)]
        out["rmse"].update(rmse_intervals(pairs, t, resamples))
        out["bootstrap"] = {**resamples.describe(), "ap_replicates": np.round(replicates, REPLICATE_DIGITS).tolist()}
    for other in IOU_THRESHOLDS:
        if other == iou_threshold:
            continue
        mo, to = _cared(full[other], truth, visible)
        out[f"ap_iou_{other:g}"] = float(ap_from_curve(*curve_from_matched(mo, len(to))[:2]))
        if resamples.usable:
            out[f"ap_iou_{other:g}_interval"] = resamples.interval(ap_replicates(mo, to, resamples))
    out["distance"] = _distance_view(pred, truth, visible)
    # recall of every truth box (visible or not) at the operating point: the visibility breakdown;
    # the predictions below it come after every one above it in each frame's greedy order, so
    # matching only those above it pairs them as the full matching does
    m_all = full[iou_threshold][pred["score"].to_numpy(np.float64) >= threshold]
    found = np.zeros(len(truth), bool)
    found[m_all.loc[m_all["matched"], "truth_index"].to_numpy(dtype=np.int64)] = True
    if has_vis:
        vis = truth["visibility"].to_numpy()
        out["by_visibility"] = {
            f"{lo:.1f}-{min(hi, 1.0):.1f}": {"truth_boxes": int(((vis >= lo) & (vis < hi)).sum()),
                                            "recall": _share(found[(vis >= lo) & (vis < hi)])}
            for lo, hi in VISIBILITY_BINS
        }
        out["occluded_recall"] = out["by_visibility"]["0.0-0.3"]["recall"]
        lo, hi = VISIBILITY_BINS[0]
        hidden = (vis >= lo) & (vis < hi)
        if resamples.usable and hidden.any():
            replicates = share_replicates(truth["sequence"][hidden], found[hidden], resamples)
            out["occluded_recall_interval"] = resamples.interval(replicates)
            out["bootstrap"]["occluded_recall_replicates"] = np.round(replicates, REPLICATE_DIGITS).tolist()
    if "cls" in truth.columns:
        out["by_class"] = {}
        for cls in CLASSES:
            care = visible & (truth["cls"].astype(str) == cls).to_numpy()
            # class-agnostic predictions: one matched to another class is ignored, an unmatched
            # one counts as a false positive in every class
            mc, tc = _cared(full[iou_threshold], truth, care)
            entry = {"truth_boxes": int(care.sum()), "recall": _share(found[care]), "ap": _ap(mc, tc)}
            for other in IOU_THRESHOLDS:
                if other != iou_threshold:
                    entry[f"ap_iou_{other:g}"] = _ap(*_cared(full[other], truth, care))
            if care.any() and len(mc):
                e = rmse_of_matched(mc, tc, threshold)
                entry["rmse"] = {k: e[k] for k in ("width", "length", "position", "orientation_deg")}
                entry["bias"] = {"width": e["width_bias"], "length": e["length_bias"]}
            out["by_class"][cls] = entry
    out["by_range"] = {}
    truth_range = np.hypot(truth["x"], truth["y"]).to_numpy()
    pred_range = np.hypot(pred["x"], pred["y"]).to_numpy()
    for lo, hi in RANGE_RINGS:
        care = visible & (truth_range >= lo) & (truth_range < hi)
        if not care.any():
            continue
        mr, tr = _cared(full[iou_threshold], truth, care, pred_care=(pred_range >= lo) & (pred_range < hi))
        out["by_range"][f"{lo:g}-{hi:g} m"] = {"truth_boxes": int(care.sum()), "recall": _share(found[care]),
                                              "ap": _ap(mr, tr)}
    if "track_id" in truth.columns:
        out["tracks"] = _track_consistency(pred, truth, m_all, found, iou_threshold)
    return finite_or_none(out)


def _distance_view(pred: pd.DataFrame, truth: pd.DataFrame, visible: np.ndarray) -> dict:
    """nuScenes-style AP at 0.5, 1, 2, 4 m of centre distance, their mean, and ATE / ASE / AOE at
    2 m (:mod:`dogma_bench.metrics.distance_ap`), with hardly visible truth ignored as above."""
    aps, tp = {}, None
    matcher = DistanceMatcher(pred, truth)  # the frame grouping once, for every distance
    for d in DISTANCES:
        matched, t = _cared(matcher(check_distance(d)), truth, visible)
        aps[f"{d:g}"] = float(distance_ap_of_matches(matched, len(t)))
        if d == TP_DISTANCE:
            tp = tp_errors_of_matches(matched, t)
    return {"ap": aps, "map": float(np.mean(list(aps.values()))), **tp, "aoe_deg": float(np.degrees(tp["aoe"])),
            "tp_distance": TP_DISTANCE}


def _share(mask: np.ndarray) -> float | None:
    return float(mask.mean()) if mask.size else None


def _track_consistency(pred, truth, m_all, found, iou_threshold) -> dict:
    """Size spread along matched truth tracks, and frames lost while occluded."""
    matched = m_all[m_all["matched"]]
    pairs = pd.DataFrame({
        "track": truth.loc[matched["truth_index"].to_numpy(dtype=np.int64), "track_id"].to_numpy(),
        "sequence": matched["sequence"].to_numpy(),
        "width": matched["width"].to_numpy(), "length": matched["length"].to_numpy(),
    })
    spread = pairs.groupby(["sequence", "track"]).agg(n=("width", "size"), width=("width", "std"), length=("length", "std"))
    spread = spread[spread["n"] >= 5]
    out = {
        "tracks_matched_5_frames": int(len(spread)),
        "width_std_along_track": float(spread["width"].mean()) if len(spread) else None,
        "length_std_along_track": float(spread["length"].mean()) if len(spread) else None,
    }
    if "visibility" in truth.columns:
        occluded = truth["visibility"].to_numpy() < IGNORE_VISIBILITY
        lost = pd.DataFrame({"sequence": truth["sequence"], "track": truth["track_id"], "lost": occluded & ~found,
                             "occluded": occluded})
        per_track = lost.groupby(["sequence", "track"]).agg(lost=("lost", "sum"), occluded=("occluded", "sum"))
        per_track = per_track[per_track["occluded"] > 0]
        out["occluded_frames"] = int(per_track["occluded"].sum())
        out["occluded_frames_lost"] = int(per_track["lost"].sum())
    return out


def segmentation_labels(kind: str, label_cells: np.ndarray, truth_cells: np.ndarray, m_occ: np.ndarray) -> np.ndarray:
    """Static (1) / dynamic (2) / ignored (0) labels of a frame block for the AUC."""
    if kind == "labels":
        return label_cells
    occupied = m_occ > PROTOCOL.occupied_mass
    out = np.zeros(truth_cells.shape, np.uint8)
    out[occupied & ~truth_cells] = 1
    out[occupied & truth_cells] = 2
    return out


class SegmentationScores:
    """AUC and ROC accumulated block by block, in constant memory (per sequence: two count arrays)."""

    def __init__(self) -> None:
        self.auc = StreamingAUC(bins=AUC_BINS)
        self.dynamic: dict[str, np.ndarray] = {}
        self.static: dict[str, np.ndarray] = {}
        self.cells = {"static": 0, "dynamic": 0}

    def update(self, seq: str | None, scores: np.ndarray, labels: np.ndarray) -> None:
        """Add a block of cells (``labels``: 0 ignored, 1 static, 2 dynamic) of sequence ``seq``."""
        before_d, before_s = self.auc.dynamic.copy(), self.auc.static.copy()
        self.auc.update(scores, labels)
        if seq is not None:
            self.dynamic[seq] = self.dynamic.get(seq, 0) + (self.auc.dynamic - before_d)
            self.static[seq] = self.static.get(seq, 0) + (self.auc.static - before_s)
        self.cells["static"] += int((labels == 1).sum())
        self.cells["dynamic"] += int((labels == 2).sum())

    def result(self, sequences=None) -> dict:
        """AUC, ROC and cell counts; with sequence ids (at least two, or ``sequences`` naming the
        split's), the AUC's bootstrap interval over sequences as ``auc_interval``."""
        fpr, tpr, _ = self.auc.roc_curve()
        out = {"auc": float(self.auc.compute()), "bins": AUC_BINS, "cells": dict(self.cells),
               "roc_curve": {"fpr": np.asarray(fpr).tolist(), "tpr": np.asarray(tpr).tolist()}}
        resamples = Resamples(sequences if sequences is not None else self.dynamic.keys())
        if self.dynamic and resamples.usable:
            replicates = auc_replicates(self.dynamic, self.static, resamples)
            out["auc_interval"] = resamples.interval(replicates)
            out["bootstrap"] = {**resamples.describe(), "auc_replicates": np.round(replicates, REPLICATE_DIGITS).tolist()}
        return out


def score_segmentation(blocks, sequences=None) -> dict:
    """AUC and ROC from an iterable of blocks (:class:`SegmentationScores`).

    A block is ``(dynamic_score, labels)`` or ``(sequence, dynamic_score, labels)``.
    """
    scores = SegmentationScores()
    for block in blocks:
        scores.update(*(block if len(block) == 3 else (None, *block)))
    return scores.result(sequences)
