import numba
import numpy as np
import pytest

from dogma_bench.dogma import CHANNELS, DogmaFilter, FilterParams, params_for_preset, run_sequence
from dogma_bench.dogma.filter import compensate_ego_motion
from dogma_bench.dogma.quality import static_cells, static_speed_profile, velocity_errors
from dogma_bench.dogma.reference import NumpyDogmaFilter
from dogma_bench.grid import GridSpec
from dogma_bench.sim import load_recipe, simulate
from tests.conftest import DATASETS

GRID = GridSpec(96, 96, 0.2)  # 19.2 m
PARAMS = FilterParams(particles=150_000, birth_particles=15_000)
XS, YS = GRID.cell_centers()


def block_and_wall(t: int, speed: float = 5.0, dt: float = 0.1):
    """A 1.6 m x 1 m block moving east at ``speed`` and a 12 m static wall, all else free."""
    occ = np.zeros(GRID.shape)
    free = np.full(GRID.shape, 0.7)
    block = (np.abs(XS - (-6.0 + speed * dt * t)) < 0.8) & (np.abs(YS - 3.0) < 0.5)
    wall = (np.abs(YS + 5.0) < 0.15) & (np.abs(XS) < 6.0)
    for m in (block, wall):
        occ[m] = 0.9
        free[m] = 0.0
    return occ, free, block, wall


def run_block(filter_cls, steps: int = 15, seed: int = 0):
    f = filter_cls(GRID, PARAMS, seed=seed)
    for t in range(steps):
        occ, free, block, wall = block_and_wall(t)
        state = f.step(occ, free, 0.1)
    return f, state, block, wall


@pytest.fixture(scope="module")
def block_run():
    return run_block(DogmaFilter)


def test_moving_block_converges_to_its_velocity(block_run):
    _, state, block, _ = block_run
    assert state[2][block].mean() == pytest.approx(5.0, abs=0.5)
    assert state[3][block].mean() == pytest.approx(0.0, abs=0.5)


def test_static_wall_stays_still(block_run):
    _, state, _, wall = block_run
    assert np.hypot(state[2][wall], state[3][wall]).mean() < 0.3


def test_state_is_valid(block_run):
    f, state, _, _ = block_run
    assert state.shape == (len(CHANNELS), *GRID.shape) and state.dtype == np.float32
    assert np.isfinite(state).all()
    m_occ, m_free = state[0], state[1]
    assert m_occ.min() >= 0 and m_free.min() >= 0 and (m_occ + m_free <= 1 + 1e-6).all()
    assert (state[4] >= 0).all() and (state[5] >= 0).all()
    # the covariance is that of a valid 2x2 matrix
    assert (state[6] ** 2 <= state[4] * state[5] + 1e-4).all()
    # the particles' total weight is the total occupied mass: births conserve it exactly
    assert f.particle_weight * f.params.particles == pytest.approx(float(m_occ.astype(np.float64).sum()), rel=1e-4)


def test_numpy_reference_agrees(block_run):
    _, state, block, wall = block_run
    _, ref, _, _ = run_block(NumpyDogmaFilter)
    assert ref[2][block].mean() == pytest.approx(state[2][block].mean(), abs=0.35)
    assert abs(float(ref[0].mean() - state[0].mean())) < 0.005
    assert np.abs(ref[0] - state[0]).max() < 0.15  # at the block's edges, where particles are few
    assert np.hypot(ref[2][wall], ref[3][wall]).mean() < 0.3


def test_same_seed_is_bit_identical_whatever_the_threads():
    threads = numba.get_num_threads()
    try:
        outs = []
        for n in (1, threads):
            numba.set_num_threads(n)
            outs.append(run_block(DogmaFilter, steps=6, seed=4)[1])
    finally:
        numba.set_num_threads(threads)
    assert np.array_equal(outs[0], outs[1])
    other = run_block(DogmaFilter, steps=6, seed=5)[1]
    assert not np.array_equal(outs[0], other)


def test_births_reach_cells_without_predicted_particles():
    f = DogmaFilter(GRID, PARAMS, seed=0)
    occ, free, block, wall = block_and_wall(0)
    state = f.step(occ, free, 0.1)  # an empty filter: every particle is new-born
    col = np.floor((f.x + GRID.width / 2) / GRID.resolution).astype(int)
    row = np.floor((f.y + GRID.height / 2) / GRID.resolution).astype(int)
    counts = np.bincount(row * GRID.cols + col, minlength=GRID.rows * GRID.cols).reshape(GRID.shape)
    assert (counts[block | wall] > 0).all()
    assert counts[~(block | wall)].sum() == 0
    assert state[0][block].min() > 0.85


