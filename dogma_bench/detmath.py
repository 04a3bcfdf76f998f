"""Deterministic float64 ``sin``, ``cos``, ``sincos``, ``tan``, ``exp``, ``log``, ``arctan2``, ``arctan``.

Written by hand because the library versions give different last bits on different CPUs: NumPy
picks its float64 ``exp``/``log``/``arctan2``/... loops at run time by the CPU's vector
extensions (AVX2, AVX-512 and the baseline disagree), and glibc's ``libm`` (behind ``math.*``,
NumPy's scalar fallbacks and numba's ``np.exp``/``np.arctan2``) picks FMA variants of
``sin``/``cos``/``exp``/``log``/``atan2`` at load time. Here every result is built only from
operations IEEE 754 rounds exactly (``+ − × ÷``, ``sqrt``, ``rint``/``floor``, ``frexp``/
``ldexp``, comparisons), so one input gives one output on every CPU (docs/determinism.md).

Method: argument reduction, then a Taylor series on the reduced interval, long enough that the
truncation stays far below an ulp; the constants are derived here at import with ``decimal``
(50 digits). Accuracy against glibc (tests/test_detmath.py): ``sin``, ``cos``, ``exp``, ``log``,
``arctan2`` within 2 ulp, ``tan`` within 3 ulp. ``sin``/``cos``/``tan`` take ``|x| <= 2**20``
rad (about 10⁶) and return NaN beyond, where the reduction's multiples of π/2 would no longer be
exact (a simulator's angles stay within a few turns).

Two forms with the same arithmetic, operation for operation, which agree bit for bit (tested):
the numba scalar form (``nb_sincos``, ``nb_exp``, ... for ``@numba.njit`` kernels; numba contracts
no multiply-add into an FMA without ``fastmath``, so these are exact IEEE sequences) and a NumPy
form on whole arrays (``sincos_np``, ...: the reference). The public functions (``sin(x)``, ...:
arrays or scalars in, float64 out, shapes as NumPy's ufuncs) run compiled loops over the numba
form, several times faster than the NumPy form.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction

import numba
import numpy as np

__all__ = ["sin", "cos", "sincos", "tan", "exp", "log", "power", "arctan2", "arctan",
           "nb_sin", "nb_cos", "nb_sincos", "nb_exp", "nb_log", "nb_atan2", "nb_sum",
           "sincos_np", "exp_np", "log_np", "arctan2_np"]


# --- constants (derived once, exactly rounded) ------------------------------------------------

def _decimal_atan(x: Decimal) -> Decimal:
    """``atan(x)`` to the context's precision: three argument halvings, then the Taylor series."""
    for _ in range(3):
        x = x / (1 + (1 + x * x).sqrt())
    total, term, k, x2 = Decimal(0), x, 0, x * x
    while term != 0 and abs(term) > Decimal(10) ** -60:
        total += term / (2 * k + 1)
        term = -term * x2
        k += 1
    return 8 * total


def _to_bits(value: Decimal, bits: int) -> float:
    """``value`` rounded to a float of ``bits`` significant bits (a prefix of its binary expansion)."""
    frac = Fraction(value)
    e = math.floor(math.log2(abs(frac)))
    scaled = frac * Fraction(2) ** (bits - 1 - e)
    return math.ldexp(round(scaled), e - bits + 1)


def _hi_lo(value: Decimal) -> tuple[float, float]:
    """``value`` as the nearest double plus the nearest double to the rest."""
    hi = float(Fraction(value))
    return hi, float(Fraction(value) - Fraction(hi))


with localcontext() as _ctx:
    _ctx.prec = 50
    _PI = 4 * _decimal_atan(Decimal(1))
    _LN2 = Decimal(2).ln()
    # π/2 in three pieces of 33, 33 and 53 bits: k · piece is exact for |k| < 2**20
    PIO2_1 = _to_bits(_PI / 2, 33)
    PIO2_2 = _to_bits(_PI / 2 - Decimal(PIO2_1), 33)
    PIO2_3 = float(Fraction(_PI / 2 - Decimal(PIO2_1) - Decimal(PIO2_2)))
    TWO_OVER_PI = float(Fraction(2 / _PI))
    PI_HI, PI_LO = _hi_lo(_PI)
    PIO2_HI, PIO2_LO = _hi_lo(_PI / 2)
    PIO4 = float(Fraction(_PI / 4))
    PI3O4 = float(Fraction(3 * _PI / 4))
    # ln 2 in a 42-bit head (k · head exact for |k| < 2**11) and a tail
    LN2_HI = _to_bits(_LN2, 42)
    LN2_LO = float(Fraction(_LN2 - Decimal(LN2_HI)))
    INV_LN2 = float(Fraction(1 / _LN2))
    # atan(i / 8), i = 0 .. 8, as head and tail: the reference points of the arctangent
    _ATAN_PARTS = [_hi_lo(_decimal_atan(Decimal(i) / 8)) if i else (0.0, 0.0) for i in range(9)]
