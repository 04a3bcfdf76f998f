"""What a laser scanner is and what it returns: :class:`Sensor`, :class:`ScanFrame`, :class:`ScanSequence`.

The layer between the sources of scans (the simulator, recorded KITTI drives) and the DOGMa that
consumes them: it imports nothing of either, so the filter needs no simulator. Angles in
radians, distances in metres; ranges are ``inf`` where no return came back (docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["Sensor", "ScanFrame", "ScanSequence"]


@dataclass(frozen=True)
class Sensor:
    """One 2D laser scanner. Angles in radians, distances in metres.

    Attributes:
        name: unique name within the rig.
        mount: ``(x, y, yaw)`` in the ego frame (x forward, y left).
        fov: horizontal field of view (``2*pi`` for a 360° scanner).
        azimuth_step: angle between neighbouring beams.
        layers: number of layers (repeated beams).
        max_range: returns beyond this are lost (``inf``).
        range_sigma: standard deviation of the Gaussian range noise.
        dropout: probability that a return is lost.
    """

    name: str
    mount: tuple[float, float, float]
    fov: float
    azimuth_step: float
    layers: int
    max_range: float
    range_sigma: float
    dropout: float

    @property
    def full_circle(self) -> bool:
        return self.fov >= 2 * np.pi - 1e-9

    def beam_angles(self) -> np.ndarray:
        """Beam azimuths relative to the sensor's heading, ascending, float64 ``[beams]``."""
        if self.full_circle:
            n = int(round(2 * np.pi / self.azimuth_step))
            return -np.pi + np.arange(n) * (2 * np.pi / n)
        n = int(np.floor(self.fov / self.azimuth_step + 1e-9)) + 1
        return -self.fov / 2 + np.arange(n) * self.azimuth_step

    @property
    def beams(self) -> int:
        return len(self.beam_angles())


@dataclass(frozen=True)
class ScanFrame:
    """One sensor's scan at one frame.

    Attributes:
        sensor: the scanner.
        pose: its world pose ``(x, y, yaw)`` (metres, radians).
        ranges: float32 ``[layers, beams]`` in metres; ``inf`` where no return came back.
    """

    sensor: Sensor
    pose: np.ndarray
    ranges: np.ndarray

    def angles(self) -> np.ndarray:
        """World azimuth of every beam, float64 ``[beams]`` (not wrapped)."""
        return self.pose[2] + self.sensor.beam_angles()

    def points(self) -> np.ndarray:
        """World ``(x, y)`` of every return, ``[n, 2]`` (layers flattened, no-returns dropped)."""
        a = np.broadcast_to(self.angles(), self.ranges.shape)
        hit = np.isfinite(self.ranges)
        r = self.ranges[hit].astype(np.float64)
        return np.stack([self.pose[0] + r * np.cos(a[hit]), self.pose[1] + r * np.sin(a[hit])], axis=-1)


class ScanSequence(Protocol):
    """A sequence of scans with its ego poses, as the DOGMa reads it (:class:`dogma_bench.sim.SimSequence` is one).

    Attributes:
        frames: number of frames ``T``.
        dt: seconds between frames.
        ego_poses: float64 ``[T, 3]`` ego world poses ``(x, y, yaw)``.
        rig: the sensor rig (``ego_length``, ``ego_width``: the ego body, metres).
        grid: the grid it is filtered on (:class:`dogma_bench.grid.GridSpec`).
    """

    frames: int
    dt: float
    ego_poses: np.ndarray

    def scan(self, frame: int) -> list[ScanFrame]:
        """Every sensor's scan at ``frame``."""
