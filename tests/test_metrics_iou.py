"""Rotated IoU against shapely polygons, exact special cases, symmetry, property tests, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely import affinity

from dogma_bench.metrics import rotated_iou


def shapely_box(x, y, width, length, yaw):
    """The box as a shapely polygon: ``length`` along the heading, built independently of the
    code under test (an axis-aligned rectangle, rotated about its centre, then moved)."""
    rect = shapely.box(-length / 2, -width / 2, length / 2, width / 2)
    return affinity.translate(affinity.rotate(rect, yaw, origin=(0, 0), use_radians=True), x, y)


def shapely_iou(a, b) -> np.ndarray:
    out = np.zeros((len(a), len(b)))
    pa = [shapely_box(*row) for row in a]
    pb = [shapely_box(*row) for row in b]
    for i, p in enumerate(pa):
        for j, q in enumerate(pb):
            union = p.area + q.area - p.intersection(q).area
            out[i, j] = p.intersection(q).area / union if union > 0 else 0.0
    return out


def random_boxes(rng, n, spread=3.0, size=(0.1, 5.0)):
    return np.column_stack([
        rng.uniform(-spread, spread, (n, 2)),
        rng.uniform(*size, (n, 2)),
        rng.uniform(-2 * np.pi, 2 * np.pi, n),
    ])


def test_matches_shapely_on_random_overlapping_boxes():
    rng = np.random.default_rng(0)
    a = random_boxes(rng, 120)
    b = random_boxes(rng, 90)
    got = rotated_iou(a, b)
    assert got.shape == (120, 90) and got.dtype == np.float64
    np.testing.assert_allclose(got, shapely_iou(a, b), rtol=0, atol=1e-10)
    assert (got > 0).mean() > 0.3  # the set really exercises overlaps


def test_matches_shapely_across_scales_and_far_from_origin():
    rng = np.random.default_rng(1)
    for spread, size, offset in [(0.5, (0.01, 0.3), 0.0), (40.0, (0.5, 6.0), 0.0), (2.0, (0.5, 4.0), 1e4)]:
        a = random_boxes(rng, 60, spread, size)
        b = random_boxes(rng, 60, spread, size)
        a[:, :2] += offset
        b[:, :2] += offset
        np.testing.assert_allclose(rotated_iou(a, b), shapely_iou(a, b), rtol=0, atol=1e-8 if offset else 1e-10)


def test_nested_boxes_give_the_area_ratio():
    rng = np.random.default_rng(2)
    big = np.array([[1.0, -2.0, 4.0, 8.0, 0.3]])
    for _ in range(50):
        w, length = rng.uniform(0.1, 1.0, 2)
        # a small box anywhere well inside the big one, any heading
        along, across = rng.uniform(-2.5, 2.5), rng.uniform(-1.0, 1.0)
        c, s = np.cos(0.3), np.sin(0.3)
        small = np.array([[1.0 + along * c - across * s, -2.0 + along * s + across * c, w, length, rng.uniform(-4, 4)]])
        assert rotated_iou(small, big)[0, 0] == pytest.approx(w * length / 32.0, rel=1e-12)
        assert rotated_iou(big, small)[0, 0] == pytest.approx(w * length / 32.0, rel=1e-12)


def test_touching_boxes_have_zero_iou():
    base = np.array([[0.0, 0.0, 1.0, 2.0, 0.0]])
    edge = np.array([[2.0, 0.0, 1.0, 2.0, 0.0]])  # shares the edge x = 1
    corner = np.array([[2.0, 1.0, 1.0, 2.0, 0.0]])  # shares the corner (1, 0.5)
    assert rotated_iou(base, edge)[0, 0] == 0.0
    assert rotated_iou(base, corner)[0, 0] == 0.0
    # rotated, side by side along the common normal: zero up to rounding, never negative
    yaw = 0.7
    normal = np.array([-np.sin(yaw), np.cos(yaw)])
    a = np.array([[0.0, 0.0, 1.0, 3.0, yaw]])
    b = np.array([[*(normal * 1.0), 1.0, 3.0, yaw]])
    assert 0.0 <= rotated_iou(a, b)[0, 0] < 1e-12


def test_far_apart_and_disjoint_are_exactly_zero():
    rng = np.random.default_rng(3)
    a = random_boxes(rng, 40)
    b = random_boxes(rng, 40)
    b[:, 0] += 100.0
    assert np.all(rotated_iou(a, b) == 0.0)
    # disjoint but with overlapping bounding circles (the clipping path)
    a = np.array([[0.0, 0.0, 1.0, 4.0, 0.0]])
    b = np.array([[0.0, 1.2, 1.0, 4.0, 0.0]])
    assert rotated_iou(a, b)[0, 0] == 0.0


def test_identical_boxes_are_exactly_one():
    rng = np.random.default_rng(4)
    boxes = random_boxes(rng, 200, spread=1e3)
    iou = rotated_iou(boxes, boxes)
    assert np.all(np.diag(iou) == 1.0)
    assert np.all(iou <= 1.0)


def test_near_identical_boxes_never_exceed_one():
    rng = np.random.default_rng(5)
    boxes = random_boxes(rng, 300)
    nudged = boxes.copy()
    nudged[:, 4] = np.nextafter(nudged[:, 4], np.inf)
    nudged[::2, 0] = np.nextafter(nudged[::2, 0], -np.inf)
    flipped = boxes.copy()
    flipped[:, 4] += np.pi  # the same rectangle
    for other in (nudged, flipped):
        d = np.diag(rotated_iou(boxes, other))
        assert np.all(d <= 1.0) and np.all(d > 1.0 - 1e-9)


def test_degenerate_boxes_are_zero_and_never_nan():
    boxes = np.array([
        [0.0, 0.0, 0.0, 2.0, 0.3],  # no width
        [0.0, 0.0, 1.0, 0.0, 0.3],  # no length
        [0.0, 0.0, 0.0, 0.0, 0.0],  # a point
        [0.0, 0.0, 1.0, 2.0, 0.3],  # an ordinary box over them
    ])
    iou = rotated_iou(boxes, boxes)
    assert not np.isnan(iou).any()
    assert np.all(iou[:3, :] == 0.0) and np.all(iou[:, :3] == 0.0)  # 0 even against itself
    assert iou[3, 3] == 1.0


def test_symmetric_bit_for_bit():
    rng = np.random.default_rng(6)
    a = random_boxes(rng, 150)
    b = random_boxes(rng, 110)
    assert np.array_equal(rotated_iou(a, b), rotated_iou(b, a).T)


def test_parallel_and_serial_paths_agree_bit_for_bit():
    rng = np.random.default_rng(7)
    a = random_boxes(rng, 400, spread=10)
    b = random_boxes(rng, 300, spread=10)
    whole = rotated_iou(a, b)  # 120,000 pairs: the parallel kernel
    rows = np.vstack([rotated_iou(a[i : i + 50], b) for i in range(0, 400, 50)])  # 15,000: serial
    assert np.array_equal(whole, rows)


def test_empty_inputs_give_empty_matrices():
    boxes = np.zeros((3, 5))
    boxes[:, 2:4] = 1.0
    assert rotated_iou(np.zeros((0, 5)), boxes).shape == (0, 3)
    assert rotated_iou(boxes, np.zeros((0, 5))).shape == (3, 0)
    assert rotated_iou(np.zeros((0, 5)), np.zeros((0, 5))).shape == (0, 0)
    assert rotated_iou([], boxes).shape == (0, 3)


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((3, 4)), r"shape \[N, 5\].*\[3, 4\]"),
        (np.zeros(5), r"shape \[N, 5\]"),
        (np.zeros((2, 5, 1)), r"shape \[N, 5\]"),
        (np.array([[0, 0, 1, 1, np.nan], [0, 0, 1, 1, 0], [np.inf, 0, 1, 1, 0]]), r"NaN or inf values in 2 of 3 rows"),
        (np.array([[0, 0, -1, 1, 0], [0, 0, 1, -1, 0], [0, 0, 1, 1, 0]]), r"negative width or length in 2 of 3 rows"),
        ([["a", "b", "c", "d", "e"]], r"numeric"),
    ],
)
def test_bad_inputs_raise_value_error(bad, message):
    good = np.array([[0.0, 0.0, 1.0, 1.0, 0.0]])
    with pytest.raises(ValueError, match=message):
        rotated_iou(bad, good)
    with pytest.raises(ValueError, match=r"^b "):
        rotated_iou(good, bad)


# property tests -------------------------------------------------------------------------------

coord = st.floats(-20.0, 20.0, allow_nan=False)
size = st.floats(0.05, 8.0, allow_nan=False)
yaw = st.floats(-7.0, 7.0, allow_nan=False)
box = st.tuples(coord, coord, size, size, yaw)


@settings(max_examples=300, deadline=None)
@given(box, box)
def test_property_agrees_with_shapely(a, b):
    a, b = np.array([a]), np.array([b])
    got = rotated_iou(a, b)[0, 0]
    assert 0.0 <= got <= 1.0
    assert got == pytest.approx(shapely_iou(a, b)[0, 0], abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(box, box, st.floats(-100.0, 100.0), st.floats(-100.0, 100.0))
def test_property_symmetric_and_translation_invariant(a, b, tx, ty):
    a, b = np.array([a]), np.array([b])
    ab = rotated_iou(a, b)[0, 0]
    assert ab == rotated_iou(b, a)[0, 0]
    shift = np.array([[tx, ty, 0.0, 0.0, 0.0]])
    assert rotated_iou(a + shift, b + shift)[0, 0] == pytest.approx(ab, abs=1e-9)
    half_turn = np.array([[0.0, 0.0, 0.0, 0.0, np.pi]])
    assert rotated_iou(a + half_turn, b)[0, 0] == pytest.approx(ab, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(box)
def test_property_identical_is_one(a):
    assert rotated_iou(np.array([a]), np.array([a]))[0, 0] == 1.0
