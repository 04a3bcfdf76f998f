"""``dogma-bench scene``: simulate a scene and draw one frame of it."""

from __future__ import annotations

from pathlib import Path

import typer

from dogma_bench.cli.app import app
from dogma_bench.cli.options import Overwrite, RecipeFile, Seed
from dogma_bench.errors import DogmaBenchError
from dogma_bench.outputs import check_target

PICTURE_SUFFIXES = (".png", ".svg", ".pdf")


def check_picture_path(out: Path, overwrite: bool = False) -> None:
    """Refuse an ``--out`` that is not a picture file name, or an existing file unless ``overwrite``."""
    if out.suffix.lower() not in PICTURE_SUFFIXES:
        raise DogmaBenchError(f"--out {str(out)!r} must end in one of {', '.join(PICTURE_SUFFIXES)}")
    if out.is_dir():
        raise DogmaBenchError(f"--out {str(out)!r} is a folder; name a picture file such as scene.png")
    check_target(out, overwrite)


def load_recipe_for_frame(recipe: str | Path, frame: int):
    """Load a recipe and check that it has ``frame``; one clear error otherwise."""
    from dogma_bench.sim import load_recipe

    loaded = load_recipe(recipe)
    if frame >= loaded.frames:
        raise DogmaBenchError(f"--frame {frame} is past the recipe's {loaded.frames} frames; pick 0..{loaded.frames - 1}")
    return loaded


def simulate_for_picture(recipe: str | Path, seed: int, frame: int, out: Path, overwrite: bool = False):
    """Check the picture path and the frame, then simulate the recipe up to ``frame``: ``(recipe, sequence)``."""
    from dogma_bench.sim import simulate

    check_picture_path(out, overwrite)
    loaded = load_recipe_for_frame(recipe, frame)
    return loaded, simulate(loaded, seed, frames=frame + 1)


@app.command()
def scene(
    recipe: RecipeFile,
    seed: Seed = 0,
    out: Path = typer.Option(Path("scene.png"), "--out", help="Picture to write (.png, .svg or .pdf)."),
    frame: int = typer.Option(0, "--frame", min=0, help="Frame to draw (0-based)."),
    overwrite: Overwrite = False,
) -> None:
    """Simulate RECIPE with SEED and draw the world, the rig's beams and the boxes of FRAME."""
    from dogma_bench.sim.render import save_scene

    loaded, seq = simulate_for_picture(recipe, seed, frame, out, overwrite)
    path = save_scene(seq, frame, out)
    n = int((seq.truth["frame"] == frame).sum())
    typer.echo(f"wrote {path} ({loaded.name}, seed {seed}, frame {frame}: {n} road users, {len(seq.world.polygons)} static objects)")
