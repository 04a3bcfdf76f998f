"""Numbers for people and for JSON: NaN becomes ``None``, missing values print as a dash.

A metric over nothing (errors with no matched pair, a rate over no objects) is NaN in NumPy;
JSON has no NaN, and a table should show that the value is missing rather than ``nan``.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

__all__ = ["finite_or_none", "format_number", "is_int", "is_number"]


def finite_or_none(value):
    """``value`` made JSON-ready, recursively: non-finite floats become ``None``, NumPy scalars
    Python ones, tuples lists, mapping keys strings; anything else is returned as it is."""
    if isinstance(value, dict):
        return {str(k): finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        if all(type(v) is float for v in value):  # a curve's tolist(): the common case, without a call per item
            return [v if math.isfinite(v) else None for v in value]
        return [finite_or_none(v) for v in value]
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def is_number(value) -> bool:
    """A finite real number (not a bool, not None, not NaN or infinite)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)) and math.isfinite(value)


def is_int(value) -> bool:
    """An integer (not a bool): what a count read from a file must be."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def format_number(value, digits: int, missing: str = "-") -> str:
    """``value`` with ``digits`` decimals, or ``missing`` where it is not a finite number."""
    return f"{value:.{digits}f}" if is_number(value) else missing
