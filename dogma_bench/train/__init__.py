"""Training: the loop (truncated BPTT, Adam, checkpoints, resume) and DDP under torchrun."""

from dogma_bench.train.config import TrainConfig, TrainError, preset_for_grid
from dogma_bench.train.loop import train

__all__ = ["TrainConfig", "TrainError", "preset_for_grid", "train"]
