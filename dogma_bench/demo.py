"""``run_demo``: the README's main job end to end on an embedded default, resumable.

Five steps, each skipped when its output already exists and is complete:

1. build a small test data set from the ``benchmark-small`` recipe with **seed 1** (the shipped
   baselines were trained on seed 0's train split, so these sequences are unseen), every
   sequence in the ``test`` split;
2. run the naive reference predictor and both shipped baselines (``cnn``, ``convlstm``) over it;
3. score the three prediction sets side by side (report folder: metrics.json, tables, plots);
4. write a Rerun recording (.rrd) of the first sequence with the convlstm predictions drawn on it;
5. print where everything is and how long it took.

The output folder holds a ``demo.json`` marker; a folder that exists, is not empty and has no
marker is refused (it was not made by the demo), so the demo never writes into foreign data.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import tomllib
from dataclasses import replace
from pathlib import Path

from dogma_bench.errors import DogmaBenchError

__all__ = ["DEMO_RECIPE", "DEMO_SEED", "DemoError", "demo_recipe", "run_demo"]

DEMO_SEED = 1
MARKER = "demo.json"
MARKER_FORMAT = "dogma-bench-demo"
MARKER_VERSION = 1
MODELS = ("naive-velocity", "cnn", "convlstm")
REPORT_FILES = ("metrics.json", "table.md", "table.csv", "table.tex", "pr.png", "roc.png", "hota.png")

# A copy of datasets/benchmark-small.toml (that folder is not installed with the package; a
# test checks that the two stay the same recipe). The demo replaces its splits: all test.
DEMO_RECIPE = """\
frames = 100
dt = 0.1
grid = "small"
sequences = 120

[splits]
val = 0.0833333333
test = 0.0833333333

[scene]
half_size = 40.0
building_setback = { min = 10.0, max = 15.0 }
structure_density = 1.0
cross_street = true

[agents.pedestrian]
count = 12

[agents.cyclist]
count = 3

[agents.car]
count = 3

[rig]
preset = "paper"
"""


class DemoError(DogmaBenchError, ValueError):
    """Bad input to the demo: its output folder, the number of sequences, the checkpoints."""


def demo_recipe(recipe=None):
    """The demo's recipe (``benchmark-small`` by default, or a Recipe / recipe path), with every
    sequence in the ``test`` split."""
    from dogma_bench.sim import Recipe, load_recipe
    from dogma_bench.sim.recipe import SplitsRecipe

    if recipe is None:
        recipe = Recipe.from_dict(tomllib.loads(DEMO_RECIPE), name="benchmark-small")
    elif not isinstance(recipe, Recipe):
        recipe = load_recipe(recipe)
    return replace(recipe, splits=SplitsRecipe(val=0.0, test=1.0))


# ---------------------------------------------------------------------------------------------
# the output folder and its marker


def _read_marker(out: Path) -> dict | None:
    try:
        data = json.loads((out / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format") == MARKER_FORMAT else None


def _check_out(out: Path, shown: str) -> None:
    """Refuse a path that is not a folder, or a non-empty folder the demo did not make."""
    if out.exists() and not out.is_dir():
        raise DemoError(f"--out {shown!r} is a file, not a folder; choose a new folder")
    if out.is_dir():
        try:
            empty = not any(out.iterdir())
        except OSError as err:
            raise DemoError(f"cannot read --out {shown!r}: {err.strerror or err}") from None
        if not empty and _read_marker(out) is None:
            raise DemoError(f"--out {shown!r} exists, is not empty and is not a dogma-bench demo folder (no {MARKER}); "
                            "it was left untouched: choose a new or empty folder")


def _make_out(out: Path, shown: str) -> dict:
    """Create the folder (and marker) and prove it is writable; returns the marker."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".probe.{os.getpid()}"
        probe.open("xb").close()  # root passes os.access everywhere; read-only mounts still refuse
        probe.unlink()
    except OSError as err:
        raise DemoError(f"cannot write in --out {shown!r}: {err.strerror or err}") from None
    marker = _read_marker(out) or {"format": MARKER_FORMAT, "version": MARKER_VERSION, "steps": {}}
    _write_marker(out, marker)
    return marker


