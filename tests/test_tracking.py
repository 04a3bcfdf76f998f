"""The baseline tracker: identities through crossings and short occlusions, birth and death."""

import numpy as np
import pandas as pd
import pytest

from dogma_bench.tracking import TrackerParams, track_boxes


def _rows(obj, frames, x0, y0, vx, vy, width=0.6, length=0.6, yaw=0.0, score=0.9, seq="s", noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    f = np.asarray(list(frames))
    return pd.DataFrame({"sequence": seq, "frame": f, "x": x0 + vx * 0.1 * f + rng.normal(0, noise, len(f)),
                         "y": y0 + vy * 0.1 * f + rng.normal(0, noise, len(f)), "width": width, "length": length,
                         "yaw": yaw, "score": score, "obj": obj})


def _one_id_per_object(out):
    per_obj = out.groupby("obj")["track_id"].nunique()
    per_id = out.groupby("track_id")["obj"].nunique()
    return (per_obj == 1).all() and (per_id == 1).all()


def test_two_crossing_cars_keep_their_ids():
    # a car driving east and one driving north meet at the origin in frame 20 (5 m/s, 0.5 m a frame)
    a = _rows("a", range(41), -10, 0, 5, 0, width=1.8, length=4.5, yaw=0.0, noise=0.05, seed=1)
    b = _rows("b", range(41), 0, -10, 0, 5, width=1.8, length=4.5, yaw=np.pi / 2, noise=0.05, seed=2)
    out = track_boxes(pd.concat([a, b], ignore_index=True))
    assert len(out) == 82 and out["track_id"].dtype == np.int64
    assert _one_id_per_object(out) and out["track_id"].nunique() == 2


def test_two_crossing_pedestrians_keep_their_ids():
    # tiny boxes crossing diagonally: the distance gate and the velocity carry them through
    a = _rows("a", range(30), -2.9, -2.9, 2, 2, noise=0.02, seed=3)
    b = _rows("b", range(30), -2.9, 2.9, 2, -2, noise=0.02, seed=4)
    out = track_boxes(pd.concat([a, b], ignore_index=True))
    assert len(out) == 60 and _one_id_per_object(out)


def test_hidden_object_is_reacquired_with_its_id():
    frames = [f for f in range(25) if f not in (10, 11, 12)]  # no detections for 3 frames
    det = _rows("a", frames, -3, 1, 3, 0)  # 0.3 m a frame: 1.2 m from the last detection on return
    out = track_boxes(det)
    assert len(out) == len(det) and out["track_id"].nunique() == 1
    # 1.2 m is beyond the distance gate: only the coasted (predicted) position re-finds it; with
    # max_age 2 the track is dead by then and the object comes back under a new id
    assert track_boxes(det, TrackerParams(max_age=2))["track_id"].nunique() == 2


def test_death_after_max_age_missed_frames():
    for gap, ids in ((4, 1), (5, 1), (6, 2)):
        frames = [f for f in range(30) if not 10 <= f < 10 + gap]
        out = track_boxes(_rows("a", frames, 0, 0, 0, 0), TrackerParams(max_age=5))
        assert out["track_id"].nunique() == ids, gap
        assert len(out) == len(frames)


def test_birth_needs_min_hits():
    p = TrackerParams(min_hits=3)
    assert track_boxes(_rows("a", range(2), 0, 0, 1, 0), p).empty
    out = track_boxes(_rows("a", range(3), 0, 0, 1, 0), p)
    assert out["frame"].tolist() == [0, 1, 2] and out["track_id"].tolist() == [0, 0, 0]
    assert track_boxes(_rows("a", range(3), 0, 0, 1, 0), p.replace(backfill=False))["frame"].tolist() == [2]
    # hits must be consecutive: a tentative track dies at its first miss
    assert track_boxes(_rows("a", [0, 1, 3, 4], 0, 0, 0, 0), p).empty
    assert len(track_boxes(_rows("a", [0], 0, 0, 0, 0), p.replace(min_hits=1))) == 1


def test_low_scores_ignored_sequences_apart_and_rows_kept_as_given():
    a = _rows("a", range(10), 0, 0, 1, 0, score=0.9, seq="s1")
    weak = _rows("w", range(10), 5, 5, 0, 0, score=0.2, seq="s1")
    b = _rows("b", range(10), 0, 0, 1, 0, score=0.8, seq="s2")
    det = pd.concat([a, weak, b], ignore_index=True)
    out = track_boxes(det, TrackerParams(min_score=0.5))
    assert set(out["obj"]) == {"a", "b"} and len(out) == 20
    assert (out.groupby("sequence")["track_id"].unique().map(list) == pd.Series({"s1": [0], "s2": [0]})).all()
    pd.testing.assert_frame_equal(out.drop(columns="track_id"), det.loc[out.index])  # rows unchanged, score kept


def test_given_track_ids_are_used_as_given():
    det = _rows("a", range(5), 0, 0, 1, 0).assign(track_id=np.array([4, 4, 9, 9, 9]))
    assert track_boxes(det) is det
    assert track_boxes(det, TrackerParams(use_given_ids=False))["track_id"].nunique() == 1


@pytest.mark.parametrize("field,value", [("min_score", 1.5), ("iou_min", -0.1), ("distance_max", -1.0), ("min_hits", 0),
                                         ("max_age", -1), ("position_std", 0.0), ("accel_std", float("nan")),
                                         ("min_hits", 2.5), ("backfill", 1)])
def test_params_validated_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        TrackerParams(**{field: value})
    with pytest.raises(Exception):
        TrackerParams().min_score = 0.1  # frozen
