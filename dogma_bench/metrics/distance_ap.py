"""nuScenes-style detection scores: AP matched by centre distance, and true-positive errors.

Class-agnostic, on the same tables as :func:`~dogma_bench.metrics.ap.average_precision`
(predictions ``sequence, frame, x, y, width, length, yaw, score``; truth the same without
``score``). The method is the nuScenes detection benchmark's (Caesar et al., CVPR 2020), as
its devkit computes it, so that numbers compare with that harness (``docs/scoring-protocol.md``):

- **matching**: predictions in descending score; each takes the still-unmatched truth box of its
  frame with the smallest centre distance (x, y) and is a true positive when that distance is
  below ``distance`` metres (strictly);
- **AP**: precision and the score are interpolated linearly at 101 recall points 0, 0.01, …, 1
  (zero beyond the highest recall reached); AP is the mean over the points above the minimum
  recall 0.1 of ``max(precision - 0.1, 0)``, divided by 0.9 (minimum precision 0.1);
- **true-positive errors** at ``distance`` (2 m by default), each the running mean over the
  matched pairs in score order, interpolated at the same recall points and averaged from recall
  0.1 to the highest recall reached (1.0 when that is below 0.1, as in the devkit):
  ATE the centre distance (m), ASE ``1 - IoU`` of the two boxes after aligning centre and heading
  (``min(w) * min(l) / union``), AOE the heading difference in radians **modulo π** (our boxes are
  symmetric under a half turn; the devkit's class ``barrier`` is scored the same way).

Equal scores keep their table order (stable sort, as everywhere in this package); the devkit
breaks such ties the other way round, so the two agree exactly when scores are distinct.
Why not call the devkit: it loops over Python box objects (~100x slower, see
``benchmarks/README.md``) and its package pins numpy < 2; the test suite checks that both give
the same numbers to 1e-6.
"""

from __future__ import annotations

import numbers

import numba
import numpy as np
import pandas as pd

from dogma_bench.protocol import PROTOCOL

from .box_errors import orientation_error
from .matching import MATCH_PREDICTION_COLUMNS, MATCH_TRUTH_COLUMNS, _frame_keys, _truth_labels, check_scores, check_table

__all__ = [
    "DISTANCES",
    "TP_DISTANCE",
    "match_by_distance",
    "DistanceMatcher",
    "distance_average_precision",
    "true_positive_errors",
    "distance_ap_of_matches",
    "tp_errors_of_matches",
    "distance_scores",
]

# metres (dogma_bench.protocol): the nuScenes thresholds, AP reported at each and their mean, and
# the one the true-positive errors are taken at
DISTANCES = PROTOCOL.distance_thresholds
TP_DISTANCE = PROTOCOL.tp_distance
RECALL_POINTS = 101
MIN_RECALL = 0.1
MIN_PRECISION = 0.1


def check_distance(distance) -> float:
    """``ValueError`` unless ``distance`` is a positive finite number of metres."""
    if isinstance(distance, bool) or not isinstance(distance, numbers.Real) or not np.isfinite(distance) or distance <= 0:
        raise ValueError(f"distance must be a positive number of metres, got {distance!r}")
    return float(distance)


def match_by_distance(predictions: pd.DataFrame, truth: pd.DataFrame, distance: float) -> pd.DataFrame:
    """Greedy matching by centre distance, frame by frame, in descending score.

    Args:
        predictions, truth: box tables as for :func:`~dogma_bench.metrics.matching.match`.
        distance: a match needs a centre distance below this, in metres (> 0).

    Returns:
        A copy of ``predictions`` with ``matched`` (bool), ``truth_index`` (int64 index label
        in ``truth``, -1 if unmatched) and ``distance`` (float64 centre distance to the matched
        truth box in metres, NaN if unmatched).

    Raises:
        ValueError: as :func:`~dogma_bench.metrics.matching.match`, or a bad ``distance``.
    """
    return DistanceMatcher(predictions, truth)(check_distance(distance))


