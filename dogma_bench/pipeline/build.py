"""``build_store``: a data set from a recipe, one Dask task per sequence, resumable.

Sequences are independent, so building is a map over them: each task
(:func:`dogma_bench.pipeline.sequence.build_sequence`) simulates, runs the DOGMa, labels and writes its own group (no two writers ever touch one group); the driver alone writes
the root. Local worker processes by default, or any ``dask.distributed`` scheduler; a single
worker runs in this process without Dask. A killed build is resumed by running it again:
complete sequences are kept, half-written ones (no completion marker) are rebuilt.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zarr
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from dogma_bench.dogma import params_for_preset
from dogma_bench.grid import preset
from dogma_bench.sim import Recipe, load_recipe
from dogma_bench.pipeline.sequence import build_sequence, sensor_model_attrs
from dogma_bench.store.fingerprint import finalize_store
from dogma_bench.store.format import LABELS_GENERATED, LABELS_UNAVAILABLE, SEQUENCES, StoreError, sequence_id
from dogma_bench.store.write import SequenceResult, prepare_store, root_attrs, store_header

__all__ = ["BuildResult", "build_store", "sequence_seed", "make_splits"]


def sequence_seed(seed: int, index: int) -> int:
    """The seed of sequence ``index`` of a data set built with ``seed`` (independent of N)."""
    return int(np.random.SeedSequence([int(seed), int(index), 0x53455153]).generate_state(1, dtype=np.uint32)[0])


def make_splits(ids: list[str], val: float, test: float, seed: int) -> dict[str, list[str]]:
    """Fixed by the ids, the recipe's shares and the seed: ``round(share * N)`` each for val/test."""
    n = len(ids)
    n_val, n_test = int(round(val * n)), int(round(test * n))
    n_test = min(n_test, n - n_val)
    order = np.random.default_rng(np.random.SeedSequence([int(seed), 0x53504C54])).permutation(n)
    picked = [ids[i] for i in order]
    return {
        "train": sorted(picked[n_val + n_test :]),
        "val": sorted(picked[:n_val]),
        "test": sorted(picked[n_val : n_val + n_test]),
    }


@dataclass
class BuildResult:
    path: str
    fingerprint: str
    built: list[str]
    kept: list[str]
    frames: int
    seconds: float
    stage_seconds: dict


def _complete(root: zarr.Group, seq: str) -> bool:
    """Complete and labelled (a build labels every sequence before marking it complete)."""
    parent = root[SEQUENCES]
    try:
        return (seq in parent and bool(parent[seq].attrs.get("complete", False))
                and parent[seq]["labels"].attrs.get("status") in (LABELS_GENERATED, LABELS_UNAVAILABLE))
    except Exception:  # noqa: BLE001 - a half-written group may not even parse: rebuild it
        return False


def build_store(
    recipe: Recipe | str | Path,
    out: str | Path,
    sequences: int | None = None,
    seed: int = 0,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
) -> BuildResult:
    """Build (or resume) the data set of ``recipe`` at ``out`` (a path or an fsspec URL).

    Args:
        recipe: a :class:`Recipe` or the path of a recipe file.
        out: the store's path or URL.
        sequences: how many sequences (default: the recipe's).
        seed: the data set seed; sequence i is simulated with :func:`sequence_seed`.
        workers: local worker processes (default: one per CPU); 1 builds in this process.
        scheduler: address of a running ``dask.distributed`` scheduler (overrides ``workers``).
        progress: show a progress bar.
        overwrite: replace whatever ``out`` holds (a local path); without it, an existing store
            of the same definition is resumed and anything else is refused.

    A build that fails before finishing any sequence of a store it created removes that store;
    one that fails later keeps the finished sequences (run it again to resume).
    """
    recipe = recipe if isinstance(recipe, Recipe) else load_recipe(recipe)
    out = str(out)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise StoreError(f"--seed must be a non-negative integer, got {seed!r}")
    n = recipe.sequences if sequences is None else int(sequences)
    if n < 1:
        raise StoreError(f"--sequences must be at least 1, got {n}")
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise StoreError(f"--workers must be at least 1, got {workers}")
    ids = [sequence_id(i) for i in range(n)]
    seeds = {seq: sequence_seed(seed, i) for i, seq in enumerate(ids)}
    grid = preset(recipe.grid)
    header = store_header(recipe.to_dict(), grid, recipe.dt, seed, ids, make_splits(ids, recipe.splits.val, recipe.splits.test, seed),
                          params_for_preset(recipe.grid).to_dict(), sensor_model_attrs())
    local = "://" not in out
    if overwrite and not local:
        raise StoreError(f"--overwrite replaces local folders only; remove {out!r} with your storage's tools first")
    client = _connect(scheduler) if scheduler else None  # before touching --out: a typo changes nothing
    try:
        if overwrite and (Path(out).exists() or Path(out).is_symlink()):
            shutil.rmtree(out) if Path(out).is_dir() and not Path(out).is_symlink() else Path(out).unlink()
        fresh = root_attrs(out) is None
        try:
            return _build(recipe, out, ids, seeds, header, workers, client, progress)
        except BaseException:
            if fresh and local and Path(out).is_dir() and root_attrs(out) is not None and not any(
                    _complete(zarr.open_group(out, mode="r"), seq) for seq in ids):
                shutil.rmtree(out, ignore_errors=True)  # nothing finished: leave nothing behind
            raise
    finally:
        if client is not None:
            client.close()


