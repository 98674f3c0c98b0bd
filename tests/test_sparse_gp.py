"""FITC (pets/models/sparse_gp.py) against dense computations of the same formulas."""

import torch

from pets.models.gp import ExactGP, GPParameters, negative_log_marginal_likelihood, se_kernel
from pets.models.sparse_gp import (
    INDUCING_JITTER,
    SparseGP,
    fit_sparse_hyperparameters,
    fitc_negative_log_marginal_likelihood,
)


def data(seed: int, n: int = 120, D: int = 2, E: int = 2):
    g = torch.Generator().manual_seed(seed)
    X = 2 * torch.rand(n, D, generator=g, dtype=torch.float64) - 1
    Y = torch.cat([torch.sin(3 * X[:, :1]), X[:, 1:] * X[:, :1]], 1)[:, :E] + 0.05 * torch.randn(
        n, E, generator=g, dtype=torch.float64)
    params = GPParameters(torch.log(torch.full((E, D), 0.5, dtype=torch.float64)),
                          torch.log(torch.full((E,), 0.8, dtype=torch.float64)),
                          torch.log(torch.full((E,), 0.05, dtype=torch.float64)))
    return X, Y, params, g


def dense_fitc(X, Y, Z, params, x_test):
    """FITC written out with n x n matrices and explicit inverses, one output at a time (K_mm
    with the package's fixed jitter on its diagonal)."""
    means, variances, nlml = [], [], []
    for a in range(Y.shape[1]):
        p = GPParameters(*(t[a : a + 1] for t in params))
        Kmm, Kmn, Knn = (se_kernel(*pair, p)[0] for pair in ((Z, Z), (Z, X), (X, X)))
        Kmm = Kmm + INDUCING_JITTER * torch.exp(2 * p.log_signal_std) * torch.eye(len(Z), dtype=torch.float64)
        Qnn = Kmn.T @ torch.linalg.inv(Kmm) @ Kmn
        Lam = torch.diag(torch.diag(Knn - Qnn) + torch.exp(2 * p.log_noise_std))
        nlml.append(-torch.distributions.MultivariateNormal(torch.zeros(len(X), dtype=torch.float64),
                                                            Qnn + Lam).log_prob(Y[:, a]))
        Sigma = torch.linalg.inv(Kmm + Kmn @ torch.linalg.inv(Lam) @ Kmn.T)
        Ksm = se_kernel(x_test, Z, p)[0]
        means.append(Ksm @ Sigma @ Kmn @ torch.linalg.inv(Lam) @ Y[:, a])
        variances.append(torch.exp(2 * p.log_signal_std) - ((Ksm @ (torch.linalg.inv(Kmm) - Sigma)) * Ksm).sum(1))
    return torch.stack(means, 1), torch.stack(variances, 1), torch.stack(nlml)


def test_fitc_matches_its_dense_formulas():
    X, Y, params, g = data(0)
    Z = X[torch.randperm(len(X), generator=g)[:15]] + 0.01
    x_test = 2 * torch.rand(40, 2, generator=g, dtype=torch.float64) - 1
    mean, var, nlml = dense_fitc(X, Y, Z, params, x_test)
    sparse = SparseGP(X, Y, Z, params)
    sparse_mean, sparse_var = sparse.predict(x_test)
    assert torch.allclose(sparse_mean, mean, atol=1e-8)
    assert torch.allclose(sparse_var, var, atol=1e-8)
    assert torch.allclose(fitc_negative_log_marginal_likelihood(params, Z, X, Y), nlml, rtol=1e-8)


def test_fitc_with_every_input_inducing_is_the_exact_gp(monkeypatch):
    """The identity holds for FITC's formulas without the fixed jitter on K_mm; with it (1e-6 of
    the signal variance) the answer moves a little (here 8e-5 in the mean, 6e-6 in the
    variance: 50 points at lengthscale 0.5 in the unit square make K_mm nearly singular), and
    no further than the tolerances below."""
    import pets.models.sparse_gp as sparse_gp

    X, Y, params, g = data(1, n=50)
    x_test = torch.rand(10, 2, generator=g, dtype=torch.float64)
    exact = ExactGP(X, Y, params)
    jittered = SparseGP(X, Y, X, params)
    monkeypatch.setattr(sparse_gp, "INDUCING_JITTER", 0.0)
    sparse = SparseGP(X, Y, X, params)
    for got, expected in zip(sparse.predict(x_test), exact.predict(x_test)):
        assert torch.allclose(got, expected, atol=1e-6)
    assert torch.allclose(fitc_negative_log_marginal_likelihood(params, X, X, Y),
                          negative_log_marginal_likelihood(params, X, Y), rtol=1e-6)
    mean, var = jittered.predict(x_test)
    exact_mean, exact_var = exact.predict(x_test)
    assert torch.allclose(mean, exact_mean, atol=3e-4) and torch.allclose(var, exact_var, atol=3e-5)


def test_fitting_inducing_inputs_gets_close_to_the_exact_gp():
    """20 inducing inputs for 300 points: after fitting, predictions within a small fraction of
    the exact GP's error from the truth."""
    X, Y, params, g = data(2, n=300)
    Z = X[:20].clone()
    fitted, Z_fitted, nlml = fit_sparse_hyperparameters(X, Y, Z, params, steps=60)
    assert (nlml < fitc_negative_log_marginal_likelihood(params, Z, X, Y)).all()
    x_test = 2 * torch.rand(200, 2, generator=g, dtype=torch.float64) - 1
    truth = torch.cat([torch.sin(3 * x_test[:, :1]), x_test[:, 1:] * x_test[:, :1]], 1)
    sparse_error = (SparseGP(X, Y, Z_fitted, fitted).predict(x_test)[0] - truth).square().mean().sqrt()
    exact_error = (ExactGP(X, Y, params).predict(x_test)[0] - truth).square().mean().sqrt()
    assert sparse_error < 0.05 and sparse_error < 2 * exact_error, (sparse_error, exact_error)


def test_the_gp_model_turns_sparse_beyond_its_points_and_survives_a_checkpoint():
    import numpy as np

    from pets.config import ModelConfig
    from pets.models.base import Transitions
    from pets.models.gp_dynamics import GPDynamics

    rng = np.random.default_rng(0)
    obs = rng.normal(size=(60, 2)).astype(np.float32)
    action = rng.uniform(-1, 1, size=(60, 1)).astype(np.float32)
    next_obs = obs + 0.1 * np.concatenate([np.sin(obs[:, 1:]), action], 1)
    model = GPDynamics(2, 1, ModelConfig(type="GP", gp_max_points=20, gp_iterations=20), angles=(1,))
    metrics = model.fit(Transitions(obs, action, next_obs), np.random.default_rng(1))[-1]
    assert isinstance(model.gp, SparseGP) and metrics["model/gp_inducing"] == 20 and metrics["model/gp_points"] == 60
    restored = GPDynamics(2, 1, ModelConfig(type="GP", gp_max_points=20), angles=(1,))
    restored.load_state_dict({k: v.clone() for k, v in model.state_dict().items()})
    probe = torch.as_tensor(obs[:5]), torch.as_tensor(action[:5])
    for got, expected in zip(restored.planning_view().distribution(*probe), model.planning_view().distribution(*probe)):
        assert torch.equal(got, expected)
