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

from dogma_bench import detmath
from dogma_bench.grid import GridSpec
from dogma_bench.scan import ScanFrame

__all__ = ["SensorModel", "measurement_grid", "measurement_grid_reference", "dempster_combine", "clear_coverage_cache", "MASS_EPS"]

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
    for r in numba.prange(rows):
        for c in range(cols):
            # the beams over the cell (none out of range or in the sensor's own cell)
            b_lo, b_hi, rho = _cell_beam_range(r, c, ox, oy, a0, step, full_circle, half, corner_angle, max_range,
                                               rows, cols, res)
            p_o_max = 0.0
            free_pass = False
            any_beam = False
            for b in range(b_lo, b_hi + 1):
                idx = _beam_index(b, n_beams, full_circle)
                if idx < 0:
                    continue
                any_beam = True
                # the ray's range interval over the cell box (at the centre where the nearest beam misses it)
                t_in, t_out = _cell_ray_interval(r, c, ox, oy, cos_b[idx], sin_b[idx], rho, rows, cols, res)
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
                        p_o = p_occ * detmath.nb_exp(-0.5 * z * z)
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

    The cell/beam coverage (which beams cross which cell, and where) depends only on the sensors'
    poses in the grid and their beam azimuths, so once a frame's geometry has been seen before
    (a parked ego, a rig that does not turn) it is read from a table built the second time it
    occurs (:class:`CoverageTable`, kept for the last few geometries) and only the range-dependent
    evidence is computed; a geometry seen once takes :func:`measurement_grid_reference`. Both give
    the same arrays bit for bit (docs/dogma.md, "Inverse sensor model").
    """
    model = model or SensorModel()
    scans = [scan] if isinstance(scan, ScanFrame) else list(scan)
    ex, ey = (0.0, 0.0) if ego_pose is None else (float(ego_pose[0]), float(ego_pose[1]))
    geometry = []
    for s in scans:
        angles = s.angles()
        geometry.append((float(s.pose[0]) - ex, float(s.pose[1]) - ey, angles.tobytes(), bool(s.sensor.full_circle),
                         float(s.sensor.max_range)))
    key = (grid.rows, grid.cols, float(grid.resolution), tuple(geometry))
    table = _COVERAGE.get(key, scans, grid, (ex, ey))
    if table is None:
        return measurement_grid_reference(scans, grid, model, ego_pose)
    hits = np.concatenate([nearest_returns(s) for s in scans])
    reach = np.concatenate([beam_free_reach(s) for s in scans])
    sigma = np.array([max(float(s.sensor.range_sigma), model.min_sigma) for s in scans])
    occ = np.empty(grid.shape, np.float32)
    free = np.empty(grid.shape, np.float32)
    _apply_coverage(table.starts, table.beam, table.t_in, table.t_out, table.beam_offset, table.range_share,
                    table.max_range, hits, reach, sigma, model.p_occupied, model.p_free_near, grid.rows, grid.cols,
                    occ, free)
    return occ, free


@numba.njit(inline="always")
def _cell_centre(r, c, ox, oy, rows, cols, res):
    """Cell (r, c)'s centre relative to the sensor at (ox, oy), ``(cx, cy)``, and its distance
    ``rho``: one arithmetic for the beam ranges and the free mass, so that the tables reproduce
    ``_sensor_evidence`` exactly."""
    ya = -rows * res / 2.0 + r * res
    xa = -cols * res / 2.0 + c * res
    cx = 0.5 * (xa + (xa + res)) - ox
    cy = 0.5 * (ya + (ya + res)) - oy
    return cx, cy, np.sqrt(cx * cx + cy * cy)


@numba.njit(inline="always")
def _cell_beam_range(r, c, ox, oy, a0, step, full_circle, half, corner_angle, max_range, rows, cols, res):
    """The beam index range ``[b_lo, b_hi]`` over a cell, and its centre distance ``rho``
    (``b_hi < b_lo``: out of range or the sensor's own cell). The arithmetic of
    ``_sensor_evidence``, operation for operation, so that the tables reproduce it exactly."""
    reach = res * 0.7072
    cx, cy, rho = _cell_centre(r, c, ox, oy, rows, cols, res)
    if rho - reach > max_range or rho < reach:
        return 0, -1, rho
    phi_c = detmath.nb_atan2(cy, cx)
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
    if not full_circle:
        rel = phi_c - a0
        if rel < half - np.pi:
            shift = 2 * np.pi
        elif rel >= half + np.pi:
            shift = -2 * np.pi
    f_lo = (phi_c + lo - a0 + shift) / step
    f_hi = (phi_c + hi - a0 + shift) / step
    b_lo = int(np.ceil(f_lo))
    b_hi = int(np.floor(f_hi))
    if b_hi < b_lo:
        b_lo = int(np.floor((phi_c - a0 + shift) / step + 0.5))
        b_hi = b_lo
    return b_lo, b_hi, rho


@numba.njit(inline="always")
def _beam_index(b, n_beams, full_circle):
    """The beam of range index ``b`` (-1: outside a limited field of view)."""
    if full_circle:
        return b % n_beams
    if b < 0 or b >= n_beams:
        return -1
    return b


@numba.njit(inline="always")
def _cell_ray_interval(r, c, ox, oy, dx, dy, rho, rows, cols, res):
    """Range interval ``(t_in, t_out)`` of the ray through cell (r, c), as ``_sensor_evidence``."""
    ya = -rows * res / 2.0 + r * res
    xa = -cols * res / 2.0 + c * res
    t_in, t_out = _slab(-np.inf, np.inf, xa, xa + res, ox, dx)
    t_in, t_out = _slab(t_in, t_out, ya, ya + res, oy, dy)
    if t_out < t_in or t_out <= 0.0:
        t_in = rho
        t_out = rho
    return t_in, t_out


@numba.njit(cache=True, parallel=True)
def _count_pairs(ox, oy, a0, step, full_circle, n_beams, corner_angle, max_range, rows, cols, res, counts):
    half = 0.5 * (n_beams - 1) * step
    for r in numba.prange(rows):
        for c in range(cols):
            b_lo, b_hi, rho = _cell_beam_range(r, c, ox, oy, a0, step, full_circle, half, corner_angle, max_range,
                                               rows, cols, res)
            n = 0
            for b in range(b_lo, b_hi + 1):
                if _beam_index(b, n_beams, full_circle) >= 0:
                    n += 1
            counts[r * cols + c] = n


@numba.njit(cache=True, parallel=True)
def _fill_pairs(ox, oy, a0, step, full_circle, n_beams, corner_angle, cos_b, sin_b, max_range, rows, cols, res,
                starts, beam, t_in, t_out):
    half = 0.5 * (n_beams - 1) * step
    for r in numba.prange(rows):
        for c in range(cols):
            b_lo, b_hi, rho = _cell_beam_range(r, c, ox, oy, a0, step, full_circle, half, corner_angle, max_range,
                                               rows, cols, res)
            j = starts[r * cols + c]
            for b in range(b_lo, b_hi + 1):
                idx = _beam_index(b, n_beams, full_circle)
                if idx < 0:
                    continue
                a, z = _cell_ray_interval(r, c, ox, oy, cos_b[idx], sin_b[idx], rho, rows, cols, res)
                beam[j] = idx
                t_in[j] = a
                t_out[j] = z
                j += 1


@numba.njit(cache=True, parallel=True)
def _range_share(ox, oy, max_range, rows, cols, res, out):
    """``min(ρ / max_range, 1)`` per flattened cell, ``ρ`` the cell centre's distance from the
    sensor at (ox, oy), as ``_sensor_evidence`` computes it for the free mass ``p_F``."""
    for r in numba.prange(rows):
        for c in range(cols):
            rho = _cell_centre(r, c, ox, oy, rows, cols, res)[2]
            out[r * cols + c] = min(rho / max_range, 1.0)


@numba.njit(cache=True, parallel=True)
def _apply_coverage(starts, beam, t_in, t_out, beam_offset, range_share, max_ranges, hits, reach, sigmas, p_occ,
                    p_free_near, rows, cols, out_occ, out_free):
    """Per cell: each sensor's evidence from its (beam, t_in, t_out) pairs, exactly as
    ``_sensor_evidence`` decides it, Dempster's rule over the sensors in order (as
    :func:`dempster_combine`), then the float32 clamp of :func:`_clamp`. ``range_share``: the
    table's ``min(ρ / max_range, 1)`` per sensor and cell."""
    n_sensors = starts.shape[0]
    lo32 = np.float32(MASS_EPS)
    hi32 = np.float32(1.0 - MASS_EPS)
    one32 = np.float32(1.0)
    for r in numba.prange(rows):
        for c in range(cols):
            cell = r * cols + c
            occ = 0.0
            free = 0.0
            for s in range(n_sensors):
                first = starts[s, cell]
                last = starts[s, cell + 1]
                o = 0.0
                f = 0.0
                if last > first:
                    max_range = max_ranges[s]
                    sigma = sigmas[s]
                    cut = 6.0 * sigma * (1.0 + 1e-9)
                    off = beam_offset[s]
                    p_o_max = 0.0
                    free_pass = False
                    for j in range(first, last):
                        idx = off + beam[j]
                        hit = hits[idx]
                        if np.isfinite(hit):
                            a = t_in[j]
                            z = t_out[j]
                            if hit < a:
                                dist = a - hit
                            elif hit > z:
                                dist = hit - z
                                free_pass = True
                            else:
                                dist = 0.0
                            if dist < cut:  # else dist / sigma >= 6 for sure: skip the division
                                zz = dist / sigma
                                if zz < 6.0:
                                    p_o = p_occ * detmath.nb_exp(-0.5 * zz * zz)
                                    if p_o > p_o_max:
                                        p_o_max = p_o
                        elif t_in[j] < min(max_range, reach[idx]):
                            free_pass = True
                    p_f = p_free_near + (1.0 - p_free_near) * range_share[s, cell]
                    if p_o_max > p_f or (not free_pass and p_o_max > 0.5):
                        o = p_o_max
                    elif free_pass:
                        f = 1.0 - p_f
                if s == 0 or (occ == 0.0 and free == 0.0):
                    occ = o  # Dempster's rule with no evidence on one side returns the other side exactly
                    free = f
                elif o != 0.0 or f != 0.0:
                    theta_a = 1.0 - occ - free
                    theta_b = 1.0 - o - f
                    conflict = occ * f + free * o
                    norm = 1.0 - conflict
                    occ = occ * o + occ * theta_b + theta_a * o
                    free = free * f + free * theta_b + theta_a * f
                    if norm != 1.0:  # x / 1 is x exactly: most fusions (free with free) skip two divisions
                        occ /= norm
                        free /= norm
            o32 = min(max(np.float32(occ), lo32), hi32)
            f32 = min(max(np.float32(free), lo32), hi32)
            out_occ[r, c] = min(o32, one32 - f32)
            out_free[r, c] = f32


