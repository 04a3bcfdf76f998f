"""The reference predictor: what the DOGMa's own velocities give, without any learning.

The alternative the paper argues against: a cell is dynamic when its filtered speed is high,
and objects are the connected regions of fast occupied cells. Per frame:

- dynamic score of a cell: ``sigmoid((speed - 1 m/s) / 0.25 m/s)`` where the cell is occupied
  (``m_occ > 0.5``), else its value times ``m_occ``;
- boxes: 8-connected components of cells with ``m_occ > 0.6`` and speed > 1 m/s, at least two
  cells; heading from the component's mean velocity, length and width from the spread of its
  cell centres along and across it (plus one cell); score = mean dynamic score of its cells
  times ``1 - exp(-cells / 4)``.

It is the floor any learned model must clear, and the naive alternative the label quality is
measured beside. It sits below the labels and the scoring: it reads DOGMa states and knows no
other stage (a prediction set of it: :func:`dogma_bench.evaluate.reference.naive_prediction_set`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import ndimage

from dogma_bench import detmath
from dogma_bench.grid import GridSpec

__all__ = ["naive_frame", "naive_predict", "naive_sha256"]

_EIGHT = np.ones((3, 3), dtype=bool)


def naive_frame(state: np.ndarray, grid: GridSpec, speed_threshold: float = 1.0, occupied: float = 0.6):
    """Dynamic scores ``[rows, cols]`` and boxes (list of ``(x, y, width, length, yaw, score)``) of one frame."""
    # float64 and detmath: NumPy's float32 exp and hypot take CPU-specific code paths (their last
    # bits differ between CPUs), these are exact IEEE operations and one implementation of exp
    m_occ = state[0]
    vx, vy = state[2].astype(np.float64), state[3].astype(np.float64)
    speed = np.sqrt(vx * vx + vy * vy)
    dyn = 1.0 / (1.0 + detmath.exp(-(speed - speed_threshold) / 0.25))
    score = np.where(m_occ > 0.5, dyn, dyn * m_occ).astype(np.float32)
    fast = (m_occ > occupied) & (speed > speed_threshold)
    labels, n = ndimage.label(fast, structure=_EIGHT)
    boxes = []
    if n:
        xs, ys = grid.cell_centers()
        for k, sl in enumerate(ndimage.find_objects(labels), start=1):
            cells = labels[sl] == k
            count = int(cells.sum())
            if count < 2:
                continue
            px, py = xs[sl][cells], ys[sl][cells]
            mean_vx, mean_vy = float(vx[sl][cells].mean()), float(vy[sl][cells].mean())
            yaw = float(detmath.arctan2(mean_vy, mean_vx))
            s, c = detmath.sincos(yaw)
            cx, cy = px.mean(), py.mean()
            along = (px - cx) * c + (py - cy) * s
            across = -(px - cx) * s + (py - cy) * c
            length = float(along.max() - along.min() + grid.resolution)
            width = float(across.max() - across.min() + grid.resolution)
            centre_along = 0.5 * (along.max() + along.min())
            centre_across = 0.5 * (across.max() + across.min())
            x = cx + centre_along * c - centre_across * s
            y = cy + centre_along * s + centre_across * c
            conf = float(score[sl][cells].mean() * (1.0 - detmath.exp(-count / 4.0)))
            boxes.append((float(x), float(y), width, length, yaw, min(max(conf, 0.0), 1.0)))
    return score, boxes


def naive_predict(store, split: str, progress=None) -> tuple[pd.DataFrame, dict[str, np.ndarray]]:
    """Run the reference predictor over a split of a :class:`dogma_bench.store.Store`:
    ``(boxes DataFrame, {sequence: dynamic scores})``."""
    rows, dynamic = [], {}
    grid = store.grid
    for seq in store.split(split):
        states = store.dogma(seq)
        scores = np.empty((states.shape[0], grid.rows, grid.cols), np.float32)
        for t, state in enumerate(states):
            scores[t], boxes = naive_frame(state, grid)
            rows += [(seq, t, *b) for b in boxes]
        dynamic[seq] = scores
        if progress:
            progress(seq)
    boxes = pd.DataFrame(rows, columns=["sequence", "frame", "x", "y", "width", "length", "yaw", "score"])
    return boxes.astype({"frame": "int32"}), dynamic


def naive_sha256() -> str:
    """The predictor's "checkpoint": the sha256 of this module's source."""
    import hashlib
    from pathlib import Path

    return hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