# 2**j for j in [-538, 512], exact: the two scalings of exp's result (a look-up, not a libm call)
POW2_MIN = -538
POW2 = np.ldexp(1.0, np.arange(POW2_MIN, 513))
TRIG_LIMIT = 2.0**20  # rad: |k| < 2**20 for the exact products k * PIO2_1, k * PIO2_2
ATAN_HI = np.array([h for h, _ in _ATAN_PARTS])
ATAN_LO = np.array([t for _, t in _ATAN_PARTS])
SQRT_HALF = float(Fraction(Decimal("0.5").sqrt()))

# series coefficients, highest order first (Horner); the first omitted term is below 1e-19
# relative on the reduced interval
SIN_C = tuple(float(Fraction((-1) ** n, math.factorial(2 * n + 1))) for n in range(8, 0, -1))  # x³ .. x¹⁷
COS_C = tuple(float(Fraction((-1) ** n, math.factorial(2 * n))) for n in range(9, 1, -1))  # x⁴ .. x¹⁸
EXP_C = tuple(float(Fraction(1, math.factorial(n))) for n in range(13, 0, -1))  # |r| <= ln2 / 2: r .. r¹³
LOG_C = tuple(float(Fraction(2, 2 * n + 1)) for n in range(11, 0, -1))  # |s| <= 0.172: s³ .. s²³
ATAN_C = tuple(float(Fraction((-1) ** n, 2 * n + 1)) for n in range(7, 0, -1))  # |u| <= 1/16: u³ .. u¹⁵


# --- the shared arithmetic: NumPy runs these on arrays, numba compiles the same source --------
# (each is self-contained, the Horner loops written out, so that both forms run one sequence of
# operations)

def _reduce_pio2(x):
    """``x = k π/2 + r``: the multiple ``k`` (float) and ``r`` in about ``[-π/4, π/4]``."""
    k = np.rint(x * TWO_OVER_PI)
    return k, ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3


def _sin_kernel(r):
    """``sin r`` for ``|r| <= π/4``."""
    z = r * r
    p = SIN_C[0]
    for j in range(1, len(SIN_C)):
        p = p * z + SIN_C[j]
    return r + r * z * p


def _cos_kernel(r):
    """``cos r`` for ``|r| <= π/4``."""
    z = r * r
    p = COS_C[0]
    for j in range(1, len(COS_C)):
        p = p * z + COS_C[j]
    return 1.0 - 0.5 * z + z * z * p


def _quadrant(k):
    """``k mod 4`` as a float in {0, 1, 2, 3} (NaN for a non-finite ``k``)."""
    return k - 4.0 * np.floor(k * 0.25)


def _exp_reduced(x):
    """``x = k ln2 + r``, ``|r| <= ln2 / 2``: ``k`` (float) and ``exp(r)``."""
    k = np.rint(x * INV_LN2)
    r = (x - k * LN2_HI) - k * LN2_LO
    p = EXP_C[0]
    for j in range(1, len(EXP_C)):
        p = p * r + EXP_C[j]
    return k, 1.0 + r * p


def _log_parts(m, e):
    """``log(m 2**e)`` for ``m`` in ``[√½, √2)``: ``log m = 2 atanh(s)``, ``s = f / (2 + f)``,
    ``f = m − 1`` (exact), summed as ``f − (f²/2 − s (f²/2 + R))`` so that the small terms
    carry the rounding."""
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    p = LOG_C[0]
    for j in range(1, len(LOG_C)):
        p = p * z + LOG_C[j]
    r = z * p
    hfsq = 0.5 * f * f
    return e * LN2_HI - ((hfsq - (s * (hfsq + r) + e * LN2_LO)) - f)


def _atan_unit(t, i, hi, lo):
    """``atan t`` for ``t`` in ``[0, 1]`` as ``atan c + atan u``, ``c = i / 8`` with ``i = rint(8 t)``,
    ``u = (t − c) / (1 + t c)`` (``t − c`` is exact, ``|u| <= 1/16``); ``hi + lo = atan c``."""
    c = i * 0.125
    u = (t - c) / (1.0 + t * c)
    z = u * u
    p = ATAN_C[0]
    for j in range(1, len(ATAN_C)):
        p = p * z + ATAN_C[j]
    return hi + (lo + (u + u * z * p))


