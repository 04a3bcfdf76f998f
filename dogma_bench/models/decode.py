"""From network outputs to the harness's prediction format: boxes with scores, dynamic probabilities."""

from __future__ import annotations

import numpy as np

from dogma_bench.anchors import Anchors
from dogma_bench.grid import GridSpec
from dogma_bench.targets import DecodeParams, decode

__all__ = ["DecodeParams", "decode_frame", "dynamic_probability"]


def dynamic_probability(frame: dict[str, np.ndarray]) -> np.ndarray:
    """Per-cell score of *dynamic* ``[rows, cols]``: the object head's best predicted IoU.

    The ``iou`` head is trained to be the IoU of a moving object's box with the anchors at the
    cell, so its maximum is high on moving objects and zero on static structure and free space.
    The ``static`` head would give ``1 − static``, but under the paper's loss weights its term is
    ~0.1 % of the loss at our scale and the shipped baselines barely learned it: on the first 20
    frames of a test sequence ``1 − static`` ranks static above dynamic cells (AUC 0.22 for the
    ConvLSTM, 0.17 for the CNN) where the best IoU gives 0.79 and 0.85. The static head stays in
    the outputs (and the viewer).
    """
    return np.clip(np.asarray(frame["iou"], dtype=np.float32).max(axis=0), 0.0, 1.0)


def decode_frame(frame: dict[str, np.ndarray], grid: GridSpec, anchors: Anchors, params: DecodeParams | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """One frame's outputs (``ModelOutput.frame``) -> boxes ``[M, 6]`` ``(x, y, width, length,
    yaw, score)`` after rotated NMS, and dynamic probabilities ``[rows, cols]``."""
    boxes = decode(frame, grid, anchors, params)
    return boxes, dynamic_probability(frame)
