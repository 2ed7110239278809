"""One TD3 gradient step at BipedalWalker shapes (obs 24, act 4, 256-256, batch 256, float32, one
thread): both critics, the delayed actor (every 2nd step), the soft target updates — tinyrl against
the same update in PyTorch, CleanRL style and tuned (see _torch_updates.py), timed in turns in this one
process; then the end-to-end env steps per second of a training loop.

    python benchmarks/bench_td3.py

Goal (issue 6): tinyrl ≥ 1.3× the speed of the CleanRL-style update; the tuned one is reported beside.
"""

import _timing  # noqa: F401  (pins threads before numpy loads)
import time

import numpy as np
from _torch_updates import ACT, HIDDEN, N, OBS, td3_update

from tinyrl.agents import TD3, TD3Config
from tinyrl.envs import EnvRunner, make_env


def fill(buffer, obs_dim, rng, n=20_000):
    for _ in range(n):
        buffer.add(rng.standard_normal(obs_dim), rng.uniform(-1, 1, ACT), rng.standard_normal(),
                   rng.standard_normal(obs_dim), rng.random() < 0.01, False)


def td3_products(obs=OBS, act=ACT, h=HIDDEN[0], n=N):
    """The matrix products of two TD3 gradient steps (the second with the actor step), as (rows, inner,
    cols): forward x W per layer; dL/dW = xᵀ g, (in, N) @ (N, out); dL/dx = g Wᵀ, (N, out) @ (out, in),
    except a Q head's (out = 1), which tinyrl computes as a broadcast, and a first layer whose dL/dx
    nobody needs. Timed alone, they are the floor under the update on this machine's BLAS."""
    critic = [(n, obs + act, h), (n, h, h), (n, h, 1)]
    actor = [(n, obs, h), (n, h, h), (n, h, act)]

    def d_w(layers):
        return [(i, n, o) for _, i, o in layers]

    def d_x(layers):
        return [(n, o, i) for _, i, o in layers if o > 1]

    step = actor + critic + critic                                # targets: π′(s′), Q′1, Q′2
    step += 2 * (critic + d_w(critic) + d_x(critic[1:]))          # both critics: forward, backward
    actor_step = actor + critic + d_x(critic) + d_w(actor) + d_x(actor[1:])
    return 2 * step + actor_step


def products_ms(torch=None, rounds=7, number=20):
    """ms of td3_products per gradient step, in NumPy (and in PyTorch if given), timed in turns."""
    rng = np.random.default_rng(0)
    mats = [(rng.standard_normal((m, k), dtype=np.float32), rng.standard_normal((k, c), dtype=np.float32))
            for m, k, c in td3_products()]
    fns = {"numpy": lambda: [a @ b for a, b in mats]}
    if torch is not None:
        tmats = [(torch.from_numpy(a), torch.from_numpy(b)) for a, b in mats]
        fns["torch"] = lambda: [a @ b for a, b in tmats]
    return {k: v / 2 * 1e3 for k, v in _timing.best_times(fns, rounds=rounds, number=number).items()}


def pair(update):
    """Two calls: TD3's actor runs every 2nd step, so each timed pair holds one actor step."""
    return lambda: (update(), update())


def compare(agent, torch_update, label):
    """Print ms per gradient step of tinyrl and both PyTorch variants, timed in turns."""
    contenders = {"tinyrl": pair(agent.update)}
    torch = _timing.torch_or_none()
    if torch is not None:
        def batch():
            b = agent.buffer.sample(N)
            return b.obs, b.action, b.reward, b.next_obs, b.terminated
        for tuned, name in ((False, "PyTorch, CleanRL style"), (True, "PyTorch, tuned")):
            contenders[name] = pair(torch_update(torch, batch, tuned))
    ms = {k: v / 2 * 1e3 for k, v in _timing.best_times(contenders).items()}
    print(label)
    for name, t in ms.items():
        speed = "" if name == "tinyrl" else f"   tinyrl is {t / ms['tinyrl']:.2f}x as fast"
        print(f"  {name:<24} {t:6.2f} ms per gradient step{speed}")
    if torch is None:
        print("  PyTorch not installed: skipped the comparison (pip install torch==2.13.0)")
    else:
        print(f"  (PyTorch {torch.__version__}; goal: >= 1.30x the CleanRL style)")
    return ms


def report_products():
    torch = _timing.torch_or_none()
    floor = products_ms(torch)
    flops = sum(2 * m * k * c for m, k, c in td3_products()) / 2
    line = f"  its matrix products alone ({flops / 1e6:.0f} MFLOP per step): NumPy {floor['numpy']:.2f} ms " \
           f"({flops / floor['numpy'] / 1e6:.0f} GFLOP/s)"
    if "torch" in floor:
        line += f", PyTorch {floor['torch']:.2f} ms ({flops / floor['torch'] / 1e6:.0f} GFLOP/s)"
    print(line)


def main():
    rng = np.random.default_rng(0)
    print(f"machine: {_timing.machine()}")
    agent = TD3(OBS, ACT, TD3Config(hidden=HIDDEN, batch_size=N, actor_lr=1e-3, critic_lr=1e-3), seed=0)
    fill(agent.buffer, OBS, rng)
    compare(agent, td3_update, f"TD3 update, obs {OBS}, act {ACT}, hidden {HIDDEN}, batch {N}, float32, "
                               "1 thread (actor every 2nd step)")
    report_products()

    # End to end: the real training step (act, env.step, store, update) on BipedalWalker-v3.
    env = make_env("BipedalWalker-v3")
    runner = EnvRunner(env, seed=0)
    agent.cfg.start_steps = 0
    for _ in range(200):
        agent.train_step(runner)
    steps, t0 = 2000, time.perf_counter()
    for _ in range(steps):
        agent.train_step(runner)
    print(f"end to end: {steps / (time.perf_counter() - t0):.0f} env steps/s on BipedalWalker-v3 "
          "(one gradient step per env step)")


if __name__ == "__main__":
    main()
