"""What a trained goal-reaching agent learned, as three pictures and a JSON file (``tinyrl analyze RUN``).

1. ``final_distance.png``   the distance ‖achieved − desired goal‖ at the last step of each of N greedy
                            episodes, as a histogram, with the success threshold (0.05 m on Fetch).
2. ``q_slices.png``         Q(s, π(s)) and the policy's action along one spatial axis through a fixed
                            state: the gripper's x, y or z is moved across ±0.15 m and everything else
                            kept (velocities zero): a cut through the value and the policy along the
                            axis, where a good critic peaks at the goal and the action points towards it.
                            For twin critics, Q = min(Q1, Q2), the value the agent trusts.
3. ``q_vs_return.png``      the critic's estimate Q(s_t, π(s_t)) along one episode beside the true
                            discounted return of the greedy policy from s_t, G_t = Σ_k γᵏ r_{t+k}. G_t is
                            measured by saving the MuJoCo state at s_t, rolling the policy out for
                            ``horizon`` steps past the episode's time limit (the critic bootstraps through
                            truncation, so it estimates the untruncated return; γ^horizon is negligible),
                            and restoring the state to carry on. The gap Q − G is the critic's bias: the
                            overestimation TD3's clipped double-Q targets (Fujimoto et al. 2018, Fig. 1).
                            SAC's Q is the soft value, which includes its entropy bonus α·H per step.

The analysis reads the run folder's checkpoint (the critics are not in policy.npz).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .envs import ActionScaler, is_goal_env
from .errors import TinyRLError
from .policy import greedy_action

MUJOCO_FIELDS = ("qpos", "qvel", "act", "mocap_pos", "mocap_quat", "qacc_warmstart")


def q_value(agent, obs, action) -> np.ndarray:
    """Q(s, a) the agent would use: the critic (DDPG) or min(Q1, Q2) (TD3, SAC).  a in [−1, 1]: (N, A) -> (N,)"""
    x = agent.buffer.inputs(obs)
    x = x if x.ndim == 2 else x[None]
    action = np.atleast_2d(np.asarray(action, x.dtype))
    if "critic" in agent.nets:
        return agent.nets["critic"].forward(x, action)[:, 0]
    return np.minimum(agent.nets["critic1"].forward(x, action), agent.nets["critic2"].forward(x, action))[:, 0]


def save_state(env) -> dict:
    u = env.unwrapped
    state = {k: getattr(u.data, k).copy() for k in MUJOCO_FIELDS}
    state.update(time=u.data.time, goal=u.goal.copy())
    return state


def restore_state(env, state: dict) -> None:
    import mujoco

    u = env.unwrapped
    for k in MUJOCO_FIELDS:
        getattr(u.data, k)[...] = state[k]
    u.data.time, u.goal = state["time"], state["goal"].copy()
    mujoco.mj_forward(u.model, u.data)


def true_return(env, agent, gamma: float, horizon: int) -> float:
    """G = Σ_{k<horizon} γᵏ r_k of the greedy policy from the env's current state (no time limit)."""
    u = env.unwrapped
    obs = u._get_obs()
    total, discount = 0.0, 1.0
    for _ in range(horizon):
        obs, reward, _, _, _ = u.step(_env_action(agent, env, obs))
        total += discount * float(reward)
        discount *= gamma
    return total


def _env_action(agent, env, obs):
    """The greedy action in the environment's units."""
    return ActionScaler(env.action_space.low, env.action_space.high).to_env(agent.act_greedy(obs))


