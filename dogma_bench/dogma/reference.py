"""The same filter step in straightforward NumPy (argsort, ``np.add.at``, ``np.searchsorted``).

It is the baseline the benchmark measures the compiled filter against, and an independent
implementation the tests compare statistics with: same stages and parameters, NumPy's own
random generator (so results agree in distribution, not bit for bit).
"""

from __future__ import annotations

import numpy as np

from dogma_bench.dogma.filter import CHANNELS, check_step_args, compensate_ego_motion, validate_measurement
from dogma_bench.dogma.params import FilterParams
from dogma_bench.grid import GridSpec

__all__ = ["NumpyDogmaFilter"]


class NumpyDogmaFilter:
    """Drop-in for :class:`~dogma_bench.dogma.DogmaFilter`, written with whole-array NumPy."""

    def __init__(self, grid: GridSpec, params: FilterParams | None = None, seed: int = 0):
        self.grid = grid
        self.params = params or FilterParams()
        self.rng = np.random.default_rng(seed)
        n = self.params.particles
        self.x = np.zeros(n, np.float32)
        self.y = np.zeros(n, np.float32)
        self.vx = np.zeros(n, np.float32)
        self.vy = np.zeros(n, np.float32)
        self.particle_weight = 0.0
        self.free = np.zeros(grid.rows * grid.cols)

    def step(self, m_occ, m_free, dt: float, ego_motion=None) -> np.ndarray:
        motion = check_step_args(dt, ego_motion)
        z_occ, z_free = validate_measurement(m_occ, m_free, self.grid)
        if motion is not None:
            self.free = compensate_ego_motion(self.x, self.y, self.vx, self.vy, self.free, self.grid, motion)
        p, g, rng = self.params, self.grid, self.rng
        n_cells = g.rows * g.cols
        # 2: predict
        noise = rng.standard_normal((4, p.particles)).astype(np.float32)
        sd = np.sqrt(dt)
        self.vx += noise[2] * np.float32(p.noise_velocity * sd)
        self.vy += noise[3] * np.float32(p.noise_velocity * sd)
        self.x += self.vx * np.float32(dt) + noise[0] * np.float32(p.noise_position * sd)
        self.y += self.vy * np.float32(dt) + noise[1] * np.float32(p.noise_position * sd)
        # 3: assign and sort by cell
        col = np.floor((self.x + g.width / 2) / g.resolution).astype(np.int64)
        row = np.floor((self.y + g.height / 2) / g.resolution).astype(np.int64)
        inside = (col >= 0) & (col < g.cols) & (row >= 0) & (row < g.rows)
        cell = (row * g.cols + col)[inside]
        order = np.argsort(cell, kind="stable")
        cell = cell[order]
        x, y, vx, vy = (a[inside][order] for a in (self.x, self.y, self.vx, self.vy))
        counts = np.zeros(n_cells)
        np.add.at(counts, cell, 1.0)
        # 4: occupancy update
        mp_o = np.minimum(counts * self.particle_weight * p.p_s, 1.0)
        mp_f = np.minimum(p.free_discount**dt * self.free, 1.0 - mp_o)
        mp_t = 1.0 - mp_o - mp_f
        z_t = 1.0 - z_occ - z_free
        norm = 1.0 - (mp_f * z_occ + mp_o * z_free)
        occ = (mp_o * z_t + mp_t * z_occ + mp_o * z_occ) / norm
        free = (mp_f * z_t + mp_t * z_free + mp_f * z_free) / norm
        # 5: persistent / new-born split
        denom = mp_o + p.p_b * (1.0 - mp_o)
        rho_b = occ * p.p_b * (1.0 - mp_o) / denom
        rho_p = np.maximum(occ - rho_b, 0.0)
        # 7: moments of the persistent particles (equal weights within a cell)
        sums = np.zeros((5, n_cells))
        for k, values in enumerate((vx, vy, vx.astype(np.float64) ** 2, vy.astype(np.float64) ** 2, vx.astype(np.float64) * vy)):
            np.add.at(sums[k], cell, values)
        has = counts > 0
        safe = np.where(has, counts, 1.0)
        mean_x, mean_y = sums[0] / safe, sums[1] / safe
        var_x = np.where(has, np.maximum(sums[2] / safe - mean_x**2, 0.0), p.birth_prior_variance)
        var_y = np.where(has, np.maximum(sums[3] / safe - mean_y**2, 0.0), p.birth_prior_variance)
        cov = np.where(has, sums[4] / safe - mean_x * mean_y, 0.0)
        # 6: births in proportion to rho_b (systematic, equal weights)
        total_b = rho_b.sum()
        nb = p.birth_particles
        birth_cell = np.searchsorted(np.cumsum(rho_b), (np.arange(nb) + 0.5) * total_b / nb, side="right")
        birth_cell = np.minimum(birth_cell, n_cells - 1)
        bx = (birth_cell % g.cols + rng.random(nb)) * g.resolution - g.width / 2
        by = (birth_cell // g.cols + rng.random(nb)) * g.resolution - g.height / 2
        sigma = np.where(rng.random(nb) < p.birth_static_fraction, p.birth_sigma_static, p.birth_sigma_wide)
        bvx = sigma * rng.standard_normal(nb)
        bvy = sigma * rng.standard_normal(nb)
        # 8: systematic resampling from persistent (rho_p / count each) and new-born particles
        weights = np.concatenate([rho_p[cell] / counts[cell], np.full(nb, total_b / nb)])
        total = weights.sum()
        if total > 0:
            targets = (rng.random() + np.arange(p.particles)) * total / p.particles
            pick = np.minimum(np.searchsorted(np.cumsum(weights), targets, side="right"), len(weights) - 1)
            for mine, parts in ((self.x, (x, bx)), (self.y, (y, by)), (self.vx, (vx, bvx)), (self.vy, (vy, bvy))):
                mine[:] = np.concatenate(parts)[pick]
        self.particle_weight = total / p.particles
        self.free = free
        state = np.stack([occ, free, mean_x, mean_y, var_x, var_y, cov]).astype(np.float32)
        return state.reshape(len(CHANNELS), g.rows, g.cols)
