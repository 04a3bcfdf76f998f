"""The Dynamic Occupancy Grid Map: inverse sensor model and the Nuss particle filter."""

import os

import numba

# numba's default OpenMP layer costs milliseconds per parallel launch on small VMs; the
# workqueue layer does not (docs/dogma.md). A user's NUMBA_THREADING_LAYER still wins.
if "NUMBA_THREADING_LAYER" not in os.environ:
    numba.config.THREADING_LAYER = "workqueue"

from dogma_bench.conventions import CHANNELS, occupancy_probability  # noqa: E402
from dogma_bench.dogma.filter import DogmaFilter, validate_measurement  # noqa: E402
from dogma_bench.dogma.params import PRESET_PARAMS, FilterParams, params_for_preset  # noqa: E402
from dogma_bench.dogma.sensor_model import SensorModel, dempster_combine, measurement_grid  # noqa: E402
from dogma_bench.dogma.sequence import iter_sequence, run_sequence  # noqa: E402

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
