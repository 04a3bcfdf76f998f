"""The shipped baseline checkpoints, installed with the package as ``dogma_bench.baselines``.

``baselines/<name>/model.pt`` is the checkpoint, ``MODEL_CARD.md`` beside it says how it was
trained and how it scores; :func:`baseline_checkpoint` finds them after any kind of install.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["BASELINES", "SHIPPED", "VARIANTS", "baseline_checkpoint", "baseline_dir"]

#: the two baselines (the demo runs both): the paper's CNN-only and CNN + ConvLSTM
BASELINES = ("cnn", "convlstm")
#: the ConvLSTM trained otherwise, for comparisons: on the simulator's truth instead of the labels,
#: and with the paper's loss exactly (their model cards say how)
VARIANTS = ("convlstm-truth", "convlstm-paper-loss")
SHIPPED = BASELINES + VARIANTS


def baseline_dir(name: str) -> Path:
    if name not in SHIPPED:
        from dogma_bench.models import ModelError

        raise ModelError(f"no shipped baseline {name!r}; the shipped ones are {', '.join(SHIPPED)}")
    return Path(str(resources.files(__name__) / name))


def baseline_checkpoint(name: str) -> Path:
    """``model.pt`` of a shipped checkpoint (one of :data:`SHIPPED`)."""
    path = baseline_dir(name) / "model.pt"
    if not path.is_file():
        from dogma_bench.models import ModelError

        raise ModelError(f"the shipped {name} checkpoint is missing at {path}; reinstall dogma-bench")
    return path
