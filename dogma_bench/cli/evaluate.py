"""``dogma-bench evaluate``, ``predict-naive`` and ``leaderboard add|show``."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer
from dogma_bench.cli.app import app
from dogma_bench.cli.options import DEFAULT_CODE, DEFAULT_TEAM, Code, DataStore, NewPredictions, Overwrite, PredictSplit, Team
from dogma_bench.conventions import NAIVE_MODEL

leaderboard_app = typer.Typer(help="The leaderboard: add a scored submission, show the table.", no_args_is_help=True)
app.add_typer(leaderboard_app, name="leaderboard")


@app.command()
def evaluate(
    predictions: List[Path] = typer.Argument(..., help="One or more prediction sets (.zarr)."),
    data: str = typer.Option(..., "--data", help="The data set store the predictions are for."),
    split: str = typer.Option("test", "--split", help="Split to score: train, val or test."),
    out: Path = typer.Option(Path("report"), "--out", help="Report folder: metrics.json, table.md/.csv/.tex, pr.png, roc.png (report/ is ignored by git)."),
    against: str = typer.Option("auto", "--against", help="Score against 'labels', 'truth', or 'auto' (the truth where the store has it: simulated sets; the labels otherwise)."),
    overwrite: bool = typer.Option(False, "--overwrite", "--overwrite-tracked",
                                   help="Write the report into a folder that is not empty (files tracked by git included), "
                                        "replacing the report's files."),
    ablated: List[Path] = typer.Option([], "--ablated",
                                       help="A prediction set made with --reset-state-every 1 by the checkpoint of one of "
                                            "PREDICTIONS (repeatable): scored beside it, and the memory gain (online minus "
                                            "reset every frame) reported."),
    workers: Optional[int] = typer.Option(None, "--workers", min=1,
                                          help="Processes scoring the sets side by side (default: one per CPU, at most one "
                                               "per set; the scores are the same for any number)."),
) -> None:
    """Score prediction sets side by side: AP, box RMSE, AUC and breakdowns; write the report."""
    from dogma_bench.evaluate import evaluate as run

    from rich.console import Console

    from dogma_bench.evaluate.console import print_scores

    results, used = run([str(p) for p in predictions], data, split=split, out=out, against=against, overwrite=overwrite,
                        ablated=[str(p) for p in ablated], workers=workers)
    print_scores(Console(), results, used, full_table=str(Path(out) / "table.md"))
    typer.echo(f"report written to {out}/ (metrics.json, table.md, table.csv, table.tex, pr.png, roc.png, hota.png"
               f"{', occlusion.png' if (Path(out) / 'occlusion.png').exists() else ''})")


@app.command("predict-naive")
def predict_naive(
    data: DataStore,
    out: NewPredictions,
    split: PredictSplit = "test",
    model: str = typer.Option(NAIVE_MODEL, "--model", help="Model name in the meta block."),
    team: Team = DEFAULT_TEAM,
    code: Code = DEFAULT_CODE,
    overwrite: Overwrite = False,
) -> None:
    """The reference predictor (filter velocity clustering, no learning) as a prediction set."""
    from dogma_bench.evaluate.reference import naive_prediction_set
    from dogma_bench.store import open_store

    meta, boxes, dynamic = naive_prediction_set(open_store(data), split, out=out, model=model, team=team, code=code,
                                                overwrite=overwrite)
    frames = sum(v.shape[0] for v in dynamic.values())
    typer.echo(f"wrote {out}: {len(boxes)} boxes over {frames} frames of the {split} split ({meta['ms_per_frame']:.1f} ms per frame)")


@leaderboard_app.command("add")
def leaderboard_add(
    predictions: Path = typer.Argument(..., help="Prediction set on the benchmark's test split."),
    data: str = typer.Option(..., "--data", help="The benchmark-small store (its fingerprint is checked)."),
    board: Path = typer.Option(Path("leaderboard"), "--board", help="Leaderboard folder."),
    baseline: bool = typer.Option(False, "--baseline", help="Mark the entry as a baseline shipped with the toolkit."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Every check and number of a real submission, on any data set "
                                                          "(its fingerprint reported, not enforced); writes nothing."),
    ablated: Optional[Path] = typer.Option(None, "--ablated", help="The same checkpoint's predictions with "
                                           "--reset-state-every 1: the entry carries the memory gain (online minus reset)."),
) -> None:
    """Recompute the metrics of PREDICTIONS on the benchmark and add the entry."""
    from dogma_bench.leaderboard import BENCHMARK_SMALL_FINGERPRINT
    from dogma_bench.leaderboard.board import submit
    from dogma_bench.leaderboard.entries import BENCHMARK_SMALL

    from dogma_bench.untrusted_text import one_line

    entry = submit(predictions, data, board=board, baseline=baseline, dry_run=dry_run, ablated=ablated)
    m = entry["metrics"]
    who = f"{one_line(entry['model'])} ({one_line(entry['team'])})"
    gain = (m.get("memory_gain") or {}).get("ap") or {}
    scores = f"AP {_shown(m['ap'])}, AUC {_shown(m['auc'])}" + (
        f", memory gain AP {_shown(gain.get('gain'))}" if ablated is not None else "")
    if dry_run:
        fp, problems = str(entry["data_fingerprint"]), entry["data_problems"]
        if problems:
            verdict = (f"the store's content contradicts what it states ({problems[0]}): `leaderboard add` would refuse it")
        elif fp in BENCHMARK_SMALL.fingerprints:
            verdict = "it is the benchmark (content verified): `leaderboard add` without --dry-run would add this entry"
        else:
            verdict = (f"not the benchmark's ({BENCHMARK_SMALL_FINGERPRINT[:12]}…): a real submission predicts on "
                       "`dogma-bench build benchmark-small --out benchmark-small.zarr`")
        typer.echo(f"dry run: {who} passes every check of a submission; {scores} against the {entry['against']}; "
                   "nothing written")
        typer.echo(f"data set fingerprint {fp[:12]}… (recomputed from its content): {verdict}")
        return
    typer.echo(f"added {who}: {scores}; {board}/README.md and {board}/site/ regenerated")


def _shown(value) -> str:
    """A score for the console: four decimals, or a dash where there is none."""
    from dogma_bench.numbers import format_number

    return format_number(value, 4)


@leaderboard_app.command("rescore")
def leaderboard_rescore(
    predictions: List[Path] = typer.Argument(..., help="Prediction sets of entries already on the board."),
    data: str = typer.Option(..., "--data", help="The benchmark-small store (its fingerprint is checked)."),
    board: Path = typer.Option(Path("leaderboard"), "--board", help="Leaderboard folder."),
) -> None:
    """Recompute the scores of existing entries with this toolkit's harness (entries found by
    prediction content); model, team, date and timing stay. Regenerates README.md and the site."""
    from dogma_bench.leaderboard.board import rescore

    from dogma_bench.untrusted_text import one_line

    for entry in rescore(predictions, data, board=board):
        m = entry["metrics"]
        typer.echo(f"rescored {one_line(entry['model'])} ({one_line(entry['team'])}) against the {entry['against']}: "
                   f"AP {_shown(m['ap'])}, AUC {_shown(m['auc'])}")
    typer.echo(f"{board}/README.md and {board}/site/ regenerated")


@leaderboard_app.command("show")
def leaderboard_show(board: Path = typer.Option(Path("leaderboard"), "--board", help="Leaderboard folder.")) -> None:
    """Print the leaderboard."""
    from dogma_bench.leaderboard import load_entries, render_markdown

    entries = load_entries(board)
    if not entries:
        typer.echo(f"the leaderboard in {board}/ has no entries yet")
        return
    typer.echo(render_markdown(entries))


@leaderboard_app.command("site")
def leaderboard_site(
    out: Path = typer.Option(..., "--out", help="Folder to write the static site into."),
    board: Path = typer.Option(Path("leaderboard"), "--board", help="Leaderboard folder."),
    data: str = typer.Option(None, "--data",
                             help="The benchmark store: adds split sizes, class counts and a frame picture."),
    overwrite: Overwrite = False,
) -> None:
    """Render the leaderboard as a static web site (index, one page per entry, compare, data set)."""
    import tempfile

    from dogma_bench.leaderboard.site import build_site
    from dogma_bench.leaderboard.site_data import dataset_info
    from dogma_bench.leaderboard.site_serve import check_board
    from dogma_bench.outputs import check_target

    check_board(board)
    check_target(out, overwrite, kind="folder")
    with tempfile.TemporaryDirectory() as scratch:
        data_info = dataset_info(data, Path(scratch) / "frame.png") if data else None
        build_site(board, out, data_info=data_info)
    typer.echo(f"site written to {out}/ (open {out}/index.html)")


@leaderboard_app.command("serve")
def leaderboard_serve(
    port: int = typer.Option(8000, "--port", help="Port on 127.0.0.1 (0: any free one)."),
    board: Path = typer.Option(Path("leaderboard"), "--board", help="Leaderboard folder."),
) -> None:
    """Build the site into a temporary folder and serve it on 127.0.0.1 until Ctrl-C."""
    from dogma_bench.leaderboard.site_serve import serve_site

    serve_site(board, port=port, announce=typer.echo)
