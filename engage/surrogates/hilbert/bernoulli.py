"""A binary-likelihood learner: probit GP classification in the Hilbert basis, updated by ADF.

Use :class:`BernoulliHilbertGP` when outcomes should be modelled as what they are -- Bernoulli
trials with success probability ``Phi(f(t, d))`` -- rather than by the paper's Gaussian regression
on 0/1 (:class:`~engage.surrogates.hilbert.gaussian.HilbertGP`,
:class:`~engage.surrogates.exact.independent.ExactIncrementalGP`). It keeps the batched
:class:`~engage.surrogates.base.Surrogate` interface and a constant cost per trial (``O(M^2)`` per
model, all ``B x P`` models in a few batched torch operations), so every strategy can use it
unchanged. Prefer the Gaussian engines to reproduce the paper, and the exact GP whenever exact
conditioning matters: this learner is an approximation (assumed-density filtering) of a model the
paper did not use.

The model. Per (replicate, position), the latent function is the additive GP of the paper's kernel
(Eq. 2) in the reduced-rank basis of :mod:`engage.surrogates.hilbert.basis` (the same
:class:`~engage.surrogates.hilbert.basis.HilbertBasis`, features and spectral densities):

``f(t, d) = c + phi(t, d)^T w``,  ``w ~ N(0, Lambda)``,  ``P(y = 1 | f) = Phi(f)`` (probit).

The posterior over ``w`` is kept Gaussian, ``N(mu, Sigma)``, and each trial
is absorbed by assumed-density filtering (ADF; Minka 2001; the one-site probit moments of
Rasmussen & Williams 2006, Sec. 3.6): the tilted distribution ``Phi(s f) N(w | mu, Sigma)`` is
replaced by the Gaussian with the same mean and covariance, which in closed form is, with
``m = c + phi^T mu``, ``v = phi^T Sigma phi``, ``s = 2 y - 1``, ``z = s m / sqrt(1 + v)`` and
``r = N(z) / Phi(z)`` (computed as ``exp(log N(z) - log Phi(z))`` with ``log_ndtr``):

``mu <- mu + s r Sigma phi / sqrt(1 + v)``,
``Sigma <- Sigma - kappa Sigma phi phi^T Sigma / (1 + v)``,  ``kappa = r (z + r)`` in ``(0, 1)``.

The covariance step is applied to ``Sigma`` itself or to a square root ``R`` (Potter's form),
as :class:`~engage.surrogates.hilbert.engine.BasisSurrogate` keeps it (``posterior_form``).
ADF is one pass of expectation propagation without the revisits: it depends on the order of the
trials (kept: :meth:`BernoulliHilbertGP.set_hyperparameters` replays them in their original order)
and its posterior is close to, not equal to, the exact one. Measured in predictive probability
(``tests/surrogates/test_bernoulli.py``, 200-300 trials): against the exact posterior (MCMC) max
0.012-0.017, mean 0.004; against GPyTorch's variational probit GP (``BernoulliLikelihood``, all
inputs as inducing points) max 0.006-0.017, mean 0.003-0.006. VI, which sees all trials at once,
is the closer of the two to the exact posterior (max 0.007, mean 0.002).

Predictions are of the *latent* ``f`` (``mean = c + phi^T mu``, ``var = phi^T Sigma phi``), so
strategies act on ``f``: the argmax of the mean is the argmax of the predictive probability (the
probit link is monotone), while upper bounds and Thompson draws on ``f`` are the usual BoTorch
choice for a ``BernoulliLikelihood`` model (its ``posterior`` returns ``f`` too).
:meth:`BernoulliHilbertGP.predict_probability` gives ``P(y = 1) = Phi(m / sqrt(1 + v))``.

Pick it by name with :func:`engage.surrogates.presets.make_surrogate` (``likelihood="bernoulli"``,
preset ``paper`` | ``fitted``, engine ``fast`` only).
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from engage.surrogates.checks import PROBIT_RULE, Trials
from engage.surrogates.hilbert.basis import DTYPE, HALF_LOG_2PI, BasisConfig
from engage.surrogates.hilbert.engine import BasisSurrogate
from engage.surrogates.hilbert.sizing import BasisSpec
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters

__all__ = [
    "BERNOULLI_ENGINES",
    "BERNOULLI_FITTED",
    "BERNOULLI_PAPER",
    "BernoulliHilbertGP",
]

#: Below this ``z`` the moments come from their asymptotic series: ``z + r`` cancels (1 - kappa is
#: 3% off at ``z = -250`` and kappa exceeds 1 near ``z = -1000`` when computed directly).
_TAIL_Z = -40.0

#: Engines available for the Bernoulli likelihood (the exact GP has no probit version).
BERNOULLI_ENGINES = ("fast",)

#: The paper's kernel (Table I: ``l_t = l_d = 1``, ``s_t = s_d = 0.5``) with zero mean: the latent
#: prior is ``N(0, 1)`` everywhere, so the prior success probability is ``Phi(0 / sqrt(2)) = 0.5``.
#: ``noise_variance`` is not used by the probit likelihood (kept at Table I's value).
BERNOULLI_PAPER = PAPER_HYPERPARAMETERS

#: The ``fitted`` preset's fixed hyperparameters: lengthscales at the geometric middle of the
#: fitting bounds (``sqrt(0.5 x 10) ~ 2.24`` h and m, as
#: :data:`~engage.surrogates.presets.FITTED_START`), latent prior sd 1 (``s_t = s_d = 0.5``) and
#: zero mean. ``noise_variance`` is unused (1 is a placeholder). Not refitted: see
#: :meth:`BernoulliHilbertGP._rebuild`.
BERNOULLI_FITTED = GPHyperparameters(
    time_lengthscale_h=5.0**0.5,
    distance_lengthscale_m=5.0**0.5,
    time_outputscale=0.5,
    distance_outputscale=0.5,
    noise_variance=1.0,
    mean_constant=0.0,
)


def _probit_moments(z: Tensor, log_cdf: Tensor) -> tuple[Tensor, Tensor]:
    """``r = N(z) / Phi(z)`` and ``kappa = r (z + r)`` of the probit ADF step, stable for any z.

    ``r = exp(log N(z) - log Phi(z))``; for ``z < -40`` (where ``z + r`` cancels) the Mills-ratio
    series in ``e = 1 / z^2``: ``r = -z (1 + e - 2 e^2 + 10 e^3)``, ``kappa = 1 - e + 6 e^2 -
    50 e^3``. Checked against mpmath for ``z`` from -1e6 to 30: relative error of ``r`` below
    2e-11, absolute error of ``kappa`` below 3e-10. ``kappa`` is clamped to ``[0, 1)``, the range
    of a truncated normal's variance reduction.
    """
    ratio = torch.exp(-0.5 * z * z - HALF_LOG_2PI - log_cdf)
    kappa = ratio * (z + ratio)
    tail = z < _TAIL_Z
    if bool(tail.any()):
        zt = torch.where(tail, z, _TAIL_Z)
        e = 1.0 / (zt * zt)
        ratio = torch.where(tail, -zt * (1.0 + e * (1.0 - e * (2.0 - 10.0 * e))), ratio)
        kappa = torch.where(tail, 1.0 - e * (1.0 - e * (6.0 - 50.0 * e)), kappa)
    return ratio, kappa.clamp(0.0, 1.0 - 1e-15)


class BernoulliHilbertGP(BasisSurrogate):
    """``B x P`` probit GP classifiers in the reduced-rank Hilbert basis, updated online by ADF.

    Per model (see the module docstring) ``f(t, d) = c + phi(t, d)^T w``, ``w ~ N(0, Lambda)``,
    ``P(y = 1 | f) = Phi(f)``. The Gaussian posterior ``N(mu, Sigma)`` absorbs a trial ``(phi,
    y)`` by moment matching: with ``w = Sigma phi``, ``v = phi^T w``, ``m = c + phi^T mu``,
    ``s = 2 y - 1``, ``z = s m / sqrt(1 + v)``, ``r = N(z) / Phi(z)``, ``kappa = r (z + r)`` and
    ``beta = kappa / (1 + v)``:

    ``mu <- mu + w s r / sqrt(1 + v)``,  ``Sigma <- Sigma - beta w w^T``

    (in the root form, ``R <- R - g w a^T`` with ``a = R^T phi``, ``g = beta / (1 + sqrt(1 -
    beta v))``, the same step since ``2 g - g^2 v = beta``): ``O(M^2)`` per trial, batched over
    every active replicate (each one updates the model of the position it chose). The
    sequential predictive log-probabilities ``log Phi(z)`` add up to the ADF approximation of the
    log evidence, :attr:`log_evidence`.

    Predictions (:meth:`predict_grid`, :meth:`joint_grid`, :meth:`predict_points`,
    :meth:`joint_points`, :meth:`sample_grid`) are of the latent ``f``, as for the Gaussian
    engines, so every strategy runs unchanged; :meth:`predict_probability` gives
    ``P(y = 1) = Phi(m / sqrt(1 + v))``.

    Hyperparameters are :class:`~engage.surrogates.base.GPHyperparameters`: lengthscales,
    outputscales and the constant prior mean ``c`` of ``f``. ``noise_variance`` is **not used**
    (the probit likelihood has no noise parameter; its "noise" is the unit variance inside
    ``Phi``); it is stored and returned unchanged. They are not fitted
    (:func:`engage.surrogates.fitting.refit` leaves them).

    Args:
        hyperparameters: Hyperparameters of every model (default: the paper's kernel, zero mean).
        basis: Basis size; default
            :func:`~engage.surrogates.hilbert.basis.basis_for_lengthscales` for the lengthscales,
            computed in :meth:`start`.

    Example:
        >>> import numpy as np
        >>> from engage.surrogates.hilbert.basis import PAPER_BASIS
        >>> gp = BernoulliHilbertGP(basis=PAPER_BASIS)
        >>> gp.start(2, 3, (0.0, 12.0), (0.0, 5.0))
        >>> for _ in range(5):
        ...     gp.observe(np.array([0, 2]), np.array([1.0, 6.0]), np.array([2.0, 3.0]),
        ...                np.array([1.0, 0.0]), np.array([True, True]))
        >>> grid = np.linspace(0.0, 5.0, 51)
        >>> mean, var = gp.predict_grid(np.array([1.0, 6.0]), grid)
        >>> prob = gp.predict_probability(np.array([1.0, 6.0]), grid)
        >>> mean.shape, prob.shape, gp.n_observations.tolist()
        ((2, 3, 51), (2, 3, 51), [[5, 0, 0], [0, 0, 5]])
        >>> bool(prob[0, 0, 20] > 0.8), bool(prob[1, 2, 30] < 0.2), round(float(prob[0, 1, 20]), 6)
        (True, True, 0.5)
    """

    hyperparameter_rule = PROBIT_RULE

    def __init__(
        self,
        hyperparameters: GPHyperparameters = BERNOULLI_PAPER,
        basis: BasisConfig | BasisSpec | None = None,
    ) -> None:
        super().__init__(hyperparameters, basis)

    # -- lifecycle -------------------------------------------------------------------------

    def _start(self) -> None:
        """Create empty models (the prior) for ``n_replicates x n_positions``."""
        self._start_basis()
        self._reset_to_prior()

    def _reset_to_prior(self) -> None:
        self._set_prior()
        self.log_evidence_ = torch.zeros(self.hp_.shape[0], dtype=DTYPE)

    @property
    def log_evidence(self) -> NDArray[np.float64]:
        """ADF log evidence ``sum_i log Phi(z_i)`` of each model's trials in order, ``B x P``.

        The sum of the sequential predictive log-probabilities ``log P(y_i | y_1 .. y_i-1)`` under
        the ADF posteriors: the quantity a hyperparameter fit of this model would maximise.
        """
        return self.log_evidence_.reshape(self._started()).numpy().copy()

    # -- learning ----------------------------------------------------------------------------

    def _observe(self, trials: Trials) -> None:
        """Absorb trial ``(time_h[b], distance_m[b]) -> y[b]`` into model ``(b, position[b])``.

        One ADF step per active replicate (class docstring), all in a few batched operations.
        """
        flat, t, d, yv = self._log_trials(trials)
        self._adf_step(flat, t, d, yv, update_grids=True)

    def _adf_step(
        self,
        flat: NDArray[np.int64],
        t: NDArray[np.float64],
        d: NDArray[np.float64],
        yv: NDArray[np.float64],
        *,
        update_grids: bool,
    ) -> None:
        """One ADF step for each of the models ``flat`` (distinct), batched.

        ``kappa = r (z + r) / (1 + v)`` and ``step = s r / sqrt(1 + v)``
        (:meth:`~engage.surrogates.hilbert.engine.BasisSurrogate._rank_one_step`).
        """
        idx = torch.from_numpy(flat)
        phi = self._features(t, d)
        sign = torch.from_numpy(2.0 * yv - 1.0)
        c = self.hp_[:, 5].index_select(0, idx)
        mean_f = c + (phi * self.mean_.index_select(0, idx)).sum(-1)
        log_cdfs: list[Tensor] = []

        def moments(v: Tensor) -> tuple[Tensor, Tensor]:
            sd = torch.sqrt(1.0 + v)
            z = sign * mean_f / sd
            log_cdf = torch.special.log_ndtr(z)
            ratio, kappa = _probit_moments(z, log_cdf)
            log_cdfs.append(log_cdf)
            return kappa / (1.0 + v), sign * ratio / sd

        w, beta = self._rank_one_step(idx, phi, moments)
        self.log_evidence_.index_add_(0, idx, log_cdfs[0])
        if update_grids:
            self._update_grids(idx, w, beta)

    def _replay(self) -> None:
        """Rebuild every posterior from the prior by ADF over the stored trials, in order.

        Step ``j`` absorbs the ``j``-th trial of every model that has one (models are independent,
        so this is each model's own order): ``max n`` batched steps of ``O(K M^2)``.
        """
        self._reset_to_prior()
        if self._log:
            flat, t, d, yv = self._trial_log()
            order = np.argsort(flat, kind="stable")
            _, starts, counts = np.unique(flat[order], return_index=True, return_counts=True)
            rank = np.arange(len(flat)) - np.repeat(starts, counts)  # index within its model
            by_step = order[np.argsort(rank, kind="stable")]
            step_sizes = np.bincount(rank)
            bounds = np.concatenate([[0], np.cumsum(step_sizes)])
            for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
                rows = by_step[lo:hi]
                self._adf_step(flat[rows], t[rows], d[rows], yv[rows], update_grids=False)
        self._rebuild_grids()

    def _rebuild(self) -> None:
        """Re-run ADF over every model's trials in their order, under the current ``hp_``.

        Costs a replay of the whole history (``O(n M^2)`` per model), unlike the Gaussian
        engine's ``O(M^3)`` rebuild from sufficient statistics: ADF has none. Hyperparameters are
        not fitted (:func:`engage.surrogates.fitting.refit` leaves this engine unchanged): the
        natural objective would be :attr:`log_evidence`, and each evaluation at new
        hyperparameters would be such a replay.
        """
        self._replay()

    # -- prediction ----------------------------------------------------------------------------

    def predict_probability(
        self, time_h: NDArray[np.float64], distances_m: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Predictive success probability ``P(y = 1) = Phi(m / sqrt(1 + v))``, ``B x P x G``.

        The probit likelihood integrated against the latent ``N(m, v)`` of :meth:`predict_grid`.
        """
        mean, var = self._grid_moments(*self._checked_grid(time_h, distances_m))
        return torch.special.ndtr(mean / torch.sqrt(1.0 + var)).numpy()
