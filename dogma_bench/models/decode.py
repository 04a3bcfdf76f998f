"""From network outputs to the harness's prediction format: boxes with scores, dynamic probabilities."""

from __future__ import annotations

import numpy as np

from dogma_bench.anchors import Anchors
from dogma_bench.grid import GridSpec
from dogma_bench.targets import decode

__all__ = ["DecodeParams", "decode_frame", "dynamic_probability"]


class DecodeParams:
    """``score_threshold``: lowest predicted IoU kept as a detection (low, so that the PR curve
    reaches high recall); ``nms_iou``: rotated-IoU above which a lower-scored box is suppressed;
    ``max_candidates``: best cells per frame that enter the NMS; ``vote``: move each kept box's
    centre to the score-weighted centre of the cells it suppressed (box voting)."""

    def __init__(self, score_threshold: float = 0.1, nms_iou: float = 0.1, max_candidates: int = 400, vote: bool = True):
        if not 0.0 <= score_threshold <= 1.0:
            raise ValueError(f"score_threshold must be in [0, 1], got {score_threshold!r}")
        if not 0.0 < nms_iou <= 1.0:
            raise ValueError(f"nms_iou must be in (0, 1], got {nms_iou!r}")
        if max_candidates < 1:
            raise ValueError(f"max_candidates must be at least 1, got {max_candidates!r}")
        self.score_threshold, self.nms_iou, self.max_candidates = float(score_threshold), float(nms_iou), int(max_candidates)
        self.vote = bool(vote)

    def to_dict(self) -> dict:
        return {"score_threshold": self.score_threshold, "nms_iou": self.nms_iou, "max_candidates": self.max_candidates,
                "vote": self.vote}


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
    params = params or DecodeParams()
    boxes = decode(frame, grid, anchors, score_threshold=params.score_threshold, nms_iou=params.nms_iou,
                   max_candidates=params.max_candidates, vote=params.vote)
    return boxes, dynamic_probability(frame)
