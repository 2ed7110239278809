"""Greedy evaluation: the environment's own, unmodified return (and success, for goal tasks), over
seeded episodes.

    evaluate          run a policy (any obs -> action function) on seeded episodes
    probe             one state a policy visited and the action it took there
    agent_policy      the greedy policy of a live agent (what training evaluates)
    eval_policy_path  load a policy file (or run folder) and evaluate it (``tinyrl eval``)
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .envs import ActionScaler, EnvSpec, make_env
from .errors import DivergedError, TinyRLError
from .policy import load_policy

# Steps of an episode whose observation, and the policy's action there, an evaluation keeps as probes.
PROBE_STEPS = (0, 10, 100, 1000)
MAX_EPISODES = 1_000_000
"""The most episodes one evaluation runs: its two (episodes,) float64 arrays then take 16 MB (``--episodes
10**12`` asked for 16 TB), and a million episodes are far more than any comparison needs."""


class Evaluation(NamedTuple):
    """returns (episodes,); successes (episodes,) of 0/1 — ``info["is_success"]`` at each episode's last
    step — or None when the environment reports no success; probes: what the policy did where (below)."""

    returns: np.ndarray
    successes: np.ndarray | None
    probes: list | None = None


def probe(episode: int, step: int, obs, action) -> dict:
    """One state the policy visited and what it did there, as plain lists (float32 values, which JSON
    keeps exactly): {"episode", "step", "obs" (list, or a dict of lists for a goal observation), "action"}.
    An image (pixel observations) is flattened row-major: reshape it to the policy's frames to replay it.

    Why keep them: a walker episode is chaotic, so on another CPU (another BLAS kernel) a re-run's
    return can differ from the recorded one from the first steps on, and a return says little about
    which policy made it. The action a policy takes at a given observation is one forward pass, not
    1,600 steps of physics: across CPUs it moves by about 1e-5, while any two different committed
    policies differ by 0.27 or more somewhere on these states (tests/test_results.py)."""
    if isinstance(obs, dict):
        obs = {key: np.asarray(value, np.float32).ravel().tolist() for key, value in obs.items()}
    else:
        obs = np.asarray(obs, np.float32).ravel().tolist()
    return {"episode": episode, "step": step, "obs": obs,
            "action": np.asarray(action, np.float32).ravel().tolist()}


def evaluate(policy, env, episodes: int, seed: int, stop=None, probe_episodes: int = 0) -> Evaluation:
    """Run ``episodes`` episodes (1 to MAX_EPISODES) with env.reset(seed=seed + i) and record their
    returns (and successes).

    ``policy`` maps one observation (a goal environment's dict as it comes) to an action in the
    environment's units. A policy that outputs NaN/inf, or an episode whose return is not finite, is a
    DivergedError: a number computed from it would mean nothing.

    ``stop``, if given, is called with the returns so far (k,) after each episode; when it says True the
    evaluation ends there and holds those k episodes (``tinyrl sweep-eval --max-return`` uses it).

    ``probe_episodes``: in the first that many episodes, keep the observation and action at each step of
    PROBE_STEPS the episode reaches (``probe`` says why); ``probes`` is None when 0.
    """
    if not 1 <= episodes <= MAX_EPISODES or seed < 0:           # checked before the arrays are allocated
        raise TinyRLError(f"evaluation needs episodes in [1, {MAX_EPISODES}] and a seed ≥ 0, got {episodes} "
                          f"episodes, seed {seed}")
    returns, successes = np.zeros(episodes), np.zeros(episodes)
    has_success = False
    probes: list[dict] = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done, total, info, t = False, 0.0, {}, 0
        while not done:
            action = policy(obs)
            if not np.all(np.isfinite(action)):
                raise DivergedError(f"the policy's action is {action} (not finite) in evaluation episode {i}")
            if i < probe_episodes and t in PROBE_STEPS:
                probes.append(probe(i, t, obs, action))
            t += 1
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
    return Evaluation(returns, successes if has_success else None, probes if probe_episodes > 0 else None)


def summarize(evaluation: Evaluation) -> dict:
    returns = np.asarray(evaluation.returns, float)
    summary = {"episodes": int(returns.size), "mean": float(returns.mean()), "std": float(returns.std()),
               "min": float(returns.min()), "max": float(returns.max())}
    if evaluation.successes is not None:
        summary["success_rate"] = float(np.mean(evaluation.successes))
    return summary


def agent_policy(agent, env):
    """obs -> env action, greedy, straight from the live agent (what evaluation runs during training)."""
    scaler = ActionScaler(env.action_space.low, env.action_space.high)
    return lambda obs: scaler.to_env(agent.act_greedy(obs))


def policy_env(policy, env_id: str | None = None) -> EnvSpec:
    """The environment to run a policy file in: ``env_id`` when one is asked for (gymnasium's own, as
    registered, with the file's action repeat: how often the policy acts is the policy's, not the
    environment's), else the spec the file records (its make arguments and observation transform; training
    wrappers never), else, for files written before policies recorded it, the bare id it was trained on."""
    recorded = policy.meta.get("env_spec")
    spec = EnvSpec.from_dict(recorded).without_training_wrappers() if isinstance(recorded, dict) else None
    if env_id:
        asked = EnvSpec.of(env_id)
        return asked.replace(action_repeat=spec.action_repeat) if spec is not None else asked
    return spec if spec is not None else EnvSpec.of(policy.meta["env"])


def eval_policy_path(path, env_id: str | None, episodes: int, seed: int, stop=None,
                     probe_episodes: int = 0) -> tuple[Evaluation, str]:
    """Load a policy (run folder or .npz) and evaluate it: -> (Evaluation, env_id). ``stop``,
    ``probe_episodes``: as for ``evaluate``."""
    for name, value, low in (("--episodes", episodes, 1), ("--seed", seed, 0)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise TinyRLError(f"{name} {value!r}: it must be an integer ≥ {low}")
    policy = load_policy(path)
    spec = policy_env(policy, env_id)
    env_id = spec.id
    env = make_env(spec)
    try:
        policy.check_env(env, env_id)
        return evaluate(policy, env, episodes, seed, stop, probe_episodes), env_id
    finally:
        env.close()
