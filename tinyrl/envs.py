"""Environments: make and check them, and step them for an agent (the loop's plumbing, written once).

Agents act in [−1, 1]^act_dim (the range of a tanh actor) and the ``EnvRunner`` maps actions to the
environment's Box bounds:  env_action = low + (a + 1)/2 · (high − low).  The replay buffer stores the
agent's [−1, 1] action, so the networks never see the environment's units.

Goal environments (gymnasium-robotics' Fetch tasks) observe a dict {"observation": o, "achieved_goal":
ag, "desired_goal": g}. The runner hands the dict on untouched: the buffer keeps its parts apart (HER
relabels g) and the networks read concat(o, g) (``tinyrl.buffers.flatten_obs``).
"""

from __future__ import annotations

import contextlib
import io
from typing import Any, NamedTuple

import numpy as np

from .errors import DivergedError, TinyRLError

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


def make_env(env_id: str, **kwargs):
    """gym.make with gymnasium-robotics registered and a clear error for unknown ids and bad spaces."""
    import gymnasium as gym

    if env_id.startswith("Fetch") or env_id.startswith("Hand"):
        with contextlib.redirect_stderr(io.StringIO()):   # its import prints a notice about Adroit hands
            import gymnasium_robotics
        gym.register_envs(gymnasium_robotics)
    try:
        env = gym.make(env_id, **kwargs)
    except gym.error.Error as e:
        raise TinyRLError(f"cannot make environment '{env_id}': {e}. "
                          "Check the id (e.g. BipedalWalker-v3, Pendulum-v1)") from None
    check_spaces(env, env_id)
    return env


def check_spaces(env, env_id: str = "") -> None:
    """tinyrl's agents need a flat continuous observation vector and a bounded continuous action vector."""
    from gymnasium import spaces

    obs, act = env.observation_space, env.action_space
    if not isinstance(act, spaces.Box) or len(act.shape) != 1:
        raise TinyRLError(f"{env_id}: the action space is {act}; DDPG, TD3 and SAC need a continuous "
                          "1-D Box action space (for discrete actions use a DQN-style method)")
    if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
        raise TinyRLError(f"{env_id}: the action space {act} is unbounded; a tanh actor needs finite bounds")
    if isinstance(obs, spaces.Dict):
        if set(obs.spaces) != set(GOAL_KEYS) or any(len(obs[k].shape) != 1 for k in GOAL_KEYS):
            raise TinyRLError(f"{env_id}: the observation space is a Dict {list(obs.spaces)}; tinyrl reads "
                              f"dicts only as goal environments with the flat parts {list(GOAL_KEYS)}")
        if not callable(getattr(env.unwrapped, "compute_reward", None)):
            raise TinyRLError(f"{env_id}: a goal environment needs env.unwrapped.compute_reward for HER")
        return
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1:
        raise TinyRLError(f"{env_id}: the observation space is {obs}; tinyrl's MLPs need a flat 1-D Box "
                          "(image observations would need a convolutional encoder)")


def is_goal_env(env) -> bool:
    from gymnasium import spaces

    return isinstance(env.observation_space, spaces.Dict)


def obs_layout(env) -> dict[str, int]:
    """The sizes of the observation's parts: {"observation": 24} for a flat Box, or for a goal environment
    {"observation": 10, "achieved_goal": 3, "desired_goal": 3}. The networks take the input
    concat(observation, desired_goal), of size ``input_dim(layout)``."""
    space = env.observation_space
    if is_goal_env(env):
        return {k: int(space[k].shape[0]) for k in GOAL_KEYS}
    return {"observation": int(space.shape[0])}


def input_dim(layout: dict[str, int]) -> int:
    """Width of the networks' input: the observation, plus the desired goal in a goal environment."""
    return layout["observation"] + layout.get("desired_goal", 0)


class ActionScaler:
    """a ∈ [−1, 1]^d  <->  env action ∈ [low, high]."""

    def __init__(self, low, high) -> None:
        self.low, self.high = np.asarray(low, np.float64), np.asarray(high, np.float64)

    def to_env(self, a):
        return self.low + (np.asarray(a) + 1.0) * 0.5 * (self.high - self.low)


class Step(NamedTuple):
    """What one env step returns to the agent: r, s′ and why the episode ended, if it did.

    terminated  the MDP ended at s′ (the walker fell): the target does not bootstrap, y = r.
    truncated   a time limit cut the episode at s′: s′ is an ordinary state and the target bootstraps.
    info        the environment's info dict (goal tasks put ``is_success`` there).
    """

    reward: float
    next_obs: Any
    terminated: bool
    truncated: bool
    info: dict


class EnvRunner:
    """Steps one environment for a training agent and keeps the episode bookkeeping.

    ``obs``          the current state s_t: a float32 array, or a goal environment's dict of float32 parts
    ``new_episode``  True when ``obs`` is the first state of an episode (an agent resets OU noise then)
    ``step(a)``      executes a ∈ [−1, 1]^d, returns a ``Step`` (r, s′, terminated, truncated, info), then
                     moves on: s ← s′, or a reset when the episode ended (terminated or truncated).
    ``finished``     (return, length, success) of each episode finished since the caller last cleared it;
                     success is ``info["is_success"]`` at the episode's last step, or None if the env has none.
    ``reward_min``   optional reward shaping for training only: rewards below it are raised to it
                     (e.g. −10 softens BipedalWalker's −100 fall penalty). Episode returns logged here are
                     always the environment's own, unshaped rewards.
    """

    def __init__(self, env, seed: int, reward_min: float | None = None) -> None:
        self.env, self.reward_min = env, reward_min
        self.scaler = ActionScaler(env.action_space.low, env.action_space.high)
        self.layout = obs_layout(env)
        self.obs_dim = input_dim(self.layout)
        self.act_dim = env.action_space.shape[0]
        self.episode_return, self.episode_length, self.episodes = 0.0, 0, 0
        self.finished: list[tuple[float, int, float | None]] = []   # episodes since the caller last read
        self.reset(seed)

    def reset(self, seed=None) -> None:
        obs, _ = self.env.reset(seed=seed)
        self.obs = as_float32(obs)
        self.episode_return, self.episode_length, self.new_episode = 0.0, 0, True

    def step(self, action):
        if not np.all(np.isfinite(action)):
            raise DivergedError(f"the policy produced a non-finite action {action}")
        next_obs, reward, terminated, truncated, info = self.env.step(self.scaler.to_env(action))
        next_obs = as_float32(next_obs)
        self.episode_return += float(reward)
        self.episode_length += 1
        if self.reward_min is not None:
            reward = max(float(reward), self.reward_min)
        self.new_episode = False
        if terminated or truncated:
            self.episodes += 1
            success = float(info["is_success"]) if "is_success" in info else None
            self.finished.append((self.episode_return, self.episode_length, success))
            self.reset()
        else:
            self.obs = next_obs       # easy to miss: s ← s′ (the last state of an episode is never acted on)
        return Step(float(reward), next_obs, bool(terminated), bool(truncated), info)


def as_float32(obs):
    """An observation as float32: an array, or a goal environment's dict of arrays."""
    if isinstance(obs, dict):
        return {k: np.asarray(v, np.float32) for k, v in obs.items()}
    return np.asarray(obs, np.float32)
