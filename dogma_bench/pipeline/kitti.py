"""The KITTI importer under its earlier import path; the importers live in ``dogma_bench.recorded``."""

from dogma_bench.recorded.kitti import import_kitti
from dogma_bench.recorded.kitti_files import read_odometry_poses as read_poses
from dogma_bench.recorded.kitti_files import read_velodyne
from dogma_bench.recorded.scan import ScanConfig as KittiConfig
from dogma_bench.recorded.scan import points_to_scan

__all__ = ["KittiConfig", "import_kitti", "points_to_scan", "read_poses", "read_velodyne"]
