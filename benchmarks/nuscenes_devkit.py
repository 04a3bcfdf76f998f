"""The nuScenes devkit's own detection scores on our box tables: the reference for distance AP.

Each (sequence, frame) becomes a devkit sample; every box a ``DetectionBox`` of class
``barrier`` (the class the devkit scores with orientation modulo pi, as our headings are),
centre ``(x, y, 0)``, size ``(width, length, 1)`` (the devkit's order w, l, h; equal heights
cancel in its scale IoU), heading as a quaternion about the vertical axis, no velocity or
attribute. Then the devkit's ``accumulate`` per distance (centre distance), ``calc_ap`` with
min recall and min precision 0.1, ``calc_tp`` for the translation, scale and orientation
errors at 2 m.

The devkit is installed by ``setup.sh`` with ``--no-deps`` (its metadata pins numpy < 2).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

CLASS = "barrier"


def available() -> bool:
    try:
        import nuscenes.eval.detection.algo  # noqa: F401
    except ImportError:
        return False
    return True


def eval_boxes(table: pd.DataFrame, scored: bool):
    """A devkit ``EvalBoxes`` of the table's rows (``score`` used where ``scored``)."""
    from nuscenes.eval.common.data_classes import EvalBoxes
    from nuscenes.eval.detection.data_classes import DetectionBox
    from pyquaternion import Quaternion

    boxes = EvalBoxes()
    per_sample: dict[str, list] = {}
    rows = zip(table["sequence"].astype(str), table["frame"], table["x"], table["y"], table["width"],
               table["length"], table["yaw"], table["score"] if scored else np.full(len(table), -1.0))
    for seq, frame, x, y, w, l, yaw, score in rows:
        token = f"{seq}/{int(frame)}"
        per_sample.setdefault(token, []).append(DetectionBox(
            sample_token=token, translation=(float(x), float(y), 0.0), size=(float(w), float(l), 1.0),
            rotation=tuple(Quaternion(axis=(0.0, 0.0, 1.0), angle=float(yaw)).elements), velocity=(0.0, 0.0),
            detection_name=CLASS, detection_score=float(score), attribute_name=""))
    for token, items in per_sample.items():
        boxes.add_boxes(token, items)
    return boxes


def devkit_scores(pred_boxes, truth_boxes, distances=(0.5, 1.0, 2.0, 4.0), tp_distance: float = 2.0) -> dict:
    """AP per distance and ATE/ASE/AOE, computed by the devkit on ``EvalBoxes`` (see :func:`eval_boxes`)."""
    from nuscenes.eval.common.utils import center_distance
    from nuscenes.eval.detection.algo import accumulate, calc_ap, calc_tp

    aps, tp = {}, None
    for d in distances:
        md = accumulate(truth_boxes, pred_boxes, CLASS, center_distance, d)
        aps[f"{d:g}"] = float(calc_ap(md, 0.1, 0.1))
        if d == tp_distance:
            tp = {"ate": float(calc_tp(md, 0.1, "trans_err")), "ase": float(calc_tp(md, 0.1, "scale_err")),
                  "aoe": float(calc_tp(md, 0.1, "orient_err"))}
    return {"ap": aps, **(tp or {})}
