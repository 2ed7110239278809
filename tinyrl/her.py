"""Hindsight Experience Replay: an episode buffer that swaps in goals the agent actually reached.

Andrychowicz et al., 2017, "Hindsight Experience Replay", arXiv:1707.01495, Algorithm 1 (paraphrased;
the tags ``[n]`` in the code below name these lines):

     1  Given: an off-policy algorithm A, a strategy S for sampling replay goals, a reward r(s, a, g)
     2  Initialise A and the replay buffer R
     3  for episode = 1 … M:
     4      sample a goal g and an initial state s_0
     5      for t = 0 … T − 1:  a_t ← π_b(s_t ‖ g); execute a_t, observe s_{t+1}
     6      for t = 0 … T − 1:
     7          r_t = r(s_t, a_t, g);  store (s_t ‖ g, a_t, r_t, s_{t+1} ‖ g) in R        (plain replay)
     8          G = S(current episode)                                      (goals for replay)
     9          for g′ in G:  r′ = r(s_t, a_t, g′);  store (s_t ‖ g′, a_t, r′, s_{t+1} ‖ g′) in R
    10      for t = 1 … N:  sample a minibatch B from R; one optimisation step of A on B

In the Fetch tasks r(s, a, g) = −[‖ag(s_{t+1}) − g‖ > 0.05]: the reward depends only on the goal
achieved after the step, so ``compute_reward(achieved_goal, desired_goal, info)`` is all we need.

What this buffer does instead (the way the reference code does it: openai/baselines,
``baselines/her/her_sampler.py``; and Stable-Baselines3, DLR-RM/stable-baselines3,
``stable_baselines3/her/her_replay_buffer.py``):

Deviations from Algorithm 1, and why
------------------------------------
- Relabelling happens at *sampling* time [10], not at storing time [7-9]. Each episode is stored
  once; each sampled transition keeps its goal g with probability 1/(1 + k) and gets a g′ from S
  with probability p = 1 − 1/(1 + k) (k = 4: p = 0.8), the same 1 : k mix of real and replayed
  goals as storing k extra copies, in 1/(k + 1) of the memory, with fresh g′ at every draw.
- The reward is recomputed for the whole batch, relabelled or not, by the environment's own
  vectorised ``compute_reward`` (its argument ``info`` is passed as None: Fetch ignores it). The
  reward given to ``add`` is checked and discarded, so a reward always agrees with its goal.
- Transitions are drawn uniformly over all stored transitions. The reference draws an episode
  uniformly, then t uniformly in it; that is the same when every episode lasts T steps (Fetch),
  but with episodes of different lengths it would make each step of a short episode more likely.
  Here an episode is drawn with probability T_ep / Σ T_ep, so every transition has 1 / len(buffer).
- ``terminated`` is stored as the environment reported it, not recomputed for g′. Fetch never
  terminates (episodes end by time limit only), so this only matters for other goal environments.
- One ``Normalizer`` over the network input concat(o, g′) instead of the reference's separate o
  and g normalisers: the statistics are per dimension, so they are the same numbers. It is updated
  once per finished episode with every step's input relabelled once by the strategy (the
  reference's ``_update_normalizer`` does this with resampled steps), so it sees the goals the
  networks will be trained on.
- Only complete episodes are sampled. Once the ring is full, a new episode takes the oldest
  episode's slot at its first step, so the oldest leaves the buffer then, not when the new one ends.

Goal strategies S (Andrychowicz et al., section 4.5), for a transition at time t of an episode with
T_ep steps, whose achieved goals are ag_0 … ag_{T_ep} (ag_t belongs to s_t):

    future   g′ = ag_{t′}, t′ uniform in [t + 1, T_ep]    (a state reached after this step)
    final    g′ = ag_{T_ep}                               (where the episode ended)
    episode  g′ = ag_{t′}, t′ uniform in [1, T_ep]        (any state reached in this episode)
    none     g′ = g, never relabel                        (plain experience replay, for comparison)

(The paper's fourth strategy, "random", takes achieved goals from anywhere in the buffer, not only
this episode; it is not offered here.)

Memory, per episode slot: ((T + 1)(o + g) + T(g + a + 1)) · 4 bytes + 8. FetchPush (o = 25, g = 3,
a = 4, T = 50): 7,320 B per episode, 146 B per transition; one million transitions take 146 MB.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from .buffers import Batch, check_normalizer, flatten_obs, load_normalizer_state, normalizer_state

STRATEGIES = ("future", "final", "episode", "none")


class HERBuffer:
    """A ring of whole episodes, relabelled when sampled; the buffer contract of ``tinyrl.buffers``.

    obs_dim            int    size o of ``obs["observation"]``
    goal_dim           int    size g of ``obs["achieved_goal"]`` and ``obs["desired_goal"]``
    act_dim            int    size of an action
    capacity           int    transitions; the buffer keeps ``capacity // max_episode_steps`` episodes
    max_episode_steps  int    T, the environment's time limit (FetchReach: 50); a longer episode is an error
    compute_reward     callable (achieved_goal (N, g), desired_goal (N, g), info) -> (N,): the
                       environment's own ``env.unwrapped.compute_reward``, called once per batch
    strategy           str    "future", "final", "episode" or "none" (see the module docstring)
    k                  float  replayed goals per real goal, k ≥ 0; relabel probability p = 1 − 1/(1 + k)
    rng                np.random.Generator for sampling and relabelling
    normalizer         Normalizer over inputs of size o + g, or None
    dtype              storage dtype (float32)

    Storage, E = capacity // T episode slots, preallocated:
        obs            (E, T + 1, o)   o_t; index t + 1 is the next observation of step t
        achieved_goal  (E, T + 1, g)   ag_t, likewise
        desired_goal   (E, T, g)       the goal g the episode was given, per step
        action         (E, T, act_dim)
        terminated     (E, T)
        episode_len    (E,)            T_ep of a complete episode; 0 for a slot that is empty or being
                                       written, so only complete episodes are ever sampled

    Sampled batches: obs = concat(o_t, g′) (N, o + g), next_obs = concat(o_{t+1}, g′), reward
    compute_reward(ag_{t+1}, g′) (N, 1), terminated (N, 1), all in ``dtype`` (obs and next_obs float32
    and normalised when there is a normalizer).
    """

    FIELDS = ("obs", "achieved_goal", "desired_goal", "action", "terminated", "episode_len")

    def __init__(self, obs_dim: int, goal_dim: int, act_dim: int, capacity: int, max_episode_steps: int,
                 compute_reward, strategy: str = "future", k: float = 4, rng=None, normalizer=None,
                 dtype=np.float32) -> None:
        if strategy not in STRATEGIES:
            raise ValueError(f"HER strategy must be one of {', '.join(map(repr, STRATEGIES))}; "
                             f"got {strategy!r}")
        is_number = isinstance(k, (int, float, np.number)) and not isinstance(k, bool)
        if not (is_number and np.isfinite(k) and k >= 0):
            raise ValueError(f"HER k (replayed goals per real goal) must be a number ≥ 0 "
                             f"(the paper uses 4), got {k!r}")
        if int(max_episode_steps) < 1:
            raise ValueError(f"HER max_episode_steps must be ≥ 1, got {max_episode_steps}")
        if int(capacity) // int(max_episode_steps) < 1:
            raise ValueError(f"HER capacity {capacity} holds no episode of max_episode_steps = "
                             f"{max_episode_steps}; capacity is in transitions and must be at least "
                             f"max_episode_steps")
        if not callable(compute_reward):
            raise ValueError("HER compute_reward must be the environment's vectorised reward function, "
                             "env.unwrapped.compute_reward")
        check_normalizer(normalizer, obs_dim + goal_dim, "HER buffer")
        self.obs_dim, self.goal_dim, self.act_dim = int(obs_dim), int(goal_dim), int(act_dim)
        self.capacity, self.max_episode_steps = int(capacity), int(max_episode_steps)
        self.max_episodes = self.capacity // self.max_episode_steps
        self.compute_reward, self.strategy, self.k = compute_reward, strategy, k
        # p = 1 − 1/(1 + k): k replayed goals for every real one (baselines: future_p)
        self.relabel_p = 0.0 if strategy == "none" else 1.0 - 1.0 / (1.0 + k)
        self.rng = rng if rng is not None else np.random.default_rng()
        self.normalizer = normalizer
        self.dtype = dtype
        E, T = self.max_episodes, self.max_episode_steps
        self.obs = np.zeros((E, T + 1, obs_dim), dtype)
        self.achieved_goal = np.zeros((E, T + 1, goal_dim), dtype)
        self.desired_goal = np.zeros((E, T, goal_dim), dtype)
        self.action = np.zeros((E, T, act_dim), dtype)
        self.terminated = np.zeros((E, T), dtype)
        self.episode_len = np.zeros(E, np.int64)
        self.ptr = 0          # the slot the current (or next) episode is written into
        self.step = 0         # steps written into that slot so far; 0 between episodes
        self.slots_used = 0   # slots that have ever been written (the filled part, for state_dict)
        self._refresh_index()

    def __len__(self) -> int:
        """Transitions in complete episodes: what ``sample`` can draw from."""
        return int(self._end[-1])

    @property
    def nbytes(self) -> int:
        return sum(getattr(self, f).nbytes for f in self.FIELDS)

    def _refresh_index(self) -> None:
        """_end[e] = Σ_{e′ ≤ e} T_e′, (E,): slot e owns the flat transition numbers [_end[e] − T_e, _end[e]).
        Recomputed whenever an episode becomes sampleable or stops being so (O(E), once per episode)."""
        self._end = np.cumsum(self.episode_len)

    # ---- storing ---------------------------------------------------------------------------------

    def _check_goal_obs(self, obs, name: str) -> dict:
        if not isinstance(obs, Mapping):
            raise ValueError(f"HER add: {name} must be a goal-environment dict with 'observation', "
                             f"'achieved_goal', 'desired_goal'; got {type(obs).__name__}")
        out = {}
        for key, dim in (("observation", self.obs_dim), ("achieved_goal", self.goal_dim),
                         ("desired_goal", self.goal_dim)):
            if key not in obs:
                raise ValueError(f"HER add: {name} has no {key!r}; it has {sorted(obs)}")
            x = np.asarray(obs[key])
            if x.shape != (dim,):
                raise ValueError(f"HER add: {name}[{key!r}] has shape {x.shape}, expected ({dim},); "
                                 "add one step at a time")
            if not np.all(np.isfinite(x)):
                raise ValueError(f"HER add: {name}[{key!r}] contains NaN or inf: {x}")
            out[key] = x
        return out

    def add(self, obs, action, reward, next_obs, terminated, truncated=False) -> None:
        """Store one step of the current episode [5]; ``terminated or truncated`` closes the episode.

        The reward is only checked: ``sample`` recomputes it for whichever goal it pairs the step with."""
        obs, next_obs = self._check_goal_obs(obs, "obs"), self._check_goal_obs(next_obs, "next_obs")
        action = np.asarray(action)
        if action.shape != (self.act_dim,):
            raise ValueError(f"HER add: action has shape {action.shape}, expected ({self.act_dim},)")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"HER add: action contains NaN or inf: {action}")
        if not np.isfinite(reward):
            raise ValueError(f"HER add: reward is {reward}; the environment returned a non-finite reward")
        e, t = self.ptr, self.step
        if t >= self.max_episode_steps:
            raise ValueError(f"HER add: the episode is longer than max_episode_steps = "
                             f"{self.max_episode_steps}; pass the environment's time limit, and pass "
                             f"terminated or truncated at its last step")
        if t == 0:
            # EASY TO MISS: a new episode overwrites slot e, so the old episode there (the oldest, once
            # the ring is full) must stop being sampleable before its arrays change
            self.episode_len[e] = 0
            self._refresh_index()
            self.slots_used = max(self.slots_used, e + 1)
        self.obs[e, t] = obs["observation"]
        self.achieved_goal[e, t] = obs["achieved_goal"]
        self.desired_goal[e, t] = obs["desired_goal"]
        self.action[e, t] = action
        self.terminated[e, t] = float(bool(terminated))
        self.obs[e, t + 1] = next_obs["observation"]              # s_{t+1}: overwritten by the next
        self.achieved_goal[e, t + 1] = next_obs["achieved_goal"]  # step's obs, which is the same state
        self.step = t + 1
        if terminated or truncated:
            self._close_episode()

    def _close_episode(self) -> None:
        e, length = self.ptr, self.step
        self.episode_len[e] = length                      # [7] the episode is now in R
        self._refresh_index()
        if self.normalizer is not None:
            episode = np.full(length, e)                  # (T_ep,)
            t = np.arange(length)                         # (T_ep,)
            goal = self._goals(episode, t)                # (T_ep, g), relabelled once by S
            # update μ, σ with concat(o_t, g′_t) for t = 0 … T_ep − 1          (T_ep, o + g)
            self.normalizer.update(np.concatenate([self.obs[e, :length], goal], axis=1))
        self.ptr = (e + 1) % self.max_episodes            # ring over episodes: next slot, oldest when full
        self.step = 0

    # ---- sampling --------------------------------------------------------------------------------

    def _goals(self, episode: np.ndarray, t: np.ndarray) -> np.ndarray:
        """g′ for transitions (episode, t), both (N,) int -> (N, goal_dim): S's goal with probability p,
        else the original g. One vectorised draw per quantity, no loop over N."""
        original = self.desired_goal[episode, t]                 # (N, g)
        if self.relabel_p == 0.0:
            return original
        length = self.episode_len[episode]                       # T_ep per row, (N,)
        relabel = self.rng.random(t.shape) < self.relabel_p      # (N,) bool, True with probability p
        # [8] G = S(current episode): the time t′ whose achieved goal becomes g′
        if self.strategy == "future":
            goal_t = self.rng.integers(t + 1, length + 1)        # t′ ~ U[t + 1, T_ep]   (N,)
        elif self.strategy == "final":
            goal_t = length                                      # t′ = T_ep
        else:  # "episode"
            goal_t = self.rng.integers(1, length + 1)            # t′ ~ U[1, T_ep]
        replayed = self.achieved_goal[episode, goal_t]           # ag_{t′}, (N, g)
        return np.where(relabel[:, None], replayed, original)    # (N, 1) broadcast over g

    def sample(self, batch_size: int) -> Batch:
        """[10] N transitions uniform over all steps of complete episodes, relabelled, rewards recomputed."""
        total = len(self)
        if total == 0:
            raise ValueError("HER sample: no complete episode yet; only finished episodes are sampled, "
                             "so end an episode (terminated or truncated) before sampling")
        if batch_size > total:
            raise ValueError(f"HER sample: asked for {batch_size} transitions but complete episodes hold "
                             f"only {total}; start updates after at least batch_size steps")
        flat = self.rng.integers(0, total, size=batch_size)                # uniform over transitions (N,)
        # the slot e with _end[e − 1] ≤ flat < _end[e]; empty slots own no numbers and are never chosen
        episode = np.searchsorted(self._end, flat, side="right")          # (N,)
        t = flat - (self._end[episode] - self.episode_len[episode])        # 0 ≤ t < T_ep  (N,)
        goal = self._goals(episode, t)                                     # g′, (N, g)
        # [9] r′ = r(s_t, a_t, g′) = compute_reward(ag_{t+1}, g′): for every row, relabelled or not
        next_achieved = self.achieved_goal[episode, t + 1]                 # (N, g)
        reward = np.asarray(self.compute_reward(next_achieved, goal, None))
        if reward.shape != (batch_size,):
            raise ValueError(f"HER sample: compute_reward returned shape {reward.shape}, expected "
                             f"({batch_size},); pass the vectorised env.unwrapped.compute_reward")
        # s_t ‖ g′ and s_{t+1} ‖ g′                                        (N, o + g) each
        obs = np.concatenate([self.obs[episode, t], goal], axis=1)
        next_obs = np.concatenate([self.obs[episode, t + 1], goal], axis=1)
        if self.normalizer is not None:
            obs, next_obs = self.normalizer(obs), self.normalizer(next_obs)
        return Batch(obs, self.action[episode, t], reward.astype(self.dtype)[:, None], next_obs,
                     self.terminated[episode, t][:, None])

    def inputs(self, obs) -> np.ndarray:
        """Network input concat(observation, desired_goal) for one goal-env observation (a dict of 1-D
        arrays) or a batch (a dict of (N, ·) arrays) -> float32 (o + g,) or (N, o + g), normalised if
        there is a normalizer."""
        flat = flatten_obs(obs)
        if flat.ndim == 0 or flat.shape[-1] != self.obs_dim + self.goal_dim:
            raise ValueError(f"HER inputs: observation has shape {flat.shape} after flatten_obs, expected "
                             f"(..., {self.obs_dim + self.goal_dim}) = observation ({self.obs_dim}) + "
                             f"desired_goal ({self.goal_dim})")
        if self.normalizer is None:
            return np.asarray(flat, np.float32)
        return self.normalizer(flat)

    # ---- saving ----------------------------------------------------------------------------------

    def state_dict(self) -> dict:
        """The slots written so far (complete episodes and the one in progress), the ring pointer, the
        step within the current episode, and the normalizer. Arrays are views, written out at once."""
        n = self.slots_used
        state = {f: getattr(self, f)[:n] for f in self.FIELDS}
        state.update(ptr=np.array(self.ptr), step=np.array(self.step), slots_used=np.array(n))
        state.update(normalizer_state(self.normalizer))
        return state

    def load_state_dict(self, state: dict) -> None:
        missing = [k for k in (*self.FIELDS, "ptr", "step", "slots_used") if k not in state]
        if missing:
            raise ValueError(f"HER state is missing {missing}; was it saved from a plain ReplayBuffer?")
        n, T = int(state["slots_used"]), self.max_episode_steps
        expected = {"obs": (n, T + 1, self.obs_dim), "achieved_goal": (n, T + 1, self.goal_dim),
                    "desired_goal": (n, T, self.goal_dim), "action": (n, T, self.act_dim),
                    "terminated": (n, T), "episode_len": (n,)}
        wrong = {f: np.shape(state[f]) for f in self.FIELDS if np.shape(state[f]) != expected[f]}
        if n > self.max_episodes or wrong:
            raise ValueError(f"HER state does not fit this buffer: it holds {n} episode slots, this buffer "
                             f"{self.max_episodes}; shapes that differ (saved vs expected): "
                             f"{ {f: (s, expected[f]) for f, s in wrong.items()} }")
        ptr, step = int(state["ptr"]), int(state["step"])
        if not (0 <= ptr < self.max_episodes and 0 <= step <= T):
            raise ValueError(f"HER state: ptr = {ptr}, step = {step} out of range for {self.max_episodes} "
                             f"slots of {T} steps")
        load_normalizer_state(self.normalizer, state, "HER")
        for f in self.FIELDS:
            getattr(self, f)[:n] = state[f]
        self.episode_len[n:] = 0                               # slots the saved buffer never used
        self.ptr, self.step, self.slots_used = ptr, step, n
        self._refresh_index()
