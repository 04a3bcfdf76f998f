"""Rerun recordings of store sequences (``dogma-bench view``); see ``docs/viewer.md``."""

from dogma_bench.viz.rerun_log import (
    ViewError,
    box_strips,
    log_sequence,
    parse_frames,
    spawn_recording,
    to_pixels,
    write_recording,
    write_recording_with_summary,
)

__all__ = ["ViewError", "box_strips", "log_sequence", "parse_frames", "spawn_recording", "to_pixels", "write_recording",
           "write_recording_with_summary"]