class CoverageTable:
    """Which beams of which sensor cross which cell, and over which range interval.

    For sensors ``s`` and flattened cells ``c``, the pairs of ``(s, c)`` are
    ``starts[s, c] : starts[s, c + 1]`` of ``beam`` (int32, the sensor's beam index),
    ``t_in``/``t_out`` (float64, metres along the beam). Paper rig on the paper grid: about
    7·10⁶ pairs, 0.15 GB (``nbytes``).
    """

    def __init__(self, scans: Sequence[ScanFrame], grid: GridSpec, ego_xy: tuple[float, float]):
        n_cells = grid.rows * grid.cols
        self.ox = np.array([float(s.pose[0]) - ego_xy[0] for s in scans])
        self.oy = np.array([float(s.pose[1]) - ego_xy[1] for s in scans])
        self.max_range = np.array([float(s.sensor.max_range) for s in scans])
        beams = [s.ranges.shape[-1] for s in scans]
        self.beam_offset = np.concatenate([[0], np.cumsum(beams)[:-1]]).astype(np.int64)
        counts = np.zeros((len(scans), n_cells), np.int64)
        layouts = []
        for i, s in enumerate(scans):
            angles = s.angles()
            a0 = float(angles[0])
            step = float(angles[1] - angles[0]) if len(angles) > 1 else s.sensor.azimuth_step
            cx = np.arange(grid.cols + 1) * grid.resolution - grid.width / 2 - self.ox[i]
            cy = np.arange(grid.rows + 1) * grid.resolution - grid.height / 2 - self.oy[i]
            corner_angle = detmath.arctan2(cy[:, None], cx[None, :])
            sin_b, cos_b = detmath.sincos(angles)
            layouts.append((a0, step, corner_angle, cos_b, sin_b))
            _count_pairs(self.ox[i], self.oy[i], a0, step, bool(s.sensor.full_circle), len(angles), corner_angle,
                         self.max_range[i], grid.rows, grid.cols, grid.resolution, counts[i])
        self.starts = np.zeros((len(scans), n_cells + 1), np.int64 if counts.sum() >= 2**31 else np.int32)
        flat = np.cumsum(counts.ravel())
        self.starts[:, 1:] = flat.reshape(len(scans), n_cells)
        self.starts[1:, 0] = self.starts[:-1, -1]
        total = int(flat[-1]) if flat.size else 0
        self.range_share = np.empty((len(scans), n_cells))
        for i in range(len(scans)):
            _range_share(self.ox[i], self.oy[i], self.max_range[i], grid.rows, grid.cols, grid.resolution,
                         self.range_share[i])
        self.beam = np.empty(total, np.int32)
        self.t_in = np.empty(total)
        self.t_out = np.empty(total)
        for i, s in enumerate(scans):
            a0, step, corner_angle, cos_b, sin_b = layouts[i]
            _fill_pairs(self.ox[i], self.oy[i], a0, step, bool(s.sensor.full_circle), len(cos_b), corner_angle, cos_b,
                        sin_b, self.max_range[i], grid.rows, grid.cols, grid.resolution, self.starts[i], self.beam,
                        self.t_in, self.t_out)

    @property
    def nbytes(self) -> int:
        return self.starts.nbytes + self.beam.nbytes + self.t_in.nbytes + self.t_out.nbytes + self.range_share.nbytes


