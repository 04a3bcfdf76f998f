"""The memory a command may use on an input, checked from the input's metadata before allocating.

A hostile or damaged file can state any size (a grid of 10⁶ × 10⁶ cells, 10⁹ input channels,
10⁷ boxes in one frame). Every reader that allocates from a stated size calls :func:`check_budget`
first, so that such a file is refused with one message instead of exhausting the machine.

The budget is :data:`DEFAULT_MEMORY_BUDGET` bytes, or the environment variable
``DOGMA_BENCH_MEMORY_BUDGET`` (bytes, or with a suffix K, M, G, T: ``16G``) where it is set.
"""

from __future__ import annotations

import os
import re

from dogma_bench.errors import DogmaBenchError

__all__ = ["DEFAULT_MEMORY_BUDGET", "ENV_VAR", "ResourceLimitError", "memory_budget", "check_budget", "human_bytes"]

#: bytes one command may allocate for one input: 8 GiB, a third of the 24 GiB machines it is made on
DEFAULT_MEMORY_BUDGET = 8 << 30
ENV_VAR = "DOGMA_BENCH_MEMORY_BUDGET"
_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*([KMGT]?)i?B?\s*$", re.IGNORECASE)
_UNITS = {"": 1, "K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}


class ResourceLimitError(DogmaBenchError, ValueError):
    """An input states a size whose memory would exceed the command's budget."""


def human_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if abs(n) < 1024 or unit == "TiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def memory_budget() -> int:
    """The budget in bytes (environment variable ``DOGMA_BENCH_MEMORY_BUDGET`` or the default)."""
    raw = os.environ.get(ENV_VAR)
    if raw is None or not raw.strip():
        return DEFAULT_MEMORY_BUDGET
    match = _SIZE.match(raw)
    if not match:
        raise ResourceLimitError(f"{ENV_VAR}={raw!r} is not a size; give bytes or a number with K, M, G or T (e.g. 16G)")
    return int(float(match.group(1)) * _UNITS[match.group(2).upper()])


def check_budget(nbytes: float, what: str, hint: str = "") -> None:
    """Raise :class:`ResourceLimitError` when ``nbytes`` (what ``what`` would allocate) exceeds the budget.

    ``what`` names the input and the stated size (``"store 'x.zarr': a grid of 1000000 × 1000000
    cells"``); ``hint`` says what to do, after the default advice of raising the budget.
    """
    budget = memory_budget()
    if not nbytes <= budget:  # also refuses NaN
        advice = f"; {hint}" if hint else ""
        raise ResourceLimitError(f"{what} needs {human_bytes(float(nbytes))}, more than the memory budget of "
                                 f"{human_bytes(budget)}{advice} (or raise {ENV_VAR}, e.g. {ENV_VAR}=32G)")
