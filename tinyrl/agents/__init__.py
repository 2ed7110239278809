"""The agents, by name: each is one file that mirrors its paper's pseudocode."""

from .ddpg import DDPG, DDPGConfig
from .td3 import TD3, TD3Config

AGENTS = {"ddpg": (DDPG, DDPGConfig), "td3": (TD3, TD3Config)}

__all__ = ["AGENTS", "DDPG", "DDPGConfig", "TD3", "TD3Config"]
