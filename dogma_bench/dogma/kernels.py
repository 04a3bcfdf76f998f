"""Compiled passes of the DOGMa particle filter (numba).

Written by hand because the filter is a handful of passes over millions of particles whose
loops have data-dependent bounds (per-cell particle ranges, searches in cumulative masses);
NumPy would materialise every intermediate and run several times slower (the benchmark runs
the NumPy form beside this one).

Determinism whatever the thread count: random numbers are a counter-based hash of (seed,
step, particle index, stream), not a per-thread generator, and every reduction runs in a
fixed order (per cell over its contiguous, sorted particles).

State layout: particles are structure-of-arrays float32 ``x, y`` (grid frame, metres) and
``vx, vy`` (m/s); after resampling every particle carries the same weight, held as a scalar.
"""

from __future__ import annotations

import numba
import numpy as np

from dogma_bench import detmath
from dogma_bench.dogma.params import NORMALS  # the generators' codes are their index here

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53

# random streams (the hash's counter is index * _STREAMS + stream)
_STREAMS = np.uint64(8)
STREAM_PREDICT = 0  # 4 normals: position x, y; velocity x, y
STREAM_BIRTH = 4  # uniform x, y in the cell; mixture choice; 2 normals for the velocity


@numba.njit(inline="always")
def _mix(z):
    """The splitmix64 finaliser: a bijective 64-bit hash."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@numba.njit(inline="always")
def _uniform(key, counter):
    """Uniform in (0, 1) from the splitmix64 sequence ``key`` at position ``counter``."""
    z = _mix(key + (counter + np.uint64(1)) * _GOLDEN)
    # through int64 (exact below 2**53): x86 has no unsigned 64-bit to float conversion
    return (np.float64(np.int64(z >> _S11)) + 0.5) * _INV53


_S40 = np.uint64(40)
_F32 = np.float32
_INV24 = _F32(1.0 / 16777216.0)  # 2**-24
_TWO_PI32 = _F32(2.0 * np.pi)


@numba.njit(inline="always")
def _uniform32(key, counter):
    """float32 uniform in (0, 1): the top 24 bits of the hash (all a float32 holds)."""
    z = _mix(key + (counter + np.uint64(1)) * _GOLDEN)
    return (_F32(np.int64(z >> _S40)) + _F32(0.5)) * _INV24


@numba.njit(inline="always")
def _normal_pair(key, counter):
    """Two independent standard normals (Box–Muller, float32) from two hashed uniforms.

    float32 transcendentals are half the cost of float64 ones, and the prediction draws four
    normals per particle per step; the smallest uniform, 2**-25, still reaches 5.8 sigma.
    """
    u1 = _uniform32(key, counter)
    u2 = _uniform32(key, counter + np.uint64(1))
    radius = np.sqrt(_F32(-2.0) * np.log(u1))
    angle = _TWO_PI32 * u2
    return radius * np.cos(angle), radius * np.sin(angle)


# Acklam's rational approximation of the standard normal quantile (relative error < 1.2e-9), in
# float64 (scalar float64 multiply-adds cost what float32 ones do, and float32 loses 3e-4 to
# cancellation near the central region's edge): a normal from one uniform with ~12 multiply-adds
# and one division for 95 % of draws, a log and a square root in the 2.4 % tails on either side.
_A = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02,
      -3.066479806614716e+01, 2.506628277459239e+00)
_B = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01,
      -1.328068155288572e+01)
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00,
      4.374664141464968e+00, 2.938163982698783e+00)
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)
_P_LOW = 0.02425


@numba.njit(inline="always")
def _quantile32(u32):
    """Standard normal quantile of ``u`` in (0, 1) as float32 (Acklam's approximation)."""
    u = np.float64(u32)
    if u < _P_LOW or u > 1.0 - _P_LOW:
        tail = u if u < _P_LOW else 1.0 - u
        q = np.sqrt(-2.0 * detmath.nb_log(tail))
        x = (((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5]) / \
            ((((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0)
        return _F32(x if u < _P_LOW else -x)
    q = u - 0.5
    r = q * q
    return _F32((((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A[4]) * r + _A[5]) * q /
                (((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B[4]) * r + 1.0))


# "box-muller-simd": Box–Muller again, but both uniforms from one hash and the logarithm, sine and
# cosine as branch-free float32 polynomials, so that LLVM vectorises the prediction loop (numba has
# no vector math library here: without SVML, np.log / np.cos in a loop are scalar libm calls). The
# uniforms are lattice points: u1 = j / 2**24 for odd j < 2**24 (23 random bits; the smallest,
# 2**-24, reaches 5.77 sigma) and the angle 2 pi (k + 0.5) / 2**24 (24 bits). Accuracy, checked
# exhaustively over both lattices (tests): log within 2.1e-7 relative, sine and cosine within
# 1e-7 absolute, i.e. a float32 rounding or two.
_LN2_32 = _F32(0.6931471805599453)  # ln 2 (a literal: NumPy's log is CPU-dependent)
_SQRT2_32 = _F32(np.sqrt(2.0))
_QUARTER = _F32(2**22)  # a quarter turn in angle-lattice steps
_HALF_STEP_ANGLE = _F32(np.pi / 2**23)  # radians per half lattice step
_S41 = np.uint64(41)
_S16 = np.uint64(16)
_LOW24 = np.uint64(0xFFFFFF)


@numba.njit(inline="always", error_model="numpy")
def _log_lattice(j):
    """``ln(j / 2**24)`` for a float32 holding an integer ``1 <= j < 2**24`` (so exactly).

    ``j = m 2**e`` with ``m`` in ``[1/√2, √2)`` by exact power-of-two scalings (a branch-free
    binary search over the exponent), then ``ln m = 2 atanh(s)``, ``s = (m − 1) / (m + 1)``,
    ``|s| <= 0.172``, by its series to ``s⁹`` (truncation < 1e-9 relative)."""
    m = j
    e = _F32(0.0)
    big = m >= _F32(65536.0)
    m = m * _F32(1.0 / 65536.0) if big else m
    e = e + _F32(16.0) if big else e
    big = m >= _F32(256.0)
    m = m * _F32(1.0 / 256.0) if big else m
    e = e + _F32(8.0) if big else e
    big = m >= _F32(16.0)
    m = m * _F32(1.0 / 16.0) if big else m
    e = e + _F32(4.0) if big else e
    big = m >= _F32(4.0)
    m = m * _F32(0.25) if big else m
    e = e + _F32(2.0) if big else e
    big = m >= _F32(2.0)
    m = m * _F32(0.5) if big else m
    e = e + _F32(1.0) if big else e
    big = m > _SQRT2_32
    m = m * _F32(0.5) if big else m
    e = e + _F32(1.0) if big else e
    s = (m - _F32(1.0)) / (m + _F32(1.0))
    s2 = s * s
    series = s * (_F32(2.0) + s2 * (_F32(2.0 / 3.0) + s2 * (_F32(2.0 / 5.0) + s2 * (_F32(2.0 / 7.0) + s2 * _F32(2.0 / 9.0)))))
    return (e - _F32(24.0)) * _LN2_32 + series


@numba.njit(inline="always", error_model="numpy")
def _sincos_lattice(k):
    """``sin`` and ``cos`` of ``2π (k + 0.5) / 2**24`` for a float32 holding an integer
    ``0 <= k < 2**24``: reduced exactly to the nearest quarter turn, then Taylor polynomials on
    ``[−π/4, π/4]`` (to θ⁹ and θ⁸: truncation < 3e-8), then the quarter's swap and signs.
    Written with one-level selects only: a chained conditional expression stops LLVM's
    vectoriser."""
    q = np.floor(k * _F32(1.0 / 2**22) + _F32(0.5))  # the nearest quarter turn, 0..4
    d = k - q * _QUARTER  # exact: an integer in [-2**21, 2**21)
    th = (d + _F32(0.5)) * _HALF_STEP_ANGLE
    t2 = th * th
    s = th * (_F32(1.0) + t2 * (_F32(-1.0 / 6) + t2 * (_F32(1.0 / 120) + t2 * (_F32(-1.0 / 5040) + t2 * _F32(1.0 / 362880)))))
    c = _F32(1.0) + t2 * (_F32(-0.5) + t2 * (_F32(1.0 / 24) + t2 * (_F32(-1.0 / 720) + t2 * _F32(1.0 / 40320))))
    quarter = q - _F32(4.0) * np.floor(q * _F32(0.25))  # 0..3
    swap = (quarter == _F32(1.0)) | (quarter == _F32(3.0))
    sine = c if swap else s
    cosine = s if swap else c
    sine = -sine if quarter >= _F32(2.0) else sine
    cosine = -cosine if (quarter == _F32(1.0)) | (quarter == _F32(2.0)) else cosine
    return sine, cosine


@numba.njit(inline="always", error_model="numpy")
def _normal_pair_simd(key, counter):
    """Two independent standard normals (Box–Muller, float32) from the one hash at ``counter``."""
    z = _mix(key + (counter + np.uint64(1)) * _GOLDEN)
    j = _F32(np.int32(z >> _S41)) * _F32(2.0) + _F32(1.0)  # odd, below 2**24
    k = _F32(np.int32((z >> _S16) & _LOW24))
    radius = np.sqrt(_F32(-2.0) * _log_lattice(j))
    sine, cosine = _sincos_lattice(k)
    return radius * cosine, radius * sine


@numba.njit(inline="always")
def _normals(method, key, counter):
    """Two standard normals from the hash counters ``counter`` and ``counter + 1``: Box–Muller
    (``method`` 0), the inverse CDF of each uniform (1) or the vectorisable Box–Muller of
    ``counter`` alone (2)."""
    if method == 0:
        return _normal_pair(key, counter)
    if method == 2:
        return _normal_pair_simd(key, counter)
    return _quantile32(_uniform32(key, counter)), _quantile32(_uniform32(key, counter + np.uint64(1)))


@numba.njit(cache=True, error_model="numpy")
def log_lattice(j):
    """:func:`_log_lattice` over a float32 array (for tests)."""
    out = np.empty_like(j)
    for i in range(j.shape[0]):
        out[i] = _log_lattice(j[i])
    return out


@numba.njit(cache=True, error_model="numpy")
def sincos_lattice(k):
    """:func:`_sincos_lattice` over a float32 array (for tests): ``(sin, cos)``."""
    sine = np.empty_like(k)
    cosine = np.empty_like(k)
    for i in range(k.shape[0]):
        sine[i], cosine[i] = _sincos_lattice(k[i])
    return sine, cosine


@numba.njit(cache=True, error_model="numpy")
def normal_pairs_simd(key, n):
    """``n`` pairs of :func:`_normal_pair_simd` at counters ``0 .. n - 1``, float32 ``[n, 2]`` (for tests)."""
    out = np.empty((n, 2), np.float32)
    for i in range(n):
        out[i, 0], out[i, 1] = _normal_pair_simd(key, np.uint64(i))
    return out


@numba.njit(cache=True)
def quantile32(u):
    """Vectorised :func:`_quantile32` over a float32 array (for tests)."""
    out = np.empty_like(u)
    for i in range(u.shape[0]):
        out[i] = _quantile32(u[i])
    return out


@numba.njit(cache=True)
def step_key(seed, step):
    """The hash key of one filter step."""
    return _mix(np.uint64(seed) * _GOLDEN + _mix(np.uint64(step) + _GOLDEN))


@numba.njit(cache=True, parallel=True)
def check_masses(occ, free):
    """One pass over a measurement grid: counts of (non-finite occ, non-finite free, occ outside
    [0, 1], free outside [0, 1], cells with occ + free > 1)."""
    bad_o = 0
    bad_f = 0
    out_o = 0
    out_f = 0
    over = 0
    for i in numba.prange(occ.shape[0]):
        o = occ[i]
        f = free[i]
        fin_o = np.isfinite(o)
        fin_f = np.isfinite(f)
        bad_o += 0 if fin_o else 1
        bad_f += 0 if fin_f else 1
        out_o += 1 if fin_o and (o < 0.0 or o > 1.0) else 0
        out_f += 1 if fin_f and (f < 0.0 or f > 1.0) else 0
        over += 1 if fin_o and fin_f and o + f > 1.0 + 1e-6 else 0
    return bad_o, bad_f, out_o, out_f, over


@numba.njit(inline="always")
def _move(x, y, vx, vy, i, n1, n2, n3, n4, dt, sigma_pos, sigma_vel):
    """Particle ``i`` one step on: constant velocity plus the process noise of the standard normals
    ``n1, n2`` (position) and ``n3, n4`` (velocity), in place; returns its new position."""
    nvx = vx[i] + sigma_vel * n3
    nvy = vy[i] + sigma_vel * n4
    nx = x[i] + nvx * dt + sigma_pos * n1
    ny = y[i] + nvy * dt + sigma_pos * n2
    x[i] = nx
    y[i] = ny
    vx[i] = nvx
    vy[i] = nvy
    return nx, ny


@numba.njit(cache=True, parallel=True)
def predict(x, y, vx, vy, key, dt, sigma_pos, sigma_vel, rows, cols, res, cell, normals=0):
    """Constant velocity plus Gaussian process noise, and each particle's cell (-1: left the grid).

    ``normals``: the normal generator's index in :data:`NORMALS`."""
    n = x.shape[0]
    half_w = cols * res / 2.0
    half_h = rows * res / 2.0
    for i in numba.prange(n):
        base = np.uint64(i) * _STREAMS + np.uint64(STREAM_PREDICT)
        n1, n2 = _normals(normals, key, base)
        n3, n4 = _normals(normals, key, base + np.uint64(2))
        nx, ny = _move(x, y, vx, vy, i, n1, n2, n3, n4, dt, sigma_pos, sigma_vel)
        c = int(np.floor((nx + half_w) / res))
        r = int(np.floor((ny + half_h) / res))
        if 0 <= c < cols and 0 <= r < rows:
            cell[i] = r * cols + c
        else:
            cell[i] = -1


@numba.njit(cache=True, parallel=True, error_model="numpy")
def predict_simd(x, y, vx, vy, key, dt, sigma_pos, sigma_vel, rows, cols, res, cell):
    """:func:`predict` with the ``"box-muller-simd"`` normals, written so that LLVM vectorises the
    loop: no calls, no exceptions (``error_model="numpy"``), one-level selects, and the cell
    computed in float64 (the same value as :func:`predict`'s) and converted once. (Counting the
    cells in this pass, for the sort, costs the vectorisation: measured 4x slower.)"""
    n = x.shape[0]
    half_w = cols * res / 2.0
    half_h = rows * res / 2.0
    for i in numba.prange(n):
        base = np.uint64(i) * _STREAMS + np.uint64(STREAM_PREDICT)
        n1, n2 = _normal_pair_simd(key, base)
        n3, n4 = _normal_pair_simd(key, base + np.uint64(2))
        nx, ny = _move(x, y, vx, vy, i, n1, n2, n3, n4, dt, sigma_pos, sigma_vel)
        c = np.floor((nx + half_w) / res)
        r = np.floor((ny + half_h) / res)
        inside = (c >= 0.0) & (c < cols) & (r >= 0.0) & (r < rows)
        cell[i] = np.int32(r * cols + c) if inside else np.int32(-1)


@numba.njit(cache=True)
def counting_sort(cell, x, y, vx, vy, n_cells, out, offsets):
    """Stable counting sort of the particles by cell into ``out`` (float32 ``[n, 4]``: x, y, vx,
    vy per row, so that each particle is one 16-byte write and one read later); particles off the
    grid are dropped. ``offsets`` (``[n_cells + 1]``) receives each cell's range. Returns the count
    kept."""
    offsets[:] = 0
    for i in range(cell.shape[0]):
        c = cell[i]
        if c >= 0:
            offsets[c + 1] += 1
    for c in range(n_cells):
        offsets[c + 1] += offsets[c]
    fill = offsets[:-1].copy()
    for i in range(cell.shape[0]):
        c = cell[i]
        if c >= 0:
            j = fill[c]
            fill[c] = j + 1
            out[j, 0] = x[i]
            out[j, 1] = y[i]
            out[j, 2] = vx[i]
            out[j, 3] = vy[i]
    return offsets[n_cells]


@numba.njit(cache=True, parallel=True)
def counting_sort_parallel(cell, x, y, vx, vy, n_cells, out, offsets, hist):
    """The stable counting sort of :func:`counting_sort`, in ``hist.shape[0]`` contiguous chunks of
    particles at once (``hist``: integer ``[chunks, n_cells]`` work space, wide enough for a particle
    index). A stable sort's output is
    unique, so it equals the sequential one whatever the number of chunks or threads."""
    chunks = hist.shape[0]
    n = cell.shape[0]
    size = (n + chunks - 1) // chunks
    for k in numba.prange(chunks):
        h = hist[k]
        h[:] = 0
        for i in range(k * size, min(n, (k + 1) * size)):
            c = cell[i]
            if c >= 0:
                h[c] += 1
    for c in numba.prange(n_cells):  # each cell's count
        acc = 0
        for k in range(chunks):
            acc += hist[k, c]
        offsets[c + 1] = acc
    offsets[0] = 0
    for c in range(n_cells):
        offsets[c + 1] += offsets[c]
    for c in numba.prange(n_cells):  # each chunk's first place in the output, so that the scatter reads one array
        acc = offsets[c]
        for k in range(chunks):
            v = hist[k, c]
            hist[k, c] = acc
            acc += v
    for k in numba.prange(chunks):
        h = hist[k]
        for i in range(k * size, min(n, (k + 1) * size)):
            c = cell[i]
            if c >= 0:
                j = h[c]
                h[c] = j + 1
                out[j, 0] = x[i]
                out[j, 1] = y[i]
                out[j, 2] = vx[i]
                out[j, 3] = vy[i]
    return offsets[n_cells]


@numba.njit(cache=True, parallel=True)
def update_cells(offsets, particle_weight, free_prev, free_discount, meas_occ, meas_free, p_birth,
                 occ_out, free_out, rho_b, rho_p, state_occ, state_free):
    """Steps 4 and the persistent/new-born split, per cell (flattened arrays).

    Predicted ``m_p(O) = min(count * weight, 1)``, ``m_p(F) = min(discount * m(F), 1 − m_p(O))``,
    Dempster's combination with the measurement, then ``ρ_b`` and ``ρ_p = m(O) − ρ_b``.
    """
    n = occ_out.shape[0]
    for c in numba.prange(n):
        mp_o = min((offsets[c + 1] - offsets[c]) * particle_weight, 1.0)
        mp_f = min(free_discount * free_prev[c], 1.0 - mp_o)
        mp_t = 1.0 - mp_o - mp_f
        mz_o = meas_occ[c]
        mz_f = meas_free[c]
        mz_t = 1.0 - mz_o - mz_f
        conflict = mp_f * mz_o + mp_o * mz_f
        norm = 1.0 - conflict
        m_o = (mp_o * mz_t + mp_t * mz_o + mp_o * mz_o) / norm
        m_f = (mp_f * mz_t + mp_t * mz_f + mp_f * mz_f) / norm
        occ_out[c] = m_o
        free_out[c] = m_f
        state_occ[c] = m_o
        state_free[c] = m_f
        denom = mp_o + p_birth * (1.0 - mp_o)
        born = m_o * p_birth * (1.0 - mp_o) / denom if denom > 0.0 else m_o
        rho_b[c] = born
        rho_p[c] = max(m_o - born, 0.0)


@numba.njit(cache=True, parallel=True)
def cell_moments(offsets, particles, prior_var, v_east, v_north, var_east, var_north, cov_en):
    """Step 7: per-cell mean velocity, variances and covariance of the persistent particles.

    Within a cell every persistent particle has the same weight, so these are plain means,
    computed in two passes over the cell's contiguous particles (``particles``: the sorted
    ``[n, 4]`` rows of :func:`counting_sort`). Cells without persistent
    particles report zero velocity and the birth prior's variance.
    """
    n = v_east.shape[0]
    for c in numba.prange(n):
        a = offsets[c]
        b = offsets[c + 1]
        k = b - a
        if k == 0:
            v_east[c] = 0.0
            v_north[c] = 0.0
            var_east[c] = prior_var
            var_north[c] = prior_var
            cov_en[c] = 0.0
            continue
        mx = 0.0
        my = 0.0
        for j in range(a, b):
            mx += particles[j, 2]
            my += particles[j, 3]
        mx /= k
        my /= k
        sxx = 0.0
        syy = 0.0
        sxy = 0.0
        for j in range(a, b):
            dx = particles[j, 2] - mx
            dy = particles[j, 3] - my
            sxx += dx * dx
            syy += dy * dy
            sxy += dx * dy
        v_east[c] = mx
        v_north[c] = my
        var_east[c] = sxx / k
        var_north[c] = syy / k
        cov_en[c] = sxy / k


@numba.njit(cache=True)
def prefix_sums(a, out_a, b, out_b):
    """Inclusive prefix sums (float64, in a fixed order) of two arrays of one length, in one pass;
    returns their totals."""
    total_a = 0.0
    total_b = 0.0
    for i in range(a.shape[0]):
        total_a += a[i]
        out_a[i] = total_a
        total_b += b[i]
        out_b[i] = total_b
    return total_a, total_b


@numba.njit(inline="always")
def _search(cum, target):
    """First index whose inclusive cumulative value exceeds ``target``."""
    lo = 0
    hi = cum.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) >> 1
        if cum[mid] > target:
            hi = mid
        else:
            lo = mid + 1
    return lo


@numba.njit(cache=True)
def _first_at_least(u0, step, bound, n):
    """The first ``k`` in ``[0, n]`` with ``(u0 + k) * step >= bound`` (the targets grow with ``k``)."""
    lo = 0
    hi = n
    while lo < hi:
        mid = (lo + hi) >> 1
        if (u0 + mid) * step >= bound:
            hi = mid
        else:
            lo = mid + 1
    return lo


@numba.njit(cache=True, parallel=True)
def resample(offsets, cum_persistent, total_persistent, rho_p, cum_birth, total_birth, n_birth,
             particles, key, u0, rows, cols, res, birth_static_fraction, sigma_static, sigma_wide,
             ox, oy, ovx, ovy, normals=0):
    """Steps 6 and 8: systematic resampling of ``n_out`` particles from the persistent particles
    (``particles``: the sorted ``[n, 4]`` rows of :func:`counting_sort`, weight ``ρ_p(c) / count(c)``
    each) and ``n_birth`` new-born ones (weight ``Σρ_b / n_birth`` each, spread over cells in
    proportion to ``ρ_b`` by the same systematic rule, so that the birth mass is conserved however
    many cells carry it).

    A new-born particle is made on demand from its index: uniform in its cell, velocity from the
    birth prior (a mixture: a narrow "static" part and a wide part). Output is in cell order: the
    persistent draws first (targets below ``total_persistent``), then the new-born ones; each part
    is its own parallel loop, so that the costlier births are shared by all threads.
    """
    n_out = ox.shape[0]
    total = total_persistent + total_birth
    step = total / n_out
    n_cells = offsets.shape[0] - 1
    # without birth mass every draw is a persistent one (a target rounded up to total_persistent
    # included), so the births' division by their share never sees a zero
    k_birth = _first_at_least(u0, step, total_persistent, n_out) if total_birth > 0.0 else n_out
    # the targets grow with k, so each chunk searches once and then walks forward (a merge); a
    # draw's cell does not depend on where its chunk starts, so neither does the result
    chunk = 4096
    for first in numba.prange((k_birth + chunk - 1) // chunk):
        k0 = first * chunk
        k1 = min(k0 + chunk, k_birth)
        c = _search(cum_persistent, (u0 + k0) * step)
        for k in range(k0, k1):
            t = (u0 + k) * step
            while c < n_cells - 1 and cum_persistent[c] <= t:
                c += 1
            count = offsets[c + 1] - offsets[c]
            start = cum_persistent[c] - rho_p[c]
            j = int((t - start) / rho_p[c] * count) if rho_p[c] > 0.0 else 0
            j = min(max(j, 0), count - 1) + offsets[c]
            ox[k] = particles[j, 0]
            oy[k] = particles[j, 1]
            ovx[k] = particles[j, 2]
            ovy[k] = particles[j, 3]
    if n_out > k_birth:
        _births(cum_birth, total_persistent, total_birth, n_birth, key, u0, step, k_birth, rows, cols, res,
                birth_static_fraction, sigma_static, sigma_wide, ox, oy, ovx, ovy, normals)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _births(cum_birth, total_persistent, total_birth, n_birth, key, u0, step, k_birth, rows, cols, res,
            birth_static_fraction, sigma_static, sigma_wide, ox, oy, ovx, ovy, normals):
    """The new-born part of :func:`resample`: outputs ``k_birth ..`` (targets at or above
    ``total_persistent``). Per chunk, a first pass finds each output's birth index and cell (a
    walk), a second makes the particles from them: a loop without searches, which LLVM
    vectorises with the ``"box-muller-simd"`` normals."""
    n_out = ox.shape[0]
    n_cells = cum_birth.shape[0]
    half_w = cols * res / 2.0
    half_h = rows * res / 2.0
    birth_step = total_birth / n_birth
    chunk = 4096
    for first in numba.prange((n_out - k_birth + chunk - 1) // chunk):
        k0 = k_birth + first * chunk
        k1 = min(k0 + chunk, n_out)
        index = np.empty(k1 - k0, np.int64)
        row = np.empty(k1 - k0, np.int64)
        column = np.empty(k1 - k0, np.int64)
        cb = -1
        r = 0
        col = 0
        for k in range(k0, k1):
            t = (u0 + k) * step
            b = min(int((t - total_persistent) / birth_step), n_birth - 1)
            # the cell of birth particle b: systematic over cumulative ρ_b, half a share in
            target = (b + 0.5) * birth_step
            if cb < 0:
                cb = _search(cum_birth, target)
                r = cb // cols
                col = cb - r * cols
            while cb < n_cells - 1 and cum_birth[cb] <= target:
                cb += 1  # its row and column follow without a division
                col += 1
                if col == cols:
                    col = 0
                    r += 1
            index[k - k0] = b
            row[k - k0] = r
            column[k - k0] = col
        # the hashed numbers in loops of their own, which LLVM vectorises (the Box–Muller and
        # inverse-CDF normals call libm and stay scalar); then the particles from them
        m = k1 - k0
        ux = np.empty(m)
        uy = np.empty(m)
        choice = np.empty(m)
        _birth_uniforms(key, index, ux, uy, choice)
        first_normal = np.empty(m, np.float32)
        second_normal = np.empty(m, np.float32)
        if normals == 2:
            _birth_normals_simd(key, index, first_normal, second_normal)
        else:
            for i in range(m):
                first_normal[i], second_normal[i] = _normals(normals, key, _birth_counter(index[i]) + np.uint64(3))
        for i in range(m):
            sigma = sigma_static if choice[i] < birth_static_fraction else sigma_wide
            ox[k0 + i] = (column[i] + ux[i]) * res - half_w
            oy[k0 + i] = (row[i] + uy[i]) * res - half_h
            ovx[k0 + i] = sigma * first_normal[i]
            ovy[k0 + i] = sigma * second_normal[i]


@numba.njit(inline="always")
def _birth_counter(b):
    """The hash counter of birth particle ``b``'s stream: 0-2 its uniforms, 3 its normal pair."""
    return np.uint64(b) * _STREAMS + np.uint64(STREAM_BIRTH)


@numba.njit(cache=True, error_model="numpy")
def _birth_uniforms(key, index, ux, uy, choice):
    """The three uniforms of each birth particle ``index``: its place in the cell and its mixture choice."""
    for i in range(index.shape[0]):
        base = _birth_counter(index[i])
        ux[i] = _uniform(key, base)
        uy[i] = _uniform(key, base + np.uint64(1))
        choice[i] = _uniform(key, base + np.uint64(2))


@numba.njit(cache=True, error_model="numpy")
def _birth_normals_simd(key, index, first, second):
    """The ``"box-muller-simd"`` velocity normals of the birth particles ``index``."""
    for i in range(index.shape[0]):
        first[i], second[i] = _normal_pair_simd(key, _birth_counter(index[i]) + np.uint64(3))
