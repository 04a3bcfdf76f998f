"""Run a model over a split, online (frame chunks with the state carried), into the prediction format."""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pandas as pd
import torch

from dogma_bench.anchors import Anchors
from dogma_bench.conventions import DEFAULT_CODE, DEFAULT_TEAM
from dogma_bench.evaluate.predictions import check_new_path, prediction_meta, write_prediction_set
from dogma_bench.limits import check_budget
from dogma_bench.models.decode import DecodeParams, decode_frame
from dogma_bench.models.checkpoint import file_sha256, load_checkpoint
from dogma_bench.models.interface import GridModel, ModelError, run_model
from dogma_bench.store.read import Store

#: the dtypes of the numeric columns of a prediction set's boxes table
BOX_DTYPES = {"frame": "int32", **{k: "float64" for k in ("x", "y", "width", "length", "yaw", "score")}}

__all__ = ["BOX_DTYPES", "check_model_fits", "checkpoint_decode", "checkpoint_supervision", "checkpoint_track_min_score", "online_frames",
           "predict_checkpoint", "predict_split", "hardware_name"]


def hardware_name() -> str:
    if torch.cuda.is_available():
        return torch.cuda.get_device_name(0)
    n = torch.get_num_threads()
    return f"{platform.machine()} CPU, {n} thread{'' if n == 1 else 's'} (torch {torch.__version__})"


def check_model_fits(config: dict, store: Store) -> list[int]:
    """The store channel indices the model reads; a :class:`ModelError` when the store's cells or
    channels are not the ones the model was trained on."""
    grid = store.grid
    if abs(config["grid"]["resolution"] - grid.resolution) > 1e-9:
        raise ModelError(f"the model was trained on {config['grid']['resolution']} m cells; this data set has "
                         f"{grid.resolution} m cells: predict on a data set built with the grid it was trained on, "
                         f"or train a model on this one (dogma-bench train --data {store.path})")
    missing = [c for c in config["channels"] if c not in store.channels]
    if missing:
        raise ModelError(f"the model needs channels {', '.join(missing)}, which the data set lacks: predict on a store "
                         "with all seven DOGMa channels, or train a model with --channels masses")
    return [store.channels.index(c) for c in config["channels"]]


def online_frames(model: GridModel, config: dict, store: Store, seq: str, chunk: int = 10,
                  frames: int | None = None, reset_state_every: int | None = None
                  ) -> Iterator[tuple[int, dict[str, Any], float]]:
    """The model's outputs for each frame of ``seq`` as a car would get them: the sequence runs
    from its first frame in chunks of ``chunk`` frames, the recurrent state carried from chunk to
    chunk; ``frames`` limits it to its first frames. ``reset_state_every`` ``K``: the state is
    reset to zero before frames ``0, K, 2K, …`` (``K = 1``: every frame alone, no memory), the
    same as running each ``K``-frame piece from a zero state.

    Yields ``(frame, outputs, seconds)``: ``seconds`` is the forward time of the chunk on its
    first frame and 0 on the others. The model must be in eval mode.
    """
    index = check_model_fits(config, store)
    states = store.dogma(seq, slice(0, frames))[:, index]
    if reset_state_every is not None and (isinstance(reset_state_every, bool) or not isinstance(reset_state_every, int)
                                          or reset_state_every < 1):
        raise ModelError(f"reset_state_every must be a whole number of frames >= 1, got {reset_state_every!r}")
    # chunks never straddle a reset: the state is dropped exactly at the multiples of K
    starts = sorted(set(range(0, states.shape[0], chunk)) | set(range(0, states.shape[0], reset_state_every or states.shape[0] or 1)))
    state = None
    for start, stop in zip(starts, [*starts[1:], states.shape[0]]):
        if reset_state_every and start % reset_state_every == 0:
            state = None
        x = torch.from_numpy(np.ascontiguousarray(states[start:stop], dtype=np.float32))[None]
        tick = time.perf_counter()
        with torch.no_grad():
            out, state = run_model(model, x, state)
        seconds = time.perf_counter() - tick
        for t in range(x.shape[1]):
            yield start + t, out.frame(0, t), seconds if t == 0 else 0.0


