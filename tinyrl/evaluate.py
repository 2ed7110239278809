"""Greedy evaluation: the environment's own, unmodified return, over seeded episodes."""

from __future__ import annotations

import numpy as np


def evaluate(policy, env, episodes: int, seed: int) -> np.ndarray:
    """Run ``episodes`` episodes with env.reset(seed=seed + i) and return their returns, shape (episodes,).

    ``policy`` maps one observation to an action in the environment's units.
    """
    returns = np.zeros(episodes)
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, total = False, 0.0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(policy(obs))
            total += float(reward)
            done = terminated or truncated
        returns[i] = total
    return returns


def summarize(returns) -> dict:
    returns = np.asarray(returns, float)
    return {"episodes": int(returns.size), "mean": float(returns.mean()), "std": float(returns.std()),
            "min": float(returns.min()), "max": float(returns.max())}