# --- NumPy form (the reference) ---------------------------------------------------------------

def _out(a: np.ndarray):
    return a[()] if a.ndim == 0 else a


def sincos_np(x) -> tuple:
    """:func:`sincos` in NumPy operations on whole arrays: the reference the compiled form is checked
    against, operation for operation."""
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        k, r = _reduce_pio2(np.where(np.abs(x) > TRIG_LIMIT, np.nan, x))
        s, c = _sin_kernel(r), _cos_kernel(r)
        q = _quadrant(k)
    swap = (q == 1.0) | (q == 3.0)
    sn = np.where(swap, c, s)
    cs = np.where(swap, s, c)
    sn = np.where((q == 2.0) | (q == 3.0), -sn, sn)
    cs = np.where((q == 1.0) | (q == 2.0), -cs, cs)
    sn = np.where(x == 0.0, x, sn)  # sin(-0) is -0
    return _out(sn), _out(cs)


def exp_np(x):
    """:func:`exp` in NumPy operations (the reference)."""
    x = np.asarray(x, dtype=np.float64)
    xc = np.clip(np.where(np.isnan(x), 0.0, x), -746.0, 710.0)
    k, p = _exp_reduced(xc)
    k1 = np.floor(k * 0.5)
    # two exact scalings: p 2**k1 stays normal, so the only rounding (into subnormals) is the last
    with np.errstate(over="ignore"):
        y = p * POW2[k1.astype(np.int64) - POW2_MIN] * POW2[(k - k1).astype(np.int64) - POW2_MIN]
    return _out(np.where(np.isnan(x), x, y))


def log_np(x):
    """:func:`log` in NumPy operations (the reference)."""
    x = np.asarray(x, dtype=np.float64)
    ok = np.isfinite(x) & (x > 0.0)
    m, e = np.frexp(np.where(ok, x, 1.0))
    small = m < SQRT_HALF
    m = np.where(small, m * 2.0, m)
    y = _log_parts(m, e.astype(np.float64) - small)
    y = np.where(ok, y, np.where(x == 0.0, -np.inf, np.where(x > 0.0, x, np.nan)))
    return _out(np.where(np.isnan(x), x, y))


def arctan2_np(y, x):
    """:func:`arctan2` in NumPy operations (the reference)."""
    y, x = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    ax, ay = np.abs(x), np.abs(y)
    nan = np.isnan(x) | np.isnan(y)
    swap = ay > ax
    num = np.where(swap, ax, ay)
    den = np.where(swap, ay, ax)
    both_inf = np.isinf(ax) & np.isinf(ay)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = num / den
    t = np.where(nan | both_inf | (den == 0.0), 0.0, t)
    i = np.rint(t * 8.0)
    j = i.astype(np.int64)
    a = _atan_unit(t, i, ATAN_HI[j], ATAN_LO[j])
    neg = np.signbit(x)
    # the octant: atan t, π/2 ∓ atan t or π − atan t, the constant's tail added first
    a = np.where(swap, np.where(neg, PIO2_HI + (a + PIO2_LO), PIO2_HI - (a - PIO2_LO)),
                 np.where(neg, PI_HI - (a - PI_LO), a))
    a = np.where(both_inf, np.where(neg, PI3O4, PIO4), a)
    a = np.copysign(a, y)
    with np.errstate(invalid="ignore"):
        return _out(np.where(nan, x + y, a))


# --- numba scalar form -------------------------------------------------------------------------

_nb = numba.njit(inline="always", error_model="numpy")
# the public scalar functions are also called from Python (one value at a time): cached, so that a
# fresh worker process loads them instead of compiling them
_nb_public = numba.njit(inline="always", error_model="numpy", cache=True)
_reduce_pio2_nb = _nb(_reduce_pio2)
_sin_kernel_nb = _nb(_sin_kernel)
_cos_kernel_nb = _nb(_cos_kernel)
_quadrant_nb = _nb(_quadrant)
_exp_reduced_nb = _nb(_exp_reduced)
_log_parts_nb = _nb(_log_parts)
_atan_unit_nb = _nb(_atan_unit)


