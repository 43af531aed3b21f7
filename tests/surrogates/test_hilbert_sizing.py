"""The fast engine's basis is sized for the scenario's domain (engage.surrogates.hilbert.sizing).

Against the independent dense NumPy GP (``dense_gp.numpy_posterior``) on a dense grid over the
whole domain, corners included, with n = 1500 Bernoulli outcomes drawn over that domain.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from dense_gp import numpy_posterior

from engage.surrogates.bounds import HyperparameterBounds
from engage.surrogates.fitting.weight_space import fit_hilbert_gp
from engage.surrogates.hilbert.basis import (
    FITTED_BASIS,
    PAPER_BASIS,
    HilbertBasis,
    basis_for_lengthscales,
)
from engage.surrogates.hilbert.bernoulli import BERNOULLI_PAPER, BernoulliHilbertGP
from engage.surrogates.hilbert.gaussian import HilbertGP
from engage.surrogates.hilbert.sizing import (
    MAX_BASIS_FUNCTIONS,
    PAPER_BASIS_SPEC,
    BasisSpec,
    InputBasisSpec,
    spec_for_bounds,
)
from engage.surrogates.hyperparameters import PAPER_HYPERPARAMETERS, GPHyperparameters
from engage.surrogates.presets import LearnerConfig, make_bernoulli_surrogate, make_surrogate
from engage.system.errors import ConfigError

PAPER_DOMAIN = ((0.0, 12.0), (0.0, 5.0))
#: The bug report's two worlds, the paper's, and a short day at close range.
DOMAINS = {
    "paper 0-12 h x 0-5 m": PAPER_DOMAIN,
    "long day 6-22 h x 0.5-4 m": ((6.0, 22.0), (0.5, 4.0)),
    "far 0-12 h x 0-8 m": ((0.0, 12.0), (0.0, 8.0)),
    "short near 9-13 h x 0.2-2 m": ((9.0, 13.0), (0.2, 2.0)),
}
#: The corners of the fitted preset's lengthscale box (outputscales 0.5, noise 0.17, as
#: tests/surrogates/test_hilbert_gaussian.py does on the paper's domain).
CORNERS = {
    f"l={lt:g},{ld:g}": GPHyperparameters(lt, ld, 0.5, 0.5, 0.17, 0.3)
    for lt in (1.0, 4.0)
    for ld in (1.0, 4.0)
}
N_TRIALS = 1500


def domain_data(domain, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Uniform inputs over ``domain``, 0/1 outcomes from a smooth logistic surface on it."""
    (t0, t1), (d0, d1) = domain
    rng = np.random.default_rng(seed)
    t, d = rng.uniform(t0, t1, n), rng.uniform(d0, d1, n)
    u, v = (t - t0) / (t1 - t0), (d - d0) / (d1 - d0)
    p = 1.0 / (1.0 + np.exp(-(1.5 * np.sin(3.0 * u) - 2.0 * (v - 0.4) ** 2 + 0.5)))
    return np.stack([t, d], axis=1), (rng.uniform(size=n) < p).astype(float)


def dense_grid(domain) -> np.ndarray:
    """9 x 41 points over the whole domain, edges and corners included."""
    (t0, t1), (d0, d1) = domain
    tt, dd = np.meshgrid(np.linspace(t0, t1, 9), np.linspace(d0, d1, 41), indexing="ij")
    return np.stack([tt.ravel(), dd.ravel()], axis=1)


def fed(gp, domain, x, y):
    gp.start(1, 1, *domain)
    zero, ones = np.zeros(1, dtype=np.int64), np.ones(1, dtype=bool)
    for (t, d), yk in zip(x, y, strict=True):
        gp.observe(zero, np.array([t]), np.array([d]), np.array([yk]), ones)
    return gp


def errors_against_exact(gp, hp, domain, seed=0) -> tuple[float, float]:
    """Largest |mean| and |std| difference of ``gp`` from the dense exact GP on the grid."""
    x, y = domain_data(domain, N_TRIALS, seed)
    fed(gp, domain, x, y)
    grid = dense_grid(domain)
    mean, var = gp.predict_points(grid[None, None])
    m0, cov0 = numpy_posterior(hp, x, y, grid)
    s0 = np.sqrt(np.maximum(np.diag(cov0), 0.0))
    return (
        float(np.abs(mean[0, 0] - m0).max()),
        float(np.abs(np.sqrt(np.maximum(var[0, 0], 0.0)) - s0).max()),
    )


# -- the promise: within 1e-4 of the exact GP on every domain ---------------------------------


@pytest.mark.parametrize("domain", DOMAINS.values(), ids=DOMAINS.keys())
def test_paper_preset_within_1e4_of_exact_gp_on_every_domain(domain):
    gp = make_surrogate("paper", "fast")
    mean_err, std_err = errors_against_exact(gp, PAPER_HYPERPARAMETERS, domain)
    assert gp.basis_.config == PAPER_BASIS_SPEC.resolve(*domain)
    assert mean_err < 1e-4 and std_err < 1e-4, (mean_err, std_err)


