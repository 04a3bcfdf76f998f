"""Training: windows of ``T`` frames, truncated back-propagation through time, Adam, checkpoints.

Truncated BPTT: each window starts from a zero state and gradients flow through its ``T``
frames only. The item order of epoch ``e`` is a permutation drawn from ``(seed, e)``, so a run
is fixed by its config; ``resume`` restores weights, optimiser, the torch RNG (dropout) and the
position in the epoch, and continues the same run. Under ``torchrun`` (``WORLD_SIZE > 1``) each
of the ``W`` processes takes its ``batch_size`` items of a global batch of ``W · batch_size``
and DistributedDataParallel averages the gradients, so ``W`` processes at batch ``b`` follow the
same path as one process at batch ``W · b`` (without dropout, whose masks each process draws).

A run folder holds ``model.pt`` (weights + config, :mod:`dogma_bench.models.checkpoint`),
``config.json``, ``last.pt`` (training state for ``--resume``), with ``--val-ap-every`` ``best.pt``
(the weights at the best val AP so far, same format as ``model.pt``), ``history.jsonl`` (one line per
step and per validation) and ``train_config.json``, all written from the first checkpoint on.

Output rule (:mod:`dogma_bench.outputs`): a non-empty ``out`` is refused unless ``resume`` or
``overwrite``; everything is checked (config, data, the model's contract) before ``out`` is
touched, and a fresh run that fails before its first checkpoint removes what it wrote.

The loss (``loss``): ``balanced`` (the default, :class:`~dogma_bench.models.loss.BalancedLoss`,
with log-space sizes and the optional centre head, ``balanced_loss`` weights) or ``paper``, the
paper's loss exactly (``paper_loss`` weights, the paper's network). ``supervision``: targets from
the automatic ``labels`` or the simulator's ``truth`` (:mod:`dogma_bench.train.data`). The learning
rate warms up linearly over ``warmup_steps`` and, with ``lr_schedule="cosine"``, falls to
``lr_floor`` × ``lr`` along a cosine over ``lr_decay_steps`` (fixed when the run starts, so a
resumed run keeps its schedule; after them it stays at the floor).

How long a run lasts (:meth:`TrainConfig.step_limit`): ``epochs`` alone runs that many epochs,
``max_steps`` alone exactly that many steps (as many epochs as it takes), both stop at whichever
limit comes first, neither runs one epoch; ``max_minutes`` can stop any of them earlier.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch.utils.data import DataLoader

from dogma_bench.atomic import replacing
from dogma_bench.errors import DogmaBenchError
from dogma_bench.models.checkpoint import save_checkpoint
from dogma_bench.models.interface import run_model
from dogma_bench.models.registry import accepts, check_model_config, create_model, is_installed_model
from dogma_bench.outputs import check_target
from dogma_bench.models.loss import BalancedLoss, LossWeights, balanced_loss, grid_loss
from dogma_bench.store import open_store
from dogma_bench.store.torch_dataset import CHANNEL_SETS, OCCLUDED_LABELS, DogmaWindows
from dogma_bench.train import distributed
from dogma_bench.train.curve import read_history
from dogma_bench.train.validate import validation_ap
from dogma_bench.train.data import SUPERVISIONS, TARGETS, TargetWindows, collate_targets, store_anchors
from dogma_bench.untrusted_text import one_line

__all__ = ["LOSSES", "LR_SCHEDULES", "TrainConfig", "TrainError", "train", "preset_for_grid"]

LOSSES = ("balanced", "paper")
LR_SCHEDULES = ("constant", "cosine")


class TrainError(DogmaBenchError, ValueError):
    """A training run cannot start or resume as asked."""


@dataclass
class TrainConfig:
    """Everything that defines a run. Defaults are the paper's (docs/models.md) where it gives one."""

    model: str = "convlstm"
    preset: str | None = None          # network preset; None: from the grid (tiny / small / paper)
    channels: str = "all"               # "all" seven channels or "masses" (m_occ, m_free)
    window: int = 8                     # T, frames per window (the BPTT truncation length)
    stride: int = 4                     # frames between window starts
    crop: int | None = None             # train on crop x crop cells (None: the whole grid)
    batch_size: int = 1                 # per process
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
    val_ap_every: int = 0               # steps between val AP measurements (0: none)
    val_ap_frames: int = 30             # first frames of each val sequence the val AP uses
    init_from: str | None = None        # start from this checkpoint's weights (see _initialise)

    def __post_init__(self):
        try:
            if isinstance(self.paper_loss, dict):
                self.paper_loss = LossWeights(**self.paper_loss)
            if isinstance(self.balanced_loss, dict):
                self.balanced_loss = BalancedLoss(**self.balanced_loss)
        except (TypeError, ValueError) as err:
            raise TrainError(f"loss: {err}") from None
        if self.loss not in LOSSES:
            raise TrainError(f"loss must be one of {', '.join(LOSSES)}, got {self.loss!r}")
        if self.supervision not in SUPERVISIONS:
            raise TrainError(f"supervision must be one of {', '.join(SUPERVISIONS)}, got {self.supervision!r}")
        if self.occluded_labels not in OCCLUDED_LABELS:
            raise TrainError(f"occluded_labels must be one of {', '.join(OCCLUDED_LABELS)}, got {self.occluded_labels!r}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise TrainError(f"lr_schedule must be one of {', '.join(LR_SCHEDULES)}, got {self.lr_schedule!r}")
        beyond_paper = self.loss == "balanced"
        self.centre_offsets = beyond_paper if self.centre_offsets is None else bool(self.centre_offsets)
        self.log_sizes = beyond_paper if self.log_sizes is None else bool(self.log_sizes)
        for key in ("warmup_steps", "val_ap_every", "val_ap_frames"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < (1 if key == "val_ap_frames" else 0):
                raise TrainError(f"{key} must be a non-negative integer, got {value!r}")
        if self.lr_decay_steps is not None and (isinstance(self.lr_decay_steps, bool) or not isinstance(self.lr_decay_steps, int)
                                                or self.lr_decay_steps < 1):
            raise TrainError(f"lr_decay_steps must be a positive integer, got {self.lr_decay_steps!r}")
        if not (0 <= self.lr_floor <= 1):
            raise TrainError(f"lr_floor must be in [0, 1], got {self.lr_floor!r}")
        positive = ("window", "stride", "batch_size", "val_windows", "checkpoint_every")
        for key in positive:
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "val_windows" else 1):
                raise TrainError(f"{key} must be a positive integer, got {value!r}")
        for key in ("epochs", "max_steps"):
            value = getattr(self, key)
            if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
                raise TrainError(f"{key} must be a positive integer, got {value!r}")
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
        if self.workers < 0:
            raise TrainError(f"workers must be >= 0, got {self.workers!r}")

    def step_limit(self, steps_per_epoch: int) -> tuple[int, str]:
        """The number of steps the run lasts and which limit sets it (``max_minutes`` aside)."""
        by_epochs = steps_per_epoch * (self.epochs or 1)
        epochs_text = f"{self.epochs or 1} epoch{'' if (self.epochs or 1) == 1 else 's'} of {steps_per_epoch} steps"
        if self.max_steps is None:
            return by_epochs, epochs_text
        if self.epochs is None:
            return self.max_steps, f"--max-steps {self.max_steps}"
        if self.max_steps <= by_epochs:
            return self.max_steps, f"--max-steps {self.max_steps}, before {epochs_text}"
        return by_epochs, f"{epochs_text}, before --max-steps {self.max_steps}"

    @property
    def weight_decay(self) -> float:
        return (self.paper_loss if self.loss == "paper" else self.balanced_loss).weight_decay

    def loss_of(self, output, targets: dict) -> tuple[torch.Tensor, dict]:
        """The run's loss of one window (and its parts)."""
        if self.loss == "paper":
            return grid_loss(output, targets, self.paper_loss)
        return balanced_loss(output, targets, self.balanced_loss)

    def learning_rate(self, step: int) -> float:
        """The learning rate of optimiser step ``step`` (counted from 0)."""
        lr = self.lr
        if self.warmup_steps and step < self.warmup_steps:
            return lr * (step + 1) / self.warmup_steps
        if self.lr_schedule == "cosine" and self.lr_decay_steps:
            done = min(max(step - self.warmup_steps, 0) / max(self.lr_decay_steps - self.warmup_steps, 1), 1.0)
            return lr * (self.lr_floor + (1 - self.lr_floor) * 0.5 * (1 + math.cos(math.pi * done)))
        return lr

    def to_dict(self) -> dict:
        d = asdict(self)
        d["paper_loss"] = self.paper_loss.to_dict()
        d["balanced_loss"] = self.balanced_loss.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TrainConfig":
        d = dict(d)
        if isinstance(d.get("loss"), dict):  # a run from before the balanced loss: the paper's, weights under "loss"
            d.update(paper_loss=d["loss"], loss="paper")
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def preset_for_grid(rows: int, cols: int) -> str:
    """The network preset that fits a grid: tiny up to 96 cells, small up to 400, else paper."""
    n = max(rows, cols)
    return "tiny" if n <= 96 else "small" if n <= 400 else "paper"


def _deciding_ap(val_ap: dict) -> float | None:
    """The val AP that decides which checkpoint is best: against the truth, else the labels."""
    return val_ap.get("truth", val_ap.get("labels"))


def _best_val_ap(history: Path) -> float | None:
    """The best deciding val AP in a run's history (for a resumed run's ``best.pt``)."""
    scores = [_deciding_ap(row["val_ap"]) for row in read_history(history) if "val_ap" in row] if history.is_file() else []
    return max((s for s in scores if s is not None), default=None)


def _append(path: Path, row: dict) -> None:
    with path.open("a") as f:
        f.write(json.dumps(row) + "\n")


def _targets(batch: dict) -> dict:
    return {k: batch[k] for k in TARGETS}


@torch.no_grad()
def _validate(model, val: TargetWindows | None, config: TrainConfig, count: int) -> dict | None:
    if val is None or len(val) == 0 or count == 0:
        return None
    was_training = model.training
    model.eval()
    totals: dict[str, float] = {}
    n = min(count, len(val))
    # evenly spread windows over the split, the same ones every epoch
    for i in np.linspace(0, len(val) - 1, n).round().astype(int):
        batch = collate_targets([val[int(i)]])
        out, _ = run_model(model, batch["x"])
        loss, parts = config.loss_of(out, _targets(batch))
        for k, v in {"loss": float(loss), **parts}.items():
            totals[k] = totals.get(k, 0.0) + v / n
    model.train(was_training)
    return totals


def train(config: TrainConfig, data: str, out: str | Path, resume: bool = False,
          progress: Callable[[dict], None] | None = None, overwrite: bool = False) -> dict:
    """Train ``config.model`` on the ``train`` split of the store ``data``; write the run to ``out``.

    ``progress`` is called after every step with a dict (step, total, limit, loss, frames_per_s),
    so a caller's progress display starts only once a step has worked. ``overwrite`` replaces a
    run folder that holds something (refused otherwise, unless ``resume``). Returns a summary:
    steps, frames, wall_s, the limit that set the length, last training loss, last validation losses.
    """
    out = Path(out)
    if resume and overwrite:
        raise TrainError("--resume continues the run in --out and --overwrite replaces it; pass one of them")
    if not resume:
        if (out / "last.pt").exists() and not overwrite:
            raise TrainError(f"{str(out)!r} already holds a run; pass --resume to continue it, --overwrite to "
                             "replace it, or choose a new --out")
        check_target(out, overwrite, kind="folder")
    rank, world = distributed.setup()
    try:
        return _train(config, data, out, resume, progress, rank, world, overwrite)
    finally:
        distributed.teardown()


def _resumed_config(config: TrainConfig, store, data, out: Path, resume: bool) -> TrainConfig:
    """On ``resume``, the saved run's config with the new step and time limits (``config`` otherwise).

    The saved config is a file: a ``package.module:Class`` model it names is imported only when
    the user typed the same ``--model``."""
    if not resume:
        return config
    if not (out / "last.pt").is_file() or not (out / "train_config.json").is_file():
        raise TrainError(f"nothing to resume in {str(out)!r} (no last.pt); start a run without --resume")
    where = out / "train_config.json"
    try:
        saved = json.loads(where.read_text())
        saved_config, fingerprint = dict(saved["config"]), saved["data_fingerprint"]
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as err:
        raise TrainError(f"{str(where)!r} is not a run's config ({type(err).__name__}: {one_line(err, 120)}); "
                         "start a new run with a new --out") from None
    if fingerprint != store.fingerprint:
        raise TrainError(f"the run in {str(out)!r} was trained on data {str(fingerprint)[:12]}…, "
                         f"not {str(data)!r} ({(store.fingerprint or '?')[:12]}…): resume with --data {saved.get('data')}, "
                         "or start a new run with a new --out")
    model = saved_config.get("model")
    if not is_installed_model(model) and model != config.model:
        raise TrainError(f"{str(where)!r} names model {model!r:.200}, which is not built in or an installed plugin; "
                         f"install its package's entry point or pass --model {model} with --resume if you trust it")
    return TrainConfig.from_dict({**saved_config, **{k: v for k, v in (("max_steps", config.max_steps),
                                  ("epochs", config.epochs), ("max_minutes", config.max_minutes)) if v is not None}})


def _datasets(config: TrainConfig, store, data, channels: list[str]):
    """The train windows with their targets, the validation windows (or None) and the anchors."""
    grid = store.grid
    truth = config.supervision == "truth"
    if truth and store.attrs.get("source", "simulation") != "simulation":
        raise TrainError(f"--supervision truth needs the simulator's truth; {str(data)!r} is a recorded drive, whose "
                         "annotations are not complete: train it with --supervision labels")
    if truth and "m_occ" not in channels:
        raise TrainError("--supervision truth takes its static cells from m_occ: train with a channel set that has it")

    def windows_of(split: str, stride: int) -> DogmaWindows:
        return DogmaWindows(data, split, window=config.window, stride=stride, channels=channels, truth_cells=truth,
                            boxes="truth" if truth else "labels", occluded=config.occluded_labels)

    try:
        windows = windows_of("train", config.stride)
    except ValueError as err:
        raise TrainError(str(err)) from None
    if len(windows) == 0:
        raise TrainError(f"the train split of {str(data)!r} has no window of {config.window} frames")
    if not store.is_labelled(windows.items[0][0]):
        raise TrainError(f"{str(data)!r} has no labels; run `dogma-bench label {data}` first")
    anchors = store_anchors(store)
    try:
        train_set = TargetWindows(windows, grid, anchors, crop=config.crop, seed=config.seed, supervision=config.supervision)
    except ValueError as err:  # a crop larger than the grid
        raise TrainError(f"--crop for {str(data)!r}: {err}") from None
    val_set = None
    if store.split("val") and config.val_windows:
        val_set = TargetWindows(windows_of("val", config.window), grid, anchors, supervision=config.supervision)
    return train_set, val_set, anchors


def _model_and_optimizer(config: TrainConfig, preset: str, channels: list[str]):
    """The model (seeded by ``config.seed``) and its Adam optimiser."""
    torch.manual_seed(config.seed)
    options = {k: True for k in ("centre_offsets", "log_sizes") if getattr(config, k)}
    if options and not accepts(config.model, options):
        options = {}  # a plugin without these options trains with the heads it has
    model = create_model(config.model, preset=preset, in_channels=len(channels), dropout=config.dropout, **options)
    check_model_config(model, config.model)  # before any step: a checkpoint must be able to rebuild it
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, betas=(config.beta1, config.beta2),
                                 weight_decay=config.weight_decay)
    return model, optimizer


