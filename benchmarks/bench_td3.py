"""One TD3 gradient step at BipedalWalker shapes (obs 24, act 4, 256-256, batch 256, float32): both
critics, the delayed actor (every 2nd step), the soft target updates; tinyrl against the same update
written in PyTorch, in the same process, and the end-to-end env steps per second of a training loop.

    python benchmarks/bench_td3.py
"""

import _timing  # noqa: F401  (pins threads before numpy loads)
import time

import numpy as np

from tinyrl.agents import TD3, TD3Config
from tinyrl.envs import EnvRunner, make_env

OBS, ACT, N, HIDDEN = 24, 4, 256, (256, 256)


def fill(buffer, rng, n=20_000):
    for _ in range(n):
        buffer.add(rng.standard_normal(OBS), rng.uniform(-1, 1, ACT), rng.standard_normal(),
                   rng.standard_normal(OBS), rng.random() < 0.01)


def torch_td3(torch, batch_source):
    """sfujim/TD3's train() for the same networks, with two critics and three Adams as in tinyrl."""
    nn, F = torch.nn, torch.nn.functional

    def mlp(i, o, out_act=None):
        layers = [nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, o)]
        return nn.Sequential(*(layers + ([out_act] if out_act else [])))

    import copy
    actor, q1, q2 = mlp(OBS, ACT, nn.Tanh()), mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)
    actor_t, q1_t, q2_t = copy.deepcopy(actor), copy.deepcopy(q1), copy.deepcopy(q2)
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-3)
    opt_1, opt_2 = torch.optim.Adam(q1.parameters(), lr=1e-3), torch.optim.Adam(q2.parameters(), lr=1e-3)
    it = [0]

    def update():
        s, a, r, s2, d = (torch.from_numpy(x) for x in batch_source())
        with torch.no_grad():
            noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
            a2 = (actor_t(s2) + noise).clamp(-1, 1)
            sa2 = torch.cat([s2, a2], 1)
            y = r + 0.99 * (1 - d) * torch.min(q1_t(sa2), q2_t(sa2))
        sa = torch.cat([s, a], 1)
        for q, opt in ((q1, opt_1), (q2, opt_2)):
            loss = F.mse_loss(q(sa), y)
            opt.zero_grad(set_to_none=False)
            loss.backward()
            opt.step()
        it[0] += 1
        if it[0] % 2 == 0:
            for p in q1.parameters():
                p.requires_grad_(False)
            loss = -q1(torch.cat([s, actor(s)], 1)).mean()
            opt_a.zero_grad(set_to_none=False)
            loss.backward()
            opt_a.step()
            for p in q1.parameters():
                p.requires_grad_(True)
            with torch.no_grad():
                for net, tgt in ((q1, q1_t), (q2, q2_t), (actor, actor_t)):
                    for p, pt in zip(net.parameters(), tgt.parameters()):
                        pt.mul_(0.995).add_(p, alpha=0.005)
    return update


def main():
    rng = np.random.default_rng(0)
    agent = TD3(OBS, ACT, TD3Config(hidden=HIDDEN, batch_size=N, actor_lr=1e-3, critic_lr=1e-3), seed=0)
    fill(agent.buffer, rng)
    # Updates run in pairs so every timed call holds one critic-only and one critic+actor step.
    t_ours = _timing.best_time(lambda: (agent.update(), agent.update()), number=25) / 2
    print(f"machine: {_timing.machine()}")
    print(f"TD3 update, obs {OBS}, act {ACT}, hidden {HIDDEN}, batch {N}, float32, 1 thread")
    print(f"tinyrl : {t_ours * 1e3:.2f} ms per gradient step (actor every 2nd)")
    torch = _timing.torch_or_none()
    if torch is None:
        print("PyTorch not installed: skipped the comparison (pip install torch==2.13.0)")
    else:
        def batch():
            b = agent.buffer.sample(N)
            return b.obs, b.action, b.reward, b.next_obs, b.terminated
        tupdate = torch_td3(torch, batch)
        t_torch = _timing.best_time(lambda: (tupdate(), tupdate()), number=25) / 2
        print(f"PyTorch {torch.__version__}: {t_torch * 1e3:.2f} ms per gradient step  "
              f"-> tinyrl / PyTorch = {t_ours / t_torch:.2f} (goal <= 1.00)")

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
