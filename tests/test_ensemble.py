import math

import pytest
import torch
from torch.nn import functional as F

from pets.models.gaussian_mlp import EnsembleLinear, GaussianEnsemble, gaussian_nll


def make_ensemble(**kwargs):
    defaults = dict(members=4, in_dim=5, out_dim=3, hidden_size=16, num_layers=2)
    return GaussianEnsemble(**(defaults | kwargs))


def test_shapes():
    ensemble = make_ensemble()
    mean, logvar = ensemble(torch.randn(4, 7, 5))
    assert mean.shape == logvar.shape == (4, 7, 3)
    mean, logvar = make_ensemble(probabilistic=False)(torch.randn(4, 7, 5))
    assert mean.shape == (4, 7, 3) and logvar is None


def test_weights_are_one_tensor_per_layer():
    layer = EnsembleLinear(4, 5, 6)
    assert layer.weight.shape == (4, 5, 6) and layer.bias.shape == (4, 1, 6)


def test_batched_forward_equals_loop_over_members():
    ensemble = make_ensemble()
    x = torch.randn(4, 9, 5)
    mean, logvar = ensemble(x)
    for b in range(4):
        h = x[b]
        for layer in ensemble.hidden:
            h = F.silu(h @ layer.weight[b] + layer.bias[b])
        out = h @ ensemble.head.weight[b] + ensemble.head.bias[b]
        raw_mean, raw_logvar = out.split(3, dim=-1)
        hi, lo = ensemble.max_logvar[0], ensemble.min_logvar[0]
        expected_logvar = lo + F.softplus(hi - F.softplus(hi - raw_logvar) - lo)
        torch.testing.assert_close(mean[b], raw_mean)
        torch.testing.assert_close(logvar[b], expected_logvar)


def test_member_subset_uses_those_members_weights():
    ensemble = make_ensemble()
    x = torch.randn(4, 6, 5)
    full, _ = ensemble(x)
    members = torch.tensor([2, 0])
    subset, _ = ensemble(x[members], members)
    torch.testing.assert_close(subset, full[members])


def test_nll_gradient_matches_closed_form():
    mean = torch.randn(2, 10, 3, requires_grad=True)
    logvar = torch.randn(2, 10, 3, requires_grad=True)
    target = torch.randn(2, 10, 3)
    gaussian_nll(mean, logvar, target).sum().backward()
    count = 10 * 3
    var = logvar.detach().exp()
    error = mean.detach() - target
    torch.testing.assert_close(mean.grad, error / var / count)
    torch.testing.assert_close(logvar.grad, 0.5 * (1 - error**2 / var) / count)


def test_nll_is_minimised_by_the_true_variance():
    target = torch.randn(1, 20000, 1) * 0.5
    mean = torch.zeros_like(target)
    nll = [gaussian_nll(mean, torch.full_like(target, lv), target).item()
           for lv in (-3.0, 2 * torch.log(torch.tensor(0.5)).item(), 1.0)]
    assert nll[1] < nll[0] and nll[1] < nll[2]


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e3])
def test_logvar_stays_within_bounds(scale):
    ensemble = make_ensemble(init_max_logvar=0.5, init_min_logvar=-4.0)
    _, logvar = ensemble(scale * torch.randn(4, 256, 5))
    # The squashing is soft: the exact ceiling is min + softplus(max - min), a hair above max.
    ceiling = -4.0 + F.softplus(torch.tensor(4.5)).item()
    assert torch.isfinite(logvar).all()
    assert (logvar <= ceiling + 1e-5).all() and (logvar >= -4.0).all()
    assert ceiling - 0.5 < 0.02


def test_learned_bounds_get_gradient_and_fixed_ones_do_not():
    for learn in (True, False):
        ensemble = make_ensemble(learn_logvar_bounds=learn)
        ensemble.loss(torch.randn(4, 8, 5), torch.randn(4, 8, 3)).backward()
        got_gradient = ensemble.max_logvar.grad is not None
        assert got_gradient == learn


