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
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from dogma_bench.atomic import write_text_atomic
from dogma_bench.conventions import NAIVE_MODEL
from dogma_bench.errors import DogmaBenchError

__all__ = ["DEMO_RECIPE", "DEMO_SEED", "DemoError", "demo_recipe", "run_demo"]

DEMO_SEED = 1
MARKER = "demo.json"
MARKER_FORMAT = "dogma-bench-demo"
MARKER_VERSION = 1
MODELS = (NAIVE_MODEL, "cnn", "convlstm")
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
curb_parking = 0.45
kiosks = 3.0
columns = 3.0

[agents.pedestrian]
count = 36
stop_probability = 0.1
behind_occluders = 0.9
group_probability = 0.5
group_max = 4

[agents.cyclist]
count = 3

[agents.car]
count = 9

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
    write_text_atomic(out / MARKER, json.dumps(marker, indent=2, sort_keys=True) + "\n")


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


def _predict(name: str, checkpoint: Path | None, store, split: str, advance, out: Path) -> tuple[dict, object, dict]:
    """Predict ``split`` with one model into the prediction set ``out`` (replaced atomically);
    returns ``(meta, boxes, dynamic)``; ``advance(frames)`` after each sequence."""
    if checkpoint is None:
        from dogma_bench.evaluate.reference import naive_prediction_set

        return naive_prediction_set(store, split, out=out, model=name, progress=lambda seq: advance(store.frames(seq)),
                                    overwrite=True)
    from dogma_bench.models.predict import predict_checkpoint

    return predict_checkpoint(checkpoint, store, split, out=out, progress=lambda seq, frames: advance(frames), overwrite=True)


@dataclass
class _Run:
    """What every step of a demo run shares: its folder, console, marker and bookkeeping."""

    out: Path
    console: object
    marker: dict
    seconds: dict[str, float] = field(default_factory=dict)
    reused: list[str] = field(default_factory=list)

    @property
    def steps(self) -> dict:
        return self.marker.setdefault("steps", {})

    def rel(self, path: Path) -> str:
        return str(path.relative_to(self.out))

    def save_marker(self) -> None:
        _write_marker(self.out, self.marker)


def _step_data(run: _Run, the_recipe, sequences: int, workers: int | None) -> tuple[Path, object]:
    """1. Build (or reuse) the seed-1 data set; returns its path and the open store."""
    from dogma_bench.pipeline import build_store
    from dogma_bench.store import open_store

    t0 = time.perf_counter()
    store_path = run.out / "data" / f"{the_recipe.name}-seed{DEMO_SEED}-{sequences}seq.zarr"
    if _store_complete(store_path):
        run.reused.append("data")
        run.console.print(f"[green]✓[/] data set: reusing {run.rel(store_path)} ({sequences} sequences, seed {DEMO_SEED})")
    else:
        store_path.parent.mkdir(parents=True, exist_ok=True)
        run.console.print(f"[bold]1/4[/] building {sequences} sequences of '{the_recipe.name}' "
                          f"({the_recipe.frames} frames, {the_recipe.grid} grid), seed {DEMO_SEED} → {run.rel(store_path)}")
        n_workers = workers if workers is not None else max(1, min(os.cpu_count() or 1, sequences))
        build_store(the_recipe, store_path, sequences=sequences, seed=DEMO_SEED, workers=n_workers, progress=True)
    run.seconds["data"] = time.perf_counter() - t0
    return store_path, open_store(store_path)


