"""Replay that keeps the episodes the agent still gets wrong: each episode is held back until it ends,
then stored in full if its return is below a threshold, and stored with a small probability otherwise.

Why. Once a walker finishes most Hardcore courses, nearly every stored transition is flat walking it
already does well, and the few steps at a stump it still falls at are a small share of each minibatch.
Dropping most of the episodes that went well raises that share without weighting any sample:

    episode e, with training return R_e = Σ_t r_t (the rewards the buffer is given, after the training
    wrappers), is stored with probability

        p(e) = 1            if R_e < R̄          (``filter_return``)
        p(e) = p_keep       otherwise            (``filter_keep``)

so in the buffer a good episode counts p_keep times as often as in the stream of experience, and every
stored transition is still sampled uniformly (the minibatch is the inner buffer's).

R_e is the *training* return: with a fall floored at ``reward_min`` = −10 (the walker presets), a fallen
episode's R_e is its true return + 90. So R̄ separates falls from finishes only as far as their training
returns do: on Hardcore a finished course earns about 290–310, and a fall late in the course (a true
return above R̄ − 90) counts as good. Choose R̄ from the returns the run's own episodes.csv shows.

Where the idea comes from: Wei & Ying's TD3-FORK solves BipedalWalkerHardcore with it, beside its forward
model ("FORK: A Forward-Looking Actor for Model-Free Reinforcement Learning", 2021, arXiv:2010.01652;
the notebook honghaow/FORK, BipedalWalkerHardcore/TD3_FORK_BipedalWalkerHardcore_Colab.ipynb). There an
episode is stored when the walker fell or its true return was under 250; any other is stored with
probability 1/2 while a credit is positive, the credit gaining 1 per fall and losing 10 per good episode
stored; training rewards are −5 for a fall and 5 r otherwise.

Deviations from that recipe, on purpose:
  * stateless: a fixed p_keep, not the credit (so how many good episodes enter does not depend on how
    many falls came before);
  * the threshold is on the training return (above), not on a separate fall flag and the true return;
  * the gradient steps do not change: the agent still makes them every env step, on what is stored
    (FORK trains after each episode, and only its critic after an episode it did not store).

What changes with it. An episode's transitions enter the inner buffer when the episode ends, all at once
(or never; an episode longer than the buffer keeps its last ``capacity`` steps), so the inner buffer's
normaliser, if any, sees only kept episodes, and ``len`` grows at episode ends. With a fraction f of the
env steps kept, a full buffer spans about 1/f times more env steps than without the filter: older, more
off-policy data. An episode still in progress is part of ``state_dict``, so a resumed run keeps it.

Contract: a ``tinyrl.contracts.Buffer`` around a ``tinyrl.buffers.ReplayBuffer`` (vector observations:
HER's episode buffer and the pixel frame buffer have their own episode logic, and are refused; so is an
environment without a time limit, whose episode could be held back for ever).
"""

from __future__ import annotations

import json

import numpy as np

from .buffers import Batch, ReplayBuffer, check_transition, flatten_obs
from .errors import TinyRLError


