"""KITTI raw drives and tracking sequences, written in their layouts by the tests, imported."""

from pathlib import Path

import numpy as np
import pytest

from dogma_bench.cli import main
from dogma_bench.recorded.kitti import detect_layout, import_kitti
from dogma_bench.store import StoreError, open_store
from dogma_bench.store.check import check_store
from tests.kitti_layouts import HEADING, WALL_Y, write_raw_drive, write_tracking


@pytest.fixture(scope="module")
def raw(tmp_path_factory):
    root = tmp_path_factory.mktemp("raw")
    folder, drive = write_raw_drive(root)
    out = root / "raw.zarr"
    result = import_kitti(folder, str(out), grid="tiny")
    return folder, drive, out, result


def test_a_raw_drive_gets_its_poses_from_oxts_and_dt_from_timestamps(raw):
    folder, drive, out, result = raw
    assert detect_layout(folder) == "raw"
    store = open_store(out)
    seq = "kitti-2011_09_26_drive_0001_sync"
    assert store.sequences == [seq] and check_store(store) == []
    assert result.frames == drive.frames and result.frames_per_second > 0
    assert store.dt == pytest.approx(0.104, abs=1e-6)
    poses = store.ego_pose(seq)
    expected = np.stack([drive.scanner_pose(t) for t in range(drive.frames)])
    assert np.abs(poses[:, :2] - expected[:, :2]).max() < 0.01  # Mercator round trip and the IMU-to-velodyne offset
    assert np.abs(poses[:, 2] - HEADING).max() < np.deg2rad(0.05)
    # the same label call as a build: a moving ego is labelled once the label generation handles it
    assert store.labels_status(seq) in ("generated", "unavailable (moving ego)")
    assert len(store.truth_boxes(seq)) == 0


def test_a_raw_drive_sees_the_wall_where_it_stands(raw):
    _, drive, out, _ = raw
    store = open_store(out)
    seq = store.sequences[0]
    last = drive.frames - 1
    px, py, _ = drive.scanner_pose(last)
    dogma = store.dogma(seq, slice(last, last + 1))[0]
    g = store.grid
    wall = WALL_Y - py  # the wall, in this frame's grid
    r, c = g.cell_of(-2.0, wall - 0.05)
    assert g.contains(-2.0, wall) and dogma[0, r, c] > 0.6
    r, c = g.cell_of(-2.0, wall / 2)
    assert dogma[1, r, c] > 0.5  # free between the car and the wall


