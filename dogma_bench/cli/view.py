"""``dogma-bench view``: one store sequence as a Rerun recording (viewer or .rrd file)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import typer

from dogma_bench.cli.app import app
from dogma_bench.cli.options import Overwrite


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


@app.command("view")
def view_cmd(
    path: str = typer.Argument(..., help="A store built by dogma-bench build."),
    sequence: str = typer.Option(..., "--sequence", help="Sequence id, e.g. seq-00005."),
    predictions: Optional[str] = typer.Option(None, "--predictions", help="A prediction set made on this store, drawn over it."),
    out: Optional[Path] = typer.Option(None, "--out", help="Write this .rrd file instead of opening the viewer."),
    frames: Optional[str] = typer.Option(None, "--frames", help="Frames A:B (A first, B one past the last; either may be left out)."),
    arrow_stride: int = typer.Option(2, "--arrow-stride", min=1, help="Velocity arrows at every k-th row and column."),
    scans: bool = typer.Option(True, "--scans/--no-scans", help="Re-simulate and log the laser scans (simulated stores)."),
    channels: bool = typer.Option(True, "--channels/--no-channels", help="Log the 7 DOGMa channels as tensors."),
    min_score: float = typer.Option(0.0, "--min-score", min=0.0, max=1.0, help="Draw predicted boxes with at least this score."),
    overwrite: Overwrite = False,
) -> None:
    """Log SEQUENCE of PATH to Rerun: P_O, DOGMa channels, velocities, scans, truth, labels, predictions.

    Without --out: opens the Rerun viewer when a display exists, else writes <sequence>.rrd here.
    """
    from dogma_bench.viz.rerun_log import spawn_recording, write_recording_with_summary

    options = dict(arrow_stride=arrow_stride, scans=scans, channels=channels, min_score=min_score)
    if out is None and _has_display():
        summary = spawn_recording(path, sequence, predictions, frames, **options)
        for note in summary.notes:
            typer.echo(f"note: {note}")
        typer.echo(f"sent {sequence} frames {summary.frames.start}:{summary.frames.stop} to the Rerun viewer "
                   f"({summary.seconds:.1f} s)")
        return
    from dogma_bench.outputs import check_target

    target = out if out is not None else Path.cwd() / f"{sequence}.rrd"
    check_target(target, overwrite)  # before the seconds of logging; the .rrd itself is written atomically
    written, summary = write_recording_with_summary(path, sequence, target, predictions, frames, **options)
    for note in summary.notes:
        typer.echo(f"note: {note}")
    size = written.stat().st_size / 1e6
    why = "" if out is not None else " (no display found: DISPLAY and WAYLAND_DISPLAY are unset)"
    typer.echo(f"wrote {written}{why}: {sequence} frames {summary.frames.start}:{summary.frames.stop}, "
               f"{size:.1f} MB in {summary.seconds:.1f} s; open it with: rerun {written}")
