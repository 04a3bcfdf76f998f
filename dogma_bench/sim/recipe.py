"""Data set recipes: what a simulated scene contains, loaded from TOML and validated.

A recipe is a tree of frozen dataclasses. Every table in the TOML file overrides the defaults
of its dataclass key by key, so a recipe names only what it changes. Validation happens on
load: an unknown key, a wrong type or an impossible value raises :class:`RecipeError` with a
one-line message that names the dotted key (``agents.car.width.min``).

The validation is written here rather than with a schema library because the contract is a
single line naming the key and the fix; pydantic's multi-line reports would have to be parsed
back into that, for a schema of a few dozen fields.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, get_args, get_origin, get_type_hints

import numpy as np

from dogma_bench import detrandom
from dogma_bench.errors import RecipeError
from dogma_bench.grid import PRESETS
from dogma_bench.limits import check_budget
from dogma_bench.scan import Sensor

__all__ = [
    "AgentClassRecipe",
    "AgentsRecipe",
    "Distribution",
    "EgoRecipe",
    "Interval",
    "Recipe",
    "RigRecipe",
    "SceneRecipe",
    "SensorRecipe",
    "SplitsRecipe",
    "load_recipe",
    "recipe_description",
    "resolve_recipe",
    "rig_sensor_recipes",
    "sensor_from_recipe",
    "shipped_recipes",
]

#: the recipes shipped with the package (the repository's datasets/ folder, installed as package
#: data through the link dogma_bench/recipes -> ../datasets, the way baselines/ is)
RECIPES_DIR = Path(__file__).resolve().parents[1] / "recipes"


#: bounds that keep a simulation's memory and run time sane (docs/simulator.md, "Recipe bounds");
#: the paper's rig has 5 sensors and 116 804 beams per frame
MAX_SENSORS = 16
MAX_BEAMS_PER_FRAME = 2_000_000
MAX_TOTAL_FRAMES = 1_000_000


def _bounds(doc: str = "", **limits) -> dict:
    """Field metadata: a docstring and bounds (gt, ge, lt, le, choices)."""
    return {"doc": doc, **limits}


@dataclass(frozen=True)
class Distribution:
    """A normal distribution clipped to ``[min, max]`` (units of the quantity it draws)."""

    mean: float = field(metadata=_bounds("mean"))
    std: float = field(default=0.0, metadata=_bounds("standard deviation", ge=0.0))
    min: float = field(default=0.0, metadata=_bounds("lower clip"))
    max: float = field(default=1e6, metadata=_bounds("upper clip"))

    def check(self, key: str) -> None:
        if self.min > self.max:
            raise RecipeError(f"recipe key '{key}.min' ({self.min}) must not exceed '{key}.max' ({self.max})")
        if not self.min <= self.mean <= self.max:
            raise RecipeError(f"recipe key '{key}.mean' ({self.mean}) must lie in [min, max] = [{self.min}, {self.max}]")

    def sample(self, rng: np.random.Generator, size=None):
        return np.clip(detrandom.normal(rng, self.mean, self.std, size), self.min, self.max)


@dataclass(frozen=True)
class Interval:
    """A closed interval ``[min, max]``, sampled uniformly."""

    min: float = field(metadata=_bounds("lower end"))
    max: float = field(metadata=_bounds("upper end"))

    def check(self, key: str) -> None:
        if self.min > self.max:
            raise RecipeError(f"recipe key '{key}.min' ({self.min}) must not exceed '{key}.max' ({self.max})")

    def sample(self, rng: np.random.Generator, size=None):
        return rng.uniform(self.min, self.max, size)


@dataclass(frozen=True)
class AgentClassRecipe:
    """One class of road users: how many, how big, how fast, how often they stop."""

    count: int = field(default=0, metadata=_bounds("mean number present at once", ge=0, le=500))
    width: Distribution = field(default_factory=lambda: Distribution(0.55, 0.06, 0.4, 0.75))
    length: Distribution = field(default_factory=lambda: Distribution(0.4, 0.06, 0.25, 0.6))
    speed: Distribution = field(default_factory=lambda: Distribution(1.3, 0.25, 0.5, 2.2))
    stop_probability: float = field(default=0.3, metadata=_bounds("chance of a stop per waypoint", ge=0.0, le=1.0))
    stop_duration: Interval = field(default_factory=lambda: Interval(1.0, 6.0))
    behind_occluders: float = field(default=0.0, metadata=_bounds(
        "chance that a free-roaming route crosses behind a parked car, kiosk, column or wall as seen from the ego",
        ge=0.0, le=1.0))
    group_probability: float = field(default=0.0, metadata=_bounds(
        "chance that a new pedestrian walks with companions side by side (pedestrians only)", ge=0.0, le=1.0))
    group_max: int = field(default=3, metadata=_bounds("most walkers in a group, companions included", ge=2, le=5))
    group_spacing: Interval = field(default_factory=lambda: Interval(1.0, 1.4))

    def check(self, key: str) -> None:
        if self.group_probability > 0 and not key.endswith("pedestrian"):
            raise RecipeError(f"recipe key '{key}.group_probability' must be 0: only pedestrians walk in groups")
        if self.group_spacing.min < 0.8:
            raise RecipeError(f"recipe key '{key}.group_spacing.min' must be >= 0.8 m (walkers side by side must not touch), "
                              f"got {self.group_spacing.min}")
        for name in ("width", "length"):
            if getattr(self, name).min <= 0:
                raise RecipeError(f"recipe key '{key}.{name}.min' must be > 0 m, got {getattr(self, name).min}")
        if self.speed.min <= 0:
            raise RecipeError(f"recipe key '{key}.speed.min' must be > 0 m/s, got {self.speed.min}")
        if self.stop_duration.min < 0:
            raise RecipeError(f"recipe key '{key}.stop_duration.min' must be >= 0 s, got {self.stop_duration.min}")


@dataclass(frozen=True)
class AgentsRecipe:
    """The three classes of docs/conventions.md, with per-class size and speed defaults."""

    pedestrian: AgentClassRecipe = field(default_factory=lambda: AgentClassRecipe(count=12))
    cyclist: AgentClassRecipe = field(
        default_factory=lambda: AgentClassRecipe(
            count=3,
            width=Distribution(0.65, 0.05, 0.5, 0.8),
            length=Distribution(1.75, 0.08, 1.5, 2.0),
            speed=Distribution(4.5, 1.0, 2.5, 7.0),
            stop_probability=0.1,
            stop_duration=Interval(1.0, 4.0),
        )
    )
    car: AgentClassRecipe = field(
        default_factory=lambda: AgentClassRecipe(
            count=3,
            width=Distribution(1.8, 0.08, 1.6, 2.05),
            length=Distribution(4.4, 0.35, 3.6, 5.2),
            speed=Distribution(6.0, 1.5, 3.0, 10.0),
            stop_probability=0.25,
            stop_duration=Interval(1.0, 5.0),
        )
    )

    def items(self):
        return [(f.name, getattr(self, f.name)) for f in fields(self)]


@dataclass(frozen=True)
class SceneRecipe:
    """The static shared space: a street with a central parking lane, buildings on both sides."""

    half_size: float = field(default=40.0, metadata=_bounds("scene spans [-half_size, half_size]^2, m", ge=15.0, le=500.0))
    lane_width: float = field(default=3.2, metadata=_bounds("width of each driving lane, m", ge=2.5, le=5.0))
    building_setback: Interval = field(default_factory=lambda: Interval(10.0, 15.0))
    structure_density: float = field(default=1.0, metadata=_bounds("multiplies parked cars, poles, trees, walls", ge=0.0, le=5.0))
    cross_street: bool = field(default=True, metadata=_bounds("a side street to the north that cars turn into"))
    curb_parking: float = field(default=0.0, metadata=_bounds("share of the parking slots along both curbs holding a car", ge=0.0, le=0.95))
    kiosks: float = field(default=0.0, metadata=_bounds("kiosks and bus shelters per sidewalk (mean)", ge=0.0, le=20.0))
    columns: float = field(default=0.0, metadata=_bounds("advertising columns per sidewalk (mean)", ge=0.0, le=20.0))

    def check(self, key: str) -> None:
        needed = 1.25 + 2 * self.lane_width + 2.0
        if self.building_setback.min < needed:
            raise RecipeError(
                f"recipe key '{key}.building_setback.min' must be >= {needed:.2f} m "
                "(parking lane + two lanes + a 2 m sidewalk)"
            )
        # this also leaves room for curbside parking (2.5 m <= lane_width) before a 2 m sidewalk
        if self.building_setback.max > self.half_size - 2.0:
            raise RecipeError(f"recipe key '{key}.building_setback.max' must be <= half_size - 2 m ({self.half_size - 2.0})")


@dataclass(frozen=True)
class SensorRecipe:
    """One 2D laser scanner: mounting on the ego vehicle and its beam pattern.

    Multi-layer scanners are modelled as repeated beams: each layer sees the same 2D world
    with its own range noise and dropout.
    """

    name: str = field(default="scanner", metadata=_bounds("unique sensor name"))
    x: float = field(default=0.0, metadata=_bounds("mounting position forward of the ego centre, m"))
    y: float = field(default=0.0, metadata=_bounds("mounting position left of the ego centre, m"))
    yaw_deg: float = field(default=0.0, metadata=_bounds("mounting yaw, degrees CCW from ego forward"))
    fov_deg: float = field(default=360.0, metadata=_bounds("horizontal field of view, degrees", gt=0.0, le=360.0))
    azimuth_step_deg: float = field(default=0.2, metadata=_bounds("angle between beams, degrees", gt=0.005, le=10.0))
    layers: int = field(default=16, metadata=_bounds("number of layers (repeated beams)", ge=1, le=128))
    max_range: float = field(default=100.0, metadata=_bounds("maximum range, m", gt=0.0, le=1000.0))
    range_sigma: float = field(default=0.03, metadata=_bounds("range noise standard deviation, m", ge=0.0, le=5.0))
    dropout: float = field(default=0.02, metadata=_bounds("chance that a return is lost", ge=0.0, lt=1.0))

    def check(self, key: str) -> None:
        if self.fov_deg / self.azimuth_step_deg > 100_000:
            raise RecipeError(f"recipe key '{key}.azimuth_step_deg' gives more than 100000 beams per layer")


@dataclass(frozen=True)
class RigRecipe:
    """The sensor rig. ``preset = "paper"`` is the paper's: four VLP-16 at the vehicle corners
    and one IBEO LUX facing forward. A non-empty ``sensors`` list replaces the preset."""

    preset: str = field(default="paper", metadata=_bounds("named rig", choices=("paper", "vlp16-single")))
    sensors: tuple[SensorRecipe, ...] = ()


def rig_sensor_recipes(rig: RigRecipe, ego_length: float, ego_width: float) -> tuple[SensorRecipe, ...]:
    """The sensors of a rig as recipes: its ``sensors`` list, else the named preset's."""
    if rig.sensors:
        return tuple(rig.sensors)
    if rig.preset == "paper":
        # corner scanners 5 cm outside the body, pointing outward along the diagonals
        fx, sy = ego_length / 2 + 0.05, ego_width / 2 + 0.05
        return (
            SensorRecipe(name="vlp16_front_left", x=fx, y=sy, yaw_deg=45.0),
            SensorRecipe(name="vlp16_rear_left", x=-fx, y=sy, yaw_deg=135.0),
            SensorRecipe(name="vlp16_rear_right", x=-fx, y=-sy, yaw_deg=-135.0),
            SensorRecipe(name="vlp16_front_right", x=fx, y=-sy, yaw_deg=-45.0),
            SensorRecipe(name="lux_front", x=ego_length / 2 + 0.1, y=0.0, yaw_deg=0.0, fov_deg=100.0,
                         azimuth_step_deg=0.25, layers=4, max_range=200.0, range_sigma=0.05, dropout=0.02),
        )
    # "vlp16-single": one roof-centre VLP-16, as in many public DOGMa demos
    return (SensorRecipe(name="vlp16_roof", x=0.0, y=0.0, yaw_deg=0.0),)


