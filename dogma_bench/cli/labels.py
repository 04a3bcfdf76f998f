"""``dogma-bench label-quality``: how good the automatic labels are, against the simulator's truth."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Table

from dogma_bench.cli.app import app


def _quality_rows(q: dict) -> list[list[str]]:
    """The per-class box table of ``label_quality`` as text rows (labels, then naive)."""
    from dogma_bench.numbers import format_number

    def f(v, d=2, sign=False):
        return f"{v:+.{d}f}" if sign and v is not None else format_number(v, d)

    def med_rmse(e, d=2):
        return f"{f(e['median'], d, sign=True)} / {f(e['rmse'], d)}"

    rows = []
    for name in ("labels", "naive"):
        b = q[name]["boxes"]
        for cls, r in [*b["classes"].items(), ("all", b["overall"])]:
            rows.append([name, cls, f"{r['share']:.0%}", f(r["recall@0.3"]), f(r["recall@0.5"]), f(r["precision@0.3"]),
                         f(r["precision@0.5"]), f(r["best_iou"]), f"{f(r['centre']['median'])} / {f(r['centre']['rmse'])}",
                         f"{f(r['centre_along']['median'], sign=True)} / {f(r['centre_across']['median'], sign=True)}",
                         med_rmse(r["width"]), med_rmse(r["length"]), med_rmse(r["heading_deg"], 1)])
    return rows


QUALITY_COLUMNS = ["boxes", "class", "share of truth", "R@0.3", "R@0.5", "P@0.3", "P@0.5", "median best IoU",
                   "centre [m] median / RMSE", "centre bias along / across [m]", "width [m] bias / RMSE",
                   "length [m] bias / RMSE", "heading [deg] bias / RMSE"]


def quality_markdown(q: dict) -> str:
    """The per-class box table as Markdown (the table in docs/labels.md)."""
    lines = ["| " + " | ".join(QUALITY_COLUMNS) + " |", "|" + "---|" * len(QUALITY_COLUMNS)]
    lines += ["| " + " | ".join(r) + " |" for r in _quality_rows(q)]
    return "\n".join(lines)


def bridged_text(br: dict) -> str:
    """The bridged section of ``label_quality`` (:func:`dogma_bench.labels.quality.bridged_quality`) as text."""
    from dogma_bench.numbers import format_number

    def f(v, d=2):
        return format_number(v, d)

    hr = {thr: br[f"hidden_recall@{thr}"] for thr in (0.3, 0.5)}
    return (f"bridged: {br['bridged_boxes']} occluded label boxes in {br['bridges']} bridges ({br['wrong_bridges']} joining "
            f"different truth tracks or none), {br['false_boxes']} overlapping no truth; of the {br['spanned_hidden_truth']} "
            f"hidden truth boxes the right bridges span, recall@0.3 {f(br['spanned_recall@0.3'])}, @0.5 "
            f"{f(br['spanned_recall@0.5'])}; centre error median / RMSE {f(br['centre']['median'])} / {f(br['centre']['rmse'])} m "
            f"({br['centre']['pairs']} boxes at IoU >= 0.1)\n"
            f"hidden truth (visibility < 0.3 inside the grid, {br['hidden_truth']} boxes): recall@0.3 "
            f"{f(hr[0.3]['before'])} -> {f(hr[0.3]['after'])}, @0.5 {f(hr[0.5]['before'])} -> {f(hr[0.5]['after'])}; "
            f"of the {br['hidden_between_visible']} between two visible frames of their track, recall@0.3 "
            f"{f(br['between_recall@0.3']['before'])} -> {f(br['between_recall@0.3']['after'])}, @0.5 "
            f"{f(br['between_recall@0.5']['before'])} -> {f(br['between_recall@0.5']['after'])} "
            "(label boxes without the bridged ones -> all)")


@app.command("label-quality")
def label_quality_cmd(
    path: str = typer.Argument(..., help="A store built by dogma-bench build (simulated, so it has truth)."),
    split: str = typer.Option("test", "--split", help="Split to measure."),
    sequences: int = typer.Option(0, "--sequences", min=0, help="Only the first N sequences of the split (0: all)."),
    json_out: str = typer.Option("", "--json", help="Also write every figure to this JSON file."),
    markdown: bool = typer.Option(False, "--markdown", help="Print the per-class table as Markdown too."),
    stored: bool = typer.Option(False, "--stored", help="Score the labels stored in the data set instead of making them anew."),
    no_bridge: bool = typer.Option(False, "--no-bridge", help="Make the labels without carrying tracks through occlusions (to compare)."),
) -> None:
    """Labels (made from the store's DOGMa) against truth, per class, beside the naive speed-threshold alternative."""
    import json

    from dogma_bench.errors import DogmaBenchError
    from dogma_bench.conventions import MIN_VISIBILITY
    from dogma_bench.labels.quality import ASSOCIATION_IOU, label_quality
    from dogma_bench.store import open_store

    store = open_store(path)
    if store.attrs.get("source", "simulation") != "simulation":
        raise DogmaBenchError(f"{path!r} holds recorded data without truth; label quality needs a simulated store")
    if stored and no_bridge:
        raise DogmaBenchError("--no-bridge makes the labels anew; it cannot be combined with --stored")
    params = None
    if no_bridge:
        from dogma_bench.labels import LabelParams
        from dogma_bench.labels.bridge import BridgeRule

        params = LabelParams(bridge=BridgeRule(max_seconds=0))
    q = label_quality(store, split, sequences=sequences or None, stored=stored, params=params)
    console = Console()
    speed = "stored labels" if stored else f"{q['label_frames_per_s']:.0f} frames/s"
    cells = Table(title=f"label quality on the {split} split of {path} ({q['frames']} frames, {speed})")
    for col in ("cells", "precision", "recall", "F1"):
        cells.add_column(col)
    for name in ("labels", "naive"):
        c = q[name]["cells"]
        cells.add_row(name, f"{c['precision']:.3f}", f"{c['recall']:.3f}", f"{c['f1']:.3f}")
    console.print(cells)
    boxes = Table(title="label boxes against the visible truth, by the class of the truth box they match")
    for col in QUALITY_COLUMNS:
        boxes.add_column(col)
    for row in _quality_rows(q):
        boxes.add_row(*row)
    console.print(boxes)
    for name in ("labels", "naive"):
        fb, o = q[name]["boxes"]["false"], q[name]["boxes"]["overall"]
        causes = ", ".join(f"{k} {v}" for k, v in fb.items() if k != "boxes")
        typer.echo(f"{name}: {fb['boxes']} false boxes (no truth overlapped; {o['false_share']:.1%} of the label boxes): {causes}")
    tr = q["labels"].get("tracks")
    if tr:
        typer.echo(f"label tracks against {tr['truth_tracks']} visible truth tracks ({tr['library']}): {tr['id_switches']} id switches, "
                   f"{tr['fragmentations']} fragmentations, {tr['mostly_tracked']:.0%} mostly tracked (>= 80 % of visible frames)")
    br = q["labels"].get("bridged")
    if br:
        typer.echo(bridged_text(br))
    typer.echo(("labels: as stored in the data set" if stored else "labels: rise-and-fall cells, tracked rectangles") + "; naive: filter speed > 1 m/s. Boxes: greedy rotated-IoU matching\n"
               f"against truth with visibility >= {MIN_VISIBILITY} inside the grid; errors are label - truth (median = bias) over the pairs matched\n"
               f"at IoU >= {ASSOCIATION_IOU}; cells: a dynamic label within one cell of a road user counts as right")
    from dogma_bench.labels.census import split_census

    census = split_census(store, split, sequences=sequences or None).totals()
    q["occlusion_census"] = census
    typer.echo(f"occlusion census of the truth: {census['hidden']} of {census['box_frames']} in-grid box-frames hidden "
               f"({census['hidden_share']:.1%}); gaps between visible frames: "
               + ", ".join(f"{k} frames {v}" for k, v in census["gaps"].items() if k not in ("all", ">=8")))
    if markdown:
        typer.echo(quality_markdown(q))
    if json_out:
        with open(json_out, "w") as fh:
            json.dump(q, fh, indent=1)
        typer.echo(f"wrote {json_out}")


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
