"""The paper's loss (docs/models.md): ``L = L_s + L_d``.

``L_s = λ_s / 2 · Σ_c (ŷ_s − y_s)²`` with ``y_s = 1`` where the label cell is static (occupied
static structure) and 0 elsewhere. For each dynamic head ``h`` in (iou, dw, dl, dori)::

    L_d^h = λ_h / 2 · Σ_c Σ_α (1 + λ_I · A(c)^f_h) · (ŷ_h − y_h)²

with ``A(c)`` the largest label IoU at the cell (``a_max`` of :func:`dogma_bench.targets.encode`):
background cells weigh 1, object cells up to ``1 + λ_I``. The sums run over the cells of one
frame; a batch's loss is the mean over its ``B · T`` frames (batch 1, one frame: the paper's
sum). L2 regularisation (``λ_R = 1e-7``) is the optimiser's weight decay, not part of this sum.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from dogma_bench.models.interface import ModelOutput

__all__ = ["LossWeights", "grid_loss", "TARGET_KEYS"]

TARGET_KEYS = ("static", "iou", "dw", "dl", "dori", "a_max")


@dataclass(frozen=True)
class LossWeights:
    """Every weight of the loss, with the paper's values as defaults."""

    static: float = 0.5        # λ_s
    iou: float = 1.0           # λ_IoU
    dw: float = 0.01           # λ_dW
    dl: float = 0.05           # λ_dL
    dori: float = 0.25         # λ_dOri
    foreground_gain: float = 400.0  # λ_I
    focus_iou: float = 4.0     # f for the IoU term
    focus_offsets: float = 1.0  # f for dw, dl, dori
    weight_decay: float = 1e-7  # λ_R (applied by the optimiser)

    def __post_init__(self):
        for key, value in asdict(self).items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0 or value == float("inf"):
                raise ValueError(f"loss weight {key} must be a finite number >= 0, got {value!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def grid_loss(output: ModelOutput, targets: dict[str, torch.Tensor], weights: LossWeights = LossWeights()
              ) -> tuple[torch.Tensor, dict[str, float]]:
    """Loss of a window and its parts (floats, for logging).

    ``targets``: ``static`` ``[B, T, rows, cols]`` (0/1), ``iou`` ``[B, T, 120, r, c]``, ``dw``,
    ``dl`` ``[B, T, 10, r, c]``, ``dori`` ``[B, T, 12, r, c]``, ``a_max`` ``[B, T, r, c]``.
    """
    missing = [k for k in TARGET_KEYS if k not in targets]
    if missing:
        raise ValueError(f"targets are missing {', '.join(missing)}")
    frames = output.static.shape[0] * output.static.shape[1]
    a_max = targets["a_max"].unsqueeze(2)
    parts = {"static": weights.static / 2 * (output.static[:, :, 0] - targets["static"]).square().sum()}
    for head, lam in (("iou", weights.iou), ("dw", weights.dw), ("dl", weights.dl), ("dori", weights.dori)):
        focus = weights.focus_iou if head == "iou" else weights.focus_offsets
        cell_weight = 1.0 + weights.foreground_gain * a_max.pow(focus)
        parts[head] = lam / 2 * (cell_weight * (getattr(output, head) - targets[head]).square()).sum()
    parts = {k: v / frames for k, v in parts.items()}
    total = sum(parts.values())
    return total, {k: float(v.detach()) for k, v in parts.items()}
