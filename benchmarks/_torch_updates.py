"""The TD3 and SAC gradient steps written in PyTorch, for the side-by-side timings of bench_td3.py and
bench_sac.py. Nothing here is used by tinyrl; PyTorch is only a yardstick.

Two variants of each, chosen by ``tuned``:

CleanRL style (``tuned=False``): the update as CleanRL writes it (vwxyzjn/cleanrl,
    ``td3_continuous_action.py`` and ``sac_continuous_action.py``; Huang et al., "CleanRL: High-quality
    Single-file Implementations of Deep Reinforcement Learning Algorithms", JMLR 2022, arXiv:2111.08819):
    one Adam over both critics with the two losses summed into one backward pass; the actor's loss
    back-propagated through the critic with the critic's gradients computed too (they are zeroed before
    the next critic step); the Polyak average written ``θ′.copy_(τ θ + (1 − τ) θ′)``; actions scaled by
    an action_scale/action_bias buffer; SAC's actor with separate mean and log σ layers, α updated from
    a fresh no-grad sample of log π, and CleanRL's delayed SAC actor (every 2nd step, two actor steps).
Tuned (``tuned=True``): what PyTorch offers for speed: fused Adam, the critics frozen
    (``requires_grad_(False)``) during the actor step so no critic gradient is computed, one foreach
    ``lerp_`` for every Polyak average, no action rescaling (the walker's bounds are ±1); and SAC's
    actor and α once per step, α from the actor step's own log π — as tinyrl does (CleanRL draws a
    fresh sample for it, one more actor forward).

Each timed call is a pair of updates, so it holds the same work in every contender: one TD3 actor
step; two SAC actor steps (CleanRL: both on the second update; tuned and tinyrl: one per update).
"""

import copy

OBS, ACT, N, HIDDEN = 24, 4, 256, (256, 256)
GAMMA, TAU = 0.99, 0.005


def _mlp(torch, sizes):
    nn, layers = torch.nn, []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def _adam(torch, params, tuned, lr=1e-3):
    return torch.optim.Adam(params, lr=lr, fused=True) if tuned else torch.optim.Adam(params, lr=lr)


def _polyak(torch, pairs, tuned):
    """θ′ ← τ θ + (1 − τ) θ′ for every (net, target) pair."""
    if tuned:
        targets = [p for _, tgt in pairs for p in tgt.parameters()]
        sources = [p for net, _ in pairs for p in net.parameters()]
        with torch.no_grad():
            torch._foreach_lerp_(targets, sources, TAU)           # θ′ + τ (θ − θ′), one call for all
        return
    for net, tgt in pairs:
        for p, pt in zip(net.parameters(), tgt.parameters()):
            pt.data.copy_(TAU * p.data + (1 - TAU) * pt.data)


def _critic_step(torch, q1, q2, opt_q, s, a, y):
    """Both critics towards y with one Adam over both, the two losses summed (CleanRL's and tuned)."""
    F = torch.nn.functional
    sa = torch.cat([s, a], 1)
    loss_q = F.mse_loss(q1(sa).view(-1), y) + F.mse_loss(q2(sa).view(-1), y)
    opt_q.zero_grad()
    loss_q.backward()
    opt_q.step()


def _frozen(nets, frozen):
    for net in nets:
        for p in net.parameters():
            p.requires_grad_(not frozen)


def td3_update(torch, batch_source, tuned, obs_dim=OBS, hidden=HIDDEN):
    """One TD3 gradient step per call (actor and targets every 2nd call)."""
    actor = _mlp(torch, [obs_dim, *hidden, ACT])
    q1, q2 = _mlp(torch, [obs_dim + ACT, *hidden, 1]), _mlp(torch, [obs_dim + ACT, *hidden, 1])
    actor_t, q1_t, q2_t = copy.deepcopy(actor), copy.deepcopy(q1), copy.deepcopy(q2)
    opt_q = _adam(torch, list(q1.parameters()) + list(q2.parameters()), tuned)
    opt_a = _adam(torch, actor.parameters(), tuned)
    scale, bias = torch.ones(ACT), torch.zeros(ACT)
    step = [0]

    def pi(net, s):
        a = torch.tanh(net(s))
        return a if tuned else a * scale + bias

    def update():
        s, a, r, s2, d = (torch.from_numpy(x) for x in batch_source())
        with torch.no_grad():
            noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5) * (1 if tuned else scale)
            a2 = (pi(actor_t, s2) + noise).clamp(-1, 1)
            sa2 = torch.cat([s2, a2], 1)
            y = r.flatten() + (1 - d.flatten()) * GAMMA * torch.min(q1_t(sa2), q2_t(sa2)).view(-1)
        _critic_step(torch, q1, q2, opt_q, s, a, y)
        step[0] += 1
        if step[0] % 2 == 0:
            if tuned:
                _frozen([q1], True)
            loss_a = -q1(torch.cat([s, pi(actor, s)], 1)).mean()
            opt_a.zero_grad()
            loss_a.backward()
            opt_a.step()
            if tuned:
                _frozen([q1], False)
            _polyak(torch, [(actor, actor_t), (q1, q1_t), (q2, q2_t)], tuned)
    return update


