"""dogma_bench.detmath and dogma_bench.detrandom: accuracy, the NumPy and numba forms' bit
agreement, special values, and the same bits in a process with every CPU-specific path off."""

from __future__ import annotations

import hashlib
import math
from decimal import Decimal, localcontext
from fractions import Fraction

import numba
import numpy as np
import pytest

from dogma_bench import detmath, detrandom
from tests.test_cpu_independent import default_cpu_env, generic_cpu_env, run_child

PI_50 = Decimal("3.14159265358979323846264338327950288419716939937510")

_RNG = np.random.default_rng(20261217)
ANGLES = np.concatenate([_RNG.uniform(-7, 7, 20000), _RNG.uniform(-2000, 2000, 5000), _RNG.uniform(-1e-6, 1e-6, 500),
                         np.arange(-64, 65) * (np.pi / 4)])  # multiples of pi/4: the reduction's edges
EXP_ARGS = np.concatenate([_RNG.uniform(-745, 709.7, 10000), _RNG.uniform(-20, 1, 10000),
                           _RNG.uniform(-1e-8, 1e-8, 500)])
LOG_ARGS = np.concatenate([np.exp(_RNG.uniform(-740, 709, 10000)), _RNG.uniform(0.6, 1.5, 10000),
                           [5e-324, 1e-310, 1.0]])
ATAN_Y = np.concatenate([_RNG.uniform(-10, 10, 20000), _RNG.uniform(-1e-3, 1e-3, 2000)])
ATAN_X = np.concatenate([_RNG.uniform(-10, 10, 20000), _RNG.uniform(-10, 10, 2000)])


def ulps(got, want) -> np.ndarray:
    """|got - want| in units in the last place of ``want`` (float64)."""
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    with np.errstate(invalid="ignore"):
        return np.abs(got - want) / np.spacing(np.abs(want))


def libm(fn, *args) -> np.ndarray:
    """glibc's result (within one ulp of the truth) value by value."""
    return np.array([fn(*v) for v in zip(*args)])


@pytest.mark.parametrize("name, ours, ref, args, bound", [
    ("sin", detmath.sin, math.sin, (ANGLES,), 2),
    ("cos", detmath.cos, math.cos, (ANGLES,), 2),
    ("tan", detmath.tan, math.tan, (ANGLES,), 3),
    ("exp", detmath.exp, math.exp, (EXP_ARGS,), 2),
    ("log", detmath.log, math.log, (LOG_ARGS,), 2),
    ("arctan2", detmath.arctan2, math.atan2, (ATAN_Y, ATAN_X), 2),
    ("arctan", detmath.arctan, math.atan, (ANGLES,), 2),
])
def test_accuracy_against_libm(name, ours, ref, args, bound):
    # glibc is itself within one ulp of the truth, so ``bound`` ulp here is ``bound + 1`` at worst
    err = ulps(ours(*args), libm(ref, *args))
    assert err.max() <= bound, f"{name}: {err.max()} ulp at {[a[int(err.argmax())] for a in args]}"
    assert np.mean(err == 0) > 0.5  # mostly the correctly rounded value


def test_constants_are_pi_and_ln2_to_the_last_bit():
    exact_half_pi = Fraction(PI_50) / 2
    pieces = [Fraction(detmath.PIO2_1), Fraction(detmath.PIO2_2), Fraction(detmath.PIO2_3)]
    assert abs(sum(pieces) - exact_half_pi) < Fraction(1, 2**115)
    for piece in pieces[:2]:  # 33 significant bits: k * piece is exact for |k| < 2**20
        assert (piece * 2 ** (32 - math.floor(math.log2(piece)))).denominator == 1
    assert detmath.PI_HI == math.pi
    assert abs(Fraction(detmath.PI_HI) + Fraction(detmath.PI_LO) - Fraction(PI_50)) < Fraction(1, 2**105)
    with localcontext() as ctx:
        ctx.prec = 50
        ln2 = Fraction(Decimal(2).ln())
        for i in range(9):
            want = Fraction(Decimal(math.atan(i / 8)))  # glibc's, checked to within an ulp below
            got = Fraction(detmath.ATAN_HI[i]) + Fraction(detmath.ATAN_LO[i])
            assert abs(got - want) <= Fraction(math.ulp(math.atan(i / 8)))
    assert abs(Fraction(detmath.LN2_HI) + Fraction(detmath.LN2_LO) - ln2) < Fraction(1, 2**100)
    assert (Fraction(detmath.LN2_HI) * 2**42).denominator == 1  # 42 bits: k * LN2_HI exact for |k| < 2**11


