"""Several processes under ``torchrun``: process group set-up and DistributedDataParallel.

``torchrun --standalone --nproc_per_node N -m dogma_bench train ...`` sets ``WORLD_SIZE``, ``RANK`` and the
rendezvous variables; the backend is NCCL on GPUs and gloo on CPUs (how the tests run it).
"""

from __future__ import annotations

import os

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel

__all__ = ["setup", "teardown", "wrap", "world_size"]


def world_size() -> int:
    return int(os.environ.get("WORLD_SIZE", "1"))


def setup() -> tuple[int, int]:
    """Join the process group when launched by torchrun; returns ``(rank, world_size)``."""
    world = world_size()
    if world <= 1:
        return 0, 1
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), dist.get_world_size()


def teardown() -> None:
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def wrap(model: torch.nn.Module) -> torch.nn.Module:
    """DistributedDataParallel around ``model`` in a process group, the model itself otherwise."""
    if dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1:
        return DistributedDataParallel(model)
    return model