def sensor_from_recipe(r: SensorRecipe) -> Sensor:
    """The scanner a recipe's ``[[rig.sensors]]`` entry describes (degrees in the recipe, radians here)."""
    return Sensor(
        name=r.name,
        mount=(r.x, r.y, np.deg2rad(r.yaw_deg)),
        fov=np.deg2rad(r.fov_deg),
        azimuth_step=np.deg2rad(r.azimuth_step_deg),
        layers=r.layers,
        max_range=r.max_range,
        range_sigma=r.range_sigma,
        dropout=r.dropout,
    )


@dataclass(frozen=True)
class EgoRecipe:
    """The ego vehicle. Parked in the middle parking lane by default, as in the paper."""

    length: float = field(default=4.6, metadata=_bounds("body length, m", gt=1.0, le=20.0))
    width: float = field(default=1.9, metadata=_bounds("body width, m", gt=0.5, le=4.0))
    motion: bool = field(default=False, metadata=_bounds("drive along the eastbound lane instead of parking"))
    speed: float = field(default=3.0, metadata=_bounds("driving speed when motion = true, m/s", gt=0.0, le=20.0))


@dataclass(frozen=True)
class SplitsRecipe:
    """Shares of the sequences held out for validation and testing; the rest trains.

    With N sequences, ``round(val * N)`` go to ``val``, ``round(test * N)`` to ``test``; which
    ones is fixed by the data set seed.
    """

    val: float = field(default=0.1, metadata=_bounds("share of sequences for validation", ge=0.0, le=1.0))
    test: float = field(default=0.1, metadata=_bounds("share of sequences for testing", ge=0.0, le=1.0))

    def check(self, key: str) -> None:
        if self.val + self.test > 1.0:
            raise RecipeError(f"recipe keys '{key}.val' + '{key}.test' must not exceed 1, got {self.val + self.test}")


