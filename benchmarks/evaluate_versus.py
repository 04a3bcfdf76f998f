"""Before / after: ``evaluate`` of an earlier commit beside this tree's, per prediction set and per stage.

    python -m benchmarks.evaluate_versus --rev b6e4a05                      # builds a 1 000-frame test split
    python -m benchmarks.evaluate_versus --rev b6e4a05 --data x.zarr --predictions naive.zarr cnn.zarr
    python -m benchmarks.evaluate_versus --rev 377443e b6e4a05 --data x.zarr --predictions naive.zarr cnn.zarr --rounds 3

Not in the default list (it needs a git checkout). The data: ``--data`` and ``--predictions``, or a
1 000-frame test split built here (10 sequences of ``datasets/benchmark-small.toml``, all held out
for testing, ~2 minutes on 2 cores) with the naive reference predictor's predictions. The earlier
commit's package is exported with ``git archive`` into a temporary folder; each round runs one
fresh process per side, old and new alternately, so both see the same machine load (the figure is
the median over rounds). With several ``--rev``, every round runs each of them and this tree, in an
order rotated from round to round; the first is the headline comparison, the others are under
``others``. ``other`` per set is the total less the four stages (reading the reference tables and the
prediction sets' boxes, the paper protocol's bookkeeping); the 1-minute load average is recorded
before and after every round. A process scores every set with ``evaluate`` (no report folder) and
times the stages through the names both sides have in ``dogma_bench.evaluate.run``: validation,
segmentation, detection (headline and paper protocol), tracking. Both sides' scores are hashed
(``protocol_version`` aside) and compared: a speed-up that changed a number shows up here.
``--before-data``: the store the earlier commits score, where this tree's writer lays the same data
set out otherwise (its chunks): each side then reads the data set as its own ``build`` writes it
(the fingerprints must agree). Target (issue 29): <= 3 s per prediction set.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("validate_predictions", "_segmentation", "score_detections", "tracking_scores")
#: parts of the stages above (or of "other"), timed where a side has them: the tracker and the two
#: libraries' metrics inside tracking; the store's reads for segmentation (once per process)
#: inside the first set's segmentation; the reference boxes inside "other"
SUBSTAGES = ("dogma_bench.tracking:track_boxes", "dogma_bench.tracking:clear_mot", "dogma_bench.tracking:hota",
             "dogma_bench.evaluate.run:ReferenceCells._read", "dogma_bench.evaluate.run:reference_tables")

# run inside each side's tree: only names both the old and the new code have
MEASURE = r"""
import hashlib, importlib, inspect, json, sys, time
from dogma_bench.evaluate import run

