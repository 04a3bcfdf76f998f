"""The DOGMa: inverse sensor model and filter step, at the small and the paper scale.

Per step, on all of this machine's cores: the compiled filter (``DogmaFilter``) and the
straightforward NumPy form of the same step (``NumpyDogmaFilter``: argsort, ``np.add.at``),
side by side on the same measurement grids of a simulated scene, and the ratio to a
memory-bandwidth bound measured in the same run: the bytes any implementation of the step must
move (read and write every particle once, write the births, read the measurement, read and
write the free mass, write the 7-channel state) divided by the measured copy bandwidth.
Targets (issue 3): small <= 15 ms per step; paper scale (901 x 901, 2e6 particles, 2e5 births)
<= 150 ms per step.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from dogma_bench.dogma import DogmaFilter, measurement_grid, params_for_preset
from dogma_bench.dogma.reference import NumpyDogmaFilter
from dogma_bench.grid import preset
from dogma_bench.sim import load_recipe, simulate
from pathlib import Path

DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def copy_bandwidth(megabytes: int = 256, repeats: int = 5) -> float:
    """Measured copy bandwidth in bytes/s (read + write counted), best of ``repeats``."""
    src = np.ones(megabytes * 2**20 // 8)
    dst = np.empty_like(src)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.copyto(dst, src)
        best = min(best, time.perf_counter() - t0)
    return 2 * src.nbytes / best


def step_bytes(cells: int, particles: int, births: int) -> int:
    """Bytes one step must move at least (see the module docstring)."""
    particle_state = 16  # x, y, vx, vy as float32
    per_cell = 2 * 8 + 2 * 8 + 7 * 4  # measurement in, free mass in and out, state out
    return 2 * particle_state * particles + particle_state * births + per_cell * cells


def _time_steps(f, grids, dt: float, steps: int) -> float:
    times = []
    for t in range(steps):
        occ, free = grids[t % len(grids)]
        t0 = time.perf_counter()
        f.step(occ, free, dt)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def measure_scale(name: str, recipe: str, steps: int, numpy_steps: int, bandwidth: float) -> dict:
    grid = preset(name)
    params = params_for_preset(name)
    seq = simulate(load_recipe(DATASETS / recipe), seed=0, frames=6)
    t0 = time.perf_counter()
    grids = [measurement_grid(seq.scan(t), grid) for t in range(seq.frames)]
    ism_ms = 1e3 * (time.perf_counter() - t0) / seq.frames
    fast = DogmaFilter(grid, params, seed=0)
    for occ, free in grids:  # compile, warm up, and fill the particle set
        fast.step(occ, free, seq.dt)
    fast_ms = 1e3 * _time_steps(fast, grids, seq.dt, steps)
    ref = NumpyDogmaFilter(grid, params, seed=0)
    for occ, free in grids[:2]:
        ref.step(occ, free, seq.dt)
    ref_ms = 1e3 * _time_steps(ref, grids, seq.dt, numpy_steps)
    moved = step_bytes(grid.rows * grid.cols, params.particles, params.birth_particles)
    bound_ms = 1e3 * moved / bandwidth
    return {
        "grid": f"{grid.rows}x{grid.cols} @ {grid.resolution} m",
        "particles": params.particles,
        "birth_particles": params.birth_particles,
        "filter_ms_per_step": round(fast_ms, 2),
        "numpy_ms_per_step": round(ref_ms, 1),
        "speedup_vs_numpy": round(ref_ms / fast_ms, 1),
        "bandwidth_bound_ms": round(bound_ms, 2),
        "ratio_to_bound": round(fast_ms / bound_ms, 1),
        "measurement_grid_ms_per_frame": round(ism_ms, 1),
    }


def run(quick: bool = False) -> dict:
    bandwidth = copy_bandwidth()
    result = {"threads": numba.get_num_threads(), "copy_bandwidth_GBps": round(bandwidth / 1e9, 2)}
    print(f"DOGMa filter step, {numba.get_num_threads()} threads; copy bandwidth {bandwidth / 1e9:.1f} GB/s")
    for name, recipe, steps, numpy_steps in (("small", "small.toml", 10 if quick else 50, 2 if quick else 5),
                                              ("paper", "paper.toml", 4 if quick else 20, 1 if quick else 3)):
        r = measure_scale(name, recipe, steps, numpy_steps, bandwidth)
        result[name] = r
        print(f"  {name:5s} {r['grid']:>18s}, {r['particles']:>9,d} particles, {r['birth_particles']:>7,d} births: "
              f"filter {r['filter_ms_per_step']:7.2f} ms/step | NumPy {r['numpy_ms_per_step']:8.1f} ms "
              f"({r['speedup_vs_numpy']:.0f}x) | bandwidth bound {r['bandwidth_bound_ms']:.2f} ms "
              f"(x{r['ratio_to_bound']:.1f}) | measurement grid {r['measurement_grid_ms_per_frame']:.1f} ms/frame")
    result["target"] = "small <= 15 ms/step; paper <= 150 ms/step"
    return result
