"""The laws of a strategy's decisions: what it *would* choose, with what probability.

A :class:`~engage.strategies.base.Decision` carries the probability of the one choice a strategy
made. Off-policy evaluation needs more: the whole law of the choice, to weigh a logged action
that the strategy did not make (``pi(k | t)`` for every position ``k``, ``pi(d | k, t)`` for any
distance ``d``) and to average a reward model over what the strategy would do. Every registered
strategy states it through ``position_law(time_h)`` (a ``B x P`` table of probabilities) and
``distance_law(position, time_h)`` (a :class:`DistanceLaw`), and its logged propensities are these
laws evaluated at its choices (tested for each strategy).

A :class:`DistanceLaw` is, for each of ``n`` rows, a mixture over ``D = [lo, hi]`` of

- Normals truncated to ``D`` (the paper's Eq. 12): weights ``w_c``, centres ``mu_c``, sds
  ``sigma_c``;
- the uniform law on ``D``, with weight ``w_u``;
- point masses (a deterministic choice, or a choice among grid distances): masses ``m_a`` at
  ``a``,

with ``sum_c w_c + w_u + sum_a m_a = 1``. Its *density* is that of the continuous part,
``sum_c w_c TN(d; mu_c, sigma_c, D) + w_u / |D|``; the point masses have none, which is why
off-policy evaluation smooths them with a kernel (:mod:`engage.ope.smoothing`).

Example:
    >>> import numpy as np
    >>> law = DistanceLaw.mixture(
    ...     (0.0, 5.0), weights=[[0.8, 0.1]], centres=[[1.5, 4.0]], sigma=0.5, uniform=[0.1]
    ... )
    >>> round(float(law.density(np.array([1.5]))[0]), 4)
    0.6592
    >>> point = DistanceLaw.point(np.array([2.0, 3.0]), (0.0, 5.0))
    >>> point.is_deterministic.tolist(), point.density(np.array([2.0, 3.0])).tolist()
    ([True, True], [0.0, 0.0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr, ndtri

__all__ = [
    "MASS_BRANCHES",
    "DistanceLaw",
    "one_hot",
    "truncated_normal_pdf",
    "truncated_normal_ppf",
]

#: Distance branches whose logged ``distance_density`` is the *probability* of the chosen grid
#: distance, not a density: strategies that choose among the grid points ``x*`` at random
#: (Thompson sampling). A deterministic choice logs ``inf``; every other branch logs a density.
MASS_BRANCHES: tuple[str, ...] = ("thompson",)


def _mass(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``Phi(b) - Phi(a)`` for ``a <= b``, computed in the tail where it does not cancel."""
    return np.where(a > 0, ndtr(-a) - ndtr(-b), ndtr(b) - ndtr(a))


def truncated_normal_pdf(
    d: ArrayLike, mu: ArrayLike, sigma: ArrayLike, lower: float, upper: float
) -> NDArray[np.float64]:
    """Density of ``N(mu, sigma^2)`` truncated to ``[lower, upper]`` at ``d`` (0 outside).

    ``phi((d - mu) / sigma) / (sigma (Phi(b) - Phi(a)))`` with ``a = (lower - mu) / sigma``,
    ``b = (upper - mu) / sigma``. Arrays broadcast.

    Example:
        >>> round(float(truncated_normal_pdf(0.0, 0.0, 1.0, 0.0, 10.0)), 4)  # half a Normal
        0.7979
    """
    d, mu, sigma = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (d, mu, sigma)))
    x = (d - mu) / sigma
    density = np.exp(-0.5 * x * x) / (np.sqrt(2 * np.pi) * sigma)
    density = density / _mass((lower - mu) / sigma, (upper - mu) / sigma)
    return np.where((d >= lower) & (d <= upper), density, 0.0)


def truncated_normal_ppf(
    w: ArrayLike, mu: ArrayLike, sigma: ArrayLike, lower: float, upper: float
) -> NDArray[np.float64]:
    """Inverse CDF of ``N(mu, sigma^2)`` truncated to ``[lower, upper]``, at ``w`` in [0, 1).

    ``d = mu + sigma Phi^-1(Phi(a) + w (Phi(b) - Phi(a)))`` with ``a = (lower - mu) / sigma``,
    ``b = (upper - mu) / sigma``; evaluated through the upper tail when the probability exceeds
    1/2, so both tails keep full precision. Exact for ``w ~ U[0, 1)``: the result has the truncated
    law. Arrays broadcast.
    """
    w, mu, sigma = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (w, mu, sigma)))
    a = (lower - mu) / sigma
    b = (upper - mu) / sigma
    mass = _mass(a, b)
    p = ndtr(a) + w * mass  # the CDF level, from below
    q = ndtr(-b) + (1.0 - w) * mass  # 1 - p, from above
    with np.errstate(invalid="ignore"):
        x = np.where(p < 0.5, ndtri(p), -ndtri(q))
    return np.clip(mu + sigma * x, lower, upper)


