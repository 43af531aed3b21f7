"""Tests of engage.surrogates.hilbert.basis: sizing a basis for a lengthscale range."""

from __future__ import annotations

import numpy as np
import pytest
from weight_space_data import (
    D_BOUNDS,
    FIT_B,
    T_BOUNDS,
)

from engage.surrogates.hilbert import (
    FITTED_BASIS,
    PAPER_BASIS,
    BasisConfig,
    HilbertBasis,
    HilbertGP,
    basis_for_lengthscales,
)
from engage.system.errors import ConfigError

GRID_TIMES = np.array([0.0, 0.25, 3.0, 6.0, 9.5, 11.75, 12.0])
GRID_DISTANCES = np.linspace(0.0, 5.0, 51)


# -- basis sizing ---------------------------------------------------------------------------------


def test_basis_for_lengthscales():
    assert FITTED_BASIS == basis_for_lengthscales(T_BOUNDS, D_BOUNDS, 1.0, 4.0, 1.0, 4.0)
    assert FITTED_BASIS.n_features == 91
    # the rule with ~3 lengthscales of margin and cutoff 5.5 reproduces PAPER_BASIS's time part
    loose = basis_for_lengthscales(
        T_BOUNDS, D_BOUNDS, 1, 1, 1, 1, boundary_margin=3.0, spectral_cutoff=5.5
    )
    assert (loose.m_time, loose.c_time) == (PAPER_BASIS.m_time, PAPER_BASIS.c_time)
    (lo_t, hi_t), (lo_d, hi_d) = HilbertBasis(
        FITTED_BASIS, T_BOUNDS, D_BOUNDS
    ).supported_lengthscales()
    assert lo_t <= 1.0 <= 4.0 <= hi_t + 1e-12 and lo_d <= 1.0 <= 4.0 <= hi_d + 1e-12
    with pytest.raises(ConfigError, match="lengthscale range"):
        basis_for_lengthscales(T_BOUNDS, D_BOUNDS, 2.0, 1.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match="bounds"):
        basis_for_lengthscales((1.0, 1.0), D_BOUNDS, 1.0, 1.0, 1.0, 1.0)
    with pytest.raises(ConfigError, match="m_time"):
        BasisConfig(0, 1.5, 16, 2.0)
    with pytest.raises(ConfigError, match="c_distance"):
        BasisConfig(32, 1.5, 16, 1.0)


def test_default_basis_is_sized_for_the_initial_lengthscales():
    gp = HilbertGP(FIT_B)
    gp.start(1, 1, T_BOUNDS, D_BOUNDS)
    assert gp.basis_.config == basis_for_lengthscales(T_BOUNDS, D_BOUNDS, 1.86, 1.86, 2.94, 2.94)
