"""``dogma-bench demo``: the README's main job end to end on an embedded default (``dogma_bench.demo``)."""

from __future__ import annotations

from pathlib import Path

import typer

from dogma_bench.cli.app import app


@app.command("demo")
def demo_cmd(
    out: Path = typer.Option(Path("dogma-bench-demo"), "--out",
                             help="Demo folder (made here if missing; rerunning reuses what it holds)."),
    sequences: int = typer.Option(3, "--sequences", help="Sequences of the seed-1 benchmark-small data set to build."),
) -> None:
    """Build a small unseen data set, run the naive reference and both shipped baselines, score them
    side by side, write a Rerun recording of one sequence; every finished step is reused on a rerun."""
    from dogma_bench.demo import run_demo

    run_demo(out, sequences=sequences)