def analyze(run_dir, out=None, episodes: int = 100, seed: int = 100, horizon: int = 200) -> dict:
    """The three pictures and analysis.json of the module docstring, for a finished goal-task run."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .train import load_agent

    agent, env, run = load_agent(run_dir)
    if not is_goal_env(env) or not hasattr(env.unwrapped, "data"):
        raise TinyRLError(f"tinyrl analyze reads goal tasks simulated in MuJoCo (Fetch); {run.env.id} is not one")
    if run.env.action_repeat != 1:
        raise TinyRLError(f"tinyrl analyze steps the simulator once per action; this run repeats each action "
                          f"{run.env.action_repeat} times (action_repeat), which it does not follow")
    out = Path(out or Path(run_dir) / "analysis")
    out.mkdir(parents=True, exist_ok=True)
    threshold = float(getattr(env.unwrapped, "distance_threshold", 0.05))
    title = f"{run.algo} {run.env.id}"
    try:
        distances = _final_distances(plt, agent, env, episodes, seed, threshold, title, out)
        slices = _value_slices(plt, agent, env, seed, title, out)
        q_est, g_true = _q_against_return(plt, agent, env, seed, horizon, title, out)
    finally:
        env.close()
    gamma = agent.cfg.gamma
    summary = {"run": str(run_dir), "algo": run.algo, "env": run.env.id, "episodes": episodes, "seed": seed,
               "threshold_m": threshold, "success_rate": float(np.mean(distances < threshold)),
               "final_distance_m": {"mean": float(distances.mean()), "median": float(np.median(distances)),
                                    "max": float(distances.max()), "all": distances.round(5).tolist()},
               "q_vs_return": {"gamma": gamma, "horizon": horizon, "q": q_est, "return": g_true,
                               "mean_gap": float(np.mean(np.subtract(q_est, g_true)))},
               "slices": slices}
    (out / "analysis.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def _final_distances(plt, agent, env, episodes: int, seed: int, threshold: float, title: str, out: Path):
    """1. ‖achieved − desired goal‖ at the last step of greedy episodes reset with seed + i: -> (episodes,)"""
    distances = np.zeros(episodes)
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(_env_action(agent, env, obs))
            done = terminated or truncated
        distances[i] = np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    ax.hist(distances, bins=30, color="tab:blue", alpha=0.8)
    ax.axvline(threshold, color="tab:red", ls="--", label=f"success threshold {threshold} m")
    ax.set_xlabel("final distance to the goal (m)")
    ax.set_ylabel("episodes")
    ax.set_title(f"{title}: {np.mean(distances < threshold):.0%} of {episodes} within threshold")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "final_distance.png")
    plt.close(fig)
    return distances


def _value_slices(plt, agent, env, seed: int, title: str, out: Path) -> dict:
    """2. Q(s, π(s)) and the action along the gripper's x, y, z through the first evaluation state."""
    obs, _ = env.reset(seed=seed)
    offsets = np.linspace(-0.15, 0.15, 61)
    fig, axes = plt.subplots(2, 3, figsize=(10, 5.2), dpi=120, sharex=True)
    slices = {}
    for axis, name in enumerate("xyz"):
        batch = {k: np.repeat(np.asarray(v, np.float32)[None], offsets.size, axis=0) for k, v in obs.items()}
        batch["observation"][:, axis] += offsets            # the gripper's position is obs[0:3] in Fetch
        batch["achieved_goal"] = batch["achieved_goal"].copy()
        if not env.unwrapped.has_object:                   # Reach: the achieved goal is the gripper
            batch["achieved_goal"][:, axis] += offsets
        velocity = slice(-5, None)                         # grip_velp (3) and gripper_vel (2) are last
        batch["observation"][:, velocity] = 0.0
        x = agent.buffer.inputs(batch)
        actor = agent.nets["actor"]
        actor.eval()
        action = greedy_action(actor.forward(x), agent.policy_head, agent.act_dim)
        actor.train()
        q = q_value(agent, batch, action)
        slices[name] = {"offset_m": offsets.tolist(), "q": q.tolist(), "action": action[:, axis].tolist()}
        axes[0, axis].plot(offsets, q, color="tab:blue")
        axes[0, axis].set_title(f"gripper {name} moved")
        axes[1, axis].plot(offsets, action[:, axis], color="tab:green")
        axes[1, axis].set_xlabel(f"offset along {name} (m)")
    axes[0, 0].set_ylabel("Q(s, π(s))")
    axes[1, 0].set_ylabel("action along that axis")
    fig.suptitle(f"{title}: value and policy slices through one state (velocities 0)")
    fig.tight_layout()
    fig.savefig(out / "q_slices.png")
    plt.close(fig)
    return slices


def _q_against_return(plt, agent, env, seed: int, horizon: int, title: str, out: Path):
    """3. Q(s_t, π(s_t)) against the true discounted return from s_t, along one greedy episode."""
    gamma = agent.cfg.gamma
    obs, _ = env.reset(seed=seed)
    q_est, g_true = [], []
    done = False
    while not done:
        q_est.append(float(q_value(agent, obs, agent.act_greedy(obs)[None])[0]))
        snapshot = save_state(env)
        g_true.append(true_return(env, agent, gamma, horizon))
        restore_state(env, snapshot)
        obs, _, terminated, truncated, _ = env.step(_env_action(agent, env, obs))
        done = terminated or truncated
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    ax.plot(q_est, label="critic's estimate Q(s_t, π(s_t))")
    ax.plot(g_true, label=f"true discounted return (γ = {gamma}, {horizon}-step rollout)")
    ax.set_xlabel("step t of the episode")
    ax.set_ylabel("value")
    ax.set_title(f"{title}: mean Q − G = {np.mean(np.subtract(q_est, g_true)):+.2f}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "q_vs_return.png")
    plt.close(fig)
    return q_est, g_true
