"""Recorded scans: KITTI-format velodyne frames to a store, through the same DOGMa.

A KITTI velodyne frame is a ``.bin`` file of float32 ``(x, y, z, intensity)`` rows in the
sensor frame (x forward, y left, z up; the HDL-64 sits 1.73 m above the ground). Each frame
becomes one 2D scan: points outside a height band are dropped (the ground below it, overhangs
above it) as are points within ``min_range`` (the recording car itself), and per azimuth bin
the nearest remaining point is the return (a virtual 2D scan, as the simulator's scanners
give). Optional poses (KITTI odometry ``poses.txt``: twelve numbers per line, the 3 x 4 pose of
camera 0) place the frames in a world frame: ``x = t_z``, ``y = -t_x`` (forward and left of the
first frame), ``yaw = atan2(-r_02, r_22)``; the camera-to-velodyne offset (~0.3 m) is ignored.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import zarr

from dogma_bench.dogma import SensorModel, params_for_preset
from dogma_bench.dogma.sequence import iter_states
from dogma_bench.grid import preset
from dogma_bench.pipeline.build import make_splits
from dogma_bench.pipeline.sequence import sensor_model_attrs, write_labelled_sequence
from dogma_bench.scan import ScanFrame, Sensor
from dogma_bench.store.fingerprint import finalize_store
from dogma_bench.store.format import TRUTH_BOX_COLUMNS, StoreError
from dogma_bench.store.write import prepare_store, store_header

__all__ = ["KittiConfig", "read_velodyne", "read_poses", "points_to_scan", "import_kitti", "find_frames"]


@dataclass(frozen=True)
class KittiConfig:
    """How velodyne points become 2D beams (metres, degrees, seconds)."""

    z_min: float = -1.3  # 0.43 m above the ground under a sensor 1.73 m up
    z_max: float = 1.0
    min_range: float = 2.5
    max_range: float = 100.0
    azimuth_step_deg: float = 0.2
    range_sigma: float = 0.02
    dt: float = 0.1

    def sensor(self) -> Sensor:
        return Sensor(name="velodyne", mount=(0.0, 0.0, 0.0), fov=2 * np.pi, azimuth_step=np.deg2rad(self.azimuth_step_deg),
                      layers=1, max_range=self.max_range, range_sigma=self.range_sigma, dropout=0.0)


def read_velodyne(path: Path) -> np.ndarray:
    """Points ``[N, 4]`` float32 of one ``.bin`` frame; a malformed file is a ``StoreError``."""
    data = np.fromfile(path, dtype=np.float32)
    if data.size % 4:
        raise StoreError(f"{path}: {data.size * 4} bytes is not a whole number of (x, y, z, intensity) float32 rows")
    points = data.reshape(-1, 4)
    if not np.isfinite(points[:, :3]).all():
        raise StoreError(f"{path}: has NaN or inf coordinates")
    return points


def read_poses(path: Path, frames: int) -> np.ndarray:
    """Ego world poses ``[frames, 3]`` from a KITTI odometry poses file."""
    try:
        rows = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise StoreError(f"{path}: not a poses file of numbers ({err})") from None
    if rows.shape[1] != 12:
        raise StoreError(f"{path}: each line must hold 12 numbers (a 3 x 4 pose), found {rows.shape[1]}")
    if len(rows) < frames:
        raise StoreError(f"{path}: {len(rows)} poses for {frames} frames; give one pose per frame")
    rows = rows[:frames]
    x, y = rows[:, 11], -rows[:, 3]
    yaw = np.arctan2(-rows[:, 2], rows[:, 10])
    return np.stack([x, y, yaw], axis=1)


def points_to_scan(points: np.ndarray, config: KittiConfig, pose: np.ndarray) -> ScanFrame:
    """One frame's points (sensor frame) as a 2D scan placed at the ego's world ``pose``."""
    sensor = config.sensor()
    x, y, z = points[:, 0].astype(np.float64), points[:, 1].astype(np.float64), points[:, 2]
    r = np.hypot(x, y)
    keep = (z >= config.z_min) & (z <= config.z_max) & (r >= config.min_range) & (r < config.max_range)
    n = sensor.beams
    ranges = np.full(n, np.inf)
    if keep.any():
        bins = np.floor((np.arctan2(y[keep], x[keep]) + np.pi) / sensor.azimuth_step + 0.5).astype(np.int64) % n
        np.minimum.at(ranges, bins, r[keep])
    return ScanFrame(sensor=sensor, pose=np.asarray(pose, dtype=np.float64), ranges=ranges[None].astype(np.float32))


def find_frames(folder: Path) -> list[Path]:
    """The ``.bin`` frames of a KITTI folder (``velodyne/`` inside it, or the folder itself), by name."""
    sub = folder / "velodyne"
    frames = sorted((sub if sub.is_dir() else folder).glob("*.bin"))
    if not frames:
        raise StoreError(f"no .bin velodyne frames in {str(folder)!r} or its velodyne/ folder")
    return frames


@dataclass
class _Recording:
    frames: int
    ego_poses: np.ndarray
    truth: pd.DataFrame
    dt: float


def import_kitti(folder: str | Path, out: str, poses: str | Path | None = None, grid: str = "small",
                 config: KittiConfig | None = None, seed: int = 0) -> str:
    """Run the DOGMa over a KITTI recording and write it as a one-sequence store; returns the fingerprint."""
    folder = Path(folder)
    if not folder.is_dir():
        raise StoreError(f"KITTI folder {str(folder)!r} does not exist")
    config = config or KittiConfig()
    files = find_frames(folder)
    poses_file = Path(poses) if poses is not None else (folder / "poses.txt" if (folder / "poses.txt").is_file() else None)
    if poses_file is not None and not poses_file.is_file():
        raise StoreError(f"poses file {str(poses_file)!r} does not exist")
    ego_poses = read_poses(poses_file, len(files)) if poses_file else np.zeros((len(files), 3))
    g = preset(grid)
    params = params_for_preset(grid)
    seq_id = re.sub(r"[^A-Za-z0-9_.-]", "-", f"kitti-{folder.resolve().name}").replace("..", "-")
    recipe = {"name": seq_id, "source": "kitti", "grid": grid, "frames": len(files), "dt": config.dt, "kitti": asdict(config),
              "poses": poses_file is not None}
    header = store_header(recipe, g, config.dt, seed, [seq_id], make_splits([seq_id], 0.0, 1.0, seed), params.to_dict(),
                          sensor_model_attrs(), source="kitti")
    prepare_store(out, header)
    scans = ([points_to_scan(read_velodyne(f), config, ego_poses[t])] for t, f in enumerate(files))
    states = iter_states(scans, ego_poses, config.dt, g, params, SensorModel(), seed)
    recording = _Recording(len(files), ego_poses, pd.DataFrame({c: [] for c in TRUTH_BOX_COLUMNS}), config.dt)
    write_labelled_sequence(zarr.open_group(out, mode="r+"), seq_id, recording, g, states, seed=seed)
    return finalize_store(zarr.open_group(out, mode="r+"), [seq_id])
