"""Zarr's read settings for reading many chunks in a row (scoring a split: ``evaluate`` and
``score_prediction_set``, which ``leaderboard add`` calls alone, run under them).

A split is many small chunks (``docs/store-format.md``: 10 frames of one array, or of one DOGMa
channel, per chunk; stores written before 2026-12-24 one frame per chunk), and zarr's default of 10 chunk reads in flight with one chunk per decode batch spends
more time per chunk in its own machinery than in decompression: 0.4 ms per 37 KB cell chunk.
With 64 in flight and 100 chunks per batch the same reads take half the time (measured on the
test split of benchmark-small: 2 000 cell chunks 1.6 s -> 0.7 s, 1 000 DOGMa chunks 1.2 s ->
1.0 s, 2 cores, on one-frame chunks). Only how zarr schedules its reads changes, not what is read.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import zarr

__all__ = ["BULK_READ_SETTINGS", "bulk_reads"]

#: zarr config keys and values for bulk reads
BULK_READ_SETTINGS = {"async.concurrency": 64, "codec_pipeline.batch_size": 100}


@contextlib.contextmanager
def bulk_reads() -> Iterator[None]:
    """Within the block, zarr reads with :data:`BULK_READ_SETTINGS`; the previous settings after it."""
    with zarr.config.set(BULK_READ_SETTINGS):
        yield
