"""rects_overlap (the separating-axis test) and the box rasteriser against shapely and their array forms."""

import numpy as np
import pytest
import shapely

from dogma_bench.geometry import box_corners, rasterize_box, rasterize_box_np, rasterize_boxes, rects_overlap
from dogma_bench.grid import GridSpec


def _array_form(rects, others, margin):
    """The separating-axis test written with NumPy broadcasting, every pair at once."""
    k, m = len(rects), len(others)
    axes_a = rects[:, [1, 2]] - rects[:, [0, 1]]
    axes_b = others[:, [1, 2]] - others[:, [0, 1]]
    axes = np.concatenate([np.broadcast_to(axes_a[:, None], (k, m, 2, 2)), np.broadcast_to(axes_b[None], (k, m, 2, 2))], axis=2)
    axes = axes / np.sqrt(axes[..., 0] * axes[..., 0] + axes[..., 1] * axes[..., 1])[..., None]
    proj_a = rects[:, None, None, :, 0] * axes[..., 0, None] + rects[:, None, None, :, 1] * axes[..., 1, None]
    proj_b = others[None, :, None, :, 0] * axes[..., 0, None] + others[None, :, None, :, 1] * axes[..., 1, None]
    gap = np.maximum(proj_b.min(-1) - proj_a.max(-1), proj_a.min(-1) - proj_b.max(-1))
    return np.all(gap < margin, axis=-1)


def _boxes(rng, n, decimals):
    yaw = rng.choice([0.0, np.pi / 2, rng.uniform(-np.pi, np.pi)], n)
    return box_corners(rng.uniform(-5, 5, n).round(decimals), rng.uniform(-5, 5, n).round(decimals),
                       rng.uniform(0.3, 5, n).round(1), rng.uniform(0.3, 5, n).round(1), yaw)


@pytest.mark.parametrize("margin", [0.0, 0.05, 0.3])
def test_rects_overlap_is_the_array_form_on_every_pair(margin):
    rng = np.random.default_rng(7)
    pairs = 0
    for _ in range(400):  # rounded centres and sizes: many touching and aligned edges
        rects, others = _boxes(rng, int(rng.integers(1, 6)), int(rng.integers(0, 2))), _boxes(rng, int(rng.integers(1, 8)), 1)
        got = rects_overlap(rects, others, margin)
        np.testing.assert_array_equal(got, _array_form(rects, others, margin))
        pairs += got.size
    assert pairs > 3000


def test_rects_overlap_agrees_with_shapely():
    rng = np.random.default_rng(8)
    rects, others = _boxes(rng, 60, 3), _boxes(rng, 80, 3)
    got = rects_overlap(rects, others)
    polys_a, polys_b = shapely.polygons(rects), shapely.polygons(others)
    area = shapely.area(shapely.intersection(polys_a[:, None], polys_b[None]))
    clear = area < 1e-9  # touching or apart
    assert got.any() and (~got).any()
    np.testing.assert_array_equal(got[~clear], True)
    distance = shapely.distance(polys_a[:, None], polys_b[None])
    np.testing.assert_array_equal(got[distance > 1e-9], False)
    # within a margin: rectangles closer than it along every axis count as touching
    near = rects_overlap(rects, others, 0.5)
    assert (near >= got).all()
    np.testing.assert_array_equal(near[distance >= 0.5 * np.sqrt(2) + 1e-9], False)


def test_rects_overlap_edges_and_shapes():
    unit = box_corners(0.0, 0.0, 1.0, 1.0, 0.0)
    beside = box_corners(1.0, 0.0, 1.0, 1.0, 0.0)  # sharing an edge
    assert not rects_overlap(unit[None], beside[None])[0, 0]  # touching edges do not count
    assert rects_overlap(unit[None], beside[None], 0.01)[0, 0]  # within a margin they do
    assert rects_overlap(unit[None], unit[None])[0, 0]
    assert rects_overlap(np.zeros((0, 4, 2)), unit[None]).shape == (0, 1)
    assert rects_overlap(unit[None], np.zeros((0, 4, 2))).shape == (1, 0)