@pytest.mark.parametrize("probabilistic", [True, False])
def test_planning_network_equals_the_model_with_normalisation_folded_in(probabilistic):
    from pets.config import ModelConfig
    from pets.models.ensemble import EnsembleModel

    cfg = ModelConfig(type="PE" if probabilistic else "DE", ensemble_size=4, num_elites=2, hidden_size=16,
                      num_layers=2, normalize_targets=True, init_max_logvar=-1.0, init_min_logvar=-3.0)
    model = EnsembleModel(3, 2, cfg)
    with torch.no_grad():
        model.input_normalizer.mean.copy_(torch.tensor([0.5, -1.0, 2.0, 0.1, 0.0]))
        model.input_normalizer.std.copy_(torch.tensor([2.0, 0.5, 3.0, 1.0, 0.2]))
        model.target_normalizer.mean.copy_(torch.tensor([1.0, -0.3, 0.0]))
        model.target_normalizer.std.copy_(torch.tensor([0.01, 5.0, 1.0]))
        model.elites.copy_(torch.tensor([3, 1]))
    obs, action = torch.randn(2, 7, 3), torch.randn(2, 7, 2)
    expected_mean, expected_logvar = model.predict_delta(obs, action, model.elites)
    mean, logvar = model.planning_network()(torch.cat([obs, action], dim=-1))
    torch.testing.assert_close(mean, expected_mean, atol=1e-5, rtol=1e-5)
    if probabilistic:
        torch.testing.assert_close(logvar, expected_logvar, atol=1e-5, rtol=1e-5)
        # the bounds moved with the scale: dimension 0's variance is ~1e-4 times dimension 1's
        assert (logvar[..., 0] < logvar[..., 1] - 2 * math.log(100)).all()
    else:
        assert logvar is None


@pytest.mark.parametrize("activation", ["silu", "relu", "elu", "tanh"])
def test_planning_network_matches_for_every_activation(activation):
    from pets.config import ModelConfig
    from pets.models.ensemble import EnsembleModel

    model = EnsembleModel(3, 1, ModelConfig(ensemble_size=2, hidden_size=8, num_layers=2, activation=activation))
    obs, action = torch.randn(2, 5, 3), torch.randn(2, 5, 1)
    expected, _ = model.predict_delta(obs, action, model.elites)
    mean, _ = model.planning_network()(torch.cat([obs, action], dim=-1))
    torch.testing.assert_close(mean, expected, atol=1e-5, rtol=1e-5)


def test_layer_weight_decay_shrinks_each_layer_by_its_own_rate():
    """One Adam step with no gradient from the data moves a layer only where its decay is
    non-zero (coupled L2 adds d * W to its gradient); the decays map to the hidden layers, then
    the output layer, in order."""
    from pets.config import ModelConfig
    from pets.models.ensemble import EnsembleModel

    cfg = ModelConfig(ensemble_size=2, hidden_size=8, num_layers=2, layer_weight_decay=[0.0, 0.1, 0.0])
    model = EnsembleModel(3, 1, cfg)
    optimizer = model._optimizer()
    weights = model.ensemble.weight_parameters()
    assert [g["weight_decay"] for g in optimizer.param_groups[:3]] == [0.0, 0.1, 0.0]
    before = [w.detach().clone() for w in weights]
    for p in model.ensemble.parameters():
        p.grad = torch.zeros_like(p)
    optimizer.step()
    moved = [not torch.equal(b, w.detach()) for b, w in zip(before, weights)]
    assert moved == [False, True, False]
    # Adam's first step moves every decayed entry by lr against its sign.
    torch.testing.assert_close(weights[1].detach(), before[1] - cfg.lr * before[1].sign(), atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="layer_weight_decay has 2 values"):
        EnsembleModel(3, 1, ModelConfig(num_layers=2, layer_weight_decay=[0.0, 0.1]))._optimizer()


