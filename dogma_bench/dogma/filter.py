"""The DOGMa particle filter (Nuss et al., IJRR 2018), re-derived from docs/dogma.md.

One ``step`` runs the eight stages in order:

1. ego-motion compensation: particles and the free-mass grid are moved into the new grid
   frame (translation and rotation);
2. prediction: constant velocity plus Gaussian process noise; weights times ``p_S``;
3. assignment: each particle's cell, then a stable counting sort by cell (particles that left
   the grid are dropped);
4. occupancy update: predicted masses from the particles and the discounted free mass, combined
   with the measurement by Dempster's rule;
5. persistent / new-born split (``ρ_p``, ``ρ_b``) and re-weighting of the persistent particles
   so that each cell's weights sum to ``ρ_p``;
6. births in proportion to ``ρ_b``, in every cell that carries birth mass (also where no
   particle was predicted), velocities from the birth prior;
7. per-cell mean velocity, variances and covariance of the persistent particles;
8. systematic resampling to the fixed particle count.

Since every particle has the same weight after resampling, re-weighting is one constant per
cell and the moments are plain means; the births are drawn inside the resampling pass.
"""

from __future__ import annotations

import time

import numba
import numpy as np
from scipy import ndimage

from dogma_bench import detmath
from dogma_bench.conventions import CHANNELS
from dogma_bench.dogma import kernels
from dogma_bench.dogma.params import FilterParams
from dogma_bench.grid import GridSpec

__all__ = ["CHANNELS", "DogmaFilter", "check_step_args", "compensate_ego_motion", "validate_measurement"]

#: from this many particles on, the counting sort runs in parallel chunks (same result either way)
PARALLEL_SORT_PARTICLES = 200_000


