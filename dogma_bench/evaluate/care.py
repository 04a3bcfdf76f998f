"""Scoring only where truth was annotated: recorded drives' ``truth/care`` masks.

Human labels exist only where the labellers looked: KITTI's tracking boxes inside image 2's
field of view, minus its don't-care regions and the types that are not the benchmark's classes
(docs/recorded.md). A store records that per frame and cell as ``truth/care``. Scoring against
the truth then ignores every truth box *and every prediction* whose centre lies in a cell
without care, and leaves those cells out of the segmentation AUC: a model is neither rewarded
nor punished for what nobody labelled. Stores without ``truth/care`` (the simulator's) are
scored everywhere, as before.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from dogma_bench.store.read import Store

__all__ = ["has_care", "where_annotated"]


def has_care(store: Store, sequences: list[str]) -> bool:
    """Whether any of ``sequences`` carries a ``truth/care`` mask."""
    return any(store.truth_care(s, slice(0, 0)) is not None for s in sequences)


def where_annotated(boxes: pd.DataFrame, store: Store, sequences: list[str]) -> pd.DataFrame:
    """The rows of ``boxes`` (``sequence, frame, x, y, ...``) whose centre lies where truth was
    annotated; rows of sequences without a care mask, and centres outside the grid, are kept."""
    if len(boxes) == 0:
        return boxes
    keep = np.ones(len(boxes), dtype=bool)
    grid = store.grid
    seq_col = boxes["sequence"].astype(str).to_numpy()
    for seq in sequences:
        rows = np.flatnonzero(seq_col == seq)
        if rows.size == 0:
            continue
        care = store.truth_care(seq)
        if care is None:
            continue
        sub = boxes.iloc[rows]
        frame = sub["frame"].to_numpy(np.int64)
        r, c = grid.cell_of(sub["x"].to_numpy(np.float64), sub["y"].to_numpy(np.float64))
        r, c = np.asarray(r, np.int64), np.asarray(c, np.int64)
        inside = (r >= 0) & (r < grid.rows) & (c >= 0) & (c < grid.cols) & (frame >= 0) & (frame < care.shape[0])
        ok = np.ones(rows.size, dtype=bool)
        ok[inside] = care[frame[inside], r[inside], c[inside]]
        keep[rows] = ok
    return boxes[keep].reset_index(drop=True)
