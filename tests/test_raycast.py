import numpy as np
import pytest

from dogma_bench.sim.raycast import cast_rays, cast_rays_reference


def wall(x0, y0, x1, y1):
    return np.array([[x0, y0, x1, y1]], dtype=float)


def test_exact_range_to_a_wall():
    # a wall along x = 5 from y = -10 to 10; a ray at angle a hits it at 5 / cos(a)
    angles = np.deg2rad(np.linspace(-60, 60, 241))
    r = cast_rays((0.0, 0.0), angles, wall(5, -10, 5, 10), 100.0)
    np.testing.assert_allclose(r, 5.0 / np.cos(angles), rtol=0, atol=1e-12)


def test_nearest_hit_wins_whatever_the_order():
    near = wall(3, -1, 3, 1)
    far = wall(8, -5, 8, 5)
    angles = np.array([0.0, 0.1, 0.5])
    for segs in (np.concatenate([near, far]), np.concatenate([far, near])):
        r = cast_rays((0.0, 0.0), angles, segs, 100.0)
        assert r[0] == pytest.approx(3.0, abs=1e-12)  # the object behind the nearer one is not hit
        assert r[1] == pytest.approx(3.0 / np.cos(0.1), abs=1e-12)
        assert r[2] == pytest.approx(8.0 / np.cos(0.5), abs=1e-12)  # passes beside the near wall


def test_nothing_in_range_returns_the_limit():
    r = cast_rays((0.0, 0.0), np.array([np.pi, np.pi / 2]), wall(5, -1, 5, 1), 50.0)
    assert r.tolist() == [50.0, 50.0]
    r = cast_rays((0.0, 0.0), np.array([0.0]), wall(60, -1, 60, 1), 50.0)
    assert r.tolist() == [50.0]  # a hit beyond the limit does not count


def test_segment_behind_the_origin_and_edge_on():
    assert cast_rays((0, 0), np.array([0.0]), wall(-5, -1, -5, 1), 10.0)[0] == 10.0
    assert cast_rays((0, 0), np.array([0.0]), wall(2, 0, 6, 0), 10.0)[0] == 10.0  # seen edge-on


@pytest.mark.parametrize("seed", range(5))
def test_matches_the_brute_force_reference(seed):
    rng = np.random.default_rng(seed)
    starts = rng.uniform(-30, 30, (300, 2))
    segs = np.concatenate([starts, starts + rng.normal(0, 4, (300, 2))], axis=1)
    origin = tuple(rng.uniform(-2, 2, 2))
    # a full turn of sorted rays that crosses the +-pi cut, and one unsorted bundle
    yaw = rng.uniform(-np.pi, np.pi)
    sorted_angles = yaw + np.linspace(-np.pi, np.pi, 3600, endpoint=False)
    shuffled = rng.uniform(-4 * np.pi, 4 * np.pi, 500)
    for angles in (sorted_angles, shuffled):
        fast = cast_rays(origin, angles, segs, 80.0)
        ref = cast_rays_reference(origin, angles, segs, 80.0)
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-9)


def test_rays_across_the_angle_cut():
    # a wall straddling the -x axis: angles near +pi and -pi both hit it
    angles = np.array([np.pi - 0.01, -np.pi + 0.01, np.pi, -np.pi])
    r = cast_rays((0.0, 0.0), angles, wall(-4, 2, -4, -2), 20.0)
    np.testing.assert_allclose(r, 4.0 / np.cos(0.01 * np.array([1, 1, 0, 0])), atol=1e-12)


def test_owner_exclusion_and_per_ray_limits():
    segs = np.concatenate([wall(3, -1, 3, 1), wall(6, -1, 6, 1)])
    owner = np.array([7, -1])
    angles = np.zeros(3)
    r = cast_rays((0, 0), angles, segs, np.array([100.0, 100.0, 2.0]), owner, np.array([7, -1, -1]))
    assert r.tolist() == [6.0, 3.0, 2.0]