#: The two mixed corners run with the slow tests (~2 s each x 8); (1, 1) and (4, 4), the worst
#: for truncation and for the boundary, always.
CORNER_PARAMS = [
    pytest.param(hp, id=name, marks=[pytest.mark.slow] if name in ("l=1,4", "l=4,1") else [])
    for name, hp in CORNERS.items()
]


@pytest.mark.parametrize("hp", CORNER_PARAMS)
@pytest.mark.parametrize("domain", DOMAINS.values(), ids=DOMAINS.keys())
def test_fitted_preset_within_1e4_of_exact_gp_at_the_corners_of_its_box(domain, hp):
    gp = make_surrogate("fitted", "fast")
    gp.initial_hyperparameters = hp  # the basis is sized from the bounds, not from hp
    mean_err, std_err = errors_against_exact(gp, hp, domain, seed=1)
    assert mean_err < 1e-4 and std_err < 1e-4, (mean_err, std_err)


def test_the_old_relative_basis_fails_off_the_paper_domain():
    """What the domain-sized basis fixes: PAPER_BASIS's c and m stretched to 12 h x 8 m."""
    domain = DOMAINS["far 0-12 h x 0-8 m"]
    mean_err, std_err = errors_against_exact(
        HilbertGP(PAPER_HYPERPARAMETERS, PAPER_BASIS), PAPER_HYPERPARAMETERS, domain
    )
    assert max(mean_err, std_err) > 1e-4, (mean_err, std_err)


# -- sizing: exactly today's bases on the paper's domain ----------------------------------------


def test_specs_resolve_to_todays_bases_on_the_paper_domain():
    assert PAPER_BASIS_SPEC.resolve(*PAPER_DOMAIN) == PAPER_BASIS
    assert spec_for_bounds().resolve(*PAPER_DOMAIN) == FITTED_BASIS
    for preset, basis in (("paper", PAPER_BASIS), ("fitted", FITTED_BASIS)):
        gp = make_surrogate(preset, "fast")
        gp.start(2, 3, *PAPER_DOMAIN)
        assert gp.basis_.config == basis
        learner = LearnerConfig(preset=preset, engine="fast").make_surrogate()
        learner.start(2, 3, *PAPER_DOMAIN)
        assert learner.basis_.config == basis
    bernoulli = make_bernoulli_surrogate("paper")
    bernoulli.start(1, 3, *PAPER_DOMAIN)
    assert bernoulli.basis_.config == PAPER_BASIS


def test_paper_spec_keeps_margins_and_top_frequencies_absolute():
    assert PAPER_BASIS_SPEC.time == InputBasisSpec(3.0, 32 * np.pi / 18)
    assert PAPER_BASIS_SPEC.distance.margin == 2.5
    assert PAPER_BASIS_SPEC.distance.omega_max == pytest.approx(16 * np.pi / 10, rel=1e-15)
    for domain in DOMAINS.values():
        config = PAPER_BASIS_SPEC.resolve(*domain)
        for m, c, (low, high), spec in (
            (config.m_time, config.c_time, domain[0], PAPER_BASIS_SPEC.time),
            (config.m_distance, config.c_distance, domain[1], PAPER_BASIS_SPEC.distance),
        ):
            half = 0.5 * (high - low)
            assert (c - 1.0) * half == pytest.approx(spec.margin, rel=1e-6)
            assert np.pi * m / (2.0 * c * half) >= spec.omega_max * (1 - 1e-6)


@pytest.mark.parametrize(
    "bounds",
    [
        HyperparameterBounds(),
        HyperparameterBounds(time_lengthscale_h=(0.7, 3.0), distance_lengthscale_m=(1.3, 6.0)),
        HyperparameterBounds(time_lengthscale_h=(2.0, 2.5), distance_lengthscale_m=(0.5, 1.0)),
    ],
)
def test_fitted_spec_follows_the_learners_bounds(bounds):
    """Sized as basis_for_lengthscales for ``bounds``, and it resolves all of them on any domain."""
    rng = np.random.default_rng(3)
    starts, widths = rng.uniform(0.0, 6.0, (20, 2)), rng.uniform(0.5, 18.0, (20, 2))
    domains = [*DOMAINS.values()] + [
        ((a, a + w), (b, b + v)) for (a, b), (w, v) in zip(starts, widths, strict=True)
    ]
    lt, ld = bounds.time_lengthscale_h, bounds.distance_lengthscale_m
    for domain in domains:
        config = spec_for_bounds(bounds).resolve(*domain)
        expected = basis_for_lengthscales(*domain, *lt, *ld)
        # the same up to c rounded up rather than to nearest (1e-6)
        assert abs(config.m_time - expected.m_time) <= 1
        assert abs(config.m_distance - expected.m_distance) <= 1
        assert 0.0 <= config.c_time - expected.c_time <= 1.000001e-6
        assert 0.0 <= config.c_distance - expected.c_distance <= 1.000001e-6
        (lo_t, hi_t), (lo_d, hi_d) = HilbertBasis(config, *domain).supported_lengthscales()
        assert lo_t <= lt[0] * (1 + 1e-9) and hi_t >= lt[1] and lo_d <= ld[0] * (1 + 1e-9)
        assert hi_d >= ld[1]
    gp = LearnerConfig(preset="fitted", engine="fast", bounds=bounds).make_surrogate()
    x, y = domain_data(DOMAINS["long day 6-22 h x 0.5-4 m"], 60, seed=2)
    fed(gp, DOMAINS["long day 6-22 h x 0.5-4 m"], x, y)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the basis resolves the whole box: no "exceeds" warning
        fit_hilbert_gp(gp, bounds)


