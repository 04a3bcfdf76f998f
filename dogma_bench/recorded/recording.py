"""A recorded drive (sweeps, poses, truth, where truth was annotated) written as a store.

Every importer (KITTI raw and tracking layouts, nuScenes) reads its layout into
:class:`Recording` objects; :func:`write_recordings` runs them through the same sensor model
and DOGMa filter as the simulator's scans, labels them with the same call a build uses (so a
moving ego is labelled as soon as the label generation handles one; until then its labels
status says ``unavailable (moving ego)``), and writes one sequence group per recording.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np
import pandas as pd
import zarr

from dogma_bench.dogma import SensorModel, params_for_preset
from dogma_bench.dogma.sequence import iter_states
from dogma_bench.grid import GridSpec, preset
from dogma_bench.recorded.scan import ScanConfig, points_to_scan
from dogma_bench.pipeline.build import make_splits
from dogma_bench.pipeline.sequence import sensor_model_attrs, write_labelled_sequence
from dogma_bench.store.fingerprint import finalize_store
from dogma_bench.store.format import TRUTH_BOX_COLUMNS, StoreError, check_sequence_id
from dogma_bench.store.write import FrameArray, prepare_store, store_header

__all__ = ["Recording", "ImportResult", "write_recordings", "empty_truth", "sequence_name"]


def empty_truth() -> pd.DataFrame:
    """A truth table without rows (the project's columns)."""
    return pd.DataFrame({c: [] for c in TRUTH_BOX_COLUMNS})


def sequence_name(*parts: str) -> str:
    """A store sequence id from layout names (odd characters become ``-``)."""
    import re

    name = re.sub(r"[^A-Za-z0-9_.-]", "-", "-".join(parts)).replace("..", "-").strip("-.")
    return check_sequence_id(name[:128] or "recording")


@dataclass
class Recording:
    """One recorded drive, ready to be written.

    Attributes:
        name: the sequence id in the store.
        sweeps: per frame, a callable giving that sweep's points ``[N, >=3]`` in the level
            sensor frame (x forward, y left, z up, metres); read lazily, one at a time.
        ego_poses: ``[T, 3]`` world poses ``(x, y, yaw)`` of the scanner (the grid centre), m and rad.
        dt: seconds between frames.
        truth: truth boxes in the grid frame (the project's truth columns); empty where the
            layout has none.
        care: optional callable ``(frame, grid) -> bool [rows, cols]``: where truth was
            annotated (e.g. the camera's field of view less its don't-care regions). None: the
            layout has no such limit (written as no ``truth/care`` array).
        attrs: extra sequence attributes (layout, source files, field of view, ...): JSON.
    """

    name: str
    sweeps: list[Callable[[], np.ndarray]]
    ego_poses: np.ndarray
    dt: float
    truth: pd.DataFrame = field(default_factory=empty_truth)
    care: Callable[[int, GridSpec], np.ndarray] | None = None
    attrs: dict = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return len(self.sweeps)


@dataclass
class ImportResult:
    """What an import wrote."""

    path: str
    fingerprint: str
    sequences: list[str]
    frames: int
    seconds: float

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def write_recordings(recordings: list[Recording], out: str, grid: str, config: ScanConfig, source: str, layout: str,
                     seed: int = 0, extra_recipe: dict | None = None) -> ImportResult:
    """Run the DOGMa over every recording and write them as one store; returns what was written.

    All recordings share one grid preset, scan settings and ``dt`` (a store has one ``dt``).
    Every sequence goes to the test split (recorded drives are for scoring, not training).
    """
    if not recordings:
        raise StoreError("nothing to import: no recordings found")
    ids = [r.name for r in recordings]
    if len(set(ids)) != len(ids):
        raise StoreError(f"two recordings would get the same sequence id: {', '.join(ids)}")
    dts = {round(float(r.dt), 4) for r in recordings}
    if len(dts) > 1:
        raise StoreError(f"recordings with different frame intervals {sorted(dts)} s cannot share a store; import them separately")
    dt = float(recordings[0].dt)
    g = preset(grid)
    params = params_for_preset(grid)
    recipe = {"name": ids[0] if len(ids) == 1 else f"{layout}-{len(ids)}", "source": source, "layout": layout, "grid": grid,
              "frames": {r.name: r.frames for r in recordings}, "dt": dt, "scan": asdict(config), **(extra_recipe or {})}
    header = store_header(recipe, g, dt, seed, ids, make_splits(ids, 0.0, 1.0, seed), params.to_dict(),
                          sensor_model_attrs(), source=source)
    prepare_store(out, header)
    root = zarr.open_group(out, mode="r+")
    started = time.perf_counter()
    frames = 0
    for rec in recordings:
        _write_one(root, rec, g, config, params, dt, seed)
        frames += rec.frames
    seconds = time.perf_counter() - started
    fingerprint = finalize_store(root, ids)
    return ImportResult(out, fingerprint, ids, frames, seconds)


def _write_one(root: zarr.Group, rec: Recording, g: GridSpec, config: ScanConfig, params, dt: float, seed: int) -> None:
    poses = np.asarray(rec.ego_poses, dtype=np.float64)
    if poses.shape != (rec.frames, 3) or not np.isfinite(poses).all():
        raise StoreError(f"{rec.name}: ego poses must be finite [frames, 3] = [{rec.frames}, 3], got {poses.shape}")
    scans = ([points_to_scan(sweep(), config, poses[t])] for t, sweep in enumerate(rec.sweeps))
    states = iter_states(scans, poses, dt, g, params, SensorModel(), seed)
    write_labelled_sequence(root, rec.name, rec, g, states, seed=seed, extra=lambda group: _write_annotations(group, rec, g))


def _write_annotations(group: zarr.Group, rec: Recording, g: GridSpec) -> None:
    """The recording's annotated region (``truth/care``, where it has one) and its attributes."""
    if rec.care is not None:
        care = FrameArray(group, "truth/care", (rec.frames, g.rows, g.cols), "uint8", ["frame", "row", "col"],
                          {"meaning": "1 where truth was annotated (scored); 0 outside the annotated field of view or in an ignore region"})
        for t in range(rec.frames):
            care.write(t, np.asarray(rec.care(t, g), dtype=np.uint8))
        care.entry()
    group.attrs.update({"recorded": rec.attrs})