def one_hot(index: ArrayLike, n: int, weight: ArrayLike = 1.0) -> NDArray[np.float64]:
    """``weight[b]`` at column ``index[b]`` of a ``B x n`` table of zeros.

    Example:
        >>> one_hot(np.array([2, 0]), 3).tolist()
        [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
    """
    index = np.asarray(index, dtype=np.int64)
    out = np.zeros((index.size, n))
    out[np.arange(index.size), index] = np.broadcast_to(np.asarray(weight, float), index.shape)
    return out


def _rows(x: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    """``x`` as an ``n x k`` float table (a scalar or a length-``n`` vector becomes ``k = 1``)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        a = np.full((n, 1), float(a))
    elif a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] != n:
        raise ValueError(f"{name}: shape {np.shape(x)}, expected {n} rows")
    return a


@dataclass(frozen=True)
class DistanceLaw:
    """The law of the chosen distance, one row per decision: truncated Normals + uniform + atoms.

    Build one with :meth:`mixture`, :meth:`uniform`, :meth:`point` or :meth:`atoms` rather than
    directly.

    Args:
        bounds_m: ``D = (lo, hi)``.
        normal_weight: ``n x C`` weights ``w_c`` of the truncated Normals.
        normal_centre: ``n x C`` centres ``mu_c`` (metres).
        normal_sigma: ``n x C`` standard deviations ``sigma_c`` (metres, > 0).
        uniform_weight: ``n`` weights ``w_u`` of the uniform law on ``D``.
        atom_value: ``n x A`` point-mass locations ``a`` (metres).
        atom_mass: ``n x A`` masses ``m_a``.
    """

    bounds_m: tuple[float, float]
    normal_weight: NDArray[np.float64]
    normal_centre: NDArray[np.float64]
    normal_sigma: NDArray[np.float64]
    uniform_weight: NDArray[np.float64]
    atom_value: NDArray[np.float64]
    atom_mass: NDArray[np.float64]

    # -- constructors --------------------------------------------------------------------------
    @classmethod
    def mixture(
        cls,
        bounds_m: tuple[float, float],
        weights: ArrayLike,
        centres: ArrayLike,
        sigma: ArrayLike,
        uniform: ArrayLike,
    ) -> DistanceLaw:
        """``sum_c w_c TN(mu_c, sigma_c^2; D) + w_u U(D)``: Eq. 12's law (``n x C`` arrays)."""
        w = np.atleast_2d(np.asarray(weights, dtype=np.float64))
        n = w.shape[0]
        centre = _rows(centres, n, "centres")
        sd = np.broadcast_to(_rows(sigma, n, "sigma"), centre.shape).copy()
        return cls(
            (float(bounds_m[0]), float(bounds_m[1])),
            w,
            centre,
            sd,
            np.asarray(uniform, dtype=np.float64).reshape(n),
            np.zeros((n, 0)),
            np.zeros((n, 0)),
        )

    @classmethod
    def uniform(cls, n: int, bounds_m: tuple[float, float]) -> DistanceLaw:
        """The uniform law on ``D`` for ``n`` rows (the random baseline)."""
        empty = np.zeros((n, 0))
        lo, hi = float(bounds_m[0]), float(bounds_m[1])
        return cls((lo, hi), empty, empty, empty, np.ones(n), empty, empty)

    @classmethod
    def atoms(
        cls, values: ArrayLike, masses: ArrayLike, bounds_m: tuple[float, float]
    ) -> DistanceLaw:
        """Point masses ``masses[i, a]`` at ``values[i, a]`` (``n x A``; each row sums to 1)."""
        m = np.atleast_2d(np.asarray(masses, dtype=np.float64))
        n = m.shape[0]
        v = np.broadcast_to(_rows(values, n, "values"), m.shape).copy()
        empty = np.zeros((n, 0))
        lo, hi = float(bounds_m[0]), float(bounds_m[1])
        return cls((lo, hi), empty, empty, empty, np.zeros(n), v, m)

    @classmethod
    def point(cls, values: ArrayLike, bounds_m: tuple[float, float]) -> DistanceLaw:
        """A deterministic choice: mass 1 at ``values[i]`` (greedy, UCB, the oracle)."""
        v = np.asarray(values, dtype=np.float64).reshape(-1, 1)
        return cls.atoms(v, np.ones_like(v), bounds_m)

    # -- what it says ---------------------------------------------------------------------------
    @property
    def n(self) -> int:
        """The number of rows (decisions)."""
        return int(self.uniform_weight.shape[0])

    @property
    def width(self) -> float:
        """``|D| = hi - lo`` (metres)."""
        return self.bounds_m[1] - self.bounds_m[0]

    @property
    def continuous_mass(self) -> NDArray[np.float64]:
        """``sum_c w_c + w_u`` per row: the probability that the choice has a density."""
        return self.normal_weight.sum(axis=1) + self.uniform_weight

    @property
    def is_deterministic(self) -> NDArray[np.bool_]:
        """Rows whose whole law is one point mass."""
        single = (self.atom_mass == 1.0).sum(axis=1) == 1
        return single & (self.continuous_mass == 0.0)

    def density(self, d: ArrayLike) -> NDArray[np.float64]:
        """The density of the continuous part at ``d`` (``n``, or ``n x m`` for ``d`` ``n x m``).

        ``sum_c w_c TN(d; mu_c, sigma_c, D) + w_u / |D|`` (0 outside ``D``); the atoms add none.
        """
        d = np.asarray(d, dtype=np.float64)
        lo, hi = self.bounds_m
        column = d.ndim == 1
        x = d[:, None] if column else d  # n x m
        out = np.zeros(np.broadcast_shapes(x.shape, (self.n, 1)))
        for c in range(self.normal_weight.shape[1]):  # the Normals first, then the uniform:
            out = out + self.normal_weight[:, c, None] * truncated_normal_pdf(  # Eq. 12's order
                x, self.normal_centre[:, c, None], self.normal_sigma[:, c, None], lo, hi
            )
        out = out + np.where((x >= lo) & (x <= hi), self.uniform_weight[:, None] / self.width, 0.0)
        return out[:, 0] if column else out

    def mass_at(self, d: ArrayLike, atol: float = 1e-9) -> NDArray[np.float64]:
        """``sum_a m_a 1[|a - d| <= atol]`` per row: the probability of exactly ``d[i]``."""
        d = np.asarray(d, dtype=np.float64).reshape(-1, 1)
        return np.where(np.abs(self.atom_value - d) <= atol, self.atom_mass, 0.0).sum(axis=1)

    def expectation(
        self,
        values_at_nodes: ArrayLike,
        nodes: ArrayLike,
        node_weights: ArrayLike,
        values_at_atoms: ArrayLike,
    ) -> NDArray[np.float64]:
        """``E[f(d)]`` per row, from ``f`` at quadrature nodes of ``D`` and at the atoms.

        ``sum_m density(x_m) w_m f(x_m) + sum_a m_a f(a)``.

        Args:
            values_at_nodes: ``n x m`` values ``f(x_m)`` at the quadrature nodes.
            nodes: ``m`` quadrature nodes in ``D``.
            node_weights: ``m`` quadrature weights (summing to ``|D|``).
            values_at_atoms: ``n x A`` values ``f(a)`` at :attr:`atom_value`.
        """
        x = np.broadcast_to(np.asarray(nodes, dtype=np.float64), (self.n, np.size(nodes)))
        weights = self.density(x) * np.asarray(node_weights, dtype=np.float64)[None, :]
        continuous = np.sum(weights * np.asarray(values_at_nodes, dtype=np.float64), axis=1)
        discrete = np.sum(self.atom_mass * np.asarray(values_at_atoms, dtype=np.float64), axis=1)
        return continuous + discrete

    def rows(self, index: int | NDArray[np.integer] | NDArray[np.bool_]) -> DistanceLaw:
        """The law of the rows ``index`` (an integer or boolean index)."""
        return DistanceLaw(
            self.bounds_m,
            self.normal_weight[index],
            self.normal_centre[index],
            self.normal_sigma[index],
            self.uniform_weight[index],
            self.atom_value[index],
            self.atom_mass[index],
        )
