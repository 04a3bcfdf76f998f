"""The one registry of score columns: every table of scores reads its columns from here.

A :class:`Column` says what a column is called (header and unit), how its numbers are printed,
which value is best, where it appears (:data:`REPORT`: ``evaluate``'s ``table.md`` / ``.csv`` /
``.tex``; :data:`CONSOLE`: the printed table on a narrow terminal, the report's columns where it
is wide; :data:`MARKDOWN`: ``leaderboard/README.md``; :data:`SITE`: the static site), and where
its value and bootstrap interval sit in a prediction set's results (``metrics.json``, what
:func:`dogma_bench.evaluate.evaluate` returns) and in a leaderboard entry
(``leaderboard/entries/*.json``). Free-text columns (``digits is None``) come from submissions:
the Markdown renders them through :func:`dogma_bench.untrusted_text.markdown_cell`, the site
HTML-escapes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dogma_bench.protocol import PROTOCOL

__all__ = ["Column", "COLUMNS", "REPORT", "CONSOLE", "MARKDOWN", "SITE", "columns_for", "column", "format_value",
           "read_path"]

REPORT, CONSOLE, MARKDOWN, SITE = "report", "console", "markdown", "site"
_EVERYWHERE = frozenset({REPORT, CONSOLE, MARKDOWN, SITE})
_BOARD = frozenset({MARKDOWN, SITE})


@dataclass(frozen=True)
class Column:
    """One column of the score tables.

    Attributes:
        key: its name in the CSV, the site's ``data-key`` and the compare page.
        header: what a table's head shows, without the unit.
        unit: ``"m"``, ``"deg"``, ``"ms"`` or ``""`` (no unit), shown as ``header [unit]``.
        digits: decimals of its numbers; ``None`` for free text (a submission's words).
        better: ``"high"`` or ``"low"``: which value is best; ``None`` for text.
        where: the tables it appears in (:data:`REPORT`, :data:`CONSOLE`, :data:`MARKDOWN`, :data:`SITE`).
        result: its value's path in one prediction set's results (``()``: not in the results).
        result_interval: its bootstrap interval's path there (``None``: no interval).
        entry: its value's path in a leaderboard entry (``()``: not in an entry).
        entry_interval: its interval's path in an entry.
    """

    key: str
    header: str
    unit: str = ""
    digits: int | None = 3
    better: str | None = "high"
    where: frozenset = _EVERYWHERE
    result: tuple = ()
    result_interval: tuple | None = None
    entry: tuple = ()
    entry_interval: tuple | None = None

    @property
    def title(self) -> str:
        """The header with its unit: ``Width [m]``."""
        return f"{self.header} [{self.unit}]" if self.unit else self.header

    @property
    def is_text(self) -> bool:
        return self.digits is None

    def of_result(self, result: dict, name: str | None = None) -> tuple:
        """``(value, interval or None)`` of this column in one prediction set's results
        (``model``: ``name``, the set's name in the report)."""
        if self.key == "model":
            return name, None
        return read_path(result, self.result), read_path(result, self.result_interval) if self.result_interval else None

    def of_entry(self, entry: dict) -> tuple:
        """``(value, interval or None)`` of this column in a leaderboard entry."""
        value = read_path(entry, self.entry)
        interval = read_path(entry, self.entry_interval) if self.entry_interval else None
        if not (isinstance(interval, (list, tuple)) and len(interval) == 2):
            interval = None
        return value, interval

    def format(self, value, interval=None) -> str:
        """The value as the tables print it (``-`` for none)."""
        return format_value(value, interval, 0 if self.digits is None else self.digits)


def read_path(data, path: tuple | None):
    """The value at ``path`` (keys) in nested dicts, ``None`` where any step is missing."""
    value = data
    for key in path or ():
        if not isinstance(value, dict):
            return None
        value = value.get(key)
    return value


def format_value(value, interval=None, digits: int = 3) -> str:
    """``0.262 [0.21, 0.31]``: the value to ``digits`` decimals, the interval to one fewer (at
    least one: ``27.0 [24.1, 30.2]``), or as many as the value where fewer would print bounds
    that exclude the printed value or lie one step apart (``0.009 [0.005, 0.016]``, not
    ``[0.01, 0.02]``; ``0.937 [0.927, 0.945]``, not ``[0.93, 0.94]``); ``-`` for none."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, str):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and digits == 0:
        return str(int(value))
    text = f"{value:.{digits}f}"
    if interval and all(v is not None for v in interval):
        d = max(digits - 1, 1)
        shown = float(text)
        # more digits where fewer would print bounds that exclude the value or hardly differ
        while d < digits and not (round(interval[0], d) <= shown <= round(interval[1], d)
                                  and round(interval[1], d) - round(interval[0], d) > 1.5 * 10.0 ** -d):
            d += 1
        text += f" [{interval[0]:.{d}f}, {interval[1]:.{d}f}]"
    return text


def _text(key: str, header: str, where=_BOARD, entry: tuple | None = None) -> Column:
    return Column(key, header, digits=None, better=None, where=where, entry=entry or (key,))


def _metric(key: str, header: str, result: tuple, entry: tuple, interval: bool = False, unit: str = "",
            digits: int = 3, better: str = "high", where=_EVERYWHERE) -> Column:
    """A score column; with ``interval``, its bootstrap interval sits beside it as ``<last key>_interval``."""
    def beside(path):
        return (*path[:-1], f"{path[-1]}_interval") if interval else None
    return Column(key, header, unit, digits, better, frozenset(where), result, beside(result), entry, beside(entry))


def _rmse(key: str, header: str, unit: str, digits: int = 3) -> Column:
    return _metric(key, header, ("detection", "rmse", key), ("metrics", "rmse", key), interval=True, unit=unit,
                   digits=digits, better="low", where={REPORT, MARKDOWN, SITE})


def _tracking(key: str, header: str, result: tuple, digits: int = 3, where=frozenset({REPORT, MARKDOWN, SITE}),
              better: str = "high") -> Column:
    return _metric(key, header, ("tracking", *result), ("metrics", "tracking", key), digits=digits, better=better,
                   where=where)


_OTHER_IOU = f"{PROTOCOL.other_iou_thresholds[0]:g}"
_REPORT_ONLY = frozenset({REPORT})

# every column of every score table, in the order they are shown: who and when, the ranking
# scores (AP, AUC), the paper's Table I errors, the nuScenes view, occlusion, tracking, memory, the
# paper protocol (against the labels), then the submission's cost and provenance
COLUMNS: tuple[Column, ...] = (
    Column("model", "Model", digits=None, better=None, where=_EVERYWHERE, entry=("model",)),
    _text("team", "Team"),
    _text("date", "Date"),
    _text("supervision", "Trained on"),
    _metric("ap", "AP", ("detection", "ap"), ("metrics", "ap"), interval=True),
    _metric(f"ap_iou_{_OTHER_IOU}", f"AP@IoU{_OTHER_IOU}", ("detection", f"ap_iou_{_OTHER_IOU}"),
            ("metrics", f"ap_iou_{_OTHER_IOU}"), interval=True),
    _metric("auc", "AUC", ("segmentation", "auc"), ("metrics", "auc"), interval=True),
    _rmse("width", "Width", "m"), _rmse("length", "Length", "m"), _rmse("position", "Position", "m"),
    _rmse("orientation_deg", "Orientation", "deg", digits=1),
    *[_metric(f"nd_ap_{d:g}", f"AP@{d:g}m (centre dist.)", ("detection", "distance", "ap", f"{d:g}"),
              ("metrics", "distance", "ap", f"{d:g}"), where=_REPORT_ONLY) for d in PROTOCOL.distance_thresholds],
    _metric("nd_map", "mAP (centre dist.)", ("detection", "distance", "map"), ("metrics", "distance", "map"),
            where={REPORT, MARKDOWN, SITE}),
    _metric("ate", "ATE", ("detection", "distance", "ate"), ("metrics", "distance", "ate"), unit="m", better="low",
            where=_REPORT_ONLY),
    _metric("ase", "ASE", ("detection", "distance", "ase"), ("metrics", "distance", "ase"), better="low",
            where=_REPORT_ONLY),
    _metric("aoe_deg", "AOE", ("detection", "distance", "aoe_deg"), ("metrics", "distance", "aoe_deg"), unit="deg",
            digits=1, better="low", where=_REPORT_ONLY),
    _metric("occluded_recall", "Occluded recall", ("detection", "occluded_recall"), ("metrics", "occluded_recall"),
            interval=True, where=_EVERYWHERE),
    _tracking("mota", "MOTA", ("clear_mot", "mota")),
    _tracking("idf1", "IDF1", ("clear_mot", "idf1")),
    _tracking("hota", "HOTA", ("hota", "hota"), where=_EVERYWHERE),
    _tracking("id_switches", "ID switches", ("clear_mot", "id_switches"), digits=0, where=_REPORT_ONLY, better="low"),
    _metric("occlusion_survival", "Occlusion survival", ("tracking", "occlusion", "survival"),
            ("metrics", "tracking", "occlusion_survival"), interval=True, where={REPORT, CONSOLE}),
    # online minus reset before every frame (dogma_bench/evaluate/memory.py): only where the ablated twin was scored
    _metric("memory_gain_ap", "Memory gain AP", ("memory_gain", "ap", "gain"), ("metrics", "memory_gain", "ap", "gain"),
            interval=True, where=_EVERYWHERE),
    _metric("memory_gain_occluded_recall", "Memory gain occl. recall", ("memory_gain", "occluded_recall", "gain"),
            ("metrics", "memory_gain", "occluded_recall", "gain"), interval=True, where=_EVERYWHERE),
    _metric("memory_gain_occlusion_survival", "Memory gain survival", ("memory_gain", "occlusion_survival", "gain"),
            ("metrics", "memory_gain", "occlusion_survival", "gain"), interval=True, where=_REPORT_ONLY),
    _metric("paper_ap", "AP (labels, paper protocol)", ("paper_protocol", "ap"), ("metrics", "paper_protocol", "ap"),
            interval=True, where={REPORT, MARKDOWN, SITE}),
    _metric("paper_auc", "AUC (labels, paper protocol)", ("paper_protocol", "auc"),
            ("metrics", "paper_protocol", "auc"), interval=True, where={REPORT, MARKDOWN, SITE}),
    Column("ms_per_frame", "ms/frame", digits=1, better="low", where=_BOARD, entry=("ms_per_frame",)),
    _text("hardware", "Hardware"),
    _text("against", "Scored against", where=frozenset({MARKDOWN})),
    _text("data_fingerprint", "Data set", where=frozenset({SITE})),
    Column("protocol_version", "Protocol", digits=0, better=None, where=_BOARD, entry=("protocol_version",)),
)

_BY_KEY = {c.key: c for c in COLUMNS}


def columns_for(where: str) -> list[Column]:
    """The columns of one table (:data:`REPORT`, :data:`CONSOLE`, :data:`MARKDOWN` or :data:`SITE`), in order."""
    return [c for c in COLUMNS if where in c.where]


def column(key: str) -> Column:
    """The column named ``key`` (``KeyError`` for none)."""
    return _BY_KEY[key]
