"""The reference predictor (:mod:`dogma_bench.naive`) as a prediction set the harness scores."""

from __future__ import annotations

import platform
import time
from pathlib import Path

import numpy as np
import pandas as pd

from dogma_bench.conventions import DEFAULT_CODE, DEFAULT_TEAM, NAIVE_MODEL
from dogma_bench.evaluate.predictions import check_new_path, prediction_meta, write_prediction_set
from dogma_bench.naive import naive_predict, naive_sha256
from dogma_bench.store.read import Store

__all__ = ["naive_hardware", "naive_prediction_set"]


def naive_hardware() -> str:
    """What the reference predictor runs on: this CPU and Python (it uses no torch)."""
    return f"{platform.machine()} CPU ({platform.python_implementation()} {platform.python_version()})"


def naive_prediction_set(store: Store, split: str, out: str | Path | None = None, model: str = NAIVE_MODEL,
                         team: str = DEFAULT_TEAM, code: str = DEFAULT_CODE, progress=None,
                         overwrite: bool = False) -> tuple[dict, pd.DataFrame, dict[str, np.ndarray]]:
    """Run the reference predictor over ``split``; returns ``(meta, boxes, dynamic)``, written to
    ``out`` by :func:`~dogma_bench.evaluate.predictions.write_prediction_set` when given.
    ``progress(sequence)`` is called after each sequence."""
    if out is not None and not overwrite:
        check_new_path(out)  # before the prediction
    t0 = time.perf_counter()
    boxes, dynamic = naive_predict(store, split, progress=progress)
    frames = sum(v.shape[0] for v in dynamic.values())
    ms = 1e3 * (time.perf_counter() - t0) / max(frames, 1)
    meta = prediction_meta(model, naive_sha256(), store, split, ms, naive_hardware(), team=team, code=code,
                           supervision="none")
    if out is not None:
        write_prediction_set(out, meta, boxes, dynamic, overwrite=overwrite)
    return meta, boxes, dynamic
