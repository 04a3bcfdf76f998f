"""The losses (docs/models.md): the paper's (:func:`grid_loss`) and the balanced one that learns at our
scale (:func:`balanced_loss`).

The paper's: ``L = L_s + L_d``.

``L_s = λ_s / 2 · Σ_c (ŷ_s − y_s)²`` with ``y_s = 1`` where the label cell is static (occupied
static structure) and 0 elsewhere. For each dynamic head ``h`` in (iou, dw, dl, dori)::

    L_d^h = λ_h / 2 · Σ_c Σ_α (1 + λ_I · A(c)^f_h) · (ŷ_h − y_h)²

with ``A(c)`` the largest label IoU at the cell (``a_max`` of :func:`dogma_bench.targets.encode`):
background cells weigh 1, object cells up to ``1 + λ_I``. The sums run over the cells of one
frame; a batch's loss is the mean over its ``B · T`` frames (batch 1, one frame: the paper's
sum). L2 regularisation (``λ_R = 1e-7``) is the optimiser's weight decay, not part of this sum.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch.nn import functional as F

from dogma_bench.choices import SCORE_FORMS
from dogma_bench.models.interface import ModelOutput

__all__ = ["BalancedLoss", "LossWeights", "balanced_loss", "grid_loss", "TARGET_KEYS"]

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


@dataclass(frozen=True)
class BalancedLoss:
    """The loss that learns at our scale (docs/models.md, "The balanced loss"): every term a mean
    over the cells (and anchors) it concerns, so that none vanishes and none is swamped.

    - ``static``: binary cross-entropy of the static head, the mean over static, dynamic and
      other cells taken separately and averaged (dynamic cells are ~1 % of a grid);
    - ``score``: the ``iou`` head against the anchor IoUs. ``score_form="paper"`` (the default):
      the paper's weighted squared error (per cell the sum over anchors, cell weight
      ``1 + foreground_gain · A(c)^focus``) divided by the window's sum of cell weights, a weighted
      mean; ``"bce"``: cross-entropy with soft targets, the mean over object cells plus the mean
      over background cells. Background cells are ``care`` cells outside every box. Plus
      ``hard_negatives`` × the same per-cell loss averaged over the ``hard_ratio`` × (object
      cells, at least 64) background cells whose loss is largest, so the score is quiet off objects;
    - ``size``: smooth-L1 of ``log(w / w_s)`` and ``log(l / l_s)`` for the anchor shapes that
      overlap the object (IoU ≥ ``offset_min_iou`` with some orientation) and the best one;
    - ``heading``: smooth-L1 of the heading error modulo π for the orientations that overlap the
      object (with some shape) and the best one;
    - ``centre``: smooth-L1 of the centre offset (metres) on object cells, where the model has
      the optional centre head.
    """

    static: float = 1.0
    score: float = 1.0
    score_form: str = "paper"
    foreground_gain: float = 400.0
    focus: float = 4.0
    hard_negatives: float = 1.0
    hard_ratio: float = 3.0
    size: float = 1.0
    heading: float = 1.0
    centre: float = 1.0
    offset_min_iou: float = 0.3
    weight_decay: float = 1e-7

    def __post_init__(self):
        if self.score_form not in SCORE_FORMS:
            raise ValueError(f"score_form must be one of {', '.join(map(repr, SCORE_FORMS))}, got {self.score_form!r}")
        for key, value in asdict(self).items():
            if key == "score_form":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0 or value == float("inf"):
                raise ValueError(f"loss weight {key} must be a finite number >= 0, got {value!r}")
        if self.offset_min_iou > 1:
            raise ValueError(f"offset_min_iou must be in [0, 1], got {self.offset_min_iou!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def _class_balanced_bce(pred: torch.Tensor, target: torch.Tensor, groups: list[torch.Tensor]) -> torch.Tensor:
    """Mean over ``groups`` (bool masks) of the mean BCE within each non-empty one."""
    bce = F.binary_cross_entropy(pred.clamp(1e-6, 1 - 1e-6), target, reduction="none")
    means = [bce[g].mean() for g in groups if bool(g.any())]
    return torch.stack(means).mean() if means else bce.sum() * 0.0


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    count = mask.sum()
    return (values * mask).sum() / count.clamp(min=1.0)


def balanced_loss(output: ModelOutput, targets: dict[str, torch.Tensor], weights: BalancedLoss = BalancedLoss()
                  ) -> tuple[torch.Tensor, dict[str, float]]:
    """The balanced loss of a batch of windows and its parts (see :class:`BalancedLoss`).

    ``targets``: those of :func:`grid_loss` plus ``dynamic`` ``[B, T, rows, cols]`` (0/1, the
    moving-object cells of the static head's classes), ``centre`` ``[B, T, 2, r, c]`` and
    ``care`` ``[B, T, r, c]`` (:func:`dogma_bench.targets.encode`). Each window's loss is its
    own (its means over its own cells), and a batch's is their mean, so that ``W`` processes of
    batch ``b`` follow the same path as one of batch ``W · b``.
    """
    missing = [k for k in (*TARGET_KEYS, "dynamic", "centre", "care") if k not in targets]
    if missing:
        raise ValueError(f"targets are missing {', '.join(missing)}")
    B = output.iou.shape[0]
    totals, parts = [], {}
    for b in range(B):
        item = ModelOutput(**{k: v[b : b + 1] for k, v in output.heads().items()})
        total, mine = _window_loss(item, {k: v[b : b + 1] for k, v in targets.items()}, weights)
        totals.append(total)
        for k, v in mine.items():
            parts[k] = parts.get(k, 0.0) + v / B
    return torch.stack(totals).mean(), parts


def _window_loss(output: ModelOutput, targets: dict[str, torch.Tensor], weights: BalancedLoss
                 ) -> tuple[torch.Tensor, dict[str, float]]:
    """:func:`balanced_loss` of one window (``B`` = 1)."""
    static_t, dynamic_t = targets["static"], targets["dynamic"] > 0
    static = _class_balanced_bce(output.static[:, :, 0], static_t,
                                 [static_t > 0, dynamic_t & ~(static_t > 0), ~(static_t > 0) & ~dynamic_t])

    iou_t = targets["iou"]
    object_cell = targets["a_max"] > 0                       # [B, T, r, c]
    background = ~object_cell & (targets["care"] > 0)
    # the object cells' weights (hidden objects a memory should keep, data.TargetWindows), 1 by default
    weight = targets.get("weight")
    objects = object_cell.float() if weight is None else object_cell * weight
    if weights.score_form == "paper":
        per_cell = (output.iou - iou_t).square().sum(dim=2)
        cell_weight = (1.0 + weights.foreground_gain * targets["a_max"].pow(weights.focus)) * (object_cell | background)
        if weight is not None:
            cell_weight = cell_weight * torch.where(object_cell, weight, 1.0)
        score = (cell_weight * per_cell).sum() / cell_weight.sum().clamp(min=1.0)
    else:
        per_cell = F.binary_cross_entropy(output.iou.clamp(1e-6, 1 - 1e-6), iou_t, reduction="none").mean(dim=2)
        score = _masked_mean(per_cell, objects) + _masked_mean(per_cell, background.float())
    hard = per_cell.new_zeros(())
    if weights.hard_negatives > 0 and bool(background.any()):
        k = int(min(background.sum(), weights.hard_ratio * max(int(object_cell.sum()), 64)))
        hard = per_cell[background].topk(max(k, 1)).values.mean()

    S, O = output.dw.shape[2], output.dori.shape[2]
    B, T, _, rows, cols = iou_t.shape
    by_anchor = iou_t.reshape(B, T, S, O, rows, cols)
    best = iou_t.argmax(dim=2)                                # [B, T, r, c]
    best_shape = F.one_hot(best // O, S).permute(0, 1, 4, 2, 3).bool()
    best_orientation = F.one_hot(best % O, O).permute(0, 1, 4, 2, 3).bool()
    cell = object_cell.unsqueeze(2)
    shape_mask = ((by_anchor.amax(dim=3) >= weights.offset_min_iou) | best_shape) & cell
    orientation_mask = ((by_anchor.amax(dim=2) >= weights.offset_min_iou) | best_orientation) & cell

    def log_ratio(offset: torch.Tensor) -> torch.Tensor:
        return torch.log1p(offset.clamp(min=-0.99))

    size = _masked_mean(F.smooth_l1_loss(log_ratio(output.dw), log_ratio(targets["dw"]), reduction="none", beta=0.05)
                        + F.smooth_l1_loss(log_ratio(output.dl), log_ratio(targets["dl"]), reduction="none", beta=0.05),
                        shape_mask * objects.unsqueeze(2))
    heading_error = torch.remainder(output.dori - targets["dori"] + math.pi / 2, math.pi) - math.pi / 2
    heading = _masked_mean(F.smooth_l1_loss(heading_error, torch.zeros_like(heading_error), reduction="none", beta=0.05),
                           orientation_mask * objects.unsqueeze(2))
    parts = {"static": weights.static * static, "score": weights.score * score,
             "hard_negatives": weights.hard_negatives * hard, "size": weights.size * size,
             "heading": weights.heading * heading}
    if output.centre is not None:
        centre = F.smooth_l1_loss(output.centre, targets["centre"], reduction="none", beta=0.05).sum(dim=2)
        parts["centre"] = weights.centre * _masked_mean(centre, objects)
    total = sum(parts.values())
    return total, {k: float(v.detach()) for k, v in parts.items()}
