"""``simulate(recipe, seed)``: one deterministic sequence of the simulated shared space.

Frames of a sequence: the agents' poses are recorded, every sensor scans the world (static
structure plus every agent), the visibility of each agent is measured, then the agents move
by ``dt``. Random numbers come from three independent streams (layout, agents, sensor noise)
spawned from the seed, so that, for instance, changing the rig leaves the motion unchanged.

Frames of reference: the simulator works in a world frame (metres, x east, y north; the
parked ego at the origin heading east). Truth boxes and the truth cell mask are given in the
*grid frame* of docs/conventions.md: centred on the ego's position at that frame, axes east and
north (not turned with the ego's heading). Sensor poses are world poses; ``ego_poses`` gives
the ego's world pose per frame, so either frame can be had from the other.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from dogma_bench.conventions import CLASSES
from dogma_bench.geometry import polygon_segments, rasterize_box
from dogma_bench.grid import GridSpec, preset
from dogma_bench.sim.agents import Crowd, route_arrays
from dogma_bench.sim.layout import StaticWorld, generate_layout
from dogma_bench.sim.recipe import Recipe
from dogma_bench.sim.sensors import Rig, ScanFrame, build_rig, scan_frame, visibility

__all__ = ["SimSequence", "simulate", "TRUTH_COLUMNS"]

TRUTH_COLUMNS = ["frame", "track_id", "cls", "x", "y", "width", "length", "yaw", "vx", "vy", "visibility"]
_SEED_SALT = 0x646F676D  # "dogm": keeps these streams apart from other users of the same seed


@dataclass
class SimSequence:
    """One simulated sequence.

    Attributes:
        recipe: the recipe it was made from.
        seed: the seed it was made with.
        rig: the sensor rig.
        world: the static structure (world frame).
        ego_poses: float64 ``[T, 3]`` ego world pose ``(x, y, yaw)`` per frame (m, rad).
        sensor_poses: per sensor name, float64 ``[T, 3]`` world pose per frame.
        ranges: per sensor name, float32 ``[T, layers, beams]`` in metres, ``inf`` = no return.
        truth: one row per agent and frame, columns ``TRUTH_COLUMNS`` (docs/conventions.md), boxes in
            the grid frame, velocities over ground in m/s, visibility in [0, 1].
    """

    recipe: Recipe
    seed: int
    rig: Rig
    world: StaticWorld
    ego_poses: np.ndarray
    sensor_poses: dict[str, np.ndarray]
    ranges: dict[str, np.ndarray]
    truth: pd.DataFrame

    @property
    def frames(self) -> int:
        return int(self.ego_poses.shape[0])

    @property
    def dt(self) -> float:
        return self.recipe.dt

    @property
    def grid(self) -> GridSpec:
        """The grid preset the recipe names."""
        return preset(self.recipe.grid)

    def scan(self, frame: int) -> list[ScanFrame]:
        """Every sensor's scan at ``frame`` (world frame)."""
        if not 0 <= frame < self.frames:
            raise IndexError(f"frame {frame} outside [0, {self.frames})")
        return [
            ScanFrame(sensor=s, pose=self.sensor_poses[s.name][frame], ranges=self.ranges[s.name][frame])
            for s in self.rig.sensors
        ]

    def truth_cells(self, grid: GridSpec | None = None, min_speed: float = 0.0) -> np.ndarray:
        """Boolean ``[T, rows, cols]``: cells whose centre lies inside a road user's box.

        Every agent counts, also one paused for a while (it is a dynamic object that stands
        still, the case the paper's rise-and-fall labels are built for); pass ``min_speed``
        (m/s) to keep only agents moving at least that fast at that frame.
        """
        grid = grid or self.grid
        mask = np.zeros((self.frames, grid.rows, grid.cols), dtype=bool)
        t = self.truth
        speed = np.hypot(t["vx"].to_numpy(), t["vy"].to_numpy())
        rows = t[speed >= min_speed] if min_speed > 0 else t
        for frame, x, y, w, l, yaw in rows[["frame", "x", "y", "width", "length", "yaw"]].itertuples(index=False):
            rasterize_box(mask[frame], grid, x, y, w, l, yaw)
        return mask


def _streams(seed: int) -> list[np.random.Generator]:
    seq = np.random.SeedSequence([int(seed), _SEED_SALT])
    return [np.random.Generator(np.random.PCG64(s)) for s in seq.spawn(3)]


def simulate(recipe: Recipe, seed: int, frames: int | None = None) -> SimSequence:
    """Simulate one sequence of ``recipe`` (``frames`` overrides the recipe's frame count).

    The same recipe and seed always give the same sequence, bit for bit.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if frames is not None:
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise ValueError(f"frames must be a positive integer, got {frames!r}")
        recipe = replace(recipe, frames=int(frames))
    layout_rng, agent_rng, sensor_rng = _streams(seed)
    ego = recipe.ego
    world = generate_layout(recipe.scene, layout_rng, ego.length, ego.width, ego_parked=not ego.motion)
    rig = build_rig(recipe.rig, ego.length, ego.width)
    parked_pose = np.array([0.0, 0.0, 0.0])
    crowd = Crowd(
        world, recipe.agents, agent_rng, recipe.dt,
        ego_corners=None if ego.motion else rig.ego_corners(parked_pose),
    )
    ego_agent = None
    if ego.motion:
        H = recipe.scene.half_size
        lane = np.array([[-0.6 * H, world.street.eastbound_y], [H + 8.0, world.street.eastbound_y]])
        path, heading = route_arrays(lane)
        ego_agent = crowd.add_ego(path, heading, ego.width, ego.length, ego.speed)
    crowd.populate()

    static_segments = world.segments()
    T = recipe.frames
    ego_poses = np.zeros((T, 3))
    sensor_poses = {s.name: np.zeros((T, 3)) for s in rig.sensors}
    ranges = {s.name: np.zeros((T, s.layers, s.beams), dtype=np.float32) for s in rig.sensors}
    records = []
    for t in range(T):
        ego_pose = np.array(ego_agent.pose()) if ego_agent is not None else parked_pose
        ego_poses[t] = ego_pose
        users = [a for a in crowd.agents if not a.is_ego]
        corners = np.stack([a.corners() for a in users]) if users else np.zeros((0, 4, 2))
        agent_segments = np.concatenate([polygon_segments(c) for c in corners]) if users else np.zeros((0, 4))
        segments = np.concatenate([static_segments, agent_segments])
        owner = np.concatenate([np.full(len(static_segments), -1), np.repeat(np.arange(len(users)), 4)])
        for sf in scan_frame(rig, ego_pose, segments, sensor_rng):
            sensor_poses[sf.sensor.name][t] = sf.pose
            ranges[sf.sensor.name][t] = sf.ranges
        vis = visibility(rig, ego_pose, corners, segments, owner)
        for a, v in zip(users, vis):
            x, y, h = a.pose()
            vx, vy = a.velocity()
            records.append((t, a.track_id, a.cls, x - ego_pose[0], y - ego_pose[1], a.width, a.length,
                            float((h + np.pi) % (2 * np.pi) - np.pi), vx, vy, float(v)))
        crowd.step()
    truth = pd.DataFrame.from_records(records, columns=TRUTH_COLUMNS)
    truth = truth.astype({"frame": "int32", "track_id": "int64", "cls": "category"})
    truth["cls"] = truth["cls"].cat.set_categories(list(CLASSES))
    return SimSequence(
        recipe=recipe, seed=int(seed), rig=rig, world=world, ego_poses=ego_poses,
        sensor_poses=sensor_poses, ranges=ranges, truth=truth,
    )

