"""A stub surrogate whose posterior on the grid is whatever the test chooses."""

from __future__ import annotations

import numpy as np
import pytest

from engage.surrogates.base import Surrogate


class StubSurrogate(Surrogate):
    """``B x P`` models sharing one fixed posterior on a fixed distance grid, whatever the data.

    Args:
        mean: ``P x G`` posterior means on ``grid``.
        var: ``P x G`` variances (diagonal covariance), or
        cov: ``P x G x G`` joint covariances (its diagonal gives the variances).
        grid: The ``G`` grid distances the posterior is defined on (default ``linspace(0, 5, G)``);
            strategies must use the same grid (``n_grid=G`` over ``D = [0, 5]``).
    """

    def __init__(self, mean, var=None, cov=None, grid=None):
        self.mean = np.asarray(mean, dtype=float)
        n_pos, n_grid = self.mean.shape
        if cov is None:
            cov = np.stack([np.diag(v) for v in np.asarray(var, dtype=float)])
        self.cov = np.asarray(cov, dtype=float)
        assert self.cov.shape == (n_pos, n_grid, n_grid)
        self.grid = np.linspace(0.0, 5.0, n_grid) if grid is None else np.asarray(grid, float)

    def start(self, n_replicates, n_positions, time_bounds_h, distance_bounds_m):
        assert n_positions == self.mean.shape[0], "stub and scenario disagree on |P|"
        self.counts = np.zeros((n_replicates, n_positions), dtype=np.int64)
        self.trials = []
        self.times_seen = []

    def observe(self, position, time_h, distance_m, y, active):
        y = np.asarray(y)
        assert y.dtype == np.float64
        self.trials.append((position.copy(), time_h.copy(), distance_m.copy(), y, active.copy()))
        idx = np.flatnonzero(active)
        np.add.at(self.counts, (idx, np.asarray(position)[idx]), 1)

    def _check_grid(self, distances):
        assert np.allclose(distances, self.grid), "strategy grid differs from the stub's"

    def predict_grid(self, time_h, distances_m):
        self._check_grid(distances_m)
        self.times_seen.append(np.array(time_h, dtype=float))
        shape = (len(time_h), *self.mean.shape)
        var = np.diagonal(self.cov, axis1=-2, axis2=-1)
        return np.broadcast_to(self.mean, shape).copy(), np.broadcast_to(var, shape).copy()

    def joint_grid(self, time_h, distances_m):
        self._check_grid(distances_m)
        self.times_seen.append(np.array(time_h, dtype=float))
        n = len(time_h)
        return (
            np.broadcast_to(self.mean, (n, *self.mean.shape)).copy(),
            np.broadcast_to(self.cov, (n, *self.cov.shape)).copy(),
        )

    def _grid_index(self, distances):
        index = np.abs(distances[..., None] - self.grid).argmin(-1)
        assert np.allclose(self.grid[index], distances), "stub is defined on its grid only"
        return index

    def predict_points(self, x):
        x = np.asarray(x, dtype=float)
        index = self._grid_index(x[..., 1])  # B x P x n
        p = np.arange(self.mean.shape[0])[None, :, None]
        var = np.diagonal(self.cov, axis1=-2, axis2=-1)
        return self.mean[p, index], var[p, index]

    def joint_points(self, x):
        x = np.asarray(x, dtype=float)
        index = self._grid_index(x[..., 1])
        p = np.arange(self.mean.shape[0])[None, :, None]
        return self.mean[p, index], self.cov[p[..., None], index[..., :, None], index[..., None, :]]

    def hyperparameters(self):
        return []

    def set_hyperparameters(self, hyperparameters):
        return None

    def training_data(self, replicate, position):
        return np.zeros((0, 2)), np.zeros(0)

    @property
    def n_observations(self):
        return self.counts


@pytest.fixture()
def make_stub():
    """The :class:`StubSurrogate` class (call it with ``mean`` and ``var`` or ``cov``)."""
    return StubSurrogate
