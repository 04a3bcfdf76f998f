import numpy as np
import pytest

from dogma_bench.cli import main
from dogma_bench.store import StoreError, open_store
from dogma_bench.store.check import check_store
from dogma_bench.pipeline.kitti import KittiConfig, import_kitti, points_to_scan, read_poses

GROUND_Z = -1.73


def frame_points(t: int, rng) -> np.ndarray:
    """A wall 8 m ahead, a box crossing at 4 m/s, the ground, and the car's own roof."""
    wall_y = np.linspace(-6, 6, 600)
    wall = np.stack([np.full_like(wall_y, 8.0), wall_y, rng.uniform(-1.0, 0.5, wall_y.size)], axis=1)
    bx = -4.0 + 0.4 * t
    box = np.stack([np.full(80, 4.0) + rng.uniform(0, 0.5, 80), bx + rng.uniform(-0.8, 0.8, 80), rng.uniform(-1.2, 0.3, 80)], axis=1)
    gx, gy = rng.uniform(-9, 9, (2, 3000))
    ground = np.stack([gx, gy, np.full(3000, GROUND_Z) + rng.normal(0, 0.02, 3000)], axis=1)
    roof = np.stack([rng.uniform(-1, 1, 200), rng.uniform(-0.8, 0.8, 200), np.full(200, 0.1)], axis=1)
    pts = np.concatenate([wall, box, ground, roof])
    return np.concatenate([pts, np.ones((len(pts), 1))], axis=1).astype(np.float32)


@pytest.fixture
def kitti_folder(tmp_path):
    folder = tmp_path / "drive_0001"
    (folder / "velodyne").mkdir(parents=True)
    rng = np.random.default_rng(0)
    for t in range(12):
        frame_points(t, rng).tofile(folder / "velodyne" / f"{t:06d}.bin")
    return folder


def test_points_become_a_2d_scan():
    rng = np.random.default_rng(1)
    scan = points_to_scan(frame_points(0, rng), KittiConfig(), np.zeros(3))
    assert scan.ranges.shape == (1, 1800)
    a = scan.sensor.beam_angles()
    ahead = np.abs(a) < np.deg2rad(20)
    assert (scan.ranges[0, ahead] <= 8.0 / np.cos(a[ahead]) + 0.01).all()  # the wall, or the box in front of it
    assert np.isfinite(scan.ranges[0, ahead]).all()
    assert np.isinf(scan.ranges[0, np.abs(a) > np.deg2rad(120)]).all()  # only ground and roof behind
    behind = np.abs(a) > np.deg2rad(150)
    assert (scan.free_reach[behind] > 0).mean() > 0.5  # ... and the ground there shows the beams passed: free that far
    assert np.median(scan.free_reach[behind][scan.free_reach[behind] > 0]) > 6.0


def test_import_runs_the_dogma(kitti_folder, tmp_path):
    out = tmp_path / "kitti.zarr"
    import_kitti(kitti_folder, str(out), grid="tiny")
    store = open_store(out)
    assert store.sequences == ["kitti-drive_0001"] and check_store(store) == []
    dogma = store.dogma("kitti-drive_0001")
    assert dogma.shape == (12, 7, 64, 64)
    g = store.grid
    r, c = g.cell_of(8.05, 2.0)
    assert dogma[-1, 0, r, c] > 0.8  # the wall is occupied
    r, c = g.cell_of(6.0, -3.0)
    assert dogma[-1, 1, r, c] > 0.5  # free between the car and the wall (ground removed)
    r, c = g.cell_of(-6.0, 0.0)
    assert dogma[-1, 0, r, c] < 0.1  # ground behind the car is not an obstacle
    assert len(store.truth_boxes("kitti-drive_0001")) == 0


def test_poses_place_the_frames(kitti_folder, tmp_path):
    poses = np.zeros((12, 12))
    poses[:, [0, 5, 10]] = 1.0  # identity rotation
    poses[:, 11] = np.arange(12) * 0.5  # driving forward (camera z) 0.5 m per frame
    np.savetxt(kitti_folder / "poses.txt", poses)
    world = read_poses(kitti_folder / "poses.txt", 12)
    assert world[3].tolist() == pytest.approx([1.5, 0.0, 0.0])
    out = tmp_path / "posed.zarr"
    import_kitti(kitti_folder, str(out), grid="tiny")
    assert open_store(out).ego_pose("kitti-drive_0001")[5].tolist() == pytest.approx([2.5, 0.0, 0.0])


def test_bad_recordings_are_refused(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(StoreError, match="no .bin"):
        import_kitti(empty, str(tmp_path / "x.zarr"))
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "000000.bin").write_bytes(b"\x00" * 10)
    with pytest.raises(StoreError, match="whole number"):
        import_kitti(broken, str(tmp_path / "y.zarr"))
    code = main(["import-kitti", str(tmp_path / "missing"), "--out", str(tmp_path / "z.zarr")])
    assert code == 2 and "does not exist" in capsys.readouterr().err
    bad_poses = tmp_path / "p.txt"
    bad_poses.write_text("1 2 3\n")
    with pytest.raises(StoreError, match="12 numbers"):
        read_poses(bad_poses, 1)


def test_fov_from_the_command_line_and_from_an_object_layout(kitti_folder, tmp_path, capsys):
    out = tmp_path / "fov.zarr"
    assert main(["import-kitti", str(kitti_folder), "--out", str(out), "--grid", "tiny", "--fov", "90"]) == 0
    assert "frames/s" in capsys.readouterr().out
    store = open_store(out)
    assert store.attrs["recipe"]["scan"]["fov_deg"] == 90.0
    g = store.grid
    r, c = g.cell_of(-6.0, 0.0)
    assert store.dogma("kitti-drive_0001")[-1, 1, r, c] < 0.01  # behind the car: outside the view, unknown
    code = main(["import-kitti", str(kitti_folder), "--out", str(tmp_path / "bad.zarr"), "--fov", "400"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--fov must lie in (0, 360]" in err[0]
    # an object-benchmark folder: calib/ beside velodyne/ gives image 2's field of view
    (kitti_folder / "calib").mkdir()
    p2 = "721.5 0 609.6 44.9 0 721.5 172.9 0.2 0 0 1 0.003"
    velo_to_cam = "0 -1 0 0 0 0 -1 -0.08 1 0 0 -0.27"
    (kitti_folder / "calib" / "000000.txt").write_text(
        f"P2: {p2}\nR0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: {velo_to_cam}\nTr_imu_to_velo: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    import_kitti(kitti_folder, str(tmp_path / "object.zarr"), grid="tiny")
    fov = open_store(tmp_path / "object.zarr").attrs["recipe"]["scan"]["fov_deg"]
    assert fov == pytest.approx(np.rad2deg(np.arctan(609.6 / 721.5) + np.arctan((1242 - 609.6) / 721.5)), abs=1e-6)
