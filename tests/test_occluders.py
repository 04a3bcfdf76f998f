import dataclasses

import numpy as np
import pandas as pd
import pytest
import shapely
from shapely.geometry import Polygon

from dogma_bench.errors import RecipeError
from dogma_bench.geometry import box_corners
from dogma_bench.labels.census import occlusion_census
from dogma_bench.sim import Recipe, load_recipe, simulate
from dogma_bench.sim.agents import Crowd
from dogma_bench.sim.layout import PARKING_HALF_WIDTH, generate_layout
from tests.conftest import DATASETS


@pytest.fixture(scope="module")
def v3_recipe() -> Recipe:
    return load_recipe(DATASETS / "benchmark-small.toml")


@pytest.fixture(scope="module")
def v3_sequence(v3_recipe):
    return simulate(v3_recipe, seed=4, frames=40)


def test_the_new_keys_are_off_by_default_and_draw_nothing(small_recipe):
    scene, ped = small_recipe.scene, small_recipe.agents.pedestrian
    assert scene.curb_parking == scene.kiosks == scene.columns == 0.0
    assert ped.behind_occluders == ped.group_probability == 0.0
    # the same recipe with every new feature asked for at zero strength simulates bit for bit alike
    spelled = Recipe.from_dict({**small_recipe.to_dict(), "scene": {**small_recipe.to_dict()["scene"],
                                "curb_parking": 0.0, "kiosks": 0.0, "columns": 0.0}})
    a, b = simulate(small_recipe, seed=8, frames=5), simulate(spelled, seed=8, frames=5)
    pd.testing.assert_frame_equal(a.truth, b.truth)


def test_layout_places_curb_cars_kiosks_and_columns(v3_recipe):
    scene = dataclasses.replace(v3_recipe.scene, curb_parking=0.9, kiosks=4.0, columns=4.0)
    world = generate_layout(scene, np.random.default_rng(2), 4.6, 1.9, ego_parked=True)
    kinds = np.array(world.kinds)
    assert {"kiosk", "column"} <= set(kinds)
    carriage = PARKING_HALF_WIDTH + scene.lane_width
    centres = np.array([p.mean(axis=0) for p in world.polygons])
    curb = (kinds == "parked_car") & (np.abs(centres[:, 1]) > carriage)
    assert curb.sum() >= 10  # both curbs, 80 m of street
    assert (np.abs(centres[curb, 1]) < carriage + 2.5).all()
    # nothing placed on the driving lanes, and no two static objects overlap
    lanes = shapely.box(-50, PARKING_HALF_WIDTH, 50, carriage)
    polys = [Polygon(p) for p in world.polygons]
    assert not any(p.intersection(lanes).area > 1e-9 for p, k in zip(polys, kinds) if k != "building")
    tree = shapely.STRtree(polys)
    a, b = tree.query(polys, predicate="overlaps")
    assert len(a) == 0


def test_v3_agents_never_overlap_structure_or_each_other(v3_sequence):
    seq = v3_sequence
    static = shapely.union_all([Polygon(p) for p in seq.world.polygons] + [Polygon(seq.rig.ego_corners((0, 0, 0)))])
    for _, rows in seq.truth.groupby("frame"):
        boxes = [Polygon(box_corners(r.x, r.y, r.width, r.length, r.yaw)) for r in rows.itertuples()]
        assert not any(b.intersects(static) for b in boxes)
        pairs = shapely.STRtree(boxes).query(boxes, predicate="intersects")
        assert (pairs[0] == pairs[1]).all()


def test_groups_walk_side_by_side(v3_recipe):
    crowd = _crowd(v3_recipe, seed=3)
    crowd.populate()
    peds = [a for a in crowd.agents if a.cls == "pedestrian"]
    near = 0
    for i, a in enumerate(peds):
        for b in peds[i + 1:]:
            d = np.hypot(*(np.subtract(a.pose()[:2], b.pose()[:2])))
            heading_gap = abs((a.pose()[2] - b.pose()[2] + np.pi) % (2 * np.pi) - np.pi)
            if d < 1.6 and heading_gap < 0.3:
                near += 1
                assert d >= 0.9  # group_spacing.min 1.0 m less rounding of the offset curve
    assert near >= 2


def test_routes_cross_behind_occluders(v3_recipe):
    crowd = _crowd(v3_recipe, seed=5)
    start = np.array([0.0, crowd.world.street.north_front - 1.0])
    radius = 0.45
    hits = 0
    for _ in range(20):
        pts = crowd._behind_occluder(start, radius)
        if pts is None:
            continue
        hits += 1
        a, b = pts
        mid = (a + b) / 2
        sight = shapely.LineString([crowd.ego_xy, mid])
        assert any(sight.intersects(Polygon(p)) for p in crowd.occluders)  # behind something, seen from the ego
    assert hits >= 5


def test_v3_census_has_gaps(v3_sequence):
    c = occlusion_census(v3_sequence.truth.assign(sequence="s"), v3_sequence.grid.width / 2)
    assert c.hidden_share > 0.05 and c.sequences["gaps"].item() >= 1


@pytest.mark.parametrize("table,words", [
    ({"agents": {"car": {"group_probability": 0.2}}}, "only pedestrians"),
    ({"agents": {"pedestrian": {"group_spacing": {"min": 0.5, "max": 1.0}}}}, "group_spacing.min"),
    ({"agents": {"pedestrian": {"group_max": 9}}}, "group_max"),
    ({"scene": {"curb_parking": 1.0}}, "curb_parking"),
    ({"scene": {"kiosks": -1.0}}, "kiosks"),
])
def test_bad_occluder_keys_are_refused(table, words):
    with pytest.raises(RecipeError, match=words):
        Recipe.from_dict(table)


def _crowd(recipe: Recipe, seed: int) -> Crowd:
    rng = np.random.default_rng(seed)
    world = generate_layout(recipe.scene, rng, recipe.ego.length, recipe.ego.width, ego_parked=True)
    ego = box_corners(0.0, 0.0, recipe.ego.width, recipe.ego.length, 0.0)
    return Crowd(world, recipe.agents, rng, recipe.dt, ego)
