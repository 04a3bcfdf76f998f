"""Training and inference of the two models at the small preset, on this CPU with 2 torch threads.

Both built-in models, ``cnn`` (the baseline) and ``convlstm`` (the paper's CNN + ConvLSTM), at
the ``small`` preset (192 x 192 cells, 7 channels), on real windows of the store
``/tmp/benchmark-small.zarr`` (or ``DOGMA_BENCH_STORE``; else one sequence of
``datasets/benchmark-small.toml`` built here):

- training frames/s: forward + ``grid_loss`` + backward + Adam step on a window of T = 8 frames at
  batch 1, on the whole grid and on 96 x 96 crops (as ``dogma-bench train --crop 96``);
- inference ms/frame (eval, ``no_grad``): online, one frame per call with the state carried, and
  one 8-frame window per call; and the decoding of an output frame (``decode_frame``: candidates,
  rotated NMS) on the untrained network's outputs (the worst case: ``max_candidates`` cells
  enter the NMS) and on the label targets of the same frame (a perfect predictor's outputs);
- peak memory of each measurement: it runs in a fresh subprocess, and the figure is
  ``getrusage(RUSAGE_SELF).ru_maxrss`` at its end minus ``ru_maxrss`` after the imports and the
  loading of its input batch (so: weights, optimiser state, activations, gradients, workspace).

Baselines in the same run: the CNN for the ConvLSTM (ratios convlstm / cnn), and for training the
data + target pipeline alone (``TargetWindows`` items: reading the window, encoding the targets),
frames/s, so one sees whether training is compute- or input-bound. No target: reported figures.
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATASETS = ROOT / "datasets"
DEFAULT_STORE = "/tmp/benchmark-small.zarr"
MODELS = ("cnn", "convlstm")
WINDOW, CROP, THREADS = 8, 96, 2
TARGET_KEYS = ("static", "iou", "dw", "dl", "dori", "a_max")
MEMORY_METHOD = ("fresh subprocess per measurement (started from a small launcher process, so that it inherits no "
                 "high-water mark); getrusage(RUSAGE_SELF).ru_maxrss at its end minus ru_maxrss after the imports and "
                 "the loading of its inputs (read from .npy files: no transient copy)")
# a small process between the benchmark (which may hold gigabytes) and the measuring process: Linux
# carries the RSS high-water mark of the process image replaced by exec into ru_maxrss
LAUNCHER = "import subprocess, sys; sys.exit(subprocess.call(sys.argv[1:]))"


@contextmanager
def benchmark_store():
    """``(path, real)``: the real benchmark store if there is one, else one sequence built in a temp dir."""
    path = os.environ.get("DOGMA_BENCH_STORE") or DEFAULT_STORE
    if Path(path).exists():
        yield path, True
        return
    from dogma_bench.pipeline import build_store

    work = Path(tempfile.mkdtemp(prefix="dogma-bench-models-"))
    try:
        out = work / "benchmark-small.zarr"
        build_store(DATASETS / "benchmark-small.toml", out, sequences=1, workers=1, progress=False)
        yield str(out), False
    finally:
        shutil.rmtree(work, ignore_errors=True)


def split_with_windows(store, window: int = WINDOW) -> str:
    """``train`` where it has a window, else the first split that has one (a one-sequence store)."""
    for split in ("train", "val", "test"):
        if any(store.frames(s) >= window for s in store.split(split)):
            return split
    raise RuntimeError(f"the store has no sequence of {window} frames")


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _rss_mb() -> float | None:
    try:
        return int(Path("/proc/self/statm").read_text().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError):
        return None


def _save_batch(batch: dict, folder: Path) -> None:
    folder.mkdir(parents=True)
    for k in ("x", *TARGET_KEYS):
        np.save(folder / f"{k}.npy", batch[k].numpy())


def _load(folder: str, keys) -> dict:
    import torch

    return {k: torch.from_numpy(np.load(Path(folder) / f"{k}.npy")) for k in keys}


# ---------------------------------------------------------------- the worker (one measurement)

def _measure(spec: dict) -> dict:
    """One measurement in this (fresh) process: ``spec`` names the model, the kind and the batch file."""
    import torch

    from dogma_bench.models import create_model, run_model
    from dogma_bench.models.decode import decode_frame
    from dogma_bench.models.loss import grid_loss

    torch.set_num_threads(THREADS)
    torch.manual_seed(0)
    kind = spec["kind"]
    inherited = _maxrss_mb()
    batch = _load(spec["batch"], ("x", *TARGET_KEYS) if kind == "train" else ("x",))
    x = batch["x"]
    targets = {k: batch[k] for k in TARGET_KEYS if k in batch}
    base, base_rss = _maxrss_mb(), _rss_mb()
    model = create_model(spec["model"], "small")
    warmup, repeats = spec["warmup"], spec["repeats"]
    T = x.shape[1]
    out: dict = {"parameters": sum(p.numel() for p in model.parameters())}
    times = []
    if kind == "train":
        model.train()
        opt = torch.optim.Adam(model.parameters(), lr=1e-4)
        for i in range(warmup + repeats):
            t0 = time.perf_counter()
            output, _ = run_model(model, x)
            loss, _ = grid_loss(output, targets)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            if i >= warmup:
                times.append(time.perf_counter() - t0)
        step = statistics.median(times)
        out.update(step_s=round(step, 3), frames_per_s=round(T / step, 3), loss=round(float(loss), 3))
    elif kind in ("online", "window"):
        model.eval()
        with torch.no_grad():
            for i in range(warmup + repeats):
                t0 = time.perf_counter()
                if kind == "online":
                    state = None
                    for t in range(T):
                        output, state = run_model(model, x[:, t : t + 1], state)
                else:
                    output, _ = run_model(model, x)
                if i >= warmup:
                    times.append(time.perf_counter() - t0)
        out["ms_per_frame"] = round(1e3 * statistics.median(times) / T, 2)
    else:
        raise ValueError(f"unknown measurement {kind!r}")
    out["peak_mb"] = round(_maxrss_mb() - base, 1)
    out["baseline_maxrss_mb"] = round(base, 1)
    out["baseline_rss_mb"] = round(base_rss, 1) if base_rss else None
    out["maxrss_at_start_mb"] = round(inherited, 1)
    if kind == "window" and spec.get("decode"):  # after the memory figure: the label targets are large
        targets = _load(spec["batch"], TARGET_KEYS)
        from dogma_bench.grid import GridSpec
        from dogma_bench.store import open_store
        from dogma_bench.train.data import store_anchors

        store = open_store(spec["store"])
        grid, anchors = GridSpec(x.shape[-2], x.shape[-1], store.grid.resolution), store_anchors(store)
        label_frames = [{"static": targets["static"][0, t].numpy(), **{k: targets[k][0, t].numpy()
                         for k in ("iou", "dw", "dl", "dori")}} for t in range(T)]
        for name, frames in (("decode_untrained", [output.frame(0, t) for t in range(T)]), ("decode_labels", label_frames)):
            decode_frame(frames[0], grid, anchors)  # compile
            t0 = time.perf_counter()
            boxes = [decode_frame(f, grid, anchors)[0] for f in frames]
            out[f"{name}_ms_per_frame"] = round(1e3 * (time.perf_counter() - t0) / T, 2)
            out[f"{name}_boxes_per_frame"] = round(sum(len(b) for b in boxes) / T, 1)
    return out


def _in_subprocess(spec: dict) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": str(THREADS), "MKL_NUM_THREADS": str(THREADS)}
    proc = subprocess.run([sys.executable, "-S", "-c", LAUNCHER, sys.executable, "-m", "benchmarks.models", "--measure",
                           json.dumps(spec)], cwd=ROOT,
                          env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"measurement {spec['model']}/{spec['kind']} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------- the data + target pipeline

def _pipeline(path: str, split: str, crop: int | None, n: int) -> tuple[dict, dict]:
    """Frames/s of reading windows alone and of whole training items; returns (figures, a batch)."""
    from dogma_bench.store import open_store
    from dogma_bench.store.torch_dataset import DogmaWindows
    from dogma_bench.train.data import TargetWindows, collate_targets, store_anchors

    store = open_store(path)
    windows = DogmaWindows(path, split, window=WINDOW, stride=4)
    ds = TargetWindows(windows, store.grid, store_anchors(store), crop=crop)
    picks = np.linspace(0, len(ds) - 1, min(n, len(ds))).round().astype(int).tolist()
    windows[picks[0]]  # open the store, read the box table of the first sequence
    t0 = time.perf_counter()
    for i in picks:
        windows[i]
    read_s = time.perf_counter() - t0
    ds[picks[0]]  # compile the target encoder
    t0 = time.perf_counter()
    items = [ds[i] for i in picks]
    item_s = time.perf_counter() - t0
    frames = WINDOW * len(picks)
    figures = {"items": len(picks), "read_frames_per_s": round(frames / read_s, 1),
               "items_frames_per_s": round(frames / item_s, 1), "item_ms": round(1e3 * item_s / len(picks), 1)}
    return figures, collate_targets([items[0]])


def _ratio(a, b):
    return round(a / b, 3) if a and b else None


def run(quick: bool = False) -> dict:
    import torch

    # (warm-up, timed) repetitions; quick: a smoke run, its figures include first-call costs
    reps = {"train": (0, 1) if quick else (2, 5), "online": (1, 1) if quick else (2, 10),
            "window": (1, 1) if quick else (2, 10)}
    work = Path(tempfile.mkdtemp(prefix="dogma-bench-models-"))
    try:
        with benchmark_store() as (path, real):
            from dogma_bench.store import open_store

            store = open_store(path)
            split = split_with_windows(store)
            torch.set_num_threads(THREADS)
            result: dict = {"store": path if real else "one sequence of datasets/benchmark-small.toml (built here)",
                            "real_store": real, "split": split, "preset": "small",
                            "grid": f"{store.grid.rows}x{store.grid.cols}", "channels": len(store.channels),
                            "window": WINDOW, "batch": 1, "crop": CROP, "torch_threads": THREADS,
                            "memory_method": MEMORY_METHOD, "pipeline": {}}
            batches = {}
            for label, crop in (("full", None), (f"crop{CROP}", CROP)):
                figures, batch = _pipeline(path, split, crop, 2 if quick else 12)
                result["pipeline"][label] = figures
                batches[label] = work / f"batch-{label}"
                _save_batch(batch, batches[label])
            for name in MODELS:
                r: dict = {}
                for label in batches:
                    r[f"train_{label}"] = _in_subprocess({"model": name, "kind": "train", "batch": str(batches[label]),
                                                          "warmup": reps["train"][0], "repeats": reps["train"][1]})
                for kind in ("online", "window"):
                    r[f"infer_{kind}"] = _in_subprocess({"model": name, "kind": kind, "batch": str(batches["full"]),
                                                         "warmup": reps[kind][0], "repeats": reps[kind][1],
                                                         "decode": True, "store": path})
                r["parameters"] = r["train_full"]["parameters"]
                for v in r.values():
                    if isinstance(v, dict):
                        v.pop("parameters", None)
                result[name] = r
    finally:
        shutil.rmtree(work, ignore_errors=True)

    cnn, lstm = result["cnn"], result["convlstm"]
    result["convlstm_over_cnn"] = {
        **{f"train_{k}_step_time": _ratio(lstm[f"train_{k}"]["step_s"], cnn[f"train_{k}"]["step_s"]) for k in batches},
        **{f"infer_{k}_ms_per_frame": _ratio(lstm[f"infer_{k}"]["ms_per_frame"], cnn[f"infer_{k}"]["ms_per_frame"])
           for k in ("online", "window")},
        **{f"peak_mb_{m}": _ratio(lstm[m]["peak_mb"], cnn[m]["peak_mb"]) for m in
           [f"train_{k}" for k in batches] + ["infer_online", "infer_window"]},
        "parameters": _ratio(lstm["parameters"], cnn["parameters"]),
    }
    # > 1: the pipeline delivers frames faster than training consumes them (compute-bound); with
    # DataLoader workers = 0 (the trainer's default) the item time adds to every step
    result["pipeline_over_training"] = {
        f"{name}_{k}": _ratio(result["pipeline"][k]["items_frames_per_s"], result[name][f"train_{k}"]["frames_per_s"])
        for name in MODELS for k in batches}
    result["data_share_of_step_workers_0"] = {
        f"{name}_{k}": round((WINDOW / result["pipeline"][k]["items_frames_per_s"])
                             / (WINDOW / result["pipeline"][k]["items_frames_per_s"] + result[name][f"train_{k}"]["step_s"]), 3)
        for name in MODELS for k in batches}
    result["target"] = "none (reported)"
    result["quick"] = quick
    _print(result, list(batches))
    return result


def _print(result: dict, labels: list[str]) -> None:
    from rich.table import Table

    from benchmarks.summary import wide_console

    table = Table(title=f"models at the small preset ({result['grid']}, {result['channels']} channels, T={WINDOW}, "
                        f"batch 1, {THREADS} torch threads; memory: ru_maxrss delta in a fresh process)")
    for col in ("measurement", "cnn", "convlstm", "convlstm / cnn", "cnn peak MB", "convlstm peak MB"):
        table.add_column(col, justify="left" if col == "measurement" else "right")
    cnn, lstm, ratio = result["cnn"], result["convlstm"], result["convlstm_over_cnn"]
    for k in labels:
        m = f"train_{k}"
        table.add_row(f"train frames/s ({k})", f"{cnn[m]['frames_per_s']:.2f}", f"{lstm[m]['frames_per_s']:.2f}",
                      f"{ratio[f'{m}_step_time']:.2f} (step time)", f"{cnn[m]['peak_mb']:.0f}", f"{lstm[m]['peak_mb']:.0f}")
    for k in ("online", "window"):
        m = f"infer_{k}"
        table.add_row(f"inference ms/frame ({k})", f"{cnn[m]['ms_per_frame']:.1f}", f"{lstm[m]['ms_per_frame']:.1f}",
                      f"{ratio[f'{m}_ms_per_frame']:.2f}", f"{cnn[m]['peak_mb']:.0f}", f"{lstm[m]['peak_mb']:.0f}")
    for d in ("untrained", "labels"):
        key = f"decode_{d}_ms_per_frame"
        table.add_row(f"decode ms/frame ({d} outputs)", f"{cnn['infer_window'][key]:.1f}", f"{lstm['infer_window'][key]:.1f}",
                      "", "", "")
    table.add_row("parameters", f"{cnn['parameters']:,}", f"{lstm['parameters']:,}", f"{ratio['parameters']:.2f}", "", "")
    wide_console(130).print(table)
    for k in labels:
        p = result["pipeline"][k]
        print(f"data + targets ({k}): {p['items_frames_per_s']} frames/s (reading alone {p['read_frames_per_s']}); "
              f"x training: cnn {result['pipeline_over_training'][f'cnn_{k}']}, convlstm "
              f"{result['pipeline_over_training'][f'convlstm_{k}']} (> 1: compute-bound); share of a step with 0 "
              f"workers: cnn {result['data_share_of_step_workers_0'][f'cnn_{k}']:.0%}, convlstm "
              f"{result['data_share_of_step_workers_0'][f'convlstm_{k}']:.0%}")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--measure":
        print(json.dumps(_measure(json.loads(sys.argv[2]))))
    else:
        print("run it with `python -m benchmarks models`", file=sys.stderr)
        raise SystemExit(2)
