import numpy as np
import pytest
import torch

from pets.config import ModelConfig
from pets.models.ensemble import EnsembleModel, Normalizer, Transitions


def linear_system(n: int, seed: int = 0) -> Transitions:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 2)).astype(np.float32)
    action = rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)
    next_obs = obs + 0.1 * np.concatenate([obs[:, 1:], action], axis=1) + 0.01 * rng.normal(size=(n, 2))
    return Transitions(obs, action, next_obs.astype(np.float32))


def test_normalizer_standardises():
    x = torch.randn(1000, 3) * torch.tensor([1.0, 10.0, 0.1]) + torch.tensor([5.0, -2.0, 0.0])
    normalizer = Normalizer(3)
    normalizer.fit(x)
    z = normalizer(x)
    torch.testing.assert_close(z.mean(0), torch.zeros(3), atol=1e-4, rtol=0)
    torch.testing.assert_close(z.std(0, unbiased=False), torch.ones(3), atol=1e-4, rtol=0)
    # A constant feature (e.g. a goal seen in one episode only) keeps scale 1, so that a new
    # value of it stays an ordinary input instead of exploding.
    constant = Normalizer(1)
    constant.fit(torch.full((10, 1), 0.3))
    assert constant.std.item() == 1.0
    torch.testing.assert_close(constant(torch.tensor([[0.8]])), torch.tensor([[0.5]]))


def test_fit_learns_and_picks_elites_by_holdout():
    """Four members, two elites; members 1 and 3 are kept from learning (their gradients are
    zeroed), so the elites must be exactly members 0 and 2."""
    cfg = ModelConfig(type="PE", ensemble_size=4, num_elites=2, hidden_size=32, num_layers=2,
                      max_epochs=15, batch_size=64)
    model = EnsembleModel(2, 1, cfg)
    frozen = torch.tensor([1.0, 0.0, 1.0, 0.0])  # 1: learns
    for parameter in model.ensemble.parameters():
        if parameter.dim() >= 2 and parameter.shape[0] == 4:
            parameter.register_hook(lambda grad: grad * frozen.view(-1, *[1] * (grad.dim() - 1)))
    data = linear_system(1000)
    history = model.fit(data, np.random.default_rng(0))
    assert history[-1]["model/member_0/holdout_mse"] < 0.1 * history[-1]["model/member_1/holdout_mse"]
    assert sorted(model.elites.tolist()) == [0, 2]
    # The learning members did learn.
    obs = torch.as_tensor(data.obs)
    mse, _ = model.evaluate(model.inputs(obs, torch.as_tensor(data.action)), torch.as_tensor(data.next_obs) - obs)
    assert mse[1] > 10 * max(mse[0], mse[2]) and mse[3] > 10 * max(mse[0], mse[2])


def test_bootstrap_gives_each_member_its_own_resample(monkeypatch):
    cfg = ModelConfig(type="DE", ensemble_size=4, hidden_size=8, num_layers=1, max_epochs=1,
                      batch_size=10_000)
    seen = []
    model = EnsembleModel(2, 1, cfg)
    original = model.ensemble.loss

    def spy(x, target, coef):
        seen.append(x.detach().clone())
        return original(x, target, coef)

    monkeypatch.setattr(model.ensemble, "loss", spy)
    model.fit(linear_system(500), np.random.default_rng(0))
    rows = seen[0]  # [members, n_train, in]: one batch holds every member's whole resample
    assert rows.shape[0] == 4
    unique_counts = [len(torch.unique(rows[b], dim=0)) for b in range(4)]
    n_train = rows.shape[1]
    # A bootstrap resample of n items holds about 63% distinct ones, and members differ.
    assert all(0.55 * n_train < u < 0.72 * n_train for u in unique_counts)
    assert not torch.equal(torch.sort(rows[0], dim=0).values, torch.sort(rows[1], dim=0).values)


def test_without_bootstrap_members_see_the_same_data(monkeypatch):
    cfg = ModelConfig(type="DE", ensemble_size=2, hidden_size=8, num_layers=1, max_epochs=1,
                      batch_size=10_000, bootstrap=False)
    seen = []
    model = EnsembleModel(2, 1, cfg)
    original = model.ensemble.loss
    monkeypatch.setattr(model.ensemble, "loss",
                        lambda x, t, c: seen.append(x.detach().clone()) or original(x, t, c))
    model.fit(linear_system(300), np.random.default_rng(0))
    sorted_rows = [torch.sort(seen[0][b], dim=0).values for b in range(2)]
    assert torch.equal(sorted_rows[0], sorted_rows[1])


