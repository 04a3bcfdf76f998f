"""DOGMa accuracy on simulated sequences (figures, not speed): how the defaults were judged.

- the constructed scenes of the tests (a 1.6 m block at 5 m/s, a 12 m wall), over 5 seeds;
- velocity RMSE against the simulator's truth for visible moving road users, per class,
  over frames 20.. of 60-frame sequences of ``datasets/small.toml`` (3 seeds);
- false velocities of static structure: the share of its occupied cells faster than 1 m/s per
  frame, with the default mixture birth prior and with Nuss et al.'s single wide prior.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from dogma_bench.dogma import DogmaFilter, FilterParams, params_for_preset, run_sequence
from dogma_bench.dogma.quality import static_speed_profile, velocity_errors
from dogma_bench.grid import GridSpec
from dogma_bench.sim import load_recipe, simulate

DATASETS = Path(__file__).resolve().parents[1] / "datasets"


def constructed(seed: int, params: FilterParams, steps: int = 15) -> tuple[float, float, float]:
    grid = GridSpec(96, 96, 0.2)
    xs, ys = grid.cell_centers()
    f = DogmaFilter(grid, params, seed=seed)
    for t in range(steps):
        occ = np.zeros(grid.shape)
        free = np.full(grid.shape, 0.7)
        block = (np.abs(xs - (-6.0 + 0.5 * t)) < 0.8) & (np.abs(ys - 3.0) < 0.5)
        wall = (np.abs(ys + 5.0) < 0.15) & (np.abs(xs) < 6.0)
        for m in (block, wall):
            occ[m], free[m] = 0.9, 0.0
        s = f.step(occ, free, 0.1)
    return float(s[2][block].mean()), float(s[3][block].mean()), float(np.hypot(s[2][wall], s[3][wall]).mean())


def run(quick: bool = False) -> dict:
    params = FilterParams(particles=150_000, birth_particles=15_000)
    blocks = np.array([constructed(seed, params) for seed in range(2 if quick else 5)])
    result = {"block_v_east_after_15_steps": blocks[:, 0].round(3).tolist(),
              "block_v_north_after_15_steps": blocks[:, 1].round(3).tolist(),
              "wall_mean_speed_after_15_steps": blocks[:, 2].round(3).tolist()}
    print("constructed scenes (15 steps, 5 seeds): block v_east", blocks[:, 0].round(2), "v_north", blocks[:, 1].round(2),
          "wall |v|", blocks[:, 2].round(2))
    recipe = load_recipe(DATASETS / "small.toml")
    errors, profiles = [], {"mixture (default)": [], "single wide (Nuss)": []}
    for seed in range(1 if quick else 3):
        seq = simulate(recipe, seed=seed, frames=60)
        states = run_sequence(seq, progress=False)
        errors.append(velocity_errors(seq, states))
        profiles["mixture (default)"].append(static_speed_profile(seq, states))
        nuss = run_sequence(seq, params=params_for_preset("small", birth_static_fraction=0.0), progress=False)
        profiles["single wide (Nuss)"].append(static_speed_profile(seq, nuss))
    e = pd.concat(errors)
    table = e.groupby("cls", observed=True).agg(n=("error", "size"), speed=("speed", "mean"),
                                                rmse=("error", lambda x: float(np.sqrt(np.mean(x**2)))))
    overall = float(np.sqrt(np.mean(e["error"] ** 2)))
    print("velocity RMSE against truth (visible movers, frames 20-59):")
    print(table.round(3).to_string())
    print(f"  all: {overall:.3f} m/s over {len(e)} object-frames")
    result["velocity_rmse"] = {cls: {"n": int(r.n), "mean_speed": round(float(r.speed), 3), "rmse": round(float(r.rmse), 3)}
                               for cls, r in table.iterrows()}
    result["velocity_rmse_all"] = round(overall, 3)
    result["static_cells_faster_than_1mps"] = {}
    for name, runs in profiles.items():
        prof = np.mean(runs, axis=0)
        picks = {f"frame_{t}": round(float(prof[t]), 4) for t in (1, 2, 3, 5, 10, 20, 40)}
        result["static_cells_faster_than_1mps"][name] = picks
        print(f"static cells > 1 m/s, {name}: " + ", ".join(f"{k} {v:.3f}" for k, v in picks.items()))
    return result
