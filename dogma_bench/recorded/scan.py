"""Recorded 3D laser points to one 2D scan: a height band, ground returns and a field of view.

The points of one sweep, in a level sensor frame (x forward, y left, z up, metres), become one
virtual 2D scan (docs/recorded.md):

- points inside the **height band** (``band_low`` to ``band_high`` above the ground) are
  obstacles: per azimuth bin the nearest one is the return;
- points below the band, down to ``ground_low``, are **ground returns**: the beam that made them
  passed over free ground, so a bin *without* an obstacle return is free as far as its farthest
  ground return (``RecordedScan.free_reach``), never further. A dark car that returns nothing is
  not free space behind the last ground return before it;
- bins outside the **field of view** (``fov_deg``, centred on the forward axis) have no beams at
  all: the sensor model leaves them unknown;
- points nearer than ``min_range`` (the recording car itself) or beyond ``max_range`` are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dogma_bench.scan import ScanFrame, Sensor

__all__ = ["ScanConfig", "RecordedScan", "points_to_scan"]


@dataclass(frozen=True)
class RecordedScan(ScanFrame):
    """A recorded sweep's 2D scan: a :class:`ScanFrame` that also says how far each beam without
    a return is known to have passed through free space.

    Attributes:
        free_reach: float64 ``[beams]``, metres: the bin's farthest ground return (0 where it has
            none, and where the bin has an obstacle return: that return alone decides). The sensor
            model gives a beam without a return free evidence only this far
            (``dogma_bench.dogma.sensor_model.beam_free_reach``); a plain ``ScanFrame`` (the
            simulator's, which sees no ground) is free along its whole length.
    """

    free_reach: np.ndarray | None = None


@dataclass(frozen=True)
class ScanConfig:
    """How one sweep of points becomes 2D beams (metres and degrees).

    Attributes:
        sensor_height: height of the sensor's origin above the ground (KITTI's HDL-64: 1.73 m).
        band_low, band_high: the obstacle band, above the ground.
        ground_low: lowest height (above the ground, so negative) still taken as a ground return;
            lower points (reflections, noise) are dropped.
        min_range, max_range: horizontal range limits.
        azimuth_step_deg: width of one azimuth bin (one beam).
        range_sigma: the scanner's range noise (the sensor model's occupied-evidence width).
        fov_deg: horizontal field of view, centred on the sensor's forward axis (360: all round).
    """

    sensor_height: float = 1.73
    band_low: float = 0.43
    band_high: float = 2.73
    ground_low: float = -0.8
    min_range: float = 2.5
    max_range: float = 100.0
    azimuth_step_deg: float = 0.2
    range_sigma: float = 0.02
    fov_deg: float = 360.0

    def __post_init__(self) -> None:
        if not 0.0 < self.fov_deg <= 360.0:
            raise ValueError(f"--fov must lie in (0, 360] degrees, got {self.fov_deg:g}")
        if not self.ground_low < self.band_low < self.band_high:
            raise ValueError(f"need ground_low < band_low < band_high, got {self.ground_low}, {self.band_low}, {self.band_high}")
        if not 0.0 <= self.min_range < self.max_range:
            raise ValueError(f"need 0 <= min_range < max_range, got {self.min_range}, {self.max_range}")
        if not self.azimuth_step_deg > 0:
            raise ValueError(f"azimuth_step_deg must be > 0, got {self.azimuth_step_deg}")

    def sensor(self, name: str = "lidar") -> Sensor:
        """The 2D scanner these settings describe (one layer, no dropout: the recording has its own)."""
        fov = 2 * np.pi if self.fov_deg >= 360.0 else np.deg2rad(self.fov_deg)
        return Sensor(name=name, mount=(0.0, 0.0, 0.0), fov=fov, azimuth_step=np.deg2rad(self.azimuth_step_deg),
                      layers=1, max_range=self.max_range, range_sigma=self.range_sigma, dropout=0.0)


def points_to_scan(points: np.ndarray, config: ScanConfig, pose) -> RecordedScan:
    """One sweep as a 2D scan placed at the sensor's world ``pose`` ``(x, y, yaw)``.

    Args:
        points: ``[N, >=3]`` float, ``x, y, z`` in the level sensor frame (metres).
        config: the height band, ground, range and field-of-view settings.
        pose: the sensor's world pose (metres, radians).

    Returns:
        A :class:`RecordedScan` with ``ranges`` float32 ``[1, beams]`` (``inf``: no obstacle
        return) and ``free_reach`` float64 ``[beams]`` (farthest ground return, 0 if none).
    """
    sensor = config.sensor()
    angles = sensor.beam_angles()
    n = len(angles)
    points = np.asarray(points)
    x, y = points[:, 0].astype(np.float64), points[:, 1].astype(np.float64)
    h = points[:, 2].astype(np.float64) + config.sensor_height
    r = np.hypot(x, y)
    usable = (r >= config.min_range) & (r < config.max_range)
    phi = np.arctan2(y, x)
    if sensor.full_circle:
        bins = np.floor((phi - angles[0]) / sensor.azimuth_step + 0.5).astype(np.int64) % n
    else:  # beam b covers [angle_b - step/2, angle_b + step/2): points beyond the outer beams are outside the view
        bins = np.floor((phi - angles[0]) / sensor.azimuth_step + 0.5).astype(np.int64)
        usable &= (bins >= 0) & (bins < n)
    obstacle = usable & (h >= config.band_low) & (h <= config.band_high)
    ground = usable & (h >= config.ground_low) & (h < config.band_low)
    ranges = np.full(n, np.inf)
    np.minimum.at(ranges, bins[obstacle], r[obstacle])
    reach = np.zeros(n)
    np.maximum.at(reach, bins[ground], r[ground])
    reach[np.isfinite(ranges)] = 0.0  # a bin with a return is judged by it alone
    return RecordedScan(sensor=sensor, pose=np.asarray(pose, dtype=np.float64), ranges=ranges[None].astype(np.float32),
                        free_reach=reach)
