"""Tables (pandas DataFrames) as groups of 1-D Zarr arrays, one per column."""

from __future__ import annotations

import numpy as np
import pandas as pd
import zarr
from zarr.codecs import ZstdCodec

from dogma_bench.store.format import CLASS_NAMES

__all__ = ["write_table", "read_table", "table_arrays"]


def table_arrays(df: pd.DataFrame, columns: dict[str, str]) -> dict[str, np.ndarray]:
    """The on-disk columns of ``df``: every column of ``columns`` in its dtype (``cls`` as codes)."""
    out = {}
    for name, dtype in columns.items():
        if name == "cls":
            values = pd.Categorical(df[name], categories=CLASS_NAMES) if len(df) else pd.Categorical([], categories=CLASS_NAMES)
            if len(df) and (values.codes < 0).any():
                raise ValueError(f"unknown classes in column 'cls': {sorted(set(df[name]) - set(CLASS_NAMES))}")
            out[name] = np.asarray(values.codes, dtype=dtype)
        else:
            out[name] = np.asarray(df[name] if len(df) else [], dtype=dtype)
    return out


def write_table(parent: zarr.Group, name: str, df: pd.DataFrame, columns: dict[str, str]) -> dict[str, np.ndarray]:
    """Write ``df`` as group ``name`` under ``parent``; returns the arrays written."""
    group = parent.require_group(name)
    arrays = table_arrays(df, columns)
    for col, values in arrays.items():
        attrs = {"categories": list(CLASS_NAMES)} if col == "cls" else {}
        group.create_array(
            col, data=values, chunks=(max(1, len(values)),), compressors=ZstdCodec(level=3),
            dimension_names=["row"], attributes=attrs, overwrite=True,
        )
    group.attrs["columns"] = list(columns)
    return arrays


def read_table(group: zarr.Group, blame: tuple[str, str] = ("", "")) -> pd.DataFrame:
    """Read a table group back into a DataFrame (``cls`` as a categorical of the class names);
    a damaged column is a ``DamagedFileError`` naming its file (``blame``: whose and what to do)."""
    from dogma_bench import damage

    from dogma_bench.limits import check_budget

    columns = group.attrs.get("columns")
    if not isinstance(columns, list) or not all(isinstance(c, str) for c in columns):
        raise damage.DamagedFileError(f"{damage.file_of(group)}{' of ' + blame[0] if blame[0] else ''}: its 'columns' "
                                      f"attribute is not a list of column names; {blame[1] or 'rebuild it'}")
    arrays = {col: damage.node(group, col, *blame) for col in columns}
    stated = sum(a.dtype.itemsize * int(np.prod(a.shape, dtype=np.float64)) for a in arrays.values())
    check_budget(stated, f"{blame[0] or 'a table'}: table {group.path!r} of {max((a.shape[0] for a in arrays.values() if a.shape), default=0)} rows",
                 blame[1])
    data = {}
    for col in columns:
        values = damage.read(arrays[col], Ellipsis, *blame)
        if col == "cls":
            values = pd.Categorical.from_codes(values.astype(np.int64), categories=group[col].attrs["categories"])
        data[col] = values
    return pd.DataFrame(data, columns=columns)
