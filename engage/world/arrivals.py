"""Arrivals: the non-homogeneous Poisson process of Sec. III-C, by thinning (Eqs 13-15).

People arrive at the rate ``lambda(t)`` of the scenario's
:class:`~engage.world.scenario.ArrivalProfile`. Candidate arrivals are generated from a homogeneous
process at the maximal rate ``lambda_max = max lambda(t)``: inter-arrival times by inverse transform
of the exponential CDF, ``T = -ln(U) / lambda_max`` (Eqs 13-14); each candidate at time ``t_i`` is
then kept with probability ``lambda(t_i) / lambda_max`` (Eq. 15). The kept times are a Poisson
process of rate ``lambda(t)`` (Lewis & Shedler, 1979).

Use :func:`sample_arrivals` for one day of one replicate; it draws only from the generator it is
given, so a replicate's arrivals depend on its own seed alone.

Example:
    >>> import numpy as np
    >>> from engage.world.scenario import ArrivalProfile
    >>> profile = ArrivalProfile(knots_h=(0.0, 12.0), rates=(1 / 10, 1 / 10), rate_unit_s=30)
    >>> times = sample_arrivals(profile, 0.0, 12.0, np.random.default_rng(0))
    >>> bool(np.all(np.diff(times) > 0)), 100 < times.size < 190
    (True, True)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from engage.world.scenario import ArrivalProfile

__all__ = ["sample_arrivals"]


def sample_arrivals(
    profile: ArrivalProfile, start_h: float, end_h: float, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Arrival times in ``[start_h, end_h)`` of a non-homogeneous Poisson process, by thinning.

    Args:
        profile: The rate ``lambda(t)``.
        start_h: Start of the window (hours).
        end_h: End of the window (hours).
        rng: The generator every random number is drawn from.

    Returns:
        Sorted arrival times in hours.
    """
    lam_max = profile.max_rate_per_hour
    expected = lam_max * (end_h - start_h)
    # Draw candidates in blocks large enough that one block almost always suffices.
    block = int(expected + 6.0 * np.sqrt(expected) + 16)
    gaps: list[NDArray] = []
    total = 0.0
    while total < end_h - start_h:
        u = rng.random(block)
        step = -np.log1p(-u) / lam_max  # Eq. 14 with 1 - U (also uniform) to avoid log(0)
        gaps.append(step)
        total += float(step.sum())
    candidates = start_h + np.cumsum(np.concatenate(gaps))
    candidates = candidates[candidates < end_h]
    keep = rng.random(candidates.size) < profile.rate_per_hour(candidates) / lam_max  # Eq. 15
    return candidates[keep]
