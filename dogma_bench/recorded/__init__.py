"""Recorded drives: laser sweeps with poses (and, where the layout has them, human-made boxes)
through the same sensor model, filter and labels as the simulator (docs/recorded.md)."""

from dogma_bench.recorded.recording import ImportResult, Recording, write_recordings
from dogma_bench.recorded.scan import ScanConfig, points_to_scan

__all__ = ["ImportResult", "Recording", "ScanConfig", "points_to_scan", "write_recordings"]
