import dataclasses

import numpy as np
import pandas as pd
import pytest
import shapely
from shapely.geometry import Polygon

from dogma_bench.geometry import box_corners, polygon_segments
from dogma_bench.grid import GridSpec
from dogma_bench.sim import TRUTH_COLUMNS, load_recipe, simulate
from dogma_bench.sim.sensors import true_ranges
from tests.conftest import DATASETS


def test_same_seed_same_sequence(small_recipe):
    a = simulate(small_recipe, seed=11, frames=15)
    b = simulate(small_recipe, seed=11, frames=15)
    pd.testing.assert_frame_equal(a.truth, b.truth)
    assert np.array_equal(a.ego_poses, b.ego_poses)
    for name in a.ranges:
        assert np.array_equal(a.ranges[name], b.ranges[name])  # inf == inf under array_equal
    assert all(np.array_equal(p, q) for p, q in zip(a.world.polygons, b.world.polygons))
    c = simulate(small_recipe, seed=12, frames=15)
    assert not a.truth[["x", "y"]].equals(c.truth[["x", "y"]])


def test_truth_table(small_sequence):
    t = small_sequence.truth
    assert list(t.columns) == TRUTH_COLUMNS
    assert set(t["cls"].cat.categories) == {"pedestrian", "cyclist", "car"}
    assert t["visibility"].between(0, 1).all()
    assert (t["width"] > 0).all() and (t["length"] >= t["width"] * 0.3).all()
    assert t["yaw"].between(-np.pi, np.pi).all()
    assert not t.duplicated(["frame", "track_id"]).any()
    assert t["frame"].min() == 0 and t["frame"].max() == small_sequence.frames - 1
    # velocities agree with the motion of the boxes (a car moves, so does its box)
    tr = t[t["track_id"] == t.groupby("track_id").size().idxmax()].sort_values("frame")
    step = np.hypot(np.diff(tr["x"]), np.diff(tr["y"])) / small_sequence.dt
    speed = np.hypot(tr["vx"], tr["vy"]).to_numpy()[:-1]
    assert np.abs(step - speed).max() < 0.6


@pytest.mark.parametrize("seed", [3, 21])
def test_agents_never_overlap_structure_or_each_other(small_recipe, small_sequence, seed):
    seq = small_sequence if seed == 3 else simulate(small_recipe, seed=seed, frames=60)
    static = shapely.union_all([Polygon(p) for p in seq.world.polygons] + [Polygon(seq.rig.ego_corners((0, 0, 0)))])
    for _, rows in seq.truth.groupby("frame"):
        boxes = [Polygon(box_corners(r.x, r.y, r.width, r.length, r.yaw)) for r in rows.itertuples()]
        assert not any(b.intersects(static) for b in boxes)
        tree = shapely.STRtree(boxes)
        pairs = tree.query(boxes, predicate="intersects")
        assert (pairs[0] == pairs[1]).all()  # each box touches only itself


def test_the_hard_cases_happen(small_recipe):
    seq = simulate(small_recipe, seed=5, frames=150)
    t = seq.truth
    speed = np.hypot(t["vx"], t["vy"])
    # an object stops for a while (>= 1 s) and moves on again
    stop_and_go = 0
    for _, g in t.assign(speed=speed).sort_values("frame").groupby("track_id"):
        still = (g["speed"] < 0.05).to_numpy().astype(int)
        runs = np.diff(np.concatenate([[0], still, [0]]))
        starts, ends = np.flatnonzero(runs == 1), np.flatnonzero(runs == -1)
        stop_and_go += int(np.any((ends - starts >= 10) & (starts > 0) & (ends < len(g))))
    assert stop_and_go >= 3, stop_and_go
    # road users enter and leave the scene
    life = t.groupby("track_id")["frame"].agg(["min", "max"])
    assert (life["min"] > 0).any() and (life["max"] < seq.frames - 1).any()
    # some are hidden completely for a while
    assert (t["visibility"] < 0.05).any() and (t["visibility"] > 0.95).any()
    # static structure becomes visible when an occluder moves away: a beam that first hits a
    # road user well before the wall, then the wall itself
    sensor = seq.rig.sensors[0]
    ego_segs = polygon_segments(seq.rig.ego_corners(seq.ego_poses[0]))
    static_range = true_ranges(seq.rig, sensor, seq.sensor_poses[sensor.name][0], seq.world.segments(), ego_segs)
    r = np.median(seq.ranges[sensor.name], axis=1)  # [T, beams], robust to dropout
    occluded = r < static_range[None] - 1.0
    with np.errstate(invalid="ignore"):  # inf - inf where a beam has no return at all
        shows_wall = np.abs(r - static_range[None]) < 0.1
    first_hidden = np.where(occluded.any(0), occluded.argmax(0), seq.frames)
    later_seen = np.array([shows_wall[f:, b].any() for b, f in enumerate(first_hidden)])
    uncovered = np.isfinite(static_range) & (first_hidden < seq.frames) & later_seen
    assert uncovered.sum() >= 200, uncovered.sum()


