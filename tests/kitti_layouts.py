"""Small KITTI recordings written in the devkits' layouts, with known geometry, poses and boxes.

A world of a long wall (world y = WALL_Y, running east) and moving boxes; the ego drives at
heading ``HEADING`` at 5 m/s. Sweeps are the world seen from the scanner's pose (level, in the
velodyne frame) plus the ground around it; oxts packets invert the devkit's Mercator projection
so that the IMU follows the drive; labels are the boxes written through the calibration.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np

ER = 6378137.0
LAT0, LON0 = 49.0, 8.4
HEADING = np.deg2rad(30.0)
SPEED = 5.0
SENSOR_HEIGHT = 1.73
WALL_Y = -6.0
VELO_IN_IMU = np.array([0.81, -0.32, 0.80])  # where the scanner sits in the IMU frame


def rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


# velodyne (x fwd, y left, z up) -> camera 0 (x right, y down, z fwd), slightly off-axis like the real rig
VELO_TO_CAM = np.eye(4)
VELO_TO_CAM[:3, :3] = rot_x(np.deg2rad(0.4)) @ np.array([[0, -1, 0], [0, 0, -1], [1.0, 0, 0]]) @ rot_z(np.deg2rad(0.3))
VELO_TO_CAM[:3, 3] = [-0.004, -0.076, -0.272]
R_RECT = np.eye(4)
R_RECT[:3, :3] = rot_x(np.deg2rad(0.5)) @ rot_z(np.deg2rad(-0.2))
P2 = np.array([[721.5, 0.0, 609.6, 44.86], [0.0, 721.5, 172.85, 0.2164], [0.0, 0.0, 1.0, 0.002746]])
IMU_TO_VELO = np.eye(4)
IMU_TO_VELO[:3, 3] = -VELO_IN_IMU


@dataclass
class Drive:
    frames: int
    dt: float

    def imu_pose(self, t: int) -> np.ndarray:
        """World ``(x, y, yaw)`` of the IMU at frame t (origin: the first GPS position)."""
        d = SPEED * self.dt * t
        return np.array([d * np.cos(HEADING), d * np.sin(HEADING), HEADING])

    def scanner_pose(self, t: int) -> np.ndarray:
        x, y, yaw = self.imu_pose(t)
        off = rot_z(yaw)[:2, :2] @ VELO_IN_IMU[:2]
        return np.array([x + off[0], y + off[1], yaw])

    def boxes(self, t: int) -> list[tuple[int, str, tuple[float, float, float, float, float]]]:
        """(track id, KITTI type, world box x, y, width, length, yaw) at frame t."""
        p = self.scanner_pose(0)
        ahead = p[:2] + 10.0 * np.array([np.cos(HEADING), np.sin(HEADING)])
        left = np.array([-np.sin(HEADING), np.cos(HEADING)])
        car = (*(ahead + 3.0 * left + np.array([0.0, 0.4 * t])), 1.7, 4.2, np.pi / 2)  # a car driving north
        ped = (*(ahead - 2.5 * left + np.array([0.15 * t, 0.0])), 0.6, 0.8, 0.0)  # a pedestrian walking east
        truck = (*(ahead + 12.0 * np.array([np.cos(HEADING), np.sin(HEADING)])), 2.5, 8.0, HEADING)
        return [(3, "Car", car), (7, "Pedestrian", ped), (9, "Truck", truck)]

    def sweep(self, t: int, rng) -> np.ndarray:
        """Points ``[N, 4]`` in the velodyne frame: wall, box outlines, ground."""
        px, py, yaw = self.scanner_pose(t)
        wall_x = np.linspace(-20.0, 40.0, 3000)
        world = [np.stack([wall_x, np.full_like(wall_x, WALL_Y)], axis=1)]
        for _, _, (bx, by, w, l, a) in self.boxes(t):
            u = np.linspace(-0.5, 0.5, 60)
            edges = [np.stack([u * l, np.full_like(u, s * w / 2)], 1) for s in (-1, 1)]
            edges += [np.stack([np.full_like(u, s * l / 2), u * w], 1) for s in (-1, 1)]
            local = np.concatenate(edges)
            world.append(local @ rot_z(a)[:2, :2].T + [bx, by])
        world = np.concatenate(world)
        sensor = (world - [px, py]) @ rot_z(-yaw)[:2, :2].T
        obstacles = np.c_[sensor, rng.uniform(-1.2, 0.5, len(sensor))]
        r = np.sqrt(rng.uniform(2.6**2, 18.0**2, 20000))
        a = rng.uniform(-np.pi, np.pi, 20000)
        ground = np.stack([r * np.cos(a), r * np.sin(a), np.full_like(r, -SENSOR_HEIGHT)], 1)
        pts = np.concatenate([obstacles, ground])
        return np.c_[pts, np.ones(len(pts))].astype(np.float32)

    def oxts_line(self, t: int) -> str:
        x, y, yaw = self.imu_pose(t)
        scale = np.cos(np.deg2rad(LAT0))
        mx0 = scale * LON0 * np.pi * ER / 180.0
        my0 = scale * ER * np.log(np.tan((90.0 + LAT0) * np.pi / 360.0))
        lon = (mx0 + x) * 180.0 / (scale * np.pi * ER)
        lat = 360.0 / np.pi * np.arctan(np.exp((my0 + y) / (scale * ER))) - 90.0
        values = [lat, lon, 110.0, 0.0, 0.0, yaw] + [0.0] * 19 + [4, 10, 4, 4, 0]
        return " ".join(f"{v:.12f}" if i < 25 else str(int(v)) for i, v in enumerate(values))


def _matrix(m: np.ndarray) -> str:
    return " ".join(f"{v:.12e}" for v in np.asarray(m).ravel())


def write_raw_drive(root: Path, frames: int = 6, dt: float = 0.104, seed: int = 0) -> tuple[Path, Drive]:
    """``root/2011_09_26/2011_09_26_drive_0001_sync/`` with velodyne_points, oxts and timestamps."""
    drive = Drive(frames, dt)
    date = root / "2011_09_26"
    folder = date / "2011_09_26_drive_0001_sync"
    (folder / "velodyne_points" / "data").mkdir(parents=True)
    (folder / "oxts" / "data").mkdir(parents=True)
    rng = np.random.default_rng(seed)
    start = datetime(2011, 9, 26, 13, 2, 25)
    stamps = []
    for t in range(frames):
        drive.sweep(t, rng).tofile(folder / "velodyne_points" / "data" / f"{t:010d}.bin")
        (folder / "oxts" / "data" / f"{t:010d}.txt").write_text(drive.oxts_line(t) + "\n")
        stamps.append((start + timedelta(seconds=t * dt)).strftime("%Y-%m-%d %H:%M:%S.%f") + "123")
    (folder / "velodyne_points" / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    (date / "calib_imu_to_velo.txt").write_text(
        f"calib_time: 25-May-2012 16:47:16\nR: {_matrix(IMU_TO_VELO[:3, :3])}\nT: {_matrix(IMU_TO_VELO[:3, 3])}\n")
    return folder, drive


def label_line(frame: int, track: int, kind: str, box, scanner_pose: np.ndarray, occluded: int = 0) -> str:
    """One label_02 line for a world box seen from the scanner at ``scanner_pose``."""
    bx, by, w, l, a = box
    px, py, yaw = scanner_pose
    v = rot_z(-yaw)[:2, :2] @ (np.array([bx, by]) - [px, py])
    rect = R_RECT @ VELO_TO_CAM @ np.array([v[0], v[1], -SENSOR_HEIGHT, 1.0])
    d = (R_RECT @ VELO_TO_CAM)[:3, :3] @ np.array([np.cos(a - yaw), np.sin(a - yaw), 0.0])
    ry = np.arctan2(-d[2], d[0])
    h = 1.5
    return (f"{frame} {track} {kind} 0 {occluded} 0.0 500.0 150.0 600.0 250.0 {h:.6f} {w:.6f} {l:.6f} "
            f"{rect[0]:.6f} {rect[1]:.6f} {rect[2]:.6f} {ry:.6f}")


def write_tracking(root: Path, name: str = "0000", frames: int = 6, seed: int = 0, dont_care: bool = True) -> tuple[Path, Drive]:
    """``root/training`` with velodyne/NAME, oxts/NAME.txt, calib/NAME.txt, label_02/NAME.txt."""
    drive = Drive(frames, 0.1)
    training = root / "training"
    for sub in ("velodyne/" + name, "oxts", "calib", "label_02"):
        (training / sub).mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    lines = []
    for t in range(frames):
        drive.sweep(t, rng).tofile(training / "velodyne" / name / f"{t:06d}.bin")
        for track, kind, box in drive.boxes(t):
            lines.append(label_line(t, track, kind, box, drive.scanner_pose(t), occluded=t % 3))
        if dont_care:  # right of the image centre (bearings -21.9° to -28.4°), its bottom on the ground ~5 m away
            lines.append(f"{t} -1 DontCare -1 -1 -10 900.0 170.0 1000.0 400.0 -1 -1 -1 -1000 -1000 -1000 -10")
    (training / "oxts" / f"{name}.txt").write_text("\n".join(drive.oxts_line(t) for t in range(frames)) + "\n")
    (training / "label_02" / f"{name}.txt").write_text("\n".join(lines) + "\n")
    (training / "calib" / f"{name}.txt").write_text(
        f"P0: {_matrix(P2)}\nP1: {_matrix(P2)}\nP2: {_matrix(P2)}\nP3: {_matrix(P2)}\n"
        f"R_rect {_matrix(R_RECT[:3, :3])}\nTr_velo_cam {_matrix(VELO_TO_CAM[:3, :])}\nTr_imu_velo {_matrix(IMU_TO_VELO[:3, :])}\n")
    return training, drive
