"""The tanh-squashed Gaussian policy of SAC: sampling by reparameterisation, its log-probability, and
the backward pass of both, written by hand.

The actor network outputs two heads per action dimension, out = [μ, ρ] of shape (N, 2A). Then

    log σ = L + ½ (H − L)(tanh ρ + 1)          log σ squashed smoothly into [L, H] (bounds below)
    u     = μ + σ ⊙ ε,       ε ~ N(0, I)         the reparameterisation trick: ε is an input, not a weight
    a     = tanh(u)                              the action, in (−1, 1)^A
    log π(a|s) = Σ_j [ log N(u_j; μ_j, σ_j) − log(1 − tanh² u_j) ]                         (N, 1)
               = Σ_j [ −½ ε_j² − log σ_j − ½ log 2π − 2 (log 2 − u_j − softplus(−2 u_j)) ]

The second line uses u_j − μ_j = σ_j ε_j, and the stable form of the change-of-variables correction,
log(1 − tanh² u) = 2 (log 2 − u − softplus(−2u)), which never takes the log of a number that rounds to
0 (1 − tanh² u underflows for |u| > 9 in float32). Haarnoja et al. (2018), "Soft Actor-Critic Algorithms
and Applications", arXiv:1812.05905, Appendix C derives the correction.

Why bound log σ, and why this way: an unbounded log σ can run to −∞ (σ → 0 makes log π → +∞ and the
gradients explode) or to +∞ (a ≈ ±1 everywhere). Clamping to [L, H] would zero the gradient outside the
range, so a unit stuck there never returns; the tanh squash keeps a (small) gradient everywhere. Its
own derivative, d log σ / dρ = ½ (H − L)(1 − tanh² ρ), is part of the backward pass. L = −5, H = 2 as in
CleanRL's `sac_continuous_action.py`.

Backward, for upstream gradients g_a = ∂J/∂a (N, A) and g_l = ∂J/∂log π (N, 1), with ε held fixed:

    ∂log π/∂u_j     = −d/du log(1 − tanh² u_j) = 2 tanh u_j = 2 a_j
    ∂J/∂u           = g_a ⊙ (1 − a²) + g_l · 2a
    ∂J/∂μ           = ∂J/∂u                                    (∂u/∂μ = 1)
    ∂J/∂log σ       = ∂J/∂u ⊙ σ ε − g_l                        (∂u/∂log σ = σ ε; ∂log π/∂log σ directly = −1)
    ∂J/∂ρ           = ∂J/∂log σ ⊙ ½ (H − L)(1 − tanh² ρ)
"""

from __future__ import annotations

import numpy as np

LOG_2PI = float(np.log(2.0 * np.pi))
LOG_2 = float(np.log(2.0))


class SquashedGaussian:
    """a = tanh(μ + σ ε) and log π(a|s) from the actor's output [μ, ρ].   (N, 2A), (N, A) -> (N, A), (N, 1)

    ``forward`` caches what ``backward`` needs (the last call's), like the layers in ``tinyrl.nn``.
    """

    def __init__(self, act_dim: int, log_std_min: float = -5.0, log_std_max: float = 2.0) -> None:
        if not log_std_min < log_std_max:
            raise ValueError(f"log σ bounds must satisfy min < max, got [{log_std_min}, {log_std_max}]")
        self.act_dim, self.log_std_min, self.log_std_max = act_dim, log_std_min, log_std_max

    def split(self, out: np.ndarray):
        """out (N, 2A) -> μ (N, A), log σ (N, A), tanh ρ (N, A)."""
        mu, rho = out[:, :self.act_dim], out[:, self.act_dim:]
        tanh_rho = np.tanh(rho)
        half_range = 0.5 * (self.log_std_max - self.log_std_min)
        log_std = self.log_std_min + half_range * (tanh_rho + 1.0)       # in [L, H]
        return mu, log_std, tanh_rho

    def forward(self, out: np.ndarray, eps: np.ndarray):
        """-> a = tanh(μ + σ ε): (N, A) and log π(a|s): (N, 1)."""
        mu, log_std, tanh_rho = self.split(out)
        std = np.exp(log_std)
        u = mu + std * eps                                                # (N, A)
        a = np.tanh(u)
        # log N(u; μ, σ) = −½ ε² − log σ − ½ log 2π, per dimension
        log_normal = -0.5 * eps * eps - log_std - 0.5 * LOG_2PI
        # log(1 − tanh² u) = 2 (log 2 − u − softplus(−2u));  softplus(x) = log(1 + eˣ) = logaddexp(0, x)
        log_squash = 2.0 * (LOG_2 - u - np.logaddexp(0.0, -2.0 * u))
        log_prob = (log_normal - log_squash).sum(axis=1, keepdims=True)  # Σ_j: (N, A) -> (N, 1)
        self.cache = (a, std, eps, tanh_rho)
        return a, log_prob

    def backward(self, grad_a: np.ndarray, grad_log_prob: np.ndarray) -> np.ndarray:
        """∂J/∂a (N, A) and ∂J/∂log π (N, 1) -> ∂J/∂out (N, 2A), ε held fixed (see the module docstring)."""
        a, std, eps, tanh_rho = self.cache
        grad_u = grad_a * (1.0 - a * a) + grad_log_prob * (2.0 * a)     # (N, A)
        grad_mu = grad_u                                                  # ∂u/∂μ = 1
        grad_log_std = grad_u * std * eps - grad_log_prob                 # ∂u/∂log σ = σ ε, and −log σ in log π
        half_range = 0.5 * (self.log_std_max - self.log_std_min)
        grad_rho = grad_log_std * half_range * (1.0 - tanh_rho * tanh_rho)
        return np.concatenate([grad_mu, grad_rho], axis=1)               # (N, 2A)

    def mode(self, out: np.ndarray) -> np.ndarray:
        """The greedy action tanh(μ): the squashed mode of u. (the same rule as tinyrl.policy.greedy_action)"""
        return np.tanh(out[:, :self.act_dim])
