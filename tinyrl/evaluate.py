"""Greedy evaluation: the environment's own, unmodified return (and success, for goal tasks), over
seeded episodes."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .errors import DivergedError, TinyRLError

MAX_EPISODES = 1_000_000
"""The most episodes one evaluation runs: its two (episodes,) float64 arrays then take 16 MB (``--episodes
10**12`` asked for 16 TB), and a million episodes are far more than any comparison needs."""


class Evaluation(NamedTuple):
    """returns (episodes,); successes (episodes,) of 0/1 — ``info["is_success"]`` at each episode's last
    step — or None when the environment reports no success."""

    returns: np.ndarray
    successes: np.ndarray | None


def evaluate(policy, env, episodes: int, seed: int, stop=None) -> Evaluation:
    """Run ``episodes`` episodes (1 to MAX_EPISODES) with env.reset(seed=seed + i) and record their
    returns (and successes).

    ``policy`` maps one observation (a goal environment's dict as it comes) to an action in the
    environment's units. A policy that outputs NaN/inf, or an episode whose return is not finite, is a
    DivergedError: a number computed from it would mean nothing.

    ``stop``, if given, is called with the returns so far (k,) after each episode; when it says True the
    evaluation ends there and holds those k episodes (``tinyrl sweep-eval --max-return`` uses it).
    """
    if not 1 <= episodes <= MAX_EPISODES or seed < 0:           # checked before the arrays are allocated
        raise TinyRLError(f"evaluation needs episodes in [1, {MAX_EPISODES}] and a seed ≥ 0, got {episodes} "
                          f"episodes, seed {seed}")
    returns, successes = np.zeros(episodes), np.zeros(episodes)
    has_success = False
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, total, info = False, 0.0, {}
        while not done:
            action = policy(obs)
            if not np.all(np.isfinite(action)):
                raise DivergedError(f"the policy's action is {action} (not finite) in evaluation episode {i}")
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            done = terminated or truncated
        if not np.isfinite(total):
            raise DivergedError(f"evaluation episode {i} returned {total}")
        returns[i] = total
        if "is_success" in info:       # goal tasks: did the last state reach the goal?
            has_success = True
            successes[i] = float(info["is_success"])
        if stop is not None and stop(returns[:i + 1]):
            returns, successes = returns[:i + 1], successes[:i + 1]
            break
    return Evaluation(returns, successes if has_success else None)


def summarize(evaluation: Evaluation) -> dict:
    returns = np.asarray(evaluation.returns, float)
    summary = {"episodes": int(returns.size), "mean": float(returns.mean()), "std": float(returns.std()),
               "min": float(returns.min()), "max": float(returns.max())}
    if evaluation.successes is not None:
        summary["success_rate"] = float(np.mean(evaluation.successes))
    return summary
