"""Helpers shared by the benchmark modules."""

from __future__ import annotations

import os


def on_one_core(measure, *args, **kwargs) -> dict:
    """Run ``measure`` with this process pinned to its first CPU; the result notes one core."""
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if cpus:
        os.sched_setaffinity(0, {min(cpus)})
    try:
        result = measure(*args, **kwargs)
    finally:
        if cpus:
            os.sched_setaffinity(0, cpus)
    result["machine"] = {"cores_used": 1}
    return result