def _write_marker(out: Path, marker: dict) -> None:
    tmp = out / f".{MARKER}.tmp"
    tmp.write_text(json.dumps(marker, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, out / MARKER)


def _key(*parts) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


# ---------------------------------------------------------------------------------------------
# the steps


def _resolve_checkpoints(checkpoints: dict | None) -> dict[str, Path]:
    from dogma_bench.baselines import BASELINES, baseline_checkpoint

    given = dict(checkpoints or {})
    unknown = sorted(set(given) - set(BASELINES))
    if unknown:
        raise DemoError(f"no baseline slot {', '.join(map(repr, unknown))}; the demo runs {', '.join(BASELINES)}")
    paths = {}
    for name in BASELINES:
        if name in given:
            path = Path(given[name])
            if not path.is_file():
                raise DemoError(f"the {name} checkpoint {str(path)!r} does not exist")
            paths[name] = path
        else:
            paths[name] = baseline_checkpoint(name)  # ModelError when it is not shipped
    return paths


def _store_complete(path: Path) -> bool:
    from dogma_bench.store import is_store, open_store

    if not is_store(str(path)):
        return False
    try:
        store = open_store(path)
        return store.fingerprint is not None and all(store.is_complete(s) for s in store.sequences)
    except DogmaBenchError:
        return False


def _predictions_current(path: Path, sha: str, store, split: str) -> bool:
    from dogma_bench.evaluate.predictions import read_predictions

    if not path.exists():
        return False
    try:
        pred = read_predictions(path)
    except DogmaBenchError:
        return False
    meta = pred.meta
    return (meta.get("checkpoint_sha256") == sha and meta.get("data_fingerprint") == store.fingerprint
            and meta.get("split") == split and set(pred.sequences) >= set(store.split(split)))


def _write_atomic(path: Path, meta: dict, boxes, dynamic) -> None:
    """Write a prediction set beside ``path`` and rename it into place when complete."""
    from dogma_bench.evaluate.predictions import write_predictions

    tmp = path.with_name(f".{path.name}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    write_predictions(tmp, meta, boxes, dynamic)
    if path.exists():
        shutil.rmtree(path)
    os.replace(tmp, path)


def _naive_sha() -> str:
    from dogma_bench.evaluate.naive import naive_sha256

    return naive_sha256()


def _predict(name: str, checkpoint: Path | None, store, split: str, advance) -> tuple[dict, object, dict]:
    """(meta, boxes, dynamic) of one model over ``split``; ``advance(frames)`` after each sequence."""
    if checkpoint is None:
        from dogma_bench.evaluate import naive

        t0 = time.perf_counter()
        boxes, dynamic = naive.naive_predict(store, split, progress=lambda seq: advance(store.frames(seq)))
        frames = sum(v.shape[0] for v in dynamic.values())
        meta = naive.naive_meta(store, split, 1e3 * (time.perf_counter() - t0) / max(frames, 1), model=name)
        return meta, boxes, dynamic
    from dogma_bench.models import load_checkpoint
    from dogma_bench.models.checkpoint import file_sha256
    from dogma_bench.models.predict import prediction_meta, predict_split

    model, config = load_checkpoint(checkpoint)
    boxes, dynamic, ms = predict_split(model, config, store, split, progress=lambda seq, frames: advance(frames))
    return prediction_meta(config["model"], file_sha256(checkpoint), store, split, ms), boxes, dynamic


def run_demo(out: Path | str = Path("dogma-bench-demo"), sequences: int = 3, checkpoints: dict | None = None,
             workers: int | None = None, console=None, recipe=None) -> dict:
    """Build a seed-1 data set, predict with the naive reference and both shipped baselines,
    score them side by side and record one sequence; rerunning reuses every finished step.

    Args:
        out: the demo folder (created; an existing non-empty folder must be a demo folder).
        sequences: how many sequences to build (at least 1).
        checkpoints: ``{"cnn": path, "convlstm": path}`` to use instead of the shipped baselines
            (either or both).
        workers: build worker processes (default: one per CPU, at most one per sequence).
        console: a ``rich.console.Console`` for the messages and progress (default: a new one).
        recipe: a Recipe or recipe path instead of the embedded ``benchmark-small`` (its splits
            are replaced: every sequence is scored).

    Returns:
        ``{"out", "store", "split", "predictions": {name: path}, "report", "recording", "results",
        "against", "reused": [step, ...], "seconds": {step: s, "total": s}}``.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = console if console is not None else Console()
    started = time.perf_counter()
    if isinstance(sequences, bool) or not isinstance(sequences, int) or sequences < 1:
        raise DemoError(f"--sequences must be a whole number of at least 1, got {sequences!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise DemoError(f"--workers must be at least 1, got {workers!r}")
    shown = str(out)
    out = Path(out).expanduser().absolute()
    _check_out(out, shown)
    paths = _resolve_checkpoints(checkpoints)
    the_recipe = demo_recipe(recipe)
    marker = _make_out(out, shown)
    steps = marker.setdefault("steps", {})
    seconds: dict[str, float] = {}
    reused: list[str] = []
    split = "test"
    console.print(f"[bold]dogma-bench demo[/] → {out}")

    def rel(path: Path) -> str:
        return str(path.relative_to(out))

    # 1. the data set ---------------------------------------------------------------------------
    from dogma_bench.store import build_store, open_store

    t0 = time.perf_counter()
    store_path = out / "data" / f"{the_recipe.name}-seed{DEMO_SEED}-{sequences}seq.zarr"
    if _store_complete(store_path):
        reused.append("data")
        console.print(f"[green]✓[/] data set: reusing {rel(store_path)} ({sequences} sequences, seed {DEMO_SEED})")
    else:
        store_path.parent.mkdir(parents=True, exist_ok=True)
        console.print(f"[bold]1/4[/] building {sequences} sequences of '{the_recipe.name}' "
                      f"({the_recipe.frames} frames, {the_recipe.grid} grid), seed {DEMO_SEED} → {rel(store_path)}")
        n_workers = workers if workers is not None else max(1, min(os.cpu_count() or 1, sequences))
        build_store(the_recipe, store_path, sequences=sequences, seed=DEMO_SEED, workers=n_workers, progress=True)
    store = open_store(store_path)
    seconds["data"] = time.perf_counter() - t0

    # 2. predictions --------------------------------------------------------------------------
    t0 = time.perf_counter()
    pred_dir = out / "predictions"
    pred_dir.mkdir(exist_ok=True)
    from dogma_bench.models.checkpoint import file_sha256

    sources = {"naive-velocity": None, **paths}
    shas = {name: (_naive_sha() if ckpt is None else file_sha256(ckpt)) for name, ckpt in sources.items()}
    pred_paths = {name: pred_dir / f"{name}.zarr" for name in sources}
    todo = [n for n in sources if not _predictions_current(pred_paths[n], shas[n], store, split)]
    for name in sources:
        if name not in todo:
            console.print(f"[green]✓[/] predictions: reusing {rel(pred_paths[name])}")
    if todo:
        console.print(f"[bold]2/4[/] predicting the {split} split with {', '.join(todo)}")
        total = sum(store.frames(s) for s in store.split(split))
        with Progress(TextColumn("[bold]predict[/] {task.description:>14}"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("frames"), TimeElapsedColumn(), console=console) as bar:
            tasks = {name: bar.add_task(name, total=total) for name in todo}
            for name in todo:
                meta, boxes, dynamic = _predict(name, sources[name], store, split,
                                                lambda frames, task=tasks[name]: bar.update(task, advance=frames))
                _write_atomic(pred_paths[name], meta, boxes, dynamic)
                bar.update(tasks[name], completed=total, description=f"{name} ({meta['ms_per_frame']:.0f} ms/frame)")
    else:
        reused.append("predictions")
    seconds["predictions"] = time.perf_counter() - t0

    # 3. the report -------------------------------------------------------------------------------
    from dogma_bench.evaluate import evaluate

    t0 = time.perf_counter()
    report = out / "report"
    report_key = _key(store.fingerprint, split, [(n, shas[n]) for n in sources])
    metrics = report / "metrics.json"
    results = against = None
    if steps.get("report") == report_key and all((report / f).is_file() for f in REPORT_FILES):
        try:
            saved = json.loads(metrics.read_text(encoding="utf-8"))
            results, against = saved["models"], saved["against"]
            reused.append("report")
            console.print(f"[green]✓[/] report: reusing {rel(report)}/")
        except (OSError, ValueError, KeyError):
            results = None
    if results is None:
        steps.pop("report", None)
        _write_marker(out, marker)
        with console.status(f"[bold]3/4[/] scoring {len(sources)} prediction sets side by side → {rel(report)}/"):
            results, against = evaluate([str(pred_paths[n]) for n in sources], str(store_path), split=split, out=report)
        steps["report"] = report_key
        _write_marker(out, marker)
        console.print(f"[green]✓[/] scored {len(sources)} prediction sets → {rel(report)}/")
    from dogma_bench.evaluate.console import print_scores

    print_scores(console, results, against, rel(report / "table.md"))
    seconds["report"] = time.perf_counter() - t0

    # 4. the recording ------------------------------------------------------------------------
    from dogma_bench.viz import write_recording

    t0 = time.perf_counter()
    sequence = store.split(split)[0]
    recording = out / "recording" / f"{sequence}-convlstm.rrd"
    rec_key = _key(store.fingerprint, sequence, shas["convlstm"])
    if steps.get("recording") == rec_key and recording.is_file():
        reused.append("recording")
        console.print(f"[green]✓[/] recording: reusing {rel(recording)}")
    else:
        steps.pop("recording", None)
        _write_marker(out, marker)
        recording.parent.mkdir(exist_ok=True)
        with console.status(f"[bold]4/4[/] recording {sequence} with the convlstm predictions → {rel(recording)}"):
            write_recording(str(store_path), sequence, recording, predictions=str(pred_paths["convlstm"]))
        steps["recording"] = rec_key
        _write_marker(out, marker)
        console.print(f"[green]✓[/] wrote {rel(recording)} ({recording.stat().st_size / 1e6:.1f} MB)")
    seconds["recording"] = time.perf_counter() - t0

    # 5. where everything is --------------------------------------------------------------------
    seconds["total"] = time.perf_counter() - started
    from rich.table import Table

    where = Table(title=f"demo outputs in {out}", show_header=False)
    where.add_row("data set", f"{rel(store_path)}  ({len(store.sequences)} sequences, seed {DEMO_SEED}, all scored)")
    where.add_row("predictions", ", ".join(rel(p) for p in pred_paths.values()))
    where.add_row("report", f"{rel(report)}/  ({', '.join(REPORT_FILES)})")
    where.add_row("recording", f"{rel(recording)}  (open it with: rerun {recording})")
    console.print(where)
    steps_text = ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items() if k != "total")
    console.print(f"demo finished in {seconds['total']:.1f} s ({steps_text})"
                  + (f"; reused: {', '.join(reused)}" if reused else ""))
    return {"out": out, "store": store_path, "split": split, "predictions": pred_paths, "report": report,
            "recording": recording, "results": results, "against": against, "reused": reused, "seconds": seconds}
