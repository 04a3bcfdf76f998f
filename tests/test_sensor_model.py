import numpy as np
import pytest

from dogma_bench.dogma import SensorModel, dempster_combine, measurement_grid
from dogma_bench.dogma.sensor_model import MASS_EPS
from dogma_bench.grid import GridSpec
from dogma_bench.sim.raycast import cast_rays
from dogma_bench.sim.recipe import SensorRecipe
from dogma_bench.sim.sensors import ScanFrame, Sensor, sensor_from_recipe

GRID = GridSpec(100, 100, 0.2)  # 20 m


def sensor(**kw) -> Sensor:
    defaults = dict(name="s", layers=1, range_sigma=0.03, dropout=0.0, max_range=100.0)
    defaults.update(kw)
    return sensor_from_recipe(SensorRecipe(**defaults))


def scan_of(s: Sensor, ranges, pose=(0.0, 0.0, 0.0)) -> ScanFrame:
    ranges = np.broadcast_to(np.asarray(ranges, dtype=np.float32), (s.layers, s.beams)).copy()
    return ScanFrame(sensor=s, pose=np.asarray(pose, dtype=float), ranges=ranges)


def wall_scan(s: Sensor, x_wall: float, pose=(0.0, 0.0, 0.0)) -> ScanFrame:
    seg = np.array([[x_wall, -50.0, x_wall, 50.0]])
    r = cast_rays(pose[:2], pose[2] + s.beam_angles(), seg, s.max_range)
    r[r >= s.max_range] = np.inf
    return scan_of(s, r, pose)


def test_free_before_the_hit_occupied_at_it_unknown_behind():
    s = sensor()
    occ, free = measurement_grid(wall_scan(s, 5.1), GRID)
    assert occ.dtype == np.float32 and occ.shape == GRID.shape
    xs, ys = GRID.cell_centers()
    row = GRID.cell_of(0.0, 0.3)[0]
    before = (xs[row] > 0.5) & (xs[row] < 4.8)
    assert (free[row, before] > 0.8).all() and (occ[row, before] == np.float32(MASS_EPS)).all()
    wall_col = GRID.cell_of(5.1, 0.0)[1]
    assert occ[row, wall_col] == pytest.approx(0.95)
    behind = xs[row] > 5.6
    assert (occ[row, behind] == np.float32(MASS_EPS)).all() and (free[row, behind] == np.float32(MASS_EPS)).all()
    # free evidence weakens with range: 1 - p_F(rho) = 0.85 (1 - rho / max_range)
    c = GRID.cell_of(3.0, 0.3)[1]
    rho = np.hypot(xs[row, c], ys[row, c])
    assert free[row, c] == pytest.approx(0.85 * (1 - rho / 100.0), abs=1e-5)


def test_no_return_gives_free_evidence_along_the_whole_beam():
    s = sensor()
    occ, free = measurement_grid(scan_of(s, np.inf), GRID)
    xs, ys = GRID.cell_centers()
    away = np.hypot(xs, ys) > 0.3
    assert (free[away] > 0.5).all()
    assert (occ == np.float32(MASS_EPS)).all()


@pytest.mark.parametrize("step_deg", [0.2, 2.0, 8.0])
def test_no_holes_near_or_far(step_deg):
    # a coarse beam pattern still covers every cell: near cells are intersected by the beams
    # through them, cells narrower than the beam spacing take their nearest beam
    s = sensor(azimuth_step_deg=step_deg)
    occ, free = measurement_grid(scan_of(s, np.inf), GridSpec(150, 150, 0.2))
    g = GridSpec(150, 150, 0.2)
    xs, ys = g.cell_centers()
    covered = free > 0.1
    assert covered[np.hypot(xs, ys) > 0.3].all()


