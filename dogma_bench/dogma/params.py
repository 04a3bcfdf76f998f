"""Parameters of the DOGMa particle filter, with defaults per grid preset.

Units: counts are particles; probabilities are per filter step; noise terms are standard
deviations per square root of a second (so they scale with ``dt``); velocities in m/s.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

__all__ = ["FilterParams", "NORMALS", "PRESET_PARAMS", "params_for_preset"]

NORMALS = ("box-muller", "inverse-cdf", "box-muller-simd")  # FilterParams.normals; the kernels take the index


@dataclass(frozen=True)
class FilterParams:
    """The particle filter's parameters. ``FilterParams()`` works for the ``small`` preset.

    Attributes:
        particles: persistent particle count after resampling (paper scale: 2·10⁶).
        birth_particles: new-born particles per step (paper scale: 2·10⁵).
        p_s: survival probability of a particle per step (0.99, Nuss et al.).
        p_b: birth probability (0.02, Nuss et al.): the share of occupied mass not explained by
            predicted particles that is given to new-born particles.
        free_discount: free-space discount α per second: predicted free mass is
            ``α^dt · m(F)`` (0.8: free evidence halves in about 3 s without measurements).
        noise_position: position process noise, m/√s (σ per step = value·√dt).
        noise_velocity: velocity process noise, m/s/√s (σ per step = value·√dt): how fast a
            particle's velocity may wander, i.e. how quickly an object may accelerate or turn.
        birth_sigma_wide: standard deviation of the wide part of the birth velocity prior, m/s.
        birth_sigma_static: standard deviation of the narrow, "static" part, m/s.
        birth_static_fraction: share of new-born particles drawn from the narrow part. A single
            wide prior cannot keep a long wall still (its along-wall speed is constrained only
            through its ends); the narrow part can, while a mover still converges in ~10 steps.
        normals: the Gaussian generator of the process noise and the birth velocities:
            ``"box-muller-simd"`` (the default: float32 polynomials, the same bits on every CPU,
            docs/determinism.md), ``"box-muller"`` (libm's log/cos/sin, what benchmark-small v1
            and v2 were built with; their last bits depend on the CPU) or ``"inverse-cdf"`` (a
            rational approximation of the normal quantile of one uniform, libm's log in the
            tails; docs/dogma.md, "Speed").
    """

    particles: int = 300_000
    birth_particles: int = 30_000
    p_s: float = 0.99
    p_b: float = 0.02
    free_discount: float = 0.8
    noise_position: float = 0.1
    noise_velocity: float = 0.4
    birth_sigma_wide: float = 6.0
    birth_sigma_static: float = 0.1
    birth_static_fraction: float = 0.2
    normals: str = "box-muller-simd"

    def __post_init__(self) -> None:
        checks = {
            "particles": (isinstance(self.particles, int) and not isinstance(self.particles, bool) and self.particles >= 1, "a positive integer"),
            "birth_particles": (isinstance(self.birth_particles, int) and not isinstance(self.birth_particles, bool) and self.birth_particles >= 1, "a positive integer"),
            "p_s": (0.0 < self.p_s <= 1.0, "in (0, 1]"),
            "p_b": (0.0 < self.p_b < 1.0, "in (0, 1)"),
            "free_discount": (0.0 < self.free_discount <= 1.0, "in (0, 1]"),
            "noise_position": (0.0 <= self.noise_position < 10.0, "in [0, 10) m/√s"),
            "noise_velocity": (0.0 <= self.noise_velocity < 100.0, "in [0, 100) m/s/√s"),
            "birth_sigma_wide": (0.0 < self.birth_sigma_wide < 100.0, "in (0, 100) m/s"),
            "birth_sigma_static": (0.0 < self.birth_sigma_static < 100.0, "in (0, 100) m/s"),
            "birth_static_fraction": (0.0 <= self.birth_static_fraction <= 1.0, "in [0, 1]"),
        }
        if self.normals not in NORMALS:
            raise ValueError(f"FilterParams.normals must be one of {', '.join(map(repr, NORMALS))}, got {self.normals!r}")
        for name, (ok, words) in checks.items():
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or value != value or not ok:
                raise ValueError(f"FilterParams.{name} must be {words}, got {value!r}")

    @property
    def birth_prior_variance(self) -> float:
        """Variance (m²/s²) of one velocity component under the birth mixture prior."""
        f = self.birth_static_fraction
        # products, not ** (a float power is libm's pow, whose last bit depends on the CPU)
        static, wide = self.birth_sigma_static, self.birth_sigma_wide
        return f * (static * static) + (1 - f) * (wide * wide)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


PRESET_PARAMS: dict[str, FilterParams] = {
    # 64 x 64 cells: unit tests
    "tiny": FilterParams(particles=100_000, birth_particles=10_000),
    # 192 x 192 cells: the default data set
    "small": FilterParams(),
    # 901 x 901 cells: Nuss et al.'s published scale
    "paper": FilterParams(particles=2_000_000, birth_particles=200_000),
}


def params_for_preset(name: str, **overrides) -> FilterParams:
    """The default parameters of a grid preset, with any field overridden."""
    if name not in PRESET_PARAMS:
        raise ValueError(f"unknown grid preset {name!r}; choose one of {', '.join(PRESET_PARAMS)}")
    return replace(PRESET_PARAMS[name], **overrides)
