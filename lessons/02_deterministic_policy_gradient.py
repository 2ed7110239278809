"""Lesson 2 — the deterministic policy gradient, written out with the chain rule.

    python lessons/02_deterministic_policy_gradient.py

DDPG and TD3 improve the actor μ_φ by gradient ascent on J(φ) = 1/N Σ_i Q(s_i, μ_φ(s_i)):

    ∇_φ J = 1/N Σ_i  ∇_a Q(s_i, a)|_{a = μ_φ(s_i)}  ·  ∇_φ μ_φ(s_i)

Two backward passes make it: the critic's backward gives ∂Q/∂a (and must leave the critic alone);
the actor's backward takes that as its upstream gradient. No autograd, no detached tensors.
"""

import numpy as np

from tinyrl.gradcheck import numerical_grad, rel_error
from tinyrl.losses import policy_loss
from tinyrl.nn import MLP

rng = np.random.default_rng(1)
obs_dim, act_dim, n = 4, 2, 8
actor = MLP([obs_dim, 16, act_dim], output_activation="tanh", rng=rng, dtype=np.float64)
critic = MLP([obs_dim, 16, 1], join_at=0, join_dim=act_dim, rng=rng, dtype=np.float64)
s = rng.standard_normal((n, obs_dim))

print("Step 1. Forward: a = μ_φ(s), then Q(s, a).")
a = actor.forward(s)                                  # (N, act_dim)
q = critic.forward(s, a)                              # (N, 1)
loss, dq = policy_loss(q)                             # −J and ∂(−J)/∂Q = −1/N
print(f"   J = mean Q = {-loss:.4f}")

print("Step 2. ∂(−J)/∂a through the critic, with param_grads=False so its gradients stay untouched.")
critic.zero_grad()
_, da = critic.backward(dq, param_grads=False)        # (N, act_dim)
assert all(np.all(g == 0) for g in critic.grads.values())
print(f"   ∂(−J)/∂a has shape {da.shape}; the critic's gradients are all still zero")

print("Step 3. Push ∂(−J)/∂a through the actor: its gradients are ∇_φ(−J).")
actor.zero_grad()
actor.backward(da, input_grad=False)

print("Step 4. Check against finite differences of −J(φ) for every actor parameter:")
minus_J = lambda: -float(np.mean(critic.forward(s, actor.forward(s))))
for k, p in actor.params.items():
    err = rel_error(actor.grads[k], numerical_grad(minus_J, p))
    print(f"   {k:4s} {p.shape!s:10s} relative error {err:.1e}")
    assert err < 1e-6

print("Step 5. One step of gradient ascent on J (descent on −J) should raise J:")
for k, p in actor.params.items():
    p -= 0.05 * actor.grads[k]
print(f"   J before {-loss:.4f}  ->  after {np.mean(critic.forward(s, actor.forward(s))):.4f}")
assert np.mean(critic.forward(s, actor.forward(s))) > -loss
print("\nThis is line [13] of tinyrl/agents/td3.py and line [13] of tinyrl/agents/ddpg.py.")
