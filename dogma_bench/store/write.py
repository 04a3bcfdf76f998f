"""Writing a store: the root (created once, checked on every resume) and one sequence group.

Every sequence group is written by exactly one task and carries its completion marker
(``complete = true`` in its attributes) written last, after its digest; a group without it is
half-written and is rebuilt from scratch.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import zarr
from zarr.codecs import ZstdCodec

from dogma_bench import __version__
from dogma_bench.dogma import CHANNELS, SensorModel, iter_sequence, params_for_preset
from dogma_bench.grid import GridSpec, preset
from dogma_bench.labels import LabelParams
from dogma_bench.sim import Recipe, SimSequence, simulate
from dogma_bench.sim.world import rasterize_box
from dogma_bench.store.fingerprint import ArrayHasher, array_digest, sequence_digest
from dogma_bench.store.format import (
    CLASS_NAMES,
    FORMAT_NAME,
    FORMAT_VERSION,
    LABEL_BOX_COLUMNS,
    SEQUENCES,
    TRUTH_BOX_COLUMNS,
    StoreError,
    check_sequence_id,
)
from dogma_bench.store.tables import write_table

__all__ = ["FrameArray", "SequenceResult", "write_sequence", "build_sequence", "fingerprint_header", "store_header"]

_ZSTD = ZstdCodec(level=3)


def fingerprint_header(attrs: dict) -> dict:
    """The root attributes that define a store's content (the recipe without its name)."""
    recipe = dict(attrs["recipe"])
    recipe.pop("name", None)
    return {
        "format_version": attrs["format_version"],
        "grid": attrs["grid"],
        "channels": attrs["channels"],
        "dt": attrs["dt"],
        "recipe": recipe,
        "seed": attrs["seed"],
        "sequences": attrs["sequences"],
        "splits": attrs["splits"],
        "source": attrs.get("source", "simulation"),
    }


def store_header(recipe: Recipe | dict, grid: GridSpec, dt: float, seed: int, sequences: list[str], splits: dict,
                 filter_params: dict, source: str = "simulation") -> dict:
    """Root attributes of a new store (the fingerprint is added when it is complete)."""
    return {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "grid": grid.to_dict(),
        "channels": list(CHANNELS),
        "dt": float(dt),
        "recipe": recipe.to_dict() if isinstance(recipe, Recipe) else recipe,
        "seed": int(seed),
        "sequences": list(sequences),
        "splits": {k: list(v) for k, v in splits.items()},
        "filter_params": filter_params,
        "sensor_model": {"p_occupied": SensorModel().p_occupied, "p_free_near": SensorModel().p_free_near},
        "toolkit_version": __version__,
        "source": source,
        "fingerprint": None,
    }


class FrameArray:
    """An array written one frame (first-axis chunk) at a time, hashed as it goes."""

    def __init__(self, group: zarr.Group, path: str, shape: tuple[int, ...], dtype: str, dims: list[str], attrs: dict | None = None):
        parent, _, name = path.rpartition("/")
        target = group.require_group(parent) if parent else group
        self.array = target.create_array(
            name, shape=shape, chunks=(1, *shape[1:]), dtype=dtype, compressors=_ZSTD, fill_value=0,
            dimension_names=dims, attributes=attrs or {}, overwrite=True,
        )
        self.path = path
        self.dtype = np.dtype(dtype)
        self.hasher = ArrayHasher()
        self.next = 0

    def write(self, frame: int, values: np.ndarray) -> None:
        if frame != self.next:
            raise RuntimeError(f"{self.path}: frames must be written in order (got {frame}, expected {self.next})")
        values = np.asarray(values, dtype=self.dtype)
        self.array[frame] = values
        self.hasher.update(values)
        self.next += 1

    def entry(self) -> tuple[str, tuple[int, ...], str]:
        return (str(self.dtype), tuple(self.array.shape), self.hasher.hexdigest())


@dataclass
class SequenceResult:
    """What a sequence task reports back to the build."""

    sequence: str
    frames: int
    digest: str
    objects: dict
    seconds: dict = field(default_factory=dict)


def _truth_cells_frame(truth_frame: pd.DataFrame, grid: GridSpec) -> np.ndarray:
    mask = np.zeros(grid.shape, dtype=bool)
    for x, y, w, length, yaw in truth_frame[["x", "y", "width", "length", "yaw"]].itertuples(index=False):
        rasterize_box(mask, grid, x, y, w, length, yaw)
    return mask


def object_counts(truth: pd.DataFrame) -> dict:
    """Per class: distinct tracks and boxes (track-frames)."""
    out = {}
    for cls in CLASS_NAMES:
        rows = truth[truth["cls"] == cls]
        out[cls] = {"tracks": int(rows["track_id"].nunique()), "boxes": int(len(rows))}
    return out