SPECIAL = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -5e-324, 1e-310, 1.0, -1.0, 709.78, 709.79,
                    -745.13, -745.14, 1e300, -1e300, np.pi, -np.pi / 2])
IN_DOMAIN = np.abs(SPECIAL) <= detmath.TRIG_LIMIT


@pytest.mark.parametrize("ours, ref", [(detmath.sin, np.sin), (detmath.cos, np.cos), (detmath.exp, np.exp),
                                        (detmath.log, np.log)])
def test_special_values_follow_numpy(ours, ref):
    args = SPECIAL if ours in (detmath.exp, detmath.log) else SPECIAL[IN_DOMAIN | ~np.isfinite(SPECIAL)]
    with np.errstate(all="ignore"):
        want = ref(args)
    got = ours(args)
    same = (got == want) | (np.isnan(got) & np.isnan(want)) | (ulps(got, want) <= 2)
    assert same.all(), args[~same]
    assert np.array_equal(np.signbit(got[want == 0]), np.signbit(want[want == 0]))  # signed zeros


def test_trigonometry_refuses_huge_angles():
    s, c = detmath.sincos(np.array([2.0**20, 2.0**20 + 1, -1e300]))
    assert np.isfinite(s[0]) and np.isnan(s[1:]).all() and np.isnan(c[1:]).all()
    assert np.isnan(detmath.sin(1e300)) and np.isnan(detmath.tan(-1e7))


def test_arctan2_zeros_and_infinities_follow_c99():
    v = np.array([0.0, -0.0, np.inf, -np.inf, 1.0, -1.0, np.nan])
    y, x = np.meshgrid(v, v)
    got, want = detmath.arctan2(y, x), np.arctan2(y, x)
    assert np.array_equal(got, want, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(want))


@numba.njit(cache=True)
def _numba_all(a, e, lg, y, x):
    out = np.empty((6, a.size))
    for i in range(a.size):
        out[0, i], out[1, i] = detmath.nb_sincos(a[i])
        out[2, i] = detmath.nb_exp(e[i])
        out[3, i] = detmath.nb_log(lg[i])
        out[4, i] = detmath.nb_atan2(y[i], x[i])
        out[5, i] = detmath.nb_sin(a[i]) - detmath.nb_cos(a[i])
    return out


def _inputs(n: int = 20000):
    take = lambda v: np.resize(np.concatenate([SPECIAL, v]), n)  # noqa: E731
    return take(ANGLES), take(EXP_ARGS), take(LOG_ARGS), take(ATAN_Y), take(ATAN_X)


def _numpy_all(a, e, lg, y, x):
    s, c = detmath.sincos_np(a)
    return np.stack([s, c, detmath.exp_np(e), detmath.log_np(lg), detmath.arctan2_np(y, x), s - c])


def _public_all(a, e, lg, y, x):
    s, c = detmath.sincos(a)
    return np.stack([s, c, detmath.exp(e), detmath.log(lg), detmath.arctan2(y, x), detmath.sin(a) - detmath.cos(a)])


