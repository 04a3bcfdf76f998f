"""The label stages' compiled per-region kernels against the NumPy array forms, bit for bit."""

import numba
import numpy as np
import pytest

from dogma_bench import detmath
from dogma_bench.labels.boxes import _orientation, footprint_extent, footprint_span, region_box
from dogma_bench.labels.tracks import TrackRule, _anchored_centres, _track_sizes


def _axes(pts, s, c):
    return np.stack([pts[:, 0] * c + pts[:, 1] * s, -pts[:, 0] * s + pts[:, 1] * c], axis=1)


def _region_box_arrays(points, resolution, blur=0.0, yaw=None):
    px, py = points[:, 0], points[:, 1]
    if yaw is None:
        yaw = _orientation(px, py)
    s, c = detmath.sincos(yaw)
    along = px * c + py * s
    across = -px * s + py * c
    a_lo, a_hi = footprint_span(along, yaw, resolution)
    b_lo, b_hi = footprint_span(across, yaw, resolution)
    a_mid, b_mid = 0.5 * (a_lo + a_hi), 0.5 * (b_lo + b_hi)
    length = max(footprint_extent(along, resolution) - 2 * blur, 0.1 * resolution)
    width = max(footprint_extent(across, resolution) - 2 * blur, 0.1 * resolution)
    x = a_mid * c - b_mid * s
    y = a_mid * s + b_mid * c
    if width > length:
        width, length, yaw = length, width, yaw + np.pi / 2
    return x, y, width, length, yaw


def _frame_sizes_arrays(points, yaw, resolution, rule, blur, span_blur):
    ext, moment_sq, filled = np.empty((len(points), 2)), np.empty((len(points), 2)), np.empty(len(points), bool)
    for i, (pts, h) in enumerate(zip(points, yaw)):
        proj = _axes(pts, *detmath.sincos(h))
        spans = [np.subtract(*footprint_span(proj[:, k], h, resolution)[::-1]) for k in (0, 1)]
        filled[i] = len(pts) * (resolution * resolution) >= rule.min_fill * spans[0] * spans[1]
        moment_sq[i] = [e * e for e in (footprint_extent(proj[:, k], resolution) for k in (0, 1))]
        ext[i] = np.sqrt(moment_sq[i]) - 2 * blur if filled[i] else [spans[0] - span_blur, spans[1] - span_blur]
    return ext, moment_sq, filled


def _anchored_arrays(points, yaw, sensor, width, length, resolution, blur):
    out = np.empty((len(points), 2))
    for i, (pts, h) in enumerate(zip(points, yaw)):
        s, c = detmath.sincos(h)
        proj = _axes(pts, s, c)
        d = _axes((sensor[i] - pts.mean(axis=0))[None], s, c)[0]
        d = d / max(np.hypot(*d), 1e-9)
        pos = np.zeros(2)
        for k, size in ((0, length), (1, width)):
            lo, hi = footprint_span(proj[:, k], h, resolution)
            toward = float(d[k])
            near = hi - blur if toward > 0 else lo + blur
            anchored = near - np.sign(toward) * size / 2
            pos[k] = abs(toward) * anchored + (1 - abs(toward)) * 0.5 * (lo + hi)
        out[i] = (c * pos[0] - s * pos[1], s * pos[0] + c * pos[1])
    return out


