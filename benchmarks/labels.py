"""Label generation speed: frames per second at the small preset, beside a straightforward form.

The compiled rise-and-fall pass plus rectangles and tracks (``generate_labels``) on one
100-frame sequence of ``datasets/small.toml``, against the same cell rule written as a plain
per-cell Python loop over each cell's series (timed on a sample of cells and scaled to the grid).
Target (label issue): >= 200 frames/s.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from dogma_bench.dogma import run_sequence
from dogma_bench.labels import CellRule, generate_labels, label_cells, occupancy_probability
from dogma_bench.sim import load_recipe, simulate

DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def _cell_rule_loop(series: np.ndarray, rule: CellRule) -> np.ndarray:
    """The rule for one cell in plain Python (the baseline)."""
    T = len(series)
    state = [1 if p > rule.occupied else (-1 if p < rule.free else 0) for p in series]
    out = [0] * T
    observed = sum(1 for s in state if s != 0)
    occupied = sum(1 for s in state if s == 1)
    if occupied == 0:
        return np.asarray(out)
    if occupied >= rule.static_share * observed:
        return np.asarray([1 if s == 1 else 0 for s in state])
    kept = [False] * T
    t = 0
    while t < T:
        if state[t] == -1:
            u = t
            while u < T and state[u] == -1:
                u += 1
            if u - t >= rule.min_free_frames:
                for k in range(t, u):
                    kept[k] = True
            t = u
        else:
            t += 1
    t = 0
    while t < T:
        if state[t] != 1:
            t += 1
            continue
        start, end, u = t, t, t + 1
        while u < T and not kept[u]:
            if state[u] == 1:
                end = u
            u += 1
        k = start - 1
        while k >= 0 and not kept[k] and state[k] != 1:
            k -= 1
        before = k >= 0 and kept[k]
        after = u < T and kept[u]
        for k in range(start, end + 1):
            if state[k] == 1:
                out[k] = 2 if (before or after) else 1
        t = u
    return np.asarray(out)


def run(quick: bool = False) -> dict:
    recipe = load_recipe(DATASETS / "small.toml")
    seq = simulate(recipe, seed=0, frames=40 if quick else 100)
    dogma = run_sequence(seq, progress=False).astype(np.float16)
    generate_labels(dogma[:5], seq.grid, seq.dt)  # compile
    t0 = time.perf_counter()
    cells, boxes = generate_labels(dogma, seq.grid, seq.dt)
    fast_s = time.perf_counter() - t0
    p = occupancy_probability(dogma)
    rule = CellRule()
    flat = p.reshape(p.shape[0], -1)
    rng = np.random.default_rng(0)
    sample = rng.choice(flat.shape[1], size=500 if quick else 2000, replace=False)
    t0 = time.perf_counter()
    loop = np.stack([_cell_rule_loop(flat[:, c], rule) for c in sample], axis=1)
    loop_s = (time.perf_counter() - t0) * flat.shape[1] / len(sample)
    same = bool(np.array_equal(loop, label_cells(p, rule).reshape(p.shape[0], -1)[:, sample]))
    frames = dogma.shape[0]
    result = {"frames": frames, "labels_frames_per_s": round(frames / fast_s, 1), "cell_rule_loop_frames_per_s": round(frames / loop_s, 2),
              "speedup_vs_loop_cell_rule": round(loop_s / fast_s, 1), "loop_agrees": same, "label_boxes": int(len(boxes)),
              "target": ">= 200 frames/s"}
    print(f"labels: {result['labels_frames_per_s']} frames/s (cells + rectangles + tracks, small preset); "
          f"the cell rule alone as a per-cell Python loop: {result['cell_rule_loop_frames_per_s']} frames/s "
          f"({result['speedup_vs_loop_cell_rule']}x slower than the whole label generation); same labels: {same}")
    return result