def test_numpy_and_numba_forms_agree_bit_for_bit():
    args = _inputs()
    with np.errstate(all="ignore"):
        want = _numpy_all(*args)
    assert np.array_equal(_numba_all(*args), want, equal_nan=True)
    assert np.array_equal(_public_all(*args), want, equal_nan=True)
    # shapes and broadcasting as NumPy's ufuncs
    grid = args[0][:12].reshape(3, 4)
    assert detmath.sin(grid).shape == (3, 4) and detmath.arctan2(grid, args[4][:4]).shape == (3, 4)
    assert np.array_equal(detmath.exp(grid[:, :1]), detmath.exp_np(grid[:, :1]), equal_nan=True)
    assert detmath.cos(np.float32(0.5)) == detmath.cos(0.5) == detmath.cos(np.array(0.5))
    assert np.shape(detmath.cos(np.array(0.5))) == () and np.shape(detmath.arctan2(np.array(1.0), 2.0)) == ()
    # and the scalar calls from Python (served by the numba form)
    for i in range(0, 20000, 997):
        assert detmath.sincos(float(args[0][i])) == (want[0, i], want[1, i]) or np.isnan(want[0, i])
        assert detmath.arctan2(float(args[3][i]), float(args[4][i])) == want[4, i] or np.isnan(want[4, i])


def test_power_is_exp_of_log():
    x = _RNG.uniform(0.01, 1.0, 1000)
    assert ulps(detmath.power(x, 0.1), x**0.1).max() <= 3
    assert detmath.power(0.0, 0.1) == 0.0 and detmath.power(1.0, 0.1) == 1.0


def test_standard_normal_moments_and_shapes():
    rng = np.random.default_rng(1)
    z = detrandom.standard_normal(rng, (4, 50000))
    assert z.shape == (4, 50000)
    assert abs(z.mean()) < 0.01 and abs(z.std() - 1.0) < 0.01
    assert abs(np.mean(np.abs(z) > 1.959964) - 0.05) < 0.003  # the two-sided 5 % tail
    assert isinstance(detrandom.standard_normal(rng), float)
    assert isinstance(detrandom.normal(rng, 2.0, 0.5), float)
    assert detrandom.normal(rng, np.zeros(3), 1.0).shape == (3,)
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    assert np.array_equal(detrandom.normal(a, 1.0, 2.0, 10), 1.0 + 2.0 * detrandom.standard_normal(b, 10))


@pytest.mark.parametrize("lam", [0.0, 0.7, 9.0, 1200.0])
def test_poisson_mean_and_variance(lam):
    rng = np.random.default_rng(3)
    k = np.array([detrandom.poisson(rng, lam) for _ in range(4000 if lam < 100 else 400)])
    assert k.dtype.kind == "i" and (k >= 0).all()
    tol = 5 * math.sqrt(max(lam, 1e-9) / len(k))
    assert abs(k.mean() - lam) <= tol + 1e-12
    if lam > 0:
        assert abs(k.var() / lam - 1.0) < 0.3


def test_poisson_rejects_a_bad_mean():
    with pytest.raises(ValueError, match="poisson mean"):
        detrandom.poisson(np.random.default_rng(0), -1.0)


_CHILD = """
import hashlib
import numpy as np
from tests.test_detmath import _inputs, _numba_all, _numpy_all, _public_all
from dogma_bench import detrandom
from dogma_bench.dogma import kernels
with np.errstate(all="ignore"):
    parts = [_numpy_all(*_inputs()), _numba_all(*_inputs()), _public_all(*_inputs()),
             detrandom.standard_normal(np.random.default_rng(5), 5000),
             kernels.normal_pairs_simd(np.uint64(12345), 100000)]  # the filter's float32 normals, vectorised or not
report["digest"] = hashlib.sha256(b"".join(np.ascontiguousarray(p).tobytes() for p in parts)).hexdigest()
"""


@pytest.mark.slow
def test_same_bits_with_every_cpu_path_off():
    generic = run_child(_CHILD, generic_cpu_env())
    assert generic["numpy_dispatched_on"] == [] and generic["numba_cpu"] == "generic"
    default = run_child(_CHILD, default_cpu_env())
    assert default["numba_cpu"] == "host"
    assert generic["digest"] == default["digest"]
