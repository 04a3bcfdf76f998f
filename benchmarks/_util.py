"""Helpers shared by the benchmark modules."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def on_one_core(measure, *args, **kwargs) -> dict:
    """Run ``measure`` with this process pinned to its first CPU; the result notes one core."""
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if cpus:
        os.sched_setaffinity(0, {min(cpus)})
    try:
        result = measure(*args, **kwargs)
    finally:
        if cpus:
            os.sched_setaffinity(0, cpus)
    result["machine"] = {"cores_used": 1}
    return result


def set_label(path, meta: dict) -> str:
    """A prediction set's row name: its file's name, then its model and its state reset (where
    reset), e.g. ``convlstm-truth-reset (convlstm-truth, reset every 1)``. The file's name keeps
    two sets of one model name apart (a set predicted without ``--name`` carries its architecture's)."""
    label = f"{Path(path).stem} ({meta.get('model', '?')}"
    if meta.get("reset_state_every") is not None:
        label += f", reset every {meta['reset_state_every']}"
    return label + ")"


def prediction_sets_args(description: str, argv: list[str] | None = None) -> argparse.Namespace:
    """The command line of a benchmark over prediction sets: ``PRED.zarr ... --data STORE [--split S]``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("predictions", nargs="+")
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="test")
    return parser.parse_args(argv)
