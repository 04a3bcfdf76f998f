"""``dogma-bench dogma``: simulate a scene, run the DOGMa filter, draw one frame of it."""

from __future__ import annotations

from pathlib import Path

import typer

from dogma_bench.cli.app import app
from dogma_bench.cli.options import Overwrite, RecipeFile, Seed
from dogma_bench.cli.scene import simulate_for_picture


@app.command()
def dogma(
    recipe: RecipeFile,
    seed: Seed = 0,
    out: Path = typer.Option(Path("dogma.png"), "--out", help="Picture to write (.png, .svg or .pdf)."),
    frame: int = typer.Option(30, "--frame", min=0, help="Frame to draw (0-based); the filter runs up to it."),
    overwrite: Overwrite = False,
) -> None:
    """Run the DOGMa over RECIPE with SEED and draw P_O and the cell velocities of FRAME."""
    from dogma_bench.dogma import run_sequence
    from dogma_bench.dogma.render import save_dogma

    loaded, seq = simulate_for_picture(recipe, seed, frame, out, overwrite)
    states = run_sequence(seq)
    boxes = seq.truth[seq.truth["frame"] == frame]
    title = f"{loaded.name} seed {seed} frame {frame}: P_O and cell velocities (green: truth boxes)"
    path = save_dogma(states[frame], seq.grid, out, boxes=boxes, title=title)
    typer.echo(f"wrote {path} ({loaded.name}, seed {seed}, frame {frame}, {seq.grid.rows}x{seq.grid.cols} cells)")
