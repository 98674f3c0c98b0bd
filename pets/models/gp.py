"""Gaussian-process dynamics: exact GPs with squared-exponential ARD kernels, one per output,
and their prediction at a Gaussian input by exact moment matching (PILCO; Deisenroth &
Rasmussen, ICML 2011; Deisenroth, Fox & Rasmussen, TPAMI 2015).

Output ``a`` has kernel ``k_a(x, x') = s_a^2 exp(-(x - x')^T L_a^-1 (x - x') / 2)`` with
``L_a = diag(l_a^2)``, noise variance ``n_a^2`` and zero prior mean (the targets are state
differences: the prior next state is the current one). At an input ``x ~ N(mu, S)`` the
prediction ``f(x)`` is not Gaussian; ``moment_match`` gives its exact mean, covariance and the
input-output covariance ``cov[x, f(x)]``, which is what PILCO chains through the horizon.

All math is float64 and batched over outputs (``[E, ...]``); nothing loops over data points.
``fit_hyperparameters`` maximises the marginal likelihood under a guard against degenerate fits.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import Tensor


class GPParameters(NamedTuple):
    log_lengthscales: Tensor
    """``[E, D]``: log l_a per output and input dimension."""
    log_signal_std: Tensor
    """``[E]``: log s_a."""
    log_noise_std: Tensor
    """``[E]``: log n_a."""


class Moments(NamedTuple):
    mean: Tensor
    """``[E]``: E[f(x)]."""
    covariance: Tensor
    """``[E, E]``: cov[f(x)], the model's own uncertainty (and the noise) included."""
    input_output: Tensor
    """``[D, E]``: cov[x, f(x)]."""


def se_kernel(a: Tensor, b: Tensor, params: GPParameters) -> Tensor:
    """``a [N, D]``, ``b [M, D]`` -> ``[E, N, M]`` kernel matrices, one per output."""
    inverse_lengths = torch.exp(-params.log_lengthscales)[:, None, :]  # [E, 1, D]
    squared = torch.cdist(a[None] * inverse_lengths, b[None] * inverse_lengths).square()
    return torch.exp(2 * params.log_signal_std)[:, None, None] * torch.exp(-0.5 * squared)


