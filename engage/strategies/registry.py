"""The strategy registry and the one label grammar used by the CLI, studies, the bench and explorer.

A *strategy label* is a registry name, optionally followed by options::

    name[:key=value,key=value,...]

e.g. ``paper-mixed``, ``paper-mixed:likelihood=bernoulli``,
``paper-mixed:engine=exact,position_correlation=0.5``, ``ucb:preset=fitted,beta=srinivas`` or
``decaying-mixed:n_half=200,p_mean=0.7``. The keys (:func:`label_keys` lists a strategy's):

- **learner** (every learning strategy; :class:`~engage.surrogates.presets.LearnerConfig`):
  ``preset``, ``engine``, ``likelihood``, ``position_correlation``, ``refit_every_days``,
  ``min_trials_to_fit``, ``noise_variance`` (the ``paper`` preset's total noise variance: ``2``
  by default, Eq. 4 read literally; ``1`` is the other reading);
- **grid** (every learning strategy): ``n_grid``;
- **policy** (``paper-mixed``, ``decaying-mixed``; the fields of
  :class:`~engage.strategies.mixed.MixedPolicy`): ``p_mean``, ``p_ci``, ``p_mean_d``, ``p_ci_d``,
  ``sigma_d2``, ``z``;
- **schedule** (``decaying-mixed``): ``n_half``, ``power``, ``decay_sigma_d`` (``true`` |
  ``false``);
- **acquisition** (``ucb``): ``beta`` (a number or ``srinivas``), ``delta``;
- **Monte Carlo** (``thompson``; integers): ``propensity_draws`` (the most posterior draws per
  logged propensity, ``0`` to log ``NaN``), ``law_draws`` and ``law_seed`` (the draws and the
  seed of its laws).

The baselines (``random``, ``oracle``) take no keys. Every value is parsed to its type when the
label is parsed, and checked (with the combinations of preset, engine and likelihood, by
:class:`~engage.surrogates.presets.LearnerConfig`) when the strategy is built; each error is a
:class:`~engage.system.errors.ConfigError` naming the label, the key, the value and what is valid.

:func:`strategy_from_label` turns a label and *defaults* (the command line's ``--preset``,
``--engine``, ``--likelihood``, a study's ``preset``, ``engine``, ``likelihood``) into a strategy;
a key in the label overrides the default, which overrides the strategy's own default (the preset
of ``paper-mixed`` is ``paper``, of the other learners ``fitted``). :meth:`StrategyLabel.format`
writes the canonical label (keys in the order above, values as parsed).

Example:
    >>> label = parse_label("ucb:beta=srinivas,engine=exact")
    >>> label.format()
    'ucb:engine=exact,beta=srinivas'
    >>> learner = learner_from_label("ucb:engine=exact", preset="paper", engine="fast")
    >>> learner.preset, learner.engine
    ('paper', 'exact')
    >>> strategy_from_label("paper-mixed:p_mean=0.7").policy.probabilities("position")
    (0.7, 0.9)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, cast

from engage.strategies.base import Strategy
from engage.strategies.greedy import GreedyStrategy
from engage.strategies.grid import LearningStrategy
from engage.strategies.mixed import PAPER_POLICY, DecayingMixedStrategy, PaperMixedStrategy
from engage.strategies.oracle import OracleStrategy
from engage.strategies.random import RandomStrategy
from engage.strategies.thompson import ThompsonStrategy
from engage.strategies.ucb import UCBStrategy
from engage.surrogates.presets import LearnerConfig
from engage.system.errors import ConfigError

__all__ = [
    "LEARNER_KEYS",
    "STRATEGIES",
    "StrategyLabel",
    "label_keys",
    "learner_from_label",
    "make_strategy",
    "parse_label",
    "strategy_from_label",
]

#: Registry of strategy classes by name, in the order ``engage strategies`` prints them.
STRATEGIES: dict[str, type[Strategy]] = {
    cls.name: cls
    for cls in (
        PaperMixedStrategy,
        DecayingMixedStrategy,
        UCBStrategy,
        ThompsonStrategy,
        GreedyStrategy,
        RandomStrategy,
        OracleStrategy,
    )
}


def make_strategy(name: str, **kwargs) -> Strategy:
    """Build the strategy registered as ``name`` with keyword arguments ``kwargs``.

    Raises:
        ConfigError: ``name`` is not registered (the message lists the valid names).
    """
    return _strategy_class(name)(**kwargs)


def _strategy_class(name: str) -> type[Strategy]:
    if name not in STRATEGIES:
        raise ConfigError(f"unknown strategy {name!r}; valid strategies: {', '.join(STRATEGIES)}")
    return STRATEGIES[name]


# -- value types: text -> value (ValueError if the text is not one) and value -> text -------------


@dataclass(frozen=True)
class _Type:
    """How a key's value is read from and written to a label."""

    valid: str  # what is valid, for error messages
    read: Callable[[str], object]


