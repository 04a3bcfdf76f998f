"""Tracking and tracking scores beside detection scoring, on a whole test split.

The store named by ``DOGMA_BENCH_STORE`` (default ``/tmp/benchmark-small.zarr``; the benchmark
preset, 10 test sequences × 100 frames) and the naive reference predictor's boxes on its test
split (read from ``DOGMA_BENCH_PREDICTIONS``, default ``/tmp/naive-test.zarr``, or made here when
that is missing). Timed, against the labels (or the truth where the store has no labels) and
against the truth: ``score_detections`` (AP with breakdowns and box errors) and
``tracking_scores`` (the baseline tracker + py-motmetrics CLEAR MOT/IDF1 + TrackEval HOTA +
occlusion survival + size spread); the ratio tracking / detection is printed. One core: the
process is pinned to its first CPU while it measures.
"""

from __future__ import annotations

import os
import time
from pathlib import Path


from benchmarks._util import on_one_core
from dogma_bench.naive import naive_predict
from dogma_bench.evaluate.predictions import read_predictions
from dogma_bench.evaluate.run import reference_tables, resolve_against
from dogma_bench.evaluate.scoring import score_detections
from dogma_bench.store import open_store
from dogma_bench.tracking import track_boxes, tracking_scores


def _best(fn, repeats: int) -> tuple[float, object]:
    times, value = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return min(times), value


def _measure(quick: bool) -> dict:
    store = open_store(os.environ.get("DOGMA_BENCH_STORE", "/tmp/benchmark-small.zarr"))
    pred_path = os.environ.get("DOGMA_BENCH_PREDICTIONS", "/tmp/naive-test.zarr")
    boxes = read_predictions(pred_path).boxes if Path(pred_path).exists() else naive_predict(store, "test")[0]
    half = store.grid.width / 2
    repeats = 1 if quick else 3
    frames = sum(store.frames(s) for s in store.split("test"))
    out = {"frames": frames, "predicted_boxes": int(len(boxes)), "repeats": repeats, "against": {}}
    # warm the compiled IoU/matching once, outside the timings
    track_boxes(boxes.head(50))
    for against in dict.fromkeys([resolve_against(store, "test", "auto"), "truth"]):
        ref = reference_tables(store, "test", against)
        det_s, det = _best(lambda: score_detections(boxes, ref, grid_half_extent=half), repeats)
        trk_only_s, _ = _best(lambda: track_boxes(boxes, dt=store.dt), repeats)
        trk_s, trk = _best(lambda: tracking_scores(boxes, ref, dt=store.dt, grid_half_extent=half), repeats)
        row = {"detection_scoring_s": round(det_s, 3), "tracker_s": round(trk_only_s, 3), "tracking_and_scores_s": round(trk_s, 3),
               "ratio_tracking_to_detection": round(trk_s / det_s, 2), "ap": det["ap"],
               "mota": trk["clear_mot"]["mota"], "idf1": trk["clear_mot"]["idf1"], "hota": trk["hota"]["hota"],
               "id_switches": trk["clear_mot"]["id_switches"],
               "occlusion_survival": (trk["occlusion"] or {}).get("survival")}
        out["against"][against] = row
        print(f"against the {against}: detection scoring {det_s:.2f} s | tracker {trk_only_s:.2f} s, tracker + tracking "
              f"scores {trk_s:.2f} s ({trk_s / det_s:.1f}x detection scoring) on {frames} frames, {len(boxes)} boxes; "
              f"AP {det['ap']:.3f}, MOTA {row['mota']:.3f}, IDF1 {row['idf1']:.3f}, HOTA {row['hota']:.3f}")
    return out


def run(quick: bool = False) -> dict:
    return on_one_core(_measure, quick)
