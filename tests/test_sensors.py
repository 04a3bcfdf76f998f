import numpy as np
import pytest

from dogma_bench.geometry import box_corners, polygon_segments
from dogma_bench.sim.recipe import RigRecipe, SensorRecipe
from dogma_bench.sim.sensors import build_rig, scan_frame, visibility

EGO = np.zeros(3)


@pytest.fixture(scope="module")
def paper_rig():
    return build_rig(RigRecipe(), 4.6, 1.9)


def test_paper_rig_is_four_vlp16_and_a_lux(paper_rig):
    names = [s.name for s in paper_rig.sensors]
    assert len(names) == 5 and names[-1] == "lux_front"
    for s in paper_rig.sensors[:4]:
        assert (s.beams, s.layers, s.max_range, s.range_sigma) == (1800, 16, 100.0, 0.03)
        assert np.rad2deg(np.diff(s.beam_angles())).mean() == pytest.approx(0.2)
        assert paper_rig.blocked_by_body(s)
    lux = paper_rig.sensors[4]
    angles = np.rad2deg(lux.beam_angles())
    assert (lux.layers, lux.max_range) == (4, 200.0)
    assert angles[0] == pytest.approx(-50) and angles[-1] == pytest.approx(50)
    # corner scanners sit at the four corners, outside the body
    mounts = np.array([s.mount[:2] for s in paper_rig.sensors[:4]])
    assert sorted(np.sign(mounts).tolist()) == sorted([[1, 1], [-1, 1], [-1, -1], [1, -1]])


def test_noise_dropout_and_no_return():
    rig = build_rig(RigRecipe(sensors=(SensorRecipe(name="s", layers=8, range_sigma=0.05, dropout=0.1, max_range=50.0),)), 4.6, 1.9)
    # a ring of wall at 20 m around the roof-centre sensor, open to the west
    angles = np.linspace(-0.75 * np.pi, 0.75 * np.pi, 400)
    pts = 20.0 * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
    segs = np.concatenate([pts[:-1], pts[1:]], axis=1)
    scan = scan_frame(rig, EGO, segs, np.random.default_rng(0))[0]
    assert scan.ranges.shape == (8, 1800) and scan.ranges.dtype == np.float32
    a = scan.sensor.beam_angles()
    west = np.abs(a) > 0.8 * np.pi
    assert np.isinf(scan.ranges[:, west]).all()  # nothing there: no return, inf
    facing = np.abs(a) < 0.7 * np.pi
    r = scan.ranges[:, facing]
    lost = np.isinf(r)
    assert lost.mean() == pytest.approx(0.1, abs=0.01)
    assert np.std(r[~lost] - 20.0) == pytest.approx(0.05, rel=0.05)  # the chord sag is < 1 mm


def test_corner_scanner_is_blocked_by_the_ego_body(paper_rig):
    scans = scan_frame(paper_rig, EGO, np.zeros((0, 4)), np.random.default_rng(0))
    front_left = scans[0]
    a = front_left.angles()
    into_body = np.abs(((a - np.deg2rad(-135)) + np.pi) % (2 * np.pi) - np.pi) < np.deg2rad(20)
    r = front_left.ranges[:, into_body]
    assert np.isfinite(r).mean() > 0.9 and np.nanmax(r[np.isfinite(r)]) < 5.5
    away = np.abs(((a - np.deg2rad(45)) + np.pi) % (2 * np.pi) - np.pi) < np.deg2rad(90)
    assert np.isinf(front_left.ranges[:, away]).all()  # open space: no returns


def _segments(corners, static=()):
    static = [polygon_segments(p) for p in static]
    objects = [polygon_segments(c) for c in corners]
    segs = np.concatenate(static + objects) if static or objects else np.zeros((0, 4))
    owner = np.concatenate([np.full(sum(len(s) for s in static), -1)] + [np.full(4, i) for i in range(len(corners))])
    return segs, owner


def test_visibility_alone_hidden_and_half(paper_rig):
    alone = box_corners(10.0, 0.0, 0.6, 0.5, 0.0)[None]
    segs, owner = _segments(alone)
    assert visibility(paper_rig, EGO, alone, segs, owner)[0] == pytest.approx(1.0)
    # a long wall between the rig and the object hides it fully
    wall = box_corners(7.0, 0.0, 20.0, 0.3, 0.0)
    segs, owner = _segments(alone, [wall])
    assert visibility(paper_rig, EGO, alone, segs, owner)[0] == 0.0
    # a second object in front occludes only part of the first (a car behind a cyclist)
    both = np.stack([box_corners(12.0, 0.0, 1.8, 4.4, np.pi / 2), box_corners(8.0, 0.0, 0.6, 2.0, np.pi / 2)])
    segs, owner = _segments(both)
    v = visibility(paper_rig, EGO, both, segs, owner)
    assert 0.3 < v[0] < 0.99 and v[1] == pytest.approx(1.0)
    # out of every sensor's range or field of view: nothing can be seen
    far = box_corners(-150.0, 60.0, 0.6, 0.5, 0.0)[None]  # behind the forward LUX
    segs, owner = _segments(far)
    assert visibility(paper_rig, EGO, far, segs, owner)[0] == 0.0
