"""Automatic label generation from whole DOGMa sequences (docs/labels.md)."""

from dogma_bench.labels.boxes import BoxRule, frame_boxes
from dogma_bench.labels.cells import CellRule, label_cells, naive_cells, occupancy_probability
from dogma_bench.labels.generate import LabelParams, generate_labels
from dogma_bench.labels.quality import box_quality, cell_scores
from dogma_bench.labels.tracks import TrackRule, label_tracks

__all__ = ["BoxRule", "CellRule", "LabelParams", "TrackRule", "box_quality", "cell_scores", "frame_boxes", "generate_labels",
           "label_cells", "naive_cells", "occupancy_probability", "label_tracks"]