@dataclass(frozen=True)
class Recipe:
    """A whole data set recipe. ``simulate(recipe, seed)`` turns it into one sequence."""

    name: str = field(default="unnamed", metadata=_bounds("data set name"))
    frames: int = field(default=100, metadata=_bounds("frames per sequence", ge=1, le=100_000))
    dt: float = field(default=0.1, metadata=_bounds("time between frames, s", gt=0.0, le=1.0))
    grid: str = field(default="small", metadata=_bounds("grid preset", choices=tuple(PRESETS)))
    sequences: int = field(default=10, metadata=_bounds("sequences in the data set", ge=1, le=100_000))
    splits: SplitsRecipe = field(default_factory=SplitsRecipe)
    scene: SceneRecipe = field(default_factory=SceneRecipe)
    agents: AgentsRecipe = field(default_factory=AgentsRecipe)
    rig: RigRecipe = field(default_factory=RigRecipe)
    ego: EgoRecipe = field(default_factory=EgoRecipe)

    def check(self, key: str) -> None:
        """Refuse a recipe whose simulation would be absurd in memory or time (the bounds of
        docs/simulator.md, "Recipe bounds"): too many sensors, beams per frame, frames in all, or a
        sequence whose scans and DOGMa states exceed the memory budget."""
        sensors = [sensor_from_recipe(s) for s in rig_sensor_recipes(self.rig, self.ego.length, self.ego.width)]
        if len(sensors) > MAX_SENSORS:
            raise RecipeError(f"recipe key 'rig.sensors' lists {len(sensors)} sensors; at most {MAX_SENSORS}")
        beams = sum(s.layers * s.beams for s in sensors)
        if beams > MAX_BEAMS_PER_FRAME:
            raise RecipeError(f"recipe key 'rig.sensors' casts {beams} beams per frame (layers × beams over the sensors); "
                              f"at most {MAX_BEAMS_PER_FRAME}: fewer sensors or layers, or a larger azimuth_step_deg")
        if self.frames * self.sequences > MAX_TOTAL_FRAMES:
            raise RecipeError(f"recipe keys 'frames' × 'sequences' = {self.frames * self.sequences} frames; at most "
                              f"{MAX_TOTAL_FRAMES} in one data set")
        grid = PRESETS[self.grid]
        # what one sequence holds at once: its scans (float32 ranges) and its DOGMa states (float32)
        sequence_bytes = self.frames * (4 * beams + 4 * 7 * grid.rows * grid.cols)
        check_budget(sequence_bytes, f"recipe key 'frames' ({self.frames} frames of {beams} beams and "
                     f"{grid.rows} × {grid.cols} cells)", "fewer frames per sequence, or fewer beams")

    @classmethod
    def from_dict(cls, table: dict, name: str | None = None) -> "Recipe":
        """Build and validate a recipe from a nested dict (a parsed TOML document)."""
        if not isinstance(table, dict):
            raise RecipeError(f"a recipe must be a table of keys, got {type(table).__name__}")
        recipe = _merge(cls, table, "", cls())
        if name is not None and "name" not in table:
            recipe = replace(recipe, name=name)
        return recipe

    def to_dict(self) -> dict:
        """Plain nested dict (JSON-serialisable) of every value, defaults included."""
        return _listify(asdict(self))


