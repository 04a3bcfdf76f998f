"""ROC and AUC of cell segmentation: "dynamic" against "static" (docs/scoring.md).

Labels per cell: 0 free or unknown (ignored), 1 static, 2 dynamic; the score is the predicted
probability that a cell is dynamic, in [0, 1]. Only cells labelled 1 or 2 (and inside ``mask``
where one is given) count.

Two modes:

- exact (``bins=None``): every distinct score is a threshold; ties count one half, as in
  ``sklearn.metrics.roc_auc_score`` (the Mann–Whitney U statistic, summed in integers).
- binned (``bins=K``): scores fall into K equal-width bins on [0, 1] (bin ``k`` holds
  ``k / K <= s < (k + 1) / K`` with the edges as float64, the last bin also 1.0); cells in one
  bin count as tied, and each point of the binned ROC curve is exactly the exact curve's point
  at that bin's lower edge.
  Memory is two int64 counts per bin whatever the data size, so :class:`StreamingAUC` can
  take a data set frame by frame. The error against the exact value is at most half the
  fraction of (dynamic, static) pairs that share a bin.
"""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["segmentation_auc", "roc_curve", "StreamingAUC", "STATIC", "DYNAMIC"]

STATIC = 1
DYNAMIC = 2


class StreamingAUC:
    """Binned ROC/AUC accumulated over many calls (e.g. one per frame), in constant memory.

    Args:
        bins: the number K of equal-width score bins on [0, 1] (memory: ``2 * K`` int64).
    """

    def __init__(self, bins: int = 10000) -> None:
        self.bins = _check_bins(bins)
        self.dynamic = np.zeros(self.bins, dtype=np.int64)  # dynamic cells per score bin
        self.static = np.zeros(self.bins, dtype=np.int64)  # static cells per score bin
        # bin edges as the doubles k / K (the thresholds roc_curve reports); the last is open
        self._edges = np.append(np.arange(self.bins, dtype=np.float64) / self.bins, np.inf)

    def update(self, dynamic_score, labels, mask=None) -> StreamingAUC:
        """Add the cells of one batch (any shape; ``labels`` and ``mask`` the same shape as the scores).

        Returns ``self``, so that ``StreamingAUC().update(s, l).compute()`` reads as one line.
        """
        scores, is_dynamic = _select(dynamic_score, labels, mask)
        index = self._bin(scores)
        self.dynamic += np.bincount(index[is_dynamic], minlength=self.bins)
        self.static += np.bincount(index[~is_dynamic], minlength=self.bins)
        return self

    def _bin(self, scores: np.ndarray) -> np.ndarray:
        """Bin ``k`` with ``edges[k] <= s < edges[k + 1]`` exactly: ``floor(s * K)`` can be one
        off where ``s * K`` rounds (0.29 * 100 = 28.999...), so it is corrected against the edges."""
        index = np.minimum((scores * self.bins).astype(np.int64), self.bins - 1)
        index -= self._edges[index] > scores
        index += self._edges[index + 1] <= scores
        return index

    def reset(self) -> None:
        """Forget every cell seen so far."""
        self.dynamic[:] = 0
        self.static[:] = 0

    @property
    def nbytes(self) -> int:
        """Bytes held by the counts."""
        return int(self.dynamic.nbytes + self.static.nbytes)

    def compute(self) -> float:
        """AUC of the cells seen so far; ``ValueError`` if they hold only one class."""
        return _auc_from_counts(self.dynamic, self.static)

    def roc_curve(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(fpr, tpr, thresholds)`` at the lower edge of every non-empty bin, descending
        thresholds, starting at ``(0, 0)`` with threshold ``inf`` (as sklearn's)."""
        keep = (self.dynamic + self.static) > 0
        return _roc_from_counts(self.dynamic[keep], self.static[keep], self._edges[:-1][keep])


def segmentation_auc(dynamic_score, labels, mask=None, bins: int | None = None) -> float:
    """ROC AUC of dynamic (label 2) against static (label 1) cells.

    Args:
        dynamic_score: predicted probability of "dynamic" per cell, in [0, 1], any shape.
        labels: per cell 0 (free/unknown, ignored), 1 (static) or 2 (dynamic), same shape.
        mask: optional bool array, same shape: only cells where it is True count.
        bins: ``None`` for the exact AUC (equals ``sklearn.metrics.roc_auc_score``), or the
            number of equal-width score bins for the binned one (see :class:`StreamingAUC`).

    Returns:
        AUC in [0, 1].

    Raises:
        ValueError: shapes differ, a score is NaN/inf or outside [0, 1], a label is not 0, 1
            or 2, the mask is not bool, ``bins`` is not a positive integer, or the counted cells
            hold only one class (AUC undefined).
    """
    if bins is not None:
        return StreamingAUC(bins).update(dynamic_score, labels, mask).compute()
    scores, is_dynamic = _select(dynamic_score, labels, mask)
    _, dynamic, static = _exact_counts(scores, is_dynamic)
    return _auc_from_counts(dynamic, static)


def roc_curve(dynamic_score, labels, mask=None, bins: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ROC curve of dynamic (label 2) against static (label 1) cells.

    Args: as for :func:`segmentation_auc`.

    Returns:
        ``(fpr, tpr, thresholds)`` float64 arrays: point ``k`` counts the cells with score
        ``>= thresholds[k]`` as dynamic. Thresholds descend; the first point is ``(0, 0)`` at
        ``inf``. Exact mode: one point per distinct score, the same points as
        ``sklearn.metrics.roc_curve(..., drop_intermediate=False)``; binned mode: one per
        non-empty bin, at its lower edge.

    Raises:
        ValueError: as for :func:`segmentation_auc`.
    """
    if bins is not None:
        return StreamingAUC(bins).update(dynamic_score, labels, mask).roc_curve()
    scores, is_dynamic = _select(dynamic_score, labels, mask)
    values, dynamic, static = _exact_counts(scores, is_dynamic)
    return _roc_from_counts(dynamic, static, values)


def _check_bins(bins) -> int:
    if isinstance(bins, bool) or not isinstance(bins, numbers.Integral) or bins < 1:
        raise ValueError(f"bins must be a positive integer (or None for the exact AUC), got {bins!r}")
    return int(bins)


def _select(dynamic_score, labels, mask) -> tuple[np.ndarray, np.ndarray]:
    """Validate; the float64 scores of the counted cells and whether each is dynamic."""
    scores = np.asarray(dynamic_score)
    labels = np.asarray(labels)
    if scores.shape != labels.shape:
        raise ValueError(f"dynamic_score and labels must have the same shape, got {scores.shape} and {labels.shape}")
    if not (np.issubdtype(scores.dtype, np.floating) or np.issubdtype(scores.dtype, np.integer)):
        raise ValueError(f"dynamic_score must be numeric, got dtype {scores.dtype}")
    if not (np.issubdtype(labels.dtype, np.integer) or np.issubdtype(labels.dtype, np.floating)):
        raise ValueError(f"labels must be integers 0, 1 or 2, got dtype {labels.dtype}")
    finite = np.isfinite(scores)
    if not finite.all():
        raise ValueError(f"dynamic_score has {int((~finite).sum())} NaN or inf values")
    outside = (scores < 0) | (scores > 1)
    if outside.any():
        raise ValueError(f"dynamic_score has {int(outside.sum())} values outside [0, 1] (it is a probability)")
    static = labels == STATIC
    dynamic = labels == DYNAMIC
    counted = static | dynamic
    bad = ~(counted | (labels == 0))
    if bad.any():
        raise ValueError(f"labels has {int(bad.sum())} values other than 0 (free/unknown), 1 (static), 2 (dynamic)")
    if mask is not None:
        mask = np.asarray(mask)
        if mask.dtype != np.bool_:
            raise ValueError(f"mask must be a bool array, got dtype {mask.dtype}")
        if mask.shape != scores.shape:
            raise ValueError(f"mask must have the shape of dynamic_score {scores.shape}, got {mask.shape}")
        counted &= mask
    return scores[counted].astype(np.float64, copy=False), dynamic[counted]


def _exact_counts(scores: np.ndarray, is_dynamic: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct scores (ascending) and the dynamic and static cells at each."""
    values, inverse = np.unique(scores, return_inverse=True)
    dynamic = np.bincount(inverse[is_dynamic], minlength=len(values))
    static = np.bincount(inverse[~is_dynamic], minlength=len(values))
    return values, dynamic.astype(np.int64), static.astype(np.int64)


def _check_both_classes(n_dynamic: int, n_static: int) -> None:
    if n_dynamic == 0 or n_static == 0:
        present = "dynamic" if n_dynamic else "static" if n_static else "no"
        raise ValueError(
            f"AUC is undefined: only {present} cells are counted ({n_dynamic} dynamic, {n_static} static); "
            "both classes must be present"
        )


def _auc_from_counts(dynamic: np.ndarray, static: np.ndarray) -> float:
    """AUC from per-score-level counts in ascending score order; ties count one half.

    ``2 * U = sum_k dynamic_k * (2 * static_below_k + static_k)``, summed in exact integers
    (int64 while it cannot overflow, Python integers beyond), one rounding at the division.
    """
    n_dynamic = int(dynamic.sum())
    n_static = int(static.sum())
    _check_both_classes(n_dynamic, n_static)
    static_below = np.cumsum(static) - static
    if 2 * n_dynamic * n_static < 2**62:
        twice_u = int(np.sum(dynamic * (2 * static_below + static)))
    else:
        twice_u = sum(int(d) * (2 * int(b) + int(s)) for d, b, s in zip(dynamic, static_below, static) if d)
    return twice_u / (2 * n_dynamic * n_static)  # Python int division: correctly rounded


def _roc_from_counts(
    dynamic: np.ndarray, static: np.ndarray, values: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ROC points from counts in ascending threshold order."""
    n_dynamic = int(dynamic.sum())
    n_static = int(static.sum())
    _check_both_classes(n_dynamic, n_static)
    tps = np.concatenate([[0], np.cumsum(dynamic[::-1])])
    fps = np.concatenate([[0], np.cumsum(static[::-1])])
    thresholds = np.concatenate([[np.inf], values[::-1].astype(np.float64)])
    return fps / n_static, tps / n_dynamic, thresholds
