"""No return is not free space: a limited field of view, and free evidence bounded by ground returns."""

import numpy as np
import pytest

from dogma_bench.dogma.sensor_model import MASS_EPS, measurement_grid
from dogma_bench.grid import GridSpec
from dogma_bench.recorded.scan import ScanConfig, points_to_scan

GRID = GridSpec(100, 100, 0.3)  # 30 m square, the sensor in the middle
H = 1.73
UNKNOWN = np.float32(MASS_EPS)  # an unknown cell carries (1e-5, 1e-5) in float32


def ring(radius: float, n: int, z: float) -> np.ndarray:
    a = np.linspace(-np.pi, np.pi, n, endpoint=False)
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.full(n, z)], axis=1)


def ground_disc(r_max: float, n: int, rng) -> np.ndarray:
    r = np.sqrt(rng.uniform(2.6**2, r_max**2, n))
    a = rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a), np.full(n, -H) + rng.normal(0, 0.02, n)], axis=1)


def bearings_and_ranges():
    x, y = GRID.cell_centers()
    return np.degrees(np.arctan2(y, x)), np.hypot(x, y)


def test_limited_fov_has_no_evidence_outside_it():
    rng = np.random.default_rng(0)
    points = np.concatenate([ring(12.0, 7200, 0.0), ground_disc(12.0, 40000, rng)])  # a wall all round, ground inside
    scan = points_to_scan(points, ScanConfig(sensor_height=H, fov_deg=90.0), np.zeros(3))
    occ, free = measurement_grid(scan, GRID)
    bearing, rng_m = bearings_and_ranges()
    outside = (np.abs(bearing) > 45.0 + 3.0) & (rng_m > 4.0)  # nearer cells span more than 3° and straddle the edge
    assert outside.sum() > 5000
    assert (free[outside] <= UNKNOWN).all() and (occ[outside] <= UNKNOWN).all()  # unknown: no beam went there
    inside = (np.abs(bearing) < 40.0) & (rng_m > 3.0) & (rng_m < 11.0)
    assert (free[inside] > 0.3).mean() > 0.95  # free between the car and the wall
    wall = (np.abs(bearing) < 40.0) & (np.abs(rng_m - 12.0) < 0.15)
    assert (occ[wall] > 0.5).mean() > 0.9
    # the same scan all round sees the wall behind too
    occ360, free360 = measurement_grid(points_to_scan(points, ScanConfig(sensor_height=H), np.zeros(3)), GRID)
    assert (free360[outside & (rng_m > 3.0) & (rng_m < 11.0)] > 0.3).mean() > 0.95


def test_limited_fov_turns_with_the_sensor():
    """The view is centred on the sensor's heading wherever it points (here across the ±180° seam)."""
    rng = np.random.default_rng(1)
    points = np.concatenate([ring(12.0, 7200, 0.0), ground_disc(12.0, 40000, rng)])
    scan = points_to_scan(points, ScanConfig(sensor_height=H, fov_deg=60.0), np.array([0.0, 0.0, np.pi]))
    occ, free = measurement_grid(scan, GRID)
    bearing, rng_m = bearings_and_ranges()
    behind = (np.abs(bearing) > 180.0 - 25.0) & (rng_m > 3.0) & (rng_m < 11.0)  # west: the sensor's forward
    ahead = (np.abs(bearing) < 140.0) & (rng_m > 4.0)
    assert (free[behind] > 0.3).mean() > 0.95
    assert (free[ahead] <= UNKNOWN).all()


def test_an_absorbing_object_is_not_free_beyond_the_ground_returns():
    """A dark car 8 m ahead returns nothing; the ground in front of it does, up to 7.5 m."""
    rng = np.random.default_rng(2)
    ground = ground_disc(20.0, 80000, rng)
    a = np.degrees(np.arctan2(ground[:, 1], ground[:, 0]))
    shadow = (np.abs(a) < 10.0) & (np.hypot(ground[:, 0], ground[:, 1]) > 7.5)  # the car and what it hides
    points = ground[~shadow]
    scan = points_to_scan(points, ScanConfig(sensor_height=H), np.zeros(3))
    assert np.isinf(scan.ranges).all()  # nothing in the height band anywhere
    occ, free = measurement_grid(scan, GRID)
    bearing, rng_m = bearings_and_ranges()
    cone = np.abs(bearing) < 8.0
    beyond = cone & (rng_m > 7.5 + 2 * GRID.resolution)
    assert beyond.sum() > 100
    assert (free[beyond] <= UNKNOWN).all()  # not free: the beams there are not known to have passed
    before = cone & (rng_m > 3.0) & (rng_m < 7.0)
    assert (free[before] > 0.3).all()  # the ground up to the car was seen: free
    elsewhere = (np.abs(bearing) > 15.0) & (rng_m > 3.0) & (rng_m < 14.0)
    assert (free[elsewhere] > 0.2).all()
    # the old rule (no return = free to the maximum range) would call the car's cells free
    from dogma_bench.scan import ScanFrame

    old = ScanFrame(sensor=scan.sensor, pose=scan.pose, ranges=scan.ranges)
    assert (measurement_grid(old, GRID)[1][beyond] > 0.3).all()


def test_ground_returns_are_not_obstacles_and_the_band_is_above_the_ground():
    rng = np.random.default_rng(3)
    cfg = ScanConfig(sensor_height=H)
    pts = np.concatenate([ground_disc(15.0, 20000, rng), np.array([[6.0, 0.0, -H + 0.3], [7.0, 0.0, -H + 1.0]])])
    scan = points_to_scan(pts, cfg, np.zeros(3))
    b = int(np.argmin(np.abs(scan.sensor.beam_angles())))
    assert scan.ranges[0, b] == pytest.approx(7.0, abs=1e-5)  # a kerb-high point (0.3 m) is ground, 1.0 m is an obstacle
    assert scan.free_reach[b] == 0.0  # a bin with a return is judged by the return
    assert np.median(scan.free_reach[np.isinf(scan.ranges[0])]) > 13.0
    with pytest.raises(ValueError, match="--fov"):
        ScanConfig(fov_deg=0.0)
