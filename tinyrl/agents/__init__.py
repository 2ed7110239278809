"""The agents, by name: each is one file that mirrors its paper's pseudocode."""

from .ddpg import DDPG, DDPGConfig
from .sac import SAC, SACConfig
from .td3 import TD3, TD3Config

AGENTS = {"ddpg": (DDPG, DDPGConfig), "td3": (TD3, TD3Config), "sac": (SAC, SACConfig)}

__all__ = ["AGENTS", "DDPG", "DDPGConfig", "SAC", "SACConfig", "TD3", "TD3Config"]
