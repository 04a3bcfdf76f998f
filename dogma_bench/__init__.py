"""dogma-bench: a benchmark for deep object tracking on Dynamic Occupancy Grid Maps.

After Engel, Hoermann, Henzler, Dietmayer, "Deep Object Tracking on Dynamic Occupancy Grid
Maps Using RNNs" (ITSC 2018). See ``docs/`` and the README for the pipeline.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("dogma-bench")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