def _build(recipe, out, ids, seeds, header, workers, client, progress) -> BuildResult:
    n = len(ids)
    root = prepare_store(out, header)
    todo = [seq for seq in ids if not _complete(root, seq)]
    kept = [seq for seq in ids if seq not in todo]
    recipe_dict = recipe.to_dict()
    started = time.perf_counter()
    stage: dict[str, float] = {}
    frames_done = 0
    columns = (TextColumn("[bold]build[/] {task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, disable=not progress) as bar:
        task = bar.add_task("sequences", total=n, completed=len(kept), rate="")

        def done(result: SequenceResult) -> None:
            nonlocal frames_done
            frames_done += result.frames
            for k, v in result.seconds.items():
                stage[k] = stage.get(k, 0.0) + v
            rate = frames_done / max(time.perf_counter() - started, 1e-9)
            bar.update(task, advance=1, rate=f"{rate:.1f} frames/s")

        if todo and client is None and workers == 1:
            for seq in todo:
                done(build_sequence(out, seq, recipe_dict, seeds[seq]))
        elif todo:
            _run_on_dask(out, todo, recipe_dict, seeds, workers, client, done)
    fingerprint = finalize_store(zarr.open_group(out, mode="r+"), ids)
    return BuildResult(out, fingerprint, todo, kept, frames_done, time.perf_counter() - started, stage)


def _connect(scheduler: str):
    from dask.distributed import Client

    try:
        return Client(scheduler, timeout="10s")
    except (OSError, ValueError, TypeError) as err:
        raise StoreError(f"cannot reach the Dask scheduler at {scheduler!r}: {err}") from None


#: glibc's malloc thresholds for the local workers (bytes). Dask starts its workers with
#: ``MALLOC_TRIM_THRESHOLD_=65536`` (to hand freed memory back to the OS), and setting any threshold
#: turns off glibc's adaptive mmap threshold: every array over 128 KiB (a DOGMa channel of the small
#: grid, a particle array) is then mapped and unmapped anew each frame, one page fault per 4 KiB
#: (about 5·10⁵ faults and 2 s of system time per small sequence). These are the values glibc's
#: adaptive rule stops at (mmap at 32 MiB, trim at twice that); a worker's peak memory barely moves.
#: A variable already set in the environment wins (Dask's rule), and a cluster named by
#: ``scheduler`` runs with whatever its workers were started with.
WORKER_MALLOC = {"MALLOC_MMAP_THRESHOLD_": 32 * 2**20, "MALLOC_TRIM_THRESHOLD_": 64 * 2**20}


def worker_environ() -> dict:
    """The environment the local cluster's worker processes start with: Dask's, then :data:`WORKER_MALLOC`."""
    import dask
    import distributed  # noqa: F401 - registers Dask's defaults for the nanny

    return {**dask.config.get("distributed.nanny.pre-spawn-environ", default={}), **WORKER_MALLOC}


def local_cluster(workers: int):
    """A loopback Dask cluster of ``workers`` one-thread worker processes started with :func:`worker_environ`."""
    import dask
    from dask.distributed import LocalCluster

    with dask.config.set({"distributed.nanny.pre-spawn-environ": worker_environ()}):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address=":0", silence_logs=logging.ERROR)


def _run_on_dask(out, todo, recipe_dict, seeds, workers, client, done) -> None:
    """Run the tasks on ``client`` (kept open), or on a local cluster made and closed here."""
    from dask.distributed import Client, as_completed

    cluster = None
    own_client = client is None
    if client is not None:
        threads = None
    else:
        cluster = local_cluster(workers)
        client = Client(cluster)
        threads = max(1, (os.cpu_count() or 1) // workers)
    try:
        futures = {client.submit(build_sequence, out, seq, recipe_dict, seeds[seq], threads, key=f"build-{seq}", pure=False): seq
                   for seq in todo}
        for future in as_completed(futures):
            try:
                done(future.result())
            except Exception as err:  # noqa: BLE001 - report which sequence failed, keep the others
                for f in futures:
                    f.cancel()
                raise StoreError(f"building sequence {futures[future]} failed: {type(err).__name__}: {err}") from None
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
