"""``python -m benchmarks [NAME ...]``: run the benchmark suite.

Each module says how many cores it measures on (ray casting: one, as its issue asks; the DOGMa
filter: all of this machine's).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
from pathlib import Path

BENCHMARKS = ["raycast", "dogma", "dogma_accuracy", "store", "labels", "targets", "metrics", "scoring", "tracking"]
RESULTS = Path(__file__).resolve().parent / "results"


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default: all of {', '.join(BENCHMARKS)})")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    args = parser.parse_args()
    unknown = sorted(set(args.names) - set(BENCHMARKS))
    if unknown:
        parser.error(f"unknown benchmark {', '.join(unknown)}; choose from {', '.join(BENCHMARKS)}")
    RESULTS.mkdir(exist_ok=True)
    for name in args.names or BENCHMARKS:
        module = importlib.import_module(f"benchmarks.{name}")
        result = module.run(quick=args.quick)
        result.setdefault("machine", {}).update(
            {"python": platform.python_version(), "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
        )
        (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
        print(f"[{name}] written to {RESULTS / (name + '.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
