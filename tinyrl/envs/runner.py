"""The runner: steps one environment for a training agent and keeps the episode bookkeeping.

Agents act in [−1, 1]^act_dim (the range of a tanh actor) and the runner maps actions to the
environment's Box bounds:  env_action = low + (a + 1)/2 · (high − low).  The replay buffer stores the
agent's [−1, 1] action, so the networks never see the environment's units.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from ..errors import DivergedError
from .observations import as_float32, flat_obs, input_dim, obs_layout

# The info key under which a training-only reward wrapper (tinyrl.envs.wrappers) leaves the environment's
# own reward, so that the returns the runner logs are always the unshaped ones.
UNSHAPED_REWARD = "unshaped_reward"


def unshaped(reward, info: dict) -> float:
    """The environment's own reward of a step: the one a training-only wrapper left in ``info``, if any."""
    return float(info.get(UNSHAPED_REWARD, reward))


class ActionScaler:
    """a ∈ [−1, 1]^d  <->  env action ∈ [low, high]."""

    def __init__(self, low, high) -> None:
        self.low, self.high = np.asarray(low, np.float64), np.asarray(high, np.float64)

    def to_env(self, a):
        return self.low + (np.asarray(a) + 1.0) * 0.5 * (self.high - self.low)


class Step(NamedTuple):
    """What one agent step returns to the agent (one env step, or ``EnvSpec.action_repeat`` of them): r, s′ and
    why the episode ended, if it did.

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

    Rewards. ``Step.reward`` is what the environment returned, which for a training environment built
    from an ``EnvSpec`` with training-only shaping (``reward_min``) is the shaped reward the agent learns
    from. The returns in ``finished`` are always the environment's own: a shaping wrapper leaves the
    unshaped reward in ``info[UNSHAPED_REWARD]``, and the runner adds that up.

    Exact resume. Episode i starts with ``env.reset(seed=episode_seed(seed, i))``, and the runner keeps
    the environment actions of the episode in progress. ``state_dict()`` saves them with the episode
    number; ``load_state_dict`` resets episode i with its seed and replays the actions, which brings a
    deterministic simulator (Pendulum, Box2D, MuJoCo on one machine) back to exactly the state it was in,
    without a simulator snapshot. The replayed steps are not handed to the agent: its replay buffer
    already holds them. For that, an episode must depend on its seed and actions alone, not on the
    episodes before it in the same env object: with ``new_env`` (a function that makes a new env),
    every episode after the first runs in a new env. The trainer passes it for the environments whose
    reset keeps simulator state (``reset_keeps_state``).
    """

    def __init__(self, env, seed: int, episodes: int = 0, new_env=None) -> None:
        self.env, self.seed, self.new_env = env, int(seed), new_env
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
        """Start episode number ``self.episodes`` from its own seed (in a new env, given ``new_env``)."""
        if self.new_env is not None and self.env_used:
            self.env.close()
            self.env = self.new_env()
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
        self.episode_return += unshaped(reward, info)
        self.episode_length += 1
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
            next_obs, reward, terminated, truncated, info = self.env.step(env_action)
            self.actions.append(env_action)
            self.episode_return += unshaped(reward, info)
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
