"""Replay memory: a preallocated ring of float32 arrays, sampled uniformly without Python loops.

One transition is (s, a, r, s', d) with d = *terminated*: the episode ended because of the MDP (the
walker fell, or reached the end). A time-limit *truncation* is not stored as d = 1, so the target
y = r + γ (1 − d) Q′(s′, ·) still bootstraps from s′ there (Pardo et al., 2018, "Time Limits in
Reinforcement Learning", arXiv:1712.00378).

The buffer contract
-------------------
Every buffer in tinyrl (``ReplayBuffer`` here, ``tinyrl.her.HERBuffer``, and for pixel observations
``tinyrl.frame_buffer.FrameReplayBuffer``, whose obs are images (N, H, W, k·C), and
``tinyrl.episode_filter.EpisodeFilter`` around a ``ReplayBuffer``) offers the same methods, so an
agent holds ``self.buffer`` and never asks which kind it is (the same idea as Stable-Baselines3, whose
``ReplayBuffer`` and ``HerReplayBuffer`` share one sampling interface: DLR-RM/stable-baselines3,
``stable_baselines3/common/buffers.py`` and ``stable_baselines3/her/her_replay_buffer.py``):

``add(obs, action, reward, next_obs, terminated, truncated=False)``
    one environment step, exactly as ``env.step`` returned it. ``obs`` and ``next_obs`` are either flat
    arrays (obs_dim,) or a goal-environment dict ``{"observation": (o,), "achieved_goal": (g,),
    "desired_goal": (g,)}``. ``truncated`` is the time-limit flag: a plain replay buffer ignores it
    (it stores transitions, not episodes); an episode buffer uses ``terminated or truncated`` to close
    the episode.
``sample(batch_size) -> Batch``
    float arrays obs (N, in_dim), action (N, act_dim), reward (N, 1), next_obs (N, in_dim),
    terminated (N, 1). ``in_dim`` is the size of the network input: obs_dim here, o + g for a goal env.
    With a normalizer, obs and next_obs come out normalised (float32).
``inputs(obs) -> float32 array``
    what the networks see for an observation: ``flatten_obs``, then the normalizer if there is one. It
    takes one observation ((obs_dim,) or a dict of 1-D arrays) or a batch. The agent acts on
    ``buffer.inputs(obs)``, so acting and learning see the same inputs.
``state_dict() -> dict of numpy arrays`` / ``load_state_dict(state)``
    everything needed to resume; the normalizer's arrays appear under ``normalizer/`` keys.
``__len__``  how many transitions can be sampled;  ``nbytes``  the memory the arrays hold;
``normalizer``  the ``tinyrl.normalizer.Normalizer`` or None (raw stored, normalised at sampling time).

Memory: (2·obs_dim + act_dim + 2) · 4 bytes per transition; BipedalWalker (24, 4): 216 B, so one
million transitions take 216 MB.
"""

from __future__ import annotations

from collections.abc import Mapping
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


def flatten_obs(obs) -> np.ndarray:
    """The network input for an observation: concat(observation, desired_goal) for a goal-env dict.

    dict of (o,) and (g,) -> (o + g,);  dict of (N, o) and (N, g) -> (N, o + g) (joined on the last
    axis). ``achieved_goal`` is left out: the policy π(s, g) sees the state and the goal it is asked to
    reach (Schaul et al., 2015, "Universal Value Function Approximators"; in Fetch the achieved goal is
    part of the observation anyway). Anything that is not a dict passes through as an array.
    """
    if not isinstance(obs, Mapping):
        return np.asarray(obs)
    if "observation" not in obs or "desired_goal" not in obs:
        raise ValueError(f"a goal-environment observation needs 'observation' and 'desired_goal' keys; "
                         f"this dict has {sorted(obs)}")
    return np.concatenate([np.asarray(obs["observation"]), np.asarray(obs["desired_goal"])], axis=-1)


def normalizer_state(normalizer) -> dict:
    """The normalizer's arrays under ``normalizer/`` keys, or {} without one (for a buffer's state_dict)."""
    if normalizer is None:
        return {}
    return {f"normalizer/{k}": v for k, v in normalizer.state_dict().items()}


def load_normalizer_state(normalizer, state: dict, who: str) -> None:
    """Restore ``normalizer/`` keys of a buffer state; saved and live buffers must agree on having one."""
    part = {k[len("normalizer/"):]: v for k, v in state.items() if k.startswith("normalizer/")}
    if normalizer is None and part:
        raise ValueError(f"{who} state has a normalizer but this buffer has none; "
                         "create the buffer with normalizer=Normalizer(...) to load it")
    if normalizer is not None:
        if not part:
            raise ValueError(f"{who} state has no normalizer but this buffer has one; the checkpoint "
                             "was saved without input normalisation")
        normalizer.load_state_dict(part)


def check_normalizer(normalizer, in_dim: int, who: str) -> None:
    """A buffer's normalizer must be sized for the network input the buffer returns (in_dim)."""
    if normalizer is not None and normalizer.dim != in_dim:
        raise ValueError(f"{who}: the normalizer is for inputs of size {normalizer.dim}, but this buffer's "
                         f"network inputs have size {in_dim}")


