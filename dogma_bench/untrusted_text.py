"""Text from submissions (model and team names, hardware, links) made safe for where it is shown.

Names come from strangers' prediction sets and leaderboard entries. In a Markdown table a ``|``
adds a column, a newline a row, ``<img …>`` or ``![](…)`` a remote image; in a matplotlib label a
pair of ``$`` starts mathtext (and a malformed one raises). These helpers make such text literal.
The site escapes its HTML itself (jinja2 autoescape).
"""

from __future__ import annotations

import html
import re

__all__ = ["one_line", "markdown_cell", "plot_label"]

_CONTROL = re.compile(r"[\x00-\x1f\x7f\u0085\u2028\u2029]+")
# the characters that mean something inside a table cell (CommonMark and GitHub's tables: code,
# emphasis, links and images, columns, strike-through); a backslash before ASCII punctuation is
# a literal in CommonMark. Line-start syntax (lists, headings) cannot occur: a cell follows "| ".
_MARKDOWN_PUNCTUATION = re.compile(r"([\\`*_\[\]()#!|~])")


def one_line(text: object, limit: int = 200) -> str:
    """``text`` as one line: control characters and line breaks become one space, at most ``limit`` characters."""
    flat = _CONTROL.sub(" ", str(text)).strip()
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"


def markdown_cell(text: object, limit: int = 200) -> str:
    """``text`` as the literal content of one Markdown table cell: one line, HTML escaped (no raw
    tags or entities), every Markdown punctuation character backslash-escaped (no links, images,
    emphasis or extra columns)."""
    escaped = html.escape(one_line(text, limit), quote=False)  # &amp; &lt; &gt;: no punctuation to escape
    return _MARKDOWN_PUNCTUATION.sub(r"\\\1", escaped)


def plot_label(text: object, limit: int = 120) -> str:
    """``text`` as a literal matplotlib label: one line, every ``$`` escaped so mathtext never starts."""
    return one_line(text, limit).replace("$", r"\$")
