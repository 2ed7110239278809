"""One SAC gradient step at BipedalWalker shapes (obs 24, act 4, 256-256, batch 256, float32): both
critics, the actor through the min of both critics and the squashed Gaussian, the temperature, the soft
target updates — tinyrl against the same update written in PyTorch in the style of CleanRL's
``sac_continuous_action.py`` (autograd, one Adam per network), in the same process, one thread each.
Then the updates at the FetchPush network sizes (input 28 = obs 25 + goal 3, act 4, 256-256-256),
beside TD3's walker update.

    python benchmarks/bench_sac.py
"""

import _timing  # noqa: F401  (pins threads before numpy loads)

import numpy as np

from tinyrl.agents import SAC, TD3, SACConfig, TD3Config

OBS, ACT, N, HIDDEN = 24, 4, 256, (256, 256)


def fill(buffer, obs_dim, rng, n=20_000):
    for _ in range(n):
        buffer.add(rng.standard_normal(obs_dim), rng.uniform(-1, 1, ACT), rng.standard_normal(),
                   rng.standard_normal(obs_dim), rng.random() < 0.01)


def torch_sac(torch, batch_source, obs_dim=OBS, hidden=HIDDEN):
    """The CleanRL-style SAC update: twin Q-networks, a tanh-Gaussian actor with log σ squashed into
    [−5, 2], a learned log α; actor and α updated every step (as tinyrl does)."""
    nn, F = torch.nn, torch.nn.functional

    def mlp(i, o):
        sizes, layers = [i, *hidden], []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.ReLU()]
        return nn.Sequential(*layers, nn.Linear(sizes[-1], o))

    import copy
    actor, q1, q2 = mlp(obs_dim, 2 * ACT), mlp(obs_dim + ACT, 1), mlp(obs_dim + ACT, 1)
    q1_t, q2_t = copy.deepcopy(q1), copy.deepcopy(q2)
    opt_q = torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=3e-4)
    opt_a = torch.optim.Adam(actor.parameters(), lr=3e-4)
    log_alpha = torch.zeros(1, requires_grad=True)
    opt_alpha = torch.optim.Adam([log_alpha], lr=3e-4)
    target_entropy = -float(ACT)

    def sample(s):
        mu, rho = actor(s).chunk(2, dim=1)
        log_std = -5 + 0.5 * 7 * (torch.tanh(rho) + 1)
        std = log_std.exp()
        u = mu + std * torch.randn_like(mu)
        a = torch.tanh(u)
        logp = (torch.distributions.Normal(mu, std).log_prob(u) - torch.log(1 - a.pow(2) + 1e-6)).sum(1, keepdim=True)
        return a, logp

    def update():
        s, a, r, s2, d = (torch.from_numpy(x) for x in batch_source())
        alpha = log_alpha.exp().item()
        with torch.no_grad():
            a2, logp2 = sample(s2)
            sa2 = torch.cat([s2, a2], 1)
            y = r + 0.99 * (1 - d) * (torch.min(q1_t(sa2), q2_t(sa2)) - alpha * logp2)
        sa = torch.cat([s, a], 1)
        loss_q = F.mse_loss(q1(sa), y) + F.mse_loss(q2(sa), y)
        opt_q.zero_grad()
        loss_q.backward()
        opt_q.step()
        a_pi, logp = sample(s)
        sa_pi = torch.cat([s, a_pi], 1)
        loss_pi = (alpha * logp - torch.min(q1(sa_pi), q2(sa_pi))).mean()
        opt_a.zero_grad()
        loss_pi.backward()
        opt_a.step()
        loss_alpha = (-log_alpha.exp() * (logp.detach() + target_entropy)).mean()
        opt_alpha.zero_grad()
        loss_alpha.backward()
        opt_alpha.step()
        with torch.no_grad():
            for net, tgt in ((q1, q1_t), (q2, q2_t)):
                for p, pt in zip(net.parameters(), tgt.parameters()):
                    pt.mul_(0.995).add_(p, alpha=0.005)
    return update


def timed_update(agent, calls=25):
    """ms per gradient step (TD3's in pairs, so each timed call holds one actor step)."""
    return _timing.best_time(lambda: (agent.update(), agent.update()), number=calls) / 2 * 1e3


def main():
    rng = np.random.default_rng(0)
    print(f"machine: {_timing.machine()}")
    sac = SAC(OBS, ACT, SACConfig(hidden=HIDDEN, batch_size=N), seed=0)
    fill(sac.buffer, OBS, rng)
    td3 = TD3(OBS, ACT, TD3Config(hidden=HIDDEN, batch_size=N), seed=0)
    fill(td3.buffer, OBS, rng)
    t_sac, t_td3 = timed_update(sac), timed_update(td3)
    print(f"walker shapes: obs {OBS}, act {ACT}, hidden {HIDDEN}, batch {N}, float32, 1 thread")
    print(f"  tinyrl SAC : {t_sac:.2f} ms per gradient step (critics, actor, α, targets)")
    print(f"  tinyrl TD3 : {t_td3:.2f} ms per gradient step (actor every 2nd)")
    torch = _timing.torch_or_none()
    if torch is None:
        print("  PyTorch not installed: skipped the comparison (pip install torch==2.13.0)")
    else:
        def batch():
            b = sac.buffer.sample(N)
            return b.obs, b.action, b.reward, b.next_obs, b.terminated
        tupdate = torch_sac(torch, batch)
        t_torch = _timing.best_time(lambda: (tupdate(), tupdate()), number=25) / 2 * 1e3
        print(f"  PyTorch {torch.__version__} SAC (CleanRL style): {t_torch:.2f} ms  -> speed-up tinyrl vs "
              f"PyTorch = {t_torch / t_sac:.2f}x (goal >= 1.3x)")

    push_in, push_hidden = 25 + 3, (256, 256, 256)
    print(f"FetchPush shapes: input {push_in} (obs 25 + goal 3), act {ACT}, hidden {push_hidden}, batch {N}")
    for cls, cfg_cls in ((SAC, SACConfig), (TD3, TD3Config)):
        agent = cls(push_in, ACT, cfg_cls(hidden=push_hidden, batch_size=N), seed=0)
        fill(agent.buffer, push_in, rng)
        t = timed_update(agent)
        print(f"  tinyrl {cls.__name__:<4}: {t:.2f} ms per gradient step ({t / t_td3:.2f}x TD3's walker update)")


if __name__ == "__main__":
    main()
