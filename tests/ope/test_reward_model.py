"""The cross-fitted reward model: folds by day, no model sees its own fold."""

from __future__ import annotations

import numpy as np
import pytest

from engage.ope.logdata import ope_log
from engage.ope.reward_model import CrossFitRewardModel
from engage.surrogates import LearnerConfig
from engage.system.errors import ConfigError


def test_no_fold_model_sees_its_fold(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    model = CrossFitRewardModel(data, paper_world, 1, n_folds=3, learner=LearnerConfig("paper"))
    assert model.fold_of_day(np.array([1, 2, 3, 4])).tolist() == [-1, 0, 1, 2]
    seen = np.asarray(model.surrogate_.n_observations).reshape(3, 3, -1).sum(axis=2)
    for b, r in enumerate(data.replicates):
        days = data.day[data.replicate == r]
        for fold in range(3):
            assert seen[b, fold] == np.sum(model.fold_of_day(days) != fold)


def test_means_are_probabilities_and_follow_the_fold(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    model = CrossFitRewardModel(data, paper_world, 2, n_folds=2)
    grid = np.linspace(0, 5, 11)
    a = model.mean(np.full(3, 9.0), np.array([3, 3, 3]), grid)
    b = model.mean(np.full(3, 9.0), np.array([4, 4, 4]), grid)
    assert a.shape == (3, 3, 11) and ((a >= 0) & (a <= 1)).all()
    assert not np.allclose(a, b)  # two folds, two models
    np.testing.assert_array_equal(model.mean(np.full(3, 9.0), np.array([1, 1, 1]), grid), a)
    with pytest.raises(ConfigError, match="n_folds = 0"):
        CrossFitRewardModel(data, paper_world, 2, n_folds=0)
