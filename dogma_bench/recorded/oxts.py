"""KITTI oxts (GPS/IMU) packets to planar scanner poses, through pykitti.

pykitti's ``load_oxts_packets_and_poses`` applies the devkit's Mercator projection (scale
``cos(lat_0)`` from the first packet, earth radius 6 378 137 m) and the roll-pitch-yaw rotation
``Rz(yaw) Ry(pitch) Rx(roll)``, giving the IMU's pose ``T_w_imu`` in an east-north-up frame whose
origin is the first GPS position. That is the project's world frame as it is (x east, y north,
yaw counter-clockwise from east). The scanner's pose is ``T_w_imu · T_velo_imu⁻¹`` with the
IMU-to-velodyne calibration (about 0.8 m ahead of the IMU on KITTI's car); it is reduced to the
plane as ``(x, y, yaw = atan2(R_10, R_00))``. Our own reader checks every file first
(:func:`~dogma_bench.recorded.kitti_files.read_oxts`), so a malformed packet is named, not a
traceback from inside pykitti.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from pykitti.utils import load_oxts_packets_and_poses

from dogma_bench.recorded.kitti_files import read_oxts

__all__ = ["oxts_scanner_poses", "planar"]


def planar(transforms: np.ndarray) -> np.ndarray:
    """``[T, 4, 4]`` homogeneous world poses as ``[T, 3]`` ``(x, y, yaw)``."""
    t = np.asarray(transforms)
    return np.stack([t[:, 0, 3], t[:, 1, 3], np.arctan2(t[:, 1, 0], t[:, 0, 0])], axis=1)


def oxts_scanner_poses(files: list[Path], velo_from_imu: np.ndarray | None = None) -> np.ndarray:
    """Planar world poses ``[packets, 3]`` of the scanner from oxts files (one packet per line).

    Args:
        files: the oxts files in frame order (a raw drive: one per frame; a tracking sequence: one).
        velo_from_imu: 4 x 4 transform taking IMU coordinates to velodyne coordinates (KITTI's
            ``Tr_imu_velo`` / ``calib_imu_to_velo``); None: the scanner sits at the IMU.
    """
    for f in files:
        read_oxts(f)
    imu = np.stack([o.T_w_imu for o in load_oxts_packets_and_poses([str(f) for f in files])])
    if velo_from_imu is not None:
        imu = imu @ np.linalg.inv(velo_from_imu)
    return planar(imu)
