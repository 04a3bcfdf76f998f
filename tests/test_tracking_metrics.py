"""Tracking metrics on hand-made cases, against values computed by hand and by the libraries."""

import json

import motmetrics as mm
import numpy as np
import pandas as pd
import pytest
from trackeval.metrics import HOTA

from dogma_bench.tracking import (
    clear_mot, hota, occlusion_summary, occlusion_survival, size_spread, track_boxes, tracking_scores,
)


def _box(seq, frame, tid, x, y=0.0, w=1.0, l=1.0, **extra):
    return {"sequence": seq, "frame": frame, "track_id": tid, "x": x, "y": y, "width": w, "length": l, "yaw": 0.0, **extra}


def _switch_case():
    """Truth A at x=0, B at x=10, frames 0..3 (8 boxes). Predictions 0.1 m off (IoU 0.9/1.1 = 9/11):
    A is followed by track 1 then track 2 (one switch), B by track 3 except in frame 3 (one miss),
    and a false positive at x=50 in frame 0."""
    truth = pd.DataFrame([_box("s", f, tid, x) for f in range(4) for tid, x in ((0, 0.0), (1, 10.0))])
    pred = [_box("s", f, 1 if f < 2 else 2, 0.1, score=0.9) for f in range(4)]
    pred += [_box("s", f, 3, 10.1, score=0.9) for f in range(3)] + [_box("s", 0, 4, 50.0, score=0.9)]
    return pd.DataFrame(pred), truth


def test_clear_mot_by_hand_one_id_switch():
    pred, truth = _switch_case()
    r = clear_mot(pred, truth)
    fn, fp, idsw, gt = 1, 1, 1, 8
    assert (r["misses"], r["false_positives"], r["id_switches"], r["num_objects"]) == (fn, fp, idsw, gt)
    assert r["mota"] == pytest.approx(1 - (fn + fp + idsw) / gt, abs=1e-12)  # 0.625
    assert r["motp"] == pytest.approx(9 / 11, abs=1e-12)  # mean IoU of the matches
    # IDF1: best identity pairing A-1 (2 frames), B-3 (3): IDTP 5 of 8 truth and 8 predicted boxes
    assert r["idf1"] == pytest.approx(2 * 5 / (8 + 8), abs=1e-12)
    assert r["num_frames"] == 4 and r["truth_tracks"] == 2
    assert (r["mostly_tracked"], r["partially_tracked"]) == (1, 1)  # A covered 4/4, B 3/4 < 80 %


def test_clear_mot_equals_motmetrics_directly():
    pred, truth = _switch_case()
    acc = mm.MOTAccumulator(auto_id=False)
    d = 1 - 9 / 11
    nan = np.nan
    acc.update([0, 1], [1, 3, 4], [[d, nan, nan], [nan, d, nan]], frameid=0)
    acc.update([0, 1], [1, 3], [[d, nan], [nan, d]], frameid=1)
    acc.update([0, 1], [2, 3], [[d, nan], [nan, d]], frameid=2)
    acc.update([0, 1], [2], [[d], [nan]], frameid=3)
    direct = mm.metrics.create().compute(acc, metrics=["mota", "motp", "idf1", "num_switches", "num_fragmentations"])
    r = clear_mot(pred, truth)
    assert r["mota"] == pytest.approx(float(direct["mota"].iloc[0]), abs=1e-12)
    assert r["motp_distance"] == pytest.approx(float(direct["motp"].iloc[0]), abs=1e-12)
    assert r["idf1"] == pytest.approx(float(direct["idf1"].iloc[0]), abs=1e-12)
    assert r["id_switches"] == int(direct["num_switches"].iloc[0]) == 1
    assert r["fragmentations"] == int(direct["num_fragmentations"].iloc[0])


def test_iou_threshold_decides_matches():
    pred, truth = _switch_case()
    r = clear_mot(pred, truth, iou_threshold=0.85)  # 9/11 = 0.818 < 0.85: nothing matches
    assert r["misses"] == 8 and r["false_positives"] == 8 and r["mota"] == pytest.approx(-1.0)


def _perfect(n_seq=2):
    rows = []
    for s in range(n_seq):
        for f in range(6):
            rows += [_box(f"s{s}", f, 10 + s, 0.3 * f, 0.0, 0.6, 0.8), _box(f"s{s}", f, 3, -5.0, 2.0 + 0.1 * f, 1.8, 4.5)]
    truth = pd.DataFrame(rows)
    return truth.assign(score=1.0, track_id=truth["track_id"] + 100), truth