class _GaussianActor:
    """CleanRL's SAC actor: a 256-256 trunk, separate mean and log σ layers, log σ = −5 + 3.5 (tanh ρ + 1)."""

    def __init__(self, torch, obs_dim, hidden):
        nn = torch.nn
        self.torch = torch
        self.trunk = nn.Sequential(_mlp(torch, [obs_dim, *hidden]), nn.ReLU())
        self.mean, self.log_std = nn.Linear(hidden[-1], ACT), nn.Linear(hidden[-1], ACT)
        self.modules = nn.ModuleList([self.trunk, self.mean, self.log_std])
        self.scale, self.bias = torch.ones(ACT), torch.zeros(ACT)

    def sample(self, s, rescale=True):
        torch = self.torch
        h = self.trunk(s)
        mu, log_std = self.mean(h), -5 + 3.5 * (torch.tanh(self.log_std(h)) + 1)
        normal = torch.distributions.Normal(mu, log_std.exp())
        u = normal.rsample()
        t = torch.tanh(u)
        if rescale:
            a = t * self.scale + self.bias
            log_pi = normal.log_prob(u) - torch.log(self.scale * (1 - t.pow(2)) + 1e-6)
        else:
            a = t
            log_pi = normal.log_prob(u) - torch.log(1 - t.pow(2) + 1e-6)
        return a, log_pi.sum(1, keepdim=True)


def sac_update(torch, batch_source, tuned, obs_dim=OBS, hidden=HIDDEN):
    """One SAC gradient step per call: critics and targets every call; the actor and α every call
    (tuned, as tinyrl) or twice every 2nd call (CleanRL's policy_frequency = 2)."""
    actor = _GaussianActor(torch, obs_dim, hidden)
    q1, q2 = _mlp(torch, [obs_dim + ACT, *hidden, 1]), _mlp(torch, [obs_dim + ACT, *hidden, 1])
    q1_t, q2_t = copy.deepcopy(q1), copy.deepcopy(q2)
    opt_q = _adam(torch, list(q1.parameters()) + list(q2.parameters()), tuned)
    opt_a = _adam(torch, actor.modules.parameters(), tuned)
    log_alpha = torch.zeros(1, requires_grad=True)
    opt_alpha = _adam(torch, [log_alpha], tuned)
    target_entropy = -float(ACT)
    alpha, step = [1.0], [0]
    rescale = not tuned

    def actor_and_alpha_step(s):
        if tuned:
            _frozen([q1, q2], True)
        a_pi, log_pi = actor.sample(s, rescale)
        sa_pi = torch.cat([s, a_pi], 1)
        loss_pi = (alpha[0] * log_pi - torch.min(q1(sa_pi), q2(sa_pi))).mean()
        opt_a.zero_grad()
        loss_pi.backward()
        opt_a.step()
        if tuned:
            _frozen([q1, q2], False)
            log_pi = log_pi.detach()
        else:
            with torch.no_grad():
                _, log_pi = actor.sample(s, rescale)
        loss_alpha = (-log_alpha.exp() * (log_pi + target_entropy)).mean()
        opt_alpha.zero_grad()
        loss_alpha.backward()
        opt_alpha.step()
        alpha[0] = log_alpha.exp().item()

    def update():
        s, a, r, s2, d = (torch.from_numpy(x) for x in batch_source())
        with torch.no_grad():
            a2, log_pi2 = actor.sample(s2, rescale)
            sa2 = torch.cat([s2, a2], 1)
            soft_q = torch.min(q1_t(sa2), q2_t(sa2)) - alpha[0] * log_pi2
            y = r.flatten() + (1 - d.flatten()) * GAMMA * soft_q.view(-1)
        _critic_step(torch, q1, q2, opt_q, s, a, y)
        step[0] += 1
        if tuned:
            actor_and_alpha_step(s)
        elif step[0] % 2 == 0:
            for _ in range(2):
                actor_and_alpha_step(s)
        _polyak(torch, [(q1, q1_t), (q2, q2_t)], tuned)
    return update