def write_sequence(root: zarr.Group, seq_id: str, sim: SimSequence, grid: GridSpec, states, seconds: dict | None = None,
                   seed: int | None = None, label_params=None) -> SequenceResult:
    """Write one sequence group from a simulation (or recording) and its DOGMa states.

    ``states`` yields ``(frame, state)`` with state float32 ``[7, rows, cols]``. With
    ``label_params`` (a :class:`~dogma_bench.labels.LabelParams`) the labels are generated from
    the written DOGMa before the sequence is marked complete. A group of the same id is
    replaced. The completion marker is written last.
    """
    check_sequence_id(seq_id)
    seconds = dict(seconds or {})
    parent = root.require_group(SEQUENCES)
    if seq_id in parent:
        del parent[seq_id]
    group = parent.create_group(seq_id)
    group.attrs.update({"seed": seed, "frames": sim.frames, "complete": False})
    group.require_group("truth")
    group.require_group("labels")
    T = sim.frames
    dogma = FrameArray(group, "dogma", (T, len(CHANNELS), grid.rows, grid.cols), "float16",
                       ["frame", "channel", "row", "col"], {"channels": list(CHANNELS), "units": "masses 1; velocities m/s; variances m^2/s^2"})
    truth_cells = FrameArray(group, "truth/cells", (T, grid.rows, grid.cols), "uint8", ["frame", "row", "col"],
                             {"meaning": "1 where a road user's box covers the cell centre"})
    label_cells = FrameArray(group, "labels/cells", (T, grid.rows, grid.cols), "uint8", ["frame", "row", "col"],
                             {"values": {"0": "free/unknown", "1": "static", "2": "dynamic"}})
    group["labels"].attrs["status"] = "none"  # filled in by the label generation
    truth_by_frame = {f: rows for f, rows in sim.truth.groupby("frame")}
    empty = sim.truth.iloc[0:0]
    filter_s = write_s = 0.0
    t0 = time.perf_counter()
    zeros = np.zeros(grid.shape, np.uint8)
    for t, state in states:
        t1 = time.perf_counter()
        filter_s += t1 - t0
        dogma.write(t, state.astype(np.float16))
        truth_cells.write(t, _truth_cells_frame(truth_by_frame.get(t, empty), grid))
        label_cells.write(t, zeros)
        t0 = time.perf_counter()
        write_s += t0 - t1
    t1 = time.perf_counter()
    entries = {a.path: a.entry() for a in (dogma, truth_cells, label_cells)}
    poses = np.asarray(sim.ego_poses, dtype=np.float64)
    group.create_array("ego_pose", data=poses, chunks=poses.shape, compressors=_ZSTD, dimension_names=["frame", "pose"],
                       attributes={"columns": ["x", "y", "yaw"], "units": "m, m, rad (world frame)"}, overwrite=True)
    entries["ego_pose"] = (str(poses.dtype), poses.shape, array_digest(poses))
    for path, df, columns in (("truth/boxes", sim.truth, TRUTH_BOX_COLUMNS),
                              ("labels/boxes", pd.DataFrame(columns=list(LABEL_BOX_COLUMNS)), LABEL_BOX_COLUMNS)):
        for col, values in write_table(group, path, df, columns).items():
            entries[f"{path}/{col}"] = (str(values.dtype), values.shape, array_digest(values))
    digest = sequence_digest(entries)
    seconds["dogma"] = seconds.get("dogma", 0.0) + filter_s  # sensor model and filter
    seconds["write"] = write_s + time.perf_counter() - t1
    if label_params is not None:
        from dogma_bench.store.label import label_sequence

        t2 = time.perf_counter()
        label_sequence(group, grid, sim.dt, label_params)  # restamps the digest
        digest = group.attrs["digest"]
        seconds["labels"] = time.perf_counter() - t2
    objects = object_counts(sim.truth)
    group.attrs.update({"digest": digest, "objects": objects, "seconds": {k: round(v, 3) for k, v in seconds.items()}})
    if label_params is None:
        group["labels"].attrs["status"] = "none"
    group.attrs["complete"] = True  # the completion marker, last
    return SequenceResult(seq_id, T, digest, objects, seconds)


def build_sequence(out: str, seq_id: str, recipe_dict: dict, seed: int, threads: int | None = None) -> SequenceResult:
    """One build task: simulate, run the DOGMa, write. Runs in a Dask worker or in-process."""
    if threads:
        import numba

        numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    recipe = Recipe.from_dict(recipe_dict)
    t0 = time.perf_counter()
    sim = simulate(recipe, seed)
    simulate_s = time.perf_counter() - t0
    grid = preset(recipe.grid)
    root = zarr.open_group(out, mode="r+")
    states = iter_sequence(sim, grid, params_for_preset(recipe.grid), SensorModel(), seed=seed)
    return write_sequence(root, seq_id, sim, grid, states, seconds={"simulate": simulate_s}, seed=seed, label_params=LabelParams())


def ensure_writable(out: str) -> None:
    """Raise StoreError if ``out`` cannot be written as a store (e.g. a plain file)."""
    if isinstance(out, str) and "://" not in out:
        from pathlib import Path

        path = Path(out)
        if path.exists() and not path.is_dir():
            raise StoreError(f"--out {out!r} is a file, not a store folder; choose a new path such as data.zarr")
