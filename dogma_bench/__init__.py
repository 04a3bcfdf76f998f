"""dogma-bench: a benchmark for deep object tracking on Dynamic Occupancy Grid Maps.

After Engel, Hoermann, Henzler, Dietmayer, "Deep Object Tracking on Dynamic Occupancy Grid
Maps Using RNNs" (ITSC 2018). See ``docs/`` and the README for the pipeline.
"""

import os as _os
import sys as _sys
from importlib.metadata import PackageNotFoundError, version

# numba's default threading layer (OpenMP) costs milliseconds per parallel launch on small VMs,
# and it resets the OpenMP thread count that torch shares, so that `predict --threads 1` ran its
# network on every core after the first decoded frame; the workqueue layer does neither
# (docs/dogma.md). Set here, before any module compiles a parallel kernel; a user's
# NUMBA_THREADING_LAYER still wins.
if "NUMBA_THREADING_LAYER" not in _os.environ:
    _os.environ["NUMBA_THREADING_LAYER"] = "workqueue"
    if "numba" in _sys.modules:  # imported before us: its config was read already
        _sys.modules["numba"].config.THREADING_LAYER = "workqueue"

try:
    __version__ = version("dogma-bench")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