# -- the Bernoulli engine gets the same domain-sized basis --------------------------------------


@pytest.mark.parametrize("domain", DOMAINS.values(), ids=DOMAINS.keys())
def test_bernoulli_paper_preset_is_sized_for_the_domain(domain):
    x, y = domain_data(domain, 400, seed=4)
    gp = fed(make_bernoulli_surrogate("paper"), domain, x, y)
    assert gp.basis_.config == PAPER_BASIS_SPEC.resolve(*domain)
    # against the same ADF on a basis with twice the margin and 1.5 times the top frequency
    big = BasisSpec(
        InputBasisSpec(6.0, 1.5 * PAPER_BASIS_SPEC.time.omega_max),
        InputBasisSpec(5.0, 1.5 * PAPER_BASIS_SPEC.distance.omega_max),
    )
    reference = fed(BernoulliHilbertGP(BERNOULLI_PAPER, basis=big), domain, x, y)
    grid = dense_grid(domain)[None, None]
    (m, v), (m0, v0) = gp.predict_points(grid), reference.predict_points(grid)
    assert np.abs(m - m0).max() < 1e-4 and np.abs(np.sqrt(v) - np.sqrt(v0)).max() < 1e-4


# -- worlds the engine cannot serve are refused --------------------------------------------------


def test_a_world_needing_too_many_functions_is_refused_with_what_is_valid():
    gp = make_surrogate("paper", "fast")
    with pytest.raises(ConfigError) as info:
        gp.start(1, 3, (0.0, 12.0), (0.0, 200.0))
    message = str(info.value)
    assert "domain.distance_m = [0, 200] m" in message
    assert f"limit of {MAX_BASIS_FUNCTIONS}" in message
    assert "exact engine" in message
    # the width it names as valid is accepted, a little more is refused
    width = float(message.split("domain.distance_m at most ")[1].split(" m wide")[0])
    spec = PAPER_BASIS_SPEC
    widest = spec.distance.widest_domain(MAX_BASIS_FUNCTIONS - spec.resolve((0, 12), (0, 5)).m_time)
    assert width == pytest.approx(widest, rel=1e-2)
    assert spec.resolve((0.0, 12.0), (0.0, widest)).n_features <= MAX_BASIS_FUNCTIONS
    with pytest.raises(ConfigError, match="domain.distance_m"):
        spec.resolve((0.0, 12.0), (0.0, widest * 1.01))
    bernoulli = make_bernoulli_surrogate("paper")
    with pytest.raises(ConfigError, match="limit of"):
        bernoulli.start(1, 3, (0.0, 12.0), (0.0, 200.0))


def test_lengthscale_bounds_too_small_for_the_engine_are_refused():
    bounds = HyperparameterBounds(time_lengthscale_h=(0.1, 4.0))
    gp = LearnerConfig(preset="fitted", engine="fast", bounds=bounds).make_surrogate()
    with pytest.raises(ConfigError, match=r"lengthscale bounds time \[0.1, 4\] h") as info:
        gp.start(1, 3, *PAPER_DOMAIN)
    assert "domain.time_h = [0, 12] h" in str(info.value)
    assert "raise the lower lengthscale bounds" in str(info.value)
    # the exact engine serves it
    LearnerConfig(preset="fitted", engine="exact", bounds=bounds).make_surrogate().start(
        1, 3, *PAPER_DOMAIN
    )


def test_bad_specs_and_domains_raise_config_error():
    with pytest.raises(ConfigError, match="margin"):
        InputBasisSpec(0.0, 1.0)
    with pytest.raises(ConfigError, match="omega_max"):
        InputBasisSpec(1.0, float("nan"))
    with pytest.raises(ConfigError, match=r"domain.time_h = \[5.0, 5.0\]"):
        PAPER_BASIS_SPEC.resolve((5.0, 5.0), (0.0, 5.0))
    with pytest.raises(ConfigError, match="lengthscale range"):
        BasisSpec.for_lengthscales((2.0, 1.0), (1.0, 4.0))
