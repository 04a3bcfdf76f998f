"""Greedy per-frame matching of predicted boxes to truth boxes by rotated IoU (docs/scoring.md).

In each ``(sequence, frame)``, predictions are taken in descending ``score`` (a stable sort:
equal scores keep their input order); each takes the still-unmatched truth box of highest IoU
at or above the threshold (equal IoUs: the truth box that comes first in ``truth``). All frames
are matched in one compiled pass, IoUs computed pair by pair as needed (the same arithmetic as
:func:`~dogma_bench.metrics.iou.rotated_iou`, so the ``iou`` column equals it bit for bit).
"""

from __future__ import annotations

import numbers

import numba
import numpy as np
import pandas as pd

from .iou import _BUFFER, BOX_COLUMNS, circles_apart, clipped_iou, prepare_boxes, validate_boxes

__all__ = ["match", "MATCH_PREDICTION_COLUMNS", "MATCH_TRUTH_COLUMNS"]

MATCH_TRUTH_COLUMNS = ("sequence", "frame", *BOX_COLUMNS)
MATCH_PREDICTION_COLUMNS = (*MATCH_TRUTH_COLUMNS, "score")


def match(predictions: pd.DataFrame, truth: pd.DataFrame, iou_threshold: float = 0.5) -> pd.DataFrame:
    """Match predictions to truth boxes, frame by frame, greedily in descending score.

    Args:
        predictions: one row per predicted box: ``sequence`` (str), ``frame`` (int), ``x, y``
            (m), ``width, length`` (m), ``yaw`` (rad), ``score`` in [0, 1].
        truth: one row per truth box: ``sequence``, ``frame``, ``x, y, width, length, yaw``;
            other columns (``cls``, ``track_id``, ``visibility``, ...) are ignored here and
            can be joined back through ``truth_index``. Its index must be unique non-negative
            integers (the default ``RangeIndex`` is).
        iou_threshold: the least IoU, in (0, 1], for a match.

    Returns:
        A copy of ``predictions`` (same index, same row order) with three columns added (or
        overwritten): ``matched`` (bool), ``truth_index`` (int64: the index label in ``truth``
        of the matched row, -1 if unmatched) and ``iou`` (float64: IoU with the matched truth
        box, 0.0 if unmatched).

    Raises:
        ValueError: a table is not a DataFrame or lacks a column (named), a box value is
            NaN/inf or a size negative, a score lies outside [0, 1], ``frame`` is not integral,
            the truth index is not unique non-negative integers, or the threshold is outside (0, 1].
    """
    check_iou_threshold(iou_threshold)
    pred_boxes = check_table(predictions, "predictions", MATCH_PREDICTION_COLUMNS)
    truth_boxes = check_table(truth, "truth", MATCH_TRUTH_COLUMNS)
    scores = check_scores(predictions)
    truth_labels = _truth_labels(truth)
    pred_key, truth_key = _frame_keys(predictions, truth)

    n = len(predictions)
    truth_pos = np.full(n, -1, dtype=np.int64)
    ious = np.zeros(n, dtype=np.float64)
    if n and len(truth):
        pred_order = np.lexsort((-scores, pred_key))  # lexsort is stable: equal scores keep input order
        truth_order = np.argsort(truth_key, kind="stable")
        sorted_truth_key = truth_key[truth_order]
        sorted_pred_key = pred_key[pred_order]
        lo = np.searchsorted(sorted_truth_key, sorted_pred_key, side="left")
        hi = np.searchsorted(sorted_truth_key, sorted_pred_key, side="right")
        _greedy(
            prepare_boxes(pred_boxes), prepare_boxes(truth_boxes),
            pred_order, truth_order, lo, hi, float(iou_threshold), truth_pos, ious,
        )

    out = predictions.copy()
    hit = truth_pos >= 0
    out["matched"] = hit
    truth_index = np.full(n, -1, dtype=np.int64)
    truth_index[hit] = truth_labels[truth_pos[hit]]
    out["truth_index"] = truth_index
    out["iou"] = ious
    return out


@numba.njit(cache=True)
def _greedy(pred, truth, pred_order, truth_order, lo, hi, threshold, truth_pos, ious):
    """Greedy assignment of prepared boxes; predictions in ``pred_order`` (grouped by frame,
    descending score), each against the truth rows ``truth_order[lo[k]:hi[k]]`` of its frame
    (in table order)."""
    used = np.zeros(truth.shape[0], dtype=np.bool_)
    buf = np.empty((4, _BUFFER))
    for k in range(pred_order.shape[0]):
        i = pred_order[k]
        best = -1
        best_iou = -1.0
        for q in range(lo[k], hi[k]):
            j = truth_order[q]
            if used[j]:
                continue
            if circles_apart(pred[i, 0], pred[i, 1], pred[i, 7], truth[j, 0], truth[j, 1], truth[j, 7]):
                continue
            v = clipped_iou(pred, i, truth, j, buf)
            if v >= threshold and v > best_iou:  # strict: on equal IoU the earlier truth row stays
                best = j
                best_iou = v
        if best >= 0:
            used[best] = True
            truth_pos[i] = best
            ious[i] = best_iou


