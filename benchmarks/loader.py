"""The torch loader: ``DogmaWindows`` items through a ``DataLoader``, 0 and 2 worker processes,
beside reading the same raw zarr arrays directly.

The store ``/tmp/benchmark-small.zarr`` (or ``DOGMA_BENCH_STORE``; else one sequence of
``datasets/benchmark-small.toml`` built here), train split, windows of 8 frames every 8 frames, a
fixed sample of windows in a seeded random order. Measured, on the same windows:

- the baseline: ``store.group(seq)["dogma"][a:b]`` (float16, as stored), nothing else;
- ``DataLoader(DogmaWindows(...), batch_size=1, collate_fn=collate_windows)`` with
  ``num_workers=0`` and ``2``: each item is the 7 channels as float32, the label cells and the
  label boxes of the window (worker start-up included in the 2-worker time).

Windows/s and MB/s: of the stored DOGMa bytes read (float16, the same for every path, so the
rates compare) and, for the loader, of the bytes it delivers (float32 ``x`` + cells + boxes).
Every window is read once before timing, so all three paths read from the page cache. A
breakdown of one item's time (DOGMa slice + cast, label cells, label box table) is printed.
No target: the store benchmark compares the loader with what a training step consumes.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch.utils.data import DataLoader

from benchmarks.models import WINDOW, benchmark_store, split_with_windows
from dogma_bench.store.torch_dataset import DogmaWindows, collate_windows


def _loader_pass(ds, picks, workers: int) -> tuple[float, int]:
    loader = DataLoader(ds, batch_size=1, sampler=picks, num_workers=workers, collate_fn=collate_windows)
    delivered = 0
    t0 = time.perf_counter()
    for batch in loader:
        delivered += batch["x"].nbytes + batch["cells"].nbytes + sum(b.nbytes for b in batch["boxes"])
    return time.perf_counter() - t0, delivered


def _breakdown(store, ds, picks) -> dict:
    """Where a 0-worker item's time goes: the DOGMa slice + float32 cast, the label cells, and the
    label box table (read once per sequence by each dataset copy, then filtered per window)."""
    parts = {"dogma_slice_and_float32": 0.0, "label_cells": 0.0, "label_box_table": 0.0}
    seen = set()
    for i in picks:
        seq, start = ds.items[i]
        t0 = time.perf_counter()
        store.group(seq)["dogma"][start : start + WINDOW][:, ds.channel_index].astype(np.float32)
        t1 = time.perf_counter()
        np.asarray(store.label_cells(seq, slice(start, start + WINDOW)))
        t2 = time.perf_counter()
        if seq not in seen:
            store.label_boxes(seq)
            seen.add(seq)
        t3 = time.perf_counter()
        for key, dt in zip(parts, (t1 - t0, t2 - t1, t3 - t2)):
            parts[key] += dt
    out = {k: round(1e3 * v / len(picks), 2) for k, v in parts.items()}
    out["sequences_among_windows"] = len(seen)
    return out


def run(quick: bool = False) -> dict:
    with benchmark_store() as (path, real):
        from dogma_bench.store import open_store

        store = open_store(path)
        split = split_with_windows(store)
        ds = DogmaWindows(path, split, window=WINDOW, stride=WINDOW)
        n = min(len(ds), 24 if quick else 200)
        picks = np.random.default_rng(0).choice(len(ds), size=n, replace=False).tolist()
        for i in picks:  # into the page cache (and the box tables into nothing: a fresh dataset per path)
            seq, start = ds.items[i]
            store.group(seq)["dogma"][start : start + WINDOW]
        stored = 0
        t0 = time.perf_counter()
        for i in picks:
            seq, start = ds.items[i]
            stored += store.group(seq)["dogma"][start : start + WINDOW].nbytes
        raw_s = time.perf_counter() - t0
        result = {"store": path if real else "one sequence of datasets/benchmark-small.toml (built here)",
                  "real_store": real, "split": split, "window": WINDOW, "windows": n,
                  "stored_mb_per_window": round(stored / n / 1e6, 3),
                  "raw_zarr": {"windows_per_s": round(n / raw_s, 1), "mb_per_s": round(stored / raw_s / 1e6, 1)}}
        for workers in (0, 2):
            fresh = DogmaWindows(path, split, window=WINDOW, stride=WINDOW)
            seconds, delivered = _loader_pass(fresh, picks, workers)
            result[f"loader_{workers}_workers"] = {
                "windows_per_s": round(n / seconds, 1), "mb_per_s": round(stored / seconds / 1e6, 1),
                "delivered_mb_per_s": round(delivered / seconds / 1e6, 1),
                "fraction_of_raw": round(raw_s / seconds, 3)}
        result["delivered_mb_per_window"] = round(delivered / n / 1e6, 3)
        result["item_breakdown_ms_per_window"] = _breakdown(store, ds, picks)
        result["workers_2_over_0"] = round(result["loader_2_workers"]["windows_per_s"]
                                           / result["loader_0_workers"]["windows_per_s"], 2)
        result["torch_threads"] = torch.get_num_threads()
        result["target"] = "none (reported)"
        result["quick"] = quick
    _print(result)
    return result


def _print(result: dict) -> None:
    from rich.table import Table

    from benchmarks.summary import wide_console

    table = Table(title=f"loader: {result['windows']} windows of {result['window']} frames "
                        f"({result['stored_mb_per_window']} MB stored, {result['delivered_mb_per_window']} MB delivered each)")
    for col in ("path", "windows/s", "MB/s (stored bytes)", "MB/s delivered", "of raw zarr"):
        table.add_column(col, justify="left" if col == "path" else "right")
    raw = result["raw_zarr"]
    table.add_row("raw zarr slices (baseline)", f"{raw['windows_per_s']:.1f}", f"{raw['mb_per_s']:.1f}", "", "1.00")
    for workers in (0, 2):
        r = result[f"loader_{workers}_workers"]
        table.add_row(f"DataLoader, {workers} workers", f"{r['windows_per_s']:.1f}", f"{r['mb_per_s']:.1f}",
                      f"{r['delivered_mb_per_s']:.1f}", f"{r['fraction_of_raw']:.2f}")
    wide_console(130).print(table)
    b = result["item_breakdown_ms_per_window"]
    print(f"one item, ms: DOGMa slice + float32 {b['dogma_slice_and_float32']}, label cells {b['label_cells']}, "
          f"label box table {b['label_box_table']} (read once per sequence; {b['sequences_among_windows']} sequences "
          f"among the {result['windows']} windows)")
