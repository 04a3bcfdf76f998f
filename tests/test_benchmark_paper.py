"""The paper-scale recipe: the paper's grid and rig, a scene the grid fits in, road users scaled
with the scene's area from benchmark-small."""

from dogma_bench.grid import preset
from dogma_bench.sim import load_recipe
from tests.conftest import DATASETS


def test_benchmark_paper_recipe():
    paper = load_recipe(DATASETS / "benchmark-paper.toml")
    small = load_recipe(DATASETS / "benchmark-small.toml")
    grid = preset(paper.grid)
    assert (paper.grid, grid.rows, grid.cols, grid.resolution) == ("paper", 901, 901, 0.15)
    assert (paper.sequences, paper.frames, paper.dt) == (small.sequences, small.frames, small.dt)
    assert paper.rig.preset == "paper" and not paper.ego.motion
    assert paper.scene.half_size >= grid.width / 2 + 5.0  # the grid's 67.5 m half-width, and a margin
    area = (paper.scene.half_size / small.scene.half_size) ** 2
    for name in ("pedestrian", "cyclist", "car"):
        assert abs(getattr(paper.agents, name).count - area * getattr(small.agents, name).count) <= 1.0
    # the same scene otherwise: occluders per sidewalk grow with the sidewalks' length, behaviour is the same
    length = paper.scene.half_size / small.scene.half_size
    assert paper.scene.curb_parking == small.scene.curb_parking
    for key in ("kiosks", "columns"):
        assert abs(getattr(paper.scene, key) - length * getattr(small.scene, key)) <= 0.1
    for key in ("stop_probability", "behind_occluders", "group_probability", "group_max"):
        assert getattr(paper.agents.pedestrian, key) == getattr(small.agents.pedestrian, key)
