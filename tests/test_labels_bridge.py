import numpy as np
import pandas as pd
import pytest
import zarr

from dogma_bench.grid import GridSpec
from dogma_bench.labels import generate_labels, label_tracks
from dogma_bench.labels.bridge import BridgeRule
from dogma_bench.geometry import rasterize_box

DT = 0.1


def _walker(start, velocity, frames, hidden=(), size=(0.5, 0.4)):
    """Per frame one detection row ``x, y, width, length, yaw, cells`` of an object moving at
    ``velocity`` (m/s) from ``start``; no detection in the ``hidden`` frames."""
    out = []
    for t in range(frames):
        x, y = np.asarray(start) + np.asarray(velocity) * t * DT
        out.append(np.zeros((0, 6)) if t in hidden else np.array([[x, y, size[0], size[1], 0.0, 6.0]]))
    return out


def _merge(*seqs):
    return [np.concatenate(rows) for rows in zip(*seqs)]


def test_a_walker_hidden_for_2_5_s_is_carried_through_the_gap():
    hidden = range(20, 45)
    boxes = label_tracks(_walker((-5.0, 1.0), (1.4, 0.2), 70, hidden), DT)
    assert boxes["track_id"].nunique() == 1 and set(boxes["frame"]) == set(range(70))
    occ = boxes[boxes["occluded"]]
    assert set(occ["frame"]) == set(hidden) and not boxes[~boxes["occluded"]]["frame"].isin(hidden).any()
    t = occ["frame"].to_numpy()
    err = np.hypot(occ["x"] - (-5.0 + 1.4 * t * DT), occ["y"] - (1.0 + 0.2 * t * DT))
    assert err.max() < 0.1
    assert occ["vx"].to_numpy() == pytest.approx(1.4, abs=0.1)


def test_short_gaps_stay_unflagged_and_bridging_can_be_turned_off():
    short = label_tracks(_walker((-5.0, 1.0), (1.4, 0.0), 60, range(20, 24)), DT)
    assert short["track_id"].nunique() == 1 and not short["occluded"].any()  # the association joins it
    off = label_tracks(_walker((-5.0, 1.0), (1.4, 0.0), 70, range(20, 45)), DT, bridge=BridgeRule(max_seconds=0))
    assert off["track_id"].nunique() == 2 and not off["occluded"].any()


def test_a_walker_who_turns_while_hidden_is_carried_through():
    # east at 1.4 m/s, then 45 degrees left from frame 37 (hidden 20-39): the backward prediction
    # from after the turn misses by 1.9 m, the forward one by 0.3 m
    heading = np.where(np.arange(70) < 37, 0.0, np.pi / 4)
    steps = 1.4 * DT * np.stack([np.cos(heading), np.sin(heading)], axis=1)
    pos = np.array([-5.0, 1.0]) + np.vstack([np.zeros(2), np.cumsum(steps, axis=0)[:-1]])
    dets = [np.zeros((0, 6)) if 20 <= t < 40 else np.array([[*pos[t], 0.5, 0.4, 0.0, 6.0]]) for t in range(70)]
    boxes = label_tracks(dets, DT)
    assert boxes["track_id"].nunique() == 1 and boxes["occluded"].sum() == 20
    occ = boxes[boxes["occluded"]]
    err = np.hypot(occ["x"] - pos[occ["frame"], 0], occ["y"] - pos[occ["frame"], 1])
    assert err.max() < 0.5


def test_two_different_objects_are_not_joined():
    leaving = _walker((-5.0, 1.0), (1.4, 0.0), 70, range(20, 70))
    arriving = _walker((0.0, -6.0), (0.0, 1.4), 70, range(0, 45))  # elsewhere, another direction
    boxes = label_tracks(_merge(leaving, arriving), DT)
    assert boxes["track_id"].nunique() == 2 and not boxes["occluded"].any()


