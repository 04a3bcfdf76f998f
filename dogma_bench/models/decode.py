"""From network outputs to the harness's prediction format: boxes with scores, dynamic probabilities."""

from __future__ import annotations

import numpy as np

from dogma_bench.anchors import Anchors
from dogma_bench.grid import GridSpec
from dogma_bench.targets import DecodeParams, decode

__all__ = ["DecodeParams", "decode_frame", "dynamic_probability"]


def dynamic_probability(frame: dict[str, np.ndarray]) -> np.ndarray:
    """Per-cell score of *dynamic* ``[rows, cols]``: ``1 − static``, the paper's segmentation.

    The ``static`` head is the probability that a cell is static occupied structure, so among
    occupied cells (those the segmentation AUC ranks, docs/scoring.md) ``1 − static`` ranks
    moving objects first. (Until the balanced loss the shipped models' static head did not learn
    under the paper's weights, and the best predicted IoU stood in for it.)
    """
    return np.clip(1.0 - np.asarray(frame["static"], dtype=np.float32), 0.0, 1.0)


def decode_frame(frame: dict[str, np.ndarray], grid: GridSpec, anchors: Anchors, params: DecodeParams | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """One frame's outputs (``ModelOutput.frame``) -> boxes ``[M, 6]`` ``(x, y, width, length,
    yaw, score)`` after rotated NMS, and dynamic probabilities ``[rows, cols]``."""
    boxes = decode(frame, grid, anchors, params)
    return boxes, dynamic_probability(frame)
