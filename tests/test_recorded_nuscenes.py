"""nuScenes sweeps through the devkit, from a DATAROOT the test writes in the devkit's layout."""

import json

import numpy as np
import pytest

pytest.importorskip("nuscenes.nuscenes", reason="the nuScenes devkit is installed by setup.sh")

from dogma_bench.cli import main  # noqa: E402
from dogma_bench.recorded.nuscenes import import_nuscenes  # noqa: E402
from dogma_bench.store import StoreError, open_store  # noqa: E402
from dogma_bench.store.check import check_store  # noqa: E402
from tests.nuscenes_layout import DT, HEADING, KEY_EVERY, WALL_Y, boxes, scanner_xy, write_nuscenes  # noqa: E402


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    root = write_nuscenes(tmp_path_factory.mktemp("nuscenes") / "data")
    out = root.parent / "nu.zarr"
    result = import_nuscenes(root, str(out), scene="scene-0061", grid="tiny")
    return root, out, result


def test_a_nuscenes_scene_becomes_a_store_with_its_key_frame_boxes(imported):
    root, out, result = imported
    store = open_store(out)
    seq = "nuscenes-scene-0061"
    assert store.sequences == [seq] and check_store(store) == [] and result.frames == 7
    assert store.dt == pytest.approx(DT, abs=1e-6)
    poses = store.ego_pose(seq)
    assert np.abs(poses[:, :2] - np.stack([scanner_xy(t) for t in range(7)])).max() < 1e-6
    assert np.allclose(poses[:, 2], HEADING)
    truth = store.truth_boxes(seq)
    assert sorted(set(truth["frame"])) == [0, 3, 6]  # key frames only
    assert sorted(set(truth["cls"].astype(str))) == ["car", "pedestrian"]  # the parked bicycle and the truck are ignored
    for row in truth.itertuples():
        want = {"car": "inst-car", "pedestrian": "inst-ped"}[str(row.cls)]
        x, y, w, l, a = next(b for n, _, _, b in boxes(row.frame) if n == want)
        sx, sy = scanner_xy(row.frame)
        assert abs(row.x - (x - sx)) < 0.01 and abs(row.y - (y - sy)) < 0.01
        assert (row.width, row.length) == pytest.approx((w, l)) and abs(row.yaw - a) < np.deg2rad(0.5)
    assert set(truth.loc[truth["cls"] == "pedestrian", "visibility"]) == {0.5}
    car = truth[truth["cls"] == "car"]
    assert np.allclose(car["vy"], 4.0, atol=1e-6) and car["track_id"].nunique() == 1
    care = store.truth_care(seq)
    assert not care[[t for t in range(7) if t % KEY_EVERY]].any()  # the sweeps between key frames are not annotated
    assert care[0].mean() > 0.9 and not care[0].all()  # the truck's and the bicycle's footprints are ignored
    assert store.labels_status(seq) in ("generated", "unavailable (moving ego)")


def test_the_nuscenes_sweeps_are_placed_level_in_the_grid(imported):
    _, out, _ = imported
    store = open_store(out)
    seq = store.sequences[0]
    dogma = store.dogma(seq, slice(6, 7))[0]
    sx, sy = scanner_xy(6)
    g = store.grid
    r, c = g.cell_of(0.0, WALL_Y - sy - 0.05)
    assert dogma[0, r, c] > 0.6  # the wall, where it stands, not turned by the sensor's mounting
    r, c = g.cell_of(0.0, (WALL_Y - sy) / 2)
    assert dogma[1, r, c] > 0.4  # the ground between is free


def test_nuscenes_errors_name_the_file_and_the_field(tmp_path, capsys):
    root = write_nuscenes(tmp_path / "data", sweeps=4)
    code = main(["import-nuscenes", str(root), "--scene", "scene-9999", "--out", str(tmp_path / "a.zarr"), "--grid", "tiny"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "scene.json: no scene named 'scene-9999'; there are scene-0061" in err[0]
    table = root / "v1.0-mini" / "ego_pose.json"
    records = json.loads(table.read_text())
    records[1]["translation"] = [1.0, "north", 0.0]
    table.write_text(json.dumps(records))
    with pytest.raises(StoreError, match="ego_pose.json: record ep-1: field translation must be 3 finite numbers"):
        import_nuscenes(root, str(tmp_path / "b.zarr"), scene="scene-0061", grid="tiny")
    (root / "v1.0-mini" / "instance.json").unlink()
    with pytest.raises(StoreError, match="instance.json: missing"):
        import_nuscenes(root, str(tmp_path / "b.zarr"), scene="scene-0061", grid="tiny")
    assert not (tmp_path / "a.zarr").exists() and not (tmp_path / "b.zarr").exists()