def test_motion_that_does_not_agree_from_both_sides_is_not_joined():
    # the second fragment starts where the first would be, but walks back: its backward prediction misses
    leaving = _walker((-5.0, 1.0), (1.4, 0.0), 70, range(20, 70))
    back = [np.zeros((0, 6))] * 45 + _walker((-5.0 + 1.4 * 4.5 + 1.4 * 4.5, 1.0), (-1.4, 0.0), 70)[45:]
    boxes = label_tracks(_merge(leaving, back), DT)
    assert boxes["track_id"].nunique() == 2 and not boxes["occluded"].any()


def test_a_different_size_or_a_gap_too_long_is_not_joined():
    car_after = [np.zeros((0, 6))] * 45 + _walker((-5.0, 1.0), (1.4, 0.0), 70, size=(1.8, 4.2))[45:]
    ped_before = _walker((-5.0, 1.0), (1.4, 0.0), 70, range(20, 70))
    assert label_tracks(_merge(ped_before, car_after), DT)["track_id"].nunique() == 2
    long_gap = label_tracks(_walker((-5.0, 1.0), (1.0, 0.0), 100, range(20, 65)), DT, bridge=BridgeRule(max_seconds=4.0))
    assert long_gap["track_id"].nunique() == 2 and not long_gap["occluded"].any()
    assert label_tracks(_walker((-5.0, 1.0), (1.0, 0.0), 100, range(20, 65)), DT,
                        bridge=BridgeRule(max_seconds=5.0))["track_id"].nunique() == 1


def test_the_path_must_cross_unknown_ground_not_ground_seen_free():
    grid = GridSpec(96, 96, 0.2)
    dets = _walker((-5.0, 1.0), (1.4, 0.2), 70, range(20, 45))
    unknown = np.full((70, *grid.shape), 0.5, np.float32)
    free = np.full((70, *grid.shape), 0.1, np.float32)
    assert label_tracks(dets, DT, p_occ=unknown, resolution=0.2)["track_id"].nunique() == 1
    assert label_tracks(dets, DT, p_occ=free, resolution=0.2)["track_id"].nunique() == 2


def _occluded_scene(T: int = 100):
    """A DOGMa (masses) of a walker passing behind an occluder: free ground around, the shadow
    of a parked object unknown (no mass), the walker occupied wherever it is outside the shadow."""
    grid = GridSpec(96, 96, 0.2)
    dogma = np.zeros((T, 7, *grid.shape), np.float32)
    dogma[:, 1] = 0.8
    xs, _ = grid.cell_centers()
    shadow = (xs > -1.0) & (xs < 2.0)  # a band of unknown cells the walker crosses, 3 m wide
    dogma[:, 1][:, shadow] = 0.0
    for t in range(T):
        mask = np.zeros(grid.shape, bool)
        rasterize_box(mask, grid, -6.0 + 0.12 * t, 1.0, 0.6, 0.6, 0.0)
        mask &= ~shadow
        dogma[t, 0][mask] = 0.95
        dogma[t, 1][mask] = 0.0
    return dogma, grid


def test_generate_labels_bridges_a_walker_behind_an_occluder():
    dogma, grid = _occluded_scene()
    _, boxes = generate_labels(dogma, grid, DT)
    assert boxes["track_id"].nunique() == 1
    occ = boxes[boxes["occluded"]]
    assert len(occ) >= 15  # about 3.6 m / 1.2 m/s hidden, less the frames partly seen
    err = np.abs(occ["x"].to_numpy() - (-6.0 + 0.12 * occ["frame"].to_numpy()))
    # the labels place a box on this blur-free DOGMa 0.15-0.2 m away from the sensor when seen; the
    # bridge runs between such placements on either side
    assert np.median(err) < 0.3 and err.max() < 0.5 and np.abs(occ["y"] - 1.0).max() < 0.3