def check_iou_threshold(iou_threshold) -> None:
    """``ValueError`` unless ``iou_threshold`` is a real number in (0, 1]."""
    if isinstance(iou_threshold, bool) or not isinstance(iou_threshold, numbers.Real):
        raise ValueError(f"iou_threshold must be a number in (0, 1], got {iou_threshold!r}")
    if not 0.0 < float(iou_threshold) <= 1.0:
        raise ValueError(f"iou_threshold must be in (0, 1], got {iou_threshold!r}")


def check_table(table, name: str, required) -> np.ndarray:
    """Check a box table's type and columns; return its boxes as ``[N, 5]`` float64."""
    if not isinstance(table, pd.DataFrame):
        raise ValueError(f"{name} must be a pandas DataFrame, got {type(table).__name__}")
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise ValueError(f"{name} is missing column(s) {', '.join(missing)} (required: {', '.join(required)})")
    for column in BOX_COLUMNS:
        if not pd.api.types.is_numeric_dtype(table[column]) or pd.api.types.is_bool_dtype(table[column]):
            raise ValueError(f"{name} column {column!r} must be numeric, got dtype {table[column].dtype}")
    if table["sequence"].isna().any():
        raise ValueError(f"{name} has {int(table['sequence'].isna().sum())} rows with a missing sequence")
    _frames(table, name)
    return validate_boxes(table[list(BOX_COLUMNS)].to_numpy(dtype=np.float64), name)


def check_scores(predictions: pd.DataFrame) -> np.ndarray:
    """The ``score`` column as float64, or ``ValueError`` if it is not numeric in [0, 1]."""
    column = predictions["score"]
    if not pd.api.types.is_numeric_dtype(column) or pd.api.types.is_bool_dtype(column):
        raise ValueError(f"predictions column 'score' must be numeric, got dtype {column.dtype}")
    scores = column.to_numpy(dtype=np.float64)
    bad = ~((scores >= 0.0) & (scores <= 1.0))  # NaN fails both comparisons
    if bad.any():
        raise ValueError(f"predictions have {int(bad.sum())} scores outside [0, 1] (or NaN); scores must be in [0, 1]")
    return scores


def _frames(table: pd.DataFrame, name: str) -> np.ndarray:
    column = table["frame"]
    if pd.api.types.is_integer_dtype(column):
        return column.to_numpy(dtype=np.int64)
    if pd.api.types.is_float_dtype(column):
        values = column.to_numpy(dtype=np.float64)
        bad = ~np.isfinite(values) | (values != np.round(values))
        if not bad.any():
            return values.astype(np.int64)
        raise ValueError(f"{name} column 'frame' must hold integers; {int(bad.sum())} values are not")
    raise ValueError(f"{name} column 'frame' must hold integers, got dtype {column.dtype}")


def _truth_labels(truth: pd.DataFrame) -> np.ndarray:
    index = truth.index
    if len(index) == 0:
        return np.zeros(0, dtype=np.int64)
    if not pd.api.types.is_integer_dtype(index.dtype):
        raise ValueError(f"truth must have an integer index (truth_index reports its labels), got dtype {index.dtype}; "
                         "call truth.reset_index(drop=True)")
    labels = index.to_numpy(dtype=np.int64)
    if not index.is_unique:
        raise ValueError("truth index has duplicate labels; call truth.reset_index(drop=True)")
    if labels.min() < 0:
        raise ValueError("truth index has negative labels (-1 marks an unmatched prediction); "
                         "call truth.reset_index(drop=True)")
    return labels


def _frame_keys(predictions: pd.DataFrame, truth: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """One int64 key per row, equal exactly when two rows share ``(sequence, frame)``."""
    n = len(predictions)
    sequences = pd.concat([predictions["sequence"], truth["sequence"]], ignore_index=True).astype(str)
    seq_code, _ = pd.factorize(sequences)
    frames = np.concatenate([_frames(predictions, "predictions"), _frames(truth, "truth")])
    frame_code, frame_values = pd.factorize(frames)
    key = seq_code.astype(np.int64) * max(len(frame_values), 1) + frame_code
    return key[:n], key[n:]