def check_transition(obs: np.ndarray, action: np.ndarray, reward, next_obs: np.ndarray, obs_dim: int,
                     act_dim: int) -> None:
    """One flattened transition as a replay buffer stores it: obs and next_obs (obs_dim,), action
    (act_dim,), all finite. A ValueError says which part is wrong."""
    for name, x, dim in (("obs", obs, obs_dim), ("action", action, act_dim), ("next_obs", next_obs, obs_dim)):
        if x.shape != (dim,):
            raise ValueError(f"replay add: {name} has shape {x.shape}, expected ({dim},); "
                             "add one transition at a time, flattened (a goal-env dict is stored "
                             "as concat(observation, desired_goal))")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"replay add: {name} contains NaN or inf: {x}")
    if not np.isfinite(reward):
        raise ValueError(f"replay add: reward is {reward}; the environment returned a non-finite reward")


class ReplayBuffer:
    """Fixed capacity; when full, ``add`` overwrites the oldest transition.

    obs_dim     int               size of a stored observation (o + g for a goal env: see ``flatten_obs``)
    act_dim     int               size of an action
    capacity    int               transitions kept
    rng         np.random.Generator used by ``sample``
    dtype       storage dtype (float32: half the memory of float64, and what the networks compute in)
    normalizer  Normalizer or None; updated with each added obs, applied to obs and next_obs in
                ``sample`` and in ``inputs``. Stored arrays stay raw, so the statistics can keep moving.
    """

    FIELDS = ("obs", "action", "reward", "next_obs", "terminated")

    def __init__(self, obs_dim: int, act_dim: int, capacity: int, rng=None, dtype=np.float32,
                 normalizer=None) -> None:
        if capacity <= 0:
            raise ValueError(f"replay capacity must be a positive number of transitions, got {capacity}")
        check_normalizer(normalizer, obs_dim, "replay buffer")
        self.obs_dim, self.act_dim, self.capacity = obs_dim, act_dim, int(capacity)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.normalizer = normalizer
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

    def add(self, obs, action, reward, next_obs, terminated, truncated=False) -> None:
        """Store one transition. ``truncated`` is accepted for the shared contract and not stored: a
        time-limit end still bootstraps from s′ (see the module docstring)."""
        obs, action, next_obs = flatten_obs(obs), np.asarray(action), flatten_obs(next_obs)
        check_transition(obs, action, reward, next_obs, self.obs_dim, self.act_dim)
        if self.normalizer is not None:
            self.normalizer.update(obs)                     # statistics of collected data only
        i = self.ptr
        self.obs[i] = obs
        self.action[i] = action
        self.reward[i] = reward
        self.next_obs[i] = next_obs
        self.terminated[i] = float(bool(terminated))
        self.ptr = (i + 1) % self.capacity                  # wrap around: overwrite the oldest next
        self.size = min(self.size + 1, self.capacity)

    def inputs(self, obs) -> np.ndarray:
        """Network input for one observation or a batch: (obs_dim,) or (N, obs_dim) (or a goal-env
        dict of those) -> float32 of the same leading shape, normalised if there is a normalizer."""
        flat = flatten_obs(obs)
        if flat.ndim == 0 or flat.shape[-1] != self.obs_dim:
            raise ValueError(f"replay inputs: observation has shape {flat.shape} after flatten_obs, "
                             f"expected (..., {self.obs_dim})")
        if self.normalizer is None:
            return np.asarray(flat, np.float32)
        return self.normalizer(flat)

    def sample(self, batch_size: int) -> Batch:
        """N indices drawn uniformly (with replacement) from the stored transitions, one fancy index each."""
        if self.size == 0:
            raise ValueError("replay sample: the buffer is empty; add transitions before sampling")
        if batch_size > self.size:
            raise ValueError(f"replay sample: asked for {batch_size} transitions but the buffer holds only "
                             f"{self.size}; start updates after at least batch_size steps")
        idx = self.rng.integers(0, self.size, size=batch_size)   # (N,)
        obs, next_obs = self.obs[idx], self.next_obs[idx]        # (N, obs_dim) each
        if self.normalizer is not None:
            # ŝ = clip((s − μ) / σ, −5, 5) with today's μ, σ: the stored data stays raw
            obs, next_obs = self.normalizer(obs), self.normalizer(next_obs)
        return Batch(obs, self.action[idx], self.reward[idx], next_obs, self.terminated[idx])

    def state_dict(self) -> dict:
        n = self.size     # save only the filled part
        state = {f: getattr(self, f)[:n] for f in self.FIELDS}   # views: written out at once by the caller
        state.update(ptr=np.array(self.ptr), size=np.array(self.size))
        state.update(normalizer_state(self.normalizer))
        return state

    def load_state_dict(self, state: dict) -> None:
        n = int(state["size"])
        if n > self.capacity or state["obs"].shape[1:] != (self.obs_dim,) \
                or state["action"].shape[1:] != (self.act_dim,):
            raise ValueError(f"replay state does not fit this buffer: it holds {n} transitions of obs "
                             f"{state['obs'].shape[1:]}, action {state['action'].shape[1:]}; this buffer "
                             f"has capacity {self.capacity}, obs ({self.obs_dim},), action ({self.act_dim},)")
        load_normalizer_state(self.normalizer, state, "replay")
        for f in self.FIELDS:
            getattr(self, f)[:n] = state[f]
        self.ptr, self.size = int(state["ptr"]), n