@pytest.fixture(scope="module")
def tiny_store(tmp_path_factory):
    from tests.conftest import DATASETS

    from dogma_bench.pipeline import build_store

    out = tmp_path_factory.mktemp("bridge") / "s.zarr"
    build_store(DATASETS / "tiny.toml", out, sequences=1, workers=1, progress=False)
    return out


def _with_occluded_labels(src, dst):
    """A copy of ``src`` whose label boxes have every other row of seq-00000 marked occluded."""
    import shutil

    from dogma_bench.store import open_store
    from dogma_bench.store.fingerprint import finalize_store, restamp_digest
    from dogma_bench.store.format import LABEL_BOX_COLUMNS
    from dogma_bench.store.tables import write_table

    shutil.copytree(src, dst)
    boxes = open_store(dst).label_boxes("seq-00000").drop(columns="sequence")
    boxes["occluded"] = np.arange(len(boxes)) % 2 == 1
    root = zarr.open_group(str(dst), mode="r+")
    group = root["sequences/seq-00000"]
    write_table(group, "labels/boxes", boxes, LABEL_BOX_COLUMNS)
    restamp_digest(group)
    finalize_store(root, ["seq-00000"])
    return boxes


def test_occluded_round_trips_through_a_store_and_older_stores_read_it_as_false(tiny_store, tmp_path):
    import shutil

    from dogma_bench.store import open_store
    from dogma_bench.store.check import check_store
    from dogma_bench.store.fingerprint import finalize_store, restamp_digest

    out = tmp_path / "s.zarr"
    written = _with_occluded_labels(tiny_store, out)
    store = open_store(out)
    boxes = store.label_boxes("seq-00000")
    assert boxes["occluded"].dtype == bool and check_store(store) == []
    assert np.array_equal(boxes["occluded"].to_numpy(), written["occluded"].to_numpy()) and boxes["occluded"].any()
    # a store written before the column existed: no array, not in the table's column list
    old_path = tmp_path / "old.zarr"
    shutil.copytree(tiny_store, old_path)
    root = zarr.open_group(str(old_path), mode="r+")
    group = root["sequences/seq-00000"]
    table = group["labels/boxes"]
    del table["occluded"]
    table.attrs["columns"] = [c for c in table.attrs["columns"] if c != "occluded"]
    restamp_digest(group)
    finalize_store(root, ["seq-00000"])
    old = open_store(old_path)
    assert check_store(old) == []
    read = old.label_boxes("seq-00000")
    assert read["occluded"].dtype == bool and not read["occluded"].any() and len(read) == len(boxes)
    # but a column listed and then lost is damage
    table.attrs["columns"] = [*table.attrs["columns"], "occluded"]
    assert any("occluded: missing" in p for p in check_store(open_store(old_path)))


def test_training_windows_ignore_occluded_labels_or_take_them_as_positives(tiny_store, tmp_path):
    from dogma_bench.store import open_store
    from dogma_bench.store.torch_dataset import DogmaWindows

    out = tmp_path / "s.zarr"
    boxes = _with_occluded_labels(tiny_store, out)
    frames = boxes["frame"].to_numpy()
    window = 10
    split = next(s for s, ids in open_store(out).splits.items() if "seq-00000" in ids)
    ignore = DogmaWindows(str(out), split, window=window, occluded="ignore")
    positive = DogmaWindows(str(out), split, window=window, occluded="positive")
    i = next(k for k, (_, start) in enumerate(ignore.items)
             if boxes["occluded"][(frames >= start) & (frames < start + window)].any())
    start = ignore.items[i][1]
    in_window = boxes[(frames >= start) & (frames < start + window)]
    a, b = ignore[i], positive[i]
    assert len(a["boxes"]) == int((~in_window["occluded"]).sum()) and len(a["ignored"]) == int(in_window["occluded"].sum())
    assert len(b["boxes"]) == len(in_window) and "ignored" not in b
    with pytest.raises(ValueError, match="occluded must be one of"):
        DogmaWindows(str(out), split, window=window, occluded="keep")


