"""A submission end to end: score and add the entry (:mod:`.entries`), then rebuild the site (:mod:`.site`).

Above both modules, so that the entries know nothing of the site that renders them. The site is
built beside ``board/site`` and renamed onto it (:func:`dogma_bench.atomic.replacing`), under the
board's lock that :func:`~dogma_bench.leaderboard.entries.add_entry` holds: a reader sees the old
site or the new one, and a failed build leaves the old one, the table and the entries as they were.
"""

from __future__ import annotations

from pathlib import Path

from dogma_bench.atomic import replacing
from dogma_bench.leaderboard.entries import BENCHMARK_SMALL, add_entry, rescore_entries
from dogma_bench.leaderboard.site import build_site

__all__ = ["submit", "rescore", "publish_site"]


def publish_site(board: Path) -> None:
    """``board/site/`` rebuilt from every entry of ``board``, replaced as a whole."""
    with replacing(Path(board) / "site") as scratch:
        build_site(Path(board), scratch)


def submit(predictions: str | Path, data: str | Path, board: str | Path = "leaderboard", baseline: bool = False,
           date: str | None = None, required_fingerprint: str | tuple[str, ...] = BENCHMARK_SMALL.fingerprints, dry_run: bool = False,
           ablated: str | Path | None = None) -> dict:
    """:func:`~dogma_bench.leaderboard.entries.add_entry`, then ``board/site/`` rebuilt from every entry; returns the entry.

    ``dry_run``: every check and every number of a real submission, on any data set, nothing written.
    ``ablated``: the checkpoint's predictions reset every frame, for the entry's memory gain.
    """
    return add_entry(predictions, data, board=board, baseline=baseline, date=date, required_fingerprint=required_fingerprint,
                     dry_run=dry_run, publish=None if dry_run else publish_site, ablated=ablated)


def rescore(predictions: list[str | Path], data: str | Path, board: str | Path = "leaderboard",
            required_fingerprint: str | tuple[str, ...] = BENCHMARK_SMALL.fingerprints) -> list[dict]:
    """:func:`~dogma_bench.leaderboard.entries.rescore_entries`, then ``board/site/`` rebuilt; returns the entries."""
    return rescore_entries(predictions, data, board=board, required_fingerprint=required_fingerprint, publish=publish_site)
