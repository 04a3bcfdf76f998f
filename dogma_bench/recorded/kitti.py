"""KITTI recordings to a store: raw drives, tracking sequences (with their boxes as truth), and
plain folders of velodyne sweeps (docs/recorded.md).

``import_kitti(FOLDER, OUT)`` recognises the layout from what the folder holds:

- **raw drive** (``FOLDER/velodyne_points/data/*.bin``): poses from ``oxts/data/*.txt`` (pykitti's
  Mercator projection, the IMU-to-velodyne calibration ``calib_imu_to_velo.txt`` from the folder or
  its parent date folder), ``dt`` from ``velodyne_points/timestamps.txt``; no truth.
- **tracking** (``FOLDER/velodyne/NNNN/*.bin`` with ``FOLDER/oxts/NNNN.txt`` and
  ``FOLDER/calib/NNNN.txt``): one sequence per ``NNNN``; ``label_02/NNNN.txt`` boxes as truth
  with their track ids, image 2's field of view and the don't-care regions as ``truth/care``;
  10 Hz.
- **plain** (``FOLDER/*.bin`` or ``FOLDER/velodyne/*.bin``): optional odometry ``poses.txt``; an
  object-benchmark folder (``calib/*.txt`` beside the sweeps) is scanned in image 2's field of view.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from dogma_bench.recorded.kitti_files import (
    calib_matrix,
    png_width,
    read_calib,
    read_odometry_poses,
    read_timestamps,
    read_velodyne,
)
from dogma_bench.recorded.kitti_labels import CameraView, care_mask, labels_to_truth, read_labels
from dogma_bench.recorded.oxts import oxts_scanner_poses
from dogma_bench.recorded.recording import ImportResult, Recording, sequence_name, write_recordings
from dogma_bench.recorded.scan import ScanConfig
from dogma_bench.store.format import StoreError

__all__ = ["KITTI_SCAN", "detect_layout", "import_kitti", "raw_drive", "tracking_sequences", "plain_folder"]

KITTI_SCAN = ScanConfig(sensor_height=1.73)  # the HDL-64E sits 1.73 m above the ground
KITTI_IMAGE_WIDTH = 1242  # pixels of image 2 where no image says otherwise
TRACKING_DT = 0.1  # the tracking benchmark's sweeps come at 10 Hz without timestamps


def detect_layout(folder: Path) -> str:
    """``"raw"``, ``"tracking"`` or ``"plain"``: which KITTI layout ``folder`` holds."""
    if (folder / "velodyne_points" / "data").is_dir():
        return "raw"
    velodyne = folder / "velodyne"
    if velodyne.is_dir() and any(p.is_dir() for p in velodyne.iterdir()):
        return "tracking"
    return "plain"


def _sweep(path: Path | None) -> Callable[[], np.ndarray]:
    if path is None:  # a frame the recording lacks: no points, so nothing is measured
        return lambda: np.zeros((0, 4), np.float32)
    return lambda: read_velodyne(path)


def _bins(folder: Path) -> list[Path]:
    files = sorted(folder.glob("*.bin"))
    if not files:
        raise StoreError(f"no .bin velodyne sweeps in {str(folder)!r}")
    _check_sizes(files)
    return files


def _check_sizes(files: list[Path]) -> None:
    """Refuse a truncated sweep before anything is written (the points are read frame by frame later)."""
    for f in files:
        size = f.stat().st_size
        if size % 16:
            raise StoreError(f"{f}: {size} bytes is not a whole number of (x, y, z, intensity) float32 rows")


def _rt_matrix(path: Path) -> np.ndarray:
    """A raw drive's ``R: ...`` / ``T: ...`` calibration file as a 4 x 4 transform."""
    calib = read_calib(path)
    out = np.eye(4)
    out[:3, :3] = calib_matrix(calib, path, ("R",), (3, 3))[:3, :3]
    if "T" not in calib or calib["T"].size != 3:
        raise StoreError(f"{path}: field T is missing or does not hold 3 numbers")
    out[:3, 3] = calib["T"]
    return out


