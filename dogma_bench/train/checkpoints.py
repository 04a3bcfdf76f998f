"""A run's files: ``model.pt`` / ``best.pt`` (weights + config), ``last.pt`` (the training state
for ``--resume``), ``train_config.json``, ``history.jsonl``; warm starts from a checkpoint.

``last.pt`` holds the weights, the optimiser, the torch RNG, the step, frames and wall time and,
with ``bptt="stateful"``, the recurrent state carried into the next window (``carry``; each
process of a torchrun writes its own ``carry-<rank>.pt`` beside it).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch

from dogma_bench.atomic import replacing
from dogma_bench.train.config import TrainError
from dogma_bench.train.curve import read_history
from dogma_bench.untrusted_text import one_line

__all__ = ["append_row", "best_val_ap", "carry_path", "deciding_ap", "initialise", "load_carry", "restore", "save_carry", "save_last"]


def deciding_ap(val_ap: dict) -> float | None:
    """The val AP that decides which checkpoint is best: against the truth, else the labels."""
    return val_ap.get("truth", val_ap.get("labels"))


def best_val_ap(history: Path) -> float | None:
    """The best deciding val AP in a run's history (for a resumed run's ``best.pt``)."""
    scores = [deciding_ap(row["val_ap"]) for row in read_history(history) if "val_ap" in row] if history.is_file() else []
    return max((s for s in scores if s is not None), default=None)


def append_row(path: Path, row: dict) -> None:
    with path.open("a") as f:
        f.write(json.dumps(row) + "\n")


def carry_path(out: Path, rank: int) -> Path:
    return out / f"carry-{rank}.pt"


def save_last(path: Path, model, optimizer, step: int, frames: int, wall_s: float) -> None:
    with replacing(path) as tmp:
        torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
                    "step": step, "frames": frames, "wall_s": wall_s}, tmp)


def save_carry(path: Path, step: int, state: Any) -> None:
    """The recurrent state after step ``step`` (stateful training), for a resume mid-sequence."""
    with replacing(path) as tmp:
        torch.save({"step": step, "state": state}, tmp)


def load_carry(path: Path, step: int) -> Any:
    """The state :func:`save_carry` wrote at ``step``; a :class:`TrainError` when it is missing or stale."""
    try:
        saved = torch.load(path, map_location="cpu", weights_only=True)
        if int(saved["step"]) != step:
            raise ValueError(f"it holds step {saved['step']}, not {step}")
        return saved["state"]
    except Exception as err:  # noqa: BLE001 - a missing, damaged or stale file fails in many ways
        raise TrainError(f"{str(path)!r} cannot give the recurrent state at step {step} ({type(err).__name__}: "
                         f"{one_line(err, 160)}); start a new run with a new --out (or --overwrite)") from None


def restore(last: Path, model, optimizer) -> tuple[int, int, float]:
    """Weights, optimiser and RNG of a run's ``last.pt``; returns (step, frames seen, wall seconds)."""
    try:
        state = torch.load(last, map_location="cpu", weights_only=True)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"])
        return int(state["step"]), int(state["frames"]), float(state["wall_s"])
    except Exception as err:  # noqa: BLE001 - a damaged or foreign last.pt fails in many ways
        raise TrainError(f"{str(last)!r} cannot be resumed ({type(err).__name__}: {one_line(err, 160)}); "
                         "start a new run with a new --out (or --overwrite)") from None


def initialise(model, path: str) -> dict:
    """Copy a checkpoint's weights into ``model`` where the names match (a warm start).

    A tensor of the same shape is copied; one that differs only in its first axis (a head with
    more or fewer output channels, e.g. the optional centre head added) gets the leading
    channels both have, the rest keeps its fresh initialisation (so do weights the checkpoint
    lacks, e.g. a new memory layout's normalisation and extra ConvLSTMs). Returns what was
    done, for the run's config.
    """
    from dogma_bench.models.checkpoint import checkpoint_config, file_sha256

    source = checkpoint_config(path)["state_dict"]
    own = model.state_dict()
    copied, partial = 0, []
    with torch.no_grad():
        for name, tensor in own.items():
            theirs = source.get(name)
            if theirs is None:
                continue
            if theirs.shape == tensor.shape:
                tensor.copy_(theirs)
                copied += 1
            elif theirs.dim() == tensor.dim() and theirs.shape[1:] == tensor.shape[1:]:
                n = min(theirs.shape[0], tensor.shape[0])
                tensor[:n].copy_(theirs[:n])
                partial.append(name)
    if copied == 0 and not partial:
        raise TrainError(f"--init-from {path!r} shares no weights with a {type(model).__name__}; give a checkpoint of the same model")
    return {"checkpoint": str(path), "sha256": file_sha256(path), "copied": copied, "partial": partial,
            "fresh": [k for k in own if k not in source]}
