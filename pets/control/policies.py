"""PILCO's policies: a linear map and a radial-basis-function network, squashed into the action
bounds by ``u_max * sin(.)`` (Deisenroth et al., TPAMI 2015) or the MATLAB reference's
``u_max (9 sin + sin 3.) / 8`` (``squash="gsat"``), each with the exact moments of its action
at a Gaussian input.

``moments(mean [Dz], cov [Dz, Dz])`` -> (``Gaussian`` of the action ``[F]``, ``cov[z, u] [Dz, F]``);
``forward(z [..., Dz])`` -> actions ``[..., F]`` for acting. Parameters are float64 ``nn``
parameters, so that policy search can run L-BFGS over them with autograd through the whole
propagation.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from pets.models.gp import GPParameters, se_kernel, se_moments
from pets.models.moments import SQUASHES, Gaussian


class LinearPolicy(nn.Module):
    """``u = u_max sin(A z + b)``."""

    def __init__(self, in_dim: int, u_max: Tensor, generator: torch.Generator | None = None, squash: str = "sin"):
        super().__init__()
        self._squash, self._squash_moments = SQUASHES[squash]
        u_max = torch.as_tensor(u_max, dtype=torch.float64)
        self.register_buffer("u_max", u_max)
        self.weight = nn.Parameter(0.1 * torch.randn(len(u_max), in_dim, generator=generator, dtype=torch.float64))
        self.bias = nn.Parameter(torch.zeros(len(u_max), dtype=torch.float64))

    def forward(self, z: Tensor) -> Tensor:
        return self._squash(z.double() @ self.weight.T + self.bias, self.u_max)

    def moments(self, mean: Tensor, cov: Tensor) -> tuple[Gaussian, Tensor]:
        pre_mean, pre_cov = self.weight @ mean + self.bias, self.weight @ cov @ self.weight.T
        action, pre_cross = self._squash_moments(pre_mean, pre_cov, self.u_max)
        # cov[z, u] = cov[z, pre] cov[pre]^-1 cov[pre, u], with cov[z, pre] = S A^T.
        return action, cov @ self.weight.T @ torch.linalg.solve(pre_cov + 1e-12 * torch.eye(len(pre_cov),
                                                                dtype=pre_cov.dtype), pre_cross)


class RBFPolicy(nn.Module):
    """``u = u_max sin(sum_i w_i exp(-(z - c_i)^T L^-1 (z - c_i) / 2))``: ``n`` centres, one
    lengthscale per input dimension and output (PILCO's RBF controller, a deterministic GP).

    As in the MATLAB reference, the parameters are pseudo-inputs (the centres) and
    pseudo-targets ``y``, the pre-squash output the policy should give at its centres, and the
    weights are the GP's ``w = (K + 0.01^2 I)^-1 y``: a target moves the output where its centre
    is, where a raw weight moves every overlapping basis function at once (centres drawn close
    together make the weights nearly collinear and policy search ill-conditioned)."""

    target_noise = 0.01

    def __init__(self, in_dim: int, u_max: Tensor, centres: int = 50, generator: torch.Generator | None = None,
                 centre_mean: Tensor | None = None, centre_std: Tensor | None = None, ignored: tuple[int, ...] = (),
                 squash: str = "sin"):
        super().__init__()
        self._squash, self._squash_moments = SQUASHES[squash]
        u_max = torch.as_tensor(u_max, dtype=torch.float64)
        self.register_buffer("u_max", u_max)
        location = torch.zeros(in_dim, dtype=torch.float64) if centre_mean is None else centre_mean.double()
        spread = torch.ones(in_dim, dtype=torch.float64) if centre_std is None else centre_std.double()
        self.centres = nn.Parameter(location + spread * torch.randn(centres, in_dim, generator=generator,
                                                                    dtype=torch.float64))
        self.targets = nn.Parameter(0.1 * torch.randn(len(u_max), centres, generator=generator, dtype=torch.float64))
        self.log_lengthscales = nn.Parameter(torch.log(spread).expand(len(u_max), -1).clone())
        # Inputs the policy does not see (e.g. a raw angle beside its sin and cos, as the MATLAB
        # reference's policy sees only sin and cos): a fixed lengthscale of 1e4, so the kernel is
        # flat in them and the moments stay exact.
        mask = torch.zeros(in_dim, dtype=torch.bool)
        mask[list(ignored)] = True
        self.register_buffer("ignored", mask)

    def _params(self) -> GPParameters:
        zeros = torch.zeros(len(self.u_max), dtype=torch.float64)
        flat = torch.full_like(self.log_lengthscales, math.log(1e4))
        lengths = torch.where(self.ignored, flat, self.log_lengthscales)
        return GPParameters(lengths, zeros, zeros - 20.0)  # signal 1; noise unused

    @property
    def weights(self) -> Tensor:
        """``[F, n]``: ``(K + 0.01^2 I)^-1 y`` per output (differentiable in centres, targets, lengthscales)."""
        params = self._params()
        gram = se_kernel(self.centres, self.centres, params)
        eye = torch.eye(len(self.centres), dtype=gram.dtype)
        return torch.linalg.solve(gram + self.target_noise**2 * eye, self.targets[..., None])[..., 0]

    def pre_squash(self, z: Tensor) -> Tensor:
        """``z [N, Dz]`` -> the network's output before the squash ``[N, F]``."""
        return torch.einsum("emn,en->me", se_kernel(z.double(), self.centres, self._params()), self.weights)

    def forward(self, z: Tensor) -> Tensor:
        pre = self.pre_squash(z.reshape(-1, z.shape[-1]))
        return self._squash(pre, self.u_max).reshape(*z.shape[:-1], len(self.u_max))

    def moments(self, mean: Tensor, cov: Tensor) -> tuple[Gaussian, Tensor]:
        pre = se_moments(self.centres, self.weights, self._params(), mean, cov)
        action, pre_cross = self._squash_moments(pre.mean, pre.covariance, self.u_max)
        inverse = torch.linalg.solve(pre.covariance + 1e-12 * torch.eye(len(pre.mean), dtype=pre.mean.dtype),
                                     pre_cross)
        return action, pre.input_output @ inverse
