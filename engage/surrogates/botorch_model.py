"""BoTorch compatibility: any engage surrogate as a BoTorch ``Model``.

Use :class:`SurrogateModel` to run BoTorch acquisition functions (``UpperConfidenceBound``,
``MaxPosteriorSampling``, ...) unchanged on engage's fast engines. The wrapped surrogate holds
``B x P`` independent GPs (replicates x positions); the BoTorch model therefore has
``batch_shape = (B, P)`` and one output. Following BoTorch's broadcasting convention, ``X`` of
shape ``(*t_batch, B, P, q, 2)`` evaluates model ``(b, p)`` at ``X[..., b, p, :, :]`` and returns a
posterior over ``(*t_batch, B, P, q, 1)``. Columns of ``X`` are ``(time_h, distance_m)``.

For ``q = 1`` (analytic acquisitions over a candidate set) all ``t_batch`` points are evaluated in
one call: when ``X`` (``G x B x P x 1 x 2``) is a distance grid at one time per replicate -- what
engage's strategies ask -- by :meth:`~engage.surrogates.base.Surrogate.predict_grid` (``O(n^2 +
nG)`` per model for the exact engine), otherwise by
:meth:`~engage.surrogates.base.Surrogate.predict_points`; both give the same numbers. For
``q > 1`` the joint covariance comes from :meth:`~engage.surrogates.base.Surrogate.joint_points`.

The posterior is of the latent ``f`` (``observation_noise=False``), as BoTorch's GP models give.
"""

from __future__ import annotations

import numpy as np
import torch
from botorch.models.model import Model
from botorch.posteriors.gpytorch import GPyTorchPosterior
from gpytorch.distributions import MultivariateNormal
from linear_operator import to_linear_operator
from linear_operator.operators import DiagLinearOperator
from torch import Tensor

from engage.surrogates.base import Surrogate
from engage.system.errors import InputDataError

__all__ = ["SurrogateModel"]


class SurrogateModel(Model):
    """A BoTorch ``Model`` view of an engage surrogate (no copy; it follows the surrogate's data).

    Args:
        surrogate: A started surrogate with ``B`` replicates and ``P`` positions.

    Example:
        >>> import numpy as np, torch
        >>> from botorch.acquisition.analytic import UpperConfidenceBound
        >>> from engage.surrogates.exact import ExactIncrementalGP
        >>> gp = ExactIncrementalGP()
        >>> gp.start(1, 3, (0.0, 12.0), (0.0, 5.0))
        >>> model = SurrogateModel(gp)
        >>> X = torch.tensor([3.0, 2.0], dtype=torch.float64).expand(4, 1, 3, 1, 2)
        >>> UpperConfidenceBound(model, beta=1.96**2)(X).shape  # prior: 0 + 1.96 * 1
        torch.Size([4, 1, 3])
    """

    def __init__(self, surrogate: Surrogate) -> None:
        super().__init__()
        self.surrogate = surrogate

    @property
    def num_outputs(self) -> int:
        """One output: the success surface ``f(t, d)``."""
        return 1

    @property
    def batch_shape(self) -> torch.Size:
        """``(B, P)``: replicates x positions."""
        n = self.surrogate.n_observations
        return torch.Size(n.shape)

    def posterior(
        self,
        X: Tensor,
        output_indices: list[int] | None = None,
        observation_noise: bool | Tensor = False,
        posterior_transform=None,
    ) -> GPyTorchPosterior:
        """Posterior of the latent ``f`` at ``X`` (``*t_batch x B x P x q x 2``).

        Args:
            X: Points; leading dimensions broadcast against ``(B, P)``.
            output_indices: Must be ``None`` or ``[0]``.
            observation_noise: Must be ``False`` (engage surrogates give the latent posterior).
            posterior_transform: Optional BoTorch posterior transform.

        Returns:
            A ``GPyTorchPosterior`` whose mean has shape ``*t_batch x B x P x q x 1``.
        """
        if output_indices not in (None, [0]):
            raise InputDataError(f"output_indices = {output_indices!r}: the model has one output")
        if observation_noise is not False:
            raise InputDataError("observation_noise: only the latent posterior is available")
        if X.shape[-1] != 2:
            raise InputDataError(f"X has {X.shape[-1]} columns: expected 2 (time_h, distance_m)")
        B, P = self.batch_shape
        if X.dim() < 4:
            X = X.reshape(*X.shape[:-2], 1, 1, *X.shape[-2:])
        X = X.expand(*X.shape[:-4], B, P, *X.shape[-2:])
        t_batch, q = X.shape[:-4], X.shape[-2]
        if q == 1 and X.dim() == 5:
            time, distance = X[..., 0, 0], X[..., 0, 1]  # G x B x P
            if bool((time == time[:1, :, :1]).all() and (distance == distance[:, :1, :1]).all()):
                grid_mean, grid_var = self.surrogate.predict_grid(
                    time[0, :, 0].detach().to(torch.float64).numpy(),
                    distance[:, 0, 0].detach().to(torch.float64).numpy(),
                )  # B x P x G
                mean = torch.as_tensor(grid_mean).permute(2, 0, 1).unsqueeze(-1).to(X)
                var = torch.as_tensor(grid_var).permute(2, 0, 1).clamp_min(1e-12).to(X)
                # a diagonal operator: a dense 1 x 1 covariance would be Cholesky-factorised
                # by torch's MultivariateNormal at construction, G x B x P times per call
                return self._wrap(
                    MultivariateNormal(mean, DiagLinearOperator(var.unsqueeze(-1))),
                    posterior_transform,
                )
        n_t = int(np.prod(t_batch)) if t_batch else 1
        flat = X.reshape(n_t, B, P, q, 2).detach().to(torch.float64).numpy()
        if q == 1:
            points = np.moveaxis(flat[..., 0, :], 0, 2)  # B x P x n_t x 2
            point_mean, point_var = self.surrogate.predict_points(points)
            mean = torch.as_tensor(np.moveaxis(point_mean, 2, 0)).reshape(*t_batch, B, P, 1)
            var = torch.as_tensor(np.moveaxis(point_var, 2, 0)).reshape(*t_batch, B, P, 1)
            covariance = torch.clamp(var, min=1e-12).unsqueeze(-1)
        else:
            means, covs = zip(
                *(self.surrogate.joint_points(flat[i]) for i in range(n_t)), strict=True
            )
            mean = torch.as_tensor(np.stack(means)).reshape(*t_batch, B, P, q)
            covariance = torch.as_tensor(np.stack(covs)).reshape(*t_batch, B, P, q, q)
        # a lazy covariance: GPyTorch factorises it only when asked (e.g. to sample), with
        # jitter if needed -- a joint grid covariance is often numerically rank-deficient
        mvn = MultivariateNormal(mean.to(X), to_linear_operator(covariance.to(X)))
        return self._wrap(mvn, posterior_transform)

    @staticmethod
    def _wrap(mvn: MultivariateNormal, posterior_transform=None) -> GPyTorchPosterior:
        posterior = GPyTorchPosterior(mvn)
        return posterior if posterior_transform is None else posterior_transform(posterior)
