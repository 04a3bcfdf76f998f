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

