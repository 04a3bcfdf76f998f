"""Decoding tuned on the val split: one forward pass, every candidate ``DecodeParams`` decoded from it.

The network runs once over the first ``frames`` frames of each sequence of the split (online,
the state carried, as prediction runs it); each candidate decodes the same outputs, and the
harness's scoring ranks them by AP at IoU 0.5 against the reference (the truth on simulated
stores, else the labels). The test split is never used for this.
"""

from __future__ import annotations

import itertools
from dataclasses import replace

import pandas as pd

from dogma_bench.anchors import Anchors
from dogma_bench.evaluate.run import reference_tables, resolve_against
from dogma_bench.evaluate.scoring import score_detections
from dogma_bench.models.interface import GridModel, ModelError
from dogma_bench.models.predict import BOX_DTYPES, online_frames
from dogma_bench.store.read import Store
from dogma_bench.targets import DecodeParams, decode

__all__ = ["candidate_params", "tune_decode"]


def candidate_params(base: DecodeParams, score_thresholds=(0.01, 0.03, 0.1, 0.3), nms_ious=(0.05, 0.1, 0.2, 0.3),
                     votes=(True, False)) -> list[DecodeParams]:
    """Every combination of the given values over ``base``."""
    return [replace(base, score_threshold=s, nms_iou=n, vote=v) for s, n, v in itertools.product(score_thresholds, nms_ious, votes)]


def tune_decode(model: GridModel, config: dict, store: Store, candidates: list[DecodeParams], split: str = "val",
                frames: int = 30, chunk: int = 10) -> pd.DataFrame:
    """AP (IoU 0.5 and 0.3) of each candidate on ``split``: a table, best AP first, with the
    candidate's fields, its index in ``candidates`` (``candidate``) and its operating point
    (``operating_score``: the least score kept at the best F1 at IoU 0.5, NaN without boxes);
    ``frames`` first frames of each sequence."""
    if split == "test":
        raise ModelError("decoding is tuned on the val (or train) split; the test split is for the final table only")
    if split not in store.splits or not store.split(split):
        raise ModelError(f"the data set has no sequences in split {split!r}: tune on --split val")
    if not candidates:
        raise ModelError("give at least one candidate")
    grid = store.grid
    anchors = Anchors.from_dict(config["anchors"])
    rows: list[list] = [[] for _ in candidates]
    model.eval()
    for seq in store.split(split):
        for t, frame, _ in online_frames(model, config, store, seq, chunk, frames):
            for i, params in enumerate(candidates):
                rows[i] += [(seq, t, *b) for b in decode(frame, grid, anchors, params).tolist()]
    against = resolve_against(store, split, "auto")
    reference = reference_tables(store, split, against)
    reference = reference[reference["frame"] < frames]
    columns = ["sequence", "frame", "x", "y", "width", "length", "yaw", "score"]
    table = []
    for i, (params, boxes) in enumerate(zip(candidates, rows)):
        pred = pd.DataFrame(boxes, columns=columns).astype(BOX_DTYPES)
        # the whole split as one bootstrap unit: no intervals, which ranking candidates does not need
        scores = score_detections(pred, reference, grid_half_extent=grid.width / 2, sequences=[split])
        table.append({"candidate": i, **params.to_dict(), "ap": scores["ap"], "ap_iou_0.3": scores["ap_iou_0.3"],
                      "operating_score": scores["operating_score"],
                      "boxes_per_frame": len(pred) / max(1, frames * len(store.split(split))), "against": against})
    return pd.DataFrame(table).sort_values("ap", ascending=False, kind="stable").reset_index(drop=True)
