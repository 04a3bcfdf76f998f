"""Greedy matching and AP against a plain-Python reference, hand-computed cases, bad inputs."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
import shapely
from shapely import affinity

from dogma_bench.metrics import average_precision, match, precision_recall_curve, rotated_iou

BOX = ["x", "y", "width", "length", "yaw"]


# the plain-Python reference: loops over rows, shapely for the geometry ----------------------


def ref_iou(a, b) -> float:
    def poly(x, y, width, length, yaw):
        rect = shapely.box(-length / 2, -width / 2, length / 2, width / 2)
        return affinity.translate(affinity.rotate(rect, yaw, origin=(0, 0), use_radians=True), x, y)

    if a[2] == 0 or a[3] == 0 or b[2] == 0 or b[3] == 0:
        return 0.0
    p, q = poly(*a), poly(*b)
    inter = p.intersection(q).area
    return inter / (p.area + q.area - inter)


def ref_match(pred_rows, truth_rows, threshold):
    """pred_rows: list of dicts (with 'score'); truth_rows: list of (label, dict). Returns, per
    prediction in input order, (truth label or -1, iou)."""
    result = [(-1, 0.0)] * len(pred_rows)
    frames = []
    for p in pred_rows + [t for _, t in truth_rows]:
        key = (p["sequence"], p["frame"])
        if key not in frames:
            frames.append(key)
    for key in frames:
        preds = [i for i, p in enumerate(pred_rows) if (p["sequence"], p["frame"]) == key]
        preds = sorted(preds, key=lambda i: -pred_rows[i]["score"])  # sorted() is stable
        truths = [k for k, (_, t) in enumerate(truth_rows) if (t["sequence"], t["frame"]) == key]
        used = set()
        for i in preds:
            best, best_iou = None, None
            for k in truths:
                if k in used:
                    continue
                v = ref_iou([pred_rows[i][c] for c in BOX], [truth_rows[k][1][c] for c in BOX])
                if v >= threshold and (best_iou is None or v > best_iou):
                    best, best_iou = k, v
            if best is not None:
                used.add(best)
                result[i] = (truth_rows[best][0], best_iou)
    return result


def ref_average_precision(pred_rows, truth_rows, threshold):
    """PASCAL VOC 2010+ devkit, line by line."""
    matched = ref_match(pred_rows, truth_rows, threshold)
    order = sorted(range(len(pred_rows)), key=lambda i: -pred_rows[i]["score"])
    tp, fp, prec, rec = 0, 0, [], []
    for i in order:
        if matched[i][0] >= 0:
            tp += 1
        else:
            fp += 1
        prec.append(tp / (tp + fp))
        rec.append(tp / len(truth_rows))
    mrec = [0.0] + rec + [1.0]
    mpre = [0.0] + prec + [0.0]
    for i in range(len(mpre) - 2, -1, -1):
        mpre[i] = max(mpre[i], mpre[i + 1])
    return sum((mrec[i + 1] - mrec[i]) * mpre[i + 1] for i in range(len(mrec) - 1) if mrec[i + 1] != mrec[i])


def random_case(seed, frames=12, sequences=2):
    """Noisy detections of the truth, false positives, duplicated truth, tied scores, empty frames."""
    rng = np.random.default_rng(seed)
    truth, pred = [], []
    for s in range(sequences):
        for f in range(frames):
            n_truth = 0 if f % 5 == 3 else int(rng.integers(1, 7))  # some frames have no truth
            objs = np.column_stack([rng.uniform(-8, 8, (n_truth, 2)), rng.uniform(0.5, 2.5, n_truth),
                                    rng.uniform(0.5, 5, n_truth), rng.uniform(-np.pi, np.pi, n_truth)])
            if n_truth > 2 and rng.random() < 0.3:
                objs = np.vstack([objs, objs[:1]])  # a duplicated truth box: equal IoUs
            for o in objs:
                truth.append({"sequence": f"s{s}", "frame": f, **dict(zip(BOX, o))})
            if f % 7 == 5:
                continue  # a frame with truth but no predictions
            for o in objs:
                for _ in range(int(rng.integers(0, 3))):  # missed, found, or found twice
                    noisy = o + np.r_[rng.normal(0, 0.3, 2), o[2:4] * rng.normal(0, 0.1, 2), rng.normal(0, 0.2)]
                    noisy[2:4] = np.abs(noisy[2:4])
                    pred.append({"sequence": f"s{s}", "frame": f, **dict(zip(BOX, noisy)),
                                 "score": float(np.round(rng.uniform(0, 1), 1))})  # rounded: many ties
            for _ in range(int(rng.integers(0, 4))):  # false positives
                pred.append({"sequence": f"s{s}", "frame": f, "x": rng.uniform(-8, 8), "y": rng.uniform(-8, 8),
                             "width": rng.uniform(0.5, 2), "length": rng.uniform(0.5, 4), "yaw": rng.uniform(-3, 3),
                             "score": float(np.round(rng.uniform(0, 1), 1))})
    # a frame with predictions and no truth at all
    pred.append({"sequence": "s0", "frame": 99, "x": 0.0, "y": 0.0, "width": 1.0, "length": 2.0, "yaw": 0.0,
                 "score": 0.5})
    truth = pd.DataFrame(truth)
    # a non-default (shuffled, unique) truth index: truth_index must report labels, not positions
    truth.index = rng.permutation(len(truth)) * 3 + 7
    return pd.DataFrame(pred), truth


def rows(table):
    return table.to_dict("records")


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("threshold", [0.3, 0.5, 0.7])
def test_match_equals_the_reference(seed, threshold):
    pred, truth = random_case(seed)
    got = match(pred, truth, threshold)
    ref = ref_match(rows(pred), list(zip(truth.index, rows(truth))), threshold)
    assert got["truth_index"].tolist() == [k for k, _ in ref]
    assert got["matched"].tolist() == [k >= 0 for k, _ in ref]
    np.testing.assert_allclose(got["iou"].to_numpy(), [v for _, v in ref], rtol=0, atol=1e-10)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("threshold", [0.3, 0.5, 0.7])
def test_average_precision_equals_the_reference(seed, threshold):
    pred, truth = random_case(seed)
    ref = ref_average_precision(rows(pred), list(zip(truth.index, rows(truth))), threshold)
    assert average_precision(pred, truth, threshold) == pytest.approx(ref, abs=1e-12)


def test_iou_column_is_rotated_iou_bit_for_bit():
    pred, truth = random_case(11)
    got = match(pred, truth)
    hit = got[got["matched"]]
    for _, row in hit.iterrows():
        t = truth.loc[row["truth_index"]]
        assert row["iou"] == rotated_iou(row[BOX].to_numpy(float)[None], t[BOX].to_numpy(float)[None])[0, 0]


def test_output_is_a_copy_in_input_order_with_typed_columns():
    pred, truth = random_case(2)
    pred["extra"] = np.arange(len(pred))
    pred.index = pd.Index([f"p{i}" for i in range(len(pred))])
    before = pred.copy()
    got = match(pred, truth)
    pd.testing.assert_frame_equal(pred, before)  # the input is untouched
    assert got.index.equals(pred.index) and got["extra"].tolist() == pred["extra"].tolist()
    assert got["matched"].dtype == bool and got["truth_index"].dtype == np.int64 and got["iou"].dtype == np.float64
    assert (got.loc[~got["matched"], "truth_index"] == -1).all() and (got.loc[~got["matched"], "iou"] == 0).all()
    assert got.loc[got["matched"], "truth_index"].is_unique  # one prediction per truth box


def box_row(seq, frame, x, y=0.0, w=1.0, l=2.0, yaw=0.0, score=None):
    row = {"sequence": seq, "frame": frame, "x": x, "y": y, "width": w, "length": l, "yaw": yaw}
    if score is not None:
        row["score"] = score
    return row


def test_hand_computed_average_precision():
    # two truth boxes; predictions by score: TP, FP, TP -> precision 1, 1/2, 2/3 at recall 1/2, 1/2, 1
    truth = pd.DataFrame([box_row("a", 0, 0.0), box_row("a", 0, 10.0)])
    pred = pd.DataFrame([box_row("a", 0, 0.0, score=0.9), box_row("a", 0, 20.0, score=0.8),
                         box_row("a", 0, 10.0, score=0.7)])
    precision, recall, thresholds = precision_recall_curve(pred, truth)
    np.testing.assert_allclose(precision, [1, 1 / 2, 2 / 3])
    np.testing.assert_allclose(recall, [1 / 2, 1 / 2, 1])
    np.testing.assert_allclose(thresholds, [0.9, 0.8, 0.7])
    # the envelope lifts the middle point to 2/3: AP = 1/2 * 1 + 1/2 * 2/3
    assert average_precision(pred, truth) == pytest.approx(5 / 6, abs=1e-15)
    # a perfect detector
    assert average_precision(pred.iloc[[0, 2]], truth) == 1.0
    # only the lower-scored box found: AP = 1/2 * 1/2 (precision 1/2 at recall 1/2 after one FP)
    pred2 = pd.DataFrame([box_row("a", 0, 20.0, score=0.9), box_row("a", 0, 0.0, score=0.8)])
    assert average_precision(pred2, truth) == pytest.approx(0.25, abs=1e-15)


def test_global_order_is_cumulative_over_frames_and_sequences():
    truth = pd.DataFrame([box_row("a", 0, 0.0), box_row("b", 0, 0.0), box_row("a", 1, 0.0)])
    pred = pd.DataFrame([box_row("a", 1, 0.0, score=0.2), box_row("b", 0, 0.0, score=0.9),
                         box_row("a", 0, 5.0, score=0.5)])  # an FP in between
    precision, recall, thresholds = precision_recall_curve(pred, truth)
    np.testing.assert_allclose(thresholds, [0.9, 0.5, 0.2])
    np.testing.assert_allclose(precision, [1, 1 / 2, 2 / 3])
    np.testing.assert_allclose(recall, [1 / 3, 1 / 3, 2 / 3])
    # same frame number in another sequence is another frame: no cross-sequence match
    got = match(pd.DataFrame([box_row("b", 1, 0.0, score=0.9)]), truth)
    assert not got["matched"].iloc[0]


def test_ties_in_score_keep_input_order():
    truth = pd.DataFrame([box_row("a", 0, 0.0)])
    dup = pd.DataFrame([box_row("a", 0, 0.1, score=0.6), box_row("a", 0, 0.0, score=0.6)])
    got = match(dup, truth)  # the first in input order takes the box even though the second fits better
    assert got["matched"].tolist() == [True, False]
    got = match(dup.iloc[::-1], truth)
    assert got["matched"].tolist() == [True, False] and got.index.tolist() == [1, 0]
    # the PR curve keeps that order too: TP then FP
    precision, _, _ = precision_recall_curve(dup, truth)
    np.testing.assert_allclose(precision, [1.0, 0.5])


def test_ties_in_iou_take_the_first_truth_row_and_duplicates_are_false_positives():
    truth = pd.DataFrame([box_row("a", 0, 0.0), box_row("a", 0, 0.0)], index=[40, 12])
    pred = pd.DataFrame([box_row("a", 0, 0.0, score=0.9), box_row("a", 0, 0.0, score=0.8),
                         box_row("a", 0, 0.0, score=0.7)])
    got = match(pred, truth)
    assert got["truth_index"].tolist() == [40, 12, -1]
    assert got["iou"].tolist() == [1.0, 1.0, 0.0]
    # one truth box, two identical predictions: the second is a false positive
    got = match(pred.iloc[:2], truth.iloc[:1])
    assert got["matched"].tolist() == [True, False]


def test_greedy_is_not_optimal_assignment():
    # A (higher score) overlaps T1 and, better, T2; B overlaps only T2. Greedy: A takes T2, B is left.
    # unit-wide boxes offset across their width by d: IoU (1 - d) / (1 + d)
    truth = pd.DataFrame([box_row("a", 0, 0.0, y=0.0, l=4.0), box_row("a", 0, 0.0, y=0.4, l=4.0)])
    pred = pd.DataFrame([box_row("a", 0, 0.0, y=0.25, l=4.0, score=0.9), box_row("a", 0, 0.0, y=0.6, l=4.0, score=0.8)])
    iou = rotated_iou(pred[BOX].to_numpy(), truth[BOX].to_numpy())
    assert iou[0, 1] > iou[0, 0] >= 0.5 and iou[1, 1] >= 0.5 and iou[1, 0] < 0.5
    got = match(pred, truth)
    assert got["truth_index"].tolist() == [1, -1]


def test_threshold_is_inclusive_and_applied():
    truth = pd.DataFrame([box_row("a", 0, 0.0, w=1.0, l=4.0)])
    pred = pd.DataFrame([box_row("a", 0, 4.0 / 3.0, w=1.0, l=4.0, score=0.5)])  # overlap 8/3 of 4: IoU 1/2
    iou = rotated_iou(pred[BOX].to_numpy(), truth[BOX].to_numpy())[0, 0]
    assert iou == pytest.approx(0.5, abs=1e-15)
    assert match(pred, truth, iou_threshold=iou)["matched"].iloc[0]
    assert not match(pred, truth, iou_threshold=np.nextafter(iou, 1.0))["matched"].iloc[0]
    assert match(pred, truth, iou_threshold=1.0)["matched"].tolist() == [False]
    exact = pd.DataFrame([box_row("a", 0, 0.0, w=1.0, l=4.0, score=0.5)])
    assert match(exact, truth, iou_threshold=1.0)["matched"].tolist() == [True]


def test_empty_tables():
    truth = pd.DataFrame([box_row("a", 0, 0.0)])
    pred = pd.DataFrame([box_row("a", 0, 0.0, score=0.9)])
    no_pred = pred.iloc[:0]
    got = match(no_pred, truth)
    assert len(got) == 0 and {"matched", "truth_index", "iou"} <= set(got.columns)
    assert average_precision(no_pred, truth) == 0.0
    p, r, t = precision_recall_curve(no_pred, truth)
    assert len(p) == len(r) == len(t) == 0
    got = match(pred, truth.iloc[:0])
    assert got["matched"].tolist() == [False] and got["truth_index"].tolist() == [-1]
    with pytest.raises(ValueError, match="truth has no boxes"):
        average_precision(pred, truth.iloc[:0])
    with pytest.raises(ValueError, match="truth has no boxes"):
        precision_recall_curve(pred, truth.iloc[:0])


def test_truth_with_extra_columns_and_float_frames():
    truth = pd.DataFrame([{**box_row("a", 3, 0.0), "cls": "car", "track_id": 7, "visibility": 0.4}])
    pred = pd.DataFrame([box_row("a", 3, 0.0, score=1.0)])
    pred["frame"] = pred["frame"].astype(float)
    got = match(pred, truth)
    assert got["matched"].iloc[0]
    assert truth.loc[got["truth_index"].iloc[0], "cls"] == "car"


def test_bad_inputs_raise_value_error():
    truth = pd.DataFrame([box_row("a", 0, 0.0)])
    pred = pd.DataFrame([box_row("a", 0, 0.0, score=0.9)])
    with pytest.raises(ValueError, match="predictions is missing column.*score"):
        match(pred.drop(columns="score"), truth)
    with pytest.raises(ValueError, match="truth is missing column.*yaw, frame|truth is missing column.*frame.*yaw"):
        match(pred, truth.drop(columns=["yaw", "frame"]))
    with pytest.raises(ValueError, match="must be a pandas DataFrame"):
        match(pred.to_numpy(), truth)
    for bad in (1.5, -0.1, np.nan):
        with pytest.raises(ValueError, match=r"1 scores outside \[0, 1\]"):
            match(pred.assign(score=bad), truth)
    for bad in (0.0, 1.5, -1.0, np.nan, "0.5", True):
        with pytest.raises(ValueError, match=r"iou_threshold"):
            match(pred, truth, bad)
        with pytest.raises(ValueError, match=r"iou_threshold"):
            average_precision(pred, truth, bad)
    with pytest.raises(ValueError, match="NaN or inf"):
        match(pred.assign(x=np.inf), truth)
    with pytest.raises(ValueError, match="negative width or length"):
        match(pred, truth.assign(length=-1.0))
    with pytest.raises(ValueError, match="'frame' must hold integers"):
        match(pred.assign(frame=0.5), truth)
    with pytest.raises(ValueError, match="truth index has duplicate labels"):
        match(pred, pd.concat([truth, truth]))
    with pytest.raises(ValueError, match="truth must have an integer index"):
        match(pred, truth.set_index(pd.Index(["t0"])))
    with pytest.raises(ValueError, match="column 'x' must be numeric"):
        match(pred.assign(x="left"), truth)