def _regions(rng, count, resolution=0.2):
    """Cell-centre regions as the label stages see them: lattice points of filled boxes, faces
    (an I, an L), scattered cells, far from the origin too, on grids moved by a world offset."""
    out = []
    for _ in range(count):
        n_a, n_b = int(rng.integers(1, 30)), int(rng.integers(1, 12))
        rr, cc = np.meshgrid(np.arange(n_b), np.arange(n_a), indexing="ij")
        cells = np.column_stack([cc.ravel(), rr.ravel()]).astype(np.float64)
        kind = rng.integers(0, 4)
        if kind == 1:
            cells = cells[(cells[:, 0] == 0) | (cells[:, 1] == 0)]
        elif kind == 2:
            cells = cells[rng.random(len(cells)) < 0.4]
        if len(cells) == 0:
            cells = np.zeros((1, 2))
        offset = rng.integers(-100, 100, 2) + (0.5 if rng.random() < 0.5 else rng.uniform(0, 1, 2) * 300)
        pts = (cells + offset) * resolution
        if rng.random() < 0.3:  # turned (a world frame's cells rotated onto another grid)
            s, c = np.sin(0.3), np.cos(0.3)
            pts = pts @ np.array([[c, s], [-s, c]])
        out.append(np.ascontiguousarray(pts))
    return out


def _same(a, b):
    np.testing.assert_array_equal(np.asarray(a, np.float64).view(np.int64), np.asarray(b, np.float64).view(np.int64))


@numba.njit
def _total(a):
    return detmath.nb_sum(a)


@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 127, 128, 129, 255, 256, 1000, 5003])
def test_nb_sum_is_numpys_sum(n):
    rng = np.random.default_rng(n)
    total = _total
    for _ in range(30):
        a = rng.normal(0, 1, n) * 10.0 ** rng.integers(-8, 9, n)
        _same(total(a), np.sum(a))
        _same(total(a[::3]), np.sum(a[::3]))  # strided, as a column of an [n, 2] array
    _same(total(np.array([-0.0] * min(n, 9))), np.sum(np.array([-0.0] * min(n, 9))))


def test_region_box_is_its_array_form():
    rng = np.random.default_rng(1)
    for pts in _regions(rng, 800):
        blur = float(rng.choice([0.0, 0.04, 0.1]))
        yaw = None if rng.random() < 0.5 else float(rng.uniform(-4, 4))
        _same(region_box(pts, 0.2, blur, yaw), _region_box_arrays(pts, 0.2, blur, yaw))


def test_track_sizes_and_anchored_centres_are_their_array_forms():
    from dogma_bench.labels import tracks

    rng = np.random.default_rng(2)
    rule = TrackRule()
    for _ in range(60):
        points = _regions(rng, int(rng.integers(1, 40)))
        yaw = rng.uniform(-4, 4, len(points))
        ext, moment_sq, filled = np.empty((len(points), 2)), np.empty((len(points), 2)), np.empty(len(points), bool)
        flat, starts = tracks._packed(points)
        tracks._frame_sizes(flat, starts, yaw, 0.2, float(rule.min_fill), 0.05, 0.1, ext, moment_sq, filled)
        want = _frame_sizes_arrays(points, yaw, 0.2, rule, 0.05, 0.1)
        for got, expected in zip((ext, moment_sq), want[:2]):
            _same(got, expected)
        np.testing.assert_array_equal(filled, want[2])
        _track_sizes(points, yaw, 0.2, rule, 0.05, 0.1)  # runs on the kernel's output
        sensor = rng.uniform(-30, 30, (len(points), 2))
        sensor[0] = points[0].mean(axis=0)  # the sensor on a region's middle: no direction
        _same(_anchored_centres(points, yaw, sensor, 1.8, 4.4, 0.2, 0.03),
              _anchored_arrays(points, yaw, sensor, 1.8, 4.4, 0.2, 0.03))


def test_mean_over_rows_adds_them_in_order():
    """What ``_anchor_frames`` relies on: NumPy's ``mean(axis=0)`` of a C-ordered ``[n, 2]``."""
    rng = np.random.default_rng(3)
    for n in (1, 2, 9, 130, 700, 5000):
        pts = np.ascontiguousarray(rng.normal(0, 1, (n, 2)) * 10.0 ** rng.integers(-6, 7, (n, 1)))
        acc = np.zeros(2)
        for row in pts:
            acc = acc + row
        _same(pts.mean(axis=0), acc / n)
