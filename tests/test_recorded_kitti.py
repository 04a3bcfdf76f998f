"""KITTI raw drives and tracking sequences, written in their layouts by the tests, imported."""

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