def shipped_recipes() -> dict[str, Path]:
    """The recipes shipped with the package, by name (the file's stem), sorted."""
    return {p.stem: p for p in sorted(RECIPES_DIR.glob("*.toml"))}


def resolve_recipe(recipe: str | Path) -> Path:
    """The recipe file that ``recipe`` names: an existing file, or the name of a shipped recipe
    (``benchmark-small``, with or without ``.toml``), found from any working folder."""
    path = Path(recipe)
    if path.is_file():
        return path
    shipped = shipped_recipes()
    name = path.name[: -len(".toml")] if path.name.endswith(".toml") else path.name
    # a bare name, or the repository's datasets/NAME.toml spelled from another folder
    if name in shipped and (path.parent == Path(".") or path.parent.name == "datasets"):
        return shipped[name]
    what = "file does not exist and is not" if path.suffix or path.parent != Path(".") else "is neither a file nor"
    raise RecipeError(f"recipe {str(recipe)!r} {what} a shipped recipe; shipped recipes: "
                      f"{', '.join(shipped) or 'none'} (`dogma-bench recipes` describes them), or give a .toml file")


def recipe_description(path: str | Path) -> str:
    """The head of a recipe file's leading comment, up to its first colon or full stop (what
    `dogma-bench recipes` shows)."""
    lines = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    text = " ".join(" ".join(lines).split()) + " "
    ends = [i for i in (text.find(": "), text.find(". ")) if i >= 0]
    return text[: min(ends)].strip() if ends else text.strip()


