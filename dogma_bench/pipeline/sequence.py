"""One sequence through the pipeline: simulate -> filter -> label -> write (``build_sequence``).

The pipeline is the only part that knows every stage: it takes a recipe to the simulator
(:mod:`dogma_bench.sim`), the scans to the DOGMa (:mod:`dogma_bench.dogma`), the written DOGMa to
the label generation (:mod:`dogma_bench.labels`), and hands everything to the store
(:mod:`dogma_bench.store`), which only stores. See docs/architecture.md.
"""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
import zarr

from dogma_bench.dogma import SensorModel, iter_sequence, params_for_preset
from dogma_bench.grid import GridSpec, preset
from dogma_bench.labels import LabelParams
from dogma_bench.pipeline.label import label_sequence
from dogma_bench.sim import Recipe, simulate
from dogma_bench.store.fingerprint import restamp_digest
from dogma_bench.store.format import SEQUENCES
from dogma_bench.store.write import SequenceResult, mark_complete, write_sequence

__all__ = ["build_sequence", "sensor_model_attrs", "write_labelled_sequence"]


def sensor_model_attrs(model: SensorModel | None = None) -> dict:
    """The inverse sensor model's parameters as the store header records them."""
    model = model or SensorModel()
    return {"p_occupied": model.p_occupied, "p_free_near": model.p_free_near}


def write_labelled_sequence(root: zarr.Group, seq_id: str, source, grid: GridSpec, states, seconds: dict | None = None,
                            seed: int | None = None, label_params: LabelParams | None = None,
                            extra: Callable[[zarr.Group], None] | None = None) -> SequenceResult:
    """Write a sequence (:func:`dogma_bench.store.write.write_sequence`), label it from what was written,
    then mark it complete; ``source`` is a simulation or a recording (``frames``, ``dt``, ``ego_poses``, ``truth``).

    ``extra(group)`` adds what else belongs to the sequence (a recording's annotated region, its
    attributes) before the digest is stamped and the sequence marked complete.
    """
    masses = np.empty((source.frames, 2, grid.rows, grid.cols), np.float16)
    result = write_sequence(root, seq_id, source, grid, states, seconds=seconds, seed=seed, complete=False,
                            masses=masses)
    group = root[SEQUENCES][seq_id]
    t0 = time.perf_counter()
    # the masses and digests of what was just written: nothing is read back (restamps the digest)
    label_sequence(group, grid, source.dt, label_params or LabelParams(), masses=masses, known=result.entries)
    del masses
    result.digest = group.attrs["digest"]
    result.seconds["labels"] = time.perf_counter() - t0
    if extra is not None:
        extra(group)
        result.digest = restamp_digest(group, result.entries)
    return mark_complete(group, result)


def build_sequence(out: str, seq_id: str, recipe_dict: dict, seed: int, threads: int | None = None) -> SequenceResult:
    """One build task: simulate, run the DOGMa, label, write. Runs in a Dask worker or in-process."""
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
    return write_labelled_sequence(root, seq_id, sim, grid, states, seconds={"simulate": simulate_s}, seed=seed)
