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

import numpy as np
from scipy import ndimage

from dogma_bench.conventions import CHANNELS
from dogma_bench.dogma import kernels
from dogma_bench.dogma.params import FilterParams
from dogma_bench.grid import GridSpec

__all__ = ["CHANNELS", "DogmaFilter", "check_step_args", "compensate_ego_motion", "validate_measurement"]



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
    c, s = np.cos(dyaw), np.sin(dyaw)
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
        self._cell = np.empty(n, np.int64)
        self._sorted = [np.empty(n, np.float32) for _ in range(4)]
        self._offsets = np.zeros(g + 1, np.int64)
        self._occ = np.empty(g)
        self._free_new = np.empty(g)
        self._rho_b = np.empty(g)
        self._rho_p = np.empty(g)
        self._cum_p = np.empty(g)
        self._cum_b = np.empty(g)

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
        motion = check_step_args(dt, ego_motion)
        meas_occ, meas_free = validate_measurement(m_occ, m_free, self.grid)
        if motion is not None:
            self.free = compensate_ego_motion(self.x, self.y, self.vx, self.vy, self.free, self.grid, motion)
        p, g = self.params, self.grid
        n_cells = g.rows * g.cols
        key = np.uint64(kernels.step_key(self.seed, self.steps))
        sqrt_dt = np.sqrt(dt)
        # 2, 3: predict, assign, sort
        kernels.predict(self.x, self.y, self.vx, self.vy, key, float(dt), p.noise_position * sqrt_dt,
                        p.noise_velocity * sqrt_dt, g.rows, g.cols, g.resolution, self._cell)
        sx, sy, svx, svy = self._sorted
        kernels.counting_sort(self._cell, self.x, self.y, self.vx, self.vy, n_cells, sx, sy, svx, svy, self._offsets)
        state = np.empty((len(CHANNELS), n_cells), np.float32)
        # 4, 5: occupancy update and the persistent / new-born split
        kernels.update_cells(self._offsets, self.particle_weight * p.p_s, self.free, p.free_discount**dt,
                             meas_occ, meas_free, p.p_b, self._occ, self._free_new, self._rho_b, self._rho_p,
                             state[0], state[1])
        # 7: moments of the persistent particles, straight into the output
        kernels.cell_moments(self._offsets, svx, svy, p.birth_prior_variance, *state[2:])
        # 6, 8: births and resampling
        total_p = kernels.prefix_sum(self._rho_p, self._cum_p)
        total_b = kernels.prefix_sum(self._rho_b, self._cum_b)
        total = total_p + total_b
        if total > 0:
            u0 = kernels._uniform(key, np.uint64(2**62))  # the systematic offset of this step
            kernels.resample(self._offsets, self._cum_p, total_p, self._rho_p, self._cum_b, total_b,
                             p.birth_particles, sx, sy, svx, svy, key, u0, g.rows, g.cols, g.resolution,
                             p.birth_static_fraction, p.birth_sigma_static, p.birth_sigma_wide,
                             self.x, self.y, self.vx, self.vy)
        self.particle_weight = total / p.particles
        self.free, self._free_new = self._free_new, self.free
        self.steps += 1
        return state.reshape(len(CHANNELS), g.rows, g.cols)
