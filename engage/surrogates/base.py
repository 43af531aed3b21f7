"""The surrogate interface: per-position GPs over (time of day, distance), batched over replicates.

A surrogate is the robot's knowledge (paper Sec. III-B): for each of ``B`` independent replicates
and each of ``P`` positions, a Gaussian process ``f(t, d)`` with the paper's additive kernel
(Eq. 2, each part an RBF as Eq. 4)

``k((t, d), (t', d')) = s_t exp(-(t - t')^2 / (2 l_t^2)) + s_d exp(-(d - d')^2 / (2 l_d^2))``

plus Gaussian observation noise ``sigma^2``, and a constant prior mean ``c``. Outcomes ``y`` are the
0/1 results of approaches. Predictions are Eqs 5-6:

``mean(x*) = c + K* (K + sigma^2 I)^-1 (y - c)``,  ``var(x*) = K** - K* (K + sigma^2 I)^-1 K*^T``

(the variance of the latent ``f``, without the noise term).

Every implementation keeps this interface so strategies can use any of them:

- :meth:`Surrogate.start` -- fresh, empty models for ``B`` replicates x ``P`` positions;
- :meth:`Surrogate.observe` -- add one trial per active replicate (at its chosen position),
  incrementally;
- :meth:`Surrogate.predict_grid` -- marginal mean and variance on a distance grid at each
  replicate's current time, for every position: what the paper's policy (Eqs 7-12) needs;
- :meth:`Surrogate.joint_grid` -- the joint covariance over that grid, for Thompson sampling.

Hyperparameters live in :class:`GPHyperparameters`; :data:`PAPER_HYPERPARAMETERS` is Table I.

Which class to build on:

- :class:`Surrogate` -- the interface alone. Implement it directly for a test double or a wrapper
  that answers the four calls itself (``tests/strategies/conftest.py``'s stub does).
- :class:`CheckedSurrogate` -- the base of every engine: its public methods check their inputs
  once, with one error contract (:mod:`engage.surrogates.checks`), and then call the engine's
  ``_start`` / ``_observe`` / ``_predict_grid`` / ``_joint_grid`` / ``_predict_points`` /
  ``_joint_points`` / ``_set_hyperparameters`` on checked arrays.
- :class:`WeightSpaceSampler` -- an optional ability: surrogates that can draw joint posterior
  samples on a grid from ``M`` standard normals per model (the Hilbert engines); Thompson sampling
  tests for it with ``isinstance``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engage.surrogates import checks
from engage.surrogates.hyperparameters import (
    GPHyperparameters,
)
from engage.system.validation import Integer, Pair, Real, check

__all__ = [
    "Moments",
    "CheckedSurrogate",
    "Surrogate",
    "WeightSpaceSampler",
]

FloatArray = checks.FloatArray
#: ``(mean, variance)`` or ``(mean, covariance)`` of a prediction.
Moments = tuple[FloatArray, FloatArray]


class Surrogate(ABC):
    """``B x P`` independent GPs over ``x = (time_h, distance_m)``.

    Subclasses store their configuration in ``__init__`` and create state in :meth:`start`.
    """

    @abstractmethod
    def start(
        self,
        n_replicates: int,
        n_positions: int,
        time_bounds_h: tuple[float, float],
        distance_bounds_m: tuple[float, float],
    ) -> None:
        """Create empty models (the GP prior) for every replicate and position."""

    @abstractmethod
    def observe(
        self,
        position: NDArray[np.int64],
        time_h: NDArray[np.float64],
        distance_m: NDArray[np.float64],
        y: NDArray[np.float64],
        active: NDArray[np.bool_],
    ) -> None:
        """Add trial ``(time_h[b], distance_m[b]) -> y[b]`` to model ``(b, position[b])``.

        Args:
            position: ``B`` 0-based positions.
            time_h: ``B`` times (hours).
            distance_m: ``B`` distances (metres).
            y: ``B`` outcomes in {0, 1}.
            active: ``B`` booleans; inactive replicates are left unchanged.
        """

    @abstractmethod
    def predict_grid(
        self, time_h: NDArray[np.float64], distances_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean and latent variance at ``(time_h[b], distances_m[g])`` for every position.

        Args:
            time_h: ``B`` times (hours), one per replicate.
            distances_m: ``G`` test distances (metres), shared.

        Returns:
            ``(mean, variance)``, each ``B x P x G``.
        """

    @abstractmethod
    def joint_grid(
        self, time_h: NDArray[np.float64], distances_m: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Posterior mean (``B x P x G``) and joint covariance (``B x P x G x G``) on the grid."""

    @abstractmethod
    def predict_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Marginal posterior mean and latent variance at arbitrary points of every model.

        Args:
            x: ``B x P x n x 2`` points ``(time_h, distance_m)``; model ``(b, p)`` is evaluated at
                ``x[b, p]``.

        Returns:
            ``(mean, variance)``, each ``B x P x n``.
        """

    @abstractmethod
    def joint_points(
        self, x: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Joint posterior at arbitrary points: mean ``B x P x q``, covariance ``B x P x q x q``."""

    @abstractmethod
    def hyperparameters(self) -> list[list[GPHyperparameters]]:
        """Current hyperparameters, ``[replicate][position]``."""

    @abstractmethod
    def set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        """Replace every model's hyperparameters (``[replicate][position]``), keeping its data.

        The posterior is recomputed from the stored trials (the one place where a surrogate may
        refactorise: after a hyperparameter refit).
        """

    @abstractmethod
    def training_data(
        self, replicate: int, position: int
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The trials of model ``(replicate, position)``: inputs ``n x 2`` and outcomes ``n``."""

    @property
    @abstractmethod
    def n_observations(self) -> NDArray[np.int64]:
        """Number of trials seen by each model, ``B x P``."""


class CheckedSurrogate(Surrogate):
    """A :class:`Surrogate` whose public methods check their inputs, then call the engine.

    Every engine derives from it, so every engine accepts and rejects the same inputs and raises
    the same errors (:class:`~engage.system.errors.ConfigError` for counts, bounds and
    hyperparameters, :class:`~engage.system.errors.InputDataError` for trials and test points; both
    are ``ValueError`` subclasses, and each message names the field, the value and what is valid).
    An engine implements the hooks, which receive checked ``float64`` arrays:

    - ``_start()``, after :meth:`start` has checked and stored the counts and the domain;
    - ``_observe(trials)`` with a :class:`~engage.surrogates.checks.Trials` of the active
      replicates (never empty);
    - ``_predict_grid(t, d)``, ``_joint_grid(t, d)``, ``_predict_points(x)``,
      ``_joint_points(x)``;
    - ``_set_hyperparameters(hyperparameters)`` (nested lists, each entry valid for the engine).

    Class attributes:
        hyperparameter_rule: Which fields must be positive or non-negative for this engine.
        predicts_outside_domain: ``True`` if test points may lie outside the start's bounds (the
            exact engines: the kernel is defined everywhere); ``False`` if they must lie inside
            (the Hilbert basis only represents the functions on its box).

    Attributes:
        initial_hyperparameters: The hyperparameters every model starts from.
        time_bounds_h_: The time domain given to :meth:`start`.
        distance_bounds_m_: The distance domain given to :meth:`start`.
    """

    hyperparameter_rule: checks.HyperparameterRule = checks.POSITIVE_RULE
    predicts_outside_domain: bool = False

    initial_hyperparameters: GPHyperparameters

    # -- lifecycle -------------------------------------------------------------------------

    def start(
        self,
        n_replicates: int,
        n_positions: int,
        time_bounds_h: tuple[float, float],
        distance_bounds_m: tuple[float, float],
    ) -> None:
        """Create empty models (the GP prior) for every replicate and position.

        Raises:
            ConfigError: A count is not a positive integer, a domain is not a finite
                ``lower < upper``, or the initial hyperparameters are invalid for the engine.
        """
        n_rep = check("n_replicates", n_replicates, Integer(1))
        n_pos = check("n_positions", n_positions, Integer(1))
        time_bounds = check("time_bounds_h", time_bounds_h, Pair(Real()))
        distance_bounds = check("distance_bounds_m", distance_bounds_m, Pair(Real()))
        checks.check_hyperparameters(
            self.initial_hyperparameters, "initial_hyperparameters", self.hyperparameter_rule
        )
        self._shape = (n_rep, n_pos)
        self.time_bounds_h_ = time_bounds
        self.distance_bounds_m_ = distance_bounds
        try:
            self._start()
        except BaseException:
            del self._shape  # not started: a failed start leaves no half-built models in use
            raise

    @property
    def n_replicates(self) -> int:
        """``B``, the number of replicates (after :meth:`start`)."""
        return self._started()[0]

    @property
    def n_positions(self) -> int:
        """``P``, the number of positions (after :meth:`start`)."""
        return self._started()[1]

    def _started(self) -> tuple[int, int]:
        try:
            return self._shape
        except AttributeError:
            raise RuntimeError(
                f"{type(self).__name__}: call start() before using the model"
            ) from None

    # -- learning --------------------------------------------------------------------------

    def observe(
        self,
        position: ArrayLike,
        time_h: ArrayLike,
        distance_m: ArrayLike,
        y: ArrayLike,
        active: ArrayLike,
    ) -> None:
        """Add trial ``(time_h[b], distance_m[b]) -> y[b]`` to model ``(b, position[b])``.

        Only replicates with ``active[b]`` are checked and updated. All are checked before any
        model changes, so a bad value leaves the surrogate as it was.

        Args:
            position: ``B`` 0-based positions.
            time_h: ``B`` times (hours), within ``time_bounds_h``.
            distance_m: ``B`` distances (metres), within ``distance_bounds_m``.
            y: ``B`` outcomes, each 0 or 1.
            active: ``B`` booleans.

        Raises:
            InputDataError: An array is not ``(B,)``, or an active entry is NaN or infinite,
                outside the domain, a position out of range, or an outcome other than 0/1; the
                message names it.
        """
        n_rep, n_pos = self._started()
        trials = checks.check_trials(
            position,
            time_h,
            distance_m,
            y,
            active,
            n_rep,
            n_pos,
            self.time_bounds_h_,
            self.distance_bounds_m_,
        )
        if trials is not None:
            self._observe(trials)

    # -- predictions -----------------------------------------------------------------------

    def _prediction_domain(
        self,
    ) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        if self.predicts_outside_domain:
            return None, None
        return self.time_bounds_h_, self.distance_bounds_m_

    def _checked_grid(self, time_h: ArrayLike, distances_m: ArrayLike) -> Moments:
        """``(time_h, distances_m)`` as checked ``float64`` arrays ``B`` and ``G``."""
        return checks.check_grid(
            time_h, distances_m, self._started()[0], *self._prediction_domain()
        )

    def _checked_points(self, x: ArrayLike) -> FloatArray:
        """``x`` as a checked ``float64`` array ``B x P x n x 2``."""
        return checks.check_points(x, self._started(), *self._prediction_domain())

    def predict_grid(self, time_h: ArrayLike, distances_m: ArrayLike) -> Moments:
        """Posterior mean and latent variance at ``(time_h[b], distances_m[g])``, ``B x P x G``.

        Raises:
            InputDataError: ``time_h`` is not ``(B,)``, ``distances_m`` not ``(G,)``, or a value
                is not finite (or, for the Hilbert engines, outside the domain).
        """
        return self._predict_grid(*self._checked_grid(time_h, distances_m))

    def joint_grid(self, time_h: ArrayLike, distances_m: ArrayLike) -> Moments:
        """Posterior mean (``B x P x G``) and joint covariance (``B x P x G x G``) on the grid.

        Raises:
            InputDataError: As :meth:`predict_grid`.
        """
        return self._joint_grid(*self._checked_grid(time_h, distances_m))

    def predict_points(self, x: ArrayLike) -> Moments:
        """Marginal posterior mean and latent variance at ``x`` (``B x P x n x 2``).

        Raises:
            InputDataError: ``x`` is not ``B x P x n x 2``, or a value is not finite (or, for the
                Hilbert engines, outside the domain).
        """
        return self._predict_points(self._checked_points(x))

    def joint_points(self, x: ArrayLike) -> Moments:
        """Joint posterior at ``x`` (``B x P x q x 2``): mean ``B x P x q``, cov ``B x P x q x q``.

        Raises:
            InputDataError: As :meth:`predict_points`.
        """
        return self._joint_points(self._checked_points(x))

    # -- hyperparameters and data ----------------------------------------------------------

    def set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        """Replace every model's hyperparameters (``[replicate][position]``), keeping its data.

        Raises:
            ConfigError: The nesting is not ``B x P``, or an entry is not a valid
                :class:`GPHyperparameters` for the engine (nothing changes).
        """
        checks.check_hyperparameter_grid(hyperparameters, self._started(), self.hyperparameter_rule)
        self._set_hyperparameters(hyperparameters)

    def training_data(self, replicate: int, position: int) -> Moments:
        """The trials of model ``(replicate, position)``, in order: ``x`` ``n x 2``, ``y`` ``n``.

        Raises:
            InputDataError: ``(replicate, position)`` is out of range.
        """
        checks.check_model_index(replicate, position, self._started())
        return self._training_data(int(replicate), int(position))

    # -- the engine's hooks ----------------------------------------------------------------

    @abstractmethod
    def _start(self) -> None:
        """Create the engine's empty models for :attr:`n_replicates` x :attr:`n_positions`.

        Called by :meth:`start` once the counts, the domain (``time_bounds_h_``,
        ``distance_bounds_m_``) and the initial hyperparameters are checked and stored.
        """

    @abstractmethod
    def _observe(self, trials: checks.Trials) -> None:
        """Absorb the checked trials of the active replicates."""

    @abstractmethod
    def _predict_grid(self, t: FloatArray, d: FloatArray) -> Moments:
        """:meth:`predict_grid` on checked inputs."""

    @abstractmethod
    def _joint_grid(self, t: FloatArray, d: FloatArray) -> Moments:
        """:meth:`joint_grid` on checked inputs."""

    @abstractmethod
    def _predict_points(self, x: FloatArray) -> Moments:
        """:meth:`predict_points` on checked inputs."""

    @abstractmethod
    def _joint_points(self, x: FloatArray) -> Moments:
        """:meth:`joint_points` on checked inputs."""

    @abstractmethod
    def _set_hyperparameters(self, hyperparameters: list[list[GPHyperparameters]]) -> None:
        """:meth:`set_hyperparameters` on checked hyperparameters."""

    @abstractmethod
    def _training_data(self, replicate: int, position: int) -> Moments:
        """:meth:`training_data` for a checked model index."""


class WeightSpaceSampler(ABC):
    """The ability to draw joint posterior samples on a grid in weight space.

    A surrogate with a finite basis of ``M`` features per model draws
    ``f = c + Phi_g (mu + R z)`` from ``M`` standard normals per model, instead of factorising
    the ``G x G`` grid covariance. :class:`~engage.strategies.thompson.ThompsonStrategy` tests
    for this ability with ``isinstance`` and then supplies ``z``.
    """

    @property
    @abstractmethod
    def n_features(self) -> int:
        """``M``, the number of standard normals per model of one draw."""

    @abstractmethod
    def sample_grid(
        self, time_h: ArrayLike, distances_m: ArrayLike, z: ArrayLike
    ) -> NDArray[np.float64]:
        """Joint posterior draws ``... x B x P x G`` of ``f``, from normals ``... x B x P x M``."""

    def keep_square_root(self) -> None:  # noqa: B027 -- optional: a no-op unless overridden
        """Keep whatever makes :meth:`sample_grid` cheap every step (a square root ``R``).

        A sampler that draws at every step calls this once, before ``start``; the draws are the
        same law either way. The default does nothing.
        """
