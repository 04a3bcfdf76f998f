"""``python -m benchmarks [NAME ...]``: run the benchmark suite, then print one summary table.

Each module says how many cores it measures on (ray casting: one, as its issue asks; the DOGMa
filter: all of this machine's). Results go to ``benchmarks/results/<name>.json`` (``--out``), the
summary of every result there to ``summary.json`` beside them. ``--summary`` prints the table of
the results already there and runs nothing; ``--write-readme`` rewrites the "latest results"
section of ``benchmarks/README.md`` from them. ``benchmarks.gpu_paper`` is run on its own
(``python -m benchmarks.gpu_paper``, on a GPU machine); its result is summarised when present.
"""

from __future__ import annotations

import argparse
import importlib
import json
import time
from pathlib import Path

from benchmarks import summary

BENCHMARKS = ["raycast", "dogma", "dogma_accuracy", "store", "labels", "targets", "metrics", "scoring", "tracking",
              "models", "loader", "recorded"]
HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
README = HERE / "README.md"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help=f"benchmarks to run (default: all of {', '.join(BENCHMARKS)})")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run; results marked quick)")
    parser.add_argument("--summary", action="store_true", help="print the summary of the existing results; run nothing")
    parser.add_argument("--write-readme", action="store_true",
                        help="rewrite the latest-results section of benchmarks/README.md from the results")
    parser.add_argument("--out", default=str(RESULTS), help="results folder (default benchmarks/results)")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.names) - set(BENCHMARKS))
    if unknown:
        parser.error(f"unknown benchmark {', '.join(unknown)}; choose from {', '.join(BENCHMARKS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if not args.summary:
        for name in args.names or BENCHMARKS:
            machine = summary.machine_info()  # before the run: the load average says whether the machine was busy
            module = importlib.import_module(f"benchmarks.{name}")
            t0 = time.perf_counter()
            result = module.run(quick=args.quick)
            result["quick"] = bool(args.quick)
            result["wall_s"] = round(time.perf_counter() - t0, 1)
            result.setdefault("machine", {}).update(machine)
            (out / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
            print(f"[{name}] written to {out / (name + '.json')} ({result['wall_s']} s)")
    results = summary.load_results(out)
    if not results:
        print(f"no results in {out}; run `python -m benchmarks` first")
        return 1
    rows, machine = summary.write_summary(results, out)
    summary.print_table(rows, machine, title=f"benchmark summary ({out})")
    print(f"summary written to {out / 'summary.json'}")
    if args.write_readme:
        README.write_text(summary.rewrite_readme(README.read_text() if README.exists() else "# Benchmarks\n",
                                                 summary.render_markdown(rows, machine)))
        print(f"results section of {README} rewritten")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