def predict_split(model: GridModel, config: dict, store: Store, split: str = "test", chunk: int = 10,
                  params: DecodeParams | None = None, progress: Callable[[str, int], None] | None = None,
                  frames: int | None = None, reset_state_every: int | None = None
                  ) -> tuple[pd.DataFrame, dict[str, np.ndarray], float]:
    """Boxes (``sequence, frame, x, y, width, length, yaw, score``), dynamic probabilities per
    sequence ``[T, rows, cols]``, and the model's milliseconds per frame (forward + decode).

    Each sequence runs online (:func:`online_frames`, with its ``reset_state_every``); ``frames``
    limits each sequence to its first frames.
    """
    grid = store.grid
    check_model_fits(config, store)
    anchors = Anchors.from_dict(config["anchors"])
    seqs = store.split(split)
    if not seqs:
        raise ModelError(f"the data set has no sequences in split {split!r}: predict with --split one of "
                         f"{', '.join(s for s in store.splits if store.split(s))}")
    rows, dynamic, elapsed, frames_done = [], {}, 0.0, 0
    model.eval()
    for seq in seqs:
        n = store.frames(seq) if frames is None else min(frames, store.frames(seq))
        check_budget(4 * n * grid.rows * grid.cols, f"store {store.path!r}: the dynamic probabilities of {seq} "
                     f"({n} frames of {grid.rows} × {grid.cols} cells)")
        probs = np.empty((n, grid.rows, grid.cols), np.float32)
        for t, frame, seconds in online_frames(model, config, store, seq, chunk, frames, reset_state_every):
            tick = time.perf_counter()
            boxes, probs[t] = decode_frame(frame, grid, anchors, params)
            rows += [(seq, t, *b) for b in boxes.tolist()]
            elapsed += seconds + time.perf_counter() - tick
            frames_done += 1
        dynamic[seq] = probs
        if progress:
            progress(seq, n)
    boxes = pd.DataFrame(rows, columns=["sequence", "frame", "x", "y", "width", "length", "yaw", "score"])
    # typed even when empty: a model that finds nothing must still score (AP 0), not fail
    return boxes.astype(BOX_DTYPES), dynamic, 1e3 * elapsed / max(frames_done, 1)


def checkpoint_supervision(config: dict) -> str | None:
    """What a checkpoint's training targets came from (``labels`` / ``truth``); None when it
    holds no training record (a checkpoint saved outside ``dogma-bench train``). Runs from before
    ``--supervision`` trained on the labels."""
    run = (config.get("train") or {}).get("config")
    return run.get("supervision", "labels") if isinstance(run, dict) else None


def checkpoint_track_min_score(config: dict) -> float | None:
    """The checkpoint's operating point for the tracker (``tune-decode --write``); None if untuned."""
    value = (config.get("tracking") or {}).get("min_score")
    return None if value is None else float(value)


def checkpoint_decode(config: dict, **changes) -> DecodeParams:
    """The checkpoint's tuned decoding (``DecodeParams`` defaults where it has none), with ``changes``
    (fields set to None are left as they are)."""
    fields = {**dict(config.get("decode") or {}), **{k: v for k, v in changes.items() if v is not None}}
    try:
        return DecodeParams(**fields)
    except (TypeError, ValueError) as err:
        raise ModelError(f"decoding parameters {fields}: {err}") from None


def predict_checkpoint(checkpoint: str | Path, store: Store, split: str = "test", out: str | Path | None = None,
                       params: DecodeParams | None = None, name: str | None = None, model: str | None = None,
                       team: str = DEFAULT_TEAM, code: str = DEFAULT_CODE,
                       progress: Callable[[str, int], None] | None = None,
                       overwrite: bool = False, decode_changes: dict | None = None,
                       reset_state_every: int | None = None) -> tuple[dict, pd.DataFrame, dict[str, np.ndarray]]:
    """Load a checkpoint, run it over ``split`` (:func:`predict_split`) and build the meta block;
    returns ``(meta, boxes, dynamic)``, written to ``out`` by
    :func:`~dogma_bench.evaluate.predictions.write_prediction_set` when given.

    ``params`` None: the checkpoint's tuned decoding (:func:`checkpoint_decode`) with ``decode_changes``.
    ``name`` is the model name in the meta block (default: the checkpoint's model); ``model``, when
    given, must be the checkpoint's model (a check, not a choice); it is also the one way to load a
    checkpoint naming a ``package.module:Class`` (the user typed it: :func:`load_checkpoint`).
    ``reset_state_every``: the memory ablation (:func:`online_frames`), recorded in the meta block.
    """
    if out is not None and not overwrite:
        check_new_path(out)  # before the minutes of prediction
    if split not in store.splits:
        raise ModelError(f"the data set has no split {split!r}: predict with --split one of {', '.join(store.splits)}")
    net, config = load_checkpoint(checkpoint, trust_model=model)
    if model is not None and model != config["model"]:
        raise ModelError(f"--model {model!r} does not match the checkpoint {str(checkpoint)!r}, which holds {config['model']!r}")
    if params is None:
        params = checkpoint_decode(config, **(decode_changes or {}))
    boxes, dynamic, ms = predict_split(net, config, store, split, params=params, progress=progress,
                                       reset_state_every=reset_state_every)
    meta = prediction_meta(name or config["model"], file_sha256(checkpoint), store, split, ms, hardware_name(),
                           team=team, code=code, supervision=checkpoint_supervision(config),
                           track_min_score=checkpoint_track_min_score(config), reset_state_every=reset_state_every)
    if out is not None:
        write_prediction_set(out, meta, boxes, dynamic, overwrite=overwrite)
    return meta, boxes, dynamic