def test_truth_cells_cover_the_boxes(small_sequence):
    grid = GridSpec(192, 192, 0.2)
    mask = small_sequence.truth_cells(grid)
    assert mask.shape == (small_sequence.frames, 192, 192) and mask.dtype == bool
    t = small_sequence.truth
    inside = t[(t["x"].abs() < 15) & (t["y"].abs() < 15)]
    f0 = inside[inside["frame"] == 0]
    expected_area = (f0["width"] * f0["length"]).sum()
    assert mask[0].sum() * grid.resolution**2 == pytest.approx(expected_area, rel=0.35)
    # every box centre inside the grid is a covered cell
    r, c = grid.cell_of(inside["x"].to_numpy(), inside["y"].to_numpy())
    assert mask[inside["frame"].to_numpy(), r, c].all()
    moving_only = small_sequence.truth_cells(grid, min_speed=0.3)
    assert moving_only.sum() <= mask.sum()


def test_ego_motion():
    recipe = load_recipe(DATASETS / "ego-motion.toml")
    seq = simulate(recipe, seed=2, frames=20)
    travelled = np.diff(seq.ego_poses[:, 0])
    assert travelled.max() == pytest.approx(recipe.ego.speed * recipe.dt, rel=0.05)
    # the rig moves with the ego
    lux = seq.sensor_poses["lux_front"]
    assert np.allclose(lux[:, 0] - seq.ego_poses[:, 0], recipe.ego.length / 2 + 0.1)
    # truth is in the grid frame (centred on the ego), so a parked car ahead drifts back
    assert seq.truth.groupby("frame").size().min() > 5
    assert (seq.truth["x"].abs() < recipe.scene.half_size * 2).all()


def test_recipe_counts_drive_the_population(small_recipe):
    crowded = dataclasses.replace(
        small_recipe,
        agents=dataclasses.replace(
            small_recipe.agents,
            pedestrian=dataclasses.replace(small_recipe.agents.pedestrian, count=30),
            car=dataclasses.replace(small_recipe.agents.car, count=0),
        ),
    )
    t = simulate(crowded, seed=1, frames=3).truth
    per_class = t[t["frame"] == 0]["cls"].value_counts()
    assert per_class["car"] == 0 and per_class["pedestrian"] >= 24


def test_bad_arguments(small_recipe):
    with pytest.raises(ValueError, match="seed"):
        simulate(small_recipe, seed=-1)
    with pytest.raises(ValueError, match="frames"):
        simulate(small_recipe, seed=0, frames=0)


def test_corners_along_a_route_are_np_interp_and_box_corners_bit_for_bit():
    from dogma_bench.sim.agents import PATH_STEP, Agent

    rng = np.random.default_rng(0)
    for _ in range(300):
        m = int(rng.integers(1, 60))
        path = np.cumsum(rng.normal(0, 0.1, (m, 2)), axis=0) + rng.uniform(-30, 30, 2)
        heading = np.unwrap(rng.uniform(-4, 4, m))
        agent = Agent(track_id=0, cls="car", width=float(rng.uniform(0.4, 2.5)), length=float(rng.uniform(0.4, 5)),
                      cruise_speed=1.0, path=path, heading=heading, free_roaming=False)
        s = np.concatenate([rng.uniform(-1, m * PATH_STEP + 1, 8), np.arange(m) * PATH_STEP, [0.05]])
        grow = float(rng.choice([0.0, 0.05, 0.3]))
        f = np.clip(s / PATH_STEP, 0.0, m - 1.0)
        samples = np.arange(m)
        x, y, h = (np.interp(f, samples, v) for v in (path[:, 0], path[:, 1], heading))
        want = box_corners(x, y, np.full_like(x, agent.width + 2 * grow), np.full_like(x, agent.length + 2 * grow), h)
        np.testing.assert_array_equal(agent.corners_along(s, grow), want)
