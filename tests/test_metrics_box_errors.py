"""Box RMSE on hand-made matched pairs, orientation wrap, the operating point, bad inputs."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from dogma_bench.metrics import box_rmse, operating_point, orientation_error


def box(frame, x=0.0, y=0.0, w=2.0, l=4.0, yaw_deg=0.0, score=None, seq="a"):
    row = {"sequence": seq, "frame": frame, "x": x, "y": y, "width": w, "length": l, "yaw": math.radians(yaw_deg)}
    if score is not None:
        row["score"] = score
    return row


def test_known_errors_on_hand_made_pairs():
    # three frames, one pair each, errors chosen by hand
    truth = pd.DataFrame([box(0), box(1, x=10.0, yaw_deg=30.0), box(2, y=-5.0, w=1.0, l=3.0, yaw_deg=-60.0)])
    pred = pd.DataFrame([
        box(0, x=0.3, y=0.4, w=2.2, l=3.6, yaw_deg=3.0, score=0.9),  # 0.5 m off, +0.2 w, -0.4 l, +3 deg
        box(1, x=10.0, w=2.0, l=4.0, yaw_deg=26.0, score=0.8),  # only -4 deg
        box(2, x=0.0, y=-5.0, w=1.1, l=3.3, yaw_deg=-60.0, score=0.7),  # +0.1 w, +0.3 l
    ])
    got = box_rmse(pred, truth, score_threshold=0.5)
    assert set(got) == {"width", "length", "position", "orientation_deg", "width_bias", "length_bias", "n", "score_threshold"}
    assert got["width_bias"] == pytest.approx((0.2 + 0.0 + 0.1) / 3, abs=1e-12)
    assert got["length_bias"] == pytest.approx((-0.4 + 0.0 + 0.3) / 3, abs=1e-12)
    assert got["n"] == 3 and got["score_threshold"] == 0.5
    assert got["width"] == pytest.approx(math.sqrt((0.2**2 + 0.0 + 0.1**2) / 3), abs=1e-12)
    assert got["length"] == pytest.approx(math.sqrt((0.4**2 + 0.0 + 0.3**2) / 3), abs=1e-12)
    assert got["position"] == pytest.approx(math.sqrt(0.5**2 / 3), abs=1e-12)
    assert got["orientation_deg"] == pytest.approx(math.sqrt((3.0**2 + 4.0**2) / 3), abs=1e-9)
    # a higher threshold keeps fewer pairs: only the first two
    got = box_rmse(pred, truth, score_threshold=0.8)
    assert got["n"] == 2
    assert got["orientation_deg"] == pytest.approx(math.sqrt((9 + 16) / 2), abs=1e-9)


@pytest.mark.parametrize(
    "pred_deg, true_deg, error_deg",
    [(179.0, -179.0, -2.0), (-179.0, 179.0, 2.0), (0.0, 180.0, 0.0), (180.0, 0.0, 0.0), (90.0, -90.0, 0.0),
     (89.0, -89.0, -2.0), (10.0, 370.0, 0.0), (45.0, 0.0, 45.0), (100.0, 0.0, -80.0), (0.0, 90.0, -90.0)],
)
def test_orientation_error_is_modulo_180_wrapped_to_half_open_range(pred_deg, true_deg, error_deg):
    got = math.degrees(orientation_error(math.radians(pred_deg), math.radians(true_deg)))
    assert got == pytest.approx(error_deg, abs=1e-9)
    assert -90.0 <= got < 90.0 or got == pytest.approx(-90.0, abs=1e-9)


def test_orientation_wrap_through_box_rmse():
    truth = pd.DataFrame([box(0, yaw_deg=-179.0), box(1, yaw_deg=180.0), box(2, yaw_deg=-90.0)])
    pred = pd.DataFrame([box(0, yaw_deg=179.0, score=0.9), box(1, yaw_deg=0.0, score=0.9),
                         box(2, yaw_deg=90.0, score=0.9)])
    got = box_rmse(pred, truth, score_threshold=0.0)
    assert got["n"] == 3  # a half turn is the same rectangle: all matched
    assert got["orientation_deg"] == pytest.approx(math.sqrt(4.0 / 3), abs=1e-9)  # 2 deg, 0, 0
    assert got["width"] == 0.0 and got["length"] == 0.0 and got["position"] == 0.0


def test_operating_point_maximises_f1():
    # two truth boxes; by score: TP (0.9), FP (0.8), TP (0.7), FP (0.6)
    # F1 after each: 2/3, 1/2, 4/5, 2/3 -> the best is at 0.7
    truth = pd.DataFrame([box(0), box(1)])
    pred = pd.DataFrame([box(0, score=0.9), box(0, x=20.0, score=0.8), box(1, x=0.2, score=0.7),
                         box(1, x=-20.0, score=0.6)])
    assert operating_point(pred, truth) == 0.7
    got = box_rmse(pred, truth)
    assert got["score_threshold"] == 0.7 and got["n"] == 2
    assert got["position"] == pytest.approx(math.sqrt(0.04 / 2), abs=1e-12)


def test_operating_point_takes_tied_scores_together():
    # TP and FP share score 0.8: the point between them is not a threshold one can apply.
    # Realisable: t = 0.9 (P 1, R 1/3, F1 1/2); t = 0.8 (P 2/3, R 2/3, F1 2/3); t = 0.1 (P 3/5, R 1, F1 3/4)
    truth = pd.DataFrame([box(0), box(1), box(2)])
    pred = pd.DataFrame([box(0, score=0.9), box(1, score=0.8), box(1, x=30.0, score=0.8),
                         box(2, x=30.0, score=0.1), box(2, score=0.1)])
    assert operating_point(pred, truth) == 0.1
    # remove the last TP: t = 0.8 gives F1 2/3 and t = 0.1 gives 4/7: 0.8 wins although the
    # curve's point after the TP alone (P 1, R 2/3, F1 0.8) would look better
    assert operating_point(pred.iloc[[0, 2, 1, 3]], truth) == 0.8


def test_equal_f1_prefers_the_higher_threshold():
    truth = pd.DataFrame([box(0), box(1)])
    # TP 0.9 (P 1, R 1/2: F1 2/3), FP 0.5, FP 0.45, TP 0.4 (P 1/2, R 1: F1 2/3 again)
    pred = pd.DataFrame([box(0, score=0.9), box(0, x=30.0, score=0.5), box(0, x=-30.0, score=0.45), box(1, score=0.4)])
    assert operating_point(pred, truth) == 0.9


def test_no_matched_pairs_gives_nan_and_zero_count():
    truth = pd.DataFrame([box(0)])
    pred = pd.DataFrame([box(0, x=50.0, score=0.9)])
    got = box_rmse(pred, truth)
    assert got["n"] == 0 and all(math.isnan(got[k]) for k in ("width", "length", "position", "orientation_deg"))
    assert got["score_threshold"] == 0.9  # F1 is 0 everywhere: the highest score
    got = box_rmse(pred.iloc[:0], truth)
    assert got["n"] == 0 and math.isnan(got["score_threshold"])
    got = box_rmse(pred, truth.iloc[:0], score_threshold=0.5)
    assert got["n"] == 0


def test_extra_truth_columns_and_index_labels_are_respected():
    truth = pd.DataFrame([box(0, w=3.0), box(0, x=10.0)], index=[5, 2])
    truth["cls"] = ["car", "pedestrian"]
    pred = pd.DataFrame([box(0, x=10.0, w=2.5, score=0.9)])
    got = box_rmse(pred, truth, score_threshold=0.5)
    assert got["n"] == 1 and got["width"] == pytest.approx(0.5)


def test_bad_inputs_raise_value_error():
    truth = pd.DataFrame([box(0)])
    pred = pd.DataFrame([box(0, score=0.9)])
    for bad in (-0.1, 1.1, np.nan, "high", True):
        with pytest.raises(ValueError, match="score_threshold"):
            box_rmse(pred, truth, score_threshold=bad)
    with pytest.raises(ValueError, match="iou_threshold"):
        box_rmse(pred, truth, iou_threshold=0.0)
    with pytest.raises(ValueError, match="iou_threshold"):
        operating_point(pred, truth, iou_threshold=2.0)
    with pytest.raises(ValueError, match="predictions are empty"):
        operating_point(pred.iloc[:0], truth)
    with pytest.raises(ValueError, match="truth has no boxes"):
        operating_point(pred, truth.iloc[:0])
    with pytest.raises(ValueError, match="truth has no boxes"):
        box_rmse(pred, truth.iloc[:0])
    with pytest.raises(ValueError, match="missing column"):
        box_rmse(pred.drop(columns="score"), truth)
