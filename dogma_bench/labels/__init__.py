"""Automatic label generation from whole DOGMa sequences (work in progress: the cell labels)."""

from dogma_bench.labels.cells import CellRule, label_cells, naive_cells, occupancy_probability
from dogma_bench.labels.quality import cell_scores

__all__ = ["CellRule", "cell_scores", "label_cells", "naive_cells", "occupancy_probability"]
