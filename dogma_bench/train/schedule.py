"""The learning-rate schedule, built from ``torch.optim.lr_scheduler``.

Step ``s`` (counted from 0) trains at: ``lr · (s + 1) / warmup_steps`` during the warm-up, then,
with ``lr_schedule="cosine"``, ``lr · (floor + (1 − floor) · ½ (1 + cos(π · done)))`` with
``done = (s − warmup) / (lr_decay_steps − warmup)`` up to 1, and ``floor · lr`` after it; with
``"constant"``, ``lr``. A resumed run rebuilds its scheduler and steps it to where the run stopped
(:func:`make_scheduler` with ``start``), which gives the same rates as a run that never stopped.
"""

from __future__ import annotations

import warnings

import torch
from torch.optim.lr_scheduler import ConstantLR, CosineAnnealingLR, LinearLR, LRScheduler, SequentialLR

from dogma_bench.train.config import TrainConfig

__all__ = ["make_scheduler", "learning_rates"]

# ConstantLR holds its factor for total_iters steps: longer than any run
_FOREVER = 1 << 62


def make_scheduler(optimizer: torch.optim.Optimizer, config: TrainConfig, start: int = 0) -> LRScheduler:
    """The schedule of ``config`` on ``optimizer`` (whose ``lr`` is ``config.lr``), advanced to step ``start``.

    ``config.lr_decay_steps`` must be set for a cosine (the run fixes it when it starts).
    """
    for group in optimizer.param_groups:
        group["lr"] = group["initial_lr"] = config.lr
    warm = config.warmup_steps
    stages: list[LRScheduler] = []
    milestones: list[int] = []
    if warm:
        # factor (s + 1) / warm at step s: from 1 / warm at step 0 to 1 at step warm − 1
        stages.append(LinearLR(optimizer, start_factor=1.0 / warm, end_factor=1.0, total_iters=warm - 1) if warm > 1
                      else ConstantLR(optimizer, factor=1.0, total_iters=0))
        milestones.append(warm)
    if config.lr_schedule == "cosine" and config.lr_decay_steps:
        length = max(config.lr_decay_steps - warm, 1)
        stages.append(CosineAnnealingLR(optimizer, T_max=length, eta_min=config.lr * config.lr_floor))
        milestones.append(warm + length)
        stages.append(ConstantLR(optimizer, factor=config.lr_floor, total_iters=_FOREVER))
    else:
        stages.append(ConstantLR(optimizer, factor=1.0, total_iters=0))
    scheduler = stages[0] if len(stages) == 1 else SequentialLR(optimizer, stages, milestones=milestones[: len(stages) - 1])
    with warnings.catch_warnings():  # stepping a scheduler without an optimiser step warns
        warnings.simplefilter("ignore", UserWarning)
        for _ in range(start):
            scheduler.step()
    return scheduler


def learning_rates(config: TrainConfig, steps: int) -> list[float]:
    """The learning rates of steps ``0 … steps − 1`` under ``config`` (for tests and model cards)."""
    optimizer = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=config.lr)
    scheduler = make_scheduler(optimizer, config)
    rates = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        for _ in range(steps):
            rates.append(optimizer.param_groups[0]["lr"])
            scheduler.step()
    return rates
