"""What the data say about a finite-basis GP, for any hyperparameters: its sufficient statistics.

Use :class:`SufficientStatistics` to evaluate or fit the marginal likelihood of a Hilbert GP
(:mod:`engage.surrogates.fitting`) or to rebuild its posterior after a hyperparameter change: the
basis does not depend on the hyperparameters, so ``Phi^T Phi``, ``Phi^T y``, ``Phi^T 1``,
``y^T y``, ``sum y`` and ``n`` are all that is needed, at a cost independent of the number of
trials. :func:`hyperparameter_tensor` and :func:`tensor_to_hyperparameters` convert between
:class:`~engage.surrogates.hyperparameters.GPHyperparameters` and the ``... x 6`` tensors these
computations use (columns :data:`~engage.surrogates.hyperparameters.HYPERPARAMETER_FIELDS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import torch
from torch import Tensor

from engage.surrogates.hilbert.basis import DTYPE, HilbertBasis
from engage.surrogates.hyperparameters import (
    HYPERPARAMETER_FIELDS,
    GPHyperparameters,
)

__all__ = ["SufficientStatistics", "hyperparameter_tensor", "tensor_to_hyperparameters"]


@dataclass(frozen=True)
class SufficientStatistics:
    """Everything the data say about a finite-basis GP, for any hyperparameters.

    Batch shape ``...`` (e.g. ``B x P``), float64 tensors.

    Args:
        basis: The basis the features come from.
        gram: ``Phi^T Phi``, ``... x M x M``.
        phi_y: ``Phi^T y``, ``... x M``.
        phi_one: ``Phi^T 1``, ``... x M``.
        yy: ``y^T y``, ``...``.
        sum_y: ``sum y``, ``...``.
        n: number of trials, ``...``.
    """

    basis: HilbertBasis
    gram: Tensor
    phi_y: Tensor
    phi_one: Tensor
    yy: Tensor
    sum_y: Tensor
    n: Tensor

    @classmethod
    def from_data(cls, basis: HilbertBasis, x: Tensor, y: Tensor) -> SufficientStatistics:
        """Statistics of one model from its trials ``x`` (``n x 2``) and ``y`` (``n``)."""
        x = torch.as_tensor(x, dtype=DTYPE)
        y = torch.as_tensor(y, dtype=DTYPE)
        phi = basis.features(x[:, 0], x[:, 1])
        return cls(
            basis=basis,
            gram=phi.T @ phi,
            phi_y=phi.T @ y,
            phi_one=phi.sum(0),
            yy=y @ y,
            sum_y=y.sum(),
            n=torch.tensor(float(len(y)), dtype=DTYPE),
        )

    @property
    def batch_shape(self) -> torch.Size:
        """The batch shape ``...``."""
        return self.yy.shape

    def flatten(self) -> SufficientStatistics:
        """The same statistics with the batch flattened to one axis ``N``."""
        m = self.basis.n_features
        return SufficientStatistics(
            basis=self.basis,
            gram=self.gram.reshape(-1, m, m),
            phi_y=self.phi_y.reshape(-1, m),
            phi_one=self.phi_one.reshape(-1, m),
            yy=self.yy.reshape(-1),
            sum_y=self.sum_y.reshape(-1),
            n=self.n.reshape(-1),
        )


def hyperparameter_tensor(
    hyperparameters: GPHyperparameters | list[GPHyperparameters] | list[list[GPHyperparameters]],
) -> Tensor:
    """Hyperparameters as a float64 tensor ``... x 6``, columns in :class:`GPHyperparameters` order.

    Example:
        >>> from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS
        >>> hyperparameter_tensor(PAPER_HYPERPARAMETERS).tolist()
        [1.0, 1.0, 0.5, 0.5, 2.0, 0.0]
    """

    def row(h: GPHyperparameters) -> list[float]:
        return [float(getattr(h, name)) for name in HYPERPARAMETER_FIELDS]

    if isinstance(hyperparameters, GPHyperparameters):
        return torch.tensor(row(hyperparameters), dtype=DTYPE)
    if hyperparameters and isinstance(hyperparameters[0], GPHyperparameters):
        return torch.tensor([row(h) for h in hyperparameters], dtype=DTYPE)
    nested = cast(list[list[GPHyperparameters]], hyperparameters)  # neither case above
    return torch.tensor([[row(h) for h in r] for r in nested], dtype=DTYPE)


def tensor_to_hyperparameters(hp: Tensor) -> GPHyperparameters:
    """One row ``6`` of a hyperparameter tensor as :class:`GPHyperparameters`."""
    values = hp.tolist()
    return GPHyperparameters(**dict(zip(HYPERPARAMETER_FIELDS, values, strict=True)))
