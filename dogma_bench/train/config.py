"""What defines a training run: :class:`TrainConfig`, checked when it is made.

Every choice of the recipe is a named field (and a ``dogma-bench train`` flag, docs/models.md).
The recurrence is trained one of two ways (``bptt``):

- ``windows`` (the shipped baselines' recipe): independent windows of ``window`` frames, every
  ``stride`` frames, each from a zero state, in a random order;
- ``stateful``: truncated BPTT the way prediction runs the model. ``batch_size`` sequences play in
  parallel from their first frame, in consecutive windows of ``window`` frames (growing to
  ``window_max`` over ``window_curriculum_steps`` steps), the state carried from window to window
  (detached, so gradients flow through one window), one crop per sequence for its whole run.

``burn_in``: the first frames after a zero state (of each window with ``windows``, of each
sequence with ``stateful``) are run but not scored, so that the loss asks what a warmed-up memory
gives. Input withholding (``withhold_rate``, ``withhold_frames``, ``withhold_region``) blanks the
input of a few frames (whole frames or a square) with the targets unchanged, so that what is seen
during the gap has to come from memory. ``truth_horizon`` (``--supervision truth``): a truth box
hidden for at most that many frames since its object was last visible enough to be scored is a
positive, weighted ``hidden_weight``, instead of an ignored box.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

import torch

from dogma_bench.choices import BPTT_MODES, CHANNEL_SETS, LOSSES, LR_SCHEDULES, OCCLUDED_LABELS, SUPERVISIONS, WITHHOLD_REGIONS
from dogma_bench.errors import DogmaBenchError
from dogma_bench.models.loss import BalancedLoss, LossWeights, balanced_loss, grid_loss

__all__ = ["BPTT_MODES", "LOSSES", "LR_SCHEDULES", "WITHHOLD_REGIONS", "TrainConfig", "TrainError", "preset_for_grid"]


class TrainError(DogmaBenchError, ValueError):
    """A training run cannot start or resume as asked."""


def _is_count(value, least: int) -> bool:
    return not isinstance(value, bool) and isinstance(value, int) and value >= least


@dataclass
class TrainConfig:
    """Everything that defines a run. Defaults are the paper's (docs/models.md) where it gives one."""

    model: str = "convlstm"
    preset: str | None = None          # network preset; None: from the grid (tiny / small / paper)
    channels: str = "all"               # "all" seven channels or "masses" (m_occ, m_free)
    window: int = 8                     # T, frames per window (the BPTT truncation length)
    stride: int = 4                     # frames between window starts (bptt "windows")
    crop: int | None = None             # train on crop x crop cells (None: the whole grid)
    batch_size: int = 1                 # per process: windows, or sequences played in parallel
    epochs: int | None = None           # passes over the windows (None: 1, or as many as max_steps takes)
    max_steps: int | None = None        # stop after this many optimiser steps (or at epochs, if sooner)
    max_minutes: float | None = None    # or after this wall time (the step count is recorded)
    lr: float = 1e-4
    beta1: float = 0.9
    beta2: float = 0.999
    dropout: float = 0.1
    seed: int = 0
    val_windows: int = 16               # validation windows per epoch (whole grid, no dropout)
    checkpoint_every: int = 200         # steps between checkpoints
    workers: int = 0                    # DataLoader worker processes
    loss: str = "balanced"              # "balanced" or "paper" (the paper's loss exactly)
    supervision: str = "labels"         # targets from "labels" (the paper's protocol) or "truth"
    occluded_labels: str = "ignore"     # label boxes carried through occlusions: "ignore" or "positive"
    paper_loss: LossWeights = field(default_factory=LossWeights)
    balanced_loss: BalancedLoss = field(default_factory=BalancedLoss)
    centre_offsets: bool | None = None  # the optional centre head (None: on with the balanced loss)
    log_sizes: bool | None = None       # size offsets regressed in log space (None: on with the balanced loss)
    lr_schedule: str = "constant"       # "constant" or "cosine"
    warmup_steps: int = 0               # linear warm-up of the learning rate
    lr_decay_steps: int | None = None   # cosine length (None: the run's step limit when it starts)
    lr_floor: float = 0.05              # cosine end, as a fraction of lr
    val_ap_every: int = 0               # steps between val AP measurements (0: none), whole val sequences online
    init_from: str | None = None        # start from this checkpoint's weights (see checkpoints.initialise)
    memory: str | None = None           # the recurrent path (models.blocks.MEMORY_LAYOUTS; None: the model's default)
    bptt: str = "windows"               # "windows" (independent, zero state) or "stateful" (state carried)
    burn_in: int = 0                    # frames after a zero state that are run but not scored
    window_max: int | None = None       # stateful: the window grows to this many frames ...
    window_curriculum_steps: int = 0    # ... linearly over these steps (0: at once)
    withhold_rate: float = 0.0          # chance per window that its input is withheld for a few frames
    withhold_frames: int = 2            # frames withheld in a row
    withhold_region: str = "frame"      # "frame": whole frames, "square": a square of half the crop's side
    truth_horizon: int = 0              # truth supervision: hidden boxes are positives this many frames
    hidden_weight: float = 1.0          # the loss weight of those hidden positives' cells

    def __post_init__(self):
        try:
            if isinstance(self.paper_loss, dict):
                self.paper_loss = LossWeights(**self.paper_loss)
            if isinstance(self.balanced_loss, dict):
                self.balanced_loss = BalancedLoss(**self.balanced_loss)
        except (TypeError, ValueError) as err:
            raise TrainError(f"loss: {err}") from None
        for key, allowed in (("loss", LOSSES), ("supervision", SUPERVISIONS), ("lr_schedule", LR_SCHEDULES),
                             ("bptt", BPTT_MODES), ("withhold_region", WITHHOLD_REGIONS),
                             ("occluded_labels", OCCLUDED_LABELS)):
            if getattr(self, key) not in allowed:
                raise TrainError(f"{key} must be one of {', '.join(allowed)}, got {getattr(self, key)!r}")
        beyond_paper = self.loss == "balanced"
        self.centre_offsets = beyond_paper if self.centre_offsets is None else bool(self.centre_offsets)
        self.log_sizes = beyond_paper if self.log_sizes is None else bool(self.log_sizes)
        for key in ("warmup_steps", "val_ap_every", "burn_in", "window_curriculum_steps", "truth_horizon"):
            if not _is_count(getattr(self, key), 0):
                raise TrainError(f"{key} must be a non-negative integer, got {getattr(self, key)!r}")
        for key in ("lr_decay_steps", "window_max", "epochs", "max_steps"):
            value = getattr(self, key)
            if value is not None and not _is_count(value, 1):
                raise TrainError(f"{key} must be a positive integer, got {value!r}")
        if not (isinstance(self.lr_floor, (int, float)) and 0 <= self.lr_floor <= 1):
            raise TrainError(f"lr_floor must be in [0, 1], got {self.lr_floor!r}")
        for key in ("window", "stride", "batch_size", "checkpoint_every", "withhold_frames"):
            if not _is_count(getattr(self, key), 1):
                raise TrainError(f"{key} must be a positive integer, got {getattr(self, key)!r}")
        if not _is_count(self.val_windows, 0):
            raise TrainError(f"val_windows must be a non-negative integer, got {self.val_windows!r}")
        if not (isinstance(self.dropout, (int, float)) and 0 <= self.dropout < 1):
            raise TrainError(f"dropout must be in [0, 1), got {self.dropout!r}")
        if self.max_minutes is not None and not (self.max_minutes > 0):
            raise TrainError(f"max_minutes must be positive, got {self.max_minutes!r}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise TrainError(f"lr must be a positive number, got {self.lr!r}")
        if not (0 <= self.beta1 < 1 and 0 <= self.beta2 < 1):
            raise TrainError(f"Adam betas must be in [0, 1), got ({self.beta1}, {self.beta2})")
        if self.channels not in CHANNEL_SETS:
            raise TrainError(f"channels must be one of {', '.join(CHANNEL_SETS)}, got {self.channels!r}")
        if not _is_count(self.workers, 0):
            raise TrainError(f"workers must be >= 0, got {self.workers!r}")
        self._check_memory_fields()

    def _check_memory_fields(self) -> None:
        if self.memory is not None and (not isinstance(self.memory, str) or not self.memory):
            raise TrainError(f"memory must be a layout name, got {self.memory!r}")
        if self.bptt == "windows" and self.burn_in >= self.window:
            raise TrainError(f"burn_in ({self.burn_in}) must be shorter than the window ({self.window}): "
                             "every window needs a scored frame")
        if self.window_max is not None and self.window_max < self.window:
            raise TrainError(f"window_max ({self.window_max}) must be at least --window ({self.window})")
        if self.bptt == "windows" and (self.window_max is not None or self.window_curriculum_steps):
            raise TrainError("a window curriculum (window_max, window_curriculum_steps) needs --bptt stateful")
        if not (isinstance(self.withhold_rate, (int, float)) and not isinstance(self.withhold_rate, bool)
                and 0 <= self.withhold_rate <= 1):
            raise TrainError(f"withhold_rate must be in [0, 1], got {self.withhold_rate!r}")
        if not (isinstance(self.hidden_weight, (int, float)) and not isinstance(self.hidden_weight, bool)
                and 0 <= self.hidden_weight < math.inf):
            raise TrainError(f"hidden_weight must be a finite number >= 0, got {self.hidden_weight!r}")
        if self.truth_horizon and self.supervision != "truth":
            raise TrainError("truth_horizon needs --supervision truth (the labels carry no visibility)")

    def step_limit(self, steps_per_epoch: int, by_epochs: int | None = None) -> tuple[int, str]:
        """The number of steps the run lasts and which limit sets it (``max_minutes`` aside);
        ``by_epochs``: the steps of ``epochs`` epochs where they differ in length (a window curriculum)."""
        by_epochs = steps_per_epoch * (self.epochs or 1) if by_epochs is None else by_epochs
        epochs_text = f"{self.epochs or 1} epoch{'' if (self.epochs or 1) == 1 else 's'} of {steps_per_epoch} steps"
        if self.max_steps is None:
            return by_epochs, epochs_text
        if self.epochs is None:
            return self.max_steps, f"--max-steps {self.max_steps}"
        if self.max_steps <= by_epochs:
            return self.max_steps, f"--max-steps {self.max_steps}, before {epochs_text}"
        return by_epochs, f"{epochs_text}, before --max-steps {self.max_steps}"

    def window_at(self, step: int) -> int:
        """The BPTT window (frames) of optimiser step ``step`` under the curriculum."""
        if self.window_max is None:
            return self.window
        if not self.window_curriculum_steps:
            return self.window_max
        done = min(step / self.window_curriculum_steps, 1.0)
        return int(round(self.window + done * (self.window_max - self.window)))

    @property
    def longest_window(self) -> int:
        return self.window_max or self.window

    @property
    def weight_decay(self) -> float:
        return (self.paper_loss if self.loss == "paper" else self.balanced_loss).weight_decay

    def loss_of(self, output, targets: dict) -> tuple[torch.Tensor, dict]:
        """The run's loss of one window (and its parts)."""
        if self.loss == "paper":
            return grid_loss(output, targets, self.paper_loss)
        return balanced_loss(output, targets, self.balanced_loss)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["paper_loss"] = self.paper_loss.to_dict()
        d["balanced_loss"] = self.balanced_loss.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        """A config from its dict; keys of fields that are gone (``val_ap_frames``) are dropped."""
        d = dict(d)
        if isinstance(d.get("loss"), dict):  # a run from before the balanced loss: the paper's, weights under "loss"
            d.update(paper_loss=d["loss"], loss="paper")
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def preset_for_grid(rows: int, cols: int) -> str:
    """The network preset that fits a grid: tiny up to 96 cells, small up to 400, else paper."""
    n = max(rows, cols)
    return "tiny" if n <= 96 else "small" if n <= 400 else "paper"
