"""Training: the loop (truncated BPTT, Adam, checkpoints, resume) and DDP under torchrun."""

from dogma_bench.train.loop import TrainConfig, TrainError, preset_for_grid, train

__all__ = ["TrainConfig", "TrainError", "preset_for_grid", "train"]
