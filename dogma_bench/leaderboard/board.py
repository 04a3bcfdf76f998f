"""A submission end to end: score and add the entry (:mod:`.entries`), then rebuild the site (:mod:`.site`).

Above both modules, so that the entries know nothing of the site that renders them.
"""

from __future__ import annotations

from pathlib import Path

from dogma_bench.leaderboard.entries import BENCHMARK_SMALL, add_entry, rescore_entries
from dogma_bench.leaderboard.site import build_site

__all__ = ["submit", "rescore"]


def submit(predictions: str | Path, data: str | Path, board: str | Path = "leaderboard", baseline: bool = False,
           date: str | None = None, required_fingerprint: str | tuple[str, ...] = BENCHMARK_SMALL.fingerprints, dry_run: bool = False) -> dict:
    """:func:`~dogma_bench.leaderboard.entries.add_entry`, then ``board/site/`` rebuilt from every entry; returns the entry.

    ``dry_run``: every check and every number of a real submission, on any data set, nothing written.
    """
    entry = add_entry(predictions, data, board=board, baseline=baseline, date=date, required_fingerprint=required_fingerprint,
                      dry_run=dry_run)
    if not dry_run:
        build_site(Path(board), Path(board) / "site")
    return entry


def rescore(predictions: list[str | Path], data: str | Path, board: str | Path = "leaderboard",
            required_fingerprint: str | tuple[str, ...] = BENCHMARK_SMALL.fingerprints) -> list[dict]:
    """:func:`~dogma_bench.leaderboard.entries.rescore_entries`, then ``board/site/`` rebuilt; returns the entries."""
    entries = rescore_entries(predictions, data, board=board, required_fingerprint=required_fingerprint)
    build_site(Path(board), Path(board) / "site")
    return entries
