"""The strategy registry and its one label grammar ``name[:key=value,...]``."""

import dataclasses
import inspect
import sys
from pathlib import Path

import pandas as pd
import pytest

import engage.strategies as strategies
from engage.runs.simulation import SimulationConfig, simulate
from engage.strategies import (
    LEARNER_KEYS,
    STRATEGIES,
    LearningStrategy,
    MixedPolicy,
    label_keys,
    learner_from_label,
    make_strategy,
    parse_label,
    strategy_from_label,
)
from engage.strategies.mixed import PAPER_POLICY
from engage.surrogates.presets import LearnerConfig
from engage.system.errors import ConfigError
from engage.world.scenario_file import load_scenario

sys.path.insert(0, str(Path(__file__).parents[1] / "fixtures"))
import make_regression_logs as fixture  # noqa: E402

LEARNING = [name for name, cls in STRATEGIES.items() if issubclass(cls, LearningStrategy)]


def test_public_names_are_the_registrys():
    from engage.strategies import registry

    assert strategies.STRATEGIES is registry.STRATEGIES
    assert strategies.make_strategy is registry.make_strategy
    assert list(STRATEGIES) == [
        "paper-mixed", "decaying-mixed", "ucb", "thompson", "greedy", "random", "oracle"
    ]  # fmt: skip
    with pytest.raises(ConfigError, match="unknown strategy 'nope'; valid strategies: paper-mixed"):
        make_strategy("nope")


# -- parse and format -----------------------------------------------------------------------


@pytest.mark.parametrize("label", [case[0] for case in fixture.cases()])
def test_the_regression_labels_are_canonical_and_build_the_same_learner(label):
    """The fixture's labels (name:preset=…,engine=…,likelihood=…[,position_correlation=…])."""
    parsed = parse_label(label)
    assert parsed.format() == label
    assert parse_label(parsed.format()) == parsed
    settings = next(s for text, _, s in fixture.cases() if text == label)
    expected = LearnerConfig(**settings) if settings else None
    assert parsed.learner() == expected
    assert learner_from_label(label, preset="fitted", engine="exact", likelihood="gaussian") == (
        expected
    ), "every learner key is in the label, so defaults change nothing"


@pytest.mark.parametrize(
    ("text", "canonical"),
    [
        ("ucb", "ucb"),
        ("ucb:beta=srinivas,engine=exact", "ucb:engine=exact,beta=srinivas"),
        ("paper-mixed:position_correlation=0.50,engine=exact", "paper-mixed:engine=exact,"
         "position_correlation=0.5"),
        ("decaying-mixed:decay_sigma_d=true,n_half=200,p_mean=7e-1",
         "decaying-mixed:p_mean=0.7,n_half=200.0,decay_sigma_d=true"),
        ("thompson:min_trials_to_fit=05,refit_every_days=2,n_grid=11",
         "thompson:refit_every_days=2,min_trials_to_fit=5,n_grid=11"),
        ("ucb:beta=4", "ucb:beta=4.0"),
    ],
)  # fmt: skip
def test_format_is_canonical_and_round_trips(text, canonical):
    parsed = parse_label(text)
    assert parsed.text == text and parsed.format() == canonical
    again = parse_label(canonical)
    assert again == parsed and again.options == parsed.options and again.format() == canonical
    assert parse_label("ucb:beta=4") != parse_label("ucb:beta=5")


# -- every key reaches its setting, with its type --------------------------------------------


def _learner(attribute):
    return lambda s: getattr(s.learner, attribute)


def _policy(attribute):
    return lambda s: getattr(s.policy, attribute)


