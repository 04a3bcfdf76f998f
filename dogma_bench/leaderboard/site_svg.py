"""Curve plots as small, deterministic inline SVG (no matplotlib, no scripts, nothing external).

A plot is a unit box (both axes 0..1, as for PR and ROC curves) with a grid, tick labels and axis
titles, and a legend below; each series is one ``<polyline>``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from html import escape

__all__ = ["Series", "svg_plot"]

WIDTH, HEIGHT = 420, 360
LEFT, RIGHT, TOP, BOTTOM = 52, 12, 28, 44  # margins around the plotting box


@dataclass(frozen=True)
class Series:
    """One curve: its legend label, points and look (``faint``: the paper's curves, drawn dashed and pale)."""

    label: str
    xs: list
    ys: list
    color: str = "#1f77b4"
    faint: bool = False


def _px(x: float, y: float) -> tuple[float, float]:
    box_w, box_h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    return LEFT + x * box_w, TOP + (1.0 - y) * box_h


def _points(xs: list, ys: list) -> str:
    out = []
    for x, y in zip(xs, ys):
        if x is None or y is None or not (math.isfinite(float(x)) and math.isfinite(float(y))):
            continue  # a gap in the data (missing or NaN) is skipped
        px, py = _px(min(max(float(x), 0.0), 1.0), min(max(float(y), 0.0), 1.0))
        out.append(f"{px:.1f},{py:.1f}")
    return " ".join(out)


def svg_plot(title: str, xlabel: str, ylabel: str, series: list[Series], diagonal: bool = False) -> str:
    """An ``<svg>`` element with the curves of ``series`` on unit axes; every text is escaped.

    ``diagonal`` draws the chance line (ROC); the legend goes below the axes, one row per series.
    """
    total = HEIGHT + 16 * len(series)
    parts = [f'<svg class="plot" viewBox="0 0 {WIDTH} {total}" width="{WIDTH}" height="{total}" '
             f'xmlns="http://www.w3.org/2000/svg" role="img" aria-label="{escape(title, quote=True)}">',
             f'<text x="{WIDTH / 2:.0f}" y="18" class="plot-title" text-anchor="middle">{escape(title)}</text>']
    for i in range(6):
        v = i / 5
        x, _ = _px(v, 0)
        _, y = _px(0, v)
        parts.append(f'<line class="grid" x1="{x:.1f}" y1="{TOP}" x2="{x:.1f}" y2="{HEIGHT - BOTTOM}"/>')
        parts.append(f'<line class="grid" x1="{LEFT}" y1="{y:.1f}" x2="{WIDTH - RIGHT}" y2="{y:.1f}"/>')
        parts.append(f'<text x="{x:.1f}" y="{HEIGHT - BOTTOM + 14}" text-anchor="middle">{v:.1f}</text>')
        parts.append(f'<text x="{LEFT - 6}" y="{y + 4:.1f}" text-anchor="end">{v:.1f}</text>')
    parts.append(f'<rect class="frame" x="{LEFT}" y="{TOP}" width="{WIDTH - LEFT - RIGHT}" '
                 f'height="{HEIGHT - TOP - BOTTOM}"/>')
    parts.append(f'<text x="{(LEFT + WIDTH - RIGHT) / 2:.0f}" y="{HEIGHT - 8}" '
                 f'text-anchor="middle">{escape(xlabel)}</text>')
    parts.append(f'<text transform="translate(14 {(TOP + HEIGHT - BOTTOM) / 2:.0f}) rotate(-90)" '
                 f'text-anchor="middle">{escape(ylabel)}</text>')
    if diagonal:
        (x0, y0), (x1, y1) = _px(0, 0), _px(1, 1)
        parts.append(f'<line class="chance" x1="{x0:.1f}" y1="{y0:.1f}" x2="{x1:.1f}" y2="{y1:.1f}"/>')
    for s in series:
        style = ' stroke-dasharray="5 3" stroke-opacity="0.45"' if s.faint else ""
        parts.append(f'<polyline class="curve" fill="none" stroke="{escape(s.color, quote=True)}" stroke-width="2"'
                     f'{style} points="{_points(s.xs, s.ys)}"/>')
    for i, s in enumerate(series):  # the legend, one row per series below the plot
        y = HEIGHT + 4 + 16 * i
        style = ' stroke-dasharray="5 3" stroke-opacity="0.45"' if s.faint else ""
        parts.append(f'<line x1="{LEFT}" y1="{y - 4}" x2="{LEFT + 22}" y2="{y - 4}" '
                     f'stroke="{escape(s.color, quote=True)}" stroke-width="2"{style}/>')
        parts.append(f'<text x="{LEFT + 28}" y="{y}" class="legend">{escape(s.label)}</text>')
    parts.append("</svg>")
    return "\n".join(parts)
