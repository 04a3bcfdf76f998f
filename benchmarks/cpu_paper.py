"""The paper-preset models (901 x 901 cells, 7 channels) on this machine's CPU: online inference.

Beside ``benchmarks/gpu_paper.py`` (the same models on a GPU): per model and number format,
forward milliseconds per frame with the recurrent state carried (eval, ``no_grad``, T = 1, batch
1, the median of ``--steps`` frames after one warm-up frame) and the peak memory of the process
that ran it. Each measurement runs in a fresh Python process, so that its memory high-water mark
is its own: ``ru_maxrss`` at its end minus ``ru_maxrss`` after the imports and the input (the
weights, the activations, the recurrent state and the allocator's workspace).

Formats: ``float32``, and ``bfloat16`` through ``torch.autocast("cpu")`` where the CPU has
native bf16 (``avx512_bf16`` or ``amx_bf16`` in ``/proc/cpuinfo``; otherwise it is skipped, since
emulated bf16 is slower than float32 and says nothing).

    python -m benchmarks.cpu_paper                    # cnn and convlstm, float32 and bf16, 3 frames
    python -m benchmarks.cpu_paper --models convlstm --steps 5 --threads 2
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
MODELS = ("cnn", "convlstm")


def cpu_has_bf16() -> bool:
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "avx512_bf16" in flags or "amx_bf16" in flags


def measure_one(model_name: str, dtype: str, steps: int, threads: int) -> dict:
    """One measurement, in this process (run it in a fresh one)."""
    import torch

    from benchmarks.gpu_paper import plausible_inputs
    from dogma_bench.grid import preset as grid_preset
    from dogma_bench.models import create_model, run_model

    torch.set_num_threads(threads)
    grid = grid_preset("paper")
    gen = torch.Generator().manual_seed(0)
    torch.manual_seed(0)
    x = plausible_inputs(steps + 1, grid.rows, grid.cols, "cpu", gen)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    model = create_model(model_name, "paper").eval()
    state = None
    times = []
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16, enabled=dtype == "bfloat16"):
        for t in range(steps + 1):
            t0 = time.perf_counter()
            _, state = run_model(model, x[:, t : t + 1], state)
            times.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return {"ms_per_frame": round(1e3 * statistics.median(times[1:]), 1), "first_frame_ms": round(1e3 * times[0], 1),
            "peak_mb": round((peak - base) / 1024, 1), "threads": threads, "load_average_1min": round(os.getloadavg()[0], 2)}


def run(quick: bool = False, models=MODELS, steps: int | None = None, threads: int = 2) -> dict:
    steps = steps or (1 if quick else 3)
    formats = ["float32"] + (["bfloat16"] if cpu_has_bf16() else [])
    result: dict = {"preset": "paper", "frames_timed": steps, "formats": formats, "bf16_native": cpu_has_bf16()}
    for name in models:
        result[name] = {}
        for dtype in formats:
            cmd = [sys.executable, "-m", "benchmarks.cpu_paper", "--one", name, dtype, "--steps", str(steps),
                   "--threads", str(threads)]
            done = subprocess.run(cmd, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
            if done.returncode != 0:
                result[name][dtype] = {"error": done.stderr.strip().splitlines()[-1] if done.stderr.strip() else "failed"}
            else:
                result[name][dtype] = json.loads(done.stdout.strip().splitlines()[-1])
            r = result[name][dtype]
            print(f"  {name:8s} {dtype:8s} " + (f"{r['ms_per_frame']:8.1f} ms/frame, peak {r['peak_mb']:7.1f} MB, "
                                                  f"load {r['load_average_1min']:.1f}" if "error" not in r else r["error"]), flush=True)
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", default=",".join(MODELS))
    parser.add_argument("--steps", type=int, default=3, help="timed frames (median; default 3)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--one", nargs=2, metavar=("MODEL", "DTYPE"), help=argparse.SUPPRESS)
    parser.add_argument("--out", default=str(RESULTS / "cpu_paper.json"), help="JSON output ('' for none)")
    args = parser.parse_args(argv)
    if args.one:
        print(json.dumps(measure_one(args.one[0], args.one[1], args.steps, args.threads)))
        return 0
    result = run(models=[m for m in args.models.split(",") if m], steps=args.steps, threads=args.threads)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