@pytest.mark.parametrize(
    ("label", "read", "expected"),
    [
        ("ucb:preset=paper", _learner("preset"), "paper"),
        ("paper-mixed:preset=fitted", _learner("preset"), "fitted"),
        ("thompson:engine=exact", _learner("engine"), "exact"),
        ("paper-mixed:likelihood=bernoulli", _learner("likelihood"), "bernoulli"),
        ("paper-mixed:engine=exact,position_correlation=0.5", _learner("position_correlation"),
         0.5),
        ("ucb:refit_every_days=3", _learner("refit_every_days"), 3),
        ("ucb:min_trials_to_fit=25", _learner("min_trials_to_fit"), 25),
        ("paper-mixed:noise_variance=1", _learner("noise_variance"), 1.0),
        ("thompson:n_grid=11", lambda s: s.n_grid, 11),
        ("thompson:propensity_draws=2048", lambda s: s.propensity_draws, 2048),
        ("thompson:law_draws=1000", lambda s: s.law_draws, 1000),
        ("thompson:law_seed=3", lambda s: s.law_seed, 3),
        ("paper-mixed:p_mean=0.7", _policy("p_mean"), 0.7),
        ("paper-mixed:p_ci=0.95", _policy("p_ci"), 0.95),
        ("paper-mixed:p_mean_d=0.5", _policy("p_mean_d"), 0.5),
        ("paper-mixed:p_ci_d=0.95", _policy("p_ci_d"), 0.95),
        ("decaying-mixed:sigma_d2=0.09", _policy("sigma_d2"), 0.09),
        ("decaying-mixed:z=1", _policy("z"), 1.0),
        ("decaying-mixed:n_half=200", lambda s: s.n_half, 200.0),
        ("decaying-mixed:power=2", lambda s: s.power, 2.0),
        ("decaying-mixed:decay_sigma_d=true", lambda s: s.decay_sigma_d, True),
        ("decaying-mixed:decay_sigma_d=false", lambda s: s.decay_sigma_d, False),
        ("ucb:beta=2.5", lambda s: s.beta, 2.5),
        ("ucb:beta=srinivas", lambda s: s.beta, "srinivas"),
        ("ucb:beta=srinivas,delta=0.2", lambda s: s.delta, 0.2),
    ],
)  # fmt: skip
def test_every_key_reaches_its_setting_with_its_type(label, read, expected):
    strategy = strategy_from_label(label)
    assert type(strategy) is STRATEGIES[label.partition(":")[0]]
    value = read(strategy)
    assert value == expected and type(value) is type(expected)


def test_every_key_is_tested_above():
    keys = {key for name in STRATEGIES for key in label_keys(name)}
    tested = test_every_key_reaches_its_setting_with_its_type.pytestmark[0].args[1]
    seen = {item.split("=")[0] for label, _, _ in tested for item in label.split(":")[1].split(",")}
    assert keys == seen


def test_policy_keys_change_only_those_fields():
    strategy = strategy_from_label("decaying-mixed:p_mean=0.6,sigma_d2=0.1,n_half=50")
    assert strategy.policy == MixedPolicy(p_mean=0.6, sigma_d2=0.1)
    assert strategy.n_half == 50.0 and strategy.power == 1.0
    assert strategy_from_label("paper-mixed").policy is PAPER_POLICY


def test_the_keys_of_each_strategy_are_its_learners_and_its_constructors():
    """A key is a LearnerConfig field, a MixedPolicy field or a constructor argument."""
    learner_fields = {f.name for f in dataclasses.fields(LearnerConfig)}
    policy_fields = {f.name for f in dataclasses.fields(MixedPolicy)}
    assert set(LEARNER_KEYS) == learner_fields - {"bounds"}
    for name, cls in STRATEGIES.items():
        arguments = {p for klass in cls.__mro__ if "__init__" in vars(klass)
                     for p in inspect.signature(klass.__init__).parameters}  # fmt: skip
        keys = set(label_keys(name))
        if name in LEARNING:
            assert set(LEARNER_KEYS) <= keys and "n_grid" in keys
        else:
            assert keys == set()
        for key in keys - set(LEARNER_KEYS):
            in_policy = key in policy_fields and "policy" in arguments
            assert in_policy or key in arguments, (name, key)


# -- errors: one ConfigError naming the label, the key, the value and what is valid ----------

PAPER_KEYS = (
    "preset, engine, likelihood, position_correlation, refit_every_days, min_trials_to_fit, "
    "noise_variance, n_grid, p_mean, p_ci, p_mean_d, p_ci_d, sigma_d2, z"
)