def test_nan_in_data_stops_with_a_clear_error():
    data = linear_system(200)
    data.next_obs[5, 0] = np.nan
    model = EnsembleModel(2, 1, ModelConfig(hidden_size=8, num_layers=1, max_epochs=2))
    with pytest.raises(FloatingPointError, match="non-finite .*next_obs of transition 5"):
        model.fit(data, np.random.default_rng(0))


def test_normalised_targets_fit_a_small_output_beside_a_large_one():
    # Two outputs 4 orders of magnitude apart: in raw units the loss is all about the large
    # one; standardised, the small one is fitted as well as the large one.
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(1500, 2)).astype(np.float32)
    action = rng.uniform(-1, 1, size=(1500, 1)).astype(np.float32)
    delta = np.stack([100.0 * np.sin(obs[:, 0] + action[:, 0]), 0.01 * np.cos(2 * obs[:, 1])], axis=1)
    data = Transitions(obs, action, (obs + delta).astype(np.float32))
    relative_errors = {}
    for normalize in (False, True):
        torch.manual_seed(0)
        cfg = ModelConfig(type="DE", ensemble_size=1, hidden_size=32, num_layers=2, max_epochs=40,
                          batch_size=64, normalize_targets=normalize)
        model = EnsembleModel(2, 1, cfg)
        model.fit(data, np.random.default_rng(0))
        with torch.no_grad():
            mean, _ = model.predict_delta(torch.as_tensor(obs)[None], torch.as_tensor(action)[None])
        error = ((mean[0].numpy() - delta) ** 2).mean(0) / delta.var(0)
        relative_errors[normalize] = error
    assert relative_errors[True][1] < 0.1
    assert relative_errors[True][1] < 0.2 * relative_errors[False][1]


def test_the_holdout_split_is_fixed_per_transition_across_fits():
    from pets.models.ensemble import holdout_mask

    first, later = holdout_mask(1000, 0.1, salt=3), holdout_mask(5000, 0.1, salt=3)
    assert np.array_equal(first, later[:1000])  # a transition held out stays held out
    assert abs(later.mean() - 0.1) < 0.005 and abs(first[:100].mean() - 0.1) < 0.02  # spread evenly
    assert not np.array_equal(holdout_mask(1000, 0.1, salt=4), first)  # seeds differ
    assert holdout_mask(2, 0.1).tolist().count(True) == 1 and not holdout_mask(1, 0.1).any()


def test_a_blocked_holdout_keeps_whole_blocks_and_leaves_runs_for_multi_step_training():
    from pets.models.ensemble import holdout_mask

    mask = holdout_mask(20_000, 0.1, salt=1, block=10)
    assert abs(mask.mean() - 0.1) < 0.005
    blocks = mask.reshape(-1, 10)
    assert np.all(blocks.all(1) | ~blocks.any(1))  # each block of 10 is held out whole or not at all
    assert np.array_equal(mask[:5000], holdout_mask(5000, 0.1, salt=1, block=10))  # fixed as data grow

    def share_of_training_runs(m, k=10):
        ok = np.ones(len(m) - k + 1, bool)
        for j in range(k):
            ok &= ~m[j:len(m) - k + 1 + j]
        return ok.mean()

    # Spread one by one, a 10% holdout leaves few runs of 10 training transitions; in blocks, most.
    assert share_of_training_runs(holdout_mask(20_000, 0.1, salt=1)) < 0.2 < 0.75 < share_of_training_runs(mask)


def test_fit_trains_only_on_transitions_outside_the_holdout(monkeypatch):
    from pets.models.ensemble import holdout_mask

    cfg = ModelConfig(type="DE", ensemble_size=2, hidden_size=8, num_layers=1, max_epochs=2, batch_size=10_000,
                      bootstrap=False)
    model = EnsembleModel(2, 1, cfg, holdout_salt=7)
    data = linear_system(300)
    seen = []
    original = model.ensemble.loss

    def spy(x, target, coef):
        seen.append(x.detach().clone())
        return original(x, target, coef)

    monkeypatch.setattr(model.ensemble, "loss", spy)
    model.fit(data, np.random.default_rng(0))
    inputs = model.inputs(torch.as_tensor(data.obs), torch.as_tensor(data.action))
    held_out = inputs[torch.as_tensor(holdout_mask(300, cfg.holdout_ratio, 7))]
    trained = seen[0][0]
    assert len(trained) == 300 - len(held_out)
    assert not (torch.cdist(held_out, trained).min(1).values < 1e-6).any()