def test_against_labels_occluded_label_boxes_score_as_hidden_truth(tiny_store, tmp_path):
    from dogma_bench.evaluate.run import reference_tables
    from dogma_bench.store import open_store

    out = tmp_path / "s.zarr"
    boxes = _with_occluded_labels(tiny_store, out)
    store = open_store(out)
    split = next(s for s, ids in store.splits.items() if "seq-00000" in ids)
    ref = reference_tables(store, split, "labels")
    assert np.array_equal(ref["visibility"].to_numpy() < 0.3, boxes["occluded"].to_numpy())
    assert "visibility" not in reference_tables(open_store(tiny_store), split, "labels").columns


def test_bridged_quality_counts_spanned_hidden_truth_wrong_and_false_bridges():
    from dogma_bench.labels.quality import bridged_quality

    frames = np.arange(30)
    vis = np.where((frames >= 10) & (frames < 20), 0.0, 1.0)
    truth = pd.DataFrame({"sequence": "s", "frame": frames, "track_id": 7, "x": 0.1 * frames, "y": 1.0, "width": 0.5,
                          "length": 0.5, "yaw": 0.0, "visibility": vis, "cls": "pedestrian"})
    right = truth.assign(track_id=0, occluded=vis < 0.3)
    right.loc[right["frame"] == 15, "x"] += 0.2  # one box off by 0.2 m: IoU 0.43
    q = bridged_quality(right, truth, 20.0)
    assert q["bridges"] == 1 and q["wrong_bridges"] == 0 and q["spanned_hidden_truth"] == 10
    assert q["spanned_recall@0.3"] == 1.0 and q["spanned_recall@0.5"] == pytest.approx(0.9)
    assert q["hidden_recall@0.3"] == {"before": 0.0, "after": 1.0, "bridged": 1.0} and q["false_boxes"] == 0
    assert q["hidden_between_visible"] == 10 and q["between_recall@0.3"]["after"] == 1.0
    assert q["centre"]["pairs"] == 10 and q["centre"]["median"] == pytest.approx(0.0)
    # a bridge from this walker to another one, its hidden boxes on nothing
    other = truth.assign(track_id=8, y=5.0, visibility=1.0)
    wrong = pd.concat([right[right["frame"] < 10], right[right["frame"] >= 10].assign(y=5.0)], ignore_index=True)
    q = bridged_quality(wrong, pd.concat([truth, other[other["frame"] >= 20]], ignore_index=True), 20.0)
    assert q["bridges"] == 1 and q["wrong_bridges"] == 1 and q["false_boxes"] == 10 and q["spanned_hidden_truth"] == 0


def test_viewer_draws_occluded_label_boxes_faded_and_named_hidden():
    from dogma_bench.viz.rerun_log import log_labels

    logged = {}
    rows = pd.DataFrame({"track_id": [1, 2], "x": [0.0, 1.0], "y": [0.0, 0.0], "width": 0.5, "length": 0.4, "yaw": 0.0,
                         "occluded": [False, True]})
    log_labels(lambda path, archetype: logged.__setitem__(path, archetype), rows, GridSpec(64, 64, 0.2), None)
    strips = logged["grid/labels"]
    assert strips.labels.as_arrow_array().to_pylist() == ["L1", "L2 hidden"]
    alpha = [c & 0xFF for c in strips.colors.as_arrow_array().to_pylist()]  # packed RGBA
    assert alpha[0] == 255 and alpha[1] < 255
    assert log_labels(lambda path, archetype: None, rows.drop(columns="occluded"), GridSpec(64, 64, 0.2), None) is None


def test_label_quality_refuses_no_bridge_with_stored(tiny_store, capsys):
    from dogma_bench.cli import main

    assert main(["label-quality", str(tiny_store), "--stored", "--no-bridge"]) == 2
    assert "error: --no-bridge makes the labels anew" in capsys.readouterr().err
