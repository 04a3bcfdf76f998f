"""Distance-matched AP and true-positive errors (nuScenes style): hand-computed cases and the devkit."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest

from dogma_bench.metrics import distance_average_precision, true_positive_errors
from dogma_bench.metrics.distance_ap import distance_scores, match_by_distance


def _table(rows, scored=True):
    cols = ["sequence", "frame", "x", "y", "width", "length", "yaw"] + (["score"] if scored else [])
    return pd.DataFrame(rows, columns=cols)


def test_perfect_predictions_give_ap_one_and_zero_errors():
    truth = _table([("s", 0, 0.0, 0.0, 2.0, 4.0, 0.3), ("s", 1, 5.0, 1.0, 0.5, 0.5, -1.0)], scored=False)
    pred = truth.assign(score=[0.9, 0.8])
    for d in (0.5, 1.0, 2.0, 4.0):
        assert distance_average_precision(pred, truth, d) == pytest.approx(1.0)
    assert true_positive_errors(pred, truth) == pytest.approx({"ate": 0.0, "ase": 0.0, "aoe": 0.0})


def test_half_the_truth_found_gives_the_devkit_interpolation():
    # 2 truth boxes, one found: recall 0.5 at precision 1; the 101-point curve is 1 up to recall
    # 0.5 and 0 beyond, so 40 of the 90 points above recall 0.1 hold (1 - 0.1): AP = 40 * 0.9 / 90 / 0.9
    truth = _table([("s", 0, 0.0, 0.0, 1.0, 1.0, 0.0), ("s", 0, 10.0, 0.0, 1.0, 1.0, 0.0)], scored=False)
    pred = _table([("s", 0, 0.1, 0.0, 1.0, 1.0, 0.0, 0.9)])
    assert distance_average_precision(pred, truth, 1.0) == pytest.approx(40 / 90)


def test_false_positive_after_every_hit():
    # TP, TP, FP over 2 truth: precision 1 at every recall point but the last (recall 1: 2/3)
    truth = _table([("s", 0, 0.0, 0.0, 1.0, 1.0, 0.0), ("s", 0, 10.0, 0.0, 1.0, 1.0, 0.0)], scored=False)
    pred = _table([("s", 0, 0.1, 0.0, 1.0, 1.0, 0.0, 0.9), ("s", 0, 10.0, 0.2, 1.0, 1.0, 0.0, 0.8),
                   ("s", 0, 30.0, 0.0, 1.0, 1.0, 0.0, 0.7)])
    expected = (89 * 0.9 + (2 / 3 - 0.1)) / 90 / 0.9
    assert distance_average_precision(pred, truth, 1.0) == pytest.approx(expected)


def test_distance_threshold_is_strict_and_greedy_by_score():
    truth = _table([("s", 0, 0.0, 0.0, 1.0, 1.0, 0.0)], scored=False)
    at_limit = _table([("s", 0, 2.0, 0.0, 1.0, 1.0, 0.0, 0.9)])
    assert not match_by_distance(at_limit, truth, 2.0)["matched"].any()
    assert distance_average_precision(at_limit, truth, 2.0) == 0.0
    assert match_by_distance(at_limit, truth, 2.0001)["matched"].all()
    # the higher score takes the truth box although the other prediction is nearer
    two = _table([("s", 0, 0.0, 0.1, 1.0, 1.0, 0.0, 0.2), ("s", 0, 0.0, 0.4, 1.0, 1.0, 0.0, 0.9)])
    m = match_by_distance(two, truth, 1.0)
    assert m["matched"].tolist() == [False, True]
    assert m["distance"].iloc[1] == pytest.approx(0.4)
    # other frames and sequences never match
    elsewhere = _table([("s", 1, 0.0, 0.0, 1.0, 1.0, 0.0, 0.9), ("t", 0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.9)])
    assert not match_by_distance(elsewhere, truth, 4.0)["matched"].any()


def test_true_positive_errors_by_hand():
    # one pair: centre off by (0.3, 0.4) -> 0.5 m; width 1 vs 2 at length 4 -> IoU 4 / (8 + 4 - 4) = 0.5;
    # heading off by pi + 0.1 -> 0.1 rad modulo pi
    truth = _table([("s", 0, 0.0, 0.0, 2.0, 4.0, 0.0)], scored=False)
    pred = _table([("s", 0, 0.3, 0.4, 1.0, 4.0, np.pi + 0.1, 0.7)])
    assert true_positive_errors(pred, truth) == pytest.approx({"ate": 0.5, "ase": 0.5, "aoe": 0.1})
    # recall below 0.1: the devkit's 1.0 for every error
    many = _table([("s", 0, 5.0 * k, 20.0, 1.0, 1.0, 0.0) for k in range(20)], scored=False)
    assert true_positive_errors(pred, pd.concat([truth, many], ignore_index=True)) == {"ate": 1.0, "ase": 1.0, "aoe": 1.0}
    assert true_positive_errors(pred.iloc[:0], truth) == {"ate": 1.0, "ase": 1.0, "aoe": 1.0}


def test_bad_inputs_are_named():
    truth = _table([("s", 0, 0.0, 0.0, 1.0, 1.0, 0.0)], scored=False)
    pred = _table([("s", 0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.5)])
    with pytest.raises(ValueError, match="distance"):
        distance_average_precision(pred, truth, 0.0)
    with pytest.raises(ValueError, match="distance"):
        true_positive_errors(pred, truth, distance=float("nan"))
    with pytest.raises(ValueError, match="no boxes"):
        distance_average_precision(pred, truth.iloc[:0], 1.0)
    with pytest.raises(ValueError, match="score"):
        distance_average_precision(pred.drop(columns="score"), truth, 1.0)


def synthetic(frames: int, seed: int, n_truth=(5, 12), n_pred=(8, 25)) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Noisy detections of random truth boxes plus false positives; continuous (distinct) scores."""
    rng = np.random.default_rng(seed)
    truth, pred = [], []
    for f in range(frames):
        seq, frame = f"seq-{f // 10:05d}", f % 10
        n = int(rng.integers(*n_truth))
        t = np.column_stack([rng.uniform(-20, 20, (n, 2)), rng.uniform(0.4, 2.0, n), rng.uniform(0.4, 4.5, n),
                             rng.uniform(-np.pi, np.pi, n)])
        truth += [(seq, frame, *row) for row in t]
        found = t[rng.random(n) < 0.8].copy()
        found[:, :2] += rng.normal(0, 0.6, (len(found), 2))
        found[:, 2:4] *= rng.uniform(0.7, 1.3, (len(found), 2))
        found[:, 4] += rng.normal(0, 0.3, len(found)) + np.pi * rng.integers(0, 2, len(found))
        m = max(int(rng.integers(*n_pred)) - len(found), 0)
        fp = np.column_stack([rng.uniform(-20, 20, (m, 2)), rng.uniform(0.4, 2.0, m), rng.uniform(0.4, 4.5, m),
                              rng.uniform(-np.pi, np.pi, m)])
        boxes = np.vstack([found, fp])
        scores = np.concatenate([rng.beta(4, 2, len(found)), rng.beta(2, 4, m)])
        pred += [(seq, frame, *row, s) for row, s in zip(boxes, scores)]
    return _table(pred), _table(truth, scored=False)


def test_equal_to_the_nuscenes_devkit():
    from benchmarks import nuscenes_devkit

    if not nuscenes_devkit.available():
        if os.environ.get("CI"):
            pytest.fail("nuscenes-devkit is not installed: setup.sh installs it (--no-deps)")
        pytest.skip("nuscenes-devkit is not installed: run `bash setup.sh --install-only`")
    for seed in (0, 1, 2):
        pred, truth = synthetic(60, seed)
        ours = distance_scores(pred, truth)
        ref = nuscenes_devkit.devkit_scores(nuscenes_devkit.eval_boxes(pred, True),
                                            nuscenes_devkit.eval_boxes(truth, False))
        for d, value in ref["ap"].items():
            assert abs(ours["ap"][d] - value) <= 1e-6, (seed, d, ours["ap"][d], value)
            assert abs(distance_average_precision(pred, truth, float(d)) - value) <= 1e-6
        tp = true_positive_errors(pred, truth)
        for key in ("ate", "ase", "aoe"):
            assert abs(ours[key] - ref[key]) <= 1e-6, (seed, key, ours[key], ref[key])
            assert abs(tp[key] - ref[key]) <= 1e-6
        assert 0.05 < ours["ap"]["2"] < 0.95  # a set where the comparison means something
