"""The learned dynamics model: preprocessing, input normalisation, delta targets, and fit().

The network sees ``normalise([preprocess(obs), action])`` and predicts the change
``next_obs - obs``, followed, for tasks without a reward function, by the reward (and, if
asked, the termination flag as a 0/1 regression target). ``fit`` trains every member on its
own bootstrap resample, stops early on a held-out split, and picks the elite members by
held-out error.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
import torch
from torch import Tensor, nn

from pets.config import ModelConfig
from pets.models.base import Transitions
from pets.models.gaussian_mlp import GaussianEnsemble, PlanningNetwork, ensemble_loss, gaussian_nll


class Normalizer(nn.Module):
    """Per-feature standardisation fitted to data; its statistics live in the state dict."""

    def __init__(self, dim: int, eps: float = 1e-6):
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def fit(self, x: Tensor) -> None:
        """x ``[N, dim]``. A feature that is constant in the data (a goal that has not changed
        yet) keeps scale 1: dividing by a near-zero std would blow up any new value of it."""
        self.mean.copy_(x.mean(0))
        std = x.std(0, unbiased=False)
        self.std.copy_(torch.where(std < self.eps, torch.ones_like(std), std))

    def forward(self, x: Tensor) -> Tensor:
        return (x - self.mean) / self.std


class EnsembleView:
    """The ensemble's planning view (``pets.models.base.PlanningView``): the elite members'
    ``PlanningNetwork`` behind the model's preprocessing and output layout."""

    def __init__(self, network: PlanningNetwork, obs_preprocess: Callable[[Tensor], Tensor],
                 predicted_dims: Tensor | None, learned_reward: bool, learned_termination: bool):
        self.network, self.obs_preprocess = network, obs_preprocess
        self.members, self.probabilistic, self.out_dim = network.members, network.probabilistic, network.out_dim
        # The output layout: state deltas (of the observation entries ``predicted_dims``, or of
        # all of them, in order), then the learned reward and termination flag, if any.
        self.predicted_dims = predicted_dims
        self.learned_reward, self.learned_termination = learned_reward, learned_termination
        self.predicted_count = self.out_dim - learned_reward - learned_termination

    def distribution(self, obs: Tensor, action: Tensor) -> tuple[Tensor, Tensor | None]:
        return self.network(torch.cat([self.obs_preprocess(obs), action], dim=-1))

    def advance(self, obs: Tensor, out: Tensor) -> tuple[Tensor, Tensor]:
        """Observation entries the model does not predict (a goal) stay as they are."""
        k = self.predicted_count
        if self.predicted_dims is None:
            return obs + out[..., :k], out[..., k:]
        return obs.index_add(-1, self.predicted_dims, out[..., :k]), out[..., k:]