def test_unobserved_cells_decay_toward_unknown_and_free_space_reads_free():
    f = DogmaFilter(GRID, PARAMS, seed=0)
    occ, free, block, wall = block_and_wall(0, speed=0.0)
    state = f.step(occ, free, 0.1)
    open_space = ~block & ~wall & (np.hypot(XS, YS) < 8)
    assert (state[1][open_space] > 0.65).all()  # freshly observed free space reads free
    before = state.copy()
    unknown = np.full(GRID.shape, 1e-5)
    for _ in range(20):
        state = f.step(unknown, unknown, 0.1)
    assert state[1][open_space].mean() == pytest.approx(before[1][open_space].mean() * 0.8**2.0, rel=0.02)
    assert state[0][block].mean() < 0.9 * before[0][block].mean()


def test_ego_motion_compensation_translates_and_rotates():
    x = np.array([1.0], np.float32)
    y = np.array([0.0], np.float32)
    vx = np.array([1.0], np.float32)
    vy = np.array([0.0], np.float32)
    free = np.zeros(GRID.rows * GRID.cols)
    free.reshape(GRID.shape)[GRID.cell_of(2.1, 0.1)] = 0.8
    new_free = compensate_ego_motion(x, y, vx, vy, free, GRID, (0.0, 0.0, np.pi / 2))
    assert (x[0], y[0]) == pytest.approx((0.0, -1.0), abs=1e-6)
    assert (vx[0], vy[0]) == pytest.approx((0.0, -1.0), abs=1e-6)
    assert new_free.reshape(GRID.shape)[GRID.cell_of(0.1, -2.1)] == pytest.approx(0.8)
    compensate_ego_motion(x, y, vx, vy, new_free, GRID, (0.5, -1.0, 0.0))
    assert (x[0], y[0]) == pytest.approx((-0.5, 0.0), abs=1e-6)


def test_static_world_seen_from_a_moving_ego_stays_still():
    f = DogmaFilter(GRID, PARAMS, seed=0)
    speed, dt = 3.0, 0.1
    for t in range(15):
        ego_x = speed * dt * t
        occ = np.zeros(GRID.shape)
        free = np.full(GRID.shape, 0.7)
        pole = (np.abs(XS + ego_x - 4.0) < 0.4) & (np.abs(YS - 2.0) < 0.4)  # fixed in the world
        occ[pole], free[pole] = 0.9, 0.0
        state = f.step(occ, free, dt, ego_motion=None if t == 0 else (speed * dt, 0.0, 0.0))
    assert np.hypot(state[2][pole], state[3][pole]).mean() < 0.5


@pytest.mark.parametrize(
    "make,words",
    [
        (lambda o, f: (o[:10], f), "shape"),
        (lambda o, f: (np.where(XS > 0, np.nan, o), f), "NaN or inf"),
        (lambda o, f: (o, f + 2.0), r"outside \[0, 1\]"),
        (lambda o, f: (o.astype(np.int64), f), "float"),
        (lambda o, f: (np.full_like(o, 0.6), np.full_like(f, 0.6)), r"m_occ \+ m_free > 1"),
    ],
)
def test_bad_measurements_are_refused(make, words):
    f = DogmaFilter(GRID, PARAMS, seed=0)
    occ, free, _, _ = block_and_wall(0)
    with pytest.raises(ValueError, match=words):
        f.step(*make(occ, free), 0.1)
    with pytest.raises(ValueError, match="dt"):
        f.step(occ, free, 0.0)
    with pytest.raises(ValueError, match="ego_motion"):
        f.step(occ, free, 0.1, ego_motion=(1.0, 2.0))


def test_nan_count_is_named():
    f = DogmaFilter(GRID, PARAMS, seed=0)
    occ, free, _, _ = block_and_wall(0)
    occ[:3, :4] = np.inf
    with pytest.raises(ValueError, match="has 12 cells"):
        f.step(occ, free, 0.1)


@pytest.mark.parametrize("field,value", [("particles", 0), ("p_s", 1.5), ("p_b", 0.0), ("free_discount", -1.0),
                                         ("noise_velocity", float("nan")), ("birth_static_fraction", 2.0),
                                         ("birth_particles", 2.5)])