def test_every_hit_marks_its_cell():
    # poles at random spots: the cell holding each hit is occupied, however the beams fall
    rng = np.random.default_rng(0)
    s = sensor(azimuth_step_deg=0.2)
    centres = rng.uniform(-9, 9, (40, 2))
    centres = centres[np.hypot(*centres.T) > 2]
    segs = []
    for cx, cy in centres:
        a = np.linspace(0, 2 * np.pi, 9)
        pts = np.stack([cx + 0.05 * np.cos(a), cy + 0.05 * np.sin(a)], axis=-1)
        segs.append(np.concatenate([pts[:-1], pts[1:]], axis=1))
    segs = np.concatenate(segs)
    r = cast_rays((0.0, 0.0), s.beam_angles(), segs, s.max_range)
    r[r >= s.max_range] = np.inf
    occ, _ = measurement_grid(scan_of(s, r), GRID)
    a = s.beam_angles()
    hit = np.isfinite(r)
    hr, hc = GRID.cell_of(r[hit] * np.cos(a[hit]), r[hit] * np.sin(a[hit]))
    assert (occ[hr, hc] > 0.9).all()


def test_field_of_view_limits_the_evidence():
    s = sensor(fov_deg=90.0, azimuth_step_deg=0.5)
    occ, free = measurement_grid(scan_of(s, np.inf), GRID)
    xs, ys = GRID.cell_centers()
    bearing = np.degrees(np.arctan2(ys, xs))
    assert (free[(np.abs(bearing) < 40) & (np.hypot(xs, ys) > 1)] > 0.5).all()
    # (a cell near the sensor that straddles the edge of the view is partly seen)
    assert (free[(np.abs(bearing) > 50) & (np.hypot(xs, ys) > 2)] == np.float32(MASS_EPS)).all()


def test_dempster_rule_by_hand():
    occ, free = dempster_combine(np.array(0.6), np.array(0.2), np.array(0.3), np.array(0.5))
    conflict = 0.6 * 0.5 + 0.2 * 0.3
    assert float(occ) == pytest.approx((0.6 * 0.3 + 0.6 * 0.2 + 0.2 * 0.3) / (1 - conflict))
    assert float(free) == pytest.approx((0.2 * 0.5 + 0.2 * 0.2 + 0.2 * 0.5) / (1 - conflict))
    # vacuous evidence is the identity, and the rule is commutative
    o, f = dempster_combine(np.array(0.6), np.array(0.2), np.array(0.0), np.array(0.0))
    assert (float(o), float(f)) == pytest.approx((0.6, 0.2))
    assert dempster_combine(0.3, 0.5, 0.6, 0.2) == pytest.approx(dempster_combine(0.6, 0.2, 0.3, 0.5))


def test_two_sensors_fuse():
    a, b = sensor(name="a"), sensor(name="b")
    left = wall_scan(a, 5.1, pose=(-2.0, 0.0, 0.0))
    right = wall_scan(b, 5.1, pose=(2.0, 0.0, 0.0))
    occ1, free1 = measurement_grid(left, GRID)
    occ2, free2 = measurement_grid([left, right], GRID)
    row = GRID.cell_of(0.0, 0.3)[0]
    c = GRID.cell_of(3.0, 0.0)[1]
    assert free2[row, c] > free1[row, c]  # two sensors agree on free space: more certain
    assert np.all(occ2 + free2 <= 1.0) and occ2.min() >= MASS_EPS and occ2.max() <= 1 - np.float32(MASS_EPS)


def test_masses_are_clamped_and_consistent(small_sequence):
    g = GridSpec(192, 192, 0.2)
    occ, free = measurement_grid(small_sequence.scan(5), g)
    assert np.isfinite(occ).all() and np.isfinite(free).all()
    assert occ.min() >= MASS_EPS and free.min() >= np.float32(MASS_EPS)
    assert occ.max() <= np.float32(1 - MASS_EPS) and (occ + free <= 1.0).all()
    assert (occ > 0.9).sum() > 300 and (free > 0.5).sum() > 10_000


def test_model_parameters_are_checked():
    with pytest.raises(ValueError, match="p_occupied"):
        SensorModel(p_occupied=1.2)
    with pytest.raises(ValueError, match="p_free_near"):
        SensorModel(p_free_near=-0.1)
