"""Pictures of a DOGMa frame: occupancy probability with the velocity field on top."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dogma_bench.conventions import occupancy_probability  # noqa: E402
from dogma_bench.geometry import box_corners  # noqa: E402
from dogma_bench.grid import GridSpec  # noqa: E402

__all__ = ["draw_dogma", "save_dogma"]


def draw_dogma(state: np.ndarray, grid: GridSpec, ax, boxes=None, min_occupancy: float = 0.6,
               min_speed: float = 0.5, stride: int = 2) -> None:
    """Draw ``P_O`` (north up) and arrows of the cell velocities where the cell is occupied
    (``P_O > min_occupancy``) and moving (``|v| > min_speed`` m/s). ``boxes``: optional truth
    rows (``x, y, width, length, yaw``) drawn as outlines."""
    p_o = occupancy_probability(state)
    x0, y0, x1, y1 = grid.bounds
    ax.imshow(p_o, origin="lower", extent=(x0, x1, y0, y1), cmap="gray_r", vmin=0, vmax=1, interpolation="nearest")
    xs, ys = grid.cell_centers()
    speed = np.hypot(state[2], state[3])
    show = (p_o > min_occupancy) & (speed > min_speed)
    show[::stride, :] &= True
    sub = np.zeros_like(show)
    sub[::stride, ::stride] = True
    show &= sub
    q = ax.quiver(xs[show], ys[show], state[2][show], state[3][show], speed[show], cmap="plasma", clim=(0, 8),
                  angles="xy", scale_units="xy", scale=2.0, width=0.003)
    plt.colorbar(q, ax=ax, fraction=0.04, label="cell speed [m/s] (arrow: 0.5 s of travel)")
    if boxes is not None:
        for r in boxes.itertuples(index=False):
            c = box_corners(r.x, r.y, r.width, r.length, r.yaw)
            ax.plot(*np.vstack([c, c[:1]]).T, color="#2ca02c", lw=0.8)
            ax.arrow(r.x, r.y, r.vx * 0.5, r.vy * 0.5, color="#2ca02c", width=0.03, head_width=0.25, lw=0)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")


def save_dogma(state: np.ndarray, grid: GridSpec, out: str | Path, boxes=None, title: str = "") -> Path:
    """Write a picture of one DOGMa frame (``state`` float ``[7, rows, cols]``) to ``out``."""
    out = Path(out)
    fig, ax = plt.subplots(figsize=(9, 8))
    try:
        draw_dogma(state, grid, ax, boxes=boxes)
        ax.set_title(title or "DOGMa: occupancy probability and cell velocities (green: truth)")
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=160, bbox_inches="tight")
    finally:
        plt.close(fig)
    return out
