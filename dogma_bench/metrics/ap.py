"""Precision–recall curve and average precision of box detection (docs/scoring.md).

The curve has one point per prediction, in global descending score order (a stable sort: equal
scores keep their order in the table), cumulative over all frames; a prediction is a true
positive when :func:`~dogma_bench.metrics.matching.match` matched it. Average precision is the
area under that curve with the monotone precision envelope (each precision replaced by the
largest precision at equal or higher recall), summed over every recall step: PASCAL VOC 2010+
"all points", no 11-point sampling.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .matching import match

__all__ = ["precision_recall_curve", "average_precision"]


def precision_recall_curve(
    predictions: pd.DataFrame, truth: pd.DataFrame, iou_threshold: float = 0.5
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Precision and recall after each prediction, in descending score.

    Args:
        predictions, truth: box tables as for :func:`~dogma_bench.metrics.matching.match`.
        iou_threshold: the least IoU, in (0, 1], for a match.

    Returns:
        ``(precision, recall, thresholds)``, float64 arrays of length ``len(predictions)``:
        entry ``k`` covers the ``k + 1`` highest-scored predictions, ``precision[k] = TP / (k + 1)``,
        ``recall[k] = TP / len(truth)``, ``thresholds[k]`` that prediction's score
        (non-increasing). Empty arrays when there are no predictions.

    Raises:
        ValueError: there are no truth boxes (recall is undefined), or any input check of
            :func:`match` fails.
    """
    matched = match(predictions, truth, iou_threshold)
    return curve_from_matched(matched, len(truth))


def average_precision(predictions: pd.DataFrame, truth: pd.DataFrame, iou_threshold: float = 0.5) -> float:
    """Area under the precision–recall curve with the monotone envelope ("all points").

    Args:
        predictions, truth: box tables as for :func:`~dogma_bench.metrics.matching.match`.
        iou_threshold: the least IoU, in (0, 1], for a match.

    Returns:
        AP in [0, 1]; 0.0 when there are no predictions.

    Raises:
        ValueError: there are no truth boxes, or any input check of :func:`match` fails.
    """
    precision, recall, _ = precision_recall_curve(predictions, truth, iou_threshold)
    return ap_from_curve(precision, recall)


def curve_from_matched(matched: pd.DataFrame, n_truth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The curve from a table that :func:`match` returned (``score`` and ``matched`` columns)."""
    if n_truth == 0:
        raise ValueError("truth has no boxes: recall, and so the precision-recall curve and AP, are undefined")
    scores = matched["score"].to_numpy(dtype=np.float64)
    order = np.argsort(-scores, kind="stable")
    tp = np.cumsum(matched["matched"].to_numpy(dtype=bool)[order], dtype=np.int64)
    precision = tp / np.arange(1, len(order) + 1, dtype=np.float64)
    recall = tp / float(n_truth)
    return precision, recall, scores[order]


def ap_from_curve(precision: np.ndarray, recall: np.ndarray) -> float:
    """Sum over recall steps of the step times the precision envelope there."""
    if len(precision) == 0:
        return 0.0
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    steps = np.diff(recall, prepend=0.0)
    return float(np.sum(steps * envelope))
