"""Box errors at the operating point: RMSE of width, length, centre and orientation (docs/scoring.md).

Over the matched (prediction, truth) pairs among the predictions with ``score >= threshold``.
Greedy matching takes predictions in descending score, so matching all predictions and then
keeping those above the threshold gives the same pairs as matching only those.
"""

from __future__ import annotations

import numbers

import numpy as np
import pandas as pd

from .ap import curve_from_matched
from .matching import match

__all__ = ["best_f1_threshold", "box_rmse", "operating_point", "orientation_error", "rmse_of_matched"]


def orientation_error(yaw_pred, yaw_true) -> np.ndarray:
    """Heading difference modulo pi (a box is symmetric under a half turn), wrapped to [-pi/2, pi/2); radians."""
    d = np.asarray(yaw_pred, dtype=np.float64) - np.asarray(yaw_true, dtype=np.float64)
    return d - np.pi * np.floor(d / np.pi + 0.5)


def operating_point(predictions: pd.DataFrame, truth: pd.DataFrame, iou_threshold: float = 0.5) -> float:
    """The score threshold that maximises F1 = 2PR / (P + R) on the precision–recall curve.

    Only thresholds that can be applied are candidates: a threshold ``t`` keeps every prediction
    with ``score >= t``, so equal scores are taken all or none (the curve's point after the
    last of them). Equal best F1: the higher threshold (fewer predictions). If no prediction
    matches, F1 is 0 everywhere and the result is the highest score.

    Args:
        predictions, truth: box tables as for :func:`~dogma_bench.metrics.matching.match`.
        iou_threshold: the least IoU, in (0, 1], for a match.

    Returns:
        The threshold, a score in [0, 1].

    Raises:
        ValueError: there are no predictions or no truth boxes, or an input check fails.
    """
    if isinstance(predictions, pd.DataFrame) and len(predictions) == 0:
        raise ValueError("predictions are empty: the operating point is undefined")
    matched = match(predictions, truth, iou_threshold)
    return _best_f1_threshold(matched, len(truth))


def box_rmse(
    predictions: pd.DataFrame,
    truth: pd.DataFrame,
    iou_threshold: float = 0.5,
    score_threshold: float | None = None,
) -> dict:
    """Root-mean-square box errors over the matched pairs at the operating point.

    The operating point keeps predictions with ``score >= score_threshold``; with
    ``score_threshold=None`` it is the threshold that maximises F1 on the precision–recall
    curve (:func:`operating_point`).

    Args:
        predictions, truth: box tables as for :func:`~dogma_bench.metrics.matching.match`.
        iou_threshold: the least IoU, in (0, 1], for a match.
        score_threshold: a score in [0, 1], or None for the best-F1 threshold.

    Returns:
        ``{"width": m, "length": m, "position": m (centre distance), "orientation_deg":
        degrees (heading error modulo 180, wrapped to [-90, 90)), "width_bias", "length_bias":
        mean signed size error, predicted minus true (m), "n": matched pairs,
        "score_threshold": the threshold used}``. With no matched pairs the six errors are
        NaN and ``n`` is 0; with no predictions and ``score_threshold=None`` the threshold
        is NaN too.

    Raises:
        ValueError: a threshold is out of range, ``score_threshold=None`` with no truth boxes
            (the curve is undefined), or an input check of :func:`match` fails.
    """
    if score_threshold is not None and (
        isinstance(score_threshold, bool)
        or not isinstance(score_threshold, numbers.Real)
        or not 0.0 <= float(score_threshold) <= 1.0
    ):
        raise ValueError(f"score_threshold must be a number in [0, 1] or None, got {score_threshold!r}")
    matched = match(predictions, truth, iou_threshold)
    if score_threshold is None:
        threshold = _best_f1_threshold(matched, len(truth)) if len(matched) else float("nan")
    else:
        threshold = float(score_threshold)
    return rmse_of_matched(matched, truth, threshold)


def rmse_of_matched(matched: pd.DataFrame, truth: pd.DataFrame, score_threshold: float) -> dict:
    """:func:`box_rmse` from a table :func:`~dogma_bench.metrics.matching.match` returned
    (``matched``, ``truth_index``, the box columns, ``score``) at the score threshold given."""
    threshold = score_threshold
    pairs = matched[matched["matched"].to_numpy() & (matched["score"].to_numpy(dtype=np.float64) >= threshold)]
    result = {"width": float("nan"), "length": float("nan"), "position": float("nan"),
              "orientation_deg": float("nan"), "width_bias": float("nan"), "length_bias": float("nan"),
              "n": len(pairs), "score_threshold": threshold}
    if len(pairs) == 0:
        return result
    t = truth.loc[pairs["truth_index"].to_numpy()]
    p = {c: pairs[c].to_numpy(dtype=np.float64) for c in ("x", "y", "width", "length", "yaw")}
    q = {c: t[c].to_numpy(dtype=np.float64) for c in ("x", "y", "width", "length", "yaw")}
    result["width"] = _rms(p["width"] - q["width"])
    result["length"] = _rms(p["length"] - q["length"])
    result["position"] = _rms(np.hypot(p["x"] - q["x"], p["y"] - q["y"]))
    result["orientation_deg"] = _rms(np.degrees(orientation_error(p["yaw"], q["yaw"])))
    result["width_bias"] = float(np.mean(p["width"] - q["width"]))
    result["length_bias"] = float(np.mean(p["length"] - q["length"]))
    return result


def best_f1_threshold(matched: pd.DataFrame, n_truth: int) -> float:
    """:func:`operating_point` from a table :func:`~dogma_bench.metrics.matching.match` returned and the truth count."""
    return _best_f1_threshold(matched, n_truth)


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(e))))


def _best_f1_threshold(matched: pd.DataFrame, n_truth: int) -> float:
    precision, recall, thresholds = curve_from_matched(matched, n_truth)
    last_of_tie = np.r_[thresholds[1:] != thresholds[:-1], True]
    p, r, t = precision[last_of_tie], recall[last_of_tie], thresholds[last_of_tie]
    with np.errstate(invalid="ignore", divide="ignore"):
        f1 = np.where(p + r > 0, 2 * p * r / (p + r), 0.0)
    return float(t[int(np.argmax(f1))])
