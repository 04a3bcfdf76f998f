"""The ``dogma-bench`` command line: a thin typer layer over the package's functions.

Each command group lives in its own module and registers itself on :data:`app`.
User errors (:class:`~dogma_bench.errors.DogmaBenchError`) print one ``error:`` line and exit 2.
"""

from __future__ import annotations

import sys

from dogma_bench.cli.app import app
from dogma_bench.cli import demo as _demo  # noqa: F401  (registers the command)
from dogma_bench.cli import dogma as _dogma  # noqa: F401  (registers the command)
from dogma_bench.cli import evaluate as _evaluate  # noqa: F401  (registers the commands)
from dogma_bench.cli import labels as _labels  # noqa: F401  (registers the command)
from dogma_bench.cli import models as _models  # noqa: F401  (registers the commands)
from dogma_bench.cli import scene as _scene  # noqa: F401  (registers the command)
from dogma_bench.cli import store as _store  # noqa: F401  (registers the commands)
from dogma_bench.cli import view as _view  # noqa: F401  (registers the command)
from dogma_bench.errors import DogmaBenchError

__all__ = ["app", "main"]


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    try:
        app(args=argv, prog_name="dogma-bench", standalone_mode=True)
    except DogmaBenchError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except SystemExit as exit_:
        return int(exit_.code or 0) if not isinstance(exit_.code, str) else 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
