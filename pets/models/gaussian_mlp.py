"""A probabilistic ensemble of MLPs evaluated as one batched matmul per layer.

Every layer holds weights ``[members, in, out]``; inputs are ``[members, N, in]``. There is
no Python loop over members anywhere.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn
from torch.nn import functional as F

ACTIVATIONS = {"silu": nn.SiLU, "relu": nn.ReLU, "elu": nn.ELU, "tanh": nn.Tanh}
# For inference on temporaries: the same functions, overwriting their input.
INPLACE_ACTIVATIONS = {"silu": lambda x: F.silu(x, inplace=True), "relu": torch.relu_,
                       "elu": lambda x: F.elu(x, inplace=True), "tanh": torch.tanh_}


def gaussian_head(out: Tensor, out_dim: int, probabilistic: bool, min_logvar: Tensor, max_logvar: Tensor
                  ) -> tuple[Tensor, Tensor | None]:
    """Split the last layer's output into mean and soft-bounded log-variance:
    ``max - softplus(max - lv)``, then ``min + softplus(lv - min)``."""
    if not probabilistic:
        return out, None
    mean, raw_logvar = out.split(out_dim, dim=-1)
    return mean, soft_bounded_logvar(raw_logvar, min_logvar, max_logvar)


def soft_bounded_logvar(raw_logvar: Tensor, min_logvar: Tensor, max_logvar: Tensor) -> Tensor:
    """``min + softplus((max - softplus(max - raw)) - min)``: smooth, so that a log-variance
    pressed against a bound still gets a gradient."""
    logvar = max_logvar - F.softplus(max_logvar - raw_logvar)
    return min_logvar + F.softplus(logvar - min_logvar)


class EnsembleLinear(nn.Module):
    """``y[b] = x[b] @ W[b] + bias[b]`` for every member ``b`` at once."""

    def __init__(self, members: int, in_features: int, out_features: int):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(members, in_features, out_features))
        self.bias = nn.Parameter(torch.zeros(members, 1, out_features))
        # Truncated normal with std 1 / (2 sqrt(fan_in)), as in Chua et al.'s code.
        nn.init.trunc_normal_(self.weight, std=1.0 / (2.0 * math.sqrt(in_features)))

    def forward(self, x: Tensor, members: Tensor | None = None) -> Tensor:
        """x ``[B, N, in]`` -> ``[B, N, out]``; ``members [B]`` selects a subset of weights."""
        weight, bias = self.weight, self.bias
        if members is not None:
            weight, bias = weight[members], bias[members]
        return torch.baddbmm(bias, x, weight)


class GaussianEnsemble(nn.Module):
    """B MLPs that each output a Gaussian (mean, log-variance) or, if deterministic, a mean.

    Log-variances are squashed softly into ``[min_logvar, max_logvar]``:
    ``max - softplus(max - lv)`` then ``min + softplus(lv - min)``. The bounds are per output
    dimension and, if ``learn_logvar_bounds``, trained (the loss then adds
    ``coef * (sum(max) - sum(min))`` so that they do not simply open up).
    """

    def __init__(self, members: int, in_dim: int, out_dim: int, hidden_size: int = 200,
                 num_layers: int = 3, activation: str = "silu", probabilistic: bool = True,
                 learn_logvar_bounds: bool = True, init_max_logvar: float = 0.5,
                 init_min_logvar: float = -10.0):
        super().__init__()
        self.members, self.in_dim, self.out_dim = members, in_dim, out_dim
        self.probabilistic = probabilistic
        sizes = [in_dim] + [hidden_size] * num_layers
        self.hidden = nn.ModuleList(EnsembleLinear(members, a, b) for a, b in zip(sizes[:-1], sizes[1:]))
        self.activation_name = activation
        self.activation = ACTIVATIONS[activation]()
        self.head = EnsembleLinear(members, sizes[-1], 2 * out_dim if probabilistic else out_dim)
        self.max_logvar = nn.Parameter(torch.full((1, 1, out_dim), init_max_logvar),
                                       requires_grad=learn_logvar_bounds)
        self.min_logvar = nn.Parameter(torch.full((1, 1, out_dim), init_min_logvar),
                                       requires_grad=learn_logvar_bounds)

    def forward(self, x: Tensor, members: Tensor | None = None) -> tuple[Tensor, Tensor | None]:
        """x ``[B, N, in]`` -> mean ``[B, N, out]``, logvar ``[B, N, out]`` (None if deterministic)."""
        h = x
        for layer in self.hidden:
            h = self.activation(layer(h, members))
        return gaussian_head(self.head(h, members), self.out_dim, self.probabilistic, self.min_logvar,
                             self.max_logvar)

    def loss(self, x: Tensor, target: Tensor, logvar_bound_coef: float = 0.01) -> Tensor:
        """Training loss summed over members: Gaussian NLL (or MSE) per member, plus the bound
        regulariser. x ``[B, N, in]``, target ``[B, N, out]``."""
        mean, logvar = self(x)
        return ensemble_loss(mean, logvar, target, self.min_logvar, self.max_logvar, logvar_bound_coef)

    def weight_parameters(self) -> list[nn.Parameter]:
        """The matmul weights: what weight decay applies to."""
        return [layer.weight for layer in [*self.hidden, self.head]]


def ensemble_loss(mean: Tensor, logvar: Tensor | None, target: Tensor, min_logvar: Tensor, max_logvar: Tensor,
                  logvar_bound_coef: float) -> Tensor:
    """Summed over members: the Gaussian NLL (MSE where ``logvar`` is None) of ``target``
    ``[B, N, out]``, plus ``coef * (sum(max) - sum(min))`` so that learned bounds stay tight."""
    if logvar is None:
        return ((mean - target) ** 2).mean(dim=(1, 2)).sum()
    nll = gaussian_nll(mean, logvar, target).sum()
    return nll + logvar_bound_coef * (max_logvar.sum() - min_logvar.sum())


def gaussian_nll(mean: Tensor, logvar: Tensor, target: Tensor) -> Tensor:
    """Per-member NLL ``[B]`` of ``target`` under N(mean, exp(logvar)) without the constant
    0.5 log(2 pi), averaged over samples and output dimensions."""
    inv_var = torch.exp(-logvar)
    per_element = (mean - target) ** 2 * inv_var + logvar
    return 0.5 * per_element.mean(dim=(1, 2))


class PlanningNetwork:
    """An inference-only copy of some members of a ``GaussianEnsemble``, for the planner.

    The weights of the planning members are sliced out once and cast to ``dtype`` (bf16 on
    hardware with fast bf16 matmuls); an affine input normalisation ``(x - shift) / scale`` is
    folded into the first layer, and an output de-normalisation ``y * scale + shift`` into the
    last (the log-variance moves by ``2 log scale``, its soft bounds with it). Inputs and
    outputs stay fp32: only the matmuls and activations run in ``dtype``.
    """

    def __init__(self, ensemble: GaussianEnsemble, members: Tensor, input_shift: Tensor,
                 input_scale: Tensor, dtype: torch.dtype = torch.float32, *,
                 output_shift: Tensor | None = None, output_scale: Tensor | None = None):
        layers = [*ensemble.hidden, ensemble.head]
        out_dim = ensemble.out_dim
        with torch.no_grad():
            weights = [layer.weight[members].float() for layer in layers]
            biases = [layer.bias[members].float() for layer in layers]
            # W0 ((x - shift) / scale) + b0 = (W0 / scale) x + (b0 - (shift / scale) W0)
            biases[0] = biases[0] - (input_shift / input_scale).view(1, 1, -1) @ weights[0]
            weights[0] = weights[0] / input_scale.view(1, -1, 1)
            self.max_logvar = ensemble.max_logvar.detach().float()
            self.min_logvar = ensemble.min_logvar.detach().float()
            if output_scale is not None:
                shift = torch.zeros_like(output_scale) if output_shift is None else output_shift
                weights[-1][..., :out_dim] *= output_scale
                biases[-1][..., :out_dim] = biases[-1][..., :out_dim] * output_scale + shift
                if ensemble.probabilistic:
                    # softplus bounds commute with a shift applied to the value and both bounds
                    log_var_shift = 2 * output_scale.log()
                    biases[-1][..., out_dim:] += log_var_shift
                    self.max_logvar = self.max_logvar + log_var_shift
                    self.min_logvar = self.min_logvar + log_var_shift
        self.weights = [w.to(dtype).contiguous() for w in weights]
        self.biases = [b.to(dtype).contiguous() for b in biases]
        self.dtype = dtype
        self.activation = INPLACE_ACTIVATIONS[ensemble.activation_name]
        self.out_dim = out_dim
        self.probabilistic = ensemble.probabilistic
        self.members = len(members)

    def __call__(self, x: Tensor) -> tuple[Tensor, Tensor | None]:
        """Raw (unnormalised) inputs ``[members, N, in]`` fp32 -> fp32 mean, logvar ``[members, N, out]``."""
        h = x.to(self.dtype)
        for weight, bias in zip(self.weights[:-1], self.biases[:-1]):
            h = self.activation(torch.baddbmm(bias, h, weight))
        out = torch.baddbmm(self.biases[-1], h, self.weights[-1]).float()
        return gaussian_head(out, self.out_dim, self.probabilistic, self.min_logvar, self.max_logvar)
