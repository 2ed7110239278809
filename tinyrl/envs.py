"""Environments: make and check them, and step them for an agent (the loop's plumbing, written once).

Agents act in [−1, 1]^act_dim (the range of a tanh actor) and the ``EnvRunner`` maps actions to the
environment's Box bounds:  env_action = low + (a + 1)/2 · (high − low).  The replay buffer stores the
agent's [−1, 1] action, so the networks never see the environment's units.
"""

from __future__ import annotations

import numpy as np

from .errors import DivergedError, TinyRLError


def make_env(env_id: str, **kwargs):
    """gym.make with gymnasium-robotics registered and a clear error for unknown ids and bad spaces."""
    import gymnasium as gym

    if env_id.startswith("Fetch") or env_id.startswith("Hand"):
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
        raise TinyRLError(f"{env_id}: the observation space is a Dict {list(obs.spaces)} (a goal environment); "
                          "these need the HER buffer, which tinyrl does not have yet")
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1:
        raise TinyRLError(f"{env_id}: the observation space is {obs}; tinyrl's MLPs need a flat 1-D Box "
                          "(image observations would need a convolutional encoder)")


class ActionScaler:
    """a ∈ [−1, 1]^d  <->  env action ∈ [low, high]."""

    def __init__(self, low, high) -> None:
        self.low, self.high = np.asarray(low, np.float64), np.asarray(high, np.float64)

    def to_env(self, a):
        return self.low + (np.asarray(a) + 1.0) * 0.5 * (self.high - self.low)


class EnvRunner:
    """Steps one environment for a training agent and keeps the episode bookkeeping.

    ``obs``          the current state s_t (float32)
    ``new_episode``  True when ``obs`` is the first state of an episode (an agent resets OU noise then)
    ``step(a)``      executes a ∈ [−1, 1]^d, returns (r, s′, terminated), then moves on: s ← s′, or a reset
                     when the episode ended (terminated or truncated).
    ``reward_min``   optional reward shaping for training only: rewards below it are raised to it
                     (e.g. −10 softens BipedalWalker's −100 fall penalty). Episode returns logged here are
                     always the environment's own, unshaped rewards.
    """

    def __init__(self, env, seed: int, reward_min: float | None = None) -> None:
        self.env, self.reward_min = env, reward_min
        self.scaler = ActionScaler(env.action_space.low, env.action_space.high)
        self.obs_dim = env.observation_space.shape[0]
        self.act_dim = env.action_space.shape[0]
        self.episode_return, self.episode_length, self.episodes = 0.0, 0, 0
        self.finished: list[tuple[float, int]] = []    # (return, length) of episodes since last read
        self.reset(seed)

    def reset(self, seed=None) -> None:
        obs, _ = self.env.reset(seed=seed)
        self.obs = np.asarray(obs, np.float32)
        self.episode_return, self.episode_length, self.new_episode = 0.0, 0, True

    def step(self, action):
        if not np.all(np.isfinite(action)):
            raise DivergedError(f"the policy produced a non-finite action {action}")
        next_obs, reward, terminated, truncated, _ = self.env.step(self.scaler.to_env(action))
        next_obs = np.asarray(next_obs, np.float32)
        self.episode_return += float(reward)
        self.episode_length += 1
        if self.reward_min is not None:
            reward = max(float(reward), self.reward_min)
        self.new_episode = False
        if terminated or truncated:
            self.episodes += 1
            self.finished.append((self.episode_return, self.episode_length))
            self.reset()
        else:
            self.obs = next_obs       # easy to miss: s ← s′ (the last state of an episode is never acted on)
        return float(reward), next_obs, bool(terminated)
