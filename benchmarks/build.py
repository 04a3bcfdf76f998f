"""Before / after: building sequences of ``datasets/benchmark-small.toml`` with an earlier commit
and with this tree, alternately, in one run.

    python -m benchmarks.build --rev ca9a51d                     # 4 sequences, 2 workers, 2 rounds
    python -m benchmarks.build --rev HEAD~3 --sequences 8 --rounds 3 --out build.json
    python -m benchmarks.build --rev ca9a51d --sequences 120 --rounds 1 --sides new   # the whole data set

The earlier commit is checked out into a temporary git worktree; each side first builds one
sequence untimed (a fresh worktree's numba cache is empty: its first build would time the
compilation). Each round then runs one fresh
process per side (old, then new; the next round new, then old), which calls ``build_store`` with
``--workers`` local Dask workers into a fresh folder: the figures per side are the wall time of
the build (``BuildResult.seconds``), the CPU time of the whole process tree (the build process
and its Dask workers, user + system, from ``getrusage(RUSAGE_CHILDREN)`` of this process) and
the stage totals the build reports (wall seconds summed over sequences). The fingerprint and the
first sequence's digest are compared between the sides: a speed change that moved a number shows
up as "DIFFER". The 1-minute load average is recorded before every run: on a shared machine the
CPU time is the steadier figure, the wall time the one the issue's goal is about.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RECIPE = "datasets/benchmark-small.toml"

# run inside each side's tree: only names both the old and the new code have
MEASURE = r"""
import json, sys
import zarr
from dogma_bench.pipeline import build_store
recipe, out, n, workers = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
r = build_store(recipe, out, sequences=n, workers=workers, progress=False)
first = zarr.open_group(out, mode="r")["sequences"][r.built[0]].attrs["digest"] if r.built else None
print(json.dumps({"seconds": r.seconds, "frames": r.frames, "fingerprint": r.fingerprint, "first_digest": first,
                  "stages": r.stage_seconds}))
"""


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_side(tree: Path, out: Path, sequences: int, workers: int) -> dict:
    """One build in a fresh process of ``tree``'s code; wall, CPU of the process tree and its report."""
    env = dict(os.environ, PYTHONPATH=str(tree))
    load = os.getloadavg()[0]
    cpu0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", MEASURE, RECIPE, str(out), str(sequences), str(workers)], cwd=tree,
                          env=env, capture_output=True, text=True, check=False)
    process_s, cpu_s = time.perf_counter() - t0, _children_cpu() - cpu0
    shutil.rmtree(out, ignore_errors=True)
    if proc.returncode != 0:
        raise SystemExit(f"the build in {tree} failed:\n{proc.stderr[-3000:]}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result.update({"process_s": process_s, "cpu_s": cpu_s, "load_average_1min": load})
    return result


def summarise(old: list[dict], new: list[dict], sequences: int, total: int) -> dict:
    """Medians per side, the ratios, and the extrapolation to ``total`` sequences."""
    def side(results: list[dict]) -> dict | None:
        if not results:
            return None
        stages = sorted({k for r in results for k in r["stages"]})
        return {
            "build_s": float(np.median([r["seconds"] for r in results])),
            "process_s": float(np.median([r["process_s"] for r in results])),
            "cpu_s": float(np.median([r["cpu_s"] for r in results])),
            "stages_s": {k: float(np.median([r["stages"].get(k, np.nan) for r in results])) for k in stages},
            "fingerprint": results[0]["fingerprint"],
            "first_digest": results[0]["first_digest"],
            "load_average_1min": [r["load_average_1min"] for r in results],
            "runs": [{k: r[k] for k in ("seconds", "process_s", "cpu_s", "load_average_1min")} for r in results],
        }

    o, n = side(old), side(new)
    out = {"sequences": sequences, "old": o, "new": n}
    if o and n:
        out["identical"] = o["fingerprint"] == n["fingerprint"] and o["first_digest"] == n["first_digest"]
        out["wall_ratio"] = o["build_s"] / n["build_s"]
        out["cpu_ratio"] = o["cpu_s"] / n["cpu_s"]
    for name, s in (("old", o), ("new", n)):
        if s:
            # the build's fixed costs (start-up, the Dask cluster) are in the figure: an upper bound
            s[f"extrapolated_{total}_s"] = s["process_s"] * total / sequences
    return out


def render(s: dict, workers: int, total: int) -> str:
    lines = [f"build of {s['sequences']} sequence(s) of {RECIPE}, {workers} worker(s):"]
    for name in ("old", "new"):
        side = s[name]
        if side is None:
            continue
        loads = ", ".join(f"{v:.1f}" for v in side["load_average_1min"])
        stages = ", ".join(f"{k} {v:.1f}" for k, v in side["stages_s"].items())
        lines.append(f"  {name}: build {side['build_s']:.1f} s (process {side['process_s']:.1f} s, cpu {side['cpu_s']:.1f} s; "
                     f"{total} sequences ~ {side[f'extrapolated_{total}_s'] / 60:.1f} min); stages {stages}; load {loads}")
    if "identical" in s:
        same = "identical fingerprint and first digest" if s["identical"] else "fingerprint or digest DIFFER"
        lines.append(f"  old / new: wall {s['wall_ratio']:.2f}x, cpu {s['cpu_ratio']:.2f}x ({same})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rev", default=None, help="the earlier commit (any git revision); needed unless --sides new")
    parser.add_argument("--sequences", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--sides", choices=["both", "new", "old"], default="both")
    parser.add_argument("--total", type=int, default=120, help="extrapolate to this many sequences")
    parser.add_argument("--out", type=Path, default=None, help="write the summary as JSON here")
    args = parser.parse_args(argv)
    if args.sides != "new" and not args.rev:
        parser.error("--rev is needed to build with an earlier commit (or pass --sides new)")
    if args.sequences < 1 or args.workers < 1 or args.rounds < 1:
        parser.error("--sequences, --workers and --rounds must be at least 1")
    report = {"rev": args.rev, "workers": args.workers, "load_average_1min": os.getloadavg()[0]}
    with tempfile.TemporaryDirectory(prefix="build-versus-") as tmp:
        tmp = Path(tmp)
        old_tree = tmp / "old"
        if args.sides != "new":
            add = subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old_tree), args.rev],
                                 capture_output=True, text=True, check=False)
            if add.returncode != 0:
                raise SystemExit(f"cannot check out {args.rev!r}: {add.stderr.strip()}")
        try:
            old, new = [], []
            # one untimed sequence per side first: a fresh worktree has no numba cache, and its first
            # build would time the compilation of every kernel (a minute or more) instead of the build
            for name, tree in (("old", old_tree), ("new", ROOT)):
                if args.sides in ("both", name):
                    run_side(tree, tmp / f"{name}-warm.zarr", 1, 1)
            for i in range(args.rounds):
                order = [("old", old_tree, old), ("new", ROOT, new)]
                for name, tree, results in (order if i % 2 == 0 else order[::-1]):
                    if args.sides in ("both", name):
                        results.append(run_side(tree, tmp / f"{name}.zarr", args.sequences, args.workers))
                        print(f"  round {i + 1} {name}: {results[-1]['seconds']:.1f} s (cpu {results[-1]['cpu_s']:.1f} s, "
                              f"load {results[-1]['load_average_1min']:.1f})", flush=True)
            report.update(summarise(old, new, args.sequences, args.total))
            print(render(report, args.workers, args.total), flush=True)
        finally:
            if args.sides != "new":
                subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)], check=False)
    report["load_average_1min_end"] = os.getloadavg()[0]
    if args.out:
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