def _initialise(model, path: str) -> dict:
    """Copy a checkpoint's weights into ``model`` where the names match (a warm start).

    A tensor of the same shape is copied; one that differs only in its first axis (a head with
    more or fewer output channels, e.g. the optional centre head added) gets the leading
    channels both have, the rest keeps its fresh initialisation. Returns what was done, for the
    run's config.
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


def _restore(last: Path, model, optimizer) -> tuple[int, int, float]:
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


def _epoch_indices(config: TrainConfig, windows: int, epoch: int, in_epoch: int, steps_per_epoch: int, rank: int,
                   world: int) -> list[int]:
    """This process's window indices for the rest of ``epoch`` from its step ``in_epoch``: one
    permutation of the ``windows`` per ``(seed, epoch)``, dealt to the processes batch by batch."""
    order = np.random.default_rng([config.seed, epoch]).permutation(windows)
    order = order[: steps_per_epoch * config.batch_size * world].reshape(steps_per_epoch, world, config.batch_size)
    return order[in_epoch:, rank].reshape(-1).tolist()


def _train_step(net, optimizer, batch: dict, config: TrainConfig, step: int) -> tuple[float, dict]:
    """One optimiser step on ``batch``; returns the loss and its parts."""
    output, _ = run_model(net, batch["x"])
    loss, parts = config.loss_of(output, _targets(batch))
    if not torch.isfinite(loss):
        raise TrainError(f"the loss became {float(loss)} at step {step}; lower --lr")
    for group in optimizer.param_groups:
        group["lr"] = config.learning_rate(step)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return float(loss.detach()), parts


def _train(config, data, out, resume, progress, rank, world, overwrite) -> dict:
    store = open_store(data)
    grid = store.grid
    last = out / "last.pt"
    config = _resumed_config(config, store, data, out, resume)
    preset = config.preset or preset_for_grid(grid.rows, grid.cols)
    channels = list(CHANNEL_SETS[config.channels])
    train_set, val_set, anchors = _datasets(config, store, data, channels)
    model, optimizer = _model_and_optimizer(config, preset, channels)
    step, frames_seen, wall_before = _restore(last, model, optimizer) if resume else (0, 0, 0.0)
    initialised = _initialise(model, config.init_from) if config.init_from and not resume else None
    if resume:  # what the run started from stays on record
        initialised = json.loads((out / "train_config.json").read_text()).get("initialised_from")
    net = distributed.wrap(model)
    net.train()

    global_batch = config.batch_size * world
    steps_per_epoch = len(train_set) // global_batch
    if steps_per_epoch == 0:
        raise TrainError(f"{len(train_set)} training windows are fewer than one global batch of {global_batch}")
    total, limit = config.step_limit(steps_per_epoch)
    if config.lr_schedule == "cosine" and config.lr_decay_steps is None:
        config.lr_decay_steps = total  # fixed now: a resumed run keeps this schedule
    meta = {"data": str(data), "data_fingerprint": store.fingerprint, "preset": preset, "channels": channels,
            "config": config.to_dict(), "world_size": world, "torch": torch.__version__}
    if initialised is not None:
        meta["initialised_from"] = initialised
    # every check has passed: only now is the run folder touched
    fresh, existed = not resume, out.is_dir()
    if rank == 0:
        if fresh and overwrite and out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True, exist_ok=True)
    history = out / "history.jsonl"
    grid_dict = {"rows": grid.rows, "cols": grid.cols, "resolution": grid.resolution}

    def checkpoint_dict() -> dict:
        return {"channels": channels, "anchors": anchors.to_dict(), "grid": grid_dict}

    def run_summary() -> dict:
        return {"steps": step, "frames": frames_seen, "wall_s": round(wall_before + time.perf_counter() - t0, 1),
                "world_size": world, "config": config.to_dict()}

    def save(kind: str) -> None:
        if rank != 0:
            return
        summary = run_summary()
        save_checkpoint(out / "model.pt", model, channels=channels, anchors=anchors, grid=grid_dict,
                        data_fingerprint=store.fingerprint, train=summary)
        with replacing(out / "train_config.json") as tmp:
            tmp.write_text(json.dumps(meta, indent=2) + "\n")
        with replacing(last) as tmp:
            torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
                        "step": step, "frames": frames_seen, "wall_s": summary["wall_s"]}, tmp)

    def save_best(ap: dict) -> None:
        """``best.pt``: the weights of the best val AP so far (against the truth where the store
        has it, else the labels), for keeping the best point of a curve that falls later."""
        save_checkpoint(out / "best.pt", model, channels=channels, anchors=anchors, grid=grid_dict,
                        data_fingerprint=store.fingerprint, train={**run_summary(), "val_ap": ap}, config_json=False)

    t0 = time.perf_counter()
    last_loss, val = None, None
    best_ap = _best_val_ap(history) if resume else None
    frames_per_step = config.window * config.batch_size * world
    try:
        while step < total:
            epoch, in_epoch = divmod(step, steps_per_epoch)
            train_set.epoch = epoch
            mine = _epoch_indices(config, len(train_set), epoch, in_epoch, steps_per_epoch, rank, world)
            # its own generator: a loader otherwise draws its worker seed from the global RNG, which
            # would shift the dropout masks of a resumed run
            loader = DataLoader(train_set, batch_size=config.batch_size, sampler=mine, num_workers=config.workers,
                                collate_fn=collate_targets, generator=torch.Generator().manual_seed(config.seed + epoch))
            for batch in loader:
                tick = time.perf_counter()
                last_loss, parts = _train_step(net, optimizer, batch, config, step)
                step += 1
                frames_seen += frames_per_step
                rate = frames_per_step / max(time.perf_counter() - tick, 1e-9)
                if rank == 0:
                    _append(history, {"step": step, "epoch": epoch, "loss": last_loss, **parts, "frames_per_s": round(rate, 2)})
                    if progress:
                        progress({"step": step, "total": total, "limit": limit, "epoch": epoch, "loss": last_loss,
                                  "frames_per_s": rate})
                if rank == 0 and config.val_ap_every and step % config.val_ap_every == 0 and store.split("val"):
                    ap = validation_ap(model, checkpoint_dict(), store, config.val_ap_frames)
                    _append(history, {"step": step, "epoch": epoch, "val_ap": ap})
                    score = _deciding_ap(ap)
                    if score is not None and (best_ap is None or score > best_ap):
                        best_ap = score
                        save_best(ap)
                out_of_time = config.max_minutes is not None and (time.perf_counter() - t0) / 60 >= config.max_minutes
                if step % config.checkpoint_every == 0 or step == total or out_of_time:
                    save("periodic")
                if out_of_time:
                    total = step
                if step >= total or step % steps_per_epoch == 0:
                    break
            if step % steps_per_epoch == 0 or step >= total:
                val = _validate(model, val_set, config, config.val_windows) if rank == 0 else None
                if rank == 0 and val is not None:
                    _append(history, {"step": step, "epoch": epoch, "validation": val})
                save("epoch")
    except BaseException:
        # a fresh run that never reached a checkpoint cannot be resumed: leave nothing behind
        if rank == 0 and fresh and not last.exists():
            shutil.rmtree(out, ignore_errors=True)
            if existed:  # the folder was there (empty, or replaced by --overwrite): leave it empty
                out.mkdir(parents=True, exist_ok=True)
        raise
    wall = wall_before + time.perf_counter() - t0
    if config.max_minutes is not None and step < config.step_limit(steps_per_epoch)[0]:
        limit = f"--max-minutes {config.max_minutes:g}, at step {step}"
    return {"steps": step, "frames": frames_seen, "wall_s": wall, "loss": last_loss, "validation": val,
            "limit": limit, "model": str(out / "model.pt")}
