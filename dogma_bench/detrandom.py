"""Normal and Poisson draws from a NumPy ``Generator`` whose values do not depend on the CPU.

Written by hand because NumPy's own ``normal``/``standard_normal`` (a ziggurat) take the tail
values from libm's ``log1p`` and ``poisson`` compares against libm's ``exp``, whose last bits
differ between CPUs (docs/determinism.md). Here the generator only supplies uniform doubles
(``Generator.random``: 53 random bits, exact) and the transforms use :mod:`dogma_bench.detmath`.
"""

from __future__ import annotations

import numpy as np

from dogma_bench import detmath

__all__ = ["standard_normal", "normal", "poisson"]

_POISSON_PIECE = 500.0  # largest mean drawn in one inversion (exp(-500) is still a normal double)


def standard_normal(rng: np.random.Generator, size=None):
    """Standard normals, shape ``size`` (a float for ``None``): Box–Muller's cosine branch,
    ``sqrt(−2 ln u₁) cos(2π u₂)`` from two uniforms per value (``u₁`` in ``(0, 1]``)."""
    u = rng.random((2,) if size is None else (2, *np.atleast_1d(size)))
    z = np.sqrt(-2.0 * detmath.log(1.0 - u[0])) * detmath.cos((2.0 * np.pi) * u[1])
    return float(z) if size is None else z


def normal(rng: np.random.Generator, loc=0.0, scale=1.0, size=None):
    """``loc + scale · N(0, 1)`` (broadcast as NumPy's ``Generator.normal``)."""
    if size is None:
        size = np.broadcast(np.asarray(loc), np.asarray(scale)).shape or None
    out = loc + scale * standard_normal(rng, size)
    return float(out) if np.ndim(out) == 0 else out


def poisson(rng: np.random.Generator, lam: float) -> int:
    """One Poisson draw of mean ``lam >= 0`` by inversion (one uniform per piece of mean <= 500)."""
    if not lam >= 0.0 or not np.isfinite(lam):
        raise ValueError(f"poisson mean must be finite and >= 0, got {lam}")
    total = 0
    pieces = int(np.ceil(lam / _POISSON_PIECE))
    for _ in range(pieces):
        mean = lam / pieces
        u = rng.random()
        p = float(detmath.exp(-mean))
        cdf, k = p, 0
        while u > cdf and p > 0.0:
            k += 1
            p *= mean / k
            cdf += p
        total += k
    return total
