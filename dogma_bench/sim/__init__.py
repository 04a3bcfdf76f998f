"""The world simulator: recipes, the shared-space layout, road users, the laser rig."""

from dogma_bench.sim.recipe import Recipe, load_recipe
from dogma_bench.sim.sensors import Rig, ScanFrame, Sensor
from dogma_bench.sim.world import TRUTH_COLUMNS, SimSequence, simulate

__all__ = ["Recipe", "Rig", "ScanFrame", "Sensor", "SimSequence", "TRUTH_COLUMNS", "load_recipe", "simulate"]
