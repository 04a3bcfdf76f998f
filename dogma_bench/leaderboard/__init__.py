"""The leaderboard: one JSON entry per scored submission, and a generated Markdown table."""

from dogma_bench.leaderboard.entries import (
    BENCHMARK_SMALL_FINGERPRINT,
    LeaderboardError,
    add_entry,
    load_entries,
    render_markdown,
    rescore_entries,
)

__all__ = ["BENCHMARK_SMALL_FINGERPRINT", "LeaderboardError", "add_entry", "load_entries", "render_markdown",
           "rescore_entries"]