def validate_measurement(m_occ, m_free, grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """Check a measurement grid; returns flattened float arrays (views where possible).

    Raises ``ValueError`` naming the problem and how many cells have it.
    """
    flat = []
    for name, m in (("m_occ", m_occ), ("m_free", m_free)):
        m = np.asarray(m)
        if m.shape != grid.shape:
            raise ValueError(f"measurement {name} has shape {m.shape}, expected {grid.shape} (rows, cols) of the filter's grid")
        if m.dtype not in (np.float32, np.float64):
            raise ValueError(f"measurement {name} must be a float32 or float64 array, got dtype {m.dtype}")
        flat.append(np.ascontiguousarray(m).ravel())
    if flat[0].dtype != flat[1].dtype:
        flat[0] = flat[0].astype(np.float64)
        flat[1] = flat[1].astype(np.float64)
    bad_o, bad_f, out_o, out_f, over = kernels.check_masses(flat[0], flat[1])
    for count, what in ((bad_o, "m_occ has {} cells that are NaN or inf"), (bad_f, "m_free has {} cells that are NaN or inf"),
                        (out_o, "m_occ has {} cells outside [0, 1]"), (out_f, "m_free has {} cells outside [0, 1]"),
                        (over, "has {} cells with m_occ + m_free > 1")):
        if count:
            raise ValueError("measurement " + what.format(int(count)))
    return flat[0], flat[1]


def compensate_ego_motion(x, y, vx, vy, free: np.ndarray, grid: GridSpec, ego_motion) -> np.ndarray:
    """Stage 1: move particles (in place) and the free-mass grid into the new grid frame.

    ``ego_motion = (dx, dy, dyaw)``: the new frame's origin in the old frame (metres) and the
    rotation of its axes (radians, counter-clockwise). Positions become
    ``R(-dyaw) (p - d)`` and velocities ``R(-dyaw) v``. The free mass (flattened ``[rows*cols]``)
    is sampled at each new cell centre from the old grid (bilinear; unknown where it falls
    outside). Returns the new free-mass grid.
    """
    dx, dy, dyaw = (float(v) for v in ego_motion)
    if dx == 0.0 and dy == 0.0 and dyaw == 0.0:
        return free
    s, c = detmath.sincos(dyaw)
    px = x.astype(np.float64) - dx
    py = y.astype(np.float64) - dy
    x[:] = c * px + s * py
    y[:] = -s * px + c * py
    ux = vx.astype(np.float64)
    uy = vy.astype(np.float64)
    vx[:] = c * ux + s * uy
    vy[:] = -s * ux + c * uy
    xs, ys = grid.cell_centers()
    old_x = c * xs - s * ys + dx
    old_y = s * xs + c * ys + dy
    col = (old_x + grid.width / 2) / grid.resolution - 0.5
    row = (old_y + grid.height / 2) / grid.resolution - 0.5
    warped = ndimage.map_coordinates(free.reshape(grid.shape), [row, col], order=1, mode="constant", cval=0.0)
    return np.clip(warped, 0.0, 1.0).ravel()


def check_step_args(dt, ego_motion):
    """Validate ``dt`` and ``ego_motion`` of a filter step; returns the motion as an array or None."""
    if not (isinstance(dt, (int, float, np.floating)) and not isinstance(dt, bool) and np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if ego_motion is None:
        return None
    motion = np.asarray(ego_motion, dtype=np.float64)
    if motion.shape != (3,) or not np.isfinite(motion).all():
        raise ValueError(f"ego_motion must be three finite numbers (dx, dy, dyaw), got {ego_motion!r}")
    return motion


class DogmaFilter:
    """A Dynamic Occupancy Grid Map over ``grid``; deterministic given ``seed``.

    Example::

        f = DogmaFilter(GridSpec(192, 192, 0.2), FilterParams(), seed=0)
        state = f.step(m_occ, m_free, dt=0.1)   # float32 [7, rows, cols], CHANNELS order
    """

    def __init__(self, grid: GridSpec, params: FilterParams | None = None, seed: int = 0):
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.grid = grid
        self.params = params or FilterParams()
        self.seed = int(seed)
        self.steps = 0
        n, g = self.params.particles, grid.rows * grid.cols
        self.x = np.zeros(n, np.float32)
        self.y = np.zeros(n, np.float32)
        self.vx = np.zeros(n, np.float32)
        self.vy = np.zeros(n, np.float32)
        self.particle_weight = 0.0  # every particle's weight (equal after resampling)
        self.free = np.zeros(g)  # m(F) of the last step
        # work arrays, reused every step
        self._cell = np.empty(n, np.int32 if g < 2**31 else np.int64)  # each particle's cell (-1: off the grid)
        self._sorted = np.empty((n, 4), np.float32)  # x, y, vx, vy per row, in cell order
        self._offsets = np.zeros(g + 1, np.int64)
        self._occ = np.empty(g)
        self._free_new = np.empty(g)
        self._rho_b = np.empty(g)
        self._rho_p = np.empty(g)
        self._cum_p = np.empty(g)
        self._cum_b = np.empty(g)
        self._hist: np.ndarray | None = None  # counting-sort work space, [chunks, cells]
        #: set to a dict to have ``step`` add each stage's ``[wall, cpu]`` seconds to it (cpu: the
        #: process's CPU time over all threads, which a busy machine inflates far less than wall)
        self.stage_times: dict[str, list[float]] | None = None

    def _lap(self, stage: str, t0: tuple[float, float]) -> tuple[float, float]:
        t1 = (time.perf_counter(), time.process_time())
        if self.stage_times is not None:
            acc = self.stage_times.setdefault(stage, [0.0, 0.0])
            acc[0] += t1[0] - t0[0]
            acc[1] += t1[1] - t0[1]
        return t1

    # --- one step ---------------------------------------------------------------------------

    def step(self, m_occ, m_free, dt: float, ego_motion=None) -> np.ndarray:
        """Advance the filter by ``dt`` seconds with one measurement grid.

        Args:
            m_occ, m_free: measurement masses, float ``[rows, cols]`` in [0, 1], sum <= 1.
            dt: time since the last step, seconds (> 0).
            ego_motion: optional ``(dx, dy, dyaw)``: the new grid frame's origin in the old
                frame (metres) and its rotation (radians). ``None`` for a parked ego.

        Returns:
            float32 ``[7, rows, cols]`` in the order of :data:`CHANNELS`.
        """
        t = (time.perf_counter(), time.process_time())
        motion = check_step_args(dt, ego_motion)
        meas_occ, meas_free = validate_measurement(m_occ, m_free, self.grid)
        t = self._lap("validate", t)
        if motion is not None:
            self.free = compensate_ego_motion(self.x, self.y, self.vx, self.vy, self.free, self.grid, motion)
        t = self._lap("1 ego motion", t)
        p, g = self.params, self.grid
        n_cells = g.rows * g.cols
        key = np.uint64(kernels.step_key(self.seed, self.steps))
        sqrt_dt = np.sqrt(dt)
        normals = kernels.NORMALS.index(p.normals)
        # 2, 3: predict, assign, sort
        args = (self.x, self.y, self.vx, self.vy, key, float(dt), p.noise_position * sqrt_dt, p.noise_velocity * sqrt_dt,
                g.rows, g.cols, g.resolution, self._cell)
        if p.normals == "box-muller-simd":
            kernels.predict_simd(*args)
        else:
            kernels.predict(*args, normals)
        t = self._lap("2 predict", t)
        # both sorts give the same order; the chunked one pays two passes over [chunks, cells]
        # of counts, which pays off from the small preset's 3·10⁵ particles on, not at the tiny
        # preset's 10⁵ in 64² cells (docs/dogma.md, "Speed")
        chunks = max(1, min(numba.get_num_threads(), 8))
        if chunks > 1 and p.particles >= PARALLEL_SORT_PARTICLES:
            if self._hist is None or self._hist.shape[0] != chunks:  # counts, then output positions
                self._hist = np.empty((chunks, n_cells), np.int32 if p.particles < 2**31 else np.int64)
            kernels.counting_sort_parallel(self._cell, self.x, self.y, self.vx, self.vy, n_cells, self._sorted,
                                           self._offsets, self._hist)
        else:
            kernels.counting_sort(self._cell, self.x, self.y, self.vx, self.vy, n_cells, self._sorted, self._offsets)
        t = self._lap("3 sort by cell", t)
        state = np.empty((len(CHANNELS), n_cells), np.float32)
        # 4, 5: occupancy update and the persistent / new-born split
        kernels.update_cells(self._offsets, self.particle_weight * p.p_s, self.free, detmath.power(p.free_discount, dt),
                             meas_occ, meas_free, p.p_b, self._occ, self._free_new, self._rho_b, self._rho_p,
                             state[0], state[1])
        t = self._lap("4-5 update, split", t)
        # 7: moments of the persistent particles, straight into the output
        kernels.cell_moments(self._offsets, self._sorted, p.birth_prior_variance, *state[2:])
        t = self._lap("7 moments", t)
        # 6, 8: births and resampling
        total_p, total_b = kernels.prefix_sums(self._rho_p, self._cum_p, self._rho_b, self._cum_b)
        total = total_p + total_b
        t = self._lap("prefix sums", t)
        if total > 0:
            u0 = kernels._uniform(key, np.uint64(2**62))  # the systematic offset of this step
            kernels.resample(self._offsets, self._cum_p, total_p, self._rho_p, self._cum_b, total_b,
                             p.birth_particles, self._sorted, key, u0, g.rows, g.cols, g.resolution,
                             p.birth_static_fraction, p.birth_sigma_static, p.birth_sigma_wide,
                             self.x, self.y, self.vx, self.vy, normals)
        t = self._lap("6, 8 births, resample", t)
        self.particle_weight = total / p.particles
        self.free, self._free_new = self._free_new, self.free
        self.steps += 1
        return state.reshape(len(CHANNELS), g.rows, g.cols)