def _step_predictions(run: _Run, store, split: str, paths: dict[str, Path]) -> tuple[dict, dict[str, str], dict[str, Path]]:
    """2. Predict with the naive reference and each checkpoint, unless a current prediction set exists.

    Returns ``(sources {name: checkpoint or None}, shas {name: sha256}, prediction paths {name: path})``.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from dogma_bench.models.checkpoint import file_sha256
    from dogma_bench.naive import naive_sha256

    t0 = time.perf_counter()
    pred_dir = run.out / "predictions"
    pred_dir.mkdir(exist_ok=True)
    sources = {NAIVE_MODEL: None, **paths}
    shas = {name: (naive_sha256() if ckpt is None else file_sha256(ckpt)) for name, ckpt in sources.items()}
    pred_paths = {name: pred_dir / f"{name}.zarr" for name in sources}
    todo = [n for n in sources if not _predictions_current(pred_paths[n], shas[n], store, split)]
    for name in sources:
        if name not in todo:
            run.console.print(f"[green]✓[/] predictions: reusing {run.rel(pred_paths[name])}")
    if todo:
        run.console.print(f"[bold]2/4[/] predicting the {split} split with {', '.join(todo)}")
        total = sum(store.frames(s) for s in store.split(split))
        with Progress(TextColumn("[bold]predict[/] {task.description:>14}"), BarColumn(), MofNCompleteColumn(),
                      TextColumn("frames"), TimeElapsedColumn(), console=run.console) as bar:
            tasks = {name: bar.add_task(name, total=total) for name in todo}
            for name in todo:
                meta, _, _ = _predict(name, sources[name], store, split,
                                      lambda frames, task=tasks[name]: bar.update(task, advance=frames), pred_paths[name])
                bar.update(tasks[name], completed=total, description=f"{name} ({meta['ms_per_frame']:.0f} ms/frame)")
    else:
        run.reused.append("predictions")
    run.seconds["predictions"] = time.perf_counter() - t0
    return sources, shas, pred_paths


def _step_report(run: _Run, store, store_path: Path, split: str, shas: dict[str, str],
                 pred_paths: dict[str, Path]) -> tuple[Path, dict, str]:
    """3. Score every prediction set side by side (or reuse the report); print the table.

    Returns ``(report folder, results, against)``.
    """
    from dogma_bench.evaluate import evaluate

    t0 = time.perf_counter()
    report = run.out / "report"
    report_key = _key(store.fingerprint, split, [(n, shas[n]) for n in pred_paths])
    metrics = report / "metrics.json"
    results = against = None
    if run.steps.get("report") == report_key and all((report / f).is_file() for f in REPORT_FILES):
        try:
            saved = json.loads(metrics.read_text(encoding="utf-8"))
            results, against = saved["models"], saved["against"]
            run.reused.append("report")
            run.console.print(f"[green]✓[/] report: reusing {run.rel(report)}/")
        except (OSError, ValueError, KeyError):
            results = None
    if results is None:
        run.steps.pop("report", None)
        run.save_marker()
        with run.console.status(f"[bold]3/4[/] scoring {len(pred_paths)} prediction sets side by side → {run.rel(report)}/"):
            results, against = evaluate([str(p) for p in pred_paths.values()], str(store_path), split=split, out=report,
                                        overwrite=True)  # the demo's own folder: a stale report is replaced
        run.steps["report"] = report_key
        run.save_marker()
        run.console.print(f"[green]✓[/] scored {len(pred_paths)} prediction sets → {run.rel(report)}/")
    from dogma_bench.evaluate.console import print_scores

    print_scores(run.console, results, against, run.rel(report / "table.md"))
    run.seconds["report"] = time.perf_counter() - t0
    return report, results, against


def _step_recording(run: _Run, store, store_path: Path, split: str, shas: dict[str, str],
                    pred_paths: dict[str, Path]) -> Path:
    """4. Record the first scored sequence with the ConvLSTM's predictions (or reuse it); returns the .rrd."""
    from dogma_bench.viz import write_recording

    t0 = time.perf_counter()
    sequence = store.split(split)[0]
    recording = run.out / "recording" / f"{sequence}-convlstm.rrd"
    rec_key = _key(store.fingerprint, sequence, shas["convlstm"])
    if run.steps.get("recording") == rec_key and recording.is_file():
        run.reused.append("recording")
        run.console.print(f"[green]✓[/] recording: reusing {run.rel(recording)}")
    else:
        run.steps.pop("recording", None)
        run.save_marker()
        recording.parent.mkdir(exist_ok=True)
        with run.console.status(f"[bold]4/4[/] recording {sequence} with the convlstm predictions → {run.rel(recording)}"):
            write_recording(str(store_path), sequence, recording, predictions=str(pred_paths["convlstm"]))
        run.steps["recording"] = rec_key
        run.save_marker()
        run.console.print(f"[green]✓[/] wrote {run.rel(recording)} ({recording.stat().st_size / 1e6:.1f} MB)")
    run.seconds["recording"] = time.perf_counter() - t0
    return recording


def _print_outputs(run: _Run, store, store_path: Path, pred_paths: dict[str, Path], report: Path, recording: Path) -> None:
    """5. Where everything is, and how long each step took."""
    from rich.table import Table

    where = Table(title=f"demo outputs in {run.out}", show_header=False)
    where.add_row("data set", f"{run.rel(store_path)}  ({len(store.sequences)} sequences, seed {DEMO_SEED}, all scored)")
    where.add_row("predictions", ", ".join(run.rel(p) for p in pred_paths.values()))
    where.add_row("report", f"{run.rel(report)}/  ({', '.join(REPORT_FILES)})")
    where.add_row("recording", f"{run.rel(recording)}  (open it with: rerun {recording})")
    run.console.print(where)
    steps_text = ", ".join(f"{k} {v:.1f} s" for k, v in run.seconds.items() if k != "total")
    run.console.print(f"demo finished in {run.seconds['total']:.1f} s ({steps_text})"
                      + (f"; reused: {', '.join(run.reused)}" if run.reused else ""))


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
    run = _Run(out, console, _make_out(out, shown))
    split = "test"
    console.print(f"[bold]dogma-bench demo[/] → {out}")

    store_path, store = _step_data(run, the_recipe, sequences, workers)
    _, shas, pred_paths = _step_predictions(run, store, split, paths)
    report, results, against = _step_report(run, store, store_path, split, shas, pred_paths)
    recording = _step_recording(run, store, store_path, split, shas, pred_paths)
    run.seconds["total"] = time.perf_counter() - started
    _print_outputs(run, store, store_path, pred_paths, report, recording)
    return {"out": out, "store": store_path, "split": split, "predictions": pred_paths, "report": report,
            "recording": recording, "results": results, "against": against, "reused": run.reused, "seconds": run.seconds}
