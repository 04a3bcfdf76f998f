"""What each optimiser step trains on: the order of the windows, or the walk through whole
sequences of stateful training; and the input withheld (both drawn from the run's seed).

``bptt="windows"``: epoch ``e`` is one permutation of the windows drawn from ``(seed, e)``, dealt
to the processes batch by batch (:func:`epoch_indices`).

``bptt="stateful"``: epoch ``e`` is one permutation of the train sequences drawn from
``(seed, e)``, cut into groups of ``W · batch_size`` (the sequences played side by side; a
remainder smaller than a group waits for a later epoch). A group runs from frame 0 to the end of
its shortest sequence in consecutive windows, the first ``burn_in + window_at(step)`` frames long
(its first ``burn_in`` frames unscored), the others ``window_at(step)`` (the last one what is
left), so each step is one window of every lane (:func:`stateful_epoch`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from dogma_bench.train.config import TrainConfig

__all__ = ["Chunk", "detach_state", "epoch_indices", "stateful_epoch", "stateful_epochs_from", "withhold_input"]


def epoch_indices(config: TrainConfig, windows: int, epoch: int, in_epoch: int, steps_per_epoch: int, rank: int,
                  world: int) -> list[int]:
    """This process's window indices for the rest of ``epoch`` from its step ``in_epoch``: one
    permutation of the ``windows`` per ``(seed, epoch)``, dealt to the processes batch by batch."""
    order = np.random.default_rng([config.seed, epoch]).permutation(windows)
    order = order[: steps_per_epoch * config.batch_size * world].reshape(steps_per_epoch, world, config.batch_size)
    return order[in_epoch:, rank].reshape(-1).tolist()


@dataclass(frozen=True)
class Chunk:
    """One step of stateful training: frames ``start … start + length − 1`` of the sequences
    ``lanes`` (indices into the split, ``W · batch_size`` of them), scored from frame
    ``scored_from`` of the chunk on; ``fresh``: the lanes start from a zero state."""

    epoch: int
    lanes: tuple[int, ...]
    start: int
    length: int
    scored_from: int

    @property
    def fresh(self) -> bool:
        return self.start == 0


def stateful_epoch(config: TrainConfig, lengths: list[int], epoch: int, first_step: int, world: int) -> list[Chunk]:
    """The steps of ``epoch`` (which starts at optimiser step ``first_step``) for sequences of ``lengths`` frames."""
    group = config.batch_size * world
    order = np.random.default_rng([config.seed, epoch]).permutation(len(lengths)).tolist()
    steps: list[Chunk] = []
    for g in range(len(order) // group):
        lanes = tuple(order[g * group : (g + 1) * group])
        frames = min(lengths[i] for i in lanes)
        start = 0
        while start < frames:
            window = config.window_at(first_step + len(steps))
            burn = config.burn_in if start == 0 else 0
            length = min(burn + window, frames - start)
            if length <= burn:  # a sequence shorter than its burn-in: nothing left to score
                break
            steps.append(Chunk(epoch, lanes, start, length, burn))
            start += length
    return steps


def stateful_epochs_from(config: TrainConfig, lengths: list[int], world: int, step: int, epoch: int = 0,
                         first_step: int = 0):
    """Yield ``(epoch, first_step, chunks)`` from the epoch that holds optimiser step ``step`` on."""
    while True:
        chunks = stateful_epoch(config, lengths, epoch, first_step, world)
        if not chunks:
            raise ValueError("no sequence group has a frame to score")
        if first_step + len(chunks) > step:
            yield epoch, first_step, chunks
        epoch, first_step = epoch + 1, first_step + len(chunks)


def detach_state(state: Any) -> Any:
    """The recurrent state without its graph: gradients of the next window stop at its first frame."""
    if state is None:
        return None
    if isinstance(state, torch.Tensor):
        return state.detach()
    if isinstance(state, dict):
        return {k: detach_state(v) for k, v in state.items()}
    return type(state)(detach_state(v) for v in state)


def withhold_input(x: torch.Tensor, channels: tuple[str, ...], config: TrainConfig, key: list[int],
                   scored_from: int = 0) -> torch.Tensor:
    """``x`` ``[T, C, r, c]`` with, at chance ``withhold_rate`` (drawn from ``key``), the input of
    ``withhold_frames`` frames in a row (among the scored frames after the first) withheld.

    Withheld cells read as never observed: both masses 0, velocities and their covariance 0, the
    velocity variances the largest of that frame (the least certain the filter gives).
    """
    if config.withhold_rate <= 0:
        return x
    rng = np.random.default_rng([config.seed, 7, *key])
    T = x.shape[0]
    first = max(scored_from, 1)
    if rng.random() >= config.withhold_rate or first >= T:
        return x
    t0 = int(rng.integers(first, T))
    t1 = min(T, t0 + config.withhold_frames)
    rows, cols = slice(None), slice(None)
    if config.withhold_region == "square":
        side = max(1, min(x.shape[-2:]) // 2)
        r0, c0 = int(rng.integers(0, x.shape[-2] - side + 1)), int(rng.integers(0, x.shape[-1] - side + 1))
        rows, cols = slice(r0, r0 + side), slice(c0, c0 + side)
    x = x.clone()
    for c, name in enumerate(channels):
        part = x[t0:t1, c, rows, cols]
        if name.startswith("var_"):
            part.copy_(x[t0:t1, c].amax(dim=(-2, -1), keepdim=True).expand_as(part))
        else:
            part.zero_()
    return x
