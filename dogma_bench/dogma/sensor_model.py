"""Inverse sensor model: laser scans to a Dempster–Shafer measurement grid ``(m_occ, m_free)``.

Per beam (docs/dogma.md): free evidence before the hit, occupied evidence at the hit
(Gaussian in range with the sensor's range σ), nothing behind it; a beam without a return gives
free evidence along its whole length. The published per-range-bin form is followed: free
evidence weakens with range, ``p_F(ρ) = 0.15 + 0.85·ρ/max_range``; a cell before the hit takes
``(p_O, 0)`` where ``p_O > p_F``, else ``(0, 1 − p_F)``; behind it ``(p_O, 0)`` where
``p_O > 0.5``, else unknown; masses are clamped to ``[1e-5, 1 − 1e-5]``.

Coverage is exact in both directions: every cell is intersected with every beam whose azimuth
falls inside the cell's angular extent (near the sensor a cell spans dozens of beams, far away a
beam crosses many cells), and a far cell narrower than the beam spacing takes its nearest beam,
so there are no holes between beams near or far and no hit is lost between cell centres. For a
beam crossing a cell over the range interval ``[t_in, t_out]``, the occupied evidence uses the
distance from the hit to that interval (zero when the hit lies inside the cell).

Layers of a scanner are reduced per azimuth to the nearest return (a 2D "virtual scan"), and
sensors are fused cell by cell with Dempster's rule.

Recorded scans (docs/recorded.md): a beam without a return is free only as far as the scan's
``free_reach`` says it passed (its ground returns), and azimuths outside a limited field of
view give no evidence at all.

Written with numba because the per-cell beam intersection is a loop with data-dependent bounds
that NumPy can only express by materialising every (cell, beam) pair.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numba
import numpy as np

from dogma_bench.grid import GridSpec
from dogma_bench.scan import ScanFrame

__all__ = ["SensorModel", "measurement_grid", "dempster_combine", "MASS_EPS"]

MASS_EPS = 1e-5


@dataclass(frozen=True)
class SensorModel:
    """Parameters of the inverse sensor model (dimensionless masses unless noted).

    Attributes:
        p_occupied: occupied mass at the hit (0.95, the published form).
        p_free_near: ``p_F`` at zero range (0.15): free mass ``1 − p_F`` is 0.85 near the sensor
            and falls linearly to 0 at the sensor's maximum range.
        min_sigma: floor of the range σ in metres (0.01), so a noiseless sensor stays defined.
    """

    p_occupied: float = 0.95
    p_free_near: float = 0.15
    min_sigma: float = 0.01

    def __post_init__(self) -> None:
        if not 0.5 < self.p_occupied < 1.0:
            raise ValueError(f"SensorModel.p_occupied must lie in (0.5, 1), got {self.p_occupied}")
        if not 0.0 <= self.p_free_near < 1.0:
            raise ValueError(f"SensorModel.p_free_near must lie in [0, 1), got {self.p_free_near}")
        if not self.min_sigma > 0:
            raise ValueError(f"SensorModel.min_sigma must be > 0 m, got {self.min_sigma}")


@numba.njit(cache=True, inline="always")
def _slab(t_in: float, t_out: float, lo: float, hi: float, o: float, d: float) -> tuple[float, float]:
    """Clip the ray's parameter interval ``[t_in, t_out]`` to one axis' slab ``lo <= o + t·d <= hi``
    (empty, ``(1, 0)``, when the ray runs parallel to the slab outside it)."""
    if d != 0.0:
        t1 = (lo - o) / d
        t2 = (hi - o) / d
        return max(t_in, min(t1, t2)), min(t_out, max(t1, t2))
    if not (lo - o <= 0.0 <= hi - o):
        return 1.0, 0.0
    return t_in, t_out


@numba.njit(cache=True, parallel=True)
def _sensor_evidence(ox, oy, a0, step, full_circle, hits, free_reach, cos_b, sin_b, corner_angle, max_range, sigma,
                     p_occ, p_free_near, rows, cols, res, out_occ, out_free):
    n_beams = hits.shape[0]
    half = 0.5 * (n_beams - 1) * step  # a limited field of view: its half-width
    x_left = -cols * res / 2.0
    y_bottom = -rows * res / 2.0
    reach = res * 0.7072
    for r in numba.prange(rows):
        ya = y_bottom + r * res
        yb = ya + res
        for c in range(cols):
            xa = x_left + c * res
            xb = xa + res
            cx = 0.5 * (xa + xb) - ox
            cy = 0.5 * (ya + yb) - oy
            rho = np.sqrt(cx * cx + cy * cy)
            if rho - reach > max_range or rho < reach:
                continue  # out of range, or the cell holds the sensor itself: no information
            phi_c = np.arctan2(cy, cx)
            lo = 0.0
            hi = 0.0
            for k in range(4):
                d = corner_angle[r + (k % 2), c + (k // 2)] - phi_c
                if d > np.pi:
                    d -= 2 * np.pi
                elif d < -np.pi:
                    d += 2 * np.pi
                lo = min(lo, d)
                hi = max(hi, d)
            shift = 0.0
            if not full_circle:  # bearing from the first beam, taken the short way round the field of view's centre
                rel = phi_c - a0
                if rel < half - np.pi:
                    shift = 2 * np.pi
                elif rel >= half + np.pi:
                    shift = -2 * np.pi
            f_lo = (phi_c + lo - a0 + shift) / step
            f_hi = (phi_c + hi - a0 + shift) / step
            b_lo = int(np.ceil(f_lo))
            b_hi = int(np.floor(f_hi))
            if b_hi < b_lo:  # narrower than the beam spacing: the nearest beam
                b_lo = int(np.floor((phi_c - a0 + shift) / step + 0.5))
                b_hi = b_lo
            p_o_max = 0.0
            free_pass = False
            any_beam = False
            for b in range(b_lo, b_hi + 1):
                if full_circle:
                    idx = b % n_beams
                else:
                    if b < 0 or b >= n_beams:
                        continue
                    idx = b
                any_beam = True
                dx = cos_b[idx]
                dy = sin_b[idx]
                # slab intersection of the ray with the cell box
                t_in, t_out = _slab(-np.inf, np.inf, xa, xb, ox, dx)
                t_in, t_out = _slab(t_in, t_out, ya, yb, oy, dy)
                if t_out < t_in or t_out <= 0.0:
                    t_in = rho  # the nearest beam misses the cell: judge it at the centre
                    t_out = rho
                hit = hits[idx]
                if np.isfinite(hit):
                    if hit < t_in:
                        dist = t_in - hit
                    elif hit > t_out:
                        dist = hit - t_out
                        free_pass = True
                    else:
                        dist = 0.0
                    z = dist / sigma
                    if z < 6.0:
                        p_o = p_occ * np.exp(-0.5 * z * z)
                        if p_o > p_o_max:
                            p_o_max = p_o
                elif t_in < min(max_range, free_reach[idx]):
                    free_pass = True  # no return: free as far as the beam is known to have passed
            if not any_beam:
                continue
            p_f = p_free_near + (1.0 - p_free_near) * min(rho / max_range, 1.0)
            if p_o_max > p_f or (not free_pass and p_o_max > 0.5):
                out_occ[r, c] = p_o_max
                out_free[r, c] = 0.0
            elif free_pass:
                out_occ[r, c] = 0.0
                out_free[r, c] = 1.0 - p_f


def dempster_combine(occ_a, free_a, occ_b, free_b):
    """Dempster's rule for two mass pairs over {occupied, free} (arrays, any shape).

    ``K = o_a f_b + f_a o_b``; ``o = (o_a o_b + o_a θ_b + θ_a o_b) / (1 − K)`` and likewise
    for ``f``, with ``θ = 1 − o − f`` the unknown mass.
    """
    theta_a = 1.0 - occ_a - free_a
    theta_b = 1.0 - occ_b - free_b
    conflict = occ_a * free_b + free_a * occ_b
    norm = 1.0 - conflict
    occ = (occ_a * occ_b + occ_a * theta_b + theta_a * occ_b) / norm
    free = (free_a * free_b + free_a * theta_b + theta_a * free_b) / norm
    return occ, free


def _clamp(occ: np.ndarray, free: np.ndarray) -> None:
    """Clamp float32 masses to [1e-5, 1 - 1e-5] (in float32), keeping ``occ + free <= 1``."""
    lo, hi = np.float32(MASS_EPS), np.float32(1.0 - MASS_EPS)
    np.clip(occ, lo, hi, out=occ)
    np.clip(free, lo, hi, out=free)
    np.minimum(occ, np.float32(1.0) - free, out=occ)


def nearest_returns(scan: ScanFrame) -> np.ndarray:
    """Per azimuth, the nearest return over the scanner's layers (float64 ``[beams]``, inf = none)."""
    return np.min(scan.ranges, axis=0).astype(np.float64)