@_nb_public
def nb_sincos(x: float) -> tuple[float, float]:
    """``(sin x, cos x)``: :func:`sincos` for numba kernels, bit for bit."""
    k, r = _reduce_pio2_nb(np.nan if abs(x) > TRIG_LIMIT else x)
    s = _sin_kernel_nb(r)
    c = _cos_kernel_nb(r)
    q = _quadrant_nb(k)
    if q == 0.0:
        sn, cs = s, c
    elif q == 1.0:
        sn, cs = c, -s
    elif q == 2.0:
        sn, cs = -s, -c
    else:
        sn, cs = -c, s
    if x == 0.0:
        sn = x
    return sn, cs


@_nb_public
def nb_sin(x: float) -> float:
    """:func:`sin` for numba kernels."""
    return nb_sincos(x)[0]


@_nb_public
def nb_cos(x: float) -> float:
    """:func:`cos` for numba kernels."""
    return nb_sincos(x)[1]


@_nb_public
def nb_exp(x: float) -> float:
    """:func:`exp` for numba kernels, bit for bit."""
    if x != x:
        return x
    xc = min(max(x, -746.0), 710.0)
    k, p = _exp_reduced_nb(xc)
    k1 = np.floor(k * 0.5)
    return p * POW2[int(k1) - POW2_MIN] * POW2[int(k - k1) - POW2_MIN]


@_nb_public
def nb_log(x: float) -> float:
    """:func:`log` for numba kernels, bit for bit."""
    if x != x:
        return x
    if x == 0.0:
        return -np.inf
    if x < 0.0:
        return np.nan
    if x == np.inf:
        return x
    m, e = math.frexp(x)
    ef = float(e)
    if m < SQRT_HALF:
        m = m * 2.0
        ef = ef - 1.0
    return _log_parts_nb(m, ef)


@_nb_public
def nb_atan2(y: float, x: float) -> float:
    """:func:`arctan2` for numba kernels, bit for bit."""
    if x != x or y != y:
        return x + y
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    num = ax if swap else ay
    den = ay if swap else ax
    both_inf = math.isinf(ax) and math.isinf(ay)
    if both_inf or den == 0.0:
        t = 0.0
    else:
        t = num / den
    i = np.rint(t * 8.0)
    j = int(i)
    a = _atan_unit_nb(t, i, ATAN_HI[j], ATAN_LO[j])
    neg = math.copysign(1.0, x) < 0.0
    if both_inf:
        a = PI3O4 if neg else PIO4
    elif swap:
        a = PIO2_HI + (a + PIO2_LO) if neg else PIO2_HI - (a - PIO2_LO)
    elif neg:
        a = PI_HI - (a - PI_LO)
    return math.copysign(a, y)


@_nb
def _pairwise_leaf(a, lo: int, n: int) -> float:
    """NumPy's pairwise summation of ``a[lo : lo + n]`` for ``n <= 128`` (``pairwise_sum`` in its
    ``loops_utils``): one pass below 8 values, else eight running sums combined as a tree, the
    rest added one by one."""
    if n < 8:
        res = 0.0
        for i in range(lo, lo + n):
            res += a[i]
        return res
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    whole = n - n % 8
    for i in range(lo + 8, lo + whole, 8):
        r0 += a[i]
        r1 += a[i + 1]
        r2 += a[i + 2]
        r3 += a[i + 3]
        r4 += a[i + 4]
        r5 += a[i + 5]
        r6 += a[i + 6]
        r7 += a[i + 7]
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    for i in range(lo + whole, lo + n):
        res += a[i]
    return res


@_nb
def _pairwise_sum(a, n: int) -> float:
    """NumPy's pairwise summation of ``a[:n]``: above 128 values the sum of two halves split at a
    multiple of 8, recursively. The recursion is walked with an explicit stack (numba's compiled
    self-recursion does not survive inlining and caching)."""
    if n <= 128:
        return _pairwise_leaf(a, 0, n)
    los = np.empty(64, np.int64)
    sizes = np.empty(64, np.int64)
    left = np.empty(64)
    has_left = np.zeros(64, np.bool_)
    top = 0
    los[0], sizes[0], has_left[0] = 0, n, False
    while True:
        lo, m = los[top], sizes[top]
        if m > 128:  # a fresh inner node: descend into its first half
            half = m // 2
            half -= half % 8
            top += 1
            los[top], sizes[top], has_left[top] = lo, half, False
            continue
        value = _pairwise_leaf(a, lo, m)
        top -= 1
        while top >= 0 and has_left[top]:  # a second half done: its node's sum goes up
            value = left[top] + value
            top -= 1
        if top < 0:
            return value
        left[top], has_left[top] = value, True  # a first half done: on to the second
        half = sizes[top] // 2
        half -= half % 8
        lo, m = los[top] + half, sizes[top] - half
        top += 1
        los[top], sizes[top], has_left[top] = lo, m, False


