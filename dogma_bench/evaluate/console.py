"""The score table on a terminal: the one printer of ``dogma-bench evaluate`` and the demo.

Every number is shown whole, whatever the terminal's width: the full table where it fits, else
the main columns with a pointer to the report's ``table.md``, else (long model names, very
narrow terminals) one block per model with a metric per line.
"""

from __future__ import annotations

from rich.console import Console
from rich.markup import escape
from rich.measure import Measurement
from rich.table import Table

from dogma_bench.evaluate.report import COMPACT_COLUMNS, TABLE_COLUMNS, _used_columns, table_rows

__all__ = ["print_scores"]


def _title(against: str) -> str:
    return f"scored against the {against}" + (" (headline)" if against == "truth" else "")


def _wide(results: dict, against: str, columns) -> Table:
    table = Table(title=_title(against))
    for c in columns:
        table.add_column(escape(c.title), no_wrap=True, justify="left" if c.key == "model" else "right")  # "[m]" is no markup
    for row in table_rows(results, columns):
        table.add_row(*[escape(c.format(*row[c.key])) for c in columns])
    return table


def _vertical(results: dict, against: str, columns) -> Table:
    table = Table(title=_title(against), show_header=False)
    table.add_column("metric", no_wrap=True)
    table.add_column("value", no_wrap=True, justify="right")
    for i, row in enumerate(table_rows(results, columns)):
        if i:
            table.add_section()
        table.add_row(f"[bold]{escape(str(row['model'][0]))}[/]", "")
        for c in columns[1:]:
            table.add_row(escape(c.title), escape(c.format(*row[c.key])))
    return table


def _width(console: Console, table: Table) -> int:
    return Measurement.get(console, console.options.update(max_width=100_000), table).maximum


def print_scores(console: Console, results: dict[str, dict], against: str, full_table: str | None = None) -> None:
    """Print the side-by-side scores so that they fit ``console.width``.

    Args:
        console: where to print.
        results: ``{model name: metrics}`` as :func:`dogma_bench.evaluate.evaluate` returns them.
        against: what they were scored against (``truth`` or ``labels``).
        full_table: the path of the report's ``table.md``, named when columns are left out.
    """
    full = _used_columns(results, TABLE_COLUMNS)
    table = _wide(results, against, full)
    if _width(console, table) > console.width:
        table = _wide(results, against, _used_columns(results, COMPACT_COLUMNS))
        if _width(console, table) > console.width:
            table = _vertical(results, against, _used_columns(results, COMPACT_COLUMNS))
        if full_table:
            table.caption = f"every column: {full_table}"
    console.print(table)
