"""Replay memory: a preallocated ring of float32 arrays, sampled uniformly without Python loops.

One transition is (s, a, r, s', d) with d = *terminated*: the episode ended because of the MDP (the
walker fell, or reached the end). A time-limit *truncation* is not stored as d = 1, so the target
y = r + γ (1 − d) Q′(s′, ·) still bootstraps from s′ there (Pardo et al., 2018, "Time Limits in RL").

Memory: (2·obs_dim + act_dim + 2) · 4 bytes per transition; BipedalWalker (24, 4): 216 B, so one
million transitions take 216 MB.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Batch(NamedTuple):
    """A minibatch: obs (N, obs_dim), action (N, act_dim), reward (N, 1), next_obs (N, obs_dim),
    terminated (N, 1) with 1.0 where the episode terminated at s′."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray


class ReplayBuffer:
    """Fixed capacity; when full, ``add`` overwrites the oldest transition."""

    FIELDS = ("obs", "action", "reward", "next_obs", "terminated")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, rng=None, dtype=np.float32) -> None:
        if capacity <= 0:
            raise ValueError(f"replay capacity must be a positive number of transitions, got {capacity}")
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, int(capacity)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.obs = np.zeros((capacity, obs_dim), dtype)
        self.action = np.zeros((capacity, act_dim), dtype)
        self.reward = np.zeros((capacity, 1), dtype)
        self.next_obs = np.zeros((capacity, obs_dim), dtype)
        self.terminated = np.zeros((capacity, 1), dtype)
        self.ptr = 0          # where the next transition goes
        self.size = 0         # how many slots hold a transition

    def __len__(self) -> int:
        return self.size

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, f).nbytes for f in self.FIELDS)

    def add(self, obs, action, reward, next_obs, terminated) -> None:
        obs, action, next_obs = np.asarray(obs), np.asarray(action), np.asarray(next_obs)
        for name, x, dim in (("obs", obs, self.obs_dim), ("action", action, self.act_dim),
                             ("next_obs", next_obs, self.obs_dim)):
            if x.shape != (dim,):
                raise ValueError(f"replay add: {name} has shape {x.shape}, expected ({dim},); "
                                 "add one transition at a time, flattened")
            if not np.all(np.isfinite(x)):
                raise ValueError(f"replay add: {name} contains NaN or inf: {x}")
        if not np.isfinite(reward):
            raise ValueError(f"replay add: reward is {reward}; the environment returned a non-finite reward")
        i = self.ptr
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(bool(terminated))
        self.ptr = (i + 1) % self.capacity                  # wrap around: overwrite the oldest next
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """N indices drawn uniformly (with replacement) from the stored transitions, one fancy index each."""
        if self.size == 0:
            raise ValueError("replay sample: the buffer is empty; add transitions before sampling")
        if batch_size > self.size:
            raise ValueError(f"replay sample: asked for {batch_size} transitions but the buffer holds only "
                             f"{self.size}; start updates after at least batch_size steps")
        idx = self.rng.integers(0, self.size, size=batch_size)   # (N,)
        return Batch(self.obs[idx], self.action[idx], self.reward[idx], self.next_obs[idx], self.terminated[idx])

    def state_dict(self) -> dict:
        n = self.size     # save only the filled part
        state = {f: getattr(self, f)[:n] for f in self.FIELDS}   # views: written out at once by the caller
        state.update(ptr=np.array(self.ptr), size=np.array(self.size))
        return state

    def load_state_dict(self, state: dict) -> None:
        n = int(state["size"])
        if n > self.capacity or state["obs"].shape[1:] != (self.obs_dim,):
            raise ValueError("replay state does not fit this buffer (capacity or observation size differ)")
        for f in self.FIELDS:
            getattr(self, f)[:n] = state[f]
        self.ptr, self.size = int(state["ptr"]), n
