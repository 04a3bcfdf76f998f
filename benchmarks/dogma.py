"""The DOGMa: inverse sensor model and filter step, at the small and the paper scale.

Per step, on all of this machine's cores: the compiled filter (``DogmaFilter``) and the
straightforward NumPy form of the same step (``NumpyDogmaFilter``: argsort, ``np.add.at``),
side by side on the same measurement grids of a simulated scene, and the ratio to a
memory-bandwidth bound measured in the same run: the bytes any implementation of the step must
move (read and write every particle once, write the births, read the measurement, read and
write the free mass, write the 7-channel state) divided by the measured copy bandwidth.
Targets (issue 3): small <= 15 ms per step; paper scale (901 x 901, 2e6 particles, 2e5 births)
<= 150 ms per step; issue 18: filter <= 8 / 50 ms, sensor model <= 3 / 25 ms per frame.

The sensor model is measured beside its original per-frame form (``measurement_grid_reference``,
the same arrays bit for bit), the filter with each normal generator (``box-muller``, the small
preset's default; ``inverse-cdf``; ``box-muller-simd``, the paper preset's default), and the
parallel counting sort beside the sequential one, all in one run; earlier code beside today's:
``python -m benchmarks.versus --rev <commit>``;
per-stage times of the step come from ``DogmaFilter.stage_times`` (wall and process CPU time: on a
shared machine the CPU time, divided by the threads, is the steadier figure). Every scale records
the 1-minute load average it ran under.
"""

from __future__ import annotations

import time

import numba
import numpy as np

import os

from dogma_bench.dogma import DogmaFilter, kernels, measurement_grid, params_for_preset
from dogma_bench.dogma.params import NORMALS
from dogma_bench.dogma.sensor_model import measurement_grid_reference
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


def _time_steps(f, grids, dt: float, steps: int) -> tuple[float, float]:
    """Median wall and mean process CPU seconds per step."""
    times = []
    c0 = time.process_time()
    for t in range(steps):
        occ, free = grids[t % len(grids)]
        t0 = time.perf_counter()
        f.step(occ, free, dt)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), (time.process_time() - c0) / steps


def _time_calls(fn, repeats: int) -> tuple[float, float]:
    """Median wall and mean process CPU milliseconds of ``fn()``."""
    times = []
    c0 = time.process_time()
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), 1e3 * (time.process_time() - c0) / repeats


def measure_ism(grid, seq, repeats: int) -> dict:
    """The measurement grid of one frame: today's coverage-table form (warm) beside the original
    per-frame form, interleaved so that both see the same load."""
    scans = [seq.scan(t) for t in range(seq.frames)]
    for t in range(3):  # the table is built on the geometry's second sight
        measurement_grid(scans[t % len(scans)], grid)
    measurement_grid_reference(scans[0], grid)
    new, ref = [], []
    for i in range(repeats):
        frame = scans[i % len(scans)]
        ref.append(_time_calls(lambda: measurement_grid_reference(frame, grid), 1))
        new.append(_time_calls(lambda: measurement_grid(frame, grid), 1))
    ref_ms, ref_cpu = np.median(ref, axis=0)
    new_ms, new_cpu = np.median(new, axis=0)
    return {"measurement_grid_ms_per_frame": round(float(new_ms), 2), "measurement_grid_cpu_ms": round(float(new_cpu), 2),
            "reference_ism_ms_per_frame": round(float(ref_ms), 1), "reference_ism_cpu_ms": round(float(ref_cpu), 1),
            "ism_speedup": round(float(ref_ms / new_ms), 1), "ism_cpu_speedup": round(float(ref_cpu / new_cpu), 1)}


def _stages(f, grids, dt: float, steps: int) -> dict:
    f.stage_times = {}
    for t in range(steps):
        f.step(*grids[t % len(grids)], dt)
    out = {k: {"wall_ms": round(1e3 * v[0] / steps, 2), "cpu_ms": round(1e3 * v[1] / steps, 2)} for k, v in f.stage_times.items()}
    f.stage_times = None
    return out


def _sort_baseline(f, grid, repeats: int) -> dict:
    """The sequential counting sort beside the parallel one, on the filter's last particles."""
    n_cells = grid.rows * grid.cols
    out = np.empty((f.x.shape[0], 4), np.float32)
    offsets = np.zeros(n_cells + 1, np.int64)
    hist = np.empty((numba.get_num_threads(), n_cells), np.int32)
    seq = lambda: kernels.counting_sort(f._cell, f.x, f.y, f.vx, f.vy, n_cells, out, offsets)  # noqa: E731
    par = lambda: kernels.counting_sort_parallel(f._cell, f.x, f.y, f.vx, f.vy, n_cells, out, offsets, hist)  # noqa: E731
    seq(), par()
    s_ms, s_cpu = _time_calls(seq, repeats)
    p_ms, p_cpu = _time_calls(par, repeats)
    return {"sequential_sort_ms": round(s_ms, 2), "sequential_sort_cpu_ms": round(s_cpu, 2),
            "parallel_sort_ms": round(p_ms, 2), "parallel_sort_cpu_ms": round(p_cpu, 2)}


