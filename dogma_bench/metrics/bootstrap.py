"""Bootstrap confidence intervals over test sequences: AP, AUC and the box RMSEs.

The unit resampled is the **sequence**: frames of one sequence share their scene, objects and
filter state, so resampling frames or boxes would treat correlated errors as independent and
give intervals far too narrow. One resample draws ``S`` sequences from the ``S`` of the split
with replacement (``numpy.random.default_rng(seed)``, so the same seed gives the same draws on
every machine); a sequence drawn ``k`` times counts ``k`` times. The interval is the expanded
percentile interval of the replicates (:func:`percentile_interval`), 95 % by default. Method,
reasons and the coverage we measured: ``docs/scoring-protocol.md``.

Every statistic is recomputed per resample from per-sequence sufficient statistics, never by
copying tables, so 1 000 resamples cost well under a second:

- **AP** (:func:`bootstrap_ap`): the matches are those of the whole split (matching is per
  frame, so resampling sequences does not change it). With sequence weights ``w``, every
  prediction counts ``w`` times; the precision–recall curve of the resampled set has its steps at
  the true positives, and the monotone envelope there is the largest precision at that or a
  later true positive, so one pass over the predictions in score order per resample gives it
  (compiled). With all weights 1 it is :func:`~dogma_bench.metrics.ap.average_precision`.
- **AUC** (:func:`bootstrap_auc`): from each sequence's binned dynamic / static cell counts
  (:class:`~dogma_bench.metrics.auc.StreamingAUC`); the U statistic of a resample is a quadratic
  form of its sequence weights in an ``[S, S]`` matrix of pair counts computed once.
- **RMSE** (:func:`bootstrap_rmse`): from each sequence's sum of squared errors and pair count;
  the operating point (score threshold) stays the one chosen on the whole split.

A paired bootstrap (:func:`paired_difference`) compares two prediction sets on the *same*
resamples (same seed, same sequences): the interval of the difference and the share of
resamples in which one is better.
"""

from __future__ import annotations

import functools
import numbers

import numba
import numpy as np

from dogma_bench.protocol import PROTOCOL

__all__ = [
    "RESAMPLES",
    "SEED",
    "LEVEL",
    "resample_weights",
    "percentile_interval",
    "bootstrap_ap",
    "bootstrap_auc",
    "bootstrap_rmse",
    "paired_difference",
]

# the protocol's defaults (dogma_bench.protocol): one definition of each
RESAMPLES = PROTOCOL.bootstrap_resamples
SEED = PROTOCOL.bootstrap_seed
LEVEL = PROTOCOL.bootstrap_level


def resample_weights(n_sequences: int, resamples: int = RESAMPLES, seed: int = SEED) -> np.ndarray:
    """How often each sequence is drawn in each resample.

    Args:
        n_sequences: ``S``, the number of sequences of the split (>= 1).
        resamples: ``B`` (>= 1).
        seed: the generator's seed.

    Returns:
        ``[B, S]`` int64; every row sums to ``S``. The same arguments give the same array.
    """
    for name, value, least in (("n_sequences", n_sequences, 1), ("resamples", resamples, 1)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < least:
            raise ValueError(f"{name} must be an integer of at least {least}, got {value!r}")
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n_sequences, size=(resamples, n_sequences))
    weights = np.zeros((resamples, n_sequences), dtype=np.int64)
    np.add.at(weights, (np.repeat(np.arange(resamples), n_sequences), draws.ravel()), 1)
    return weights


