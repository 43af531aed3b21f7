"""GP-UCB: approach where the upper confidence bound is highest (BoTorch ``UpperConfidenceBound``).

Use :class:`UCBStrategy` for a deterministic optimistic learner: at every decision it takes the
(position, distance) on the grid that maximises ``mean + sqrt(beta) sd``. With the default
``beta = 1.96^2`` this is the paper's 95% bound (the ``p_std`` / ``d_std`` candidates of Eqs 8 and
11) used *every* time instead of 10% of the time; with ``beta="srinivas"`` it is GP-UCB with the
schedule of Srinivas et al. (2010), which widens the bound slowly as trials accumulate. It has no
random component, so it explores only where the model is uncertain.

The acquisition value is BoTorch's own
:class:`~botorch.acquisition.analytic.UpperConfidenceBound`, evaluated on the surrogate through
:class:`~engage.surrogates.botorch_model.SurrogateModel` (whose grid fast path answers a distance
grid at one time per replicate from ``predict_grid``).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from botorch.acquisition.analytic import UpperConfidenceBound
from numpy.typing import ArrayLike, NDArray

from engage.paper import Z_95
from engage.strategies.base import Decision
from engage.strategies.grid import (
    DEFAULT_GRID_POINTS,
    LearningStrategy,
    at_position,
    best_position,
)
from engage.strategies.laws import DistanceLaw, one_hot
from engage.surrogates.base import Surrogate
from engage.surrogates.botorch_model import SurrogateModel
from engage.surrogates.presets import LearnerConfig
from engage.system.validation import AnyOf, OneOf, Real, check
from engage.world.scenario import Place

__all__ = ["PAPER_BETA", "UCBStrategy", "srinivas_beta"]

#: ``beta`` of the paper's 95% bound: BoTorch's UCB is ``mean + sqrt(beta) sd``, so ``1.96^2``.
PAPER_BETA = Z_95**2


def srinivas_beta(n_candidates: int, t: ArrayLike, delta: float = 0.1) -> NDArray[np.float64]:
    r"""GP-UCB's ``beta_t`` for a finite domain (Srinivas et al. 2010, Theorem 1).

    ``beta_t = 2 log(|D| t^2 pi^2 / (6 delta))``, with which the regret bound holds with
    probability at least ``1 - delta``.

    Args:
        n_candidates: ``|D|``, the number of candidate points (here ``P x G``).
        t: Round numbers (1-based; here the replicate's trials so far + 1).
        delta: Failure probability in (0, 1).

    Returns:
        ``beta_t`` with the shape of ``t``.

    Example:
        >>> round(float(srinivas_beta(153, 1, delta=0.1)), 4)
        15.6614
    """
    t = np.asarray(t, dtype=np.float64)
    return 2.0 * np.log(n_candidates * t**2 * math.pi**2 / (6.0 * delta))


class UCBStrategy(LearningStrategy):
    r"""Choose the grid point with the highest upper confidence bound ``mean + sqrt(beta) sd``.

    At decision time ``t``, with the candidate set ``{(p, t, d) : p in P, d in x*}``,

    ``UCB(p, d) = mean_p(t, d) + sqrt(beta) sd_p(t, d)``  (BoTorch ``UpperConfidenceBound``),

    the position is ``argmax_p max_d UCB(p, d)`` (at the position-decision time) and the distance
    is ``argmax_d UCB(p, d)`` at the chosen position (at the approach time).

    *Mapping to the paper.* BoTorch multiplies the standard deviation by ``sqrt(beta)``, so the
    paper's 95% bound ``mean + 1.96 sd`` (Eqs 8, 11) is ``beta = 1.96^2 ~ 3.84``
    (:data:`PAPER_BETA`, the default). Emukit or Trieste would write ``beta = 1.96``.

    ``beta="srinivas"`` uses :func:`srinivas_beta` with ``|D| = P x G`` and ``t`` = the replicate's
    trials so far + 1, so ``beta`` grows like ``4 log t`` (about 15.7 at the first trial and 49.6
    after 4800 in the paper scenario with ``delta = 0.1``): much more exploration than the paper's
    bound, as the theory requires.

    The choice is deterministic: each decision is logged with probability 1 (position) and a
    point-mass density ``inf`` (distance), branch ``"ucb"``. Ties go to the first position and
    the smallest distance.

    Args:
        surrogate: The surrogate to learn (copied at each :meth:`start`).
        learner: Preset, engine and refit schedule of the surrogate built when ``surrogate`` is
            ``None`` (default: :attr:`default_preset` on the fast engine).
        n_grid: ``G``, the number of test distances.
        beta: A fixed ``beta >= 0``, or ``"srinivas"`` for the GP-UCB schedule.
        delta: ``delta`` of the Srinivas schedule, in (0, 1).

    Raises:
        ConfigError: An invalid ``beta`` or ``delta`` (here, and again at :meth:`start`).

    Example:
        >>> import numpy as np
        >>> from engage.world.scenario_file import load_scenario
        >>> from engage.surrogates.exact import ExactIncrementalGP
        >>> s = UCBStrategy(ExactIncrementalGP())
        >>> s.start(load_scenario("paper"), n_replicates=1)
        >>> s.observe(np.array([1]), np.array([9.0]), np.array([1.5]), np.array([True]),
        ...           np.array([True]))
        >>> p = s.choose_position(np.array([9.0]), np.zeros((1, 4)))
        >>> d = s.choose_distance(p.value, np.array([9.0]), np.zeros((1, 4)))
        >>> int(p.value[0]), float(d.value[0]), float(d.probability[0]), str(d.branch[0])
        (1, 5.0, inf, 'ucb')
    """

    name = "ucb"
    description = (
        "GP-UCB on the grid: argmax of mean + sqrt(beta) sd (BoTorch UpperConfidenceBound; "
        "beta = 1.96^2 = the paper's 95% bound, or the Srinivas schedule)."
    )

    def __init__(
        self,
        surrogate: Surrogate | None = None,
        *,
        learner: LearnerConfig | None = None,
        n_grid: int = DEFAULT_GRID_POINTS,
        beta: float | str = PAPER_BETA,
        delta: float = 0.1,
    ):
        super().__init__(surrogate, learner=learner, n_grid=n_grid)
        self.beta = beta
        self.delta = delta
        self._check()

    def _check(self) -> None:
        check("beta", self.beta, AnyOf(Real(0), OneOf("srinivas")))
        if self.beta == "srinivas":
            check("delta", self.delta, Real(0, 1, closed="neither"))

    def start(self, scenario: Place, n_replicates: int) -> None:
        """Validate ``beta`` and ``delta`` (raising :class:`ConfigError`); reset the surrogate."""
        self._check()
        super().start(scenario, n_replicates)
        self.model_ = SurrogateModel(self.surrogate_)

    def __getstate__(self) -> dict:
        """The attributes without the BoTorch model, which is rebuilt around the surrogate."""
        state = dict(vars(self))
        state.pop("model_", None)
        return state

    def __setstate__(self, state: dict) -> None:
        """Restore the attributes and rebuild the BoTorch model around the surrogate."""
        self.__dict__.update(state)
        if "surrogate_" in state:
            self.model_ = SurrogateModel(self.surrogate_)

    def beta_values(self, n_trials: ArrayLike) -> NDArray[np.float64]:
        """``beta`` after ``n_trials`` trials (broadcast to its shape)."""
        n = np.asarray(n_trials, dtype=np.float64)
        if self.beta == "srinivas":
            n_candidates = self.scenario_.n_positions * self.grid_.n_points
            return srinivas_beta(n_candidates, n + 1.0, self.delta)
        return np.full(n.shape, float(self.beta))

    def acquisition(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """``UCB(p, d)`` on the grid at each replicate's time, ``B x P x G`` (BoTorch's value).

        The candidates are ``X`` of shape ``G x B x P x 1 x 2`` (t-batch ``G``, model batch
        ``B x P``, ``q = 1``), with one ``beta`` per replicate. Evaluated once per step when the
        position and the distance are chosen at the same time (:meth:`cached`).
        """
        return self.cached("ucb", lambda: self._acquisition(time_h), time_h)

    def _acquisition(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        n_rep, n_pos = self.n_replicates_, self.scenario_.n_positions
        grid = torch.tensor(self.grid_.distances, dtype=torch.float64)  # a copy: it is read-only
        time = torch.as_tensor(np.asarray(time_h, dtype=np.float64))
        X = torch.stack(
            torch.broadcast_tensors(time[None, :, None], grid[:, None, None]), dim=-1
        ).expand(grid.numel(), n_rep, n_pos, 2)[..., None, :]
        # A float64 tensor: BoTorch stores a Python float beta as a float32 buffer, which would
        # round sqrt(beta) to 1.9599999 (and UCB by ~1e-8) before casting it to X's dtype.
        beta = torch.as_tensor(self.beta_values(self.n_trials), dtype=torch.float64)
        beta = beta.reshape(n_rep, 1, 1)
        with torch.no_grad():
            ucb = UpperConfidenceBound(self.model_, beta=beta)(X)  # G x B x P
        return ucb.permute(1, 2, 0).numpy()

    def position_law(self, time_h: NDArray[np.float64]) -> NDArray[np.float64]:
        """Probability 1 at ``argmax_p max_d UCB(p, d)``."""
        return one_hot(best_position(self.acquisition(time_h)), self.scenario_.n_positions)

    def distance_law(self, position: NDArray[np.int64], time_h: NDArray[np.float64]) -> DistanceLaw:
        """A point mass at ``argmax_d UCB(p, d)``."""
        ucb = at_position(self.acquisition(time_h), position)
        return DistanceLaw.point(self.grid_.distances[np.argmax(ucb, axis=-1)], self.grid_.bounds_m)

    def choose_position(self, time_h: NDArray[np.float64], u: NDArray[np.float64]) -> Decision:
        """``argmax_p max_d UCB(p, d)`` at the decision time."""
        self.check_inputs(time_h, u)
        return Decision.constant(best_position(self.acquisition(time_h)), 1.0, "ucb")

    def choose_distance(
        self, position: NDArray[np.int64], time_h: NDArray[np.float64], u: NDArray[np.float64]
    ) -> Decision:
        """``argmax_d UCB(p, d)`` at the chosen position and the approach time."""
        self.check_inputs(time_h, u, position)
        ucb = at_position(self.acquisition(time_h), position)  # B x G
        return Decision.constant(self.grid_.distances[np.argmax(ucb, axis=-1)], np.inf, "ucb")