def _integer(text: str) -> int:
    return int(text)


def _number(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise ValueError(text)
    return value


def _boolean(text: str) -> bool:
    if text not in ("true", "false"):
        raise ValueError(text)
    return text == "true"


def _beta(text: str) -> float | str:
    return text if text == "srinivas" else _number(text)


_CHOICE = _Type("a name", str)
_INTEGER = _Type("an integer", _integer)
_NUMBER = _Type("a finite number", _number)
_BOOLEAN = _Type("true or false", _boolean)


def _write(value: object) -> str:
    """The canonical text of a parsed value (``repr`` of a float: ``0.50`` -> ``0.5``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value) if isinstance(value, float) else str(value)


#: The keys of :class:`~engage.surrogates.presets.LearnerConfig` a label reaches (all those with a
#: plain value; ``bounds`` is a dataclass), in canonical order.
LEARNER_KEYS: tuple[str, ...] = (
    "preset",
    "engine",
    "likelihood",
    "position_correlation",
    "refit_every_days",
    "min_trials_to_fit",
    "noise_variance",
)
_POLICY_KEYS = tuple(f.name for f in dataclasses.fields(PAPER_POLICY))

#: Every key of the grammar and its type, in canonical order.
_TYPES: dict[str, _Type] = {
    "preset": _CHOICE,
    "engine": _CHOICE,
    "likelihood": _CHOICE,
    "position_correlation": _NUMBER,
    "refit_every_days": _INTEGER,
    "min_trials_to_fit": _INTEGER,
    "noise_variance": _NUMBER,
    "n_grid": _INTEGER,
    **dict.fromkeys(_POLICY_KEYS, _NUMBER),
    "n_half": _NUMBER,
    "power": _NUMBER,
    "decay_sigma_d": _BOOLEAN,
    "beta": _Type("a finite number or 'srinivas'", _beta),
    "delta": _NUMBER,
    "propensity_draws": _INTEGER,
    "law_draws": _INTEGER,
    "law_seed": _INTEGER,
}

#: The keys of each learning strategy beyond the learner's (constructor arguments, and the
#: policy's fields for the mixed policies). The baselines have none.
_STRATEGY_KEYS: dict[str, tuple[str, ...]] = {
    "paper-mixed": ("n_grid", *_POLICY_KEYS),
    "decaying-mixed": ("n_grid", *_POLICY_KEYS, "n_half", "power", "decay_sigma_d"),
    "ucb": ("n_grid", "beta", "delta"),
    "thompson": ("n_grid", "propensity_draws", "law_draws", "law_seed"),
}


def label_keys(name: str) -> tuple[str, ...]:
    """The keys a label of strategy ``name`` may carry, in canonical order.

    Example:
        >>> label_keys("ucb")[-3:], label_keys("random")
        (('n_grid', 'beta', 'delta'), ())

    Raises:
        ConfigError: ``name`` is not registered.
    """
    cls = _strategy_class(name)
    if not issubclass(cls, LearningStrategy):
        return ()
    return LEARNER_KEYS + _STRATEGY_KEYS.get(name, ("n_grid",))


@dataclass(frozen=True)
class StrategyLabel:
    """A parsed strategy label: the registry name and its options, typed, in canonical order.

    Build one with :func:`parse_label`; ``text`` is the label as written (kept for messages, not
    compared: two labels that differ only in key order or in how a number is written are equal).

    Args:
        name: The registry name.
        options: ``(key, value)`` pairs, in the order of :func:`label_keys`.
        text: The label as written.
    """

    name: str
    options: tuple[tuple[str, object], ...] = ()
    text: str = dataclasses.field(default="", compare=False)

    def format(self) -> str:
        """The canonical label: ``name`` or ``name:key=value,...`` (keys in canonical order).

        Example:
            >>> parse_label("paper-mixed:position_correlation=0.50,engine=exact").format()
            'paper-mixed:engine=exact,position_correlation=0.5'
        """
        if not self.options:
            return self.name
        return f"{self.name}:" + ",".join(f"{k}={_write(v)}" for k, v in self.options)

    @property
    def is_learning(self) -> bool:
        """Whether the strategy learns (has a learner); ``False`` for the baselines."""
        return issubclass(STRATEGIES[self.name], LearningStrategy)

    def learner(self, **defaults: object) -> LearnerConfig | None:
        """The strategy's learner (``None`` for a baseline, whatever the defaults).

        Args:
            **defaults: Values for keys of :data:`LEARNER_KEYS` that the label does not set
                (``None``: not given); the preset falls back to the strategy's default.

        Raises:
            ConfigError: An unknown default key, or an invalid learner (the message names the
                label).
        """
        unknown = sorted(set(defaults) - set(LEARNER_KEYS))
        if unknown:
            raise ConfigError(
                f"unknown learner default {unknown[0]!r}; valid: {', '.join(LEARNER_KEYS)}"
            )
        if not self.is_learning:
            return None
        settings: dict[str, Any] = {k: v for k, v in defaults.items() if v is not None}
        learning = cast(type[LearningStrategy], STRATEGIES[self.name])  # is_learning: a subclass
        settings.setdefault("preset", learning.default_preset)
        settings |= {k: v for k, v in self.options if k in LEARNER_KEYS}
        with self._context():
            return LearnerConfig(**settings)

    def build(self, **defaults: object) -> Strategy:
        """The strategy, with its learner from the label and ``defaults`` (see :meth:`learner`).

        Raises:
            ConfigError: An invalid value or combination (the message names the label).
        """
        learner = self.learner(**defaults)
        kwargs = {k: v for k, v in self.options if k not in LEARNER_KEYS}
        policy: dict[str, Any] = {k: kwargs.pop(k) for k in _POLICY_KEYS if k in kwargs}
        with self._context():
            if policy:
                kwargs["policy"] = dataclasses.replace(PAPER_POLICY, **policy)
            if learner is not None:
                kwargs["learner"] = learner
            return make_strategy(self.name, **kwargs)

    @contextmanager
    def _context(self) -> Iterator[None]:
        """Re-raise a :class:`ConfigError` with the label in front of its message."""
        try:
            yield
        except ConfigError as err:
            raise ConfigError(f"strategy {self.text or self.format()!r}: {err}") from None


def parse_label(label: str | StrategyLabel) -> StrategyLabel:
    """Parse ``"name[:key=value,...]"``: check the name and the keys, and type the values.

    Example:
        >>> parse_label("decaying-mixed:decay_sigma_d=true,n_half=200").options
        (('n_half', 200.0), ('decay_sigma_d', True))

    Raises:
        ConfigError: An unknown strategy, an item that is not ``key=value``, an unknown or
            repeated key, or a value that is not of the key's type; the message names the label.
    """
    if isinstance(label, StrategyLabel):
        return label
    if not isinstance(label, str):
        raise ConfigError(f"strategy label {label!r}: must be a string 'name[:key=value,...]'")
    name, colon, rest = label.partition(":")
    try:
        keys = label_keys(name)
    except ConfigError as err:
        raise ConfigError(f"strategy {label!r}: {err}") from None
    given: dict[str, object] = {}
    for item in rest.split(",") if colon else ():
        key, equals, text = item.partition("=")
        if not (equals and key and text):
            raise ConfigError(f"strategy {label!r}: {item!r} is not key=value")
        if key not in keys:
            raise ConfigError(f"strategy {label!r}: unknown key {key!r}; {_valid_keys(name)}")
        if key in given:
            raise ConfigError(f"strategy {label!r}: key {key!r} is given twice")
        kind = _TYPES[key]
        try:
            given[key] = kind.read(text)
        except ValueError:
            raise ConfigError(f"strategy {label!r}: {key} = {text!r} is not {kind.valid}") from None
    options = tuple((k, given[k]) for k in keys if k in given)
    return StrategyLabel(name, options, label)


def _valid_keys(name: str) -> str:
    keys = label_keys(name)
    if not keys:
        return f"{name!r} is a baseline: it has no learner and takes no keys"
    return f"valid keys for {name!r}: {', '.join(keys)}"


def learner_from_label(label: str | StrategyLabel, **defaults: object) -> LearnerConfig | None:
    """The learner of ``label`` with ``defaults`` (``None`` for a baseline).

    See :meth:`StrategyLabel.learner`.
    """
    return parse_label(label).learner(**defaults)


def strategy_from_label(label: str | StrategyLabel, **defaults: object) -> Strategy:
    """The strategy of ``label`` with learner ``defaults`` (see :meth:`StrategyLabel.build`).

    Example:
        >>> shared = strategy_from_label("paper-mixed:engine=exact,position_correlation=0.5")
        >>> learner = shared.learner
        >>> learner.preset, learner.engine, learner.position_correlation
        ('paper', 'exact', 0.5)
    """
    return parse_label(label).build(**defaults)