spent = {}
def timed(name, fn):
    def wrapper(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
    return wrapper
def timed_generator(name, fn):
    def wrapper(*args, **kwargs):
        items = fn(*args, **kwargs)
        while True:
            t = time.perf_counter()
            try:
                item = next(items)
            except StopIteration:
                return
            finally:
                spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
            yield item
    return wrapper
for name in STAGES:
    setattr(run, name, timed(name, getattr(run, name)))
for key in SUBSTAGES:
    module, attr = key.split(":")
    owner, *path = [importlib.import_module(module), *attr.split(".")]
    for part in path[:-1]:
        owner = getattr(owner, part, None)
    fn = getattr(owner, path[-1], None) if owner is not None else None
    if fn is not None:
        setattr(owner, path[-1], (timed_generator if inspect.isgeneratorfunction(fn) else timed)(key, fn))
data, workers, predictions = sys.argv[1], sys.argv[2], sys.argv[3:]
options = {"workers": int(workers)} if workers != "default" and "workers" in inspect.signature(run.evaluate).parameters else {}
t = time.perf_counter()
results, _ = run.evaluate(predictions, data, **options)
total = time.perf_counter() - t
for r in results.values():
    r.pop("protocol_version", None)
digest = hashlib.sha256(json.dumps(results, sort_keys=True, default=str).encode()).hexdigest()
print(json.dumps({"total_s": total, "sets": len(predictions), "stages_s": spent, "digest": digest, "code": run.__file__}))
""".replace("SUBSTAGES", repr(SUBSTAGES)).replace("STAGES", repr(STAGES))


def _run_side(tree: Path, data: str, predictions: list[str], workers: int | None = None) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    # run in the tree: ``python -c`` puts the working folder first on sys.path, ahead of PYTHONPATH
    done = subprocess.run([sys.executable, "-c", MEASURE, str(Path(data).resolve()), "default" if workers is None else str(workers),
                           *(str(Path(p).resolve()) for p in predictions)],
                          env=env, cwd=tree, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"the measurement in {tree} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def _median(rounds: list[dict], key: str, stage: str | None = None) -> float:
    values = [r["stages_s"].get(stage, 0.0) if stage else r[key] for r in rounds]
    return float(np.median(values))


def summarise(old: list[dict], new: list[dict]) -> dict:
    """Median seconds per side: in all, per set, per stage (per set), and whether the scores agree."""
    sets = new[0]["sets"]
    out = {"sets": sets, "rounds": len(new), "identical_scores": len({r["digest"] for r in old + new}) == 1}
    for side, rounds in (("old", old), ("new", new)):
        other = [r["total_s"] - sum(r["stages_s"].get(s, 0.0) for s in STAGES) for r in rounds]
        out[side] = {"code": rounds[0].get("code"), "total_s": _median(rounds, "total_s"), "per_set_s": _median(rounds, "total_s") / sets,
                     "stages_per_set_s": {s: _median(rounds, "", s) / sets for s in STAGES},
                     "substages_per_set_s": {s: _median(rounds, "", s) / sets for s in SUBSTAGES
                                             if all(s in r["stages_s"] for r in rounds)},
                     "other_per_set_s": float(np.median(other)) / sets}
    out["speedup"] = out["old"]["total_s"] / out["new"]["total_s"]
    return out


def _build_test_split(work: Path) -> tuple[str, list[str]]:
    from dogma_bench.evaluate import write_predictions
    from dogma_bench.naive import naive_predict
    from dogma_bench.pipeline import build_store
    from dogma_bench.sim import load_recipe
    from dogma_bench.store import open_store

    recipe = load_recipe(ROOT / "datasets" / "benchmark-small.toml")
    recipe = dataclasses.replace(recipe, splits=dataclasses.replace(recipe.splits, val=0.0, test=1.0))
    store_path = work / "test.zarr"
    build_store(recipe, store_path, sequences=10, workers=2, progress=False)
    store = open_store(store_path)
    boxes, dynamic = naive_predict(store, "test")
    meta = {"model": "naive", "team": "bench", "code": "https://example.org/", "checkpoint_sha256": "0" * 64,
            "data_fingerprint": store.fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 0.0}
    write_predictions(work / "pred.zarr", meta, boxes, dynamic)
    return str(store_path), [str(work / "pred.zarr")]


def _export(rev: str, tree: Path) -> Path:
    """The package of commit ``rev`` extracted into the new folder ``tree``."""
    tree.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "dogma_bench"], capture_output=True, check=False)
    if archive.returncode != 0:
        raise SystemExit(f"cannot check out {rev!r}: {archive.stderr.decode(errors='replace').strip()}")
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
    return tree


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.evaluate_versus", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rev", required=True, nargs="+", help="the earlier commit(s); the first is the headline baseline")
    parser.add_argument("--data", help="a store (default: a 1 000-frame test split built here)")
    parser.add_argument("--predictions", nargs="*", default=[], help="prediction sets on --data's test split")
    parser.add_argument("--before-data", help="the store the earlier commits score (default: --data): the same data set "
                                              "as their own writer laid it out (a layout change is then part of the comparison)")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=None,
                        help="evaluate's --workers on the sides that have it (default: theirs, one process per CPU); the stage "
                             "times are this process's: with more than one worker they miss the sets scored in the workers")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "evaluate_versus.json")
    args = parser.parse_args(argv)
    revs = list(dict.fromkeys(args.rev))
    with tempfile.TemporaryDirectory(prefix="dogma-bench-evaluate-versus-") as tmp:
        work = Path(tmp)
        trees = {rev: _export(rev, work / f"old-{i}") for i, rev in enumerate(revs)}
        data, predictions = (args.data, args.predictions) if args.data else _build_test_split(work)
        if not predictions:
            raise SystemExit("--data needs --predictions (prediction sets on its test split)")
        sides = [*revs, None]  # None: this tree
        runs: dict = {side: [] for side in sides}
        load = []
        for k in range(args.rounds):
            load.append(os.getloadavg()[0])
            for side in sides[k % len(sides):] + sides[:k % len(sides)]:
                store = data if side is None or not args.before_data else args.before_data
                runs[side].append(_run_side(ROOT if side is None else trees[side], store, predictions, args.workers))
        load.append(os.getloadavg()[0])
    result = {**summarise(runs[revs[0]], runs[None]), "rev": revs[0],
              "others": {rev: summarise(runs[rev], runs[None]) for rev in revs[1:]},
              "data": str(data), "before_data": args.before_data or str(data), "workers": args.workers,
              "loadavg_1min_between_rounds": load, "loadavg_1min_at_end": load[-1]}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