def holdout_mask(n: int, ratio: float, salt: int = 0, block: int = 1) -> np.ndarray:
    """``[n]`` bool: which of transitions ``0 .. n-1`` are held out for early stopping and the
    choice of elites. Transition ``i``'s answer depends on ``i`` (and ``salt``, ``block``) alone,
    so it is the same in every fit however much data follows: no fit early-stops on data an
    earlier fit trained on. A golden-ratio (Weyl) sequence spreads the held-out share evenly
    over time, in blocks of ``block`` consecutive transitions (whole blocks are held out, so
    that multi-step training finds runs of training transitions). At least one transition is
    held out and one trained on once there are two."""
    position = ((np.arange(n) // block) * 0.6180339887498949 + salt * 0.7548776662466927) % 1.0
    mask = position < ratio
    if n >= 2 and not mask.any():
        mask[np.argmin(position)] = True
    if n >= 2 and mask.all():
        mask[np.argmax(position)] = False
    if n < 2:
        mask[:] = False
    return mask


def rollout_starts(data: Transitions, train: np.ndarray, steps: int) -> np.ndarray:
    """Indices ``i`` where transitions ``i .. i + steps - 1`` are all in the training split
    (``train [N]`` bool) and follow each other within one episode (each one's next observation is
    the following one's observation, and none terminates before the last)."""
    n = len(data.obs)
    if n < steps:
        return np.zeros(0, dtype=np.int64)
    joined = np.all(data.next_obs[:-1] == data.obs[1:], axis=-1)  # [N - 1]: i and i + 1 are consecutive
    if data.terminated is not None:
        joined &= ~np.asarray(data.terminated[:-1], dtype=bool).reshape(-1)
    ok = train[: n - steps + 1].copy()
    for j in range(1, steps):
        ok &= train[j: n - steps + 1 + j] & joined[j - 1: n - steps + j]
    return np.flatnonzero(ok)


class EnsembleModel(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, cfg: ModelConfig,
                 obs_preprocess: Callable[[Tensor], Tensor] = lambda obs: obs,
                 learn_reward: bool = False, learn_termination: bool = False,
                 static_obs: tuple[int, ...] = (), holdout_salt: int = 0):
        super().__init__()
        self.cfg = cfg
        self.holdout_salt = holdout_salt
        """Varies which transitions are held out (``holdout_mask``) between runs (the trainer passes its seed)."""
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.learn_reward, self.learn_termination = learn_reward, learn_termination
        # Observation entries that do not change within an episode (goals) are not predicted.
        predicted = [i for i in range(obs_dim) if i not in set(static_obs)]
        self.predicted_dims = None if len(predicted) == obs_dim else torch.tensor(predicted)
        self.obs_preprocess = obs_preprocess
        feature_dim = obs_preprocess(torch.zeros(1, obs_dim)).shape[-1]
        self.input_normalizer = Normalizer(feature_dim + act_dim)
        out_dim = len(predicted) + learn_reward + learn_termination
        # Identity unless cfg.normalize_targets: the network then predicts standardised targets.
        self.target_normalizer = Normalizer(out_dim)
        self.ensemble = GaussianEnsemble(
            cfg.members, feature_dim + act_dim, out_dim, cfg.hidden_size,
            cfg.num_layers, cfg.activation, cfg.probabilistic, cfg.learn_logvar_bounds, cfg.init_max_logvar,
            cfg.init_min_logvar)
        self.register_buffer("elites", torch.arange(cfg.elites))

    @property
    def device(self) -> torch.device:
        return self.elites.device

    def inputs(self, obs: Tensor, action: Tensor) -> Tensor:
        """obs ``[..., obs_dim]``, action ``[..., act_dim]`` -> network input ``[..., in]``."""
        return self.input_normalizer(self.inputs_raw(obs, action))

    def inputs_raw(self, obs: Tensor, action: Tensor) -> Tensor:
        return torch.cat([self.obs_preprocess(obs), action], dim=-1)

    def predict_delta(self, obs: Tensor, action: Tensor, members: Tensor | None = None
                      ) -> tuple[Tensor, Tensor | None]:
        """obs ``[B, N, obs_dim]``, action ``[B, N, act_dim]`` -> mean, logvar of the targets
        (``targets()``'s layout, in their own units) ``[B, N, out]``; row ``b`` goes through
        member ``members[b]``."""
        mean, logvar = self.ensemble(self.inputs(obs, action), members)
        shift, scale = self.target_normalizer.mean, self.target_normalizer.std
        return mean * scale + shift, None if logvar is None else logvar + 2 * scale.log()

    def targets(self, data: Transitions, obs: Tensor) -> Tensor:
        """``[N, out]``: next_obs - obs (predicted entries), then the reward and termination if learned."""
        delta = torch.as_tensor(data.next_obs, dtype=torch.float32, device=obs.device) - obs
        columns = [delta if self.predicted_dims is None else delta[:, self.predicted_dims.to(obs.device)]]
        for learned, values in ((self.learn_reward, data.reward), (self.learn_termination, data.terminated)):
            if learned:
                if values is None:
                    raise ValueError("this model learns rewards/terminations: the data must include them")
                columns.append(torch.as_tensor(values, dtype=torch.float32, device=obs.device).view(-1, 1))
        return torch.cat(columns, dim=-1)

    def planning_network(self, dtype: torch.dtype = torch.float32) -> PlanningNetwork:
        """The elite members, frozen for planning, with the input normalisation and the target
        de-normalisation folded in: network inputs ``[preprocess(obs), action]``, raw units out."""
        return PlanningNetwork(self.ensemble, self.elites, self.input_normalizer.mean, self.input_normalizer.std,
                               dtype, output_shift=self.target_normalizer.mean, output_scale=self.target_normalizer.std)

    def planning_view(self, dtype: torch.dtype = torch.float32) -> EnsembleView:
        """The model seen by the planner: raw observations and actions in, next observations out."""
        self.eval()
        predicted_dims = None if self.predicted_dims is None else self.predicted_dims.to(self.device)
        return EnsembleView(self.planning_network(dtype), self.obs_preprocess, predicted_dims,
                            self.learn_reward, self.learn_termination)

    # --- training ----------------------------------------------------------------------------
    def fit(self, data: Transitions, generator: np.random.Generator,
            on_epoch: Callable[[], None] | None = None) -> list[dict[str, float]]:
        """Train on all ``data``; returns one flat metrics dict per epoch. ``on_epoch`` is called
        before every epoch (the trainer keeps its thread count up to date there)."""
        cfg = self.cfg
        device = self.device
        for name, values in data._asdict().items():
            if values is not None and not np.isfinite(values).all():
                row = int(np.flatnonzero(~np.isfinite(values).reshape(len(values), -1).all(1))[0])
                raise FloatingPointError(f"the model's training data is non-finite (NaN or inf in {name} of "
                                         f"transition {row}); check the env's observations and rewards")
        obs = torch.as_tensor(data.obs, dtype=torch.float32, device=device)
        action = torch.as_tensor(data.action, dtype=torch.float32, device=device)
        target = self.targets(data, obs)
        n = len(obs)
        # Multi-step training holds out whole blocks of rollout_steps transitions (else a 10%
        # holdout spread evenly leaves almost no run of 10 training transitions in a row).
        mask = holdout_mask(n, cfg.holdout_ratio, self.holdout_salt, block=cfg.rollout_steps)
        holdout, train = np.flatnonzero(mask), np.flatnonzero(~mask)
        n_holdout = len(holdout)

        with torch.no_grad():
            self.input_normalizer.fit(self.inputs_raw(obs[train], action[train]))
            if cfg.normalize_targets:
                self.target_normalizer.fit(target[train])
        x = self.inputs(obs, action).detach()
        target = self.target_normalizer(target).detach()
        members = self.ensemble.members
        steps, pool = cfg.rollout_steps, train  # pool: the rows (sequence starts) batches are drawn from
        if steps > 1:
            if self.learn_reward or self.learn_termination:
                raise ValueError("model.rollout_steps > 1 needs the task's reward and termination functions: "
                                 "this model learns them")
            pool = rollout_starts(data, ~mask, steps)
            starts = len(pool)
            if starts == 0:  # no run of that many consecutive training transitions yet
                steps, pool = 1, train
            next_obs = torch.as_tensor(data.next_obs, dtype=torch.float32, device=device)
            rollout_metrics = {"model/rollout_steps": float(steps), "model/rollout_starts": float(starts)}
        if cfg.bootstrap and members > 1:
            member_rows = pool[generator.integers(0, len(pool), size=(members, len(pool)))]
        else:
            member_rows = np.broadcast_to(pool, (members, len(pool))).copy()

        optimizer = self._optimizer()
        best_mse = torch.full((members,), float("inf"))
        best_state = copy.deepcopy(self.ensemble.state_dict())
        epochs_since_improvement = 0
        history = []
        for epoch in range(cfg.max_epochs):
            if on_epoch is not None:
                on_epoch()
            self.ensemble.train()
            losses = []
            shuffled = generator.permuted(member_rows, axis=1)
            for start in range(0, shuffled.shape[1], cfg.batch_size):
                rows = torch.as_tensor(shuffled[:, start:start + cfg.batch_size], device=device)
                if steps == 1:
                    loss = self.ensemble.loss(x[rows], target[rows], cfg.logvar_bound_coef)
                else:
                    loss = self._rollout_loss(rows, obs, action, next_obs, steps)
                if not torch.isfinite(loss):
                    raise FloatingPointError(
                        f"model training produced a non-finite loss ({loss.item()}) at epoch "
                        f"{epoch}; check the data for NaN/inf or lower model.lr")
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                losses.append(loss.item() / members)
            mse, nll = self.evaluate(x[holdout], target[holdout]) if n_holdout else (
                torch.zeros(members), torch.zeros(members))
            improved = mse < 0.99 * best_mse  # at least 1% better, per member
            if improved.any():
                best_mse = torch.where(improved, mse, best_mse)
                best_state = self._merge_best(best_state, improved)
                epochs_since_improvement = 0
            else:
                epochs_since_improvement += 1
            history.append({"model/train_loss": float(np.mean(losses)),
                            "model/holdout_mse": mse.mean().item(),
                            "model/holdout_nll": nll.mean().item()})
            if epochs_since_improvement >= cfg.patience:
                break
        self.ensemble.load_state_dict(best_state)
        mse, nll = self.evaluate(x[holdout], target[holdout]) if n_holdout else (best_mse, best_mse)
        self.elites.copy_(torch.argsort(mse)[: self.cfg.elites].to(device))
        history[-1] |= {"model/holdout_mse_best": mse.mean().item(), "model/holdout_nll_best": nll.mean().item()}
        if cfg.rollout_steps > 1:
            history[-1] |= rollout_metrics
        history[-1] |= self._final_metrics(x, target, train, holdout if n_holdout else train)
        return history

    def _rollout_loss(self, rows: Tensor, obs: Tensor, action: Tensor, next_obs: Tensor, steps: int) -> Tensor:
        """The mean over ``steps`` of the ensemble loss along each member's own open-loop
        prediction from ``obs[rows]`` (``rows [members, B]`` sequence starts): at step j the input
        is the member's predicted state, the target the true next state's difference from it."""
        shift, scale = self.target_normalizer.mean, self.target_normalizer.std
        dims = self.predicted_dims.to(obs.device) if self.predicted_dims is not None else None
        state, total = obs[rows], 0.0
        for j in range(steps):
            mean, logvar = self.ensemble(self.inputs(state, action[rows + j]))
            gap = next_obs[rows + j] - state
            target = ((gap if dims is None else gap[..., dims]) - shift) / scale
            total = total + ensemble_loss(mean, logvar, target, self.ensemble.min_logvar, self.ensemble.max_logvar,
                                          self.cfg.logvar_bound_coef)
            delta = mean * scale + shift
            state = state + delta if dims is None else state.index_add(-1, dims, delta)
        return total / steps

    @torch.no_grad()
    def _final_metrics(self, x: Tensor, target: Tensor, train: np.ndarray, holdout: np.ndarray) -> dict[str, float]:
        """Per member and for the elites: train and holdout MSE and NLL (in the network's
        target units); statistics of the predicted log-variance on the holdout split."""
        elites = self.elites.cpu()
        metrics = {}
        for split, rows in (("train", train), ("holdout", holdout)):
            mse, nll = self.evaluate(x[rows], target[rows])
            for member in range(len(mse)):
                metrics[f"model/member_{member}/{split}_mse"] = mse[member].item()
                metrics[f"model/member_{member}/{split}_nll"] = nll[member].item()
            metrics[f"model/elite/{split}_mse"] = mse[elites].mean().item()
            metrics[f"model/elite/{split}_nll"] = nll[elites].mean().item()
        if self.cfg.probabilistic:
            _, logvar = self.ensemble(x[holdout].unsqueeze(0).expand(self.ensemble.members, -1, -1))
            logvar = logvar[self.elites]
            metrics |= {"model/logvar/mean": logvar.mean().item(), "model/logvar/min": logvar.min().item(),
                        "model/logvar/max": logvar.max().item(),
                        "model/logvar/upper_bound_mean": self.ensemble.max_logvar.mean().item(),
                        "model/logvar/lower_bound_mean": self.ensemble.min_logvar.mean().item()}
        return metrics

    @torch.no_grad()
    def evaluate(self, x: Tensor, target: Tensor) -> tuple[Tensor, Tensor]:
        """Per-member held-out MSE and NLL ``[B]`` on normalised inputs ``x [N, in]``."""
        self.ensemble.eval()
        mean, logvar = self.ensemble(x.unsqueeze(0).expand(self.ensemble.members, -1, -1))
        target = target.unsqueeze(0)
        mse = ((mean - target) ** 2).mean(dim=(1, 2))
        nll = gaussian_nll(mean, logvar, target) if logvar is not None else mse
        return mse.cpu(), nll.cpu()

    def _optimizer(self) -> torch.optim.Optimizer:
        weights = self.ensemble.weight_parameters()
        weight_ids = {id(p) for p in weights}
        others = [p for p in self.ensemble.parameters() if id(p) not in weight_ids and p.requires_grad]
        # The fused kernel updates every tensor in one call; on CPU, where a batch-32 step is
        # mostly per-op overhead, that took a half-cheetah step (5 x 4x200) from 5.5 to 3.9 ms.
        decays = self.cfg.layer_weight_decay
        if decays is None:
            groups = [{"params": weights, "weight_decay": self.cfg.weight_decay}]
        else:
            if len(decays) != len(weights):
                raise ValueError(f"model.layer_weight_decay has {len(decays)} values; this model has {len(weights)} "
                                 "weight layers (num_layers hidden and the output)")
            groups = [{"params": [w], "weight_decay": float(d)} for w, d in zip(weights, decays)]
        return torch.optim.Adam([*groups, {"params": others, "weight_decay": 0.0}], lr=self.cfg.lr, fused=True)

    def _merge_best(self, best_state: dict[str, Tensor], improved: Tensor) -> dict[str, Tensor]:
        """Take the current weights of the members that improved; keep the rest."""
        merged = {}
        current = self.ensemble.state_dict()
        for key, value in current.items():
            if value.shape[0] == len(improved) and value.dim() == 3:
                mask = improved.to(value.device).view(-1, 1, 1)
                merged[key] = torch.where(mask, value, best_state[key]).clone()
            else:
                merged[key] = value.clone()
        return merged