def load_recipe(path: str | Path) -> Recipe:
    """Load and validate a recipe: a TOML file, or the name of a shipped recipe
    (:func:`resolve_recipe`); the name defaults to the file's stem."""
    path = resolve_recipe(path)
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise RecipeError(f"recipe file {str(path)!r} is not valid TOML: {err}") from None
    return Recipe.from_dict(table, name=path.stem)


# --- the generic merge-and-validate walk --------------------------------------------------


def _merge(cls, table: dict, prefix: str, base):
    """Override ``base`` (an instance of dataclass ``cls``) with the keys of ``table``."""
    hints = get_type_hints(cls)
    known = [f.name for f in fields(cls)]
    for key in table:
        if key not in known:
            raise RecipeError(f"unknown recipe key '{prefix}{key}'; known keys here: {', '.join(known)}")
    values = {}
    for f in fields(cls):
        if f.name in table:
            values[f.name] = _convert(hints[f.name], table[f.name], prefix + f.name, getattr(base, f.name), f.metadata)
        else:
            values[f.name] = getattr(base, f.name)
    obj = cls(**values)
    if hasattr(obj, "check"):
        obj.check(prefix.rstrip("."))
    return obj


_TYPE_WORDS = {bool: "true or false", int: "an integer", float: "a number", str: "a string"}


def _convert(kind, value: Any, key: str, current, meta) -> Any:
    if is_dataclass(kind):
        if not isinstance(value, dict):
            raise RecipeError(f"recipe key '{key}' must be a table, got {_describe(value)}")
        return _merge(kind, value, key + ".", current)
    if get_origin(kind) is tuple:
        (item_kind, _) = get_args(kind)
        if not isinstance(value, list):
            raise RecipeError(f"recipe key '{key}' must be an array of tables, got {_describe(value)}")
        items = []
        for i, item in enumerate(value):
            if not isinstance(item, dict):
                raise RecipeError(f"recipe key '{key}[{i}]' must be a table, got {_describe(item)}")
            items.append(_merge(item_kind, item, f"{key}[{i}].", item_kind()))
        return tuple(items)
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if ok:
            value = float(value)
            if not math.isfinite(value):
                raise RecipeError(f"recipe key '{key}' must be a finite number, got {value}")
    elif kind is str:
        ok = isinstance(value, str)
    else:  # pragma: no cover - a schema bug, not a user error
        raise TypeError(f"unsupported recipe field type {kind!r} at {key}")
    if not ok:
        raise RecipeError(f"recipe key '{key}' must be {_TYPE_WORDS[kind]}, got {_describe(value)}")
    _check_bounds(key, value, meta)
    return value


def _check_bounds(key: str, value, meta) -> None:
    checks = (
        ("gt", lambda v, b: v > b, "> {}"),
        ("ge", lambda v, b: v >= b, ">= {}"),
        ("lt", lambda v, b: v < b, "< {}"),
        ("le", lambda v, b: v <= b, "<= {}"),
    )
    for name, test, words in checks:
        if name in meta and not test(value, meta[name]):
            raise RecipeError(f"recipe key '{key}' must be {words.format(meta[name])}, got {value!r}")
    if "choices" in meta and value not in meta["choices"]:
        raise RecipeError(f"recipe key '{key}' must be one of {', '.join(map(repr, meta['choices']))}, got {value!r}")


def _describe(value) -> str:
    kind = {bool: "a boolean", int: "an integer", float: "a number", str: "a string", list: "an array", dict: "a table"}
    return f"{kind.get(type(value), type(value).__name__)} ({value!r})" if not isinstance(value, (dict, list)) else kind[type(value)]


def _listify(value):
    """Tuples to lists, so that ``Recipe.from_dict(r.to_dict()) == r`` and JSON round-trips."""
    if isinstance(value, dict):
        return {k: _listify(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_listify(v) for v in value]
    return value
