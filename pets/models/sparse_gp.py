"""A sparse GP for when the data outgrow a few hundred points: FITC (Snelson & Ghahramani,
NIPS 2005), the approximation the MATLAB PILCO reference switches to, with ``m`` inducing
inputs ``Z`` shared by all outputs.

FITC replaces the prior covariance of the training outputs by ``Q_nn + Lambda`` with
``Q_nn = K_nm K_mm^-1 K_mn`` and ``Lambda = diag(K_nn - Q_nn) + noise^2``. Its posterior at a
test point has the exact GP's form over the inducing inputs,

    mean  k_*m beta,                     beta = Sigma K_mn Lambda^-1 y,
    var   k_** - k_*m (K_mm^-1 - Sigma) k_m*,   Sigma = (K_mm + K_mn Lambda^-1 K_nm)^-1,

so moment matching (``pets.models.gp.se_moments``) runs on it unchanged, at the cost of ``m``
points however many were observed. Everything is computed through ``K_mm = L L^T``,
``V = L^-1 K_mn`` and ``A = I + V Lambda^-1 V^T``: ``O(n m^2)``, nothing ``n x n``.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from pets.models.gp import ExactGP, GPParameters, curb_penalty, robust_cholesky, se_kernel

INDUCING_JITTER = 1e-6
"""Added to ``K_mm``'s diagonal, times each output's signal variance, always (as GPflow and
GPyTorch add theirs). Inducing inputs that crowd together (a stuck run's trials repeat one
trajectory) leave ``K_mm`` nearly singular; without the jitter its inverse reached entries of
3.6e7 on a cart-pole run, the moment-matched variance (a difference of terms that size) kept
only ~6 of float64's 16 digits, the predicted long-term cost carried rounding noise of ~1e-4,
and policy search stalled after one L-BFGS iteration at a gradient norm of 13 (docs/results.md)."""


def _fitc_factors(params: GPParameters, inducing: Tensor, inputs: Tensor, max_tries: int = 6
                  ) -> tuple[Tensor, Tensor, Tensor, Tensor, float]:
    """``L [E, m, m]`` (chol K_mm + INDUCING_JITTER s^2 I), ``V [E, m, n]``, ``Lambda [E, n]``, ``chol A
    [E, m, m]``, and the jitter ``robust_cholesky`` had to add beyond that."""
    signal_var, noise_var = torch.exp(2 * params.log_signal_std), torch.exp(2 * params.log_noise_std)
    eye = torch.eye(len(inducing), dtype=inputs.dtype)
    K_mm = se_kernel(inducing, inducing, params) + INDUCING_JITTER * signal_var[:, None, None] * eye
    L, jitter = robust_cholesky(K_mm, max_tries)
    V = torch.linalg.solve_triangular(L, se_kernel(inducing, inputs, params), upper=False)
    # K_nn - Q_nn is >= 0 in exact arithmetic; the clamp keeps rounding from making it negative.
    lam = (signal_var[:, None] - V.square().sum(1)).clamp_min(0) + noise_var[:, None]
    A_chol, _ = robust_cholesky(eye + (V / lam[:, None, :]) @ V.transpose(1, 2), max_tries)
    return L, V, lam, A_chol, jitter


def fitc_negative_log_marginal_likelihood(params: GPParameters, inducing: Tensor, inputs: Tensor,
                                          targets: Tensor) -> Tensor:
    """``[E]``: -log N(y_a | 0, Q_nn + Lambda) per output; inputs ``[n, D]``, inducing ``[m, D]``,
    targets ``[n, E]``. With ``inducing = inputs`` it is the exact GP's, up to ``INDUCING_JITTER``."""
    _, V, lam, A_chol, _ = _fitc_factors(params, inducing, inputs)
    y = targets.T  # [E, n]
    # Woodbury: y^T (Q + Lambda)^-1 y = y^T Lambda^-1 y - |A_chol^-1 V Lambda^-1 y|^2.
    projected = torch.linalg.solve_triangular(A_chol, (V @ (y / lam)[..., None]), upper=False)[..., 0]
    quadratic = (y.square() / lam).sum(-1) - projected.square().sum(-1)
    log_det = torch.log(lam).sum(-1) + 2 * torch.log(A_chol.diagonal(dim1=-2, dim2=-1)).sum(-1)
    return 0.5 * quadratic + 0.5 * log_det + 0.5 * len(inputs) * math.log(2 * math.pi)


class SparseGP(ExactGP):
    """FITC's posterior as an ``ExactGP`` over the inducing inputs: ``inputs`` are ``Z [m, D]``,
    ``beta [E, m]`` and ``inverse = K_mm^-1 - Sigma [E, m, m]``, so ``predict`` and
    ``moment_match`` are the exact GP's. ``data`` keeps the training set ``(X [n, D], Y [n, E])``."""

    def __init__(self, inputs: Tensor, targets: Tensor, inducing: Tensor, params: GPParameters, max_tries: int = 6):
        self.data = (inputs.double(), targets.double())
        self.inputs, self.targets = inducing.double(), targets.double()
        self.params = GPParameters(*(p.double() for p in params))
        L, V, lam, A_chol, self.jitter = _fitc_factors(self.params, self.inputs, self.data[0], max_tries)
        # Sigma = L^-T A^-1 L^-1, so beta = L^-T A^-1 V Lambda^-1 y and K_mm^-1 - Sigma = L^-T (I - A^-1) L^-1.
        eye = torch.eye(len(inducing), dtype=torch.float64)
        A_inverse = torch.cholesky_inverse(A_chol)
        L_inverse = torch.linalg.solve_triangular(L, eye.expand_as(L), upper=False)
        self.beta = (L_inverse.transpose(1, 2) @ (A_inverse @ (V @ (self.targets.T / lam)[..., None])))[..., 0]
        self.inverse = L_inverse.transpose(1, 2) @ (eye - A_inverse) @ L_inverse
        self.inverse = 0.5 * (self.inverse + self.inverse.transpose(1, 2))


def fit_sparse_hyperparameters(inputs: Tensor, targets: Tensor, inducing: Tensor, init: GPParameters,
                               steps: int = 100) -> tuple[GPParameters, Tensor, Tensor]:
    """Maximise FITC's marginal likelihood (minus the curb penalty of ``pets.models.gp``) over
    the hyperparameters and the inducing inputs jointly, L-BFGS, float64, from ``init`` and
    ``inducing [m, D]``. Returns the parameters, the inducing inputs and the final -log marginal
    likelihood per output ``[E]``."""
    inputs, targets = inputs.double(), targets.double()
    input_std = inputs.std(0).clamp_min(1e-6)
    leaves = [p.detach().double().clone().requires_grad_(True) for p in init]
    points = inducing.detach().double().clone().requires_grad_(True)
    optimizer = torch.optim.LBFGS([*leaves, points], max_iter=steps, line_search_fn="strong_wolfe")

    def closure() -> Tensor:
        optimizer.zero_grad()
        params = GPParameters(*leaves)
        loss = (fitc_negative_log_marginal_likelihood(params, points, inputs, targets)
                + curb_penalty(params, input_std)).sum()
        loss.backward()
        return loss

    optimizer.step(closure)
    fitted = GPParameters(*(leaf.detach() for leaf in leaves))
    with torch.no_grad():
        return fitted, points.detach(), fitc_negative_log_marginal_likelihood(fitted, points.detach(), inputs, targets)