def beam_free_reach(scan: ScanFrame) -> np.ndarray:
    """Per azimuth, how far a beam without a return counts as free (float64 ``[beams]``, metres).

    ``inf`` for a plain :class:`ScanFrame` (the simulator's: no return means nothing there); a
    recorded scan's ``free_reach`` otherwise (``dogma_bench.recorded.scan.RecordedScan``: its
    farthest ground return, 0 where it has none). Read by attribute so that this layer needs
    nothing from the importers above it.
    """
    beams = scan.ranges.shape[-1]
    free_reach = getattr(scan, "free_reach", None)
    if free_reach is None:
        return np.full(beams, np.inf)
    reach = np.asarray(free_reach, dtype=np.float64)
    if reach.shape != (beams,):
        raise ValueError(f"ScanFrame.free_reach must be [beams] = [{beams}], got {reach.shape}")
    return reach


def measurement_grid(
    scan: ScanFrame | Sequence[ScanFrame],
    grid: GridSpec,
    model: SensorModel | None = None,
    ego_pose=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Measurement grid of one frame's scans.

    Args:
        scan: one sensor's :class:`ScanFrame`, or a list of them (all sensors of a frame).
        grid: the grid; it is centred on ``ego_pose`` with axes east and north.
        model: inverse sensor model parameters (defaults: the published form).
        ego_pose: world pose ``(x, y, yaw)`` of the ego the grid is centred on (default origin).

    Returns:
        ``(m_occ, m_free)``: float32 ``[rows, cols]`` masses in ``[1e-5, 1 − 1e-5]`` with
        ``m_occ + m_free <= 1``; unknown cells carry ``(1e-5, 1e-5)``.
    """
    model = model or SensorModel()
    scans = [scan] if isinstance(scan, ScanFrame) else list(scan)
    ex, ey = (0.0, 0.0) if ego_pose is None else (float(ego_pose[0]), float(ego_pose[1]))
    occ = np.zeros(grid.shape)
    free = np.zeros(grid.shape)
    for s in scans:
        sensor = s.sensor
        o = np.zeros(grid.shape)
        f = np.zeros(grid.shape)
        angles = s.angles()
        a0 = float(angles[0])
        step = float(angles[1] - angles[0]) if len(angles) > 1 else sensor.azimuth_step
        ox, oy = float(s.pose[0]) - ex, float(s.pose[1]) - ey
        # bearing of every cell corner of the lattice, [rows + 1, cols + 1]
        cx = np.arange(grid.cols + 1) * grid.resolution - grid.width / 2 - ox
        cy = np.arange(grid.rows + 1) * grid.resolution - grid.height / 2 - oy
        corner_angle = np.arctan2(cy[:, None], cx[None, :])
        _sensor_evidence(
            ox, oy, a0, step, bool(sensor.full_circle), nearest_returns(s), beam_free_reach(s), np.cos(angles), np.sin(angles),
            corner_angle, float(sensor.max_range), max(float(sensor.range_sigma), model.min_sigma),
            model.p_occupied, model.p_free_near, grid.rows, grid.cols, grid.resolution, o, f,
        )
        if s is scans[0]:
            occ, free = o, f
        else:  # the raw masses never conflict completely (at most 0.95 against 0.85)
            occ, free = dempster_combine(occ, free, o, f)
    occ, free = occ.astype(np.float32), free.astype(np.float32)
    _clamp(occ, free)
    return occ, free
