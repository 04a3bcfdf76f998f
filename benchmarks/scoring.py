"""Scoring a whole test split: the harness end to end, as after every epoch.

A 1 000-frame test split at the small preset (10 sequences of ``datasets/small.toml``, all held
out for testing; or the store named by ``DOGMA_BENCH_STORE``, e.g. benchmark-small), the naive
reference predictor's predictions on it, then ``evaluate``: validation, AP with its breakdowns,
box errors, streaming AUC over every cell, and the report files. Target (issue 7): <= 10 s.

The bootstrap intervals (1000 resamples of the test sequences, for AP at IoU 0.5 and 0.3, the
four RMSEs and the AUC, against the headline reference and the paper protocol's) are timed inside
the same run: the time spent in the interval functions is summed (target, issue 16: <= 2 s
added to scoring the test split), and the run is repeated with the intervals switched off.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import tempfile
import time
from pathlib import Path

from dogma_bench.evaluate import evaluate, write_predictions
from dogma_bench.naive import naive_predict
from dogma_bench.sim import load_recipe
from dogma_bench.pipeline import build_store
from dogma_bench.store import open_store

DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def run(quick: bool = False) -> dict:
    work = Path(tempfile.mkdtemp(prefix="dogma-bench-scoring-"))
    try:
        store_path = os.environ.get("DOGMA_BENCH_STORE")
        if not store_path:
            recipe = load_recipe(DATASETS / "small.toml")
            recipe = dataclasses.replace(recipe, splits=dataclasses.replace(recipe.splits, val=0.0, test=1.0))
            store_path = str(work / "test.zarr")
            build_store(recipe, store_path, sequences=2 if quick else 10, workers=2, progress=False)
        store = open_store(store_path)
        boxes, dynamic = naive_predict(store, "test")
        meta = {"model": "naive", "team": "bench", "code": "https://example.org/", "checkpoint_sha256": "0" * 64,
                "data_fingerprint": store.fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 0.0}
        pred = write_predictions(work / "pred.zarr", meta, boxes, dynamic)
        frames = sum(store.frames(s) for s in store.split("test"))
        spent = {"s": 0.0}
        import dogma_bench.evaluate.scoring as scoring

        def timed(fn):
            def wrapper(*args, **kwargs):
                t = time.perf_counter()
                try:
                    return fn(*args, **kwargs)
                finally:
                    spent["s"] += time.perf_counter() - t
            return wrapper

        originals = {name: getattr(scoring, name) for name in ("ap_replicates", "rmse_intervals", "auc_replicates", "Resamples")}
        for name, fn in originals.items():
            setattr(scoring, name, timed(fn))
        try:
            t0 = time.perf_counter()
            results, against = evaluate([pred], store_path, split="test", out=work / "report", overwrite=True)
            seconds = time.perf_counter() - t0
        finally:
            for name, fn in originals.items():
                setattr(scoring, name, fn)
        bootstrap_s = spent["s"]
        from dogma_bench.evaluate.intervals import Resamples

        usable = Resamples.usable
        Resamples.usable = property(lambda self: False)  # the same run without intervals
        try:
            t0 = time.perf_counter()
            evaluate([pred], store_path, split="test", out=work / "report-plain", overwrite=True)
            plain_s = time.perf_counter() - t0
        finally:
            Resamples.usable = usable
        r = results["naive"]
        out = {"frames": frames, "truth_boxes": r["detection"]["truth_boxes"] + r["detection"]["ignored_truth_boxes"],
               "predicted_boxes": len(boxes), "seconds": round(seconds, 2), "ap": r["detection"]["ap"],
               "auc": r["segmentation"]["auc"], "against": against, "target": "<= 10 s",
               "bootstrap_s": round(bootstrap_s, 3), "without_intervals_s": round(plain_s, 2),
               "sequences": len(store.split("test")), "resamples": r["detection"].get("bootstrap", {}).get("resamples"),
               "bootstrap_target": "<= 2 s added"}
        print(f"scored {frames} frames ({out['truth_boxes']} truth boxes, {len(boxes)} predictions, every cell for the AUC) "
              f"in {seconds:.2f} s (target <= 10 s); naive AP {out['ap']:.4f}, AUC {out['auc']:.4f} against the {against}")
        print(f"bootstrap intervals ({out['resamples']} resamples of {out['sequences']} sequences): {bootstrap_s:.2f} s of it "
              f"(target <= 2 s); the same run without intervals: {plain_s:.2f} s")
        return out
    finally:
        shutil.rmtree(work, ignore_errors=True)
