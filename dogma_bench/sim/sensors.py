"""The sensor rig as data, laser scans with noise and dropout, and object visibility.

Scanner facts (docs/simulator.md): the paper's rig is four Velodyne VLP-16 (360°, 16 layers,
100 m, ~0.2° azimuth step at 10 Hz, ~3 cm range noise) at the vehicle's corners and one IBEO
LUX (4 layers, 200 m, 100° field of view) facing forward. Layers are repeated 2D beams: each
sees the same world and draws its own noise and dropout. A lost return reads as no return
(``inf``), as on a real scanner: that is what makes walls flicker to free under dropout.

A sensor mounted outside the ego footprint (the corner scanners) is blocked by the ego's own
body: beams into the body return the range to it, as a real scanner's do. A sensor mounted
inside the footprint sits on the roof and sees over it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dogma_bench import detmath, detrandom
from dogma_bench.geometry import box_corners, polygon_segments
from dogma_bench.scan import ScanFrame, Sensor
from dogma_bench.sim.raycast import cast_rays
from dogma_bench.sim.recipe import RigRecipe, rig_sensor_recipes, sensor_from_recipe

__all__ = ["Sensor", "Rig", "ScanFrame", "build_rig", "scan_frame", "sensor_from_recipe", "visibility"]


@dataclass(frozen=True)
class Rig:
    """Sensors mounted on an ego vehicle of ``length`` x ``width`` metres."""

    sensors: tuple[Sensor, ...]
    ego_length: float
    ego_width: float

    def ego_corners(self, ego_pose) -> np.ndarray:
        """The ego footprint ``[4, 2]`` (CCW) at world pose ``(x, y, yaw)``."""
        x, y, yaw = ego_pose
        return box_corners(x, y, self.ego_width, self.ego_length, yaw)

    def sensor_pose(self, sensor: Sensor, ego_pose) -> np.ndarray:
        """World pose ``(x, y, yaw)`` of ``sensor`` when the ego is at ``ego_pose``."""
        x, y, yaw = ego_pose
        mx, my, myaw = sensor.mount
        s, c = detmath.sincos(yaw)
        return np.array([x + c * mx - s * my, y + s * mx + c * my, yaw + myaw])

    def blocked_by_body(self, sensor: Sensor) -> bool:
        mx, my, _ = sensor.mount
        return abs(mx) > self.ego_length / 2 or abs(my) > self.ego_width / 2


def build_rig(recipe: RigRecipe, ego_length: float, ego_width: float) -> Rig:
    """The rig a recipe describes: its ``sensors`` list, else the named preset (:func:`rig_sensor_recipes`)."""
    sensors = tuple(sensor_from_recipe(s) for s in rig_sensor_recipes(recipe, ego_length, ego_width))
    names = [s.name for s in sensors]
    if len(set(names)) != len(names):
        from dogma_bench.errors import RecipeError

        raise RecipeError(f"recipe key 'rig.sensors' has duplicate sensor names: {', '.join(names)}")
    return Rig(sensors=sensors, ego_length=ego_length, ego_width=ego_width)


def true_ranges(rig: Rig, sensor: Sensor, pose: np.ndarray, segments: np.ndarray, ego_segments: np.ndarray) -> np.ndarray:
    """Noise-free nearest-hit range per beam (float64 ``[beams]``, ``inf`` for no hit)."""
    segs = np.concatenate([segments, ego_segments]) if rig.blocked_by_body(sensor) else segments
    ranges = cast_rays((pose[0], pose[1]), pose[2] + sensor.beam_angles(), segs, sensor.max_range)
    ranges[ranges >= sensor.max_range] = np.inf
    return ranges


def scan_frame(
    rig: Rig, ego_pose, segments: np.ndarray, rng: np.random.Generator
) -> list[ScanFrame]:
    """Scan the world once with every sensor of the rig.

    Args:
        rig: the sensor rig.
        ego_pose: ego world pose ``(x, y, yaw)``.
        segments: every occluding edge in the world except the ego body, ``[S, 4]``.
        rng: the noise and dropout stream (consumed in rig order, so output is deterministic).
    """
    ego_segments = polygon_segments(rig.ego_corners(ego_pose))
    frames = []
    for sensor in rig.sensors:
        pose = rig.sensor_pose(sensor, ego_pose)
        truth = true_ranges(rig, sensor, pose, segments, ego_segments)
        shape = (sensor.layers, truth.shape[0])
        noisy = truth[None, :] + detrandom.standard_normal(rng, shape) * sensor.range_sigma
        lost = rng.random(shape) < sensor.dropout
        noisy[lost | (noisy > sensor.max_range)] = np.inf
        np.maximum(noisy, 0.0, out=noisy)
        frames.append(ScanFrame(sensor=sensor, pose=pose, ranges=noisy.astype(np.float32)))
    return frames


def visibility(
    rig: Rig,
    ego_pose,
    corners: np.ndarray,
    segments: np.ndarray,
    segment_owner: np.ndarray,
    samples_per_metre: float = 10.0,
) -> np.ndarray:
    """Visible fraction of each object's outline that faces the rig (docs/conventions.md).

    An edge faces a sensor when its outward normal points toward it. Of the outline that
    faces at least one sensor, the returned fraction is the part (by length, sampled at
    ``samples_per_metre``) with a clear line of sight to at least one sensor it faces, within
    that sensor's range and field of view. The object's own edges do not occlude it.

    Args:
        corners: ``[N, 4, 2]`` CCW corners of the N objects.
        segments: ``[S, 4]`` every occluding edge except the ego body (objects' edges included).
        segment_owner: ``[S]`` object index of each segment, -1 for static structure.

    Returns:
        float64 ``[N]`` in [0, 1]; 0 for an object with no facing outline.
    """
    n = corners.shape[0]
    if n == 0:
        return np.zeros(0)
    ego_segments = polygon_segments(rig.ego_corners(ego_pose))
    # sample points at the centres of equal sub-edges
    starts = corners
    ends = np.roll(corners, -1, axis=1)
    edge_len = np.linalg.norm(ends - starts, axis=-1)  # [N, 4]
    counts = np.maximum(1, np.ceil(edge_len * samples_per_metre).astype(int))
    # every edge's samples at once (edge by edge in C order: object, then edge)
    k = counts.reshape(-1)
    edge = np.repeat(np.arange(k.shape[0]), k)
    first = np.cumsum(k) - k
    f = (np.arange(edge.shape[0]) - first[edge] + 0.5) / k[edge]
    d = (ends - starts).reshape(-1, 2)
    pts = starts.reshape(-1, 2)[edge] + f[:, None] * d[edge]
    owner = edge // 4
    weight = (edge_len.reshape(-1) / k)[edge]
    normals = np.stack([d[:, 1], -d[:, 0]], axis=1)[edge]  # outward for CCW
    facing_any = np.zeros(len(pts), dtype=bool)
    seen = np.zeros(len(pts), dtype=bool)
    for sensor in rig.sensors:
        pose = rig.sensor_pose(sensor, ego_pose)
        to_sensor = pose[:2] - pts
        faces = np.einsum("nd,nd->n", normals, to_sensor) > 0
        facing_any |= faces
        dist = np.linalg.norm(to_sensor, axis=1)
        bearing = detmath.arctan2(-to_sensor[:, 1], -to_sensor[:, 0])
        rel = (bearing - pose[2] + np.pi) % (2 * np.pi) - np.pi
        in_view = (dist < sensor.max_range) & (sensor.full_circle | (np.abs(rel) <= sensor.fov / 2))
        query = faces & in_view & ~seen
        if not query.any():
            continue
        segs, seg_owner = segments, segment_owner
        if rig.blocked_by_body(sensor):
            segs = np.concatenate([segments, ego_segments])
            seg_owner = np.concatenate([segment_owner, np.full(len(ego_segments), -1)])
        # a point is seen when nothing lies strictly nearer along its ray (1 cm tolerance)
        limit = dist[query] - 0.01
        hit = cast_rays(pose[:2], bearing[query], segs, limit, seg_owner, owner[query])
        seen[np.flatnonzero(query)[hit >= limit]] = True
    facing_len = np.bincount(owner, weights=weight * facing_any, minlength=n)
    seen_len = np.bincount(owner, weights=weight * seen, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(facing_len > 0, seen_len / np.maximum(facing_len, 1e-12), 0.0)
