"""The shipped baseline checkpoints, installed with the package as ``dogma_bench.baselines``.

``baselines/<name>/model.pt`` is the checkpoint, ``MODEL_CARD.md`` beside it says how it was
trained and how it scores; :func:`baseline_checkpoint` finds them after any kind of install.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["BASELINES", "baseline_checkpoint", "baseline_dir"]

BASELINES = ("cnn", "convlstm")


def baseline_dir(name: str) -> Path:
    if name not in BASELINES:
        from dogma_bench.models import ModelError

        raise ModelError(f"no shipped baseline {name!r}; the shipped ones are {', '.join(BASELINES)}")
    return Path(str(resources.files(__name__) / name))


def baseline_checkpoint(name: str) -> Path:
    """``model.pt`` of a shipped baseline (``cnn`` or ``convlstm``)."""
    path = baseline_dir(name) / "model.pt"
    if not path.is_file():
        from dogma_bench.models import ModelError

        raise ModelError(f"the shipped {name} checkpoint is missing at {path}; reinstall dogma-bench")
    return path