class _CoverageCache:
    """The coverage tables of the last ``size`` geometries; a table is built the second time its
    geometry occurs (a geometry seen once, e.g. every frame of a turning ego, costs no table)."""

    def __init__(self, size: int = 2, seen: int = 64):
        self.size, self.seen_size = size, seen
        self.tables: dict = {}
        self.seen: dict = {}

    def get(self, key, scans, grid: GridSpec, ego_xy: tuple[float, float]):
        table = self.tables.get(key)
        if table is not None:
            self.tables[key] = self.tables.pop(key)  # most recently used last
            return table
        if key not in self.seen:
            self.seen[key] = True
            while len(self.seen) > self.seen_size:
                self.seen.pop(next(iter(self.seen)))
            return None
        table = CoverageTable(scans, grid, ego_xy)
        self.tables[key] = table
        while len(self.tables) > self.size:
            self.tables.pop(next(iter(self.tables)))
        return table

    def clear(self) -> None:
        self.tables.clear()
        self.seen.clear()


_COVERAGE = _CoverageCache()


def clear_coverage_cache() -> None:
    """Forget every cached coverage table (they hold ~0.15 GB each at the paper scale)."""
    _COVERAGE.clear()


def measurement_grid_reference(
    scan: ScanFrame | Sequence[ScanFrame],
    grid: GridSpec,
    model: SensorModel | None = None,
    ego_pose=None,
) -> tuple[np.ndarray, np.ndarray]:
    """Measurement grid of one frame's scans, computed directly per sensor (the original form).

    Every frame recomputes each cell's beams and their slab intersections, then fuses the
    sensors with NumPy. :func:`measurement_grid` returns the same arrays bit for bit (tested)
    from coverage tables reused across frames; this form is its benchmark baseline and the
    path it takes for a sensor geometry seen only once. Arguments and result as for
    :func:`measurement_grid`.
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
        corner_angle = detmath.arctan2(cy[:, None], cx[None, :])
        sin_b, cos_b = detmath.sincos(angles)
        _sensor_evidence(
            ox, oy, a0, step, bool(sensor.full_circle), nearest_returns(s), beam_free_reach(s), cos_b, sin_b,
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
