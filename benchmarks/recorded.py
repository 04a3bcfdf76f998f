"""Import speed of recorded drives: frames/s of ``import-kitti`` on a KITTI raw drive, small and paper grids.

The drive is synthetic (``tests/kitti_layouts.py``: a wall, three boxes and the ground, ~23 000
points per sweep, oxts and timestamps in the raw layout), written to a temporary folder. The
whole import is timed (reading sweeps, 3D to 2D, sensor model, filter, labels, writing) beside the
sensor model and filter alone on the same, already converted, scans: their ratio is what the
recorded path adds to the DOGMa itself. A real HDL-64 sweep has ~120 000 points; the 3D to 2D step
is linear in them (a few milliseconds), so the figure holds for real drives.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from dogma_bench.dogma import SensorModel, params_for_preset
from dogma_bench.dogma.sequence import iter_states
from dogma_bench.grid import preset
from dogma_bench.recorded.kitti import KITTI_SCAN, import_kitti, raw_drive
from dogma_bench.recorded.scan import points_to_scan


def _one(grid: str, frames: int, work: Path) -> dict:
    from tests.kitti_layouts import write_raw_drive

    folder, _ = write_raw_drive(work / grid, frames=frames, dt=0.1)
    rec = raw_drive(folder)
    scans = [[points_to_scan(s(), KITTI_SCAN, rec.ego_poses[t])] for t, s in enumerate(rec.sweeps)]
    g, params = preset(grid), params_for_preset(grid)
    for _ in iter_states(scans[:2], rec.ego_poses[:2], rec.dt, g, params, SensorModel(), 0):  # compile
        pass
    t0 = time.perf_counter()
    for _ in iter_states(scans, rec.ego_poses, rec.dt, g, params, SensorModel(), 0):
        pass
    filter_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = import_kitti(folder, str(work / f"{grid}.zarr"), grid=grid)
    import_s = time.perf_counter() - t0
    points = int(np.mean([len(s()) for s in rec.sweeps[:3]]))
    return {"frames": frames, "points_per_sweep": points, "import_frames_per_s": round(frames / import_s, 2),
            "filter_frames_per_s": round(frames / filter_s, 2), "import_to_filter": round(filter_s / import_s, 2),
            "fingerprint": result.fingerprint}


def run(quick: bool = False) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        out = {"small": _one("small", 10 if quick else 40, work), "paper": _one("paper", 3 if quick else 8, work)}
    for grid, r in out.items():
        print(f"recorded: import-kitti of a raw drive at the {grid} grid: {r['import_frames_per_s']} frames/s "
              f"(sensor model + filter alone: {r['filter_frames_per_s']} frames/s; {r['frames']} frames)")
    return out
