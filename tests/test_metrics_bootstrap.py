"""Bootstrap over sequences: exactness of the per-resample statistics, and the interval's coverage."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dogma_bench.metrics import StreamingAUC, average_precision, match
from dogma_bench.metrics.ap import ap_from_curve
from dogma_bench.metrics.bootstrap import (
    bootstrap_ap,
    bootstrap_auc,
    bootstrap_rmse,
    paired_difference,
    percentile_interval,
    resample_weights,
)


def _boxes(rng, seqs=4, frames=5):
    truth, pred = [], []
    for s in range(seqs):
        for f in range(frames):
            n = int(rng.integers(1, 6))
            t = np.column_stack([rng.uniform(-15, 15, (n, 2)), rng.uniform(0.5, 2, n), rng.uniform(1, 4, n),
                                 rng.uniform(-3, 3, n)])
            truth += [(f"seq-{s:05d}", f, *r) for r in t]
            p = t[rng.random(n) < 0.7] + rng.normal(0, 0.1, (1, 5))
            fp = np.column_stack([rng.uniform(-15, 15, (2, 2)), rng.uniform(0.5, 2, 2), rng.uniform(1, 4, 2),
                                  rng.uniform(-3, 3, 2)])
            both = np.vstack([p, fp])
            pred += [(f"seq-{s:05d}", f, *r, sc) for r, sc in zip(both, rng.random(len(both)))]
    cols = ["sequence", "frame", "x", "y", "width", "length", "yaw"]
    return pd.DataFrame(pred, columns=cols + ["score"]), pd.DataFrame(truth, columns=cols)


def _ap_inputs(pred, truth):
    m = match(pred, truth)
    seqs = sorted(set(truth["sequence"]))
    code = {s: i for i, s in enumerate(seqs)}
    n_truth = truth["sequence"].map(code).value_counts().reindex(range(len(seqs)), fill_value=0).to_numpy()
    return m["score"].to_numpy(), m["matched"].to_numpy(), pred["sequence"].map(code).to_numpy(), n_truth, seqs


def test_weights_are_seeded_draws_of_whole_sequences():
    w = resample_weights(10, 50, seed=3)
    assert w.shape == (50, 10) and (w.sum(axis=1) == 10).all() and (w >= 0).all()
    assert np.array_equal(w, resample_weights(10, 50, seed=3))
    assert not np.array_equal(w, resample_weights(10, 50, seed=4))
    with pytest.raises(ValueError, match="n_sequences"):
        resample_weights(0)


def test_ap_of_a_resample_equals_the_ap_of_the_resampled_table():
    rng = np.random.default_rng(0)
    pred, truth = _boxes(rng)
    scores, matched, seq, n_truth, seqs = _ap_inputs(pred, truth)
    weights = np.array([[1, 1, 1, 1], [2, 0, 1, 1], [0, 0, 4, 0], [3, 1, 0, 0]])
    reps = bootstrap_ap(scores, matched, seq, n_truth, weights)
    assert reps[0] == pytest.approx(average_precision(pred, truth), abs=1e-12)
    for row, value in zip(weights[1:], reps[1:]):
        # the resampled set written out: each sequence copied as often as drawn, under new names
        p = pd.concat([pred[pred["sequence"] == s].assign(sequence=f"{s}-{k}") for s, n in zip(seqs, row) for k in range(n)])
        t = pd.concat([truth[truth["sequence"] == s].assign(sequence=f"{s}-{k}") for s, n in zip(seqs, row) for k in range(n)])
        assert value == pytest.approx(average_precision(p.reset_index(drop=True), t.reset_index(drop=True)), abs=1e-12)


def test_auc_and_rmse_of_a_resample():
    rng = np.random.default_rng(1)
    per_seq = [StreamingAUC(bins=50) for _ in range(3)]
    cells = []
    for acc in per_seq:
        labels = rng.choice([0, 1, 2], size=400, p=[0.5, 0.4, 0.1])
        scores = np.clip(rng.normal(0.3 + 0.4 * (labels == 2), 0.2), 0, 1)
        acc.update(scores, labels)
        cells.append((scores, labels))
    weights = np.array([[1, 1, 1], [0, 2, 1]])
    reps = bootstrap_auc(np.stack([a.dynamic for a in per_seq]), np.stack([a.static for a in per_seq]), weights)
    assert reps[0] == pytest.approx(StreamingAUC(bins=50).update(np.concatenate([c[0] for c in cells]),
                                                                  np.concatenate([c[1] for c in cells])).compute())
    twice = StreamingAUC(bins=50)
    for k in (1, 1, 2):
        twice.update(*cells[k])
    assert reps[1] == pytest.approx(twice.compute())
    rmse = bootstrap_rmse([4.0, 9.0, 0.0], [1, 1, 2], weights)
    assert rmse == pytest.approx([np.sqrt(13 / 4), np.sqrt(18 / 4)])
    assert np.isnan(bootstrap_rmse([1.0], [0], np.array([[1]])))[0]


def test_paired_difference():
    a = np.array([0.1, 0.2, 0.3, 0.4])
    out = paired_difference(a, a + np.array([0.1, 0.1, -0.1, 0.1]))
    assert out["probability_b_better"] == 0.75
    assert out["difference"] == pytest.approx(0.05)
    assert paired_difference(a, a)["probability_b_better"] == 0.5
    assert paired_difference(a, a - 0.1, higher_is_better=False)["probability_b_better"] == 1.0
    with pytest.raises(ValueError, match="same resamples"):
        paired_difference(a, a[:3])


def _population(rng, sequences):
    """Sequences of varying difficulty: truth count, detection rate and false positives per sequence."""
    d = rng.uniform(0, 1, sequences)
    n_truth = rng.poisson(30, sequences) + 1
    scores, matched, seq = [], [], []
    for s in range(sequences):
        k = rng.binomial(n_truth[s], 0.5 + 0.4 * d[s])
        m = rng.poisson(20 * (1.5 - d[s]))
        scores.append(np.concatenate([rng.beta(4, 2, k), rng.beta(2, 4, m)]))
        matched.append(np.r_[np.ones(k, bool), np.zeros(m, bool)])
        seq.append(np.full(k + m, s))
    return np.concatenate(scores), np.concatenate(matched), np.concatenate(seq), n_truth


def test_interval_covers_the_known_ap_at_the_stated_rate():
    # the "known" AP: that of 20 000 sequences from the same generator; then 400 test splits of
    # 10 sequences (the benchmark's test split), each with its 95 % interval from 1 000 resamples
    rng = np.random.default_rng(123)
    scores, matched, _, n_truth = _population(rng, 20_000)
    order = np.argsort(-scores, kind="stable")
    tp = np.cumsum(matched[order])
    known = ap_from_curve(tp / np.arange(1, len(order) + 1), tp / n_truth.sum())
    covered = plain = 0
    trials = 400
    for trial in range(trials):
        s, m, q, n = _population(rng, 10)
        reps = bootstrap_ap(s, m, q, n, resample_weights(10, 1000, seed=trial))
        low, high = percentile_interval(reps, 0.95, units=10)
        covered += low <= known <= high
        low, high = percentile_interval(reps, 0.95)
        plain += low <= known <= high
    assert abs(covered / trials - 0.95) <= 0.03, covered / trials
    assert plain < covered  # the plain percentile interval is the narrower one at 10 sequences


def test_interval_checks():
    assert percentile_interval([np.nan, np.nan]) is None
    assert percentile_interval(np.arange(101.0)) == pytest.approx([2.5, 97.5])
    wide = percentile_interval(np.arange(101.0), units=10)
    assert wide[0] < 2.5 and wide[1] > 97.5
    with pytest.raises(ValueError, match="level"):
        percentile_interval([1.0], level=1.5)
