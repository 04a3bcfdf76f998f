"""The store format (version 1): names, layout and checks shared by writer and reader.

The full specification is ``docs/store-format.md``. In short, a Zarr v3 group::

    zarr.json                      root attributes (below)
    sequences/<id>/                one group per sequence, attributes: seed, frames, objects,
                                   digest, complete (written last: the completion marker)
        dogma                      float16 [frame, channel, row, col], chunks of 10 frames x 1 channel, Zstd
        ego_pose                   float64 [frame, pose]  (x, y, yaw; world frame, m and rad)
        truth/cells                uint8   [frame, row, col] 1 where a road user covers the cell
        truth/boxes/<column>       1-D columns of the truth table (docs/conventions.md names)
        labels/cells               uint8   [frame, row, col] 0 free/unknown, 1 static, 2 dynamic
        labels/boxes/<column>      1-D columns of the label boxes

Root attributes: ``format``, ``format_version``, ``grid``, ``channels``, ``dt``, ``recipe``,
``seed``, ``sequences`` (ids), ``splits``, ``filter_params``, ``sensor_model``,
``toolkit_version``, ``fingerprint`` (set when every sequence is complete).
"""

from __future__ import annotations

import re

from dogma_bench.conventions import CLASSES
from dogma_bench.errors import DogmaBenchError

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "SEQUENCES",
    "TRUTH_BOX_COLUMNS",
    "LABEL_BOX_COLUMNS",
    "LABEL_BOX_DEFAULTS",
    "CLASS_NAMES",
    "LABEL_VALUES",
    "LABELS_GENERATED",
    "LABELS_UNAVAILABLE",
    "StoreError",
    "sequence_id",
    "check_sequence_id",
]

FORMAT_NAME = "dogma-bench-store"
FORMAT_VERSION = 1
SEQUENCES = "sequences"
CLASS_NAMES = CLASSES  # truth ``cls`` codes index this tuple
LABEL_VALUES = {"free_or_unknown": 0, "static": 1, "dynamic": 2}
# a sequence's ``labels`` status: "none" (not labelled), "writing", or one of these when done
LABELS_GENERATED = "generated"
LABELS_UNAVAILABLE = "unavailable (moving ego)"

# column -> dtype on disk; ``cls`` is stored as uint8 codes into CLASS_NAMES
TRUTH_BOX_COLUMNS = {
    "frame": "int32", "track_id": "int64", "cls": "uint8", "x": "float64", "y": "float64",
    "width": "float64", "length": "float64", "yaw": "float64", "vx": "float64", "vy": "float64",
    "visibility": "float64",
}
LABEL_BOX_COLUMNS = {
    "frame": "int32", "track_id": "int64", "x": "float64", "y": "float64", "width": "float64",
    "length": "float64", "yaw": "float64", "vx": "float64", "vy": "float64", "occluded": "bool",
}
# label-box columns a store written before they existed may lack, with the value they read as
LABEL_BOX_DEFAULTS = {"occluded": False}

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$")


class StoreError(DogmaBenchError):
    """A store is missing, foreign, incompatible or broken."""


def sequence_id(index: int) -> str:
    """The id of the ``index``-th sequence of a built data set."""
    return f"seq-{index:05d}"


def check_sequence_id(name: str) -> str:
    """Refuse ids that could leave the store: separators, ``..``, empty or odd characters."""
    if not isinstance(name, str) or not _ID.match(name) or ".." in name:
        raise StoreError(
            f"sequence id {name!r} is not allowed: use letters, digits, '_', '-' or '.', "
            "starting with a letter or digit, without '..' or path separators"
        )
    return name
