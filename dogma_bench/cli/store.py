"""``dogma-bench build``, ``info`` and ``check``: make a data set store, describe it, verify it."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.console import Console
from rich.table import Table

from dogma_bench.cli.app import app
from dogma_bench.cli.options import RecipeFile


def _human(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if n < 1024 or unit == "TiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} TiB"


@app.command()
def build(
    recipe: RecipeFile,
    out: str = typer.Option(..., "--out", help="Store to write: a folder (x.zarr) or an fsspec URL."),
    sequences: Optional[int] = typer.Option(None, "--sequences", min=1, help="Number of sequences (default: the recipe's)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Data set seed."),
    workers: Optional[int] = typer.Option(None, "--workers", min=1, help="Local worker processes (default: one per CPU)."),
    scheduler: Optional[str] = typer.Option(None, "--scheduler", help="Address of a dask.distributed scheduler to run on."),
    overwrite: bool = typer.Option(False, "--overwrite",
                                   help="Replace what --out holds (without it: a store of the same definition is resumed)."),
) -> None:
    """Build (or resume) the data set of RECIPE: simulate, run the DOGMa, write, per sequence."""
    from dogma_bench.pipeline import build_store

    result = build_store(recipe, out, sequences=sequences, seed=seed, workers=workers, scheduler=scheduler,
                         overwrite=overwrite)
    stages = ", ".join(f"{k} {v:.1f} s" for k, v in sorted(result.stage_seconds.items()))
    rate = result.frames / result.seconds if result.seconds > 0 and result.frames else 0.0
    typer.echo(
        f"built {len(result.built)} sequence(s), kept {len(result.kept)} already complete; "
        f"{result.frames} frames in {result.seconds:.1f} s ({rate:.1f} frames/s)" + (f"; where the time went: {stages}" if stages else "")
    )
    typer.echo(f"fingerprint {result.fingerprint}")


@app.command("recipes")
def recipes_cmd() -> None:
    """List the recipes shipped with the package: any of these names works where a recipe goes."""
    from dogma_bench.sim import load_recipe
    from dogma_bench.sim.recipe import recipe_description, shipped_recipes

    from dogma_bench.grid import preset

    table = Table(title="shipped recipes (dogma-bench build NAME --out PATH)")
    for col in ("name", "what it is", "grid", "sequences x frames"):
        table.add_column(col, overflow="fold")
    for name, path in shipped_recipes().items():
        r = load_recipe(path)
        g = preset(r.grid)
        table.add_row(name, recipe_description(path), f"{r.grid}: {g.rows} x {g.cols} x {g.resolution:g} m",
                      f"{r.sequences} x {r.frames}")
    Console().print(table)


@app.command()
def info(path: str = typer.Argument(..., help="A store built by dogma-bench build.")) -> None:
    """Sequences, frames, split sizes, objects per class, size on disk and fingerprint of a store, and
    (simulated stores) the occlusion census of each split."""
    from dogma_bench.store import open_store
    from dogma_bench.store.check import store_info

    store = open_store(path)
    i = store_info(store)
    table = Table(title=f"dogma-bench store {path}", show_header=False)
    table.add_column("what", no_wrap=True)
    table.add_column("value", overflow="fold")
    table.add_row("sequences", f"{i.complete} complete of {i.sequences}")
    table.add_row("frames", str(i.frames))
    table.add_row("grid", f"{i.grid['rows']} x {i.grid['cols']} cells of {i.grid['resolution']} m")
    table.add_row("splits", ", ".join(f"{k} {v}" for k, v in i.splits.items()))
    for cls, counts in i.objects.items():
        table.add_row(f"{cls}s", f"{counts['tracks']} tracks, {counts['boxes']} boxes")
    table.add_row("labels", ", ".join(f"{k}: {v}" for k, v in i.labels.items()) or "-")
    ratio = i.raw_bytes / i.size_bytes if i.size_bytes else 0.0
    per_frame = i.size_bytes / i.frames if i.frames else 0
    table.add_row("size on disk", f"{_human(i.size_bytes)} ({_human(per_frame)} per frame, {ratio:.1f}x smaller than raw)")
    table.add_row("fingerprint", i.fingerprint or "(none: the build has not finished)")
    table.add_row("version", i.version + (f", labels v{i.labels_version}" if i.labels_version else ", labels v1 (or older)"))
    console = Console()
    console.print(table)
    if store.attrs.get("source", "simulation") == "simulation" and i.complete:
        # piped or redirected output gets rich's 80 columns, which would cut the census' eleven
        # columns to ellipses: a file or a pipe takes the table at its full width instead
        (console if console.is_terminal else Console(width=200)).print(_census_table(store))


def _census_table(store) -> Table:
    """The occlusion census of every split (dogma_bench.labels.census), one row per split."""
    from dogma_bench.conventions import MIN_VISIBILITY
    from dogma_bench.labels.census import GAP_BINS, split_census

    table = Table(title=f"occlusion census: in-grid truth boxes, hidden = visibility < {MIN_VISIBILITY}; "
                        "gaps = hidden runs between visible frames, by length in frames")
    for col in ("split", "sequences", "box-frames", "hidden", *[f"gaps {label}" for label, _, _ in GAP_BINS],
                "gaps >=8 / seq (min)", "gaps >=20 / seq (min)", "hidden share min"):
        table.add_column(col, justify="right")
    for split in store.splits:
        t = split_census(store, split).totals()
        if not t["sequences"]:
            continue
        mean, low = t["per_sequence_mean"], t["per_sequence_min"]
        table.add_row(split, str(t["sequences"]), str(t["box_frames"]), f"{t['hidden']} ({t['hidden_share']:.1%})",
                      *[str(t["gaps"][label]) for label, _, _ in GAP_BINS],
                      f"{mean['>=8']:.1f} ({low['>=8']})", f"{mean['>=20']:.1f} ({low['>=20']})", f"{low['hidden_share']:.1%}")
    return table


@app.command()
def check(path: str = typer.Argument(..., help="A store built by dogma-bench build.")) -> None:
    """Validate shapes, dtypes, value ranges, completion, digests and the fingerprint; exit 1 if broken."""
    from dogma_bench.store import open_store
    from dogma_bench.store.check import check_store

    store = open_store(path)
    problems = check_store(store)
    if problems:
        for p in problems:
            typer.echo(f"broken: {p}", err=True)
        typer.echo(f"{len(problems)} problem(s) in {path}", err=True)
        raise typer.Exit(1)
    typer.echo(f"ok: {len(store.sequences)} sequences, fingerprint {store.fingerprint}")


@app.command("import-kitti")
def import_kitti_cmd(
    folder: Path = typer.Argument(..., help="A KITTI raw drive, the tracking benchmark's training/ folder, or a folder of .bin sweeps."),
    out: str = typer.Option(..., "--out", help="Store to write."),
    poses: Optional[Path] = typer.Option(None, "--poses", help="Plain folders: KITTI odometry poses file (default: FOLDER/poses.txt if present)."),
    grid: str = typer.Option("small", "--grid", help="Grid preset: tiny, small or paper."),
    fov: Optional[float] = typer.Option(None, "--fov", help="Scan field of view in degrees, centred on the forward axis (default: the layout's; 360)."),
    sequence: Optional[list[str]] = typer.Option(None, "--sequence", help="Tracking layout: a sequence to import (NNNN; repeatable; default all)."),
) -> None:
    """Run the DOGMa over recorded KITTI sweeps (raw, tracking or plain layout) and write them as a store."""
    from dogma_bench.errors import DogmaBenchError
    from dogma_bench.grid import PRESETS
    from dogma_bench.recorded.kitti import import_kitti

    if grid not in PRESETS:
        raise DogmaBenchError(f"--grid {grid!r} is not a preset; choose one of {', '.join(PRESETS)}")
    result = import_kitti(folder, out, poses=poses, grid=grid, fov=fov, sequences=sequence or None)
    _imported(folder, out, result)


def _imported(source, out: str, result) -> None:
    typer.echo(f"imported {source} into {out}: {len(result.sequences)} sequence(s), {result.frames} frames in "
               f"{result.seconds:.1f} s ({result.frames_per_second:.1f} frames/s); fingerprint {result.fingerprint}")


@app.command("import-nuscenes")
def import_nuscenes_cmd(
    dataroot: Path = typer.Argument(..., help="nuScenes DATAROOT (holding v1.0-*/ tables, samples/ and sweeps/)."),
    scene: str = typer.Option(..., "--scene", help="The scene's name, e.g. scene-0061."),
    out: str = typer.Option(..., "--out", help="Store to write."),
    version: Optional[str] = typer.Option(None, "--version", help="Table folder (default: the only v1.0-* folder)."),
    grid: str = typer.Option("small", "--grid", help="Grid preset: tiny, small or paper."),
    fov: Optional[float] = typer.Option(None, "--fov", help="Scan field of view in degrees, centred on the forward axis (default 360)."),
) -> None:
    """Run the DOGMa over a nuScenes scene's LIDAR_TOP sweeps (key-frame boxes as truth) and write it as a store."""
    from dogma_bench.errors import DogmaBenchError
    from dogma_bench.grid import PRESETS
    from dogma_bench.recorded.nuscenes import import_nuscenes

    if grid not in PRESETS:
        raise DogmaBenchError(f"--grid {grid!r} is not a preset; choose one of {', '.join(PRESETS)}")
    result = import_nuscenes(dataroot, out, scene=scene, version=version, grid=grid, fov=fov)
    _imported(f"{dataroot} {scene}", out, result)
