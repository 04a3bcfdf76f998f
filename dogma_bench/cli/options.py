"""Command-line options that several commands share: one declaration each."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Annotated, Iterable

import typer

from dogma_bench.conventions import DEFAULT_CODE, DEFAULT_TEAM

__all__ = ["DEFAULT_CODE", "DEFAULT_TEAM", "choices", "Code", "DataStore", "NewPredictions", "Overwrite", "PredictSplit", "RecipeFile",
           "Seed", "Team"]

#: a data set recipe, the first argument of ``build``, ``scene`` and ``dogma``
RecipeFile = Annotated[str, typer.Argument(help="A shipped recipe's name (see `dogma-bench recipes`), e.g. tiny, "
                                                "or a recipe file (.toml).")]
#: every writing command's permission to replace what its output already holds (dogma_bench.outputs)
Overwrite = Annotated[bool, typer.Option("--overwrite", help="Replace what the output already holds (refused otherwise).")]
#: a sequence seed
Seed = Annotated[int, typer.Option("--seed", min=0, help="Sequence seed (non-negative integer).")]
#: the store predictions are made on
DataStore = Annotated[str, typer.Option("--data", help="The data set store.")]
#: where a new prediction set goes
NewPredictions = Annotated[Path, typer.Option("--out", help="Prediction set to write (a new path, or --overwrite).")]
#: the split predicted
PredictSplit = Annotated[str, typer.Option("--split", help="Split to predict.")]
#: the meta block's team and code link
Team = Annotated[str, typer.Option("--team", help="Team in the meta block.")]
Code = Annotated[str, typer.Option("--code", help="Link to the code.")]


def choices(name: str, values: Iterable[str]) -> type[Enum]:
    """A ``str`` enum of ``values`` (the tuple the library checks against, so the two never differ)
    for an option's type: ``--help`` lists the choices and any other value is refused by typer."""
    return Enum(name, [(v, v) for v in values], type=str)
