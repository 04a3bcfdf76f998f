"""``dogma-bench train``, ``predict`` and ``models``: train a model, run it into a prediction set."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Optional

import typer

from dogma_bench.cli.app import app
from dogma_bench import choices as named
from dogma_bench.cli.options import (DEFAULT_CODE, DEFAULT_TEAM, Code, DataStore, NewPredictions, Overwrite, PredictSplit, Team,
                                     choices)

ChannelSet = choices("ChannelSet", named.CHANNEL_SETS)
Loss = choices("Loss", named.LOSSES)
Supervision = choices("Supervision", named.SUPERVISIONS)
OccludedLabels = choices("OccludedLabels", named.OCCLUDED_LABELS)
LrSchedule = choices("LrSchedule", named.LR_SCHEDULES)
ScoreForm = choices("ScoreForm", named.SCORE_FORMS)
MemoryLayout = choices("MemoryLayout", named.MEMORY_LAYOUTS)
Bptt = choices("Bptt", named.BPTT_MODES)
WithholdRegion = choices("WithholdRegion", named.WITHHOLD_REGIONS)


@app.command("models")
def models_cmd() -> None:
    """List the models that can be named (built-in, installed plugins); any package.module:Class works too."""
    import inspect
    import textwrap

    from dogma_bench.models import ModelError, available_models, model_class

    for name in available_models():
        try:
            cls = model_class(name)
        except ModelError as err:  # one broken plugin must not hide the others
            typer.echo(f"{name}  (cannot be loaded: {err})")
            continue
        # the docstring's first paragraph, whole: its first line alone may stop mid-sentence
        paragraph = " ".join((inspect.getdoc(cls) or "").split("\n\n")[0].split())
        typer.echo(f"{name}  {cls.__module__}:{cls.__name__}")
        if paragraph:
            typer.echo(textwrap.fill(paragraph, width=88, initial_indent="    ", subsequent_indent="    "))


@app.command("train")
def train_cmd(
    model: str = typer.Option("convlstm", "--model", help="Model name (see `dogma-bench models`) or package.module:Class."),
    data: str = typer.Option(..., "--data", help="A labelled data set store; trains on its train split."),
    out: Path = typer.Option(..., "--out", help="Run folder: model.pt, config.json, last.pt, history.jsonl."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out where it stopped."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace what --out holds (refused otherwise)."),
    preset: Optional[str] = typer.Option(None, "--preset", help="Network preset tiny/small/paper (default: from the grid)."),
    channels: ChannelSet = typer.Option("all", "--channels", help="'all' seven DOGMa channels or 'masses' (m_occ, m_free)."),
    window: int = typer.Option(8, "--window", help="Frames per window (T, the BPTT truncation)."),
    stride: int = typer.Option(4, "--stride", help="Frames between window starts."),
    crop: Optional[int] = typer.Option(None, "--crop", help="Train on random crop x crop cells of the grid."),
    batch_size: int = typer.Option(1, "--batch-size", help="Windows per step and process."),
    epochs: Optional[int] = typer.Option(None, "--epochs",
                                         help="Passes over the training windows (default 1, unless --max-steps is given)."),
    max_steps: Optional[int] = typer.Option(None, "--max-steps",
                                            help="Stop after this many steps (with --epochs: whichever comes first)."),
    max_minutes: Optional[float] = typer.Option(None, "--max-minutes", help="Stop after this wall time (minutes)."),
    lr: float = typer.Option(1e-4, "--lr", help="Adam learning rate (paper: 1e-4)."),
    dropout: float = typer.Option(0.1, "--dropout", help="Dropout rate given to the model (paper: 0.1)."),
    seed: int = typer.Option(0, "--seed", help="Seed of weights, window order, crops and dropout."),
    threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for torch."),
    workers: int = typer.Option(0, "--workers", help="DataLoader worker processes."),
    checkpoint_every: int = typer.Option(200, "--checkpoint-every", help="Steps between checkpoints."),
    loss: Loss = typer.Option("balanced", "--loss", help="'balanced' (learns at small scale) or 'paper' (the paper's loss and network)."),
    supervision: Supervision = typer.Option("labels", "--supervision", help="Targets from the automatic 'labels' (the paper's protocol) or the simulator's 'truth'."),
    occluded_labels: OccludedLabels = typer.Option("ignore", "--occluded-labels", help="Label boxes carried through occlusions: 'ignore' them (as hidden truth) or train on them as 'positive'."),
    lr_schedule: LrSchedule = typer.Option("constant", "--lr-schedule", help="'constant' or 'cosine' (to 5 % of --lr over the run)."),
    warmup_steps: int = typer.Option(0, "--warmup-steps", help="Steps of linear learning-rate warm-up."),
    val_ap_every: int = typer.Option(0, "--val-ap-every", help="Steps between val-split AP measurements (the learning curve, and best.pt: the weights at the best; 0: none)."),
    score_form: ScoreForm = typer.Option("paper", "--score-form", help="With --loss balanced: the score term as the paper's weighted squared error ('paper') or cross-entropy ('bce')."),
    init_from: Optional[str] = typer.Option(None, "--init-from", help="Start from this checkpoint's weights where they fit (a warm start)."),
    memory: Optional[MemoryLayout] = typer.Option(None, "--memory", help="The recurrent path: 'paper' (default), 'normed' (normalised input, forget bias 3) or 'multiscale' (normed ConvLSTMs on the two coarsest skips too)."),
    bptt: Bptt = typer.Option("windows", "--bptt", help="'windows' (independent windows from a zero state) or 'stateful' (whole sequences, consecutive windows, state carried)."),
    burn_in: int = typer.Option(0, "--burn-in", help="Frames after a zero state that are run but not scored."),
    window_max: Optional[int] = typer.Option(None, "--window-max", help="With --bptt stateful: the window grows from --window to this."),
    window_curriculum_steps: int = typer.Option(0, "--window-curriculum-steps", help="Steps over which the window grows to --window-max."),
    withhold_rate: float = typer.Option(0.0, "--withhold-rate", help="Chance per window that a few frames' input is withheld (targets unchanged)."),
    withhold_frames: int = typer.Option(2, "--withhold-frames", help="Frames withheld in a row."),
    withhold_region: WithholdRegion = typer.Option("frame", "--withhold-region", help="'frame' (whole frames) or 'square' (a square of half the crop)."),
    truth_horizon: int = typer.Option(0, "--truth-horizon", help="With --supervision truth: hidden objects are positives for this many frames after last seen."),
    hidden_weight: float = typer.Option(1.0, "--hidden-weight", help="Loss weight of the cells of those hidden positives."),
) -> None:
    """Train a model on a data set's train split (truncated BPTT, Adam); under torchrun, with DDP."""
    import torch
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from dogma_bench.train import TrainConfig, TrainError, train
    from dogma_bench.train.distributed import world_size

    if threads is not None:
        if threads < 1:
            raise TrainError("--threads must be at least 1")
        torch.set_num_threads(threads)
    try:
        config = TrainConfig(model=model, preset=preset, channels=channels.value, window=window, stride=stride, crop=crop,
                             batch_size=batch_size, epochs=epochs, max_steps=max_steps, max_minutes=max_minutes, lr=lr,
                             dropout=dropout, seed=seed, workers=workers, checkpoint_every=checkpoint_every, loss=loss.value,
                             supervision=supervision.value, occluded_labels=occluded_labels.value, lr_schedule=lr_schedule.value,
                             warmup_steps=warmup_steps,
                             val_ap_every=val_ap_every, init_from=init_from, memory=memory.value if memory else None, bptt=bptt.value, burn_in=burn_in,
                             window_max=window_max, window_curriculum_steps=window_curriculum_steps,
                             withhold_rate=withhold_rate, withhold_frames=withhold_frames, withhold_region=withhold_region.value,
                             truth_horizon=truth_horizon, hidden_weight=hidden_weight,
                             balanced_loss={"score_form": score_form.value})
    except ValueError as err:
        raise TrainError(str(err)) from None
    quiet = world_size() > 1 and int(__import__("os").environ.get("RANK", "0")) != 0
    bar = Progress(TextColumn("[bold]train {task.fields[model]}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("loss {task.fields[loss]:.4g}  {task.fields[fps]:.1f} frames/s  epoch {task.fields[epoch]}"),
                   TimeElapsedColumn(), TimeRemainingColumn(), disable=quiet)
    task = None

    def show(p: dict) -> None:
        # the bar starts with the first finished step: a run that fails its checks shows none
        nonlocal task
        if task is None:
            typer.echo(f"training {model} until {p['limit']}")
            bar.start()
            task = bar.add_task("train", total=p["total"], model=model, loss=p["loss"], fps=0.0, epoch=0)
        bar.update(task, completed=p["step"], total=p["total"], loss=p["loss"], fps=p["frames_per_s"], epoch=p["epoch"])

    try:
        summary = train(config, data, out, resume=resume, progress=None if quiet else show, overwrite=overwrite)
    finally:
        bar.stop()
    if not quiet:
        val = summary["validation"]
        vtext = f", validation loss {val['loss']:.4g}" if val else ""
        typer.echo(f"trained {summary['steps']} steps ({summary['frames']} frames, stopped by {summary['limit']}) in "
                   f"{summary['wall_s'] / 60:.1f} min; last loss {summary['loss']:.4g}{vtext}; checkpoint {summary['model']}")


@app.command("predict")
def predict_cmd(
    checkpoint: Annotated[Path, typer.Option("--checkpoint", help="A model.pt written by dogma-bench train.")],
    data: DataStore,
    out: NewPredictions,
    split: PredictSplit = "test",
    model: Optional[str] = typer.Option(None, "--model", help="Model name; must match the checkpoint's (default: the checkpoint's). "
                                        "A package.module:Class checkpoint loads only with its name typed here (it imports that module)."),
    name: Optional[str] = typer.Option(None, "--name", help="Model name in the meta block (default: the model's)."),
    team: Team = DEFAULT_TEAM,
    code: Code = DEFAULT_CODE,
    score_threshold: Optional[float] = typer.Option(None, "--score-threshold", help="Lowest predicted IoU kept as a box (default: the checkpoint's tuned value, else 0.1)."),
    nms_iou: Optional[float] = typer.Option(None, "--nms-iou", help="Rotated IoU above which NMS suppresses a box (default: the checkpoint's tuned value, else 0.1)."),
    threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for torch."),
    reset_state_every: Optional[int] = typer.Option(None, "--reset-state-every", help="Reset the recurrent state to zero every K frames (1: no memory, the memory ablation; recorded in the meta block). Default: never."),
    overwrite: Overwrite = False,
) -> None:
    """Run a trained model over a split, online, and write a prediction set the harness scores."""
    import torch

    from dogma_bench.models import ModelError
    from dogma_bench.models.predict import predict_checkpoint
    from dogma_bench.store import open_store

    if threads is not None:
        torch.set_num_threads(max(1, threads))
    if reset_state_every is not None and reset_state_every < 1:
        raise ModelError(f"--reset-state-every must be at least 1 frame, got {reset_state_every}; 1 resets before "
                         "every frame (no memory), leave it out to carry the state through each sequence")
    meta, boxes, dynamic = predict_checkpoint(checkpoint, open_store(data), split, out=out, name=name, model=model,
                                              team=team, code=code, overwrite=overwrite,
                                              decode_changes={"score_threshold": score_threshold, "nms_iou": nms_iou},
                                              reset_state_every=reset_state_every)
    frames = sum(v.shape[0] for v in dynamic.values())
    typer.echo(f"wrote {out}: {len(boxes)} boxes over {frames} frames of the {split} split "
               f"({meta['ms_per_frame']:.1f} ms per frame)")


@app.command("average-checkpoints")
def average_cmd(
    checkpoints: list[Path] = typer.Argument(..., help="model.pt files of one run (e.g. saved at different steps)."),
    out: Path = typer.Option(..., "--out", help="The averaged model.pt to write (config.json beside it)."),
    overwrite: Overwrite = False,
) -> None:
    """Average the weights of several checkpoints of one run (smooths the last steps' noise)."""
    from dogma_bench.models.checkpoint import average_checkpoints
    from dogma_bench.outputs import check_target

    check_target(out, overwrite)
    path = average_checkpoints(checkpoints, out)
    typer.echo(f"wrote {path}: the average of {len(checkpoints)} checkpoints")


@app.command("learning-curve")
def learning_curve_cmd(
    run: Path = typer.Argument(..., help="A training run's folder (or its history.jsonl / history.jsonl.gz)."),
    out: Path = typer.Option(..., "--out", help="The PNG to write."),
    title: str = typer.Option("", "--title", help="A title above the two panels."),
    overwrite: Overwrite = False,
) -> None:
    """Plot a run's val AP (with --val-ap-every) and training loss against steps."""
    from dogma_bench.outputs import check_target
    from dogma_bench.train.curve import plot_learning_curve, read_history

    history = read_history(run)
    check_target(out, overwrite)
    path = plot_learning_curve(history, out, title=title)
    points = sum("val_ap" in r for r in history)
    typer.echo(f"wrote {path}: {points} val AP point{'' if points == 1 else 's'}")


@app.command("tune-decode")
def tune_decode_cmd(
    checkpoint: Annotated[Path, typer.Option("--checkpoint", help="A model.pt written by dogma-bench train.")],
    data: DataStore,
    split: str = typer.Option("val", "--split", help="The split to tune on (never test)."),
    frames: int = typer.Option(30, "--frames", help="First frames of each sequence to score."),
    model: Optional[str] = typer.Option(None, "--model", help="Model name; must match the checkpoint's. A package.module:Class "
                                        "checkpoint loads only with its name typed here (it imports that module)."),
    write: bool = typer.Option(False, "--write", help="Store the best parameters, and their operating point as the tracker's score gate, in the checkpoint (prediction's default)."),
    threads: Optional[int] = typer.Option(None, "--threads", help="CPU threads for torch."),
) -> None:
    """Try score thresholds, NMS IoUs and box voting on the val split; print AP for each, best first."""
    import torch

    from dogma_bench.models.checkpoint import load_checkpoint, set_checkpoint_decode
    from dogma_bench.models.interface import ModelError
    from dogma_bench.models.predict import checkpoint_decode
    from dogma_bench.models.tune import candidate_params, tune_decode
    from dogma_bench.store import open_store

    if threads is not None:
        torch.set_num_threads(max(1, threads))
    net, config = load_checkpoint(checkpoint, trust_model=model)
    if model is not None and model != config["model"]:
        raise ModelError(f"--model {model!r} does not match the checkpoint {str(checkpoint)!r}, which holds {config['model']!r}")
    candidates = candidate_params(checkpoint_decode(config))
    table = tune_decode(net, config, open_store(data), candidates, split=split, frames=frames)
    shown = table.drop(columns=["max_candidates", "candidate"]).head(12)
    typer.echo(shown.to_string(index=False, float_format=lambda v: f"{v:.4f}"))
    best = candidates[int(table.iloc[0]["candidate"])].to_dict()
    operating = float(table.iloc[0]["operating_score"])
    track_min_score = operating if math.isfinite(operating) else None
    if write:
        set_checkpoint_decode(checkpoint, best, track_min_score=track_min_score)
        typer.echo(f"stored in {checkpoint}: {best}, tracker min_score {track_min_score}")
