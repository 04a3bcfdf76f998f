"""Validation during training: val AP (the learning curve model cards show, and what ``best.pt``
is chosen on) and the loss of a few val windows.

The val AP is a scoring run: every frame of every val sequence, run online from frame 0 with the
state carried as prediction runs them, predicted and scored with the harness's own scoring, at
IoU 0.5, against the truth (simulated stores) and against the labels (where the split is labelled).
Boxes are decoded down to a score of :data:`VALIDATION_SCORE_THRESHOLD`, so that the curve shows
how well the scores rank boxes, not where a threshold tuned later would cut them (a model whose
scores are still low early in training would otherwise show an AP near zero).
"""

from __future__ import annotations

import numpy as np
import torch

from dogma_bench.evaluate.run import all_labelled, has_truth, reference_tables
from dogma_bench.evaluate.scoring import score_detections
from dogma_bench.models.interface import GridModel
from dogma_bench.models.predict import predict_split
from dogma_bench.store.read import Store
from dogma_bench.targets import DecodeParams

__all__ = ["VALIDATION_SCORE_THRESHOLD", "validation_ap", "validation_losses"]

VALIDATION_SCORE_THRESHOLD = 0.01


def validation_ap(model: GridModel, config: dict, store: Store, frames: int | None = None) -> dict[str, float]:
    """``{"truth": AP, "truth_iou_0.3": AP, "labels": AP}`` of ``model`` on the val sequences (keys
    only where that reference exists); ``frames`` limits each to its first frames (tests).

    ``config`` holds the checkpoint fields prediction needs (``channels``, ``anchors``, ``grid``).
    The model is left in the mode it was in.
    """
    was_training = model.training
    with torch.random.fork_rng():  # prediction draws nothing, but a training run's RNG must not move
        boxes, _, _ = predict_split(model, config, store, "val", frames=frames,
                                    params=DecodeParams(score_threshold=VALIDATION_SCORE_THRESHOLD))
    model.train(was_training)
    sequences = store.split("val")
    half = store.grid.width / 2
    out: dict[str, float] = {}
    kinds = (["truth"] if has_truth(store) else []) + (["labels"] if all_labelled(store, sequences) else [])
    for kind in kinds:
        reference = reference_tables(store, "val", kind)
        if frames is not None:
            reference = reference[reference["frame"] < frames]
        if len(reference) == 0:
            continue
        # one pseudo-sequence: no bootstrap, which a learning curve does not need
        scores = score_detections(boxes, reference, grid_half_extent=half, sequences=["val"])
        out[kind] = round(scores["ap"], 4)
        if kind == "truth":
            out["truth_iou_0.3"] = round(scores["ap_iou_0.3"], 4)
    return out


@torch.no_grad()
def validation_losses(model: GridModel, val, loss_of, count: int) -> dict | None:
    """The mean loss (and its parts) of ``count`` val windows spread evenly over the split (the
    same ones every time), whole grid, eval mode; None without val windows."""
    from dogma_bench.models.interface import run_model
    from dogma_bench.train.data import TARGETS, collate_targets

    if val is None or len(val) == 0 or count == 0:
        return None
    was_training = model.training
    model.eval()
    totals: dict[str, float] = {}
    n = min(count, len(val))
    for i in np.linspace(0, len(val) - 1, n).round().astype(int):
        batch = collate_targets([val[int(i)]])
        out, _ = run_model(model, batch["x"])
        loss, parts = loss_of(out, {k: batch[k] for k in TARGETS})
        for k, v in {"loss": float(loss), **parts}.items():
            totals[k] = totals.get(k, 0.0) + v / n
    model.train(was_training)
    return totals