def percentile_interval(replicates, level: float = LEVEL, units: int | None = None) -> list[float] | None:
    """``[low, high]`` from bootstrap replicates.

    With ``units=None``: the plain percentile interval, the ``(1 - level) / 2`` and
    ``(1 + level) / 2`` quantiles. With ``units=S`` (the number of resampled units, here
    sequences): the *expanded* percentile interval (Hesterberg, "What teachers should know about
    the bootstrap", 2015), the quantiles at ``Phi(-/+ sqrt(S / (S - 1)) * t_{S-1, (1 + level) / 2})``:
    the plain interval is too narrow for few units (it covered 90 % instead of 95 % at 10
    sequences in our coverage test, 95.5 % expanded; ``docs/scoring-protocol.md``).

    Replicates that are not finite (a resample where the statistic is undefined, e.g. no truth
    box) are left out; ``None`` when none is finite.
    """
    if isinstance(level, bool) or not isinstance(level, numbers.Real) or not 0.0 < level < 1.0:
        raise ValueError(f"level must be a number in (0, 1), got {level!r}")
    tail = (1.0 - level) / 2.0
    if units is not None:
        if isinstance(units, bool) or not isinstance(units, numbers.Integral) or units < 2:
            raise ValueError(f"units must be an integer of at least 2 (or None), got {units!r}")
        tail = _expanded_tail(tail, int(units))
    values = np.asarray(replicates, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None
    low, high = np.quantile(values, [tail, 1.0 - tail])
    return [float(low), float(high)]


@functools.lru_cache(maxsize=64)
def _expanded_tail(tail: float, units: int) -> float:
    """``Phi(-sqrt(S / (S - 1)) * t_{S-1}^{-1}(1 - tail))``: the expanded interval's lower quantile.
    scipy.special's ``ndtr`` and ``stdtrit`` are what ``scipy.stats.norm.cdf`` and ``t.ppf`` call
    (the same doubles), without importing scipy.stats (a third of a second)."""
    from scipy import special

    return float(special.ndtr(-np.sqrt(units / (units - 1.0)) * special.stdtrit(units - 1, 1.0 - tail)))


def _check_weights(weights, n_sequences: int) -> np.ndarray:
    w = np.asarray(weights)
    if w.ndim != 2 or w.shape[1] != n_sequences:
        raise ValueError(f"weights must be [resamples, {n_sequences}], got shape {w.shape}")
    if not np.issubdtype(w.dtype, np.integer) and not np.issubdtype(w.dtype, np.floating):
        raise ValueError(f"weights must be numeric, got dtype {w.dtype}")
    if (w < 0).any():
        raise ValueError("weights must be non-negative counts")
    return w.astype(np.float64)


def bootstrap_ap(scores, matched, sequence, truth_per_sequence, weights) -> np.ndarray:
    """AP ("all points", monotone envelope) of every resample.

    Args:
        scores: ``[N]`` prediction scores.
        matched: ``[N]`` bool, the prediction is a true positive (matching of the whole split).
        sequence: ``[N]`` int, each prediction's sequence as an index in ``0..S-1``.
        truth_per_sequence: ``[S]`` truth boxes per sequence.
        weights: ``[B, S]`` from :func:`resample_weights`.

    Returns:
        ``[B]`` float64; NaN where a resample holds no truth box.
    """
    scores = np.asarray(scores, dtype=np.float64)
    matched = np.asarray(matched, dtype=bool)
    sequence = np.asarray(sequence, dtype=np.int64)
    n_truth = np.asarray(truth_per_sequence, dtype=np.float64)
    S = len(n_truth)
    w = _check_weights(weights, S)
    if not (len(scores) == len(matched) == len(sequence)):
        raise ValueError(f"scores, matched and sequence must have one length, got {len(scores)}, {len(matched)}, {len(sequence)}")
    if len(sequence) and (sequence.min() < 0 or sequence.max() >= S):
        raise ValueError(f"sequence indices must lie in 0..{S - 1}")
    truth_total = w @ n_truth
    order = np.argsort(-scores, kind="stable")
    return _ap_resamples(sequence[order], matched[order], np.ascontiguousarray(w.T), truth_total)


@numba.njit(cache=True)
def _ap_resamples(seq, hit, weights_by_sequence, truth_total):
    """AP of every resample: passes over the predictions in score order, a block of resamples at a time.

    ``weights_by_sequence``: ``[S, B]`` (the weights transposed), so that a prediction adds its
    sequence's row, contiguous over the resamples, to the block's running counts; a block's
    precisions at the true positives (``[hits, block]``) stay in the CPU's cache for the backward
    pass. The counts are sums of whole numbers (exact in float64), the precisions their quotients,
    and each resample's envelope is summed from the highest recall down: every resample's AP is the
    value a pass per resample gives, bit for bit. Hand-written in numba: the per-resample cumulative
    counts at the true positives could be one matrix product ``weights @ counts``, but at 1 000
    resamples x thousands of true positives that is several times slower than this loop (and at the
    mercy of BLAS threads on a busy machine).
    """
    n_resamples = weights_by_sequence.shape[1]
    n_hits = 0
    for i in range(hit.shape[0]):
        n_hits += hit[i]
    hit_sequence = np.empty(n_hits, np.int64)
    k = 0
    for i in range(seq.shape[0]):
        if hit[i]:
            hit_sequence[k] = seq[i]
            k += 1
    block = 32
    precision = np.empty((n_hits, block))
    seen = np.empty(block)
    found = np.empty(block)
    best = np.empty(block)
    total = np.empty(block)
    out = np.empty(n_resamples)
    for b0 in range(0, n_resamples, block):
        width = min(block, n_resamples - b0)
        seen[:] = 0.0
        found[:] = 0.0
        k = 0
        for i in range(seq.shape[0]):
            w = weights_by_sequence[seq[i], b0:b0 + width]
            for b in range(width):
                seen[b] += w[b]
            if hit[i]:
                for b in range(width):
                    found[b] += w[b]
                    # a prediction of an undrawn sequence (w = 0) repeats the precision of the last
                    # drawn one, a point of the resampled curve: the envelope is unchanged
                    precision[k, b] = found[b] / seen[b] if seen[b] > 0.0 else 0.0
                k += 1
        best[:] = 0.0
        total[:] = 0.0
        for j in range(n_hits - 1, -1, -1):  # the monotone envelope, from the highest recall down
            w = weights_by_sequence[hit_sequence[j], b0:b0 + width]
            for b in range(width):
                if precision[j, b] > best[b]:
                    best[b] = precision[j, b]
                total[b] += w[b] * best[b]
        for b in range(width):
            out[b0 + b] = total[b] / truth_total[b0 + b] if truth_total[b0 + b] > 0.0 else np.nan
    return out


def bootstrap_auc(dynamic_counts, static_counts, weights) -> np.ndarray:
    """Segmentation AUC of every resample from per-sequence binned counts.

    Args:
        dynamic_counts, static_counts: ``[S, K]`` cells per sequence and score bin (ascending
            scores), e.g. :attr:`StreamingAUC.dynamic` / ``.static`` of one accumulator per sequence.
        weights: ``[B, S]``.

    Returns:
        ``[B]`` float64 (ties within a bin count one half); NaN where a resample has only one class.
    """
    dyn = np.asarray(dynamic_counts, dtype=np.float64)
    sta = np.asarray(static_counts, dtype=np.float64)
    if dyn.shape != sta.shape or dyn.ndim != 2:
        raise ValueError(f"dynamic_counts and static_counts must both be [S, K], got {dyn.shape} and {sta.shape}")
    w = _check_weights(weights, dyn.shape[0])
    # twice the Mann-Whitney U of a resample with sequence weights w is a quadratic form in w:
    # sum_k d_k (2 s_below_k + s_k) with d = w @ dyn, s = w @ sta, so 2U = w^T (2 M + N) w with
    # the [S, S] pair counts M = dyn @ cumsum_below(sta)^T and N = dyn @ sta^T, computed once
    below = np.cumsum(sta, axis=1) - sta
    pairs = 2.0 * (dyn @ below.T) + dyn @ sta.T
    twice_u = np.einsum("ba,ac,bc->b", w, pairs, w)
    n_d, n_s = w @ dyn.sum(axis=1), w @ sta.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((n_d > 0) & (n_s > 0), twice_u / (2.0 * n_d * n_s), np.nan)


def bootstrap_rmse(squared_error_sum, pairs, weights) -> np.ndarray:
    """Root-mean-square error of every resample from per-sequence sums.

    Args:
        squared_error_sum: ``[S]`` sum of squared errors of each sequence's matched pairs.
        pairs: ``[S]`` matched pairs per sequence.
        weights: ``[B, S]``.

    Returns:
        ``[B]`` float64; NaN where a resample has no pair.
    """
    sse = np.asarray(squared_error_sum, dtype=np.float64)
    n = np.asarray(pairs, dtype=np.float64)
    if sse.shape != n.shape or sse.ndim != 1:
        raise ValueError(f"squared_error_sum and pairs must both be [S], got {sse.shape} and {n.shape}")
    w = _check_weights(weights, len(sse))
    total = w @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, np.sqrt((w @ sse) / np.where(total > 0, total, 1.0)), np.nan)


def paired_difference(replicates_a, replicates_b, level: float = LEVEL, higher_is_better: bool = True,
                      units: int | None = None) -> dict:
    """Paired bootstrap of ``b - a`` from replicates on the same resamples.

    Returns:
        ``{"difference": mean of b - a over the resamples, "interval": [low, high] of b - a,
        "probability_b_better": share of resamples where b is better (ties count one half),
        "resamples": the finite pairs used}``.
    """
    a = np.asarray(replicates_a, dtype=np.float64)
    b = np.asarray(replicates_b, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"the two replicate arrays must be 1-D of one length (the same resamples), got {a.shape} and {b.shape}")
    keep = np.isfinite(a) & np.isfinite(b)
    diff = b[keep] - a[keep]
    if diff.size == 0:
        return {"difference": None, "interval": None, "probability_b_better": None, "resamples": 0}
    better = diff > 0 if higher_is_better else diff < 0
    prob = (np.count_nonzero(better) + 0.5 * np.count_nonzero(diff == 0)) / diff.size
    return {"difference": float(diff.mean()), "interval": percentile_interval(diff, level, units),
            "probability_b_better": float(prob), "resamples": int(diff.size)}