class DistanceMatcher:
    """Validated inputs and the frame grouping, shared by the matchings at several distances:
    ``DistanceMatcher(predictions, truth)(distance)`` is :func:`match_by_distance`."""

    def __init__(self, predictions: pd.DataFrame, truth: pd.DataFrame) -> None:
        self.predictions = predictions
        self.pred = check_table(predictions, "predictions", MATCH_PREDICTION_COLUMNS)
        self.truth = check_table(truth, "truth", MATCH_TRUTH_COLUMNS)
        scores = check_scores(predictions)
        self.truth_labels = _truth_labels(truth)
        pred_key, truth_key = _frame_keys(predictions, truth)
        self.pred_order = np.lexsort((-scores, pred_key))  # stable: equal scores keep input order
        self.truth_order = np.argsort(truth_key, kind="stable")
        sorted_truth_key = truth_key[self.truth_order]
        sorted_pred_key = pred_key[self.pred_order]
        self.lo = np.searchsorted(sorted_truth_key, sorted_pred_key, side="left")
        self.hi = np.searchsorted(sorted_truth_key, sorted_pred_key, side="right")

    def __call__(self, limit: float) -> pd.DataFrame:
        n = len(self.pred)
        truth_pos = np.full(n, -1, dtype=np.int64)
        dist = np.full(n, np.nan)
        if n and len(self.truth):
            _greedy_distance(self.pred, self.truth, self.pred_order, self.truth_order, self.lo, self.hi, limit,
                             truth_pos, dist)
        out = self.predictions.copy()
        hit = truth_pos >= 0
        out["matched"] = hit
        index = np.full(n, -1, dtype=np.int64)
        index[hit] = self.truth_labels[truth_pos[hit]]
        out["truth_index"] = index
        out["distance"] = dist
        return out


@numba.njit(cache=True)
def _greedy_distance(pred, truth, pred_order, truth_order, lo, hi, limit, truth_pos, dist):
    """Each prediction (in ``pred_order``) takes the nearest unmatched truth row of its frame
    (first in table order on equal distance); a match when that distance is below ``limit``."""
    used = np.zeros(truth.shape[0], dtype=np.bool_)
    for k in range(pred_order.shape[0]):
        i = pred_order[k]
        best = -1
        best_sq = np.inf
        for q in range(lo[k], hi[k]):
            j = truth_order[q]
            if used[j]:
                continue
            dx = pred[i, 0] - truth[j, 0]
            dy = pred[i, 1] - truth[j, 1]
            sq = dx * dx + dy * dy  # the square root is monotone: compare squares, take one root
            if sq < best_sq:
                best = j
                best_sq = sq
        if best >= 0:
            d = np.sqrt(best_sq)
            if d < limit:
                used[best] = True
                truth_pos[i] = best
                dist[i] = d


