import numpy as np
import pytest
import torch
from botorch.acquisition.analytic import PosteriorMean, UpperConfidenceBound
from botorch.generation.sampling import MaxPosteriorSampling

from engage.surrogates import SurrogateModel, make_surrogate


@pytest.fixture(params=["exact", "fast"])
def trained(request):
    gp = make_surrogate("paper", request.param)
    gp.start(2, 3, (0.0, 12.0), (0.0, 5.0))
    rng = np.random.default_rng(0)
    for _ in range(60):
        gp.observe(
            rng.integers(0, 3, 2),
            rng.uniform(0, 12, 2),
            rng.uniform(0, 5, 2),
            rng.integers(0, 2, 2).astype(float),
            np.ones(2, bool),
        )
    return gp


def test_ucb_equals_mean_plus_sqrt_beta_std(trained):
    model = SurrogateModel(trained)
    assert model.batch_shape == torch.Size([2, 3]) and model.num_outputs == 1
    grid = np.linspace(0, 5, 11)
    X = torch.tensor(np.column_stack([np.full(11, 4.0), grid])).reshape(11, 1, 1, 1, 2)
    beta = 1.96**2
    ucb = UpperConfidenceBound(model, beta=beta)(X.expand(11, 2, 3, 1, 2))  # 11 x 2 x 3
    mean, var = trained.predict_grid(np.array([4.0, 4.0]), grid)  # 2 x 3 x 11
    expected = np.moveaxis(mean + np.sqrt(beta) * np.sqrt(var), 2, 0)
    np.testing.assert_allclose(ucb.detach().numpy(), expected, atol=1e-10)
    pm = PosteriorMean(model)(X.expand(11, 2, 3, 1, 2)).detach().numpy()
    np.testing.assert_allclose(pm, np.moveaxis(mean, 2, 0), atol=1e-10)


def test_joint_posterior_for_q_greater_than_one(trained):
    model = SurrogateModel(trained)
    pts = np.array([[1.0, 1.0], [1.0, 2.0], [8.0, 4.0]])
    X = torch.tensor(pts).expand(2, 3, 3, 2)
    post = model.posterior(X)
    mean, cov = trained.joint_points(np.broadcast_to(pts, (2, 3, 3, 2)).copy())
    np.testing.assert_allclose(post.mean.squeeze(-1).numpy(), mean, atol=1e-10)
    np.testing.assert_allclose(post.mvn.covariance_matrix.numpy(), cov, atol=1e-10)


def test_max_posterior_sampling_runs_on_a_surrogate(trained):
    model = SurrogateModel(trained)
    grid = torch.tensor(np.column_stack([np.full(21, 6.0), np.linspace(0, 5, 21)]))
    X = grid.expand(2, 3, 21, 2)
    torch.manual_seed(0)
    chosen = MaxPosteriorSampling(model, replacement=True)(X, num_samples=5)
    assert chosen.shape == torch.Size([2, 3, 5, 2])
    assert set(chosen[..., 0].unique().tolist()) == {6.0}
