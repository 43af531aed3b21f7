"""Data, fits and statistics shared by the Hilbert engines' and their fits' tests."""

from __future__ import annotations

import numpy as np
import torch

from engage.surrogates.hilbert import HilbertBasis, SufficientStatistics
from engage.surrogates.hyperparameters import GPHyperparameters

T_BOUNDS = (0.0, 12.0)
D_BOUNDS = (0.0, 5.0)

#: Marginal-likelihood fits on this kind of data (Bernoulli outcomes on the paper's domain).
FIT_A = GPHyperparameters(3.44, 7.84, 0.026, 0.67, 0.176, 0.3)
FIT_B = GPHyperparameters(1.86, 2.94, 0.012, 0.11, 0.174, 0.3)
#: The median fit of paper-mixed on the paper scenario after 30 days (40 replicates x 3 positions).
FIT_C = GPHyperparameters(1.47, 1.53, 0.087, 0.049, 0.176, -0.05)


def bernoulli_data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Uniform inputs, 0/1 outcomes from a smooth logistic surface."""
    rng = np.random.default_rng(seed)
    t, d = rng.uniform(*T_BOUNDS, n), rng.uniform(*D_BOUNDS, n)
    p = 1.0 / (1.0 + np.exp(-(1.5 * np.sin(t / 2.0) - 0.4 * (d - 2.0) ** 2 + 0.5)))
    return np.stack([t, d], axis=1), (rng.uniform(size=n) < p).astype(float)


def random_trials(rng, n_steps: int, b: int, p: int):
    """``n_steps`` batched observe() arguments for ``b`` replicates x ``p`` positions."""
    for _ in range(n_steps):
        yield (
            rng.integers(0, p, b),
            rng.uniform(*T_BOUNDS, b),
            rng.uniform(*D_BOUNDS, b),
            (rng.uniform(size=b) < 0.4).astype(float),
            rng.uniform(size=b) < 0.8,
        )


def stats_of(basis_config, x, y) -> SufficientStatistics:
    """The statistics of one model on ``basis_config`` over the test domain."""
    basis = HilbertBasis(basis_config, T_BOUNDS, D_BOUNDS)
    return SufficientStatistics.from_data(basis, torch.tensor(x), torch.tensor(y))


FIELDS = ("gram", "phi_y", "phi_one", "yy", "sum_y", "n")


def stack(singles: list[SufficientStatistics]) -> SufficientStatistics:
    """Single-model statistics stacked into a batch of ``len(singles)``."""
    return SufficientStatistics(
        singles[0].basis, *(torch.stack([getattr(s, f) for s in singles]) for f in FIELDS)
    )


def flat_data(n: int, seed: int, p: float = 0.4) -> tuple[np.ndarray, np.ndarray]:
    """Outcomes that do not depend on the inputs: the outputscales fit to their lower bound."""
    rng = np.random.default_rng(seed)
    x = np.stack([rng.uniform(*T_BOUNDS, n), rng.uniform(*D_BOUNDS, n)], axis=1)
    return x, (rng.uniform(size=n) < p).astype(float)


def wiggly_data(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A surface with features narrower than the smallest allowed lengthscale (1 h)."""
    rng = np.random.default_rng(seed)
    t, d = rng.uniform(*T_BOUNDS, n), rng.uniform(*D_BOUNDS, n)
    p = 1.0 / (1.0 + np.exp(-3.0 * np.sin(2.5 * t) - 0.5 * (d - 2.0)))
    return np.stack([t, d], axis=1), (rng.uniform(size=n) < p).astype(float)


def statistics(basis: HilbertBasis, data: list[tuple[np.ndarray, np.ndarray]]):
    """Per-model statistics of ``data`` and their stacked batch."""
    singles = [
        SufficientStatistics.from_data(basis, torch.tensor(x), torch.tensor(y)) for x, y in data
    ]
    return singles, stack(singles)