def test_bad_parameters_are_named(field, value):
    with pytest.raises(ValueError, match=f"FilterParams.{field}"):
        FilterParams(**{field: value})


def test_presets():
    assert params_for_preset("paper").particles == 2_000_000
    assert params_for_preset("paper").birth_particles == 200_000
    # every preset takes the float32-polynomial generator: the only one whose bits do not depend
    # on the CPU (libm's logf/cosf behind "box-muller" do, docs/determinism.md)
    assert params_for_preset("paper").normals == "box-muller-simd"
    assert params_for_preset("small").normals == "box-muller-simd"
    assert params_for_preset("small") == FilterParams()
    with pytest.raises(ValueError, match="preset"):
        params_for_preset("huge")


@pytest.fixture(scope="module")
def simulated_dogma():
    seq = simulate(load_recipe(DATASETS / "small.toml"), seed=3, frames=40)
    return seq, run_sequence(seq, progress=False)


def test_run_sequence_on_a_simulated_scene(simulated_dogma):
    seq, out = simulated_dogma
    assert out.shape == (40, 7, 192, 192) and out.dtype == np.float32
    assert np.isfinite(out).all()
    # moving road users' cells carry velocities close to the truth
    errors = velocity_errors(seq, out)
    rmse = float(np.sqrt(np.mean(errors["error"] ** 2)))
    assert len(errors) > 30 and rmse < 2.0, rmse


def test_freshly_seen_static_structure_shows_transient_false_velocities(simulated_dogma):
    seq, out = simulated_dogma
    fast = static_speed_profile(seq, out, threshold=1.0)
    # every structure is new at the first frames: new-born particles from the wide part of the
    # birth prior make it look like it moves; later it settles
    assert fast[1] > 0.05
    assert fast[1] > 10 * np.mean(fast[20:])


def test_uncovered_structure_moves_under_the_papers_single_wide_prior():
    # with Nuss et al.'s single wide birth prior (no static part), static structure that is
    # uncovered in mid-sequence shows false velocities, which the paper's labels see through
    # seed 4: a scene that uncovers enough structure in mid-sequence to count
    seq = simulate(load_recipe(DATASETS / "small.toml"), seed=4, frames=40)
    out = run_sequence(seq, params=params_for_preset("small", birth_static_fraction=0.0), progress=False)
    static = static_cells(seq)
    occupied = out[:, 0] > 0.6
    seen_at = np.where(occupied.any(0), occupied.argmax(0), -1)
    speed = np.hypot(out[:, 2], out[:, 3])
    fresh = static & (seen_at >= 10) & (seen_at < out.shape[0] - 4)
    always = static & (seen_at == 0)
    fresh_peak = np.array([speed[seen_at[r, c] + 1 : seen_at[r, c] + 4, r, c].max() for r, c in zip(*np.nonzero(fresh))])
    settled_peak = speed[30:33, always].max(axis=0)
    assert fresh.sum() > 20
    assert (fresh_peak > 2.0).mean() > 2 * (settled_peak > 2.0).mean(), ((fresh_peak > 2).mean(), (settled_peak > 2).mean())


def test_parallel_counting_sort_equals_the_sequential_one_for_any_chunking():
    from dogma_bench.dogma import kernels

    rng = np.random.default_rng(1)
    n, cells = 50_001, 997
    x, y, vx, vy = (rng.random(n).astype(np.float32) for _ in range(4))
    for cell in (rng.integers(-1, cells, n), np.sort(rng.integers(-1, cells, n))):
        for dtype in (np.int64, np.int32):
            cell = cell.astype(dtype)
            ref = np.empty((n, 4), np.float32)
            ref_offsets = np.zeros(cells + 1, np.int64)
            kept = kernels.counting_sort(cell, x, y, vx, vy, cells, ref, ref_offsets)
            order = np.argsort(np.where(cell < 0, cells, cell), kind="stable")[:kept]  # stable: ties keep their order
            assert np.array_equal(ref[:kept], np.stack([x, y, vx, vy], axis=1)[order])
            assert np.array_equal(np.diff(ref_offsets), np.bincount(cell[cell >= 0], minlength=cells))
            for chunks in (1, 2, 3, 7):
                out = np.zeros((n, 4), np.float32)
                offsets = np.zeros(cells + 1, np.int64)
                got = kernels.counting_sort_parallel(cell, x, y, vx, vy, cells, out, offsets,
                                                     np.empty((chunks, cells), np.int32))
                assert got == kept and np.array_equal(offsets, ref_offsets)
                assert np.array_equal(out[:kept], ref[:kept])


