"""Environments: the spec of one, making it, what its observations look like, and stepping it for an agent.

    spec.py          ``EnvSpec`` (id, make arguments, wrappers; recorded in config.json) and ``make_env``
    wrappers.py      the wrappers a spec adds (action repeat; training-only reward shaping; pixel observations)
    pixels.py        a rendered frame -> grayscale, resized, uint8 (NumPy only)
    observations.py  the parts of an observation, their sizes, and the flat float32 vector the networks read
    runner.py        ``EnvRunner``: act, step, s ← s′, resets, episode returns, exact resume

Only ``make_env`` imports gymnasium, inside the function: ``import tinyrl.envs`` needs NumPy alone.
"""

from .observations import GOAL_KEYS, as_float32, flat_obs, input_dim, is_goal_env, obs_layout
from .runner import UNSHAPED_REWARD, ActionScaler, EnvRunner, Step, episode_seed, reset_keeps_state, unshaped
from .spec import EnvSpec, check_spaces, make_env

__all__ = ["GOAL_KEYS", "UNSHAPED_REWARD", "ActionScaler", "EnvRunner", "EnvSpec", "Step", "as_float32",
           "check_spaces", "episode_seed", "flat_obs", "input_dim", "is_goal_env", "make_env", "obs_layout",
           "reset_keeps_state", "unshaped"]
