"""Input checks shared by every engine: one error contract for data and configuration.

Counts, domains and other single arguments are checked by :func:`engage.system.validation.check`;
these functions check what is particular to a surrogate's data. Use them at every public entry
point of a surrogate (they are called by
:class:`~engage.surrogates.base.CheckedSurrogate`, so an engine gets them by deriving from it).
Each raises one of engage's own errors, both ``ValueError`` subclasses:

- :class:`~engage.system.errors.ConfigError` for what configures a model: counts, domains,
  hyperparameters;
- :class:`~engage.system.errors.InputDataError` for data: trials, test points, model indices.

Every message names the field, shows the offending value (``nan``, ``12.5``, not
``np.float64(12.5)``) and says what would be valid, e.g.
``time_h[1] = 13.0 (replicate 1) must be finite and in [0.0, 12.0]``. The checks are vectorised:
a call costs a few NumPy passes over its arrays, whatever the number of replicates.

Example:
    >>> import numpy as np
    >>> check_correlation(1.5)
    Traceback (most recent call last):
    ...
    engage.system.errors.ConfigError: position_correlation = 1.5: must be a number in [0, 1] ...
    >>> trials = check_trials(
    ...     np.array([0, 1]), np.array([1.0, 2.0]), np.array([0.5, 1.5]), np.array([1.0, 0.0]),
    ...     np.array([True, False]), 2, 2, (0.0, 12.0), (0.0, 5.0))
    >>> trials.replicate.tolist(), trials.position.tolist()
    ([0], [0])
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from engage.surrogates.hyperparameters import HYPERPARAMETER_FIELDS, GPHyperparameters
from engage.system.errors import ConfigError, InputDataError
from engage.system.validation import Real, check, show

__all__ = [
    "EXACT_RULE",
    "POSITIVE_RULE",
    "PROBIT_RULE",
    "HyperparameterRule",
    "Trials",
    "check_correlation",
    "check_grid",
    "check_hyperparameter_grid",
    "check_hyperparameter_rows",
    "check_hyperparameters",
    "check_model_index",
    "check_points",
    "check_trials",
]

FloatArray = NDArray[np.float64]
Bounds = tuple[float, float]


# -- configuration ---------------------------------------------------------------------------


def check_correlation(value: object) -> float:
    """``value`` as a float if it is a number in ``[0, 1]``, else :class:`ConfigError`.

    The ``position_correlation`` ``rho`` of the shared model across positions.
    """
    return check(
        "position_correlation",
        value,
        Real(0, 1),
        why=" (0: independent positions, 1: position ignored)",
    )


@dataclass(frozen=True)
class HyperparameterRule:
    """Which hyperparameters an engine needs positive, non-negative, or not all zero.

    Every field must be finite. Engines differ in the rest: the exact GP accepts a zero
    outputscale or noise (the kernel matrix stays positive definite while their sum is
    positive); the Hilbert engines work on logs, so theirs must be positive; the probit
    likelihood does not use the noise variance.

    Args:
        positive: Fields that must be ``> 0``.
        nonnegative: Fields that must be ``>= 0``.
        not_all_zero: Fields whose sum must be ``> 0``.
    """

    positive: tuple[str, ...]
    nonnegative: tuple[str, ...] = ()
    not_all_zero: tuple[str, ...] = ()


_LENGTHSCALES = ("time_lengthscale_h", "distance_lengthscale_m")
_OUTPUTSCALES = ("time_outputscale", "distance_outputscale")

#: The exact engines: lengthscales > 0, outputscales and noise >= 0, not all three 0.
EXACT_RULE = HyperparameterRule(
    positive=_LENGTHSCALES,
    nonnegative=(*_OUTPUTSCALES, "noise_variance"),
    not_all_zero=(*_OUTPUTSCALES, "noise_variance"),
)
#: The Gaussian Hilbert engine (works on logs): lengthscales, outputscales and noise > 0.
POSITIVE_RULE = HyperparameterRule(positive=(*_LENGTHSCALES, *_OUTPUTSCALES, "noise_variance"))
#: The probit engine: lengthscales and outputscales > 0; the noise variance is unused.
PROBIT_RULE = HyperparameterRule(positive=(*_LENGTHSCALES, *_OUTPUTSCALES))


def check_hyperparameters(
    hyperparameters: object, where: str, rule: HyperparameterRule
) -> GPHyperparameters:
    """``hyperparameters`` if it is a :class:`GPHyperparameters` valid under ``rule``.

    Args:
        hyperparameters: The value to check.
        where: How the message names it, e.g. ``"hyperparameters[0][1]"``.
        rule: What the engine needs.

    Returns:
        ``hyperparameters``.

    Raises:
        ConfigError: It is not a :class:`GPHyperparameters`, a field is not finite, or a field
            breaks ``rule``; the message names the field.

    Example:
        >>> from engage.surrogates.hyperparameters import GPHyperparameters
        >>> check_hyperparameters(GPHyperparameters(noise_variance=0.0), "hp", POSITIVE_RULE)
        Traceback (most recent call last):
        ...
        engage.system.errors.ConfigError: hp.noise_variance = 0.0 must be > 0
    """
    if not isinstance(hyperparameters, GPHyperparameters):
        raise ConfigError(f"{where} = {hyperparameters!r} must be a GPHyperparameters")
    for name in HYPERPARAMETER_FIELDS:
        value = getattr(hyperparameters, name)
        if not math.isfinite(value):
            raise ConfigError(f"{where}.{name} = {show(value)} must be finite")
        if name in rule.positive and not value > 0.0:
            raise ConfigError(f"{where}.{name} = {show(value)} must be > 0")
        if name in rule.nonnegative and not value >= 0.0:
            raise ConfigError(f"{where}.{name} = {show(value)} must be >= 0")
    if rule.not_all_zero and sum(getattr(hyperparameters, n) for n in rule.not_all_zero) <= 0.0:
        raise ConfigError(
            f"{where} = {hyperparameters!r}: {', '.join(rule.not_all_zero)} cannot all be 0"
        )
    return hyperparameters


def check_hyperparameter_rows(rows: ArrayLike, where: str, rule: HyperparameterRule) -> None:
    """Check ``K x 6`` hyperparameter rows (columns :data:`HYPERPARAMETER_FIELDS`) under ``rule``.

    Vectorised; the message names the first invalid row as ``where[k]`` and its field.

    Raises:
        ConfigError: A row is invalid.
    """
    values = np.asarray(rows, dtype=np.float64).reshape(-1, len(HYPERPARAMETER_FIELDS))
    column = {name: j for j, name in enumerate(HYPERPARAMETER_FIELDS)}
    ok = np.isfinite(values).all(-1)
    for name in rule.positive:
        ok &= values[:, column[name]] > 0.0
    for name in rule.nonnegative:
        ok &= values[:, column[name]] >= 0.0
    if rule.not_all_zero:
        ok &= values[:, [column[n] for n in rule.not_all_zero]].sum(-1) > 0.0
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        row = GPHyperparameters(**dict(zip(HYPERPARAMETER_FIELDS, values[k].tolist(), strict=True)))
        check_hyperparameters(row, f"{where}[{k}]", rule)


def check_hyperparameter_grid(
    hyperparameters: object, shape: tuple[int, int], rule: HyperparameterRule
) -> None:
    """Check ``[replicate][position]`` nested lists of hyperparameters for ``B x P`` models.

    Raises:
        ConfigError: The nesting is not ``B x P``, or an entry is invalid under ``rule``.
    """
    n_rep, n_pos = shape
    nested: Any = hyperparameters  # any object: a wrong nesting raises TypeError, caught here
    try:
        ok = len(nested) == n_rep and all(len(row) == n_pos for row in nested)
    except TypeError:
        ok = False
    if not ok:
        raise ConfigError(
            f"hyperparameters must be [replicate][position] nested lists of shape "
            f"{n_rep} x {n_pos} (B x P)"
        )
    for b, row in enumerate(nested):
        for p, hp in enumerate(row):
            check_hyperparameters(hp, f"hyperparameters[{b}][{p}]", rule)


# -- data ------------------------------------------------------------------------------------


class Trials(NamedTuple):
    """The checked trials of one ``observe`` call: one entry per *active* replicate, in order.

    Args:
        replicate: Replicate indices ``b`` (increasing).
        position: Their positions, ``int64``.
        time_h: Their times, ``float64``.
        distance_m: Their distances, ``float64``.
        y: Their outcomes, ``float64`` 0 or 1.
    """

    replicate: NDArray[np.int64]
    position: NDArray[np.int64]
    time_h: FloatArray
    distance_m: FloatArray
    y: FloatArray


def _check_inside(name: str, values: FloatArray, bounds: Bounds, rows: NDArray) -> None:
    ok = np.isfinite(values) & (values >= bounds[0]) & (values <= bounds[1])
    if not np.all(ok):
        k = np.flatnonzero(~ok)[0]
        raise InputDataError(
            f"{name}[{rows[k]}] = {show(values[k])} (replicate {rows[k]}) must be finite and in "
            f"[{bounds[0]}, {bounds[1]}]"
        )


def check_trials(
    position: ArrayLike,
    time_h: ArrayLike,
    distance_m: ArrayLike,
    y: ArrayLike,
    active: ArrayLike,
    n_replicates: int,
    n_positions: int,
    time_bounds: Bounds,
    distance_bounds: Bounds,
) -> Trials | None:
    """Check one ``observe`` call; the active replicates' trials, or ``None`` if none is active.

    Only active entries are checked (an inactive replicate's values may be anything).

    Raises:
        InputDataError: An array is not ``(B,)``, or an active position is not an integer in
            ``[0, P - 1]``, a time or distance is not finite or outside its domain, or an outcome
            is not 0 or 1.
    """
    arrays = {}
    for name, value in (
        ("position", position),
        ("time_h", time_h),
        ("distance_m", distance_m),
        ("y", y),
        ("active", active),
    ):
        arr = np.asarray(value)
        if arr.shape != (n_replicates,):
            raise InputDataError(
                f"{name} has shape {arr.shape}; expected ({n_replicates},) (one per replicate)"
            )
        arrays[name] = arr
    rows = np.flatnonzero(arrays["active"].astype(bool))
    if rows.size == 0:
        return None
    raw_position = arrays["position"][rows]
    try:
        pos = raw_position.astype(np.float64)
    except (TypeError, ValueError):
        pos = np.full(rows.size, np.nan)
    t = arrays["time_h"][rows].astype(np.float64)
    d = arrays["distance_m"][rows].astype(np.float64)
    yv = arrays["y"][rows].astype(np.float64)
    ok = np.isfinite(pos) & (pos >= 0) & (pos < n_positions) & (pos == np.floor(pos))
    if not np.all(ok):
        k = np.flatnonzero(~ok)[0]
        raise InputDataError(
            f"position[{rows[k]}] = {show(raw_position[k])} (replicate {rows[k]}) must be an "
            f"integer in [0, {n_positions - 1}]"
        )
    _check_inside("time_h", t, time_bounds, rows)
    _check_inside("distance_m", d, distance_bounds, rows)
    binary = (yv == 0.0) | (yv == 1.0)
    if not np.all(binary):
        k = np.flatnonzero(~binary)[0]
        raise InputDataError(f"y[{rows[k]}] = {show(yv[k])} (replicate {rows[k]}) must be 0 or 1")
    return Trials(rows, pos.astype(np.int64), t, d, yv)


def check_grid(
    time_h: ArrayLike,
    distances_m: ArrayLike,
    n_replicates: int,
    time_bounds: Bounds | None = None,
    distance_bounds: Bounds | None = None,
) -> tuple[FloatArray, FloatArray]:
    """``(time_h, distances_m)`` as ``float64`` copies ``B`` and ``G``, checked.

    Args:
        time_h: One time per replicate.
        distances_m: The grid, shared.
        n_replicates: ``B``.
        time_bounds: If given, times must lie inside; else they need only be finite.
        distance_bounds: Likewise for the grid.

    Raises:
        InputDataError: A shape is wrong, or a value is not finite (or outside its bounds).
    """
    t = np.array(time_h, dtype=np.float64)
    d = np.array(distances_m, dtype=np.float64)
    if t.shape != (n_replicates,):
        raise InputDataError(
            f"time_h has shape {t.shape}; expected ({n_replicates},) (one time per replicate)"
        )
    if d.ndim != 1 or d.size == 0:
        raise InputDataError(f"distances_m has shape {d.shape}; expected (G,) with G >= 1")
    for name, values, bounds in (("time_h", t, time_bounds), ("distances_m", d, distance_bounds)):
        low, high = (-math.inf, math.inf) if bounds is None else bounds
        ok = np.isfinite(values) & (values >= low) & (values <= high)
        if not ok.all():
            k = np.flatnonzero(~ok)[0]
            where = "finite" if bounds is None else f"finite and in [{low}, {high}]"
            raise InputDataError(f"{name}[{k}] = {show(values[k])} must be {where}")
    return t, d


def check_points(
    x: ArrayLike,
    shape: tuple[int, int],
    time_bounds: Bounds | None = None,
    distance_bounds: Bounds | None = None,
) -> FloatArray:
    """``x`` as a ``float64`` copy ``B x P x n x 2``, checked (bounds as :func:`check_grid`).

    Raises:
        InputDataError: The shape is wrong, or a value is not finite (or outside its bounds).
    """
    points = np.array(x, dtype=np.float64)
    if points.ndim != 4 or points.shape[:2] != shape or points.shape[-1] != 2:
        raise InputDataError(f"x has shape {points.shape}; expected ({shape[0]}, {shape[1]}, n, 2)")
    for col, name, bounds in ((0, "time_h", time_bounds), (1, "distance_m", distance_bounds)):
        low, high = (-math.inf, math.inf) if bounds is None else bounds
        values = points[..., col]
        ok = np.isfinite(values) & (values >= low) & (values <= high)
        if not ok.all():
            bad = np.argwhere(~ok)[0]
            where = "finite" if bounds is None else f"finite and in [{low}, {high}]"
            raise InputDataError(
                f"x[{', '.join(map(str, bad))}, {col}] = {show(values[tuple(bad)])} ({name}, "
                f"replicate {bad[0]}) must be {where}"
            )
    return points


def check_model_index(replicate: object, position: object, shape: tuple[int, int]) -> None:
    """Raise :class:`InputDataError` unless ``0 <= replicate < B`` and ``0 <= position < P``."""
    n_rep, n_pos = shape
    try:
        ok = (
            int(replicate) == replicate  # type: ignore[call-overload]
            and int(position) == position  # type: ignore[call-overload]
            and 0 <= int(replicate) < n_rep  # type: ignore[call-overload]
            and 0 <= int(position) < n_pos  # type: ignore[call-overload]
        )
    except (TypeError, ValueError, OverflowError):
        ok = False
    if not ok:
        raise InputDataError(
            f"(replicate, position) = ({show(replicate)}, {show(position)}) must lie in "
            f"[0, {n_rep - 1}] x [0, {n_pos - 1}]"
        )
