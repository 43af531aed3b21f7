"""Sizing the Hilbert-space basis for the world it runs on: a domain-free :class:`BasisSpec`.

A :class:`~engage.surrogates.hilbert.basis.BasisConfig` is *relative* to a domain: its boundary
factor ``c`` scales the domain's half range ``S`` to the box half width ``L = c S``, and its ``m``
fixes the top frequency ``omega_m = pi m / (2 L)``. What the accuracy of the approximation depends
on is *absolute*: the room ``L - S`` beyond the domain, in lengthscales, and the top frequency
``omega_m`` times the smallest lengthscale. So a basis measured on the paper's 12 h x 5 m world
does not carry over to another world (on 12 h x 8 m,
:data:`~engage.surrogates.hilbert.basis.PAPER_BASIS` gives ``L_d = 8`` and ``omega_m = pi``:
1.4e-3 from the exact GP instead of 2e-6).

A :class:`BasisSpec` holds, per input, the absolute margin ``L - S`` (hours, metres) and the top
frequency ``omega_max`` (radians per hour, per metre); :meth:`BasisSpec.resolve` turns it into the
``BasisConfig`` of one domain when the engine learns it (``start(..., time_bounds_h,
distance_bounds_m)``):

``L = max(S + margin, 1.2 S)``,  ``c = L / S`` (rounded up to 6 decimals),  ``m = ceil(2 c S
omega_max / pi)``,

the rules of :func:`~engage.surrogates.hilbert.basis.basis_for_lengthscales` with the margin and
the top frequency kept fixed instead of ``c`` and ``m``. The presets' specs:

- :data:`PAPER_BASIS_SPEC`, from the paper's measured basis on the paper's domain
  (:meth:`BasisSpec.from_config`): time margin 3 h, ``omega_max = 32 pi / 18`` per hour
  (``l omega_max = 5.59`` at ``l = 1``); distance margin 2.5 m, ``omega_max = 16 pi / 10`` per
  metre (5.03). It resolves to exactly ``PAPER_BASIS`` on 12 h x 5 m.
- :func:`spec_for_bounds`, from a lengthscale box (the fitted preset's
  :class:`~engage.surrogates.bounds.HyperparameterBounds`, the learner's own if given):
  margin ``2.5 l_max``, ``omega_max = 5 / l_min``; on 12 h x 5 m with the default box [1, 4] it
  resolves to exactly :data:`~engage.surrogates.hilbert.basis.FITTED_BASIS`,
  ``(51, 2.67 | 40, 5.0)``.

Refusal. ``M = m_t + m_d`` grows linearly with the domain's width (and as ``1 / l_min``); a
world that would need more than :data:`MAX_BASIS_FUNCTIONS` functions is refused with a
:class:`~engage.system.errors.ConfigError` naming the domain and the widths that are valid. The
limit, 192, is about the largest basis the engine has run studies with (``M = 187``, for an earlier
fitting box of [1, 10] h and m). Memory grows as ``M^2``: each ``K x M x M`` posterior array of
300 x 3 models takes 8 K M^2 bytes, 250 MB at ``M = 187`` and 1 GB at ``M = 374`` (the Gaussian
engine keeps two); beyond the limit the exact engine is the better choice
(``docs/performance.md`` has the measured costs). It
admits every world up to a 24 h day with distances up to about 80 m (paper preset) or 55 m
(fitted preset, default box).

Example:
    >>> from engage.surrogates.hilbert.basis import FITTED_BASIS, PAPER_BASIS
    >>> PAPER_BASIS_SPEC.resolve((0.0, 12.0), (0.0, 5.0)) == PAPER_BASIS
    True
    >>> spec_for_bounds().resolve((0.0, 12.0), (0.0, 5.0)) == FITTED_BASIS
    True
    >>> PAPER_BASIS_SPEC.resolve((0.0, 12.0), (0.0, 8.0))
    BasisConfig(m_time=32, c_time=1.5, m_distance=21, c_distance=1.625)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from engage.surrogates.bounds import DEFAULT_BOUNDS, HyperparameterBounds
from engage.surrogates.hilbert.basis import (
    BOUNDARY_MARGIN,
    LENGTHSCALE_RANGE,
    PAPER_BASIS,
    SPECTRAL_CUTOFF,
    BasisConfig,
)
from engage.system.errors import ConfigError
from engage.system.validation import Pair, Real, check

__all__ = [
    "MAX_BASIS_FUNCTIONS",
    "PAPER_BASIS_SPEC",
    "BasisSpec",
    "InputBasisSpec",
    "spec_for_bounds",
]

#: Most basis functions ``M = m_t + m_d`` a resolved basis may have (see the module docstring).
MAX_BASIS_FUNCTIONS = 192

#: Smallest boundary factor ``c = L / S`` (as in ``basis_for_lengthscales``).
MIN_BOUNDARY_FACTOR = 1.2

_UNITS = {"time": "h", "distance": "m"}
_FIELDS = {"time": "domain.time_h", "distance": "domain.distance_m"}


@dataclass(frozen=True)
class InputBasisSpec:
    """What one input's basis must reach, independent of the domain.

    Args:
        margin: ``L - S``, room between the domain's edge and the box edge (hours or metres), > 0.
        omega_max: Top frequency ``pi m / (2 L)`` to reach (radians per hour or metre), > 0.
    """

    margin: float
    omega_max: float

    def __post_init__(self) -> None:
        for name in ("margin", "omega_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"InputBasisSpec.{name} = {value!r} must be a finite number > 0")

    def half_width(self, half_range: float) -> float:
        """``L = max(S + margin, 1.2 S)`` for a domain of half range ``S``."""
        return max(half_range + self.margin, MIN_BOUNDARY_FACTOR * half_range)

    def size(self, half_range: float) -> tuple[int, float]:
        """``(m, c)`` on a domain of half range ``S``.

        ``c`` is rounded *up* to 6 decimals (never less room than ``margin``) and ``m`` is sized
        on the rounded box, so the basis always reaches ``margin`` and ``omega_max``; the
        ``round(..., 9)`` absorbs float noise in exact cases (the paper's ``m = 32``).
        """
        c = math.ceil(round(self.half_width(half_range) / half_range * 1e6, 3)) / 1e6
        m = math.ceil(round(2.0 * c * half_range * self.omega_max / math.pi, 9))
        return m, c

    def widest_domain(self, m_budget: int) -> float:
        """Largest domain width whose ``m`` stays within ``m_budget`` (0 if none)."""
        big_l = m_budget * math.pi / (2.0 * self.omega_max)
        return max(0.0, min(2.0 * (big_l - self.margin), 2.0 * big_l / MIN_BOUNDARY_FACTOR))


@dataclass(frozen=True)
class BasisSpec:
    """A domain-free basis specification: one :class:`InputBasisSpec` per input.

    Args:
        time: The time input's margin (h) and top frequency (per h).
        distance: The distance input's margin (m) and top frequency (per m).
        sized_for: What the spec resolves, for error messages (e.g. the lengthscales).
        max_features: Refuse domains that would need more basis functions than this.
    """

    time: InputBasisSpec
    distance: InputBasisSpec
    sized_for: str = "its lengthscales"
    max_features: int = MAX_BASIS_FUNCTIONS

    @classmethod
    def from_config(
        cls,
        config: BasisConfig,
        time_bounds: tuple[float, float],
        distance_bounds: tuple[float, float],
        sized_for: str = "its lengthscales",
    ) -> BasisSpec:
        """The spec of a basis measured on one domain: its margins and top frequencies there."""
        specs = []
        for m, c, (low, high) in (
            (config.m_time, config.c_time, time_bounds),
            (config.m_distance, config.c_distance, distance_bounds),
        ):
            half = 0.5 * (high - low)
            specs.append(
                InputBasisSpec(margin=(c - 1.0) * half, omega_max=math.pi * m / (2.0 * c * half))
            )
        return cls(specs[0], specs[1], sized_for=sized_for)

    @classmethod
    def for_lengthscales(
        cls,
        time_lengthscales_h: tuple[float, float],
        distance_lengthscales_m: tuple[float, float],
        *,
        boundary_margin: float = BOUNDARY_MARGIN,
        spectral_cutoff: float = SPECTRAL_CUTOFF,
    ) -> BasisSpec:
        """:func:`~engage.surrogates.hilbert.basis.basis_for_lengthscales`' rules as a spec.

        Margin ``boundary_margin x l_max``, top frequency ``spectral_cutoff / l_min`` per input.

        Raises:
            ConfigError: If a lengthscale range is not ``0 < min <= max < inf``.
        """
        specs = []
        for name, (lo, hi) in (
            ("time", time_lengthscales_h),
            ("distance", distance_lengthscales_m),
        ):
            check(f"{name} lengthscale range", (lo, hi), LENGTHSCALE_RANGE)
            specs.append(InputBasisSpec(boundary_margin * hi, spectral_cutoff / lo))
        (t0, t1), (d0, d1) = time_lengthscales_h, distance_lengthscales_m
        return cls(
            specs[0],
            specs[1],
            sized_for=f"lengthscale bounds time [{t0:g}, {t1:g}] h, distance [{d0:g}, {d1:g}] m",
        )

    def resolve(
        self, time_bounds_h: tuple[float, float], distance_bounds_m: tuple[float, float]
    ) -> BasisConfig:
        """The :class:`BasisConfig` of this spec on one domain.

        Raises:
            ConfigError: If a domain is empty or not finite, or if the basis would need more than
                :attr:`max_features` functions (the message names the domain and the valid
                widths).
        """
        sizes = {}
        for name, (low, high), spec in (
            ("time", time_bounds_h, self.time),
            ("distance", distance_bounds_m, self.distance),
        ):
            low, high = check(_FIELDS[name], [float(low), float(high)], Pair(Real()))
            sizes[name] = spec.size(0.5 * (high - low))
        (m_t, c_t), (m_d, c_d) = sizes["time"], sizes["distance"]
        if m_t + m_d > self.max_features:
            self._refuse(time_bounds_h, distance_bounds_m, m_t, m_d)
        return BasisConfig(m_time=m_t, c_time=c_t, m_distance=m_d, c_distance=c_d)

    def _refuse(
        self,
        time_bounds_h: tuple[float, float],
        distance_bounds_m: tuple[float, float],
        m_t: int,
        m_d: int,
    ) -> None:
        # shrink the input that needs the most functions, keeping the other
        name, other_m, spec = (
            ("distance", m_t, self.distance) if m_d >= m_t else ("time", m_d, self.time)
        )
        width = spec.widest_domain(self.max_features - other_m)
        if width > 0.0:
            other = _FIELDS["time" if name == "distance" else "distance"]
            fix = f"{_FIELDS[name]} at most {width:.3g} {_UNITS[name]} wide with this {other}"
        else:
            fix = "none on any domain; raise the lower lengthscale bounds"
        raise ConfigError(
            f"{_FIELDS['time']} = [{float(time_bounds_h[0]):g}, {float(time_bounds_h[1]):g}] h, "
            f"{_FIELDS['distance']} = [{float(distance_bounds_m[0]):g}, "
            f"{float(distance_bounds_m[1]):g}] m: the fast engine's basis for {self.sized_for} "
            f"would need M = {m_t} + {m_d} = {m_t + m_d} functions to stay within 1e-4 of the "
            f"exact GP, more than its limit of {self.max_features}; valid: {fix} (or use the "
            "exact engine)"
        )


#: The paper preset's spec: :data:`~engage.surrogates.hilbert.basis.PAPER_BASIS`'s margins and top
#: frequencies on the paper's 12 h x 5 m domain (time 3 h and 32 pi / 18 per h, distance 2.5 m
#: and 16 pi / 10 per m), measured there at 2.0e-6 / 1.4e-6 from the exact GP.
PAPER_BASIS_SPEC = BasisSpec.from_config(
    PAPER_BASIS, (0.0, 12.0), (0.0, 5.0), sized_for="the paper preset's lengthscales (1 h, 1 m)"
)


def spec_for_bounds(bounds: HyperparameterBounds = DEFAULT_BOUNDS) -> BasisSpec:
    """The fitted preset's spec: resolves every lengthscale inside ``bounds``' box."""
    return BasisSpec.for_lengthscales(bounds.time_lengthscale_h, bounds.distance_lengthscale_m)
