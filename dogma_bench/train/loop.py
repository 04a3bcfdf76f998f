"""Training: truncated back-propagation through time, Adam, checkpoints — the loop itself.

What a run is: :mod:`dogma_bench.train.config`; what each step trains on (independent windows,
or stateful walks through whole sequences): :mod:`dogma_bench.train.sampling`; the learning
rate: :mod:`dogma_bench.train.schedule`; the run's files: :mod:`dogma_bench.train.checkpoints`.
Gradients flow through one window; a run is fixed by its config; ``resume`` restores weights,
optimiser, the torch RNG (dropout), the position in the epoch and, in stateful training, the
state carried into the next window, and continues the same run. Under ``torchrun`` (``WORLD_SIZE > 1``) each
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
resumed run keeps its schedule; after them it stays at the floor). ``--val-ap-every``: the val AP
of whole val sequences run online (:func:`~dogma_bench.train.validate.validation_ap`) decides ``best.pt``.

How long a run lasts (:meth:`~dogma_bench.train.config.TrainConfig.step_limit`): ``epochs`` alone runs that many epochs,
``max_steps`` alone exactly that many steps (as many epochs as it takes), both stop at whichever
limit comes first, neither runs one epoch; ``max_minutes`` can stop any of them earlier.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Callable, Iterator

import torch
from torch.utils.data import DataLoader

from dogma_bench.atomic import replacing
from dogma_bench.choices import CHANNEL_SETS
from dogma_bench.models.checkpoint import save_checkpoint
from dogma_bench.models.interface import run_model
from dogma_bench.models.registry import accepts, check_model_config, create_model, is_installed_model, model_class
from dogma_bench.outputs import check_target
from dogma_bench.store import open_store
from dogma_bench.store.torch_dataset import DogmaWindows
from dogma_bench.train import distributed
from dogma_bench.train.checkpoints import (append_row, best_val_ap, carry_path, deciding_ap, initialise, load_carry, restore,
                                           save_carry, save_last)
from dogma_bench.train.config import LOSSES, LR_SCHEDULES, TrainConfig, TrainError, preset_for_grid
from dogma_bench.train.data import TARGETS, TargetWindows, collate_targets, store_anchors
from dogma_bench.train.sampling import detach_state, epoch_indices, stateful_epochs_from, withhold_input
from dogma_bench.train.schedule import make_scheduler
from dogma_bench.train.validate import validation_ap, validation_losses
from dogma_bench.untrusted_text import one_line

__all__ = ["LOSSES", "LR_SCHEDULES", "TrainConfig", "TrainError", "train", "preset_for_grid"]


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

    def windows_of(split: str, window: int, stride: int) -> DogmaWindows:
        return DogmaWindows(data, split, window=window, stride=stride, channels=channels, truth_cells=truth,
                            boxes="truth" if truth else "labels", hidden_horizon=config.truth_horizon,
                            occluded=config.occluded_labels)

    # stateful runs read windows anywhere in a sequence: the dataset's window is only the budget's
    window = config.window if config.bptt == "windows" else config.longest_window + config.burn_in
    try:
        windows = windows_of("train", config.window if config.bptt == "windows" else 1, config.stride)
        if config.bptt == "stateful":
            windows.window = window
    except ValueError as err:
        raise TrainError(str(err)) from None
    if len(windows) == 0:
        raise TrainError(f"the train split of {str(data)!r} has no window of {config.window} frames")
    if not store.is_labelled(windows.items[0][0]):
        raise TrainError(f"{str(data)!r} has no labels; run `dogma-bench label {data}` first")
    anchors = store_anchors(store)
    try:
        train_set = TargetWindows(windows, grid, anchors, crop=config.crop, seed=config.seed, supervision=config.supervision,
                                  hidden_weight=config.hidden_weight)
    except ValueError as err:  # a crop larger than the grid
        raise TrainError(f"--crop for {str(data)!r}: {err}") from None
    val_set = None
    if store.split("val") and config.val_windows:
        val_set = TargetWindows(windows_of("val", config.window, config.window), grid, anchors,
                                supervision=config.supervision, hidden_weight=config.hidden_weight)
    return train_set, val_set, anchors


def _model_and_optimizer(config: TrainConfig, preset: str, channels: list[str]):
    """The model (seeded by ``config.seed``) and its Adam optimiser."""
    torch.manual_seed(config.seed)
    options = {k: True for k in ("centre_offsets", "log_sizes") if getattr(config, k)}
    if options and not accepts(config.model, options):
        options = {}  # a plugin without these options trains with the heads it has
    if config.memory is not None:
        if not getattr(model_class(config.model), "recurrent", False) or not accepts(config.model, {"memory": config.memory}):
            raise TrainError(f"--memory {config.memory} needs a recurrent model with a memory option (convlstm); "
                             f"{config.model!r} has none")
        options["memory"] = config.memory
    try:
        model = create_model(config.model, preset=preset, in_channels=len(channels), dropout=config.dropout, **options)
    except ValueError as err:
        raise TrainError(str(err)) from None
    check_model_config(model, config.model)  # before any step: a checkpoint must be able to rebuild it
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, betas=(config.beta1, config.beta2),
                                 weight_decay=config.weight_decay)
    return model, optimizer


def _train_step(net, optimizer, scheduler, batch: dict, config: TrainConfig, step: int, state=None,
                scored_from: int = 0):
    """One optimiser step on ``batch`` from ``state``; returns the loss, its parts and the state after it.

    The frames before ``scored_from`` are run (they warm the state up) but not scored."""
    output, state = run_model(net, batch["x"], state)
    T = batch["x"].shape[1]
    targets = {k: batch[k][:, scored_from:] for k in TARGETS}
    loss, parts = config.loss_of(output.frames(scored_from, T), targets)
    if not torch.isfinite(loss):
        raise TrainError(f"the loss became {float(loss)} at step {step}; lower --lr")
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    scheduler.step()
    return float(loss.detach()), parts, state


class _Feed:
    """The steps of a run from step ``step`` on: ``(epoch, batch, fresh, scored_from, ends_epoch)``.

    ``fresh``: the batch starts from a zero state (every window of ``bptt="windows"``, a stateful
    group's first window). Withheld input is applied here, keyed by step and lane."""

    def __init__(self, config: TrainConfig, train_set: TargetWindows, rank: int, world: int):
        self.config, self.train_set, self.rank, self.world = config, train_set, rank, world
        self.channels = train_set.windows.channel_names
        if config.bptt == "stateful":
            store = train_set.windows.store
            self.sequences = list(store.split("train"))
            self.lengths = [store.frames(s) for s in self.sequences]
            if len(self.sequences) < config.batch_size * world:
                raise TrainError(f"{len(self.sequences)} training sequences are fewer than one global batch of "
                                 f"{config.batch_size * world} sequences played side by side; lower --batch-size")

    def steps_per_epoch(self) -> int:
        """Steps of the first epoch (all epochs without a window curriculum)."""
        if self.config.bptt == "windows":
            return len(self.train_set) // (self.config.batch_size * self.world)
        return len(next(stateful_epochs_from(self.config, self.lengths, self.world, 0))[2])

    def steps_of_epochs(self, epochs: int) -> int:
        if self.config.bptt == "windows":
            return self.steps_per_epoch() * epochs
        feed = stateful_epochs_from(self.config, self.lengths, self.world, 0)
        return sum(len(next(feed)[2]) for _ in range(epochs))

    def _withhold(self, batch: dict, step: int, scored_from: int) -> dict:
        if self.config.withhold_rate <= 0:
            return batch
        B = batch["x"].shape[0]
        batch["x"] = torch.stack([withhold_input(batch["x"][b], self.channels, self.config,
                                                 [step, self.rank * B + b], scored_from) for b in range(B)])
        return batch

    def __call__(self, step: int) -> Iterator[tuple[int, dict, bool, int, bool]]:
        config = self.config
        if config.bptt == "windows":
            spe = self.steps_per_epoch()
            while True:
                epoch, in_epoch = divmod(step, spe)
                self.train_set.epoch = epoch
                mine = epoch_indices(config, len(self.train_set), epoch, in_epoch, spe, self.rank, self.world)
                # its own generator: a loader otherwise draws its worker seed from the global RNG, which
                # would shift the dropout masks of a resumed run
                loader = DataLoader(self.train_set, batch_size=config.batch_size, sampler=mine, num_workers=config.workers,
                                    collate_fn=collate_targets, generator=torch.Generator().manual_seed(config.seed + epoch))
                for batch in loader:
                    yield epoch, self._withhold(batch, step, config.burn_in), True, config.burn_in, (step + 1) % spe == 0
                    step += 1
        B = config.batch_size
        for epoch, first, chunks in stateful_epochs_from(config, self.lengths, self.world, step):
            self.train_set.epoch = epoch
            for k in range(step - first, len(chunks)):
                chunk = chunks[k]
                lanes = chunk.lanes[self.rank * B : (self.rank + 1) * B]
                items = [self.train_set.chunk(self.sequences[i], chunk.start, chunk.length, self.train_set.sequence_crop(i))
                         for i in lanes]
                yield epoch, self._withhold(collate_targets(items), step, chunk.scored_from), chunk.fresh, \
                    chunk.scored_from, k == len(chunks) - 1
                step += 1


def _train(config, data, out, resume, progress, rank, world, overwrite) -> dict:
    store = open_store(data)
    grid = store.grid
    last = out / "last.pt"
    config = _resumed_config(config, store, data, out, resume)
    preset = config.preset or preset_for_grid(grid.rows, grid.cols)
    channels = list(CHANNEL_SETS[config.channels])
    train_set, val_set, anchors = _datasets(config, store, data, channels)
    model, optimizer = _model_and_optimizer(config, preset, channels)
    step, frames_seen, wall_before = restore(last, model, optimizer) if resume else (0, 0, 0.0)
    initialised = initialise(model, config.init_from) if config.init_from and not resume else None
    if resume:  # what the run started from stays on record
        initialised = json.loads((out / "train_config.json").read_text()).get("initialised_from")
    net = distributed.wrap(model)
    net.train()

    feed = _Feed(config, train_set, rank, world)
    steps_per_epoch = feed.steps_per_epoch()
    if steps_per_epoch == 0:
        raise TrainError(f"{len(train_set)} training windows are fewer than one global batch of {config.batch_size * world}")
    total, limit = config.step_limit(steps_per_epoch, feed.steps_of_epochs(config.epochs or 1))
    if config.lr_schedule == "cosine" and config.lr_decay_steps is None:
        config.lr_decay_steps = total  # fixed now: a resumed run keeps this schedule
    scheduler = make_scheduler(optimizer, config, start=step)
    meta = {"data": str(data), "data_fingerprint": store.fingerprint, "preset": preset, "channels": channels,
            "config": config.to_dict(), "world_size": world, "torch": torch.__version__}
    if initialised is not None:
        meta["initialised_from"] = initialised
    steps = feed(step)
    state = None
    # every check has passed: only now is the run folder touched
    fresh_run, existed = not resume, out.is_dir()
    if rank == 0:
        if fresh_run and overwrite and out.exists():
            shutil.rmtree(out)
        out.mkdir(parents=True, exist_ok=True)
    history = out / "history.jsonl"
    grid_dict = {"rows": grid.rows, "cols": grid.cols, "resolution": grid.resolution}

    def checkpoint_dict() -> dict:
        return {"channels": channels, "anchors": anchors.to_dict(), "grid": grid_dict}

    def run_summary() -> dict:
        return {"steps": step, "frames": frames_seen, "wall_s": round(wall_before + time.perf_counter() - t0, 1),
                "world_size": world, "config": config.to_dict()}

    def save() -> None:
        if config.bptt == "stateful":  # every process its own lanes' state
            save_carry(carry_path(out, rank), step, state)
        if rank != 0:
            return
        summary = run_summary()
        save_checkpoint(out / "model.pt", model, channels=channels, anchors=anchors, grid=grid_dict,
                        data_fingerprint=store.fingerprint, train=summary)
        with replacing(out / "train_config.json") as tmp:
            tmp.write_text(json.dumps(meta, indent=2) + "\n")
        save_last(last, model, optimizer, step, frames_seen, summary["wall_s"])

    def save_best(ap: dict) -> None:
        """``best.pt``: the weights of the best val AP so far (against the truth where the store
        has it, else the labels), for keeping the best point of a curve that falls later."""
        save_checkpoint(out / "best.pt", model, channels=channels, anchors=anchors, grid=grid_dict,
                        data_fingerprint=store.fingerprint, train={**run_summary(), "val_ap": ap}, config_json=False)

    t0 = time.perf_counter()
    last_loss, val = None, None
    best_ap = best_val_ap(history) if resume else None
    try:
        while step < total:
            epoch, batch, fresh, scored_from, ends_epoch = next(steps)
            if fresh:
                state = None
            elif resume and state is None:  # a resume inside a sequence: the state it stopped with
                state = load_carry(carry_path(out, rank), step)
            tick = time.perf_counter()
            last_loss, parts, state = _train_step(net, optimizer, scheduler, batch, config, step, state, scored_from)
            state = detach_state(state) if config.bptt == "stateful" else None
            step += 1
            frames_done = batch["x"].shape[0] * batch["x"].shape[1] * world
            frames_seen += frames_done
            rate = frames_done / max(time.perf_counter() - tick, 1e-9)
            if rank == 0:
                append_row(history, {"step": step, "epoch": epoch, "loss": last_loss, **parts, "frames_per_s": round(rate, 2),
                                     **({"window": batch["x"].shape[1]} if config.bptt == "stateful" else {})})
                if progress:
                    progress({"step": step, "total": total, "limit": limit, "epoch": epoch, "loss": last_loss,
                              "frames_per_s": rate})
            if rank == 0 and config.val_ap_every and step % config.val_ap_every == 0 and store.split("val"):
                ap = validation_ap(model, checkpoint_dict(), store)
                append_row(history, {"step": step, "epoch": epoch, "val_ap": ap})
                score = deciding_ap(ap)
                if score is not None and (best_ap is None or score > best_ap):
                    best_ap = score
                    save_best(ap)
            out_of_time = config.max_minutes is not None and (time.perf_counter() - t0) / 60 >= config.max_minutes
            if out_of_time:
                total = step
            if ends_epoch or step >= total:
                val = validation_losses(model, val_set, config.loss_of, config.val_windows) if rank == 0 else None
                if rank == 0 and val is not None:
                    append_row(history, {"step": step, "epoch": epoch, "validation": val})
                save()
            elif step % config.checkpoint_every == 0:
                save()
    except BaseException:
        # a fresh run that never reached a checkpoint cannot be resumed: leave nothing behind
        if rank == 0 and fresh_run and not last.exists():
            shutil.rmtree(out, ignore_errors=True)
            if existed:  # the folder was there (empty, or replaced by --overwrite): leave it empty
                out.mkdir(parents=True, exist_ok=True)
        raise
    wall = wall_before + time.perf_counter() - t0
    if config.max_minutes is not None and step < config.step_limit(steps_per_epoch, feed.steps_of_epochs(config.epochs or 1))[0]:
        limit = f"--max-minutes {config.max_minutes:g}, at step {step}"
    return {"steps": step, "frames": frames_seen, "wall_s": wall, "loss": last_loss, "validation": val,
            "limit": limit, "model": str(out / "model.pt")}
