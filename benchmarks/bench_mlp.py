"""Forward + backward + Adam step of a BipedalWalker-sized critic MLP, 28-256-256-1, batch 256, float32.

Prints the time per step, the GFLOP/s it achieves, the time its matrix products alone would take at
this machine's large-matmul peak (measured in the same run), and, if PyTorch is installed, the same
network in PyTorch and the ratio.    python benchmarks/bench_mlp.py
"""

import _timing  # noqa: F401  (pins threads before numpy loads)
import numpy as np

from tinyrl.losses import mse_loss
from tinyrl.nn import MLP
from tinyrl.optim import Adam

N, SIZES = 256, [28, 256, 256, 1]


def flops(sizes, n):
    """2·N·in·out per product: forward (every layer), dL/dW (every layer), dL/dx (all but the first)."""
    per_layer = [2 * n * i * o for i, o in zip(sizes[:-1], sizes[1:])]
    return 2 * sum(per_layer) + sum(per_layer[1:])


def main():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((N, SIZES[0]), dtype=np.float32)
    y = rng.standard_normal((N, 1), dtype=np.float32)
    net = MLP(SIZES, rng=rng)
    opt = Adam(net, lr=1e-4)

    def step():
        q = net.forward(x)
        _, dq = mse_loss(q, y)
        net.zero_grad()
        net.backward(dq, input_grad=False)
        opt.step()

    # The same matrix products on their own, at these shapes: what BLAS itself reaches here.
    linears = [l for l in net.layers if hasattr(l, "params") and "W" in l.params]
    acts = [rng.standard_normal((N, l.params["W"].shape[0]), dtype=np.float32) for l in linears]
    ups = [rng.standard_normal((N, l.params["W"].shape[1]), dtype=np.float32) for l in linears]

    def products():
        for j, (l, a, g) in enumerate(zip(linears, acts, ups)):
            a @ l.params["W"]                      # forward
            a.T @ g                                # dL/dW
            if j > 0:                              # dL/dx (not needed for the first layer), as Linear does it:
                g * l.params["W"].T if l.params["W"].shape[1] == 1 else g @ l.params["W"].T

    peak = _timing.peak_gflops()
    t_ours = _timing.best_time(step)
    t_products = _timing.best_time(products)
    f = flops(SIZES, N)
    t_peak = f / (peak * 1e9)
    print(f"machine: {_timing.machine()}")
    print(f"large-matmul peak (2048², float32, 1 thread): {peak:.0f} GFLOP/s")
    print(f"MLP {SIZES}, batch {N}: {f / 1e6:.1f} MFLOP per forward+backward")
    print(f"tinyrl  forward+backward+Adam: {t_ours * 1e3:.3f} ms  ({f / t_ours / 1e9:.0f} GFLOP/s)")
    print(f"matrix products alone at peak: {t_peak * 1e3:.3f} ms  -> tinyrl takes {t_ours / t_peak:.2f}x that (goal <= 1.3x)")
    print(f"the same products measured at these shapes: {t_products * 1e3:.3f} ms = {t_products / t_peak:.2f}x peak-time "
          f"({f / t_products / 1e9:.0f} GFLOP/s); the rest of the step (ReLU, bias, Adam, losses) is "
          f"{(t_ours - t_products) * 1e3:.3f} ms")

    torch = _timing.torch_or_none()
    if torch is None:
        print("PyTorch not installed: skipped the comparison (pip install torch==2.13.0)")
        return
    tx, ty = torch.from_numpy(x), torch.from_numpy(y)
    tnet = torch.nn.Sequential(torch.nn.Linear(28, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                               torch.nn.ReLU(), torch.nn.Linear(256, 1))
    topt = torch.optim.Adam(tnet.parameters(), lr=1e-4)

    def tstep():
        loss = torch.nn.functional.mse_loss(tnet(tx), ty)
        topt.zero_grad(set_to_none=False)
        loss.backward()
        topt.step()

    t_torch = _timing.best_time(tstep)
    print(f"PyTorch {torch.__version__} same step: {t_torch * 1e3:.3f} ms  -> tinyrl / PyTorch = {t_ours / t_torch:.2f}")


if __name__ == "__main__":
    main()
