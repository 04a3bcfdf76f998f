"""Both models at the paper preset (901 x 901 cells, 7 channels) on a GPU: forward and training step.

Run on a GPU machine (not part of the default ``python -m benchmarks`` list)::

    python -m benchmarks.gpu_paper                      # cuda, T = 8, 3 warm-up + 10 timed steps
    python -m benchmarks.gpu_paper --device cpu --steps 1 --frames 2   # smoke test on a CPU

For ``cnn`` (the baseline) and ``convlstm``, on random but plausible inputs and targets of the
right shapes (DOGMa masses in [0, 1] summing to at most 1, velocities and variances of sensible
size; a few percent object cells with label IoUs and offsets, the rest background):

- forward, eval and ``no_grad``: online (T = 1 per call, the recurrent state carried from call
  to call) and one window of ``--frames`` frames per call, ms per frame;
- a training step: forward + ``grid_loss`` + backward + Adam step on one window of ``--frames``
  frames at batch 1, ms per step and frames/s;
- peak GPU memory of each (``torch.cuda.max_memory_allocated`` after
  ``reset_peak_memory_stats``; none on a CPU).

Timing: ``torch.cuda.synchronize()`` around each step, warm-up steps first, the median of the
timed steps. A measurement that runs out of memory is recorded as such and the others go on.
The table is printed and the figures written to ``benchmarks/results/gpu_paper.json`` (``--out``).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

from dogma_bench.grid import preset as grid_preset
from dogma_bench.models import HEADS, create_model, run_model
from dogma_bench.models.loss import grid_loss

RESULTS = Path(__file__).resolve().parent / "results"
MODELS = ("cnn", "convlstm")


def plausible_inputs(frames: int, rows: int, cols: int, device, generator: torch.Generator) -> torch.Tensor:
    """A DOGMa window ``[1, T, 7, rows, cols]``: masses, velocities (m/s), variances, covariance."""
    def r(*shape):
        return torch.rand(*shape, generator=generator, device=device)

    shape = (1, frames, 1, rows, cols)
    m_occ = r(*shape) * (r(*shape) < 0.15)
    m_free = (1 - m_occ) * r(*shape)
    vel = torch.randn(1, frames, 2, rows, cols, generator=generator, device=device) * 2.0
    var = 0.5 + 20.0 * r(1, frames, 2, rows, cols)
    cov = (r(*shape) - 0.5) * var[:, :, :1]
    return torch.cat([m_occ, m_free, vel, var, cov], dim=2).contiguous()


def plausible_targets(frames: int, rows: int, cols: int, device, generator: torch.Generator) -> dict[str, torch.Tensor]:
    """Targets of ``grid_loss``: static [1,T,r,c], iou [1,T,120,r,c], dw/dl [1,T,10,...], dori [1,T,12,...], a_max."""
    def r(*shape):
        return torch.rand(*shape, generator=generator, device=device)

    obj = (r(1, frames, rows, cols) < 0.02).float()
    a_max = obj * (0.3 + 0.6 * r(1, frames, rows, cols))
    static = ((r(1, frames, rows, cols) < 0.1).float() * (1 - obj))
    iou = a_max.unsqueeze(2) * r(1, frames, HEADS["iou"], rows, cols)
    mask = obj.unsqueeze(2)
    dw = mask * 0.1 * torch.randn(1, frames, HEADS["dw"], rows, cols, generator=generator, device=device)
    dl = mask * 0.1 * torch.randn(1, frames, HEADS["dl"], rows, cols, generator=generator, device=device)
    dori = mask * 0.26 * (2 * r(1, frames, HEADS["dori"], rows, cols) - 1)
    return {"static": static, "iou": iou, "dw": dw, "dl": dl, "dori": dori, "a_max": a_max}


class _Timer:
    def __init__(self, device: torch.device):
        self.cuda = device.type == "cuda"

    def sync(self) -> None:
        if self.cuda:
            torch.cuda.synchronize()

    def reset_peak(self) -> None:
        if self.cuda:
            torch.cuda.empty_cache()
            torch.cuda.reset_peak_memory_stats()

    def peak_mb(self) -> float | None:
        return round(torch.cuda.max_memory_allocated() / 2**20, 1) if self.cuda else None


def _timed(fn, warmup: int, steps: int, timer: _Timer) -> float:
    """Median seconds of ``fn()`` over ``steps`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    timer.sync()
    times = []
    for _ in range(steps):
        timer.sync()
        t0 = time.perf_counter()
        fn()
        timer.sync()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _oom_types() -> tuple:
    types = [getattr(torch, "OutOfMemoryError", None), getattr(torch.cuda, "OutOfMemoryError", None)]
    return tuple(t for t in types if t is not None) or (RuntimeError,)


def measure_model(name: str, preset: str, device: torch.device, frames: int, warmup: int, steps: int,
                  seed: int = 0) -> dict:
    grid = grid_preset(preset)
    timer = _Timer(device)
    gen = torch.Generator(device=device).manual_seed(seed)
    torch.manual_seed(seed)
    model = create_model(name, preset).to(device)
    out: dict = {"parameters": sum(p.numel() for p in model.parameters())}
    x = plausible_inputs(frames, grid.rows, grid.cols, device, gen)

    def guarded(key: str, measurement) -> None:
        timer.reset_peak()
        try:
            out[key] = measurement()
            out[key]["peak_mb"] = timer.peak_mb()
        except _oom_types() as err:
            if "out of memory" not in str(err).lower() and not type(err).__name__.endswith("OutOfMemoryError"):
                raise
            out[key] = {"error": "out of memory", "peak_mb": timer.peak_mb()}
        finally:
            if device.type == "cuda":
                torch.cuda.empty_cache()

    def online() -> dict:
        model.eval()
        state = [None]
        t = [0]

        def step():
            frame = x[:, t[0] % frames : t[0] % frames + 1]
            _, state[0] = run_model(model, frame, state[0])
            t[0] += 1

        with torch.no_grad():
            s = _timed(step, warmup, max(steps, 1), timer)
        return {"ms_per_frame": round(1e3 * s, 2)}

    def window() -> dict:
        model.eval()
        with torch.no_grad():
            s = _timed(lambda: run_model(model, x), warmup, steps, timer)
        return {"ms_per_window": round(1e3 * s, 2), "ms_per_frame": round(1e3 * s / frames, 2)}

    def train() -> dict:
        model.train()
        targets = plausible_targets(frames, grid.rows, grid.cols, device, gen)
        opt = torch.optim.Adam(model.parameters(), lr=1e-4, weight_decay=1e-7)
        losses = []

        def step():
            output, _ = run_model(model, x)
            loss, _ = grid_loss(output, targets)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            losses.append(loss.detach())

        s = _timed(step, warmup, steps, timer)
        return {"ms_per_step": round(1e3 * s, 1), "frames_per_s": round(frames / s, 2),
                "loss_finite": bool(torch.isfinite(torch.stack(losses)).all())}

    guarded("forward_online", online)
    guarded("forward_window", window)
    guarded("train_step", train)
    return out


def _device_info(device: torch.device) -> dict:
    info = {"device": str(device), "torch": torch.__version__, "python": platform.python_version()}
    if device.type == "cuda":
        props = torch.cuda.get_device_properties(device)
        info.update(name=props.name, memory_gb=round(props.total_memory / 2**30, 1), cuda=torch.version.cuda,
                    cudnn=torch.backends.cudnn.version(), cudnn_tf32=torch.backends.cudnn.allow_tf32,
                    matmul_precision=torch.get_float32_matmul_precision())
    else:
        info.update(name=platform.processor() or platform.machine(), threads=torch.get_num_threads())
    return info


def run(device: str = "cuda", steps: int = 10, frames: int = 8, warmup: int | None = None, preset: str = "paper",
        models=MODELS, out: str | Path | None = RESULTS / "gpu_paper.json", quiet: bool = False) -> dict:
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("no CUDA device here; run with --device cpu for a smoke test")
    if warmup is None:
        warmup = 3 if dev.type == "cuda" else 0
    if dev.type == "cuda":
        torch.backends.cudnn.benchmark = True
    grid = grid_preset(preset)
    result = {"preset": preset, "grid": f"{grid.rows}x{grid.cols}", "channels": 7, "frames": frames, "batch": 1,
              "warmup": warmup, "steps": steps, "cudnn_benchmark": dev.type == "cuda",
              "machine": _device_info(dev)}
    for name in models:
        result[name] = measure_model(name, preset, dev, frames, warmup, steps)
    cnn, lstm = result.get("cnn"), result.get("convlstm")
    if cnn and lstm:
        ratios = {}
        for key, field in (("forward_online", "ms_per_frame"), ("forward_window", "ms_per_frame"), ("train_step", "ms_per_step")):
            a, b = lstm[key].get(field), cnn[key].get(field)
            ratios[key] = round(a / b, 3) if a and b else None
        result["convlstm_over_cnn"] = ratios
    if not quiet:
        _print(result)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(json.dumps(result, indent=2) + "\n")
        if not quiet:
            print(f"written to {out}")
    return result


def _print(result: dict) -> None:
    from rich.table import Table

    from benchmarks.summary import fmt_number, wide_console

    m = result["machine"]
    table = Table(title=f"{result['preset']} preset ({result['grid']}, 7 channels), T={result['frames']}, batch 1 on "
                        f"{m['name']} ({m['device']}); median of {result['steps']} after {result['warmup']} warm-up")
    for col in ("model", "forward ms/frame (T=1 online)", f"forward ms/frame (T={result['frames']} window)",
                "train ms/step", "train frames/s", "peak MB fwd online / window / train"):
        table.add_column(col, justify="left" if col == "model" else "right")

    def fmt(d: dict, key: str) -> str:
        return d.get("error", "?") if key not in d else fmt_number(d[key])

    def peak(d: dict) -> str:
        return "-" if d.get("peak_mb") is None else f"{d['peak_mb']:.0f}"

    for name in MODELS:
        r = result.get(name)
        if not r:
            continue
        on, win, tr = r["forward_online"], r["forward_window"], r["train_step"]
        table.add_row(name, fmt(on, "ms_per_frame"), fmt(win, "ms_per_frame"), fmt(tr, "ms_per_step"),
                      fmt(tr, "frames_per_s"), f"{peak(on)} / {peak(win)} / {peak(tr)}")
    if "convlstm_over_cnn" in result:
        q = result["convlstm_over_cnn"]
        table.add_row("convlstm / cnn", *[("-" if q[k] is None else f"{q[k]:.2f}") for k in ("forward_online", "forward_window", "train_step")], "", "")
    wide_console(130).print(table)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.gpu_paper", description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cuda", help="torch device (default cuda; cpu for a smoke test)")
    parser.add_argument("--steps", type=int, default=10, help="timed steps per measurement (median; default 10)")
    parser.add_argument("--warmup", type=int, default=None, help="warm-up steps (default 3 on cuda, 0 on cpu)")
    parser.add_argument("--frames", type=int, default=8, help="window length T (default 8)")
    parser.add_argument("--preset", default="paper", choices=("tiny", "small", "paper"), help="grid preset (default paper)")
    parser.add_argument("--models", default=",".join(MODELS), help="comma-separated (default cnn,convlstm)")
    parser.add_argument("--out", default=str(RESULTS / "gpu_paper.json"), help="JSON output ('' for none)")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.frames < 1 or (args.warmup is not None and args.warmup < 0):
        parser.error("--steps and --frames must be >= 1, --warmup >= 0")
    run(device=args.device, steps=args.steps, frames=args.frames, warmup=args.warmup, preset=args.preset,
        models=[m for m in args.models.split(",") if m], out=args.out or None)
    return 0


if __name__ == "__main__":
    sys.exit(main())
