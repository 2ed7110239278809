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

    if not isinstance(env_id, str) or not env_id:           # before .startswith: a number has none
        raise TinyRLError(f"the environment id must be a gymnasium id such as Pendulum-v1, got {env_id!r}")
    if env_id.startswith("Fetch") or env_id.startswith("Hand"):
        with contextlib.redirect_stderr(io.StringIO()):   # its import prints a notice about Adroit hands
            import gymnasium_robotics
        gym.register_envs(gymnasium_robotics)
    try:
        env = gym.make(env_id, **kwargs)
    except gym.error.Error as e:
        raise TinyRLError(f"cannot make environment '{env_id}': {e}. "
                          "Check the id (e.g. BipedalWalker-v3, Pendulum-v1)") from None
    except ImportError as e:        # "module:Env-v0" ids import the module first
        raise TinyRLError(f"cannot make environment '{env_id}': {e}") from None
    except Exception as e:          # the environment's own constructor failed: third-party code
        raise TinyRLError(f"cannot make environment '{env_id}': {type(e).__name__}: {e}") from None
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


def episode_seed(seed: int, episode: int) -> int:
    """The reset seed of training episode ``episode`` (0, 1, 2, …) of a run seeded ``seed``.

    Child number ``episode`` of the run's ``SeedSequence(seed)``, as one 32-bit integer for
    ``env.reset(seed=...)``: every episode gets its own seed, and any one of them can be recreated
    without replaying the episodes before it (which is what an exact resume needs)."""
    return int(np.random.SeedSequence(seed, spawn_key=(episode,)).generate_state(1)[0])


