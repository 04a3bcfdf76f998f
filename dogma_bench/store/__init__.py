"""The data set store: a chunked Zarr v3 group of DOGMa sequences, truth and labels.

The store only stores (format, write, read, fingerprint, check, tables, torch dataset); what
fills it is :mod:`dogma_bench.pipeline`.
"""

from dogma_bench.store.format import FORMAT_NAME, FORMAT_VERSION, StoreError, check_sequence_id, sequence_id
from dogma_bench.store.read import Store, is_store, open_store

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Store",
    "StoreError",
    "check_sequence_id",
    "is_store",
    "open_store",
    "sequence_id",
]

# moved to dogma_bench.pipeline (the store no longer runs the pipeline); these names still resolve
_MOVED_TO_PIPELINE = ("BuildResult", "build_store", "make_splits", "sequence_seed")


def __getattr__(name: str):
    if name in _MOVED_TO_PIPELINE:
        import dogma_bench.pipeline

        return getattr(dogma_bench.pipeline, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