def _chain(n_episodes=3, length=6, obs_dim=2, seed=0):
    """Transitions of a few episodes of a made-up linear system (consecutive within each)."""
    import numpy as np

    from pets.models.base import Transitions

    rng = np.random.default_rng(seed)
    obs, action, next_obs = [], [], []
    for _ in range(n_episodes):
        x = rng.normal(size=obs_dim).astype(np.float32)
        for _ in range(length):
            a = rng.uniform(-1, 1, size=1).astype(np.float32)
            nxt = (0.9 * x + 0.1 * a).astype(np.float32)
            obs.append(x), action.append(a), next_obs.append(nxt)
            x = nxt
    n = len(obs)
    return Transitions(np.array(obs), np.array(action), np.array(next_obs), np.zeros(n, np.float32),
                       np.zeros(n, bool))


def test_rollout_starts_stay_inside_episodes_and_the_training_split():
    import numpy as np

    from pets.models.ensemble import rollout_starts

    data = _chain(n_episodes=3, length=6)
    train = np.ones(18, bool)
    train[8] = False  # a held-out transition inside episode 2 (rows 6-11)
    starts = rollout_starts(data, train, 3)
    expected = [i for i in range(16)
                if i // 6 == (i + 2) // 6 and all(train[i:i + 3])]  # the loop: same episode, all trained on
    assert starts.tolist() == expected == [0, 1, 2, 3, 9, 12, 13, 14, 15]
    assert rollout_starts(data, train, 1).tolist() == np.flatnonzero(train).tolist()


def test_rollout_loss_is_the_one_step_loss_at_one_step_and_a_loop_at_three():
    from pets.config import ModelConfig
    from pets.models.ensemble import EnsembleModel
    from pets.models.gaussian_mlp import ensemble_loss

    data = _chain()
    model = EnsembleModel(2, 1, ModelConfig(ensemble_size=2, hidden_size=8, num_layers=2, normalize_targets=True))
    obs, action, next_obs = (torch.as_tensor(v) for v in (data.obs, data.action, data.next_obs))
    model.input_normalizer.fit(model.inputs_raw(obs, action))
    model.target_normalizer.fit(next_obs - obs)
    rows = torch.tensor([[0, 7, 12], [1, 2, 13]])  # [members, B] sequence starts
    one_step = model.ensemble.loss(model.inputs(obs, action)[rows], model.target_normalizer(next_obs - obs)[rows])
    torch.testing.assert_close(model._rollout_loss(rows, obs, action, next_obs, 1), one_step)
    # Three steps by hand: each member, each start, its own mean fed back.
    shift, scale = model.target_normalizer.mean, model.target_normalizer.std
    total = 0.0
    state = obs[rows]
    for j in range(3):
        mean, logvar = model.ensemble(model.inputs(state, action[rows + j]))
        target = (next_obs[rows + j] - state - shift) / scale
        total = total + ensemble_loss(mean, logvar, target, model.ensemble.min_logvar, model.ensemble.max_logvar, 0.01)
        state = state + (mean * scale + shift)
    torch.testing.assert_close(model._rollout_loss(rows, obs, action, next_obs, 3), total / 3)
    # And it trains: a fit with rollout_steps=3 runs and lowers the three-step loss.
    import numpy as np

    cfg = ModelConfig(ensemble_size=2, hidden_size=16, num_layers=2, rollout_steps=3, max_epochs=40, patience=40,
                      normalize_targets=True, lr=0.01)
    history = EnsembleModel(2, 1, cfg).fit(_chain(n_episodes=8, length=10), np.random.default_rng(0))
    assert history[-1]["model/rollout_steps"] == 3 and history[-1]["model/rollout_starts"] > 20  # no fallback
    assert history[-1]["model/train_loss"] < history[0]["model/train_loss"] - 1.0
