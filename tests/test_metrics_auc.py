"""Segmentation ROC/AUC against scikit-learn: exact, binned, streaming, curve points, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn import metrics as skm

from dogma_bench.metrics import StreamingAUC, roc_curve, segmentation_auc


def grid_data(seed, shape=(20, 48, 48), decimals=None, dtype=np.float64):
    """Scores and labels on a stack of grids: mostly free (0), some static (1), fewer dynamic (2)."""
    rng = np.random.default_rng(seed)
    labels = rng.choice([0, 1, 2], size=shape, p=[0.7, 0.22, 0.08]).astype(np.uint8)
    scores = np.where(labels == 2, rng.beta(4, 2, shape), rng.beta(2, 4, shape))
    if decimals is not None:
        scores = np.round(scores, decimals)  # ties
    return scores.astype(dtype), labels


def sklearn_auc(scores, labels, mask=None):
    sel = (labels == 1) | (labels == 2)
    if mask is not None:
        sel &= mask
    return skm.roc_auc_score(labels[sel] == 2, scores[sel])


@pytest.mark.parametrize("seed, decimals", [(0, None), (1, 2), (2, 1), (3, 3)])
def test_exact_equals_sklearn(seed, decimals):
    scores, labels = grid_data(seed, decimals=decimals)
    assert segmentation_auc(scores, labels) == pytest.approx(sklearn_auc(scores, labels), abs=1e-12)


def test_exact_with_a_mask_and_float32_scores():
    scores, labels = grid_data(4, decimals=2, dtype=np.float32)
    mask = np.random.default_rng(5).random(labels.shape) < 0.5
    assert segmentation_auc(scores, labels, mask) == pytest.approx(sklearn_auc(scores, labels, mask), abs=1e-12)


def test_free_cells_are_ignored():
    scores, labels = grid_data(6)
    before = segmentation_auc(scores, labels)
    scrambled = scores.copy()
    scrambled[labels == 0] = np.random.default_rng(7).random(int((labels == 0).sum()))
    assert segmentation_auc(scrambled, labels) == before
    assert segmentation_auc(scrambled, labels, bins=100) == segmentation_auc(scores, labels, bins=100)


def test_known_values():
    labels = np.array([1, 1, 2, 2, 0])
    assert segmentation_auc(np.array([0.1, 0.2, 0.8, 0.9, 0.0]), labels) == 1.0
    assert segmentation_auc(np.array([0.9, 0.8, 0.2, 0.1, 0.0]), labels) == 0.0
    assert segmentation_auc(np.full(5, 0.5), labels) == 0.5
    # one tie between a dynamic and a static cell counts one half: (3 + 0.5) / 4
    assert segmentation_auc(np.array([0.1, 0.5, 0.5, 0.9, 1.0]), labels) == 0.875


def test_binned_within_1e3_of_exact():
    scores, labels = grid_data(8)
    exact = sklearn_auc(scores, labels)
    assert segmentation_auc(scores, labels, bins=10000) == pytest.approx(exact, abs=1e-3)
    assert abs(segmentation_auc(scores, labels, bins=10000) - exact) < 1e-4  # typically much closer
    # with scores already on the bin grid (two decimals, 100 bins; 1.0 in the last bin), binned is exact
    coarse, labels = grid_data(9, decimals=2)
    coarse = np.clip(coarse, 0.0, 0.99)
    assert segmentation_auc(coarse, labels, bins=100) == pytest.approx(sklearn_auc(coarse, labels), abs=1e-12)


def test_streaming_over_chunks_equals_one_shot():
    scores, labels = grid_data(10)
    mask = np.random.default_rng(11).random(labels.shape) < 0.8
    stream = StreamingAUC(bins=10000)
    for frame_scores, frame_labels, frame_mask in zip(scores, labels, mask):  # frame by frame
        stream.update(frame_scores, frame_labels, frame_mask)
    one_shot = segmentation_auc(scores, labels, mask, bins=10000)
    assert stream.compute() == one_shot
    assert stream.nbytes == 2 * 10000 * 8
    fpr, tpr, thr = stream.roc_curve()
    f2, t2, th2 = roc_curve(scores, labels, mask, bins=10000)
    assert np.array_equal(fpr, f2) and np.array_equal(tpr, t2) and np.array_equal(thr, th2)
    stream.reset()
    with pytest.raises(ValueError, match="AUC is undefined"):
        stream.compute()


def test_exact_roc_curve_equals_sklearn_points():
    scores, labels = grid_data(12, decimals=2)
    fpr, tpr, thr = roc_curve(scores, labels)
    sel = labels > 0
    sk_fpr, sk_tpr, sk_thr = skm.roc_curve(labels[sel] == 2, scores[sel], drop_intermediate=False)
    np.testing.assert_allclose(fpr, sk_fpr, rtol=0, atol=1e-15)
    np.testing.assert_allclose(tpr, sk_tpr, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(thr, sk_thr)
    assert skm.auc(fpr, tpr) == pytest.approx(segmentation_auc(scores, labels), abs=1e-12)
    # the curve is monotone, from (0, 0) to (1, 1)
    assert fpr[0] == tpr[0] == 0.0 and fpr[-1] == tpr[-1] == 1.0 and np.isinf(thr[0])
    assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0) and np.all(np.diff(thr) < 0)


def test_binned_roc_curve_area_is_the_binned_auc():
    scores, labels = grid_data(13)
    fpr, tpr, thr = roc_curve(scores, labels, bins=500)
    assert skm.auc(fpr, tpr) == pytest.approx(segmentation_auc(scores, labels, bins=500), abs=1e-12)
    assert np.all(np.diff(thr) < 0) and np.all(thr[1:] * 500 == np.round(thr[1:] * 500))  # lower bin edges
    # every binned point is exactly the exact curve's point at that bin's lower edge
    sel = labels > 0
    dyn, sta = scores[sel][labels[sel] == 2], scores[sel][labels[sel] == 1]
    for f, t, edge in zip(fpr[1:], tpr[1:], thr[1:]):
        assert f == np.mean(sta >= edge) and t == np.mean(dyn >= edge)


def test_score_of_one_falls_in_the_last_bin():
    labels = np.array([1, 2])
    assert segmentation_auc(np.array([0.0, 1.0]), labels, bins=10) == 1.0
    assert segmentation_auc(np.array([0.95, 1.0]), labels, bins=10) == 0.5  # same bin: a tie


def test_one_class_is_undefined():
    scores = np.array([0.1, 0.5, 0.9])
    for labels in ([1, 1, 0], [2, 0, 2], [0, 0, 0]):
        with pytest.raises(ValueError, match="AUC is undefined"):
            segmentation_auc(scores, np.array(labels))
        with pytest.raises(ValueError, match="AUC is undefined"):
            segmentation_auc(scores, np.array(labels), bins=100)
        with pytest.raises(ValueError, match="AUC is undefined"):
            roc_curve(scores, np.array(labels))
    with pytest.raises(ValueError, match="AUC is undefined"):  # the mask removes every dynamic cell
        segmentation_auc(scores, np.array([1, 2, 1]), mask=np.array([True, False, True]))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"dynamic_score": np.zeros((2, 3)), "labels": np.zeros((3, 2))}, "same shape"),
        ({"dynamic_score": np.array([0.1, np.nan, np.inf]), "labels": np.array([1, 2, 1])}, "2 NaN or inf"),
        ({"dynamic_score": np.array([0.1, 1.2, -0.1]), "labels": np.array([1, 2, 1])}, r"2 values outside \[0, 1\]"),
        ({"dynamic_score": np.array([0.1, 0.2, 0.3]), "labels": np.array([1, 3, -1])}, "2 values other than 0"),
        ({"dynamic_score": np.array([0.1, 0.2, 0.3]), "labels": np.array([1, 1.5, 2])}, "1 values other than 0"),
        ({"dynamic_score": np.array([0.1, 0.2]), "labels": np.array([1, 2]), "mask": np.array([1, 0])},
         "mask must be a bool"),
        ({"dynamic_score": np.array([0.1, 0.2]), "labels": np.array([1, 2]), "mask": np.array([True])},
         "mask must have"),
        ({"dynamic_score": np.array(["a", "b"]), "labels": np.array([1, 2])}, "dynamic_score must be numeric"),
        ({"dynamic_score": np.array([0.1, 0.2]), "labels": np.array([1, 2]), "bins": 0}, "bins must be a positive"),
        ({"dynamic_score": np.array([0.1, 0.2]), "labels": np.array([1, 2]), "bins": 2.5}, "bins must be a positive"),
    ],
)
def test_bad_inputs_raise_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        segmentation_auc(**kwargs)
    with pytest.raises(ValueError, match=message):
        roc_curve(**kwargs)


def test_streaming_validates_each_update():
    stream = StreamingAUC(bins=10)
    with pytest.raises(ValueError, match="same shape"):
        stream.update(np.zeros(3), np.zeros(2))
    with pytest.raises(ValueError, match="bins must be a positive"):
        StreamingAUC(bins=-5)
