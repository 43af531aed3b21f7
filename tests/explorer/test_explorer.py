"""The explorer behind notebook 00: lazy cached runs, per-day snapshots, one figure, the widget."""

import numpy as np
import pytest
from matplotlib.figure import Figure

import engage.explorer.session as explore
from engage.analysis.inspection import surrogate_from_log
from engage.explorer.session import LEARNING_STRATEGIES, Explorer
from engage.explorer.widget import widgets
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import make_strategy
from engage.surrogates import LearnerConfig, make_surrogate
from engage.system.errors import ConfigError

N_DAYS = 2


@pytest.fixture()
def explorer(paper_world):
    return Explorer(paper_world, n_days=N_DAYS, seed=3, n_time=9, n_distance=11, n_decisions=13)


def test_learning_strategies_are_the_ones_with_a_model():
    assert LEARNING_STRATEGIES == ("paper-mixed", "decaying-mixed", "ucb", "thompson", "greedy")


@pytest.mark.parametrize(("day", "time_h"), [(0, 1.0), (N_DAYS, 8.5)])
def test_show_draws_surfaces_bands_and_decisions(explorer, paper_world, day, time_h):
    fig = explorer.show("paper-mixed", "paper", day, time_h)
    assert isinstance(fig, Figure)
    n = paper_world.n_positions
    # n surfaces, their colour bar, n bands along distance, the position and distance strips
    assert len(fig.axes) == 2 * n + 3
    surfaces, bands, colorbar = fig.axes[:n], fig.axes[n : 2 * n], fig.axes[2 * n]
    position_strip, distance_strip = fig.axes[2 * n + 1 :]
    assert colorbar.get_ylabel() == "posterior mean"
    for k, ax in enumerate(surfaces):
        assert ax.get_title().startswith(f"{k + 1}: {paper_world.positions[k].name}")
        # the time-of-day line
        assert any(list(line.get_xdata()) == [time_h, time_h] for line in ax.lines)
    if day == 0:
        assert all("(0 trials)" in ax.get_title() for ax in surfaces)
    for ax in bands:
        assert f"t = {time_h:.2f} h" in ax.get_title()
        labels = [line.get_label() for line in ax.lines]
        assert "learned mean" in labels and "ground truth" in labels
        assert ax.get_ylim() == (-0.5, 1.5)
    assert position_strip.get_ylabel() == "Position"
    assert distance_strip.get_ylabel() == "Distance (m)"
    assert f"after day {day} of {N_DAYS}" in fig._suptitle.get_text()
    chosen = explorer.decision_at("paper-mixed", "paper", day, time_h)
    assert f"waits at position {chosen['position']}" in fig._suptitle.get_text()
    assert 1 <= chosen["position"] <= n
    assert 0.0 <= chosen["distance_m"] <= 5.0


def test_runs_are_simulated_once_and_cached(explorer, monkeypatch):
    calls = []
    real = explore.simulate

    def counting(*args, **kwargs):
        calls.append(args[1].name)
        return real(*args, **kwargs)

    monkeypatch.setattr(explore, "simulate", counting)
    first = explorer.run("paper-mixed", "paper")
    explorer.show("paper-mixed", "paper", 1, 3.0)
    explorer.show("paper-mixed", "paper", 2, 9.0)
    assert explorer.run("paper-mixed", "paper") is first
    assert calls == ["paper-mixed"]
    assert list(explorer.runs) == [("paper-mixed", "paper", 3, N_DAYS)]
    explorer.n_days = 1  # a new key: a new run, the old one kept
    assert len(explorer.run("paper-mixed", "paper").snapshots) == 2
    assert calls == ["paper-mixed", "paper-mixed"]
    assert len(explorer.runs) == 2


