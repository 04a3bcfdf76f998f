"""A picture of one simulated frame: structure, road users, the rig's beams and returns."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Polygon as PolygonPatch  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from dogma_bench.conventions import CLASSES  # noqa: E402
from dogma_bench.geometry import box_corners  # noqa: E402
from dogma_bench.sim.world import SimSequence  # noqa: E402

__all__ = ["CLASS_COLORS", "draw_scene", "save_scene"]

CLASS_COLORS = {"pedestrian": "#d62728", "cyclist": "#ff7f0e", "car": "#1f77b4"}
STATIC_COLORS = {"building": "#7f7f7f", "wall": "#a0a0a0", "parked_car": "#9ab0c8", "pole": "#303030", "tree": "#3a8a3a",
                 "kiosk": "#b08850", "column": "#806040"}
SENSOR_COLORS = ["#9467bd", "#17becf", "#bcbd22", "#e377c2", "#8c564b", "#2ca02c", "#7f7f7f"]


def draw_scene(seq: SimSequence, frame: int, ax, beam_stride: int = 12, show_grid: bool = True) -> None:
    """Draw ``frame`` of ``seq`` on a matplotlib axis in the grid frame (north up)."""
    ex, ey, _ = seq.ego_poses[frame]
    H = seq.world.street.half_size
    for poly, kind in zip(seq.world.polygons, seq.world.kinds):
        ax.add_patch(PolygonPatch(poly - [ex, ey], closed=True, fc=STATIC_COLORS[kind], ec="none", zorder=2))
    # beams (every beam_stride-th of the first layer) and all returns, per sensor
    for k, scan in enumerate(seq.scan(frame)):
        color = SENSOR_COLORS[k % len(SENSOR_COLORS)]
        origin = scan.pose[:2] - [ex, ey]
        angles = scan.angles()[::beam_stride]
        r = scan.ranges[0, ::beam_stride].astype(np.float64)
        length = np.where(np.isfinite(r), r, 1.5 * H)
        ends = origin + length[:, None] * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        segs = np.stack([np.broadcast_to(origin, ends.shape), ends], axis=1)
        ax.add_collection(LineCollection(segs, colors=color, linewidths=0.25, alpha=0.35, zorder=1))
        pts = scan.points() - [ex, ey]
        ax.scatter(pts[:, 0], pts[:, 1], s=0.6, c=color, lw=0, zorder=4, label=scan.sensor.name)
    # the ego vehicle
    ego = seq.rig.ego_corners((0.0, 0.0, seq.ego_poses[frame, 2]))
    ax.add_patch(PolygonPatch(ego, closed=True, fc="black", ec="black", zorder=5))
    # road users with heading, velocity and id
    rows = seq.truth[seq.truth["frame"] == frame]
    for r in rows.itertuples(index=False):
        color = CLASS_COLORS[r.cls]
        corners = box_corners(r.x, r.y, r.width, r.length, r.yaw)
        alpha = 0.35 + 0.6 * r.visibility
        ax.add_patch(PolygonPatch(corners, closed=True, fc=color, ec="black", lw=0.4, alpha=alpha, zorder=6))
        if np.hypot(r.vx, r.vy) > 0.05:
            ax.arrow(r.x, r.y, r.vx * 0.5, r.vy * 0.5, width=0.05, head_width=0.35, color=color, zorder=7, lw=0)
        ax.text(r.x, r.y + 0.6 + r.width / 2, f"{r.track_id}", fontsize=5, ha="center", zorder=8)
    if show_grid:
        grid = seq.grid
        x0, y0, x1, y1 = grid.bounds
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls="--", lw=0.8, ec="black", zorder=9))
    ax.set_xlim(-H - ex, H - ex)
    ax.set_ylim(-H - ey, H - ey)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")


def save_scene(seq: SimSequence, frame: int, out: str | Path, dpi: int = 200) -> Path:
    """Write a picture of ``frame`` to ``out`` (format from its suffix: png, svg or pdf)."""
    out = Path(out)
    fig, ax = plt.subplots(figsize=(10, 10))
    try:
        draw_scene(seq, frame, ax)
        counts = seq.truth[seq.truth["frame"] == frame]["cls"].value_counts()
        who = ", ".join(f"{counts.get(c, 0)} {c}s" for c in CLASSES)
        ax.set_title(f"{seq.recipe.name}  seed {seq.seed}  frame {frame}  ({who}; dashed: {seq.recipe.grid} grid)")
        ax.legend(loc="upper right", fontsize=6, markerscale=8)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=dpi, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out