@_nb_public
def nb_sum(a) -> float:
    """``np.sum`` of a 1-D float64 array, bit for bit, for numba kernels (NumPy starts the sum
    from 0.0 and adds the pairwise sum of every value)."""
    return 0.0 + _pairwise_sum(a, a.shape[0])


# --- the public functions: compiled loops over the numba form ---------------------------------

@numba.njit(cache=True, error_model="numpy")
def _sincos_loop(x, s, c):
    for i in range(x.size):
        s[i], c[i] = nb_sincos(x[i])


@numba.njit(cache=True, error_model="numpy")
def _exp_loop(x, out):
    for i in range(x.size):
        out[i] = nb_exp(x[i])


@numba.njit(cache=True, error_model="numpy")
def _log_loop(x, m, e, out):
    """:func:`nb_log` over ``x`` given its ``frexp`` (NumPy's, exact like ``math.frexp``, and
    vectorised where the scalar one is a library call)."""
    for i in range(x.size):
        v = x[i]
        if v != v or v <= 0.0 or v == np.inf:
            out[i] = nb_log(v)
        else:
            mi = m[i]
            ef = float(e[i])
            if mi < SQRT_HALF:
                mi = mi * 2.0
                ef = ef - 1.0
            out[i] = _log_parts_nb(mi, ef)


@numba.njit(cache=True, error_model="numpy")
def _atan2_loop(y, x, out):
    for i in range(x.size):
        out[i] = nb_atan2(y[i], x[i])


def _is_scalar(x) -> bool:
    return isinstance(x, (float, int, np.floating, np.integer)) and not isinstance(x, (bool, np.bool_))


def _flat(x) -> tuple[np.ndarray, tuple]:
    a = np.asarray(x, dtype=np.float64)
    return np.ascontiguousarray(a).ravel(), a.shape  # (ascontiguousarray makes a 0-d array 1-d)


def _shaped(flat: np.ndarray, shape: tuple):
    return flat[0] if shape == () else flat.reshape(shape)


def sincos(x) -> tuple:
    """``(sin x, cos x)`` of radians ``x`` (array or scalar), float64; NaN for ``|x| > 2**20``."""
    if _is_scalar(x):
        sn, cs = nb_sincos(float(x))
        return np.float64(sn), np.float64(cs)
    flat, shape = _flat(x)
    s, c = np.empty_like(flat), np.empty_like(flat)
    _sincos_loop(flat, s, c)
    return _shaped(s, shape), _shaped(c, shape)


def sin(x):
    """``sin x`` of radians ``x``, float64 (see :func:`sincos`)."""
    return sincos(x)[0]


def cos(x):
    """``cos x`` of radians ``x``, float64 (see :func:`sincos`)."""
    return sincos(x)[1]


def tan(x):
    """``tan x = sin x / cos x`` of radians ``x``, float64."""
    s, c = sincos(x)
    with np.errstate(divide="ignore"):
        return s / c


def exp(x):
    """``e**x``, float64 (overflows to inf above 709.78, 0 below −745.13)."""
    if _is_scalar(x):
        return np.float64(nb_exp(float(x)))
    flat, shape = _flat(x)
    out = np.empty_like(flat)
    _exp_loop(flat, out)
    return _shaped(out, shape)


def log(x):
    """Natural logarithm, float64 (``-inf`` at 0, NaN below)."""
    if _is_scalar(x):
        return np.float64(nb_log(float(x)))
    flat, shape = _flat(x)
    out = np.empty_like(flat)
    m, e = np.frexp(flat)
    _log_loop(flat, m, e, out)
    return _shaped(out, shape)


def power(x, y):
    """``x**y = exp(y ln x)`` for ``x >= 0``, float64 (relative error about ``|y ln x|`` ulp)."""
    return exp(np.multiply(y, log(x)))


def arctan2(y, x):
    """``atan2(y, x)`` in radians, ``[-π, π]``, float64; zeros and infinities as C99 says."""
    if _is_scalar(y) and _is_scalar(x):
        return np.float64(nb_atan2(float(y), float(x)))
    yb, xb = np.broadcast_arrays(np.asarray(y, dtype=np.float64), np.asarray(x, dtype=np.float64))
    fy, shape = _flat(yb)
    fx, _ = _flat(xb)
    out = np.empty_like(fx)
    _atan2_loop(fy, fx, out)
    return _shaped(out, shape)


def arctan(x):
    """``atan x`` in radians, ``[-π/2, π/2]``, float64."""
    return arctan2(x, 1.0)
