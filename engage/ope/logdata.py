"""A trial log checked for off-policy evaluation: the propensities, the days, the world.

Use :func:`ope_log` to turn a trial log (a simulated one, ``engage simulate``; or a robot's,
``engage robot export``) into the arrays off-policy evaluation works on. It refuses, naming the
column and the rows, every log that cannot be reweighted:

- no ``position_prob`` / ``distance_density`` / ``day`` column;
- propensities that are missing (NaN: a Thompson log written without Monte-Carlo propensities),
  zero or negative (a logged action must have had a positive probability), or a position
  probability above 1;
- an infinite distance density: the logging policy chose its distances deterministically (UCB,
  greedy, the oracle), so no other distance policy can be evaluated from it;
- a log from another world: positions, times or distances outside the scenario's.

A row whose ``distance_branch`` is in :data:`~engage.strategies.laws.MASS_BRANCHES` (Thompson
sampling) logs the *probability* of its grid distance rather than a density; :class:`OPELog`
keeps a flag per row.

Example:
    >>> import pandas as pd
    >>> from engage.world.scenario_file import load_scenario
    >>> log = pd.DataFrame({
    ...     "day": [1, 2], "time_h": [9.0, 10.0], "position": [1, 3], "distance_m": [1.0, 2.0],
    ...     "success": [True, False], "position_prob": [1 / 3, 1 / 3],
    ...     "distance_density": [0.2, 0.2],
    ... })
    >>> data = ope_log(log, load_scenario("paper"))
    >>> data.position.tolist(), data.reward.tolist(), data.replicates.tolist()
    ([0, 2], [1.0, 0.0], [0])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from engage.runs.logs import validate_log
from engage.strategies.laws import MASS_BRANCHES
from engage.system.errors import LogFormatError
from engage.world.scenario import Place

__all__ = ["OPE_COLUMNS", "OPELog", "ope_log"]

#: Columns off-policy evaluation needs beyond a learner's
#   (:data:`engage.runs.logs.REQUIRED_COLUMNS`).
OPE_COLUMNS = ("day", "position_prob", "distance_density")


@dataclass(frozen=True)
class OPELog:
    """The trials of a log as arrays (``n`` rows, in the log's order within each replicate).

    Args:
        replicate: ``n`` replicate ids (0 for a robot's log).
        day: ``n`` days (1-based).
        time_h: ``n`` approach times (hours).
        position: ``n`` 0-based positions.
        distance_m: ``n`` approach distances (metres).
        reward: ``n`` outcomes as 0.0 / 1.0.
        position_prob: ``n`` logged probabilities of the chosen position.
        distance_density: ``n`` logged densities (or masses, see ``distance_is_mass``).
        distance_is_mass: ``n`` flags: the logged value is the probability of a grid distance.
    """

    replicate: NDArray[np.int64]
    day: NDArray[np.int64]
    time_h: NDArray[np.float64]
    position: NDArray[np.int64]
    distance_m: NDArray[np.float64]
    reward: NDArray[np.float64]
    position_prob: NDArray[np.float64]
    distance_density: NDArray[np.float64]
    distance_is_mass: NDArray[np.bool_]

    @property
    def n(self) -> int:
        """The number of trials."""
        return int(self.day.size)

    @property
    def replicates(self) -> NDArray[np.int64]:
        """The distinct replicate ids, sorted."""
        return np.unique(self.replicate)

    def rows(self, index: NDArray) -> OPELog:
        """The trials ``index`` (a boolean mask or integer index)."""
        return OPELog(**{k: getattr(self, k)[index] for k in self.__dataclass_fields__})


def _rows_text(bad: NDArray[np.bool_], index: pd.Index) -> str:
    rows = index[np.flatnonzero(bad)]
    shown = ", ".join(str(r) for r in rows[:5])
    more = f" and {rows.size - 5} more" if rows.size > 5 else ""
    return f"{rows.size} row(s) ({shown}{more})"


def ope_log(log: pd.DataFrame, scenario: Place, label: str = "log") -> OPELog:
    """Check ``log`` for off-policy evaluation in ``scenario`` and return its arrays.

    Args:
        log: A trial log (columns of :data:`engage.runs.simulation.LOG_COLUMNS`; ``replicate`` and
            ``distance_branch`` are optional).
        scenario: The world the log was gathered in (its positions, ``T`` and ``D`` are checked).
        label: How to name the log in errors (e.g. its path).

    Raises:
        LogFormatError: A missing column, a bad propensity, or a value outside the scenario;
            the message names the column and the rows.
    """
    missing = [c for c in OPE_COLUMNS if c not in log.columns]
    if missing:
        raise LogFormatError(
            f"{label}: missing column(s) {missing}: off-policy evaluation needs the day of each "
            "trial and the logging policy's propensities (position_prob, distance_density), "
            "which `engage simulate` and `engage robot export` write"
        )
    checked = validate_log(
        log, label, scenario.n_positions, scenario.time_bounds_h, scenario.distance_bounds_m
    )
    day = pd.to_numeric(checked["day"], errors="coerce").to_numpy(dtype=float)
    bad = ~np.isfinite(day) | (day < 1) | (day != np.round(day))
    if bad.any():
        raise LogFormatError(
            f"{label}: column day is not a whole number >= 1 in {_rows_text(bad, log.index)}"
        )
    branch = (
        checked["distance_branch"].astype(str).to_numpy()
        if "distance_branch" in checked.columns
        else np.full(len(checked), "")
    )
    is_mass = np.isin(branch, MASS_BRANCHES)
    prob = pd.to_numeric(checked["position_prob"], errors="coerce").to_numpy(dtype=float)
    density = pd.to_numeric(checked["distance_density"], errors="coerce").to_numpy(dtype=float)
    for name, values in (("position_prob", prob), ("distance_density", density)):
        hint = (
            "; Thompson sampling logs propensities only with `thompson:propensity_draws=N`"
            if "thompson" in set(branch)
            else ""
        )
        if np.isnan(values).any():
            raise LogFormatError(
                f"{label}: column {name} is missing (NaN) in "
                f"{_rows_text(np.isnan(values), log.index)}: every trial needs its logging "
                f"propensity{hint}"
            )
        if (values <= 0).any():
            raise LogFormatError(
                f"{label}: column {name} is <= 0 in {_rows_text(values <= 0, log.index)}: a "
                "logged action must have had a positive probability"
            )
    if (prob > 1 + 1e-12).any() or np.isinf(prob).any():
        raise LogFormatError(
            f"{label}: column position_prob is above 1 in {_rows_text(prob > 1, log.index)}: it "
            "is a probability"
        )
    if np.isinf(density).any():
        raise LogFormatError(
            f"{label}: column distance_density is inf (a deterministic distance) in "
            f"{_rows_text(np.isinf(density), log.index)}: a policy that chooses its distances "
            "deterministically (ucb, greedy, oracle) supports no other distance policy; "
            "evaluate from a log of a randomised strategy (paper-mixed, decaying-mixed, random, "
            "thompson with propensities)"
        )
    if (is_mass & (density > 1 + 1e-12)).any():
        raise LogFormatError(
            f"{label}: column distance_density is above 1 in "
            f"{_rows_text(is_mass & (density > 1), log.index)} whose branch logs a probability"
        )
    replicate = (
        pd.to_numeric(checked["replicate"], errors="coerce").to_numpy(dtype=float)
        if "replicate" in checked.columns
        else np.zeros(len(checked))
    )
    if not np.all(np.isfinite(replicate)):
        raise LogFormatError(f"{label}: column replicate has missing values")
    return OPELog(
        replicate=replicate.astype(np.int64),
        day=day.astype(np.int64),
        time_h=checked["time_h"].to_numpy(dtype=float),
        position=checked["position"].to_numpy(dtype=np.int64) - 1,
        distance_m=checked["distance_m"].to_numpy(dtype=float),
        reward=checked["success"].to_numpy(dtype=bool).astype(np.float64),
        position_prob=prob,
        distance_density=density,
        distance_is_mass=is_mass,
    )
