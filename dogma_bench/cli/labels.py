"""``dogma-bench label-quality``: how good the automatic labels are, against the simulator's truth."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Table

from dogma_bench.cli.app import app


@app.command("label-quality")
def label_quality_cmd(
    path: str = typer.Argument(..., help="A store built by dogma-bench build (simulated, so it has truth)."),
    split: str = typer.Option("test", "--split", help="Split to measure."),
) -> None:
    """Labels (made from the store's DOGMa) against truth, beside the naive speed-threshold alternative."""
    from dogma_bench.conventions import MIN_VISIBILITY
    from dogma_bench.errors import DogmaBenchError
    from dogma_bench.labels.quality import label_quality
    from dogma_bench.numbers import format_number
    from dogma_bench.store import open_store

    store = open_store(path)
    if store.attrs.get("source", "simulation") != "simulation":
        raise DogmaBenchError(f"{path!r} holds recorded data without truth; label quality needs a simulated store")
    q = label_quality(store, split)
    table = Table(title=f"label quality on the {split} split of {path} ({q['frames']} frames, {q['label_frames_per_s']:.0f} frames/s)")
    for col in ("", "cell P", "cell R", "cell F1", "box P", "box R", "width", "length", "position", "orient. [deg]"):
        table.add_column(col)

    def f(v, d=3):
        return format_number(v, d)

    for name in ("labels", "naive"):
        c, b = q[name]["cells"], q[name]["boxes"]
        r = b["rmse"]
        table.add_row("labels" if name == "labels" else "naive", f(c["precision"]), f(c["recall"]),
                      f(c["f1"]), f(b["precision"]), f(b["recall"]), f(r["width"]), f(r["length"]), f(r["position"]),
                      f(r["orientation_deg"], 1))
    Console().print(table)
    tr = q["labels"].get("tracks")
    if tr:
        typer.echo(f"label tracks against {tr['truth_tracks']} visible truth tracks: {tr['id_switches']} id switches, "
                   f"{tr['fragmentations']} fragmentations, {tr['mostly_tracked']:.0%} mostly tracked (>= 80 % of visible frames)")
    typer.echo("labels: rise-and-fall cells, tracked rectangles; naive: filter speed > 1 m/s. Boxes: rotated IoU 0.5 against truth\n"
               f"with visibility >= {MIN_VISIBILITY}; cells: a dynamic label within one cell of a road user counts as right")


@app.command("label")
def label_cmd(path: str = typer.Argument(..., help="A store built by dogma-bench build.")) -> None:
    """(Re)label a store in place: rise-and-fall cells and tracked boxes, sequence by sequence (resumable)."""
    from rich.progress import Progress

    from dogma_bench.store import open_store
    from dogma_bench.pipeline.label import label_store

    n = len(open_store(path).sequences)
    with Progress() as bar:
        task = bar.add_task("label", total=n)
        result = label_store(path, progress=lambda seq: bar.advance(task))
    typer.echo(f"labelled {len(result['labelled'])} sequence(s), kept {len(result['kept'])}; fingerprint {result['fingerprint']}")


@app.command("anchors")
def anchors_cmd(
    path: str = typer.Argument(..., help="A labelled store."),
    split: str = typer.Option("train", "--split", help="Split whose label boxes the shapes are fitted to."),
    picture: str = typer.Option("", "--picture", help="Also draw the shapes over the box sizes (.png)."),
) -> None:
    """Fit the 10 anchor shapes (k-means, 1 - IoU) to the label boxes; store them with the data set."""
    from dogma_bench.anchors import fit_store_anchors, save_anchor_picture

    anchors, sizes = fit_store_anchors(path, split)
    for w, length in anchors.shapes:
        typer.echo(f"  {w:5.2f} m x {length:5.2f} m")
    if picture:
        save_anchor_picture(anchors, sizes, picture, label=f"label boxes ({split})")
    typer.echo(f"fitted {anchors.count} anchors ({len(anchors.shapes)} shapes x {len(anchors.orientations)} orientations) "
               f"to {len(sizes)} boxes; stored in {path}" + (f"; picture {picture}" if picture else ""))
