"""``python -m benchmarks.occluded_recall --data STORE PRED.zarr [PRED.zarr ...] [--split test]``: what
holds occluded recall down.

Occluded recall (``evaluate``) is the share of the hidden truth boxes (visibility below
``MIN_VISIBILITY``, centre inside the grid) that a prediction at the set's operating score matches
at IoU 0.5. Here those boxes are grouped by how long ago their object was last seen (visibility at
or above ``MIN_VISIBILITY``, anywhere): ``never`` (hidden since it entered the sequence: no memory
can hold what it never saw), then ``1-2``, ``3-5``, ``6-10``, ``11-20`` and ``>20`` frames. For each
group and prediction set: the number of boxes, the recall at the operating point (as ``evaluate``
counts it), and, whatever the score, the share that some predicted box overlaps at IoU >= 0.5 and
at IoU >= 0.3. A memory that keeps hidden objects but doubts them shows as overlap without recall
(boxes below the operating score); one that loses them, as no overlap at all.
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd

from benchmarks._util import prediction_sets_args, set_label
from dogma_bench.conventions import MIN_VISIBILITY
from dogma_bench.evaluate.predictions import read_predictions
from dogma_bench.evaluate.run import reference_tables
from dogma_bench.evaluate.scoring import score_detections
from dogma_bench.metrics import match
from dogma_bench.metrics.iou import rotated_iou
from dogma_bench.protocol import PROTOCOL
from dogma_bench.store import open_store

#: frames since last seen: ``(name, lowest, highest)``, inclusive
GROUPS = (("1-2", 1, 2), ("3-5", 3, 5), ("6-10", 6, 10), ("11-20", 11, 20), (">20", 21, 10**9))
_BOX = ["x", "y", "width", "length", "yaw"]


def frames_since_seen(truth: pd.DataFrame) -> np.ndarray:
    """Per truth row: frames since its track was last seen (visibility >= ``MIN_VISIBILITY``) in
    its sequence, 0 where it is seen now, NaN where it has not been seen yet."""
    out = np.full(len(truth), np.nan)
    frames, visible = truth["frame"].to_numpy(), (truth["visibility"] >= MIN_VISIBILITY).to_numpy()
    for positions in truth.groupby(["sequence", "track_id"], sort=False).indices.values():
        last = np.nan
        for i in positions[np.argsort(frames[positions], kind="stable")]:
            if visible[i]:
                last = frames[i]
            out[i] = frames[i] - last
    return out


def best_overlaps(pred: pd.DataFrame, truth: pd.DataFrame) -> np.ndarray:
    """Per truth row: the best rotated IoU of any prediction in its frame (0 where none)."""
    best_iou = np.zeros(len(truth))
    by_frame = {key: rows for key, rows in pred.groupby(["sequence", "frame"], sort=False)}
    for key, rows in truth.groupby(["sequence", "frame"], sort=False):
        if key not in by_frame:
            continue
        iou = rotated_iou(rows[_BOX].to_numpy(np.float64), by_frame[key][_BOX].to_numpy(np.float64))
        best_iou[truth.index.get_indexer(rows.index)] = iou.max(axis=1)
    return best_iou


def occluded_breakdown(data: str, predictions: list[str], split: str = "test") -> dict:
    """``{"groups": {group: hidden boxes}, "models": {set: {group: {...}}}}`` (see the module doc)."""
    store = open_store(data)
    sequences = store.split(split)
    half = store.grid.width / 2
    truth = reference_tables(store, split, "truth")
    truth = truth[PROTOCOL.inside_grid(truth["x"], truth["y"], half)].reset_index(drop=True)
    since = frames_since_seen(truth)
    hidden = (truth["visibility"] < MIN_VISIBILITY).to_numpy()
    groups = {"never": hidden & np.isnan(since)}
    for name, lo, hi in GROUPS:
        groups[name] = hidden & (since >= lo) & (since <= hi)
    groups["all hidden"] = hidden
    out = {"groups": {k: int(v.sum()) for k, v in groups.items()}, "models": {}}
    for path in predictions:
        pred = read_predictions(path)
        boxes = pred.boxes.reset_index(drop=True)
        threshold = score_detections(boxes, truth, sequences=sequences)["operating_score"]
        above = boxes[boxes["score"].to_numpy(np.float64) >= threshold]
        m = match(above, truth, PROTOCOL.headline_iou)
        found = np.zeros(len(truth), bool)
        found[m.loc[m["matched"], "truth_index"].to_numpy(np.int64)] = True
        best_iou = best_overlaps(boxes, truth)
        rows = {"operating_score": threshold}
        for name, mask in groups.items():
            n = int(mask.sum())
            rows[name] = {
                "boxes": n,
                "recall_at_operating_point": float(found[mask].mean()) if n else None,
                "overlap_0.5_any_score": float((best_iou[mask] >= 0.5).mean()) if n else None,
                "overlap_0.3_any_score": float((best_iou[mask] >= 0.3).mean()) if n else None,
            }
        out["models"][set_label(path, pred.meta)] = rows
    return out


def main(argv: list[str] | None = None) -> None:
    args = prediction_sets_args(__doc__.split("\n\n")[0], argv)
    result = occluded_breakdown(args.data, args.predictions, args.split)
    print(json.dumps(result, indent=1))
    names = list(result["groups"])
    print("\nhidden truth boxes by frames since last seen: " + ", ".join(f"{k} {v}" for k, v in result["groups"].items()))
    print("| prediction set (model; operating score) | " + " | ".join(names) + " |")
    print("|---|" + "---:|" * len(names))
    for model, rows in result["models"].items():
        cells = [f"{rows[k]['recall_at_operating_point']:.3f} / {rows[k]['overlap_0.5_any_score']:.2f} / "
                 f"{rows[k]['overlap_0.3_any_score']:.2f}"
                 if rows[k]["boxes"] else "-" for k in names]
        print(f"| {model[:-1]}; {rows['operating_score']:.2f}) | " + " | ".join(cells) + " |")
    print("cells: recall at the operating point / overlap IoU>=0.5 at any score / overlap IoU>=0.3 at any score")


if __name__ == "__main__":
    main()
