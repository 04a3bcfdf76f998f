import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from dogma_bench.anchors import ORIENTATIONS, Anchors, default_anchors, fit_anchor_shapes, shape_iou
from dogma_bench.geometry import box_corners
from dogma_bench.grid import GridSpec
from dogma_bench.targets import DecodeParams, decode, encode, wrap_half_turn

GRID = GridSpec(40, 40, 0.2)


def test_shape_iou_and_kmeans_find_the_clusters():
    assert shape_iou([[1.0, 2.0]], [[1.0, 2.0]])[0, 0] == 1.0
    assert shape_iou([[1.0, 1.0]], [[2.0, 2.0]])[0, 0] == pytest.approx(0.25)
    rng = np.random.default_rng(0)
    truth = np.array([[0.5, 0.4], [0.65, 1.75], [1.8, 4.4]])
    sizes = np.concatenate([t * rng.normal(1, 0.03, (300, 2)) for t in truth])
    shapes = fit_anchor_shapes(sizes, k=3, seed=1)
    assert np.allclose(shapes, truth, rtol=0.05)
    assert np.array_equal(fit_anchor_shapes(sizes, k=3, seed=1), shapes)  # seeded: reproducible
    with pytest.raises(ValueError, match="at least 10"):
        fit_anchor_shapes(sizes[:5])


def test_anchor_layout():
    a = default_anchors()
    assert a.count == 120 and len(ORIENTATIONS) == 12
    assert np.rad2deg(ORIENTATIONS) == pytest.approx([15.0 * i for i in range(12)])
    t = a.table()
    assert t.shape == (120, 3) and t[13, 0] == a.shapes[1, 0] and t[13, 2] == ORIENTATIONS[1]
    assert Anchors.from_dict(a.to_dict()).to_dict() == a.to_dict()


def test_encode_matches_shapely_on_small_cases():
    anchors = default_anchors()
    box = np.array([[0.3, -0.5, 0.6, 1.8, 0.4]])
    t = encode(box, GRID, anchors)
    r, c = np.nonzero(t["a_max"] > 0)
    assert len(r) > 10
    xs, ys = GRID.cell_centers()
    truth_poly = Polygon(box_corners(*box[0]))
    for k in range(0, len(r), 7):
        for a in (0, 17, 59, 119):
            w, length, yaw = anchors.table()[a]
            poly = Polygon(box_corners(xs[r[k], c[k]], ys[r[k], c[k]], w, length, yaw))
            expected = poly.intersection(truth_poly).area / poly.union(truth_poly).area
            assert t["iou"][a, r[k], c[k]] == pytest.approx(expected, abs=1e-5)
    s = 4
    assert t["dw"][s, r[0], c[0]] == pytest.approx((0.6 - anchors.shapes[s, 0]) / anchors.shapes[s, 0], abs=1e-6)
    assert t["dori"][2, r[0], c[0]] == pytest.approx(float(wrap_half_turn(0.4 - ORIENTATIONS[2])), abs=1e-6)
    outside = t["a_max"] == 0
    assert (t["iou"][:, outside] == 0).all() and (t["dw"][:, outside] == 0).all()


def test_encode_then_decode_returns_the_box():
    anchors = default_anchors()
    boxes = np.array([[1.1, 0.9, 1.8, 4.4, 0.3], [-2.0, -1.5, 0.55, 0.45, -1.2]])
    t = encode(boxes, GRID, anchors)
    out = decode(t, GRID, anchors, DecodeParams(score_threshold=0.3, nms_iou=0.1, max_candidates=None, vote=False))
    assert len(out) == 2
    for b in boxes:
        d = out[np.argmin(np.hypot(out[:, 0] - b[0], out[:, 1] - b[1]))]
        assert np.hypot(d[0] - b[0], d[1] - b[1]) <= GRID.resolution * 0.75  # decoded at a cell centre
        assert d[2] == pytest.approx(b[2], abs=1e-4) and d[3] == pytest.approx(b[3], abs=1e-4)
        assert abs(float(wrap_half_turn(d[4] - b[4]))) < 1e-4


def test_empty_frame():
    t = encode(np.zeros((0, 5)), GRID, default_anchors())
    assert t["iou"].shape == (120, 40, 40) and t["a_max"].max() == 0
    assert decode(t, GRID, default_anchors()).shape == (0, 6)