class EnvRunner:
    """Steps one environment for a training agent and keeps the episode bookkeeping.

    ``obs``          the current state s_t: a float32 array, or a goal environment's dict of float32 parts
    ``new_episode``  True when ``obs`` is the first state of an episode (an agent resets OU noise then)
    ``step(a)``      executes a ∈ [−1, 1]^d, returns a ``Step`` (r, s′, terminated, truncated, info), then
                     moves on: s ← s′, or a reset when the episode ended (terminated or truncated).
    ``finished``     (return, length, success) of each episode finished since the caller last cleared it;
                     success is ``info["is_success"]`` at the episode's last step, or None if the env has none.
    ``episodes``     episodes finished so far; the one in progress is episode number ``episodes``
    ``reward_min``   optional reward shaping for training only: rewards below it are raised to it
                     (e.g. −10 softens BipedalWalker's −100 fall penalty). Episode returns logged here are
                     always the environment's own, unshaped rewards.

    Exact resume. Episode i starts with ``env.reset(seed=episode_seed(seed, i))``, and the runner keeps
    the environment actions of the episode in progress. ``state_dict()`` saves them with the episode
    number; ``load_state_dict`` resets episode i with its seed and replays the actions, which brings a
    deterministic simulator (Pendulum, Box2D, MuJoCo on one machine) back to exactly the state it was in,
    without a simulator snapshot. The replayed steps are not handed to the agent: its replay buffer
    already holds them. For that, an episode must depend on its seed and actions alone, not on the
    episodes before it in the same env object: with ``make_env`` (a function that makes a new env),
    every episode after the first runs in a new env. The trainer passes it for the environments whose
    reset keeps simulator state (``reset_keeps_state``).
    """

    def __init__(self, env, seed: int, reward_min: float | None = None, episodes: int = 0,
                 make_env=None) -> None:
        self.env, self.seed, self.reward_min, self.make_env = env, int(seed), reward_min, make_env
        self.env_used = False                    # has self.env been reset yet?
        self.scaler = ActionScaler(env.action_space.low, env.action_space.high)
        self.layout = obs_layout(env)
        self.obs_dim = input_dim(self.layout)
        self.act_dim = env.action_space.shape[0]
        self.episode_return, self.episode_length, self.episodes = 0.0, 0, int(episodes)
        self.actions: list[np.ndarray] = []       # env actions of the episode in progress (for resume)
        self.finished: list[tuple[float, int, float | None]] = []   # episodes since the caller last read
        self.reset()

    def reset(self) -> None:
        """Start episode number ``self.episodes`` from its own seed (in a new env, given ``make_env``)."""
        if self.make_env is not None and self.env_used:
            self.env.close()
            self.env = self.make_env()
        self.env_used = True
        obs, _ = self.env.reset(seed=episode_seed(self.seed, self.episodes))
        self.obs = as_float32(obs)
        self.episode_return, self.episode_length, self.new_episode = 0.0, 0, True
        self.actions = []

    def step(self, action):
        if not np.all(np.isfinite(action)):
            raise DivergedError(f"the policy produced a non-finite action {action}")
        env_action = self.scaler.to_env(action)
        next_obs, reward, terminated, truncated, info = self.env.step(env_action)
        next_obs = as_float32(next_obs)
        self.actions.append(env_action)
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

    # ---- exact resume ----------------------------------------------------------------------------

    def state_dict(self) -> dict[str, np.ndarray]:
        """The episode in progress: its number, the seed of the run, the env actions so far (L, act_dim),
        and its return and current observation (to check a replay against)."""
        actions = np.array(self.actions, np.float64).reshape(len(self.actions), self.act_dim)
        return {"episode": np.array(self.episodes), "seed": np.array(self.seed), "actions": actions,
                "return": np.array(self.episode_return), "obs": flat_obs(self.obs)}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> bool:
        """Recreate the episode in progress by replaying its actions: -> True if the replay reproduced
        the saved observation and return exactly. If it did not (a non-deterministic simulator), the
        episode starts again from its first state and False is returned."""
        self.seed, self.episodes = int(state["seed"]), int(state["episode"])
        actions = np.asarray(state["actions"], np.float64)
        if actions.ndim != 2 or actions.shape[1] != self.act_dim:
            raise ValueError(f"runner state: actions of shape {actions.shape}, expected (L, {self.act_dim})")
        self.reset()
        ended = False
        for env_action in actions:
            next_obs, reward, terminated, truncated, _ = self.env.step(env_action)
            self.actions.append(env_action)
            self.episode_return += float(reward)
            self.episode_length += 1
            self.obs, self.new_episode = as_float32(next_obs), False
            if terminated or truncated:          # the saved episode was still running: this one is not it
                ended = True
                break
        exact = (not ended and self.episode_return == float(state["return"])
                 and np.array_equal(flat_obs(self.obs), np.asarray(state["obs"])))
        if not exact:
            self.reset()
        return exact

    def close(self) -> None:
        self.env.close()


def reset_keeps_state(env) -> bool:
    """True when ``env.reset`` leaves simulator state from earlier episodes behind, so that an episode
    depends on the ones before it: Box2D environments (BipedalWalker, LunarLander) keep one b2World for
    the env's life and only destroy the bodies in it, and the world's internal order of bodies and
    contacts, which the solver follows, carries over. MuJoCo environments reset their data in full
    (``mj_resetData``), and classic control has no state beyond its state vector."""
    world = getattr(env.unwrapped, "world", None)
    return type(world).__module__.split(".")[0] == "Box2D"


def flat_obs(obs) -> np.ndarray:
    """One float32 vector of an observation: the array itself, or a goal dict's parts in GOAL_KEYS order."""
    if isinstance(obs, dict):
        return np.concatenate([np.asarray(obs[k], np.float32).ravel() for k in GOAL_KEYS])
    return np.asarray(obs, np.float32).ravel()


def as_float32(obs):
    """An observation as float32: an array, or a goal environment's dict of arrays."""
    if isinstance(obs, dict):
        return {k: np.asarray(v, np.float32) for k, v in obs.items()}
    return np.asarray(obs, np.float32)
