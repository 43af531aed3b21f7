"""The doubly robust estimator's reward model: a GP per fold, fitted on everything but the fold.

Use :class:`CrossFitRewardModel` for ``q_hat(k, t, d)``, the success probability the direct method
and the doubly robust estimator (:func:`engage.ope.estimators.doubly_robust`) lean on. The
evaluation days (``> D``) are dealt into ``K`` folds (day ``D + 1 + j`` into fold ``j mod K``); the
model a trial is scored with is fitted on every other trial of its log -- the days ``<= D`` and the
other folds -- and never on its own fold, so its residual ``r - q_hat`` is not fitted to the noise
it is meant to correct (cross-fitting, Chernozhukov et al. 2018). Each model is engage's own
surrogate (the fast engine by default, the ``fitted`` preset: marginal-likelihood hyperparameters,
refitted once on the fold's data); its posterior mean is clipped to ``[0, 1]``.

All logs and folds are one batch of ``B x K`` surrogate rows.

Example:
    >>> from engage.world.scenario_file import load_scenario
    >>> from engage.ope.logdata import ope_log
    >>> from engage.runs.simulation import SimulationConfig, simulate
    >>> from engage.strategies import RandomStrategy
    >>> world = load_scenario("paper")
    >>> log = ope_log(simulate(world, RandomStrategy(), SimulationConfig(n_days=4)), world)
    >>> model = CrossFitRewardModel(log, world, fit_days=2, n_folds=2)
    >>> model.fold_of_day(np.array([1, 2, 3, 4, 5])).tolist()
    [-1, -1, 0, 1, 0]
    >>> q = model.mean(np.array([9.0]), np.array([3]), np.linspace(0.0, 5.0, 6))
    >>> q.shape, bool(((q >= 0) & (q <= 1)).all())
    ((1, 3, 6), True)
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from engage.ope.logdata import OPELog
from engage.ope.targets import batch_columns
from engage.surrogates import LearnerConfig
from engage.system.threads import single_threaded
from engage.system.validation import Integer, check
from engage.world.scenario import Place

__all__ = ["DEFAULT_FOLDS", "CrossFitRewardModel"]

#: Folds of the evaluation days.
DEFAULT_FOLDS = 5


class CrossFitRewardModel:
    """``K`` reward GPs per log, each fitted on the log without one fold of evaluation days.

    Args:
        data: The logs.
        scenario: Their world.
        fit_days: ``D``; days ``> D`` are the evaluation days dealt into folds.
        n_folds: ``K >= 1`` (with ``K = 1`` the model of the evaluation days is fitted on days
            ``<= D`` only).
        replicates: Which logs, in batch order (default: all, sorted).
        learner: The surrogate (default: the ``fitted`` preset on the fast engine).

    Raises:
        ConfigError: ``n_folds`` is not an integer >= 1.
    """

    def __init__(
        self,
        data: OPELog,
        scenario: Place,
        fit_days: int,
        n_folds: int = DEFAULT_FOLDS,
        replicates: NDArray[np.int64] | None = None,
        learner: LearnerConfig | None = None,
    ):
        self.fit_days = int(fit_days)
        self.n_folds = check("n_folds", n_folds, Integer(1))
        self.replicates = data.replicates if replicates is None else np.asarray(replicates)
        self.learner = learner if learner is not None else LearnerConfig(preset="fitted")
        n, k = len(self.replicates), self.n_folds
        surrogate = self.learner.make_surrogate()
        with single_threaded():
            surrogate.start(n * k, scenario.n_positions, scenario.time_bounds_h,
                            scenario.distance_bounds_m)  # fmt: skip
            index, active = batch_columns(data, self.replicates, np.ones(data.n, dtype=bool))
            folds = np.arange(k)
            for column in range(index.shape[1]):
                rows, on = index[:, column], active[:, column]
                fold = self.fold_of_day(data.day[rows])
                keep = (on[:, None] & (fold[:, None] != folds[None, :])).ravel()
                surrogate.observe(
                    np.repeat(data.position[rows], k),
                    np.repeat(data.time_h[rows], k),
                    np.repeat(data.distance_m[rows], k),
                    np.repeat(data.reward[rows], k),
                    keep,
                )
            if self.learner.preset == "fitted":
                self.learner.refit(surrogate)
        self.surrogate_ = surrogate

    def fold_of_day(self, day: NDArray[np.int64]) -> NDArray[np.int64]:
        """Each day's fold: ``(day - D - 1) mod K`` for evaluation days, -1 for days ``<= D``."""
        day = np.asarray(day, dtype=np.int64)
        return np.where(day > self.fit_days, (day - self.fit_days - 1) % self.n_folds, -1)

    def mean(
        self,
        time_h: NDArray[np.float64],
        day: NDArray[np.int64],
        distances_m: NDArray[np.float64],
        clip: bool = True,
    ) -> NDArray[np.float64]:
        """``q_hat`` of each log's model for ``day``'s fold at ``time_h``, ``B x P x G``.

        Clipped to ``[0, 1]`` unless ``clip`` is false (derivatives want the smooth GP mean, not
        the kinks of a clip). A day ``<= D`` (in no fold) is scored with fold 0's model.
        """
        n, k = len(self.replicates), self.n_folds
        fold = np.maximum(self.fold_of_day(day), 0)
        mean, _ = self.surrogate_.predict_grid(
            np.repeat(np.asarray(time_h, dtype=float), k), np.asarray(distances_m, float)
        )
        mean = mean.reshape(n, k, *mean.shape[1:])[np.arange(n), fold]
        return np.clip(mean, 0.0, 1.0) if clip else mean
