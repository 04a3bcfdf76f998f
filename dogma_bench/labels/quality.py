"""Label quality against the simulator's truth (which the paper could not measure)."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

__all__ = ["cell_scores"]


def cell_scores(labels: np.ndarray, truth_cells: np.ndarray, tolerance_cells: int = 1) -> dict:
    """Dynamic-cell precision, recall and F1 over the cells labelled occupied (static or dynamic).

    ``labels`` uint8 ``[T, rows, cols]`` (0/1/2), ``truth_cells`` bool of the same shape (a road
    user's box covers the cell centre). A truth cell the labels call free/unknown is not counted:
    no rule can see into cells the DOGMa does not show occupied. A dynamic label within
    ``tolerance_cells`` of a truth cell counts as right: the laser hits a road user's outline, and
    the cell holding that hit may have its centre just outside the box.
    """
    labels = np.asarray(labels)
    truth = np.asarray(truth_cells, dtype=bool)
    if labels.shape != truth.shape or labels.ndim != 3:
        raise ValueError(f"labels {labels.shape} and truth_cells {truth.shape} must both be [T, rows, cols]")
    near = truth
    if tolerance_cells > 0:
        size = 2 * tolerance_cells + 1
        near = ndimage.binary_dilation(truth, structure=np.ones((1, size, size), bool))
    occupied = labels > 0
    dyn = labels == 2
    tp = int((dyn & near).sum())
    fp = int((dyn & ~near).sum())
    fn = int((occupied & ~dyn & truth).sum())  # recall over the exact truth cells
    precision = tp / (tp + fp) if tp + fp else 0.0
    recall = tp / (tp + fn) if tp + fn else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall else 0.0
    return {"precision": precision, "recall": recall, "f1": f1, "tp": tp, "fp": fp, "fn": fn,
            "occupied_cells": int(occupied.sum())}