def _slug(normals: str) -> str:
    return normals.replace("-", "_")


def measure_scale(name: str, recipe: str, steps: int, numpy_steps: int, bandwidth: float) -> dict:
    load = os.getloadavg()[0]
    grid = preset(name)
    params = params_for_preset(name)
    seq = simulate(load_recipe(DATASETS / recipe), seed=0, frames=6)
    ism = measure_ism(grid, seq, repeats=max(3, steps // 2))
    grids = [measurement_grid(seq.scan(t), grid) for t in range(seq.frames)]
    by_normals, stages_by_normals, sort = {}, {}, {}
    for normals in NORMALS:  # every generator, the preset's default among them
        f = DogmaFilter(grid, params_for_preset(name, normals=normals), seed=0)
        for occ, free in grids:  # compile, warm up, and fill the particle set
            f.step(occ, free, seq.dt)
        wall_s, cpu_s = _time_steps(f, grids, seq.dt, steps)
        by_normals[normals] = (1e3 * wall_s, 1e3 * cpu_s)
        stages_by_normals[normals] = _stages(f, grids, seq.dt, max(2, steps // 2))
        if normals == params.normals:
            sort = _sort_baseline(f, grid, max(2, steps // 2))
    ref = NumpyDogmaFilter(grid, params, seed=0)
    for occ, free in grids[:2]:
        ref.step(occ, free, seq.dt)
    ref_s, _ = _time_steps(ref, grids, seq.dt, numpy_steps)
    fast_ms, fast_cpu = by_normals[params.normals]
    ref_ms = 1e3 * ref_s
    moved = step_bytes(grid.rows * grid.cols, params.particles, params.birth_particles)
    bound_ms = 1e3 * moved / bandwidth
    return {
        "grid": f"{grid.rows}x{grid.cols} @ {grid.resolution} m",
        "particles": params.particles,
        "birth_particles": params.birth_particles,
        "default_normals": params.normals,
        "load_average_1min": round(load, 2),
        "load_average_1min_end": round(os.getloadavg()[0], 2),
        "filter_ms_per_step": round(fast_ms, 2),
        "filter_cpu_ms_per_step": round(fast_cpu, 2),
        **{f"{_slug(n)}_ms_per_step": round(v[0], 2) for n, v in by_normals.items()},
        **{f"{_slug(n)}_cpu_ms_per_step": round(v[1], 2) for n, v in by_normals.items()},
        "numpy_ms_per_step": round(ref_ms, 1),
        "speedup_vs_numpy": round(ref_ms / fast_ms, 1),
        "bandwidth_bound_ms": round(bound_ms, 2),
        "ratio_to_bound": round(fast_ms / bound_ms, 1),
        **ism,
        **sort,
        "stages": stages_by_normals[params.normals],
        "stages_by_normals": stages_by_normals,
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
              f"(x{r['ratio_to_bound']:.1f}) | load {r['load_average_1min']:.1f}")
        print(f"        sensor model {r['measurement_grid_ms_per_frame']:.1f} ms/frame (cpu {r['measurement_grid_cpu_ms']:.1f}) | "
              f"original form {r['reference_ism_ms_per_frame']:.1f} ms (cpu {r['reference_ism_cpu_ms']:.1f}): "
              f"{r['ism_speedup']:.1f}x | sort {r['parallel_sort_ms']:.1f} ms vs sequential {r['sequential_sort_ms']:.1f} ms")
        print("        " + " | ".join(f"{n} {r[_slug(n) + '_ms_per_step']:.1f} ms (cpu {r[_slug(n) + '_cpu_ms_per_step']:.1f})"
                                     for n in NORMALS) + f"; default {r['default_normals']}")
        for stage in r["stages"]:
            print(f"        {stage:24s} " + " | ".join(
                f"{n} {r['stages_by_normals'][n][stage]['wall_ms']:7.2f} ms (cpu {r['stages_by_normals'][n][stage]['cpu_ms']:7.2f})"
                for n in NORMALS))
    result["target"] = "filter small <= 8 ms/step, paper <= 50 ms/step; sensor model small <= 3 ms, paper <= 25 ms"
    return result