def raw_drive(folder: Path) -> Recording:
    """A raw drive (``velodyne_points/data``, ``oxts/data``, timestamps) as a recording."""
    files = _bins(folder / "velodyne_points" / "data")
    stamps_file = folder / "velodyne_points" / "timestamps.txt"
    if not stamps_file.is_file():
        raise StoreError(f"{stamps_file}: missing (a raw drive's dt comes from the velodyne timestamps)")
    stamps = read_timestamps(stamps_file)
    if len(stamps) != len(files):
        raise StoreError(f"{stamps_file}: {len(stamps)} timestamps for {len(files)} sweeps in velodyne_points/data")
    if len(files) < 2:
        raise StoreError(f"{folder / 'velodyne_points' / 'data'}: a drive needs at least 2 sweeps, found {len(files)}")
    oxts_dir = folder / "oxts" / "data"
    oxts = sorted(oxts_dir.glob("*.txt")) if oxts_dir.is_dir() else []
    if not oxts:
        raise StoreError(f"{oxts_dir}: no oxts packets (*.txt); a raw drive's poses come from them")
    if len(oxts) != len(files):
        raise StoreError(f"{oxts_dir}: {len(oxts)} oxts packets for {len(files)} sweeps in velodyne_points/data")
    calib = next((p for p in (folder / "calib_imu_to_velo.txt", folder.parent / "calib_imu_to_velo.txt") if p.is_file()), None)
    velo_from_imu = _rt_matrix(calib) if calib else None
    poses = oxts_scanner_poses(oxts, velo_from_imu)
    steps = np.diff(stamps)
    dt = float(np.median(steps))
    attrs = {"layout": "kitti-raw", "folder": folder.name, "poses": "oxts via pykitti (Mercator)",
             "imu_to_velo": calib.name if calib else "none found: scanner taken at the IMU",
             "dt_from_timestamps": {"median": dt, "min": float(steps.min()), "max": float(steps.max())}}
    return Recording(sequence_name("kitti", folder.resolve().name), [_sweep(f) for f in files], poses, dt, attrs=attrs)


def tracking_sequences(root: Path, names: list[str] | None = None, scan: ScanConfig = KITTI_SCAN) -> list[Recording]:
    """Tracking-benchmark sequences (``velodyne/NNNN``, ``oxts``, ``calib``, ``label_02``) as recordings."""
    available = sorted(p.name for p in (root / "velodyne").iterdir() if p.is_dir())
    names = names or available
    missing = [n for n in names if n not in available]
    if missing:
        raise StoreError(f"{root / 'velodyne'}: no sequence {', '.join(missing)}; it holds {', '.join(available) or 'none'}")
    return [_tracking_sequence(root, n, scan) for n in names]


def _tracking_sequence(root: Path, name: str, scan: ScanConfig) -> Recording:
    folder = root / "velodyne" / name
    files = {}
    for f in _bins(folder):
        try:
            files[int(f.stem)] = f
        except ValueError:
            raise StoreError(f"{f}: a tracking sweep is named by its frame number (000000.bin, ...)") from None
    frames = max(files) + 1
    oxts_file, calib_file = root / "oxts" / f"{name}.txt", root / "calib" / f"{name}.txt"
    for f in (oxts_file, calib_file):
        if not f.is_file():
            raise StoreError(f"{f}: missing (sequence {name} needs its oxts and calib files)")
    calib = read_calib(calib_file)
    velo_from_imu = calib_matrix(calib, calib_file, ("Tr_imu_velo", "Tr_imu_to_velo"), (3, 4))
    poses = oxts_scanner_poses([oxts_file], velo_from_imu)
    if len(poses) < frames:
        raise StoreError(f"{oxts_file}: {len(poses)} oxts packets for {frames} frames (sweeps up to {files[frames - 1].name})")
    poses = poses[:frames]
    width = png_width(root / "image_02" / name / "000000.png") or KITTI_IMAGE_WIDTH
    view = CameraView.from_calib(calib, calib_file, width, scan.sensor_height)
    label_file = root / "label_02" / f"{name}.txt"
    attrs = {"layout": "kitti-tracking", "sequence": name, "poses": "oxts via pykitti (Mercator)",
             "missing_sweeps": sorted(set(range(frames)) - set(files)),
             "field_of_view": {"camera": "image 2", "degrees": view.fov_deg, "image_width": width,
                               "centre_velodyne": view.centre.tolist()}}
    rec = Recording(sequence_name("kitti-tracking", name), [_sweep(files.get(t)) for t in range(frames)], poses, TRACKING_DT,
                    attrs=attrs)
    if label_file.is_file():
        labels = read_labels(label_file)
        truth, ignored = labels_to_truth(labels, view, poses, TRACKING_DT, label_file)
        rec.truth = truth
        rec.care = lambda t, grid: care_mask(t, grid, view, float(poses[t, 2]), labels, ignored)
        attrs["truth"] = {"file": f"label_02/{name}.txt", "boxes": int(len(truth)), "ignored_boxes": int(len(ignored)),
                          "dont_care": int((labels["type"] == "DontCare").sum()) if len(labels) else 0}
    else:
        attrs["truth"] = "none (no label_02 file)"
    return rec