class ExactGP:
    """The posterior of independent GPs (one per output) given inputs ``X [n, D]`` and targets
    ``Y [n, E]``: ``beta_a = (K_a + n_a^2 I)^-1 y_a`` and the inverse kept for variances. A
    Cholesky that fails is retried with growing jitter (and the jitter reported)."""

    def __init__(self, inputs: Tensor, targets: Tensor, params: GPParameters, max_tries: int = 6):
        self.inputs, self.targets = inputs.double(), targets.double()
        self.params = GPParameters(*(p.double() for p in params))
        n = len(self.inputs)
        noise = torch.exp(2 * self.params.log_noise_std)[:, None, None] * torch.eye(n, dtype=torch.float64)
        gram = se_kernel(self.inputs, self.inputs, self.params) + noise
        self.jitter = 0.0
        for attempt in range(max_tries):
            cholesky, info = torch.linalg.cholesky_ex(gram + self.jitter * torch.eye(n, dtype=torch.float64))
            if not info.any():
                break
            self.jitter = 1e-8 * gram.diagonal(dim1=-2, dim2=-1).mean().item() * 10**attempt
        else:
            raise torch.linalg.LinAlgError(f"the GP's kernel matrix is not positive definite even with jitter "
                                           f"{self.jitter:.2e}")
        self.cholesky = cholesky  # [E, n, n]
        self.inverse = torch.cholesky_inverse(cholesky)  # (K + n^2 I)^-1, [E, n, n]
        self.beta = torch.cholesky_solve(self.targets.T[..., None], cholesky)[..., 0]  # [E, n]

    def predict(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """At points ``x [M, D]``: posterior mean ``[M, E]`` and variance of f (noise excluded) ``[M, E]``."""
        cross = se_kernel(x.double(), self.inputs, self.params)  # [E, M, n]
        mean = torch.einsum("emn,en->me", cross, self.beta)
        reduction = torch.einsum("emn,enk,emk->me", cross, self.inverse, cross)
        return mean, torch.exp(2 * self.params.log_signal_std)[None] - reduction

    def moment_match(self, mean: Tensor, covariance: Tensor, noise: bool = True) -> Moments:
        """Exact moments of ``f(x)`` for ``x ~ N(mean [D], covariance [D, D])`` (with the
        observation noise added to the covariance where ``noise``)."""
        return se_moments(self.inputs, self.beta, self.params, mean, covariance, self.inverse, noise)


def se_moments(inputs: Tensor, beta: Tensor, params: GPParameters, mean: Tensor, covariance: Tensor,
               inverse: Tensor | None = None, noise: bool = False) -> Moments:
    """Moments of ``f(x) = sum_i beta_ai k_a(x, inputs_i)`` per output ``a`` for ``x ~ N(mean,
    covariance)``: a GP's posterior mean, plus its own variance where ``inverse``
    (``(K + n^2 I)^-1 [E, n, n]``) is given; without it the map is deterministic (an RBF network,
    as PILCO's RBF policy). inputs ``[n, D]``, beta ``[E, n]``."""
    mean, covariance = mean.to(inputs.dtype), covariance.to(inputs.dtype)
    D = len(mean)
    eye = torch.eye(D, dtype=torch.float64)
    lengths_sq = torch.exp(2 * params.log_lengthscales)  # [E, D], diagonal of L_a
    signal_var = torch.exp(2 * params.log_signal_std)  # [E]
    nu = inputs - mean  # [n, D]

    # Mean: q_ai = s_a^2 |S L_a^-1 + I|^-1/2 exp(-nu_i^T (S + L_a)^-1 nu_i / 2).
    s_plus_l = covariance[None] + torch.diag_embed(lengths_sq)  # [E, D, D]
    solved = torch.linalg.solve(s_plus_l, nu.T[None].expand(len(beta), -1, -1))  # [E, D, n]
    determinant = torch.linalg.det(covariance[None] / lengths_sq[:, None, :] + eye)  # [E]
    q = signal_var[:, None] / determinant.sqrt()[:, None] * torch.exp(-0.5 * (nu.T[None] * solved).sum(1))
    weighted = beta * q  # [E, n]
    out_mean = weighted.sum(1)

    # Input-output covariance: S (S + L_a)^-1 sum_i beta_ai q_ai nu_i.
    input_output = covariance @ torch.einsum("edn,en->de", solved, weighted)

    # Covariance: Q_ab,ij = k_a(x_i, mu) k_b(x_j, mu) |R|^-1/2 exp(z^T R^-1 S z / 2), with
    # R = S (L_a^-1 + L_b^-1) + I and z = L_a^-1 nu_i + L_b^-1 nu_j.
    inverse_lengths = 1.0 / lengths_sq  # [E, D]
    scaled = nu[None] * inverse_lengths[:, None, :]  # [E, n, D]: L_a^-1 nu_i
    log_k = torch.log(signal_var)[:, None] - 0.5 * (nu[None] * scaled).sum(-1)  # [E, n]: log k_a(x_i, mu)
    R = covariance[None, None] * (inverse_lengths[:, None, None, :] + inverse_lengths[None, :, None, :]) + eye
    M = torch.linalg.solve(R, covariance[None, None].expand_as(R))  # [E, E, D, D]: R^-1 S
    # z^T M z = u^T M u + u^T M w + w^T M u + w^T M w, u = L_a^-1 nu_i, w = L_b^-1 nu_j.
    uM = torch.einsum("aid,abdk->abik", scaled, M)  # [E, E, n, D]
    wM = torch.einsum("bjd,abdk->abjk", scaled, M)  # [E, E, n, D]
    uMu = (uM * scaled[:, None]).sum(-1)  # [E, E, n]
    wMw = (wM * scaled[None]).sum(-1)  # [E, E, n]
    uMw = torch.einsum("abik,bjk->abij", uM, scaled)
    wMu = torch.einsum("abjk,aik->abij", wM, scaled)
    exponent = 0.5 * (uMu[..., :, None] + wMw[..., None, :] + uMw + wMu)
    # One [E, E, n, n] tensor kept for the backward pass: everything folded into one exp.
    log_Q = (log_k[:, None, :, None] + log_k[None, :, None, :] + exponent
             - 0.5 * torch.logdet(R)[..., None, None])
    Q = torch.exp(log_Q)  # [E, E, n, n]
    second = (torch.einsum("abij,bj->abi", Q, beta) * beta[:, None, :]).sum(-1)
    out_cov = second - out_mean[:, None] * out_mean[None, :]
    if inverse is not None:  # the model's own uncertainty: s_a^2 - tr((K_a + n_a^2 I)^-1 Q_aa)
        diagonal = torch.arange(len(beta))
        trace = torch.einsum("aij,aji->a", inverse, Q[diagonal, diagonal])
        out_cov = out_cov + torch.diag(signal_var - trace)
    if noise:
        out_cov = out_cov + torch.diag(torch.exp(2 * params.log_noise_std))
    return Moments(out_mean, 0.5 * (out_cov + out_cov.T), input_output)


# --- hyperparameters by the marginal likelihood --------------------------------------------
def negative_log_marginal_likelihood(params: GPParameters, inputs: Tensor, targets: Tensor) -> Tensor:
    """``[E]``: -log p(y_a | X, theta_a) per output, for inputs ``[n, D]``, targets ``[n, E]``."""
    n = len(inputs)
    noise = torch.exp(2 * params.log_noise_std)[:, None, None] * torch.eye(n, dtype=inputs.dtype)
    cholesky = torch.linalg.cholesky(se_kernel(inputs, inputs, params) + noise)
    alpha = torch.cholesky_solve(targets.T[..., None], cholesky)[..., 0]
    log_det = torch.log(cholesky.diagonal(dim1=-2, dim2=-1)).sum(-1)
    return 0.5 * (targets.T * alpha).sum(-1) + log_det + 0.5 * n * math.log(2 * math.pi)


def curb_penalty(params: GPParameters, input_std: Tensor, max_snr: float = 500.0, max_ls: float = 100.0,
                 power: int = 30) -> Tensor:
    """The guard against degenerate fits, after the MATLAB PILCO reference's idea: a penalty
    that is ~0 inside the plausible range and a steep wall past a signal-to-noise ratio of
    ``max_snr`` or a lengthscale of ``max_ls`` input standard deviations. ``[E]``."""
    lengths = (params.log_lengthscales - torch.log(input_std)) / math.log(max_ls)
    snr = (params.log_signal_std - params.log_noise_std) / math.log(max_snr)
    return (lengths**power).sum(-1) + snr**power


def fit_hyperparameters(inputs: Tensor, targets: Tensor, steps: int = 100,
                        init: GPParameters | None = None) -> tuple[GPParameters, Tensor]:
    """Maximise the marginal likelihood (minus the curb penalty) of every output's GP with
    L-BFGS, float64; starts from ``init`` (the last trial's fit) or from the data's scales.
    Returns the parameters and the final -log marginal likelihood per output ``[E]``."""
    inputs, targets = inputs.double(), targets.double()
    input_std = inputs.std(0).clamp_min(1e-6)
    if init is None:
        target_std = targets.std(0).clamp_min(1e-6)
        init = GPParameters(torch.log(input_std).expand(targets.shape[1], -1).clone(), torch.log(target_std),
                            torch.log(target_std / 10))
    leaves = [p.detach().double().clone().requires_grad_(True) for p in init]
    optimizer = torch.optim.LBFGS(leaves, max_iter=steps, line_search_fn="strong_wolfe")

    def closure() -> Tensor:
        optimizer.zero_grad()
        params = GPParameters(*leaves)
        loss = (negative_log_marginal_likelihood(params, inputs, targets) + curb_penalty(params, input_std)).sum()
        loss.backward()
        return loss

    optimizer.step(closure)
    fitted = GPParameters(*(leaf.detach() for leaf in leaves))
    with torch.no_grad():
        return fitted, negative_log_marginal_likelihood(fitted, inputs, targets)
