"""Scoring metrics (docs/scoring.md): rotated IoU, matching, AP, segmentation AUC, box errors.

Boxes are rows ``(x, y, width, length, yaw)`` (metres, radians CCW from east, ``length`` along
the heading); tables are pandas DataFrames with ``sequence``, ``frame``, the box columns and,
for predictions, ``score`` in [0, 1]. Every public function checks its inputs at the entry and
raises ``ValueError`` naming the problem.

- :func:`rotated_iou` — exact IoU matrix of two box arrays (``iou``)
- :func:`match` — greedy per-frame matching in descending score (``matching``)
- :func:`precision_recall_curve`, :func:`average_precision` — VOC "all points" AP (``ap``)
- :func:`segmentation_auc`, :func:`roc_curve`, :class:`StreamingAUC` — dynamic vs static cells (``auc``)
- :func:`box_rmse`, :func:`operating_point` — box errors at the best-F1 threshold (``box_errors``)
"""

from .ap import average_precision, precision_recall_curve
from .auc import StreamingAUC, roc_curve, segmentation_auc
from .box_errors import box_rmse, operating_point, orientation_error
from .iou import rotated_iou
from .matching import match

__all__ = [
    "rotated_iou",
    "match",
    "precision_recall_curve",
    "average_precision",
    "segmentation_auc",
    "roc_curve",
    "StreamingAUC",
    "box_rmse",
    "operating_point",
    "orientation_error",
]
