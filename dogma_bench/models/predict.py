"""Run a model over a split, online (frame chunks with the state carried), into the prediction format."""

from __future__ import annotations

import hashlib
import platform
import time
from typing import Callable

import numpy as np
import pandas as pd
import torch

from dogma_bench.anchors import Anchors
from dogma_bench.models.decode import DecodeParams, decode_frame
from dogma_bench.models.interface import GridModel, ModelError, run_model
from dogma_bench.store.read import Store

__all__ = ["predict_split", "prediction_meta", "hardware_name"]


def hardware_name() -> str:
    if torch.cuda.is_available():
        return torch.cuda.get_device_name(0)
    n = torch.get_num_threads()
    return f"{platform.machine()} CPU, {n} thread{'' if n == 1 else 's'} (torch {torch.__version__})"


def predict_split(model: GridModel, config: dict, store: Store, split: str = "test", chunk: int = 10,
                  params: DecodeParams | None = None, progress: Callable[[str, int], None] | None = None,
                  frames: int | None = None) -> tuple[pd.DataFrame, dict[str, np.ndarray], float]:
    """Boxes (``sequence, frame, x, y, width, length, yaw, score``), dynamic probabilities per
    sequence ``[T, rows, cols]``, and the model's milliseconds per frame (forward + decode).

    Each sequence runs from its first frame in chunks of ``chunk`` frames, the recurrent state
    carried from chunk to chunk, as a car would run it; ``frames`` limits each sequence to its
    first frames.
    """
    grid = store.grid
    if abs(config["grid"]["resolution"] - grid.resolution) > 1e-9:
        raise ModelError(f"the model was trained on {config['grid']['resolution']} m cells; this data set has "
                         f"{grid.resolution} m cells")
    missing = [c for c in config["channels"] if c not in store.channels]
    if missing:
        raise ModelError(f"the model needs channels {', '.join(missing)}, which the data set lacks")
    index = [store.channels.index(c) for c in config["channels"]]
    anchors = Anchors.from_dict(config["anchors"])
    seqs = store.split(split)
    if not seqs:
        raise ModelError(f"the data set has no sequences in split {split!r}; splits: {', '.join(store.splits)}")
    rows, dynamic, elapsed, frames_done = [], {}, 0.0, 0
    model.eval()
    for seq in seqs:
        states = store.dogma(seq, slice(0, frames))[:, index]
        probs = np.empty((states.shape[0], grid.rows, grid.cols), np.float32)
        state = None
        for start in range(0, states.shape[0], chunk):
            x = torch.from_numpy(np.ascontiguousarray(states[start : start + chunk], dtype=np.float32))[None]
            tick = time.perf_counter()
            with torch.no_grad():
                out, state = run_model(model, x, state)
            for t in range(x.shape[1]):
                boxes, probs[start + t] = decode_frame(out.frame(0, t), grid, anchors, params)
                rows += [(seq, start + t, *b) for b in boxes.tolist()]
            elapsed += time.perf_counter() - tick
            frames_done += x.shape[1]
        dynamic[seq] = probs
        if progress:
            progress(seq, states.shape[0])
    boxes = pd.DataFrame(rows, columns=["sequence", "frame", "x", "y", "width", "length", "yaw", "score"])
    return boxes.astype({"frame": "int32"}), dynamic, 1e3 * elapsed / max(frames_done, 1)


def prediction_meta(model_name: str, checkpoint_sha256: str, store: Store, split: str, ms_per_frame: float,
                    team: str = "dogma-bench", code: str = "https://pypi.org/project/dogma-bench/") -> dict:
    return {"model": model_name, "team": team, "code": code, "checkpoint_sha256": checkpoint_sha256,
            "data_fingerprint": store.fingerprint or hashlib.sha256(store.path.encode()).hexdigest(), "split": split,
            "hardware": hardware_name(), "ms_per_frame": float(ms_per_frame)}
