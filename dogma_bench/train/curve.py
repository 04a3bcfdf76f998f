"""The learning curve of a training run: val AP and training loss against steps, as a PNG.

Reads a run's ``history.jsonl`` (or the ``history.jsonl.gz`` a shipped baseline keeps): step rows
(``loss``), ``val_ap`` rows (``--val-ap-every``) and ``validation`` rows (the loss on val windows).
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np

from dogma_bench.errors import DogmaBenchError
from dogma_bench.numbers import is_number

__all__ = ["read_history", "plot_learning_curve"]


def read_history(path: str | Path) -> list[dict]:
    """The rows of a history file (a run folder is accepted: its ``history.jsonl[.gz]``)."""
    path = Path(path)
    if path.is_dir():
        found = [p for p in (path / "history.jsonl", path / "history.jsonl.gz") if p.is_file()]
        if not found:
            raise DogmaBenchError(f"{str(path)!r} has no history.jsonl or history.jsonl.gz; give a training run's folder")
        path = found[0]
    if not path.is_file():
        raise DogmaBenchError(f"{str(path)!r} does not exist; give a training run's folder or its history.jsonl")
    opener = gzip.open if path.suffix == ".gz" else open
    try:
        with opener(path, "rt") as f:
            rows = [json.loads(line) for line in f if line.strip()]
    except (OSError, EOFError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise DogmaBenchError(f"{str(path)!r} is not a readable training history ({err})") from None
    for number, row in enumerate(rows, start=1):
        problem = _row_problem(row)
        if problem:
            raise DogmaBenchError(f"{str(path)!r}, row {number}: {problem}; give the history a training run wrote")
    return rows



def _row_problem(row) -> str | None:
    """What is wrong with one history row (the fields the curve reads), or None."""
    if not isinstance(row, dict):
        return f"a row is a JSON object, not {type(row).__name__}"
    if not (isinstance(row.get("step"), int) and not isinstance(row.get("step"), bool)):
        return f"'step' must be an integer, not {row.get('step')!r:.40}"
    if "loss" in row and not is_number(row["loss"]):
        return f"'loss' must be a number, not {row['loss']!r:.40}"
    if "val_ap" in row and not (isinstance(row["val_ap"], dict) and all(is_number(v) for v in row["val_ap"].values())):
        return "'val_ap' must map names to numbers"
    return None


def plot_learning_curve(history: list[dict], out: str | Path, title: str = "") -> Path:
    """Val AP (against the truth and the labels) and the training loss (a running mean over 50
    steps) against steps, in one PNG at ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["step"] for r in history if "loss" in r and "validation" not in r])
    loss = np.array([r["loss"] for r in history if "loss" in r and "validation" not in r])
    val = [(r["step"], r["val_ap"]) for r in history if "val_ap" in r]
    if len(steps) == 0:
        raise DogmaBenchError("the history has no training steps")
    fig, (ax_ap, ax_loss) = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, label in (("truth", "val AP vs truth"), ("labels", "val AP vs labels"), ("truth_iou_0.3", "val AP@IoU0.3 vs truth")):
        points = [(s, v[key]) for s, v in val if key in v]
        if points:
            x, y = zip(*points)
            ax_ap.plot(x, y, marker="o", label=label)
    ax_ap.set(xlabel="step", ylabel="AP (IoU 0.5 unless named)", ylim=(0, None), title="val split")
    if val:
        ax_ap.legend(fontsize=8)
    window = min(50, len(loss))
    smooth = np.convolve(loss, np.ones(window) / window, mode="valid")
    ax_loss.plot(steps[window - 1 :], smooth, color="tab:gray")
    ax_loss.set(xlabel="step", ylabel=f"training loss (mean of {window} steps)", yscale="log", title="train split")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