def test_perfect_tracks_score_exactly_one():
    pred, truth = _perfect()
    mot, h = clear_mot(pred, truth), hota(pred, truth)
    for v in (mot["mota"], mot["idf1"], mot["motp"], h["hota"], h["deta"], h["assa"], h["loca"]):
        assert abs(v - 1.0) <= 1e-9
    assert len(h["HOTA_alpha"]) == 19 and all(abs(v - 1) <= 1e-9 for v in h["HOTA_alpha"])
    assert mot["id_switches"] == 0 and mot["mostly_tracked"] == 4


def test_hota_by_hand_split_track():
    # one truth track of 4 frames, predicted exactly but split into two tracks of 2 frames:
    # DetA 1, every match's association accuracy 2 / (2 + 2 + 0) = 0.5, HOTA = sqrt(0.5)
    truth = pd.DataFrame([_box("s", f, 0, 1.0) for f in range(4)])
    pred = truth.assign(track_id=[5, 5, 6, 6], score=1.0)
    h = hota(pred, truth)
    assert h["deta"] == pytest.approx(1.0) and h["assa"] == pytest.approx(0.5) and h["loca"] == pytest.approx(1.0)
    assert h["hota"] == pytest.approx(np.sqrt(0.5), abs=1e-12)
    assert clear_mot(pred, truth)["id_switches"] == 1


def test_hota_equals_trackeval_directly():
    pred, truth = _switch_case()
    s = 9 / 11
    data = {"num_timesteps": 4, "num_gt_dets": 8, "num_tracker_dets": 8, "num_gt_ids": 2, "num_tracker_ids": 4,
            "gt_ids": [np.array([0, 1])] * 4,
            "tracker_ids": [np.array([0, 2, 3]), np.array([0, 2]), np.array([1, 2]), np.array([1])],
            "similarity_scores": [np.array([[s, 0, 0], [0, s, 0]]), np.array([[s, 0], [0, s]]),
                                  np.array([[s, 0], [0, s]]), np.array([[s], [0]])]}
    metric = HOTA()
    direct = metric.combine_sequences({"s": metric.eval_sequence(data)})
    h = hota(pred, truth)
    assert h["hota"] == pytest.approx(float(np.mean(direct["HOTA"])), abs=1e-12)
    assert h["assa"] == pytest.approx(float(np.mean(direct["AssA"])), abs=1e-12)
    np.testing.assert_allclose(h["HOTA_alpha"], direct["HOTA"], atol=1e-12)
    # above alpha = 9/11 nothing matches: HOTA 0 there
    alphas = np.asarray(h["alpha"])
    assert all(v == 0 for v in np.asarray(h["HOTA_alpha"])[alphas > s]) and h["HOTA_alpha"][0] > 0.5


def test_hidden_truth_is_dropped_with_the_predictions_that_match_it():
    pred, truth = _perfect(1)
    hidden = (truth["track_id"] == 3) & truth["frame"].isin([2, 3])
    truth = truth.assign(visibility=np.where(hidden, 0.1, 0.9))
    # a missed hidden box is no miss, a matched one no false positive: still perfect
    assert clear_mot(pred[~hidden.to_numpy()], truth)["mota"] == pytest.approx(1.0)
    r = clear_mot(pred, truth)
    assert r["mota"] == pytest.approx(1.0) and r["num_objects"] == 10 and r["num_predictions"] == 10
    assert hota(pred, truth)["hota"] == pytest.approx(1.0)
    # without the ignore rule the missed hidden boxes would count
    assert clear_mot(pred[~hidden.to_numpy()], truth.drop(columns="visibility"))["misses"] == 2


def _occluded_truth():
    vis = [1.0] * 5 + [0.1] * 4 + [1.0] * 4  # hidden in frames 5..8
    return pd.DataFrame([_box("s", f, 7, 0.2 * f, visibility=v) for f, v in enumerate(vis)])


