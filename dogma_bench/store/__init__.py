"""The data set store: a chunked Zarr v3 group of DOGMa sequences, truth and labels."""

from dogma_bench.store.build import BuildResult, build_store, make_splits, sequence_seed
from dogma_bench.store.format import FORMAT_NAME, FORMAT_VERSION, StoreError, check_sequence_id, sequence_id
from dogma_bench.store.read import Store, is_store, open_store

__all__ = [
    "BuildResult",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "Store",
    "StoreError",
    "build_store",
    "check_sequence_id",
    "is_store",
    "make_splits",
    "open_store",
    "sequence_id",
    "sequence_seed",
]