class EpisodeFilter:
    """A replay buffer that stores each finished episode with probability p(e) (module docstring).

    inner    ReplayBuffer    where kept episodes go; sampling, ``inputs`` and ``normalizer`` are its own
    below    float           R̄: an episode whose training return is below it is always kept
    keep     float in [0, 1] p_keep: the probability of keeping any other episode
    rng      np.random.Generator for the keep-or-drop draws (not the inner buffer's sampling generator,
             so the draws and the minibatches do not take numbers from each other)
    """

    def __init__(self, inner: ReplayBuffer, below: float, keep: float, rng: np.random.Generator) -> None:
        if not isinstance(inner, ReplayBuffer):
            raise ValueError(f"an episode filter wraps a plain ReplayBuffer (vector observations), not a "
                             f"{type(inner).__name__}: HER and pixel buffers keep episodes their own way")
        if not 0.0 <= keep <= 1.0:
            raise ValueError(f"filter_keep = {keep} is a probability: choose it in [0, 1]")
        self.inner, self.below, self.keep, self.draws = inner, float(below), float(keep), rng
        self.obs_dim, self.act_dim = inner.obs_dim, inner.act_dim
        self._episode: list[tuple] = []          # (obs, action, reward, next_obs, terminated) so far
        self.kept = self.dropped = 0             # finished episodes stored, and left out

    # What the agent reads: the inner buffer's.
    @property
    def rng(self) -> np.random.Generator:
        return self.inner.rng

    @property
    def normalizer(self):
        return self.inner.normalizer

    def __len__(self) -> int:
        return len(self.inner)

    @property
    def nbytes(self) -> int:
        return self.inner.nbytes + sum(sum(np.asarray(x).nbytes for x in t) for t in self._episode)

    def inputs(self, obs) -> np.ndarray:
        return self.inner.inputs(obs)

    def sample(self, batch_size: int) -> Batch:
        """The inner buffer's uniform minibatch. Dropped episodes leave it fewer transitions than env
        steps, so it can hold fewer than a batch when updates start: a TinyRLError then says so."""
        if len(self.inner) < batch_size:
            raise TinyRLError(f"the episode filter has stored {len(self.inner)} transitions ({self.kept} episodes "
                              f"kept, {self.dropped} dropped), fewer than a batch of {batch_size}: start a new run "
                              f"with a higher --run-set filter_return (now {self.below:g}) or filter_keep (now "
                              f"{self.keep:g}), or a later --set start_steps (a resume cannot change them)")
        return self.inner.sample(batch_size)

    def add(self, obs, action, reward, next_obs, terminated, truncated=False) -> None:
        """Hold one transition back (checked now, as the inner buffer would check it); at the episode's
        end (terminated or truncated) store the whole episode, or drop it, by p(e)."""
        obs, action, next_obs = flatten_obs(obs), np.asarray(action), flatten_obs(next_obs)
        check_transition(obs, action, reward, next_obs, self.obs_dim, self.act_dim)
        self._episode.append((np.array(obs, np.float32), np.array(action, np.float32), float(reward),
                              np.array(next_obs, np.float32), bool(terminated)))
        if terminated or truncated:
            self._close_episode()

    def _close_episode(self) -> None:
        ret = sum(t[2] for t in self._episode)                 # R_e, in float64
        draw = self.draws.random()                             # one draw per episode, kept or not
        if ret < self.below or draw < self.keep:
            for t in self._episode:
                self.inner.add(*t)
            self.kept += 1
        else:
            self.dropped += 1
        self._episode = []

    def drop_episode(self) -> None:
        """Forget the episode held back (it will not go on: a resume that could not replay it)."""
        self._episode = []

    def state_dict(self) -> dict:
        state = self.inner.state_dict()
        n, ep = len(self._episode), self._episode
        state.update({
            "episode/obs": np.array([t[0] for t in ep], np.float32).reshape(n, self.obs_dim),
            "episode/action": np.array([t[1] for t in ep], np.float32).reshape(n, self.act_dim),
            "episode/reward": np.array([t[2] for t in ep], np.float64),
            "episode/next_obs": np.array([t[3] for t in ep], np.float32).reshape(n, self.obs_dim),
            "episode/terminated": np.array([t[4] for t in ep], bool),
            "filter/counts": np.array([self.kept, self.dropped]),
            "filter/rng": np.array(json.dumps(self.draws.bit_generator.state)),
        })
        return state

    def load_state_dict(self, state: dict) -> None:
        ours = {k: v for k, v in state.items() if k.startswith(("episode/", "filter/"))}
        if "filter/rng" not in ours:
            raise ValueError("this state was saved without an episode filter (no filter/ arrays): resume it "
                             "with the filter settings it was trained with")
        self.inner.load_state_dict({k: v for k, v in state.items() if k not in ours})
        self._episode = [(o, a, float(r), n, bool(d)) for o, a, r, n, d in
                         zip(ours["episode/obs"], ours["episode/action"], ours["episode/reward"],
                             ours["episode/next_obs"], ours["episode/terminated"])]
        self.kept, self.dropped = (int(x) for x in ours["filter/counts"])
        self.draws.bit_generator.state = json.loads(str(ours["filter/rng"]))
