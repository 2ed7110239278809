"""Tuned settings per (algorithm, environment), applied on top of the papers' defaults.

Each preset names only what it changes; the meaning and unit of every field is documented once, in
``tinyrl.agents.base.AgentConfig`` (agent) and ``tinyrl.train.RunConfig`` (run). ``tinyrl train
--no-preset`` trains with the paper's defaults instead. The values used are saved in each run's
config.json.
"""

# Settings for the walker follow RL Baselines3 Zoo's tuned TD3 (γ = 0.98, lr 1e-3, σ = 0.1, 10k random
# steps) with 256-256 networks. DDPG keeps the DDPG paper's learning rates (actor 1e-4, critic 1e-3):
# with the actor at 1e-3 it did not learn to walk in 266k steps (its Q ran at +7 to +28 while episodes
# returned −100 to −190: the actor exploited the critic's errors; logs in results/attempts/). Pendulum's are shorter.
PRESETS = {
    ("td3", "BipedalWalker-v3"): {
        "agent": dict(hidden=(256, 256), actor_lr=1e-3, critic_lr=1e-3, gamma=0.98, batch_size=256,
                      start_steps=10_000, noise_sigma=0.1),
        "run": dict(steps=1_000_000, eval_every=20_000, eval_episodes=10),
    },
    ("ddpg", "BipedalWalker-v3"): {
        "agent": dict(hidden=(256, 256), actor_lr=1e-4, critic_lr=1e-3, critic_weight_decay=0.0, gamma=0.98,
                      tau=0.005, batch_size=256, start_steps=10_000, noise="gaussian", noise_sigma=0.1,
                      critic_action_layer=0, init="pytorch"),
        "run": dict(steps=1_000_000, eval_every=20_000, eval_episodes=10),
    },
    ("td3", "Pendulum-v1"): {
        "agent": dict(hidden=(256, 256), actor_lr=1e-3, critic_lr=1e-3, gamma=0.98, batch_size=256,
                      start_steps=1_000, noise_sigma=0.1),
        "run": dict(steps=20_000, eval_every=2_000, eval_episodes=10),
    },
    ("ddpg", "Pendulum-v1"): {
        "agent": dict(hidden=(256, 256), actor_lr=1e-3, critic_lr=1e-3, critic_weight_decay=0.0, gamma=0.98,
                      tau=0.005, batch_size=256, start_steps=1_000, noise="gaussian", noise_sigma=0.1,
                      critic_action_layer=0, init="pytorch"),
        "run": dict(steps=20_000, eval_every=2_000, eval_episodes=10),
    },
}


def preset(algo: str, env_id: str) -> dict:
    """{"agent": {...}, "run": {...}} for this pair, or empty dicts when there is no preset."""
    p = PRESETS.get((algo, env_id), {})
    return {"agent": dict(p.get("agent", {})), "run": dict(p.get("run", {}))}
