"""Lesson 1 — backpropagation by hand, checked by finite differences.

    python lessons/01_backprop_by_hand.py

A layer's backward pass is the chain rule for that one layer: given dL/dy (the "upstream" gradient),
return dL/dx and store dL/dθ. For y = x W + b:

    dL/dW = xᵀ · dL/dy        dL/db = Σ_rows dL/dy        dL/dx = dL/dy · Wᵀ

We trust such formulas only after checking them against the definition of a derivative:

    ∂f/∂θ_i ≈ (f(θ + h e_i) − f(θ − h e_i)) / 2h
"""

import inspect

import numpy as np

from tinyrl import nn
from tinyrl.gradcheck import check_module, numerical_grad, rel_error

rng = np.random.default_rng(0)

print("Step 1. The code of Linear.backward, straight from tinyrl/nn.py:\n")
print(inspect.getsource(nn.Linear.backward))

print("Step 2. One Linear layer, float64, a batch of 4 rows of 5 features -> 3 outputs.")
layer = nn.Linear(5, 3, rng=rng, dtype=np.float64)
x = rng.standard_normal((4, 5))
upstream = rng.standard_normal((4, 3))           # pretend dL/dy came from the layers above
f = lambda: float(np.sum(layer.forward(x) * upstream))   # a scalar whose dL/dy is `upstream`

layer.zero_grad()
layer.forward(x)
dx = layer.backward(upstream)
numeric_W = numerical_grad(f, layer.params["W"])
numeric_x = numerical_grad(f, x)
print(f"   dL/dW: analytic vs numeric relative error {rel_error(layer.grads['W'], numeric_W):.1e}")
print(f"   dL/dx: analytic vs numeric relative error {rel_error(dx, numeric_x):.1e}")
assert rel_error(layer.grads["W"], numeric_W) < 1e-6 and rel_error(dx, numeric_x) < 1e-6

print("\nStep 3. Why float64? The same check in float32 is swamped by rounding:")
layer32 = nn.Linear(5, 3, rng=np.random.default_rng(0))
x32 = x.astype(np.float32)
f32 = lambda: float(np.sum(layer32.forward(x32) * upstream.astype(np.float32)))
layer32.zero_grad()
layer32.forward(x32)
layer32.backward(upstream.astype(np.float32))
err32 = rel_error(layer32.grads["W"], numerical_grad(f32, layer32.params["W"], h=1e-3))
print(f"   float32 relative error {err32:.1e}  (float64 gave ~1e-10: a real bug would hide in float32)")
assert err32 > 1e-6

print("\nStep 4. A whole critic, Q(s, a) with the action joining at the second layer (the DDPG paper).")
critic = nn.MLP([6, 9, 8, 1], join_at=1, join_dim=2, rng=rng, dtype=np.float64)
errors = check_module(critic, rng.standard_normal((5, 6)), rng.uniform(-1, 1, (5, 2)))
for name, err in errors.items():
    print(f"   {name:8s} {err:.1e}")
assert max(errors.values()) < 1e-6
print("\nEvery gradient agrees with finite differences to better than 1e-6. Now try breaking one:")
print("edit Tanh.backward in tinyrl/nn.py to return grad_out * (1 - self.y) and run `tinyrl gradcheck`.")
