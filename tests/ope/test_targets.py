"""fit_target: a strategy fitted on a log's first days exactly as a run would have, then frozen."""

from __future__ import annotations

import numpy as np
import pytest

from engage.ope.logdata import ope_log
from engage.ope.targets import batch_columns, fit_target
from engage.system.errors import ConfigError


def test_the_target_learns_exactly_the_trials_of_days_up_to_d(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    target = fit_target("greedy:preset=paper,engine=exact", paper_world, data, fit_days=2)
    seen = target.strategy.surrogate_.n_observations  # B x P
    early = mixed_log[mixed_log.day <= 2]
    expected = early.groupby(["replicate", "position"]).size().unstack(fill_value=0).to_numpy()
    np.testing.assert_array_equal(seen, expected)
    x, y = target.strategy.surrogate_.training_data(1, 0)
    rows = early[(early.replicate == 1) & (early.position == 1)]
    np.testing.assert_array_equal(x[:, 0], rows.time_h)  # in the log's order
    np.testing.assert_array_equal(y, rows.success.astype(float))


def test_fit_days_zero_is_the_prior_and_the_target_stays_frozen(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    target = fit_target("ucb", paper_world, data, fit_days=0)
    assert int(np.asarray(target.strategy.surrogate_.n_observations).sum()) == 0
    fitted = fit_target("paper-mixed", paper_world, data, fit_days=3)
    t = np.full(3, 9.5)
    before = fitted.position_law(t)
    for _ in range(3):  # asking for laws never teaches it anything
        fitted.distance_law(np.array([0, 1, 2]), t)
        fitted.position_law(t + 1)
    np.testing.assert_array_equal(fitted.position_law(t), before)
    assert fitted.label == "paper-mixed" and fitted.fit_days == 3 and not fitted.deterministic
    assert fit_target("oracle", paper_world, data, 1).deterministic


def test_a_fitted_preset_is_refitted_at_each_day_end(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    target = fit_target("greedy:min_trials_to_fit=1", paper_world, data, fit_days=2)
    assert [day for day, _ in target.strategy.hyperparameter_history_] == [1, 2]


def test_batch_columns_pads_each_replicate_in_log_order(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    index, active = batch_columns(data, np.array([2, 0]), data.day == 4)
    for b, r in enumerate([2, 0]):
        rows = np.flatnonzero((data.replicate == r) & (data.day == 4))
        np.testing.assert_array_equal(index[b, active[b]], rows)
        assert active[b, : rows.size].all() and not active[b, rows.size :].any()


def test_bad_arguments(mixed_log, paper_world):
    data = ope_log(mixed_log, paper_world)
    with pytest.raises(ConfigError, match="fit_days = -1"):
        fit_target("greedy", paper_world, data, fit_days=-1)
    with pytest.raises(ConfigError, match="unknown strategy 'nope'"):
        fit_target("nope", paper_world, data, fit_days=1)


def test_as_strategy_decides_like_the_target_and_keeps_its_batch(mixed_log, paper_world):
    target = fit_target("paper-mixed", paper_world, ope_log(mixed_log, paper_world), 2)
    frozen = target.as_strategy()
    frozen.start(paper_world, 3)  # keeps the fitted state
    t = np.full(3, 8.0)
    np.testing.assert_array_equal(frozen.position_law(t), target.position_law(t))
    u = np.random.default_rng(0).random((3, frozen.n_uniforms))
    assert frozen.choose_position(t, u).value.shape == (3,)
    with pytest.raises(ConfigError, match="fitted for 3"):
        frozen.start(paper_world, 2)