def plain_folder(folder: Path, poses: Path | None, scan: ScanConfig) -> tuple[Recording, float | None]:
    """A folder of sweeps (``*.bin`` or ``velodyne/*.bin``) with optional odometry poses; and
    image 2's field of view in degrees where an object-benchmark ``calib/`` lies beside them."""
    sub = folder / "velodyne"
    where = sub if sub.is_dir() else folder
    files = sorted(where.glob("*.bin"))
    if not files:
        raise StoreError(f"no .bin velodyne frames in {str(folder)!r} or its velodyne/ folder")
    _check_sizes(files)
    poses_file = poses if poses is not None else (folder / "poses.txt" if (folder / "poses.txt").is_file() else None)
    if poses_file is not None and not Path(poses_file).is_file():
        raise StoreError(f"poses file {str(poses_file)!r} does not exist")
    ego = read_odometry_poses(Path(poses_file), len(files)) if poses_file else np.zeros((len(files), 3))
    camera_fov = None
    calibs = sorted((folder / "calib").glob("*.txt")) if (folder / "calib").is_dir() else []
    if calibs:
        width = png_width(next(iter(sorted((folder / "image_2").glob("*.png"))), Path("-"))) if (folder / "image_2").is_dir() else None
        camera_fov = CameraView.from_calib(read_calib(calibs[0]), calibs[0], width or KITTI_IMAGE_WIDTH, scan.sensor_height).fov_deg
    attrs = {"layout": "kitti-plain", "folder": folder.name, "poses": str(Path(poses_file).name) if poses_file else "none (parked)"}
    return Recording(sequence_name("kitti", folder.resolve().name), [_sweep(f) for f in files], ego, 0.1, attrs=attrs), camera_fov


def import_kitti(folder: str | Path, out: str, poses: str | Path | None = None, grid: str = "small", fov: float | None = None,
                 sequences: list[str] | None = None, scan: ScanConfig | None = None, seed: int = 0) -> ImportResult:
    """Import a KITTI recording (raw drive, tracking sequences or plain sweeps) as a store.

    Args:
        folder: the drive folder, the tracking benchmark's ``training``/``testing`` folder, or a
            folder of sweeps.
        out: the store to write.
        poses: an odometry ``poses.txt`` (plain folders only; default ``FOLDER/poses.txt``).
        grid: grid preset.
        fov: the scan's horizontal field of view in degrees, centred on the forward axis.
            Default: from the layout (object-benchmark folders: image 2's; else 360).
        sequences: tracking layout: which ``NNNN`` sequences (default all).
        scan: height band, ranges and azimuth step (default :data:`KITTI_SCAN`).
        seed: the filter's seed.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise StoreError(f"KITTI folder {str(folder)!r} does not exist")
    scan = scan or KITTI_SCAN
    layout = detect_layout(folder)
    if poses is not None and layout != "plain":
        raise StoreError(f"--poses is for plain folders of sweeps; the {layout} layout of {str(folder)!r} has its own oxts poses")
    if sequences and layout != "tracking":
        raise StoreError(f"--sequence is for the tracking layout (velodyne/NNNN/); {str(folder)!r} holds a {layout} layout")
    if layout == "raw":
        recordings, layout_fov = [raw_drive(folder)], None
    elif layout == "tracking":
        recordings, layout_fov = tracking_sequences(folder, sequences, scan), None
    else:
        rec, layout_fov = plain_folder(folder, Path(poses) if poses is not None else None, scan)
        recordings = [rec]
    from dataclasses import replace

    chosen = fov if fov is not None else (layout_fov if layout_fov is not None else 360.0)
    try:
        scan = replace(scan, fov_deg=float(chosen))
    except ValueError as err:
        raise StoreError(str(err)) from None
    return write_recordings(recordings, out, grid, scan, source="kitti", layout=f"kitti-{layout}", seed=seed)
