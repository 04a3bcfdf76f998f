"""rects_overlap: the separating-axis test against shapely and against its array form."""

import numpy as np
import pytest
import shapely

from dogma_bench.geometry import box_corners, rects_overlap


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