@pytest.mark.parametrize(
    ("label", "message"),
    [
        ("nope:preset=paper", "strategy 'nope:preset=paper': unknown strategy 'nope'; valid "
         "strategies: paper-mixed, decaying-mixed, ucb, thompson, greedy, random, oracle"),
        ("paper-mixed:colour=red", "strategy 'paper-mixed:colour=red': unknown key 'colour'; "
         f"valid keys for 'paper-mixed': {PAPER_KEYS}"),
        ("ucb:p_mean=0.5", "strategy 'ucb:p_mean=0.5': unknown key 'p_mean'; valid keys for "
         "'ucb': preset, engine, likelihood, position_correlation, refit_every_days, "
         "min_trials_to_fit, noise_variance, n_grid, beta, delta"),
        ("random:preset=paper", "strategy 'random:preset=paper': unknown key 'preset'; 'random' "
         "is a baseline: it has no learner and takes no keys"),
        ("paper-mixed:engine", "strategy 'paper-mixed:engine': 'engine' is not key=value"),
        ("paper-mixed:engine=", "strategy 'paper-mixed:engine=': 'engine=' is not key=value"),
        ("paper-mixed:=exact", "strategy 'paper-mixed:=exact': '=exact' is not key=value"),
        ("paper-mixed:", "strategy 'paper-mixed:': '' is not key=value"),
        ("ucb:engine=exact,", "strategy 'ucb:engine=exact,': '' is not key=value"),
        ("ucb:engine=exact,engine=fast", "strategy 'ucb:engine=exact,engine=fast': key 'engine' "
         "is given twice"),
        ("ucb:refit_every_days=two", "strategy 'ucb:refit_every_days=two': refit_every_days = "
         "'two' is not an integer"),
        ("ucb:n_grid=2.5", "strategy 'ucb:n_grid=2.5': n_grid = '2.5' is not an integer"),
        ("paper-mixed:p_mean=high", "strategy 'paper-mixed:p_mean=high': p_mean = 'high' is not "
         "a finite number"),
        ("paper-mixed:z=nan", "strategy 'paper-mixed:z=nan': z = 'nan' is not a finite number"),
        ("decaying-mixed:decay_sigma_d=yes", "strategy 'decaying-mixed:decay_sigma_d=yes': "
         "decay_sigma_d = 'yes' is not true or false"),
        ("ucb:beta=gp-ucb", "strategy 'ucb:beta=gp-ucb': beta = 'gp-ucb' is not a finite number "
         "or 'srinivas'"),
    ],
)  # fmt: skip
def test_parse_errors(label, message):
    with pytest.raises(ConfigError) as info:
        parse_label(label)
    assert str(info.value) == message


@pytest.mark.parametrize(
    ("label", "message"),
    [
        ("ucb:preset=table-1", "unknown preset 'table-1'; valid presets: paper, fitted"),
        ("ucb:engine=warp", "unknown engine 'warp'; valid engines: exact, fast"),
        ("ucb:likelihood=poisson", "unknown likelihood 'poisson'; valid likelihoods: gaussian, "
         "bernoulli"),
        ("ucb:engine=exact,likelihood=bernoulli", "engine 'exact' with likelihood 'bernoulli': "
         "the Bernoulli learner runs on the fast engine only (valid engine: fast)"),
        ("ucb:position_correlation=0.5", "position_correlation = 0.5 with preset 'fitted': the "
         "shared model keeps fixed hyperparameters (valid preset: paper); fitting its kernel is "
         "not implemented"),
        ("ucb:refit_every_days=0", "refit_every_days = 0: must be an integer >= 1"),
        ("paper-mixed:noise_variance=0", "noise_variance = 0.0: must be a positive number"),
        ("ucb:noise_variance=1", "noise_variance = 1.0 with preset 'fitted': that preset fits its "
         "noise by marginal likelihood (valid preset: paper)"),
        ("paper-mixed:likelihood=bernoulli,noise_variance=1", "noise_variance = 1.0 with "
         "likelihood 'bernoulli': the probit likelihood has no noise variance (valid likelihood: "
         "gaussian)"),
        ("ucb:n_grid=1", "n_grid = 1: must be an integer >= 2 (test distances over D)"),
        ("paper-mixed:p_mean=1.5", "p_mean = 1.5: must be a probability in [0, 1]"),
        ("paper-mixed:p_mean=0.95", "p_mean = 0.95 > p_ci = 0.9: P_ci is cumulative, so it must "
         "be >= P_mean (Table I: 0.8 and 0.9)"),
        ("paper-mixed:sigma_d2=0", "sigma_d2 = 0.0: must be a positive number (a variance, m^2)"),
        ("decaying-mixed:n_half=0", "n_half = 0.0: must be a positive number"),
        ("decaying-mixed:power=-1", "power = -1.0: must be a positive number"),
        ("ucb:beta=-1", "beta = -1.0: must be a number >= 0 or 'srinivas'"),
        ("ucb:beta=srinivas,delta=1.5", "delta = 1.5: must be a number in (0, 1)"),
    ],
)  # fmt: skip
def test_value_errors_at_build_name_the_label(label, message):
    parse_label(label)  # well formed: the value is checked where the setting lives
    with pytest.raises(ConfigError) as info:
        strategy_from_label(label)
    assert str(info.value) == f"strategy {label!r}: {message}"


