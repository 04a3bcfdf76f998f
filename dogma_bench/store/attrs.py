"""A store's root attributes, read from a stranger's ``zarr.json``, checked before they are used.

The grid, channels, time step, sequence list and splits decide what every reader allocates and
which folders it opens. :func:`check_root_attrs` refuses a malformed value with one
:class:`~dogma_bench.store.format.StoreError` naming the store and the attribute, and holds the
grid to the memory budget (one float32 DOGMa frame, :func:`dogma_bench.limits.check_budget`)
before any grid-sized array is made.
"""

from __future__ import annotations

from typing import Any

from dogma_bench.confined import EscapingPathError, check_relative_key
from dogma_bench.conventions import CHANNELS
from dogma_bench.limits import check_budget
from dogma_bench.numbers import is_int, is_number
from dogma_bench.store.format import StoreError, check_sequence_id

__all__ = ["MAX_FRAMES", "MAX_SEQUENCES", "check_anchors_attr", "check_root_attrs", "frame_bytes"]

#: the most frames a sequence and sequences a store may state (the recipe's bounds)
MAX_FRAMES = 100_000
MAX_SEQUENCES = 100_000
#: the longest time between frames a store may state, seconds
_MAX_DT = 10.0


def _fail(where: str, key: str, problem: str) -> StoreError:
    return StoreError(f"{where}: root attribute {key!r} {problem}; the store's zarr.json is damaged or not written "
                      "by dogma-bench (rebuild it: dogma-bench build RECIPE --out PATH)")




def frame_bytes(rows: int, cols: int, channels: int) -> int:
    """Bytes of one DOGMa frame ``[channels, rows, cols]`` as float32 (what readers hand out)."""
    return 4 * channels * rows * cols


def _check_grid(where: str, grid: Any, channels: int) -> None:
    if not isinstance(grid, dict):
        raise _fail(where, "grid", "is not a {rows, cols, resolution} table")
    for key in ("rows", "cols"):
        value = grid.get(key)
        if not is_int(value) or value < 1:
            raise _fail(where, f"grid.{key}", f"is {value!r:.80}, not a positive number of cells")
    resolution = grid.get("resolution")
    if not is_number(resolution) or not 0 < resolution <= 100:
        raise _fail(where, "grid.resolution", f"is {resolution!r:.80}, not a cell size in metres in (0, 100]")
    rows, cols = grid["rows"], grid["cols"]
    check_budget(frame_bytes(rows, cols, channels), f"{where}: a grid of {rows} × {cols} cells (one float32 DOGMa frame)",
                 "the store's grid is not of a sane size")


def _check_sequences(where: str, attrs: dict) -> list[str]:
    sequences = attrs.get("sequences")
    if not isinstance(sequences, list) or len(sequences) > MAX_SEQUENCES:
        raise _fail(where, "sequences", f"is not a list of at most {MAX_SEQUENCES} sequence ids")
    for seq in sequences:
        try:  # a name used as a folder of the store: it must stay inside
            check_relative_key(seq, f"{where}: root attribute 'sequences'")
            check_sequence_id(seq)
        except (EscapingPathError, StoreError) as err:
            raise _fail(where, "sequences", f"holds {seq!r:.80}: {err}") from None
    if len(set(sequences)) != len(sequences):
        raise _fail(where, "sequences", "names a sequence twice")
    return sequences


def _check_splits(where: str, splits: Any, sequences: list[str]) -> None:
    if not isinstance(splits, dict) or not all(isinstance(k, str) and isinstance(v, list) for k, v in splits.items()):
        raise _fail(where, "splits", "is not a table of split names to lists of sequence ids")
    known = set(sequences)
    for name, members in splits.items():
        unknown = [s for s in members if not isinstance(s, str) or s not in known]
        if unknown:
            raise _fail(where, f"splits.{name}", f"names {unknown[0]!r:.80}, which is not in the store's sequences")


def check_root_attrs(where: str, attrs: dict) -> None:
    """Refuse root attributes (``where`` names the store: ``"store 'x.zarr'"``) whose format version,
    channels, grid, time step, sequences or splits are malformed, or whose grid would exceed the
    memory budget."""
    version = attrs.get("format_version")
    if not is_int(version) or version < 1:
        raise _fail(where, "format_version", f"is {version!r:.80}, not a version number")
    channels = attrs.get("channels")
    if (not isinstance(channels, list) or not channels or len(set(map(str, channels))) != len(channels)
            or not all(isinstance(c, str) and c in CHANNELS for c in channels)):
        raise _fail(where, "channels", f"is {channels!r:.120}, not a list of distinct DOGMa channels ({', '.join(CHANNELS)})")
    _check_grid(where, attrs.get("grid"), len(channels))
    dt = attrs.get("dt")
    if not is_number(dt) or not 0 < dt <= _MAX_DT:
        raise _fail(where, "dt", f"is {dt!r:.80}, not a time between frames in (0, {_MAX_DT:g}] s")
    _check_splits(where, attrs.get("splits"), _check_sequences(where, attrs))
    fingerprint = attrs.get("fingerprint")
    if fingerprint is not None and not isinstance(fingerprint, str):
        raise _fail(where, "fingerprint", f"is {fingerprint!r:.80}, not null or a string")
    for key in ("recipe", "filter_params", "sensor_model"):
        if key in attrs and attrs[key] is not None and not isinstance(attrs[key], dict):
            raise _fail(where, key, "is not a table")
    if attrs.get("anchors") is not None:
        check_anchors_attr(where, attrs["anchors"])


#: the anchors the models' heads take (models.interface.HEADS: dw 10, dori 12); store/ sits above models/
_ANCHOR_SHAPES, _ANCHOR_ORIENTATIONS = 10, 12


def check_anchors_attr(where: str, anchors: Any) -> None:
    """The fitted anchors a store holds (``dogma-bench anchors``): 10 positive (width, length)
    shapes and 12 finite orientations in degrees."""
    shapes = anchors.get("shapes") if isinstance(anchors, dict) else None
    orientations = anchors.get("orientations_deg") if isinstance(anchors, dict) else None
    if (not isinstance(shapes, list) or len(shapes) != _ANCHOR_SHAPES
            or not all(isinstance(s, list) and len(s) == 2 and all(is_number(v) and v > 0 for v in s) for s in shapes)):
        raise _fail(where, "anchors.shapes", f"is not {_ANCHOR_SHAPES} pairs of positive (width, length) in metres")
    if not isinstance(orientations, list) or len(orientations) != _ANCHOR_ORIENTATIONS or not all(map(is_number, orientations)):
        raise _fail(where, "anchors.orientations_deg", f"is not {_ANCHOR_ORIENTATIONS} finite angles in degrees")
