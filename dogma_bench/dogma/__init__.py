"""The Dynamic Occupancy Grid Map: inverse sensor model and the Nuss particle filter."""

# numba's threading layer is chosen once, in dogma_bench/__init__.py
from dogma_bench.conventions import CHANNELS, occupancy_probability
from dogma_bench.dogma.filter import DogmaFilter, validate_measurement
from dogma_bench.dogma.params import PRESET_PARAMS, FilterParams, params_for_preset
from dogma_bench.dogma.sensor_model import SensorModel, dempster_combine, measurement_grid
from dogma_bench.dogma.sequence import iter_sequence, run_sequence

__all__ = [
    "CHANNELS",
    "DogmaFilter",
    "FilterParams",
    "PRESET_PARAMS",
    "SensorModel",
    "dempster_combine",
    "measurement_grid",
    "iter_sequence",
    "occupancy_probability",
    "params_for_preset",
    "run_sequence",
    "validate_measurement",
]