def test_an_unknown_default_is_refused():
    with pytest.raises(ConfigError, match="unknown learner default 'beta'; valid: preset, engine"):
        strategy_from_label("ucb", beta=2.0)


# -- defaults: label > command line / study > strategy -------------------------------------


def test_defaults_precedence():
    # the strategy's own default preset
    assert learner_from_label("paper-mixed").preset == "paper"
    assert learner_from_label("ucb").preset == "fitted"
    assert learner_from_label("ucb") == LearnerConfig()
    # a default (command line, study) beats the strategy's; None is no default
    assert learner_from_label("paper-mixed", preset="fitted").preset == "fitted"
    assert learner_from_label("paper-mixed", preset=None).preset == "paper"
    assert learner_from_label("ucb", engine="exact", refit_every_days=2) == LearnerConfig(
        engine="exact", refit_every_days=2
    )
    # the label beats the default
    assert learner_from_label("paper-mixed:preset=paper", preset="fitted").preset == "paper"
    learner = learner_from_label("ucb:engine=exact", preset="paper", engine="fast")
    assert (learner.preset, learner.engine, learner.likelihood) == ("paper", "exact", "gaussian")
    # a default that is invalid only with the strategy's own default still names the label
    with pytest.raises(ConfigError, match="strategy 'ucb': position_correlation = 0.5 with preset"):
        learner_from_label("ucb", position_correlation=0.5)


def test_baselines_ignore_learner_defaults():
    assert learner_from_label("random", preset="fitted", engine="exact") is None
    assert type(strategy_from_label("oracle", engine="exact")).__name__ == "OracleStrategy"
    assert not parse_label("random").is_learning and parse_label("ucb").is_learning


def test_a_label_builds_the_same_trial_log_as_the_fixture():
    """The label path reproduces the regression fixture of a shared-model case exactly."""
    label = "ucb:preset=paper,engine=exact,likelihood=gaussian,position_correlation=0.5"
    if fixture.fixture_path() is None:
        pytest.skip(f"no regression fixture for this CPU class ({fixture.platform()})")
    reference = pd.read_parquet(fixture.fixture_path())
    expected = reference[reference["case"] == label].drop(columns="case").reset_index(drop=True)
    got = simulate(load_scenario("paper"), strategy_from_label(label), fixture.CONFIG)
    pd.testing.assert_frame_equal(_plain(got), _plain(expected), check_exact=True)


def _plain(frame):
    kinds = {c: str for c in frame.columns if isinstance(frame[c].dtype, pd.CategoricalDtype)}
    return frame.astype(kinds)


def test_a_label_equals_the_hand_built_strategy(paper_world):
    config = SimulationConfig(n_days=1, n_replicates=1, seed=2)
    label = "decaying-mixed:n_half=50,p_ci=0.85,preset=paper,n_grid=21"
    by_label = simulate(paper_world, strategy_from_label(label), config)
    by_hand = make_strategy(
        "decaying-mixed",
        learner=LearnerConfig(preset="paper"),
        n_grid=21,
        n_half=50.0,
        policy=MixedPolicy(p_ci=0.85),
    )
    pd.testing.assert_frame_equal(by_label, simulate(paper_world, by_hand, config))