def test_inverse_cdf_normals_are_the_normal_quantile():
    from scipy.special import ndtri

    from dogma_bench.dogma import kernels

    u = ((np.arange(2**16, dtype=np.float64) + 0.5) / 2**16).astype(np.float32)
    u = np.concatenate([u, np.float32([2.0**-25, 1e-6, 0.02425, 0.5, 1 - 2.0**-24])])
    got = kernels.quantile32(u)
    assert np.abs(got - ndtri(u.astype(np.float64))).max() < 1e-6


def test_simd_logarithm_is_exact_to_float32_over_its_whole_lattice():
    from dogma_bench.dogma import kernels

    j = np.arange(1, 2**24, 2, dtype=np.float32)  # every odd j below 2**24: u = j / 2**24
    got = kernels.log_lattice(j).astype(np.float64)
    ref = np.log(j.astype(np.float64) / 2**24)
    assert np.max(np.abs(got - ref) / np.abs(ref)) < 3e-7


def test_simd_sine_and_cosine_are_exact_to_float32_over_their_whole_lattice():
    from dogma_bench.dogma import kernels

    worst = 0.0
    for start in range(0, 2**24, 2**22):  # every k below 2**24: angle 2 pi (k + 0.5) / 2**24
        k = np.arange(start, start + 2**22, dtype=np.float32)
        sine, cosine = kernels.sincos_lattice(k)
        angle = 2 * np.pi * (k.astype(np.float64) + 0.5) / 2**24
        worst = max(worst, np.abs(sine - np.sin(angle)).max(), np.abs(cosine - np.cos(angle)).max())
    assert worst < 2e-7


def test_simd_normals_are_standard_normal_and_independent():
    from scipy import stats

    from dogma_bench.dogma import kernels

    pairs = kernels.normal_pairs_simd(np.uint64(kernels.step_key(3, 7)), 1_000_000).astype(np.float64)
    z = pairs.ravel()
    assert abs(z.mean()) < 0.005 and abs(z.std() - 1.0) < 0.005
    assert abs(stats.skew(z)) < 0.01 and abs(stats.kurtosis(z)) < 0.02
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert abs(np.corrcoef(pairs[:, 0], pairs[:, 1])[0, 1]) < 0.005  # the two of a pair
    assert abs(np.corrcoef(pairs[:-1, 0], pairs[1:, 0])[0, 1]) < 0.005  # neighbouring counters
    assert 4.5 < np.abs(z).max() < 5.8  # the tails are there, and bounded by the lattice (5.77 sigma)


@pytest.mark.parametrize("normals", ["inverse-cdf", "box-muller"])  # the default is "box-muller-simd"
def test_other_normals_track_the_block_and_keep_the_wall_still_and_are_thread_independent(normals):
    params = FilterParams(particles=150_000, birth_particles=15_000, normals=normals)
    threads = numba.get_num_threads()

    def run(n_threads, steps=15):
        numba.set_num_threads(n_threads)
        f = DogmaFilter(GRID, params, seed=0)
        for t in range(steps):
            occ, free, block, wall = block_and_wall(t)
            state = f.step(occ, free, 0.1)
        return state, block, wall

    try:
        state, block, wall = run(1)
        again = run(threads)[0]
    finally:
        numba.set_num_threads(threads)
    assert np.array_equal(state, again)
    assert state[2][block].mean() == pytest.approx(5.0, abs=0.5)
    assert np.hypot(state[2][wall], state[3][wall]).mean() < 0.3
    default = run_block(DogmaFilter)[1]
    assert not np.array_equal(default, state)  # a different generator: different numbers


def test_unknown_normal_generator_is_named():
    with pytest.raises(ValueError, match="FilterParams.normals"):
        FilterParams(normals="ziggurat")


def test_parallel_sort_path_is_bit_identical_to_the_sequential_one(monkeypatch):
    from dogma_bench.dogma import filter as filter_module

    threads = numba.get_num_threads()
    sequential = run_block(DogmaFilter, steps=4, seed=2)[1]
    monkeypatch.setattr(filter_module, "PARALLEL_SORT_PARTICLES", 1)
    try:
        numba.set_num_threads(max(2, threads))
        chunked = run_block(DogmaFilter, steps=4, seed=2)[1]
    finally:
        numba.set_num_threads(threads)
    assert np.array_equal(sequential, chunked)
