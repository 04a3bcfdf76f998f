import dataclasses

import pytest

from dogma_bench.errors import RecipeError
from dogma_bench.sim import Recipe, load_recipe
from tests.conftest import DATASETS


@pytest.mark.parametrize("path", sorted(DATASETS.glob("*.toml")), ids=lambda p: p.name)
def test_shipped_recipes_load(path):
    recipe = load_recipe(path)
    assert recipe.name == path.stem
    assert Recipe.from_dict(recipe.to_dict()) == recipe  # lossless round trip


def test_partial_tables_keep_defaults():
    r = Recipe.from_dict({"agents": {"car": {"count": 7}}})
    assert r.agents.car.count == 7
    assert r.agents.car.length == Recipe().agents.car.length  # class default, not the pedestrian's
    assert r.agents.pedestrian == Recipe().agents.pedestrian


def _error(table) -> str:
    with pytest.raises(RecipeError) as info:
        Recipe.from_dict(table)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_unknown_key_is_named():
    assert "'scene.buildings'" in _error({"scene": {"buildings": 3}})
    assert "'agents.truck'" in _error({"agents": {"truck": {"count": 1}}})
    assert "'colour'" in _error({"colour": "red"})


def test_wrong_type_is_named():
    msg = _error({"frames": "100"})
    assert "'frames'" in msg and "integer" in msg
    assert "'scene.half_size'" in _error({"scene": {"half_size": "big"}})
    assert "'scene.cross_street'" in _error({"scene": {"cross_street": 1}})
    assert "'agents.car'" in _error({"agents": {"car": 3}})
    assert "'frames'" in _error({"frames": 10.5})
    assert "'rig.sensors[0]'" in _error({"rig": {"sensors": [5]}})


def test_impossible_values_are_named():
    assert "'dt'" in _error({"dt": 0})
    assert "'frames'" in _error({"frames": -3})
    assert "'agents.car.width.min'" in _error({"agents": {"car": {"width": {"min": 0.0, "mean": 1.0}}}})
    assert "'agents.pedestrian.speed.mean'" in _error({"agents": {"pedestrian": {"speed": {"mean": 9.0}}}})
    assert "'agents.pedestrian.stop_probability'" in _error({"agents": {"pedestrian": {"stop_probability": 1.5}}})
    assert "'scene.building_setback.min'" in _error({"scene": {"building_setback": {"min": 5.0, "max": 12.0}}})
    assert "'grid'" in _error({"grid": "huge"})
    assert "'rig.sensors[0].dropout'" in _error({"rig": {"sensors": [{"dropout": 1.0}]}})
    assert "'scene.half_size'" in _error({"scene": {"half_size": float("inf")}})


def test_file_errors(tmp_path):
    with pytest.raises(RecipeError, match="does not exist"):
        load_recipe(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("frames = = 3\n")
    with pytest.raises(RecipeError, match="not valid TOML"):
        load_recipe(bad)
    good = tmp_path / "mine.toml"
    good.write_text("frames = 12\n[rig]\npreset = 'vlp16-single'\n")
    r = load_recipe(good)
    assert (r.name, r.frames, r.rig.preset) == ("mine", 12, "vlp16-single")


def test_recipe_is_immutable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        Recipe().frames = 3


def _sensors(n: int, layers: int = 16, step: float = 0.2) -> list[dict]:
    return [{"name": f"s{i}", "layers": layers, "azimuth_step_deg": step} for i in range(n)]


BOMBS = {
    "60 sensors x 70588 beams x 128 layers": ({"rig": {"sensors": _sensors(60, 128, 360 / 70588)}},
                                              "rig.sensors", "at most 16"),
    "one sensor of 9 million beams": ({"rig": {"sensors": _sensors(1, 128, 360 / 70588)}}, "rig.sensors",
                                      "at most 2000000"),
    "10**5 sequences of 10**5 frames": ({"frames": 100_000, "sequences": 100_000}, "'frames' × 'sequences'",
                                        "at most 1000000"),
    "paper grid, 10**4 frames per sequence": ({"grid": "paper", "frames": 10_000, "sequences": 1}, "'frames'",
                                              "memory budget"),
}


@pytest.mark.parametrize("case", sorted(BOMBS))
def test_absurd_recipe_is_refused_at_load(tmp_path, capsys, case):
    from dogma_bench.cli import main

    table, *needles = BOMBS[case]
    lines = []
    for key, value in table.items():
        if key != "rig":
            lines.append(f"{key} = {value!r}".replace("'", '"'))
    for sensor in table.get("rig", {}).get("sensors", []):
        lines.append("[[rig.sensors]]")
        lines += [f"{k} = {v!r}".replace("'", '"') for k, v in sensor.items()]
    recipe = tmp_path / "bomb.toml"
    recipe.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out.zarr"
    code = main(["build", str(recipe), "--out", str(out)])
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(errors) == 1 and errors[0].startswith("error: "), err
    assert "Traceback" not in err and all(n in errors[0] for n in needles), errors[0]
    assert not out.exists()
