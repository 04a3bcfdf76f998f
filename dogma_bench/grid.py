"""The grid every stage shares: ``GridSpec``, its presets, and cell <-> metre conversions.

Convention (docs/conventions.md, fixed): the ego vehicle sits at the grid centre; x points east, y
north, both in metres. Cell ``(r, c)`` has its centre at

    x = (c + 0.5) * resolution - cols * resolution / 2
    y = (r + 0.5) * resolution - rows * resolution / 2

so the row index grows northward (pictures flip rows to put north up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["GridSpec", "PRESETS", "preset"]


@dataclass(frozen=True)
class GridSpec:
    """A square-celled grid centred on the ego vehicle.

    Attributes:
        rows: number of cells along y (north).
        cols: number of cells along x (east).
        resolution: cell edge length in metres.
    """

    rows: int
    cols: int
    resolution: float

    def __post_init__(self) -> None:
        for name in ("rows", "cols"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise ValueError(f"GridSpec.{name} must be a positive integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        res = self.resolution
        if isinstance(res, bool) or not isinstance(res, (int, float, np.floating, np.integer)):
            raise ValueError(f"GridSpec.resolution must be a number of metres, got {res!r}")
        if not np.isfinite(res) or res <= 0:
            raise ValueError(f"GridSpec.resolution must be a positive number of metres, got {res!r}")
        object.__setattr__(self, "resolution", float(res))

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)``."""
        return (self.rows, self.cols)

    @property
    def width(self) -> float:
        """East-west extent in metres."""
        return self.cols * self.resolution

    @property
    def height(self) -> float:
        """North-south extent in metres."""
        return self.rows * self.resolution

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the grid's outer edges in metres."""
        return (-self.width / 2, -self.height / 2, self.width / 2, self.height / 2)

    def cell_center(self, row, col):
        """Centre ``(x, y)`` in metres of cell ``(row, col)``; scalars or arrays."""
        row = np.asarray(row)
        col = np.asarray(col)
        x = (col + 0.5) * self.resolution - self.width / 2
        y = (row + 0.5) * self.resolution - self.height / 2
        return x, y

    def cell_of(self, x, y):
        """Cell ``(row, col)`` (int64) containing point ``(x, y)`` in metres.

        Points outside the grid get indices outside ``[0, rows) x [0, cols)``; use
        :meth:`contains` to test.
        """
        col = np.floor((np.asarray(x, dtype=np.float64) + self.width / 2) / self.resolution)
        row = np.floor((np.asarray(y, dtype=np.float64) + self.height / 2) / self.resolution)
        return row.astype(np.int64), col.astype(np.int64)

    def contains(self, x, y):
        """Whether point ``(x, y)`` in metres lies inside the grid (boolean, array-wise)."""
        row, col = self.cell_of(x, y)
        return (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """Arrays ``(x, y)`` of shape ``[rows, cols]`` with every cell centre in metres."""
        rows, cols = np.meshgrid(np.arange(self.rows), np.arange(self.cols), indexing="ij")
        x, y = self.cell_center(rows, cols)
        return x.astype(np.float64), y.astype(np.float64)

    def to_dict(self) -> dict:
        return {"rows": self.rows, "cols": self.cols, "resolution": self.resolution}


PRESETS: dict[str, GridSpec] = {
    "tiny": GridSpec(64, 64, 0.3),  # 19.2 m: unit tests, seconds
    "small": GridSpec(192, 192, 0.2),  # 38.4 m: default, demo, CPU benchmark
    "paper": GridSpec(901, 901, 0.15),  # 135.15 m: the paper's scale (Engel 2018)
}


def preset(name: str) -> GridSpec:
    """The ``GridSpec`` of a named preset (``tiny``, ``small`` or ``paper``)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(
            f"unknown grid preset {name!r}; choose one of {', '.join(PRESETS)}"
        ) from None
