"""Before / after: the DOGMa filter step and the inverse sensor model of an earlier commit beside
this tree's, in one run.

    python -m benchmarks.versus --rev 7e4379f                  # small and paper scale, 3 rounds
    python -m benchmarks.versus --rev HEAD~3 --scales paper --rounds 5 --out versus.json

The earlier commit is checked out into a temporary git worktree; each round runs one fresh
process per side and scale, old and new alternately, so that both see the same machine load
(the figure per side is the median over rounds). A process builds the frames of
``datasets/<scale>.toml`` (seed 0), warms the filter up on them and then times filter steps (wall
and process CPU time, and ``DogmaFilter.stage_times`` per stage) for each normal generator its code
knows, and the sensor model per frame (warm coverage tables). Both sides' results must agree where
they should: the measurement grids and the steps of a generator both know are hashed and compared,
so a speed-up that changed a number shows up here.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

# run inside each side's tree: only names both the old and the new code have
MEASURE = r"""
import hashlib, json, sys, time
import numpy as np
import dogma_bench
from dogma_bench.dogma import DogmaFilter, measurement_grid, params_for_preset
from dogma_bench.dogma import params as params_module
from dogma_bench.grid import preset
from dogma_bench.sim import load_recipe, simulate

scale, steps, frames = sys.argv[1], int(sys.argv[2]), 6
grid = preset(scale)
seq = simulate(load_recipe(f"datasets/{scale}.toml"), seed=0, frames=frames)
scans = [seq.scan(t) for t in range(frames)]
for t in range(3):
    measurement_grid(scans[t], grid)
ism = []
for t in range(2 * frames):
    t0 = time.perf_counter()
    measurement_grid(scans[t % frames], grid)
    ism.append(time.perf_counter() - t0)
grids = [measurement_grid(s, grid) for s in scans]
digest = hashlib.sha256(b"".join(g[0].tobytes() + g[1].tobytes() for g in grids)).hexdigest()[:16]
out = {"ism_ms": 1e3 * float(np.median(ism)), "ism_digest": digest, "generators": {}}
for normals in getattr(params_module, "NORMALS", ("box-muller",)):
    f = DogmaFilter(grid, params_for_preset(scale, normals=normals), seed=0)
    h = hashlib.sha256()
    for occ, free in grids:  # compile, warm up, fill the particle set; hash these steps
        h.update(f.step(occ, free, seq.dt).tobytes())
    f.stage_times = {}
    wall = []
    c0 = time.process_time()
    for t in range(steps):
        t0 = time.perf_counter()
        f.step(*grids[t % frames], seq.dt)
        wall.append(time.perf_counter() - t0)
    cpu = (time.process_time() - c0) / steps
    out["generators"][normals] = {"step_ms": 1e3 * float(np.median(wall)), "step_cpu_ms": 1e3 * cpu, "digest": h.hexdigest()[:16],
                                  "stages_ms": {k: 1e3 * v[0] / steps for k, v in f.stage_times.items()},
                                  "stages_cpu_ms": {k: 1e3 * v[1] / steps for k, v in f.stage_times.items()}}
print("RESULT " + json.dumps(out))
"""


def _run_side(tree: Path, scale: str, steps: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run([sys.executable, "-c", MEASURE, scale, str(steps)], cwd=tree, env=env,
                          capture_output=True, text=True, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise SystemExit(f"measuring {tree} at the {scale} scale failed:\n{proc.stderr[-2000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def _median(results: list[dict], path: tuple) -> float | None:
    values = []
    for r in results:
        for key in path:
            r = r.get(key) if isinstance(r, dict) else None
        if r is not None:
            values.append(r)
    return float(np.median(values)) if values else None


def summarise(old: list[dict], new: list[dict]) -> dict:
    """Medians over rounds per side, and whether the digests agree."""
    out = {"ism_ms": {"old": _median(old, ("ism_ms",)), "new": _median(new, ("ism_ms",))},
           "ism_identical": old[0]["ism_digest"] == new[0]["ism_digest"], "generators": {}}
    for normals in new[0]["generators"]:
        g = {"new": {}, "old": {}}
        for side, results in (("old", old), ("new", new)):
            if normals not in results[0]["generators"]:
                g[side] = None
                continue
            g[side]["step_ms"] = _median(results, ("generators", normals, "step_ms"))
            g[side]["step_cpu_ms"] = _median(results, ("generators", normals, "step_cpu_ms"))
            stages = results[0]["generators"][normals]["stages_ms"]
            g[side]["stages_ms"] = {k: _median(results, ("generators", normals, "stages_ms", k)) for k in stages}
            g[side]["stages_cpu_ms"] = {k: _median(results, ("generators", normals, "stages_cpu_ms", k)) for k in stages}
        if g["old"] is not None:
            g["identical"] = old[0]["generators"][normals]["digest"] == new[0]["generators"][normals]["digest"]
        out["generators"][normals] = g
    return out


def render(scale: str, s: dict) -> str:
    lines = [f"{scale}: sensor model {s['ism_ms']['old']:.2f} -> {s['ism_ms']['new']:.2f} ms/frame"
             f" ({'identical grids' if s['ism_identical'] else 'GRIDS DIFFER'})"]
    for normals, g in s["generators"].items():
        new = g["new"]
        if g["old"] is None:
            lines.append(f"  {normals}: new only, step {new['step_ms']:.2f} ms (cpu {new['step_cpu_ms']:.2f})")
        else:
            same = "identical steps" if g["identical"] else "STEPS DIFFER"
            lines.append(f"  {normals}: step {g['old']['step_ms']:.2f} -> {new['step_ms']:.2f} ms "
                         f"(cpu {g['old']['step_cpu_ms']:.2f} -> {new['step_cpu_ms']:.2f}; {same})")
        for stage, ms in new["stages_ms"].items():
            before = "" if g["old"] is None else (f"{g['old']['stages_ms'].get(stage, float('nan')):7.2f} (cpu "
                                                  f"{g['old']['stages_cpu_ms'].get(stage, float('nan')):7.2f}) -> ")
            lines.append(f"      {stage:24s} {before}{ms:7.2f} (cpu {new['stages_cpu_ms'][stage]:7.2f}) ms")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rev", required=True, help="the earlier commit (any git revision)")
    parser.add_argument("--scales", nargs="+", default=["small", "paper"], choices=["tiny", "small", "paper"])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=0, help="timed steps per process (default: 30 small, 10 paper)")
    parser.add_argument("--out", type=Path, default=None, help="write the summary as JSON here")
    args = parser.parse_args(argv)
    report = {"rev": args.rev, "load_average_1min": os.getloadavg()[0], "scales": {}}
    with tempfile.TemporaryDirectory(prefix="versus-") as tmp:
        old_tree = Path(tmp) / "old"
        add = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old_tree), args.rev],
                             capture_output=True, text=True, check=False)
        if add.returncode != 0:
            raise SystemExit(f"cannot check out {args.rev!r}: {add.stderr.strip()}")
        try:
            for scale in args.scales:
                steps = args.steps or (10 if scale == "paper" else 30)
                old, new = [], []
                for _ in range(args.rounds):
                    old.append(_run_side(old_tree, scale, steps))
                    new.append(_run_side(ROOT, scale, steps))
                report["scales"][scale] = summarise(old, new)
                print(render(scale, report["scales"][scale]), flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)], check=False)
    report["load_average_1min_end"] = os.getloadavg()[0]
    if args.out:
        args.out.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