def test_occlusion_survival_and_frames_lost():
    truth = _occluded_truth()
    seen = truth[truth["visibility"] >= 0.3]
    same = seen.assign(track_id=42, score=1.0)
    ev = occlusion_survival(same, truth)
    assert len(ev) == 1
    e = ev.iloc[0]
    assert (e["first_hidden_frame"], e["hidden_frames"], e["last_match_before"], e["first_match_after"]) == (5, 4, 4, 9)
    assert bool(e["survived"]) and e["frames_lost"] == 9 - 4 - 1
    switched = same.assign(track_id=np.where(same["frame"] < 5, 42, 43))
    e2 = occlusion_survival(switched, truth).iloc[0]
    assert not e2["survived"] and e2["frames_lost"] == 4
    # tracked through the occlusion: nothing lost
    e3 = occlusion_survival(truth.assign(track_id=1, score=1.0), truth).iloc[0]
    assert e3["survived"] and e3["frames_lost"] == 0
    # never re-found: not survived, frames lost NaN
    e4 = occlusion_survival(same[same["frame"] < 5], truth).iloc[0]
    assert not e4["survived"] and np.isnan(e4["frames_lost"])
    s = occlusion_summary(pd.concat([ev, occlusion_survival(switched, truth), occlusion_survival(same[same["frame"] < 5], truth)]))
    assert s["events"] == 3 and s["survival"] == pytest.approx(1 / 3) and s["mean_frames_lost"] == pytest.approx(4.0)


def test_short_or_final_occlusions_are_no_events():
    truth = _occluded_truth()
    short = truth.assign(visibility=np.where(truth["frame"].isin([5, 6]), 0.1, 1.0))  # 2 frames < 3
    assert occlusion_survival(short.assign(track_id=1, score=1.0), short).empty
    final = truth[truth["frame"] < 9]  # never visible again
    assert occlusion_survival(final.assign(track_id=1, score=1.0), final).empty
    assert occlusion_summary(occlusion_survival(final, final))["survival"] is None


def test_size_spread_by_hand():
    truth = pd.DataFrame([_box("s", f, 0, 0.0, w=1.0, l=2.0) for f in range(6)])
    widths = np.array([1.0, 1.1, 0.9, 1.0, 1.1, 0.9])
    pred = truth.assign(track_id=5, width=widths, length=2.0, score=1.0)
    r = size_spread(pred, truth)
    assert r["tracks"] == 1 and r["width_std"] == pytest.approx(np.std(widths, ddof=1)) and r["length_std"] == 0.0
    assert size_spread(pred.iloc[:4], truth)["tracks"] == 0  # matched in fewer than 5 frames


def test_tracking_scores_end_to_end_json():
    # detections of two objects without ids: the tracker links them, the scores are perfect
    _, truth = _perfect(2)
    truth = truth.assign(visibility=1.0)
    det = truth.drop(columns=["track_id", "visibility"]).assign(score=0.9)
    r = tracking_scores(det, truth, dt=0.1)
    json.dumps(r, allow_nan=False)
    assert r["clear_mot"]["mota"] == pytest.approx(1.0) and r["hota"]["hota"] == pytest.approx(1.0)
    assert r["occlusion"]["events"] == 0 and r["tracked_boxes"] == len(det)
    assert r["clear_mot"]["mota"] == clear_mot(track_boxes(det), truth)["mota"]
    # a model's own ids are used as given: here swapped halfway for one object
    own = det.assign(track_id=np.where((det["x"] < -4) & (det["frame"] >= 3), 9, np.where(det["x"] < -4, 8, 1)))
    given = tracking_scores(own, truth.drop(columns="visibility"))
    assert given["tracker"] == "given ids" and given["occlusion"] is None
    assert given["clear_mot"]["id_switches"] == 2  # once in each sequence
    with pytest.raises(ValueError, match="twice"):
        tracking_scores(det.assign(track_id=0), truth)  # one id for two objects in a frame


def test_mot_events_are_motmetrics_own():
    """mot_events builds the event table that MOTAccumulator.update builds, frame by frame."""
    from dogma_bench.tracking.metrics import _Frame, mot_events

    rng = np.random.default_rng(1)
    for _ in range(80):
        acc = mm.MOTAccumulator(auto_id=False)
        frames, dists = [], []
        n_obj, n_hyp = rng.integers(1, 7), rng.integers(1, 7)
        for f in range(rng.integers(1, 40)):
            oids = rng.permutation(np.flatnonzero(rng.random(n_obj) < 0.7))
            hids = rng.permutation(np.flatnonzero(rng.random(n_hyp) < 0.7) + 100)
            dist = rng.random((len(oids), len(hids)))
            dist[dist > 0.6] = np.nan
            acc.update(oids, hids, dist, frameid=f)
            empty = np.zeros((0, 5))
            frames.append(_Frame(f, oids, empty, hids, empty, np.zeros(0)))
            dists.append(dist)
        pd.testing.assert_frame_equal(mot_events(frames, dists), acc.events)


