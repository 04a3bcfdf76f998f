"""Training-target encoding: milliseconds per frame at the small preset, beside a direct
shapely computation of the same IoU targets.

Frames with the label-box density of benchmark-small (about 10 boxes of pedestrians, cyclists and
cars per frame, synthetic and seeded); the baseline builds one shapely polygon per (cell,
anchor) pair inside each box and intersects it with the box (timed on one frame).
Target (label issue): <= 20 ms per frame.
"""

from __future__ import annotations

import time

import numpy as np
from shapely.geometry import Polygon

from dogma_bench.anchors import default_anchors
from dogma_bench.grid import preset
from dogma_bench.geometry import box_corners
from dogma_bench.targets import encode


def _frame(rng) -> np.ndarray:
    sizes = np.array([[0.55, 0.4]] * 6 + [[0.65, 1.75]] * 2 + [[1.8, 4.4]] * 2)
    xy = rng.uniform(-17, 17, (len(sizes), 2))
    return np.column_stack([xy, sizes, rng.uniform(-np.pi, np.pi, len(sizes))])


def _shapely_targets(boxes, grid, anchors) -> int:
    table = anchors.table()
    xs, ys = grid.cell_centers()
    pairs = 0
    for b in boxes:
        poly = Polygon(box_corners(*b))
        reach = 0.5 * np.hypot(b[2], b[3])
        near = (np.abs(xs - b[0]) <= reach) & (np.abs(ys - b[1]) <= reach)
        for x, y in zip(xs[near], ys[near]):
            if not poly.contains(Polygon(box_corners(x, y, 0.01, 0.01, 0.0)).centroid):
                continue
            for w, length, yaw in table:
                a = Polygon(box_corners(x, y, w, length, yaw))
                _ = a.intersection(poly).area / a.union(poly).area
                pairs += 1
    return pairs


def run(quick: bool = False) -> dict:
    grid, anchors = preset("small"), default_anchors()
    rng = np.random.default_rng(0)
    frames = [_frame(rng) for _ in range(10 if quick else 50)]
    encode(frames[0], grid, anchors)  # compile
    t0 = time.perf_counter()
    for f in frames:
        encode(f, grid, anchors)
    fast_ms = 1e3 * (time.perf_counter() - t0) / len(frames)
    t0 = time.perf_counter()
    pairs = _shapely_targets(frames[0], grid, anchors)
    slow_ms = 1e3 * (time.perf_counter() - t0)
    result = {"encode_ms_per_frame": round(fast_ms, 2), "shapely_ms_per_frame": round(slow_ms, 1),
              "speedup": round(slow_ms / fast_ms, 1), "anchor_cell_pairs_per_frame": pairs, "target": "<= 20 ms per frame"}
    print(f"targets: encode {fast_ms:.2f} ms per frame (192 x 192 cells, 120 anchors, 10 boxes) vs shapely {slow_ms:.0f} ms "
          f"({pairs} cell-anchor pairs): {slow_ms / fast_ms:.0f}x (target <= 20 ms)")
    return result