def _curves(matched: pd.DataFrame, n_truth: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Score order, and precision / score interpolated at the 101 recall points."""
    if n_truth == 0:
        raise ValueError("truth has no boxes: recall, and so the distance AP, are undefined")
    scores = matched["score"].to_numpy(dtype=np.float64)
    order = np.argsort(-scores, kind="stable")
    hit = matched["matched"].to_numpy(dtype=bool)[order]
    tp = np.cumsum(hit).astype(np.float64)
    precision = tp / np.arange(1, len(order) + 1, dtype=np.float64)
    recall = tp / float(n_truth)
    points = np.linspace(0.0, 1.0, RECALL_POINTS)
    return (order, np.interp(points, recall, precision, right=0.0), np.interp(points, recall, scores[order], right=0.0))


def _ap_from_precision(precision: np.ndarray) -> float:
    kept = precision[round(100 * MIN_RECALL) + 1:] - MIN_PRECISION
    return float(np.mean(np.maximum(kept, 0.0)) / (1.0 - MIN_PRECISION))


def distance_average_precision(predictions: pd.DataFrame, truth: pd.DataFrame, distance: float) -> float:
    """nuScenes AP with matching by centre distance (see the module text).

    Args:
        predictions, truth: box tables as for :func:`~dogma_bench.metrics.matching.match`.
        distance: the matching threshold in metres (nuScenes: 0.5, 1, 2, 4).

    Returns:
        AP in [0, 1]; 0.0 with no true positive.

    Raises:
        ValueError: there are no truth boxes, ``distance`` is not positive, or an input check fails.
    """
    return distance_ap_of_matches(match_by_distance(predictions, truth, distance), len(truth))


def distance_ap_of_matches(matched: pd.DataFrame, n_truth: int) -> float:
    """The distance AP of a :func:`match_by_distance` result over ``n_truth`` truth boxes (for a
    caller that needs the matches for more than the AP)."""
    if n_truth == 0:
        raise ValueError("truth has no boxes: recall, and so the distance AP, are undefined")
    if not matched["matched"].any():
        return 0.0
    return _ap_from_precision(_curves(matched, n_truth)[1])


def true_positive_errors(predictions: pd.DataFrame, truth: pd.DataFrame, distance: float = TP_DISTANCE) -> dict:
    """nuScenes true-positive errors of the pairs matched at ``distance`` (see the module text).

    Args:
        predictions, truth: box tables as for :func:`~dogma_bench.metrics.matching.match`.
        distance: the matching threshold in metres (nuScenes: 2).

    Returns:
        ``{"ate": m, "ase": 1 - IoU (unitless), "aoe": radians (modulo pi)}``; each 1.0 when no
        recall of at least 0.1 is reached (the devkit's convention).

    Raises:
        ValueError: there are no truth boxes, ``distance`` is not positive, or an input check fails.
    """
    return tp_errors_of_matches(match_by_distance(predictions, truth, distance), truth)


def tp_errors_of_matches(matched: pd.DataFrame, truth: pd.DataFrame) -> dict:
    """The true-positive errors of a :func:`match_by_distance` result against ``truth``."""
    worst = {"ate": 1.0, "ase": 1.0, "aoe": 1.0}
    if len(truth) == 0:
        raise ValueError("truth has no boxes: recall, and so the true-positive errors, are undefined")
    if not matched["matched"].any():
        return worst
    order, _, confidence = _curves(matched, len(truth))
    first = round(100 * MIN_RECALL) + 1
    nonzero = np.nonzero(confidence)[0]
    last = int(nonzero[-1]) if len(nonzero) else 0
    if last < first:
        return worst
    pairs = matched.iloc[order]
    pairs = pairs[pairs["matched"].to_numpy()]
    t = truth.loc[pairs["truth_index"].to_numpy()]
    pw, pl = pairs["width"].to_numpy(np.float64), pairs["length"].to_numpy(np.float64)
    tw, tl = t["width"].to_numpy(np.float64), t["length"].to_numpy(np.float64)
    inter = np.minimum(pw, tw) * np.minimum(pl, tl)
    union = pw * pl + tw * tl - inter
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    errors = {
        "ate": pairs["distance"].to_numpy(np.float64),
        "ase": 1.0 - iou,
        "aoe": np.abs(orientation_error(pairs["yaw"].to_numpy(np.float64), t["yaw"].to_numpy(np.float64))),
    }
    pair_scores = pairs["score"].to_numpy(np.float64)
    out = {}
    for key, values in errors.items():
        running = np.cumsum(values) / np.arange(1, len(values) + 1)
        # the running mean at each recall point's score; np.interp needs ascending abscissae
        at_points = np.interp(confidence[::-1], pair_scores[::-1], running[::-1])[::-1]
        out[key] = float(np.mean(at_points[first:last + 1]))
    return out


def distance_scores(predictions: pd.DataFrame, truth: pd.DataFrame, distances=DISTANCES,
                    tp_distance: float = TP_DISTANCE) -> dict:
    """The nuScenes view of one prediction set: AP at each distance, their mean, and ATE/ASE/AOE.

    Returns:
        ``{"ap": {"0.5": ap, "1": ap, ...}, "map": mean AP, "ate": m, "ase": 1 - IoU, "aoe": rad,
        "aoe_deg": degrees, "distances": [...], "tp_distance": m}``.
    """
    aps = {}
    tp = None
    matcher = DistanceMatcher(predictions, truth)
    for d in distances:
        matched = matcher(check_distance(d))
        aps[f"{d:g}"] = distance_ap_of_matches(matched, len(truth))
        if d == tp_distance:
            tp = tp_errors_of_matches(matched, truth)
    if tp is None:
        tp = true_positive_errors(predictions, truth, tp_distance)
    return {"ap": aps, "map": float(np.mean(list(aps.values()))), **tp, "aoe_deg": float(np.degrees(tp["aoe"])),
            "distances": [float(d) for d in distances], "tp_distance": float(tp_distance)}