def test_num_fragmentations_is_motmetrics_own():
    """Our array form of num_fragmentations counts what motmetrics' per-object loop counts."""
    from dogma_bench.tracking.metrics import num_fragmentations

    rng = np.random.default_rng(0)
    for _ in range(60):
        acc = mm.MOTAccumulator(auto_id=False)
        n_obj, n_hyp = rng.integers(1, 6), rng.integers(1, 6)
        for f in range(rng.integers(1, 40)):
            oids = np.flatnonzero(rng.random(n_obj) < 0.7)
            hids = np.flatnonzero(rng.random(n_hyp) < 0.7) + 100
            dist = rng.random((len(oids), len(hids)))
            dist[dist > 0.6] = np.nan
            acc.update(oids, hids, dist, frameid=f)
        own = mm.metrics.create().compute(acc, metrics=["num_fragmentations", "obj_frequencies"], return_cached=True,
                                          return_dataframe=False)
        assert num_fragmentations(mm.metrics.events_to_df_map(acc.events), own["obj_frequencies"]) == own["num_fragmentations"]


def _random_hota_data(rng, frames: int) -> dict:
    """A sequence for TrackEval's HOTA: ids drawn per frame, IoU-like similarities with exact ties,
    zeros and empty frames."""
    n_gt, n_tr = int(rng.integers(1, 12)), int(rng.integers(1, 15))
    data = {"gt_ids": [], "tracker_ids": [], "similarity_scores": [], "num_timesteps": frames}
    for _ in range(frames):
        g = np.sort(rng.choice(n_gt, int(rng.integers(0, n_gt + 1)), replace=False))
        t = np.sort(rng.choice(n_tr, int(rng.integers(0, n_tr + 1)), replace=False))
        sim = rng.random((len(g), len(t)))
        sim[rng.random(sim.shape) < 0.4] = 0.0
        sim[rng.random(sim.shape) < 0.1] = 0.5  # ties, and a value on an alpha
        data["gt_ids"].append(g)
        data["tracker_ids"].append(t)
        data["similarity_scores"].append(sim)
    for key, count in (("gt_ids", "num_gt_ids"), ("tracker_ids", "num_tracker_ids")):  # ids 0..n-1 of those seen, as hota_data
        seen = np.unique(np.concatenate(data[key]))
        data[key] = [np.searchsorted(seen, ids) for ids in data[key]]
        data[count] = len(seen)
    data["num_gt_dets"] = int(sum(len(g) for g in data["gt_ids"]))
    data["num_tracker_dets"] = int(sum(len(t) for t in data["tracker_ids"]))
    return data


def test_hota_sequence_equals_trackevals_eval_sequence_exactly():
    from dogma_bench.tracking.metrics import hota_sequence

    rng = np.random.default_rng(11)
    metric = HOTA()
    cases = [_random_hota_data(rng, int(rng.integers(1, 40))) for _ in range(60)]
    empty = _random_hota_data(rng, 5)
    cases.append({**empty, "tracker_ids": [np.zeros(0, np.int64)] * 5, "num_tracker_dets": 0,
                  "similarity_scores": [np.zeros((len(g), 0)) for g in empty["gt_ids"]]})
    for data in cases:
        ours, theirs = hota_sequence(metric, data), metric.eval_sequence(data)
        assert ours.keys() == theirs.keys()
        for field in theirs:
            assert np.array_equal(ours[field], theirs[field]), field
    assert sum(np.asarray(metric.eval_sequence(d)["HOTA_TP"]).sum() > 0 for d in cases) > 40


def test_id_global_assignment_is_motmetrics_own():
    """The array form of the IDF1 assignment gives motmetrics' matrices, assignment and cost."""
    from dogma_bench.tracking.metrics import id_global_assignment

    rng = np.random.default_rng(5)
    for case in range(60):
        acc = mm.MOTAccumulator(auto_id=False)
        n_obj, n_hyp = rng.integers(1, 8), rng.integers(1, 8)
        for f in range(rng.integers(1, 40)):
            oids = rng.permutation(np.flatnonzero(rng.random(n_obj) < 0.7)) * 3 + 7
            hids = rng.permutation(np.flatnonzero(rng.random(n_hyp) < 0.7) + 100)
            dist = rng.random((len(oids), len(hids)))
            dist[dist > 0.6] = np.nan
            acc.update(oids, hids, dist, frameid=2 * f + case % 3)  # frame numbers with gaps
        df = mm.metrics.events_to_df_map(acc.events)
        own, ours = mm.metrics.id_global_assignment(df), id_global_assignment(df)
        for key in ("fpmatrix", "fnmatrix", "costs", "rids", "cids"):
            np.testing.assert_array_equal(ours[key], own[key], err_msg=key)
        assert ours["min_cost"] == own["min_cost"]
