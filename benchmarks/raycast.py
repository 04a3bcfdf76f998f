"""Ray casting: one frame of the paper rig against 60 road users and 300 static segments.

The paper rig is four VLP-16 (1800 beams x 16 layers each) and one IBEO LUX (401 x 4):
116,804 beams per frame. Measured: ``scan_frame`` (polar z-buffer cast + per-layer noise and
dropout) against a plain per-beam loop (every beam of every layer against every segment,
vectorised over segments in NumPy), in the same run, on one core.
Target (issue 2): <= 10 ms per frame and >= 100x the loop.
"""

from __future__ import annotations

import time

import numpy as np

from benchmarks._util import on_one_core

from dogma_bench.geometry import box_corners, polygon_segments
from dogma_bench.sim.layout import generate_layout
from dogma_bench.sim.raycast import cast_rays_reference
from dogma_bench.sim.recipe import Recipe
from dogma_bench.sim.sensors import build_rig, scan_frame, true_ranges

STATIC_SEGMENTS = 300
AGENTS = {"pedestrian": 40, "cyclist": 10, "car": 10}


def benchmark_world(seed: int = 0):
    """Exactly 300 static segments of a simulated street and 60 non-overlapping road users."""
    rng = np.random.default_rng(seed)
    recipe = Recipe.from_dict({"scene": {"half_size": 60.0, "structure_density": 2.0}})
    world = generate_layout(recipe.scene, rng, 4.6, 1.9, ego_parked=True)
    static = world.segments()
    if len(static) >= STATIC_SEGMENTS:  # keep the nearest, which occlude the most
        mid = 0.5 * (static[:, :2] + static[:, 2:])
        static = static[np.argsort(np.hypot(mid[:, 0], mid[:, 1]), kind="stable")[:STATIC_SEGMENTS]]
    else:
        raise RuntimeError(f"layout has only {len(static)} static segments")
    sizes = {"pedestrian": (0.55, 0.4), "cyclist": (0.65, 1.75), "car": (1.8, 4.4)}
    boxes = []
    for cls, n in AGENTS.items():
        w, l = sizes[cls]
        placed = 0
        while placed < n:
            x, y = rng.uniform(-35, 35, 2)
            corners = box_corners(x, y, w, l, rng.uniform(-np.pi, np.pi))
            if np.hypot(x, y) < 4 or any(np.linalg.norm(corners.mean(0) - b.mean(0)) < 5 for b in boxes):
                continue
            boxes.append(corners)
            placed += 1
    agents = np.concatenate([polygon_segments(b) for b in boxes])
    return np.concatenate([static, agents])


def run(quick: bool = False) -> dict:
    """One core: the process is pinned to its first CPU while it measures."""
    return on_one_core(_measure, quick)


def _measure(quick: bool) -> dict:
    rig = build_rig(Recipe().rig, 4.6, 1.9)
    ego = np.zeros(3)
    segments = benchmark_world()
    beams = sum(s.layers * s.beams for s in rig.sensors)
    rng = np.random.default_rng(0)
    scan_frame(rig, ego, segments, rng)  # compile (numba caches to disk) and warm up

    repeats = 20 if quick else 200
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        scan_frame(rig, ego, segments, rng)
        times.append(time.perf_counter() - t0)
    frame_ms = 1e3 * float(np.median(times))

    ego_segments = polygon_segments(rig.ego_corners(ego))
    cast_times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for s in rig.sensors:
            true_ranges(rig, s, rig.sensor_pose(s, ego), segments, ego_segments)
        cast_times.append(time.perf_counter() - t0)
    cast_ms = 1e3 * float(np.median(cast_times))

    # the baseline: a plain per-beam loop over every beam of every layer
    t0 = time.perf_counter()
    agree = True
    for s in rig.sensors:
        pose = rig.sensor_pose(s, ego)
        segs = np.concatenate([segments, ego_segments])
        angles = np.tile(pose[2] + s.beam_angles(), s.layers)
        ref = cast_rays_reference(pose[:2], angles, segs, s.max_range)[: s.beams]
        ref[ref >= s.max_range] = np.inf
        fast = true_ranges(rig, s, pose, segments, ego_segments)
        loop_ms_so_far = time.perf_counter()
        same_hits = np.array_equal(np.isinf(ref), np.isinf(fast))
        agree &= same_hits and bool(np.allclose(ref[np.isfinite(ref)], fast[np.isfinite(fast)], atol=1e-9))
        t0 += time.perf_counter() - loop_ms_so_far  # the check is not part of the loop's time
    loop_ms = 1e3 * (time.perf_counter() - t0)
    unique_beams = sum(s.beams for s in rig.sensors)
    loop_unique_ms = loop_ms * unique_beams / beams

    result = {
        "beams_per_frame": beams,
        "segments": int(len(segments)),
        "scan_frame_ms": round(frame_ms, 3),
        "cast_only_ms": round(cast_ms, 3),
        "per_beam_loop_ms": round(loop_ms, 1),
        "speedup_vs_loop": round(loop_ms / frame_ms, 1),
        "unique_2d_beams": unique_beams,
        "per_beam_loop_unique_beams_ms": round(loop_unique_ms, 1),
        "speedup_cast_vs_loop_unique_beams": round(loop_unique_ms / cast_ms, 1),
        "results_agree": agree,
        "target": "<= 10 ms per frame, >= 100x the loop",
    }
    print(f"ray casting, paper rig: {beams} beams x {len(segments)} segments, one core")
    print(f"  scan_frame (cast + noise + dropout): {frame_ms:8.2f} ms/frame (median of {repeats})")
    print(f"  of which the cast alone:             {cast_ms:8.2f} ms/frame")
    print(f"  plain per-beam loop (baseline):      {loop_ms:8.1f} ms/frame")
    print(f"  speed-up: {loop_ms / frame_ms:.0f}x   results agree: {agree}")
    print(f"  like for like on the {unique_beams} distinct 2D beams (layers repeat them): loop "
          f"{loop_unique_ms:.1f} ms vs cast {cast_ms:.2f} ms = {loop_unique_ms / cast_ms:.0f}x")
    return result