def test_raw_drive_errors_name_the_file_and_the_field(tmp_path, capsys):
    folder, _ = write_raw_drive(tmp_path / "a", frames=3)
    bad = folder / "oxts" / "data" / "0000000001.txt"
    bad.write_text(bad.read_text().replace(bad.read_text().split()[5], "north", 1))
    code = main(["import-kitti", str(folder), "--out", str(tmp_path / "a.zarr"), "--grid", "tiny"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error:")
    assert "0000000001.txt" in err[0] and "field yaw" in err[0]
    folder, _ = write_raw_drive(tmp_path / "b", frames=3)
    stamps = folder / "velodyne_points" / "timestamps.txt"
    stamps.write_text("\n".join(stamps.read_text().splitlines()[:2]) + "\n")
    with pytest.raises(StoreError, match="timestamps.txt: 2 timestamps for 3 sweeps"):
        import_kitti(folder, str(tmp_path / "b.zarr"), grid="tiny")
    stamps.write_text("2011-09-26 13:02:25.1\n2011-09-26 13:02:25.0\n2011-09-26 13:02:25.3\n")
    with pytest.raises(StoreError, match="timestamps.txt: line 2, field timestamp: not later"):
        import_kitti(folder, str(tmp_path / "b.zarr"), grid="tiny")
    assert not (tmp_path / "b.zarr").exists()  # nothing written before the recording was read


@pytest.fixture(scope="module")
def tracking(tmp_path_factory):
    root = tmp_path_factory.mktemp("tracking")
    training, drive = write_tracking(root)
    out = root / "tracking.zarr"
    import_kitti(training, str(out), grid="tiny")
    return training, drive, out


def _wrap_pi(a):
    return (np.asarray(a) + np.pi / 2) % np.pi - np.pi / 2


def test_tracking_boxes_round_trip_into_the_grid_frame(tracking):
    training, drive, out = tracking
    assert detect_layout(training) == "tracking"
    store = open_store(out)
    seq = "kitti-tracking-0000"
    assert store.sequences == [seq] and check_store(store) == []
    truth = store.truth_boxes(seq)
    assert sorted(truth["track_id"].unique()) == [3, 7]  # the truck is not a benchmark class
    assert dict(zip(truth["track_id"], truth["cls"].astype(str))) == {3: "car", 7: "pedestrian"}
    assert len(truth) == 2 * drive.frames
    for row in truth.itertuples():
        px, py, _ = drive.scanner_pose(row.frame)
        box = dict((tid, b) for tid, _, b in drive.boxes(row.frame))[row.track_id]
        assert abs(row.x - (box[0] - px)) < 0.01 and abs(row.y - (box[1] - py)) < 0.01  # within 1 cm
        assert (row.width, row.length) == pytest.approx(box[2:4], abs=1e-5)
        assert abs(np.rad2deg(_wrap_pi(row.yaw - box[4]))) < 0.5  # within 0.5°
    car = truth[truth["track_id"] == 3]
    assert np.allclose(car["vx"], 0.0, atol=0.05) and np.allclose(car["vy"], 4.0, atol=0.05)  # 0.4 m per 0.1 s, north
    assert set(truth["visibility"]) == {1.0, 0.6, 0.3}


def test_tracking_care_mask_is_the_camera_view_less_the_ignore_regions(tracking):
    training, drive, out = tracking
    store = open_store(out)
    seq = store.sequences[0]
    care = store.truth_care(seq)
    g = store.grid
    assert care.shape == (drive.frames, g.rows, g.cols)
    attrs = store.group(seq).attrs["recorded"]
    fov = attrs["field_of_view"]["degrees"]
    assert 80.0 < fov < 83.0  # image 2: 1242 pixels at a focal length of 721.5
    x, y = g.cell_centers()
    c, s = np.cos(-HEADING), np.sin(-HEADING)
    fwd, left = c * x - s * y, s * x + c * y  # cell centres in the scanner's frame
    bearing = np.degrees(np.arctan2(left, fwd))
    assert not care[0][(np.abs(bearing) > 50) & (np.hypot(x, y) > 2)].any()  # behind and beside the camera: not annotated
    # the don't-care region: image columns 900-1000, from 1 m before where its bottom row meets the ground (~5.2 m) on
    rng_m = np.hypot(x, y)
    wedge = (bearing < -23.5) & (bearing > -27.0)
    assert not care[0][wedge & (rng_m > 5.5)].any() and care[0][wedge & (rng_m > 2.5) & (rng_m < 3.8)].all()
    assert care[0][(np.abs(bearing) < 15) & (rng_m > 3)].all()
    truck = [b for tid, _, b in drive.boxes(0) if tid == 9][0]
    px, py, _ = drive.scanner_pose(0)
    if g.contains(truck[0] - px, truck[1] - py):
        r, col = g.cell_of(truck[0] - px, truck[1] - py)
        assert not care[0, r, col]  # the truck's footprint is an ignore region
    for row in store.truth_boxes(seq).itertuples():
        if g.contains(row.x, row.y):
            r, col = g.cell_of(row.x, row.y)
            assert care[row.frame, r, col]  # every labelled box lies where truth was annotated


def test_tracking_errors_name_the_file_and_the_field(tmp_path, capsys):
    training, _ = write_tracking(tmp_path / "t", frames=2)
    labels = training / "label_02" / "0000.txt"
    lines = labels.read_text().splitlines()
    parts = lines[1].split()
    parts[13] = "left"
    labels.write_text("\n".join([lines[0], " ".join(parts), *lines[2:]]) + "\n")
    code = main(["import-kitti", str(training), "--out", str(tmp_path / "t.zarr"), "--grid", "tiny"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "label_02/0000.txt: line 2, field x: 'left' is not a number" in err[0]
    calib = training / "calib" / "0000.txt"
    calib.write_text("\n".join(l for l in calib.read_text().splitlines() if not l.startswith("Tr_velo_cam")) + "\n")
    with pytest.raises(StoreError, match="0000.txt: field Tr_velo_cam or Tr_velo_to_cam is missing"):
        import_kitti(training, str(tmp_path / "u.zarr"), grid="tiny")
    with pytest.raises(StoreError, match="no sequence 0007"):
        import_kitti(training, str(tmp_path / "u.zarr"), grid="tiny", sequences=["0007"])


def test_evaluate_against_kitti_truth_ignores_what_nobody_labelled(tracking, tmp_path):
    """Perfect boxes score AP 1 although confident false boxes stand outside the camera view and in
    the don't-care region; a false box inside the view still counts."""
    import pandas as pd

    from dogma_bench.evaluate import evaluate
    from dogma_bench.evaluate.predictions import write_predictions
    from dogma_bench.evaluate.scoring import score_detections

    _, drive, out = tracking
    store = open_store(out)
    seq = store.sequences[0]
    truth = store.truth_boxes(seq)
    g = store.grid
    inside = truth[(truth["x"].abs() <= g.width / 2) & (truth["y"].abs() <= g.width / 2)]  # scored truth lies in the grid
    perfect = inside[["sequence", "frame", "x", "y", "width", "length", "yaw"]].assign(score=0.9, track_id=inside["track_id"])
    c, s = np.cos(HEADING), np.sin(HEADING)
    behind = [(-6.0 * c, -6.0 * s)]  # 6 m behind the car: outside the camera's view
    dont_care = [(7.0 * np.cos(HEADING - np.deg2rad(25)), 7.0 * np.sin(HEADING - np.deg2rad(25)))]  # in the don't-care wedge
    extra = [dict(sequence=seq, frame=t, x=x, y=y, width=1.8, length=4.0, yaw=0.0, score=0.99, track_id=1000 + k)
             for t in range(drive.frames) for k, (x, y) in enumerate(behind + dont_care)]  # a track each, one box a frame
    in_view = dict(sequence=seq, frame=0, x=4.0 * c, y=4.0 * s, width=1.8, length=4.0, yaw=HEADING, score=0.5, track_id=99)
    boxes = pd.concat([perfect, pd.DataFrame(extra), pd.DataFrame([in_view])], ignore_index=True)
    dynamic = {seq: np.zeros((drive.frames, g.rows, g.cols), np.float32)}
    meta = {"model": "oracle", "team": "us", "code": "https://example.org/oracle", "checkpoint_sha256": "c" * 64,
            "data_fingerprint": store.fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 1.0}
    pred = write_predictions(tmp_path / "oracle.zarr", meta, boxes, dynamic)
    results, against = evaluate([pred], out, split="test", against="truth")
    det = results["oracle"]["detection"]
    assert against == "truth" and det["truth_boxes"] == len(inside) > 0
    assert det["ap"] == pytest.approx(1.0)  # the in-view false box scores below every true one
    assert det["predicted_boxes"] == len(perfect) + 1  # the boxes outside the view and in the don't-care region are ignored
    # without the care mask the same boxes are confident false positives
    blind = score_detections(boxes, truth, grid_half_extent=g.width / 2)
    assert blind["ap"] < 0.7
    # the segmentation leaves the cells nobody labelled out
    cells = results["oracle"]["segmentation"]["cells"]
    care = store.truth_care(seq)
    occupied = store.dogma(seq)[:, 0] > 0.5
    assert cells["static"] + cells["dynamic"] == int((occupied & care).sum()) < int(occupied.sum())


def test_an_import_is_deterministic_whatever_the_threads(raw, tmp_path):
    import numba

    folder, _, _, first = raw
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        again = import_kitti(folder, str(tmp_path / "again.zarr"), grid="tiny")
    finally:
        numba.set_num_threads(before)
    assert again.fingerprint == first.fingerprint


def test_the_import_speed_benchmark_has_summary_rows():
    from benchmarks.summary import summary_rows

    result = {"recorded": {g: {"import_frames_per_s": 2.0, "filter_frames_per_s": 4.0} for g in ("small", "paper")}}
    rows = [r for r in summary_rows(result) if r["benchmark"] == "recorded"]
    assert [r["figure"] for r in rows] == ["import-kitti of a raw drive (small grid)", "import-kitti of a raw drive (paper grid)"]
    assert all(r["ratio"] == 0.5 and r["unit"] == "frames/s" for r in rows)


def test_kitti_box_conventions_on_the_canonical_rig():
    """KITTI's own conventions, independently of the test layout writer: with the camera looking
    along the velodyne's x axis (x_cam = -y_velo, y_cam = -z_velo, z_cam = x_velo), a box at
    camera (x, y, z) = (2, 1.73, 10) stands 10 m ahead and 2 m to the right; rotation_y = 0 means
    it faces the camera's x axis (to the right: yaw -90° in the velodyne frame), and rotation_y =
    -90° means it faces forward (yaw 0)."""
    import pandas as pd

    from dogma_bench.recorded.kitti_labels import CameraView, labels_to_truth

    velo_to_cam = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])
    P2 = np.array([[700.0, 0, 600, 0], [0, 700, 180, 0], [0, 0, 1, 0]])
    view = CameraView(np.linalg.inv(velo_to_cam), P2, 1200, 1.73)
    rows = [{"frame": 0, "track_id": i, "type": "Car", "truncated": 0, "occluded": 0, "alpha": 0, "left": 0, "top": 0,
             "right": 1, "bottom": 1, "height": 1.5, "width": 1.8, "length": 4.0, "x": 2.0, "y": 1.73, "z": 10.0,
             "rotation_y": ry, "line": i + 1} for i, ry in enumerate([0.0, -np.pi / 2])]
    truth, _ = labels_to_truth(pd.DataFrame(rows), view, np.zeros((1, 3)), 0.1, Path("label_02/0000.txt"))
    assert truth[["x", "y"]].to_numpy() == pytest.approx(np.array([[10.0, -2.0], [10.0, -2.0]]))
    assert truth["yaw"].to_numpy() == pytest.approx([-np.pi / 2, 0.0])
    assert view.fov_deg == pytest.approx(2 * np.rad2deg(np.arctan(600 / 700)))