def _grid_boxes(rng, grid, n):
    """Boxes on and off ``grid``: centres and sizes on the cell lattice (edges through cell centres)
    and anywhere, headings axis-aligned and free."""
    on_lattice = rng.random(n) < 0.5
    half = grid.resolution / 2
    x = np.where(on_lattice, rng.integers(-grid.cols, grid.cols, n) * half, rng.uniform(-0.7, 0.7, n) * grid.width)
    y = np.where(on_lattice, rng.integers(-grid.rows, grid.rows, n) * half, rng.uniform(-0.7, 0.7, n) * grid.height)
    w = np.where(on_lattice, rng.integers(1, 12, n) * grid.resolution, rng.uniform(0.05, 3.0, n))
    length = np.where(on_lattice, rng.integers(1, 30, n) * grid.resolution, rng.uniform(0.05, 6.0, n))
    yaw = rng.choice([0.0, np.pi / 2, -np.pi, np.pi / 4, 1e-12], n)
    yaw = np.where(rng.random(n) < 0.5, yaw, rng.uniform(-7, 7, n))
    return np.column_stack([x, y, w, length, yaw])


@pytest.mark.parametrize("grid", [GridSpec(64, 64, 0.3), GridSpec(48, 80, 0.15), GridSpec(192, 192, 0.2)])
def test_rasterize_box_is_its_array_form_cell_for_cell(grid):
    rng = np.random.default_rng(11)
    boxes = _grid_boxes(rng, grid, 600)
    cells = 0
    for box in boxes:
        got, want = np.zeros(grid.shape, bool), np.zeros(grid.shape, bool)
        rasterize_box(got, grid, *box)
        rasterize_box_np(want, grid, *box)
        np.testing.assert_array_equal(got, want)
        cells += int(want.sum())
    assert cells > 10_000
    together = np.zeros(grid.shape, bool)
    rasterize_boxes(together, grid, boxes[:40])
    one_by_one = np.zeros(grid.shape, bool)
    for box in boxes[:40]:
        rasterize_box_np(one_by_one, grid, *box)
    np.testing.assert_array_equal(together, one_by_one)


def test_rasterize_box_holds_the_cell_centres_shapely_finds_inside():
    grid = GridSpec(64, 64, 0.3)
    rng = np.random.default_rng(12)
    xs, ys = grid.cell_centers()
    centres = shapely.points(xs.ravel(), ys.ravel())
    for box in _grid_boxes(rng, grid, 60):
        mask = np.zeros(grid.shape, bool)
        rasterize_box(mask, grid, *box)
        polygon = shapely.Polygon(box_corners(*box))
        inside = shapely.contains(polygon, centres).reshape(grid.shape)  # strictly inside
        near_edge = (shapely.distance(polygon.exterior, centres) < 1e-9).reshape(grid.shape)
        np.testing.assert_array_equal(mask[~near_edge], inside[~near_edge])


def test_rasterize_box_answers_odd_boxes_and_masks():
    grid = GridSpec(16, 16, 0.5)
    for box in ([np.nan, 0, 1, 1, 0], [0, 0, np.inf, 1, 0], [0, 0, 1, 1, np.nan], [1e300, 0, 1, 1, 0], [0, 0, 1e30, 1e30, 0]):
        got, want = np.zeros(grid.shape, bool), np.zeros(grid.shape, bool)
        with np.errstate(all="ignore"):
            rasterize_box(got, grid, *box)
            rasterize_box_np(want, grid, *box)
        np.testing.assert_array_equal(got, want)
    with pytest.raises(ValueError, match="mask must be bool"):
        rasterize_boxes(np.zeros((16, 16), np.uint8), grid, np.zeros((1, 5)))
    with pytest.raises(ValueError, match="mask must be bool"):
        rasterize_boxes(np.zeros((8, 16), bool), grid, np.zeros((1, 5)))
    empty = np.zeros(grid.shape, bool)
    rasterize_boxes(empty, grid, np.zeros((0, 5)))
    assert not empty.any()
