"""The typer application object shared by every command module."""

from __future__ import annotations

import typer

from dogma_bench import __version__

app = typer.Typer(
    name="dogma-bench",
    help="Build, score and view Dynamic Occupancy Grid Map (DOGMa) tracking benchmarks.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"dogma-bench {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version and exit."),
) -> None:
    """Build, score and view Dynamic Occupancy Grid Map (DOGMa) tracking benchmarks."""
