"""``python -m benchmarks.memory_over_time --data STORE PRED.zarr [PRED.zarr ...] [--split test]``: AP by
the time a model has run into its sequences.

A model with memory should score at least as well late in a sequence as early on (its state has
seen more of the scene); one without holds steady. For each prediction set, AP at the protocol's
headline IoU against the store's truth (hardly visible truth ignored, as in ``evaluate``), over
frame windows of every sequence: ``0-9, 10-29, 30-59, 60-99`` (frames counted from the sequence's
first), each with its bootstrap interval over the split's sequences, and the paired difference
``60-99`` minus ``10-29`` (the same resamples: a sequence drawn counts in both windows) with its
interval. Issue 27's target: the later window not below the earlier one.
"""

from __future__ import annotations

import json

import numpy as np

from benchmarks._util import prediction_sets_args, set_label
from dogma_bench.evaluate.predictions import read_predictions
from dogma_bench.evaluate.run import reference_tables
from dogma_bench.evaluate.intervals import Resamples
from dogma_bench.evaluate.scoring import score_detections
from dogma_bench.store import open_store

WINDOWS = ((0, 10), (10, 30), (30, 60), (60, 100))
EARLY, LATE = (10, 30), (60, 100)


def _name(window: tuple[int, int]) -> str:
    return f"{window[0]}-{window[1] - 1}"


def _window(table, lo: int, hi: int):
    frames = table["frame"].to_numpy()
    return table[(frames >= lo) & (frames < hi)].reset_index(drop=True)


def ap_over_time(data: str, predictions: list[str], split: str = "test") -> dict:
    """``{set label (``set_label``): {"lo-hi": {ap, ap_interval, truth_boxes}, "late_minus_early": {...}}}``."""
    store = open_store(data)
    sequences = store.split(split)
    truth = reference_tables(store, split, "truth")
    half = store.grid.width / 2
    resamples = Resamples(sequences)
    out = {}
    for path in predictions:
        pred = read_predictions(path)
        rows, replicates = {}, {}
        for lo, hi in WINDOWS:
            scores = score_detections(_window(pred.boxes, lo, hi), _window(truth, lo, hi), grid_half_extent=half,
                                      sequences=sequences)
            rows[_name((lo, hi))] = {"ap": scores["ap"], "ap_interval": scores.get("ap_interval"), "truth_boxes": scores["truth_boxes"]}
            replicates[(lo, hi)] = np.asarray(scores.get("bootstrap", {}).get("ap_replicates", []), dtype=np.float64)
        late, early = replicates[LATE], replicates[EARLY]
        rows["late_minus_early"] = {
            "windows": [_name(LATE), _name(EARLY)],
            "difference": rows[_name(LATE)]["ap"] - rows[_name(EARLY)]["ap"],
            "interval": resamples.interval(late - early) if late.size and late.size == early.size else None,
        }
        out[set_label(path, pred.meta)] = rows
    return out


def main(argv: list[str] | None = None) -> None:
    args = prediction_sets_args(__doc__.split("\n\n")[0], argv)
    result = ap_over_time(args.data, args.predictions, args.split)
    print(json.dumps(result, indent=1))
    keys = [_name(w) for w in WINDOWS]
    print("| prediction set (model) | " + " | ".join(f"AP frames {k}" for k in keys) + " | 60-99 minus 10-29 |")
    print("|---|" + "---:|" * (len(keys) + 1))
    for model, rows in result.items():
        diff = rows["late_minus_early"]
        ci = diff["interval"]
        print(f"| {model} | " + " | ".join(f"{rows[k]['ap']:.3f}" for k in keys)
              + f" | {diff['difference']:+.3f}" + (f" [{ci[0]:+.3f}, {ci[1]:+.3f}]" if ci else "") + " |")


if __name__ == "__main__":
    main()
