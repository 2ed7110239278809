"""A trained policy on its own: observation -> action, no noise, no training code.

    policy = tinyrl.load_policy("results/td3-BipedalWalker-v3")    # a run folder or a policy .npz
    action = policy(obs)                                          # (obs_dim,) -> (act_dim,), env units
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .checkpoint import load_npz, save_npz
from .envs import ActionScaler
from .errors import TinyRLError
from .nn import MLP

FORMAT = "tinyrl-policy-1"


def save_policy(path, agent, env_id: str, action_low, action_high, extra: dict | None = None) -> None:
    actor = agent.nets["actor"]
    meta = {"format": FORMAT, "algo": agent.name, "env": env_id, "sizes": actor.sizes,
            "norm": agent.cfg.actor_norm, "action_low": np.asarray(action_low).tolist(),
            "action_high": np.asarray(action_high).tolist(), **(extra or {})}
    save_npz(path, {f"actor/{k}": v for k, v in actor.state_dict().items()}, meta)


class Policy:
    """μ(s) rescaled to the environment's action bounds. Call it on one observation or a batch."""

    def __init__(self, actor: MLP, meta: dict) -> None:
        self.actor, self.meta = actor.eval(), meta
        self.scaler = ActionScaler(meta["action_low"], meta["action_high"])
        self.obs_dim = actor.sizes[0]

    def __call__(self, obs):
        obs = np.asarray(obs, np.float32)
        if obs.shape[-1] != self.obs_dim:
            raise TinyRLError(f"the policy takes observations of size {self.obs_dim}, got shape {obs.shape}")
        single = obs.ndim == 1
        a = self.actor.forward(obs[None] if single else obs)
        a = self.scaler.to_env(a)
        return a[0] if single else a


def resolve_policy_path(path) -> Path:
    """A run or results folder means its policy.npz."""
    path = Path(path)
    if path.is_dir():
        path = path / "policy.npz"
    return path


def load_policy(path) -> Policy:
    arrays, meta = load_npz(resolve_policy_path(path), what="policy file")
    if meta.get("format") != FORMAT:
        raise TinyRLError(f"{path} is not a tinyrl policy file (format {meta.get('format')!r}); "
                          "pass a run folder or its policy.npz")
    actor = MLP(meta["sizes"], output_activation="tanh", norm=meta["norm"])
    actor.load_state_dict({k[len("actor/"):]: v for k, v in arrays.items() if k.startswith("actor/")})
    return Policy(actor, meta)