def test_the_run_is_the_plain_simulation_and_snapshots_are_the_model_as_of_each_day(
    explorer, paper_world
):
    run = explorer.run("paper-mixed", "paper")
    assert len(run.snapshots) == N_DAYS + 1
    # recording the days changes nothing: same log, same final model as a plain simulate
    strategy = make_strategy("paper-mixed", learner=LearnerConfig(preset="paper", engine="fast"))
    log = simulate(paper_world, strategy, SimulationConfig(n_days=N_DAYS, n_replicates=1, seed=3))
    assert run.log.equals(log)
    d = np.linspace(0.0, 5.0, 11)
    t = np.array([6.0])
    final, _ = run.snapshots[-1].surrogate_.predict_grid(t, d)
    np.testing.assert_allclose(final, strategy.surrogate_.predict_grid(t, d)[0], atol=1e-10)
    # the model after day k is the one learned from the trials of days 1..k
    for day, snapshot in enumerate(run.snapshots):
        seen = log[log["day"] <= day]
        assert int(snapshot.surrogate_.n_observations.sum()) == len(seen)
        if day == 0:
            continue
        rebuilt = surrogate_from_log(seen, paper_world, make_surrogate("paper", "fast"))
        np.testing.assert_allclose(
            snapshot.surrogate_.predict_grid(t, d)[0], rebuilt.predict_grid(t, d)[0], atol=1e-8
        )


def test_fitted_preset_keeps_each_days_hyperparameters(explorer):
    run = explorer.run("ucb", "fitted")
    traces = [s.surrogate_.hyperparameters()[0][0] for s in run.snapshots]
    assert traces[0] != traces[-1]  # refitted after day N_DAYS
    fig = explorer.show("ucb", "fitted", 1, 10.0)
    assert len(fig.axes) == 9


def test_run_builds_the_strategy_through_the_registry(explorer, monkeypatch):
    """The explorer's preset and engine reach the strategy as the registry's defaults."""
    built = []
    real = explore.strategy_from_label

    def recording(label, **defaults):
        built.append((label, defaults))
        return real(label, **defaults)

    monkeypatch.setattr(explore, "strategy_from_label", recording)
    run = explorer.run("ucb", "paper")
    assert built == [("ucb", {"preset": "paper", "engine": explorer.engine})]
    learner = run.snapshots[0].learner_
    assert (learner.preset, learner.engine) == ("paper", explorer.engine)


def test_bad_choices_are_config_errors(explorer):
    with pytest.raises(ConfigError, match="not a learning strategy"):
        explorer.run("random", "paper")
    with pytest.raises(ConfigError, match="valid presets"):
        explorer.run("paper-mixed", "table-1")
    with pytest.raises(ConfigError, match="day"):
        explorer.show("paper-mixed", "paper", N_DAYS + 1, 3.0)
    with pytest.raises(ConfigError, match="time_h"):
        explorer.show("paper-mixed", "paper", 1, 12.5)


def test_widget_builds_draws_and_redraws(explorer):
    import ipywidgets

    w = widgets(explorer, day=1, time_h=3.0)
    assert isinstance(w, ipywidgets.VBox)
    assert list(w.strategy.options) == list(LEARNING_STRATEGIES)
    assert list(w.preset.options) == ["paper", "fitted"]
    assert isinstance(w.day, ipywidgets.IntSlider) and (w.day.min, w.day.max) == (0, N_DAYS)
    assert isinstance(w.time_h, ipywidgets.FloatSlider)
    assert (w.time_h.min, w.time_h.max) == (0.0, 12.0)
    assert (w.day.value, w.time_h.value) == (1, 3.0)
    # building it simulated the run and drew the first figure
    first = bytes(w.image.value)
    assert first.startswith(b"\x89PNG") and w.status.value.startswith("drawn in")
    assert w.progress.value == N_DAYS and len(explorer._views) == 1
    w.day.value = 2  # moving a slider redraws
    assert len(explorer._views) == 2 and bytes(w.image.value) != first
    w.time_h.value = 9.0
    assert w.status.value.startswith("drawn in")
    w.strategy.value = "thompson"  # a new run, simulated on demand
    assert ("thompson", "paper", 3, N_DAYS) in explorer.runs


def test_widget_shows_errors_in_its_status_line(explorer):
    w = widgets(explorer, day=1)
    explorer.n_days = 1  # the slider still allows day 2: the explorer refuses it
    w.day.value = 2
    assert "day = 2" in w.status.value
