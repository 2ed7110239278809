"""What DDPG, TD3 and SAC share that is not their algorithm: the hyperparameters they have in common,
documented once, acting greedily, and the bookkeeping of saving and restoring an agent.

The algorithm itself, line by line, is in each agent's own file.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..noise import GaussianNoise, LinearSchedule, OUNoise
from ..policy import greedy_action


@dataclass
class AgentConfig:
    """Hyperparameters every off-policy actor-critic here uses. Each agent overrides the defaults.

    Units: "env steps" count calls to env.step; "gradient steps" count critic updates.
    """

    hidden: tuple = (256, 256)
    """Widths of the hidden layers of the actor and of each critic, e.g. (400, 300)."""
    actor_lr: float = 1e-3
    """Adam learning rate η of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate η of the critic(s)."""
    critic_weight_decay: float = 0.0
    """L2 weight decay λ of the critic's Adam (the DDPG paper: 1e-2); added to the gradient as λθ."""
    gamma: float = 0.99
    """Discount γ in y = r + γ (1 − d) Q′(s′, a′)."""
    tau: float = 0.005
    """Polyak rate τ in θ′ ← τθ + (1 − τ)θ′ (per target update)."""
    batch_size: int = 256
    """Minibatch size N (transitions per gradient step)."""
    buffer_size: int = 1_000_000
    """Replay capacity in transitions; the oldest are overwritten."""
    start_steps: int = 10_000
    """Env steps of uniform random actions before the policy acts; gradient steps start after them too."""
    critic_action_layer: int = 0
    """Which Linear layer of the critic receives the action: 0 = input (TD3), 1 = second layer (DDPG)."""
    init: str = "pytorch"
    """"pytorch": fan-in uniform everywhere; "ddpg": and U(±3e-3) output layers (Lillicrap et al.)."""
    her: str = "future"
    """Goal environments only: hindsight relabelling strategy of the HER buffer, "future", "final",
    "episode" or "none" (plain replay of the original goals). Ignored for other environments."""
    her_k: int = 4
    """Goal environments only: k relabelled goals per original one; a fraction k/(k + 1) of each
    sampled minibatch is relabelled (k = 4: 80 %)."""
    normalize_obs: bool | None = None
    """Normalise network inputs by running mean/std (clipped to ±5, as in HER's code). None: on for goal
    environments, off otherwise."""

    @classmethod
    def from_dict(cls, values: dict) -> "AgentConfig":
        known = {f.name for f in fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown {cls.__name__} settings {sorted(unknown)}; known: {sorted(known)}")
        values = dict(values)
        if "hidden" in values:
            values["hidden"] = tuple(values["hidden"])
        return cls(**values)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class DeterministicConfig(AgentConfig):
    """What the deterministic-policy agents (DDPG, TD3) add: exploration noise added to μ(s), and an
    optional normalisation inside the actor. (SAC explores by sampling its own stochastic policy.)"""

    noise: str = "gaussian"
    """Exploration noise added to μ(s): "gaussian" (ε ~ N(0, σ²)) or "ou" (Ornstein–Uhlenbeck, θ = 0.15)."""
    noise_sigma: float = 0.1
    """Exploration noise scale σ, in units of the [−1, 1] action range."""
    noise_sigma_final: float | None = None
    """If set, σ decays linearly from noise_sigma to this value over noise_decay_steps env steps."""
    noise_decay_steps: int = 1_000_000
    """Env steps over which σ decays (used only with noise_sigma_final)."""
    actor_norm: str | None = None
    """Normalisation before each hidden activation of the actor: None, "batch" or "layer"."""


def exploration_noise(cfg: DeterministicConfig, act_dim: int, rng) -> GaussianNoise | OUNoise:
    """The exploration noise the config asks for (σ constant or linearly decayed)."""
    sigma = cfg.noise_sigma
    if cfg.noise_sigma_final is not None:
        sigma = LinearSchedule(cfg.noise_sigma, cfg.noise_sigma_final, cfg.noise_decay_steps)
    if cfg.noise == "gaussian":
        return GaussianNoise(act_dim, sigma=sigma, rng=rng)
    if cfg.noise == "ou":
        return OUNoise(act_dim, sigma=sigma, rng=rng)
    raise ValueError(f"unknown noise '{cfg.noise}': use 'gaussian' or 'ou'")


class Agent:
    """What every agent offers the trainer, and saving and restoring.

    Subclasses list their networks in ``self.nets`` and optimisers in ``self.opts``; ``self.buffer``,
    ``self.noise`` (if the agent has one), ``self.rng`` and ``self.counters`` complete the state.
    ``train_step(runner)`` returns a dict of the metrics named in ``METRICS`` (or {} during warm-up);
    the trainer logs whatever it reports. ``policy_head`` says how the actor's output becomes the greedy
    action (see ``tinyrl.policy.greedy_action``); the policy file records it.
    """

    name = "agent"
    policy_head = "tanh"
    METRICS = {
        "critic_loss": "mean TD error² (y − Q)² since the previous row; it grows as Q grows, watch for blow-ups",
        "actor_loss": "mean −Q(s, μ(s)) since the previous row; it falls as the policy finds better actions",
        "q": "mean Q(s, a) on sampled batches; it should track the discounted return, not run away",
    }

    def act_greedy(self, obs) -> np.ndarray:
        """The greedy action in [−1, 1]^act_dim.   obs: (obs_dim,) or a goal dict -> (act_dim,)

        The input is what the networks learn from: the buffer's ``inputs`` flattens a goal dict to
        concat(o, g) and normalises it with the statistics of the stored data (when it normalises)."""
        actor = self.nets["actor"]
        actor.eval()                                  # batch norm uses its running statistics
        out = actor.forward(self.buffer.inputs(obs)[None])[0]
        actor.train()
        return greedy_action(out, self.policy_head, self.act_dim)

    def state_dict(self) -> dict:
        state = {}
        for name, net in self.nets.items():
            state.update({f"nets/{name}/{k}": v for k, v in net.state_dict().items()})
        for name, opt in self.opts.items():
            state.update({f"opts/{name}/{k}": v for k, v in opt.state_dict().items()})
        state.update({f"buffer/{k}": v for k, v in self.buffer.state_dict().items()})
        if getattr(self, "noise", None) is not None:
            state.update({f"noise/{k}": v for k, v in self.noise.state_dict().items()})
        state["rng"] = np.array(json.dumps(self.rng.bit_generator.state))
        if self.buffer.rng is not self.rng:            # a buffer plugged in with its own generator
            state["buffer_rng"] = np.array(json.dumps(self.buffer.rng.bit_generator.state))
        state["counters"] = np.array(json.dumps(self.counters))
        return state

    def load_state_dict(self, state: dict) -> None:
        def part(prefix):
            return {k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)}

        for name, net in self.nets.items():
            net.load_state_dict(part(f"nets/{name}/"))
        for name, opt in self.opts.items():
            opt.load_state_dict(part(f"opts/{name}/"))
        self.buffer.load_state_dict(part("buffer/"))
        if getattr(self, "noise", None) is not None:
            self.noise.load_state_dict(part("noise/"))
        self.rng.bit_generator.state = json.loads(str(state["rng"]))
        if self.buffer.rng is not self.rng:
            self.buffer.rng.bit_generator.state = json.loads(str(state["buffer_rng"]))
        self.counters.update(json.loads(str(state["counters"])))
