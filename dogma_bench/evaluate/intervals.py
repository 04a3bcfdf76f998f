"""Confidence intervals of a prediction set's headline scores: a bootstrap over the split's sequences.

The statistics and the interval are :mod:`dogma_bench.metrics.bootstrap`'s (method:
``docs/scoring-protocol.md``); this module feeds them the per-sequence parts of one scoring
run and names the results as in ``metrics.json``: ``<metric>_interval`` beside each value.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dogma_bench.metrics.bootstrap import (
    LEVEL,
    RESAMPLES,
    SEED,
    bootstrap_ap,
    bootstrap_auc,
    bootstrap_rmse,
    percentile_interval,
    resample_weights,
)
from dogma_bench.metrics.box_errors import orientation_error

__all__ = ["Resamples", "ap_replicates", "rmse_intervals", "auc_replicates", "share_replicates", "survival_replicates",
           "REPLICATE_DIGITS"]

REPLICATE_DIGITS = 6  # replicates kept in metrics.json (for paired comparisons) are rounded to this


class Resamples:
    """The seeded resamples of a split's sequences (the same for every prediction set of the split).

    Args:
        sequences: the split's sequence ids (their order fixes the draws; sorted here).
    """

    def __init__(self, sequences, resamples: int = RESAMPLES, seed: int = SEED, level: float = LEVEL) -> None:
        self.sequences = sorted(map(str, sequences))
        self.code = {s: i for i, s in enumerate(self.sequences)}
        self.resamples, self.seed, self.level = resamples, seed, level
        self.weights = resample_weights(len(self.sequences), resamples, seed) if self.usable else None

    @property
    def usable(self) -> bool:
        """Intervals need at least two sequences."""
        return len(self.sequences) >= 2

    def codes(self, column: pd.Series) -> np.ndarray:
        """Each row's sequence as an index into :attr:`sequences` (``ValueError`` for an unknown one)."""
        # the few distinct names looked up, not every row's (astype(str) and map per row were most of a bootstrap)
        rows, names = pd.factorize(column, use_na_sentinel=False)
        found = np.array([self.code.get(str(name), -1) for name in names], dtype=np.int64)
        if (found < 0).any():
            unknown = sorted({str(name) for name, i in zip(names, found) if i < 0})[:3]
            raise ValueError(f"rows name sequences outside the scored split: {', '.join(unknown)}")
        return found[rows] if len(rows) else np.zeros(0, dtype=np.int64)

    def per_sequence(self, column: pd.Series, values=None) -> np.ndarray:
        """Per sequence: the row count (or the sum of ``values``)."""
        weights = None if values is None else np.asarray(values, dtype=np.float64)
        return np.bincount(self.codes(column), weights=weights, minlength=len(self.sequences)).astype(np.float64)

    def interval(self, replicates) -> list[float] | None:
        return percentile_interval(replicates, self.level, units=len(self.sequences))

    def describe(self) -> dict:
        return {"unit": "sequence", "sequences": len(self.sequences), "resamples": self.resamples, "seed": self.seed,
                "level": self.level, "method": "expanded percentile (Hesterberg 2015)"}


def ap_replicates(matched: pd.DataFrame, truth: pd.DataFrame, resamples: Resamples) -> np.ndarray:
    """AP of every resample from a :func:`~dogma_bench.metrics.match` table and its truth."""
    return bootstrap_ap(matched["score"].to_numpy(np.float64), matched["matched"].to_numpy(bool),
                        resamples.codes(matched["sequence"]), resamples.per_sequence(truth["sequence"]),
                        resamples.weights)


def rmse_intervals(pairs: pd.DataFrame, truth: pd.DataFrame, resamples: Resamples) -> dict:
    """``{"width_interval": [lo, hi], ...}`` of the box RMSEs over the matched ``pairs``
    (the operating point's: rows of a match table with ``matched`` and ``truth_index``)."""
    t = truth.loc[pairs["truth_index"].to_numpy()]
    errors = {
        "width": pairs["width"].to_numpy(np.float64) - t["width"].to_numpy(np.float64),
        "length": pairs["length"].to_numpy(np.float64) - t["length"].to_numpy(np.float64),
        "position": np.hypot(pairs["x"].to_numpy(np.float64) - t["x"].to_numpy(np.float64),
                             pairs["y"].to_numpy(np.float64) - t["y"].to_numpy(np.float64)),
        "orientation_deg": np.degrees(orientation_error(pairs["yaw"].to_numpy(np.float64), t["yaw"].to_numpy(np.float64))),
    }
    n = resamples.per_sequence(pairs["sequence"])
    return {f"{key}_interval": resamples.interval(bootstrap_rmse(resamples.per_sequence(pairs["sequence"], e ** 2), n,
                                                                 resamples.weights))
            for key, e in errors.items()}


def auc_replicates(dynamic_counts: dict[str, np.ndarray], static_counts: dict[str, np.ndarray],
                   resamples: Resamples) -> np.ndarray:
    """AUC of every resample from per-sequence binned counts (a sequence without cells: zeros)."""
    bins = len(next(iter(dynamic_counts.values())))
    dyn = np.zeros((len(resamples.sequences), bins))
    sta = np.zeros_like(dyn)
    for seq, counts in dynamic_counts.items():
        dyn[resamples.code[str(seq)]] += counts
        sta[resamples.code[str(seq)]] += static_counts[seq]
    return bootstrap_auc(dyn, sta, resamples.weights)


def share_replicates(sequence: pd.Series, hit, resamples: Resamples) -> np.ndarray:
    """The share of rows that are hits in every resample: a sequence drawn ``k`` times counts its
    rows and hits ``k`` times (``sequence``: each row's sequence; ``hit``: ``[N]`` bool).

    ``[B]`` float64; NaN where a resample holds no row. Hand-written: two weighted sums per
    resample, ``weights @ hits / weights @ rows`` (the RMSE's bootstrap without the root).
    """
    rows = resamples.per_sequence(sequence)
    hits = resamples.per_sequence(sequence, np.asarray(hit, dtype=np.float64))
    w = resamples.weights.astype(np.float64)
    total = w @ rows
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, (w @ hits) / np.where(total > 0, total, 1.0), np.nan)


def survival_replicates(events: dict, resamples: Resamples) -> np.ndarray:
    """Occlusion survival (:func:`dogma_bench.tracking.occlusion_summary`: the share of the events
    matched before the occlusion that kept their id) of every resample, from the event table
    (``{column: list}``, :data:`dogma_bench.tracking.occlusion.OCCLUSION_COLUMNS`)."""
    table = pd.DataFrame({k: events.get(k, []) for k in ("sequence", "matched_before", "survived")})
    chance = table[table["matched_before"].astype(bool).to_numpy()]
    return share_replicates(chance["sequence"], chance["survived"].astype(bool).to_numpy(), resamples)
