"""Tuned settings per (algorithm, environment), applied on top of the papers' defaults.

Each preset names only what it changes; the meaning and unit of every field is documented once, in
``tinyrl.agents.base.AgentConfig`` (agent), ``tinyrl.train.RunConfig`` (run: its length and
intervals, and the replay buffer's size, HER and input normalisation) and ``tinyrl.envs.EnvSpec``
(env: the environment's wrappers, such as the training-only reward floor). ``tinyrl train
--no-preset`` trains with the paper's defaults instead. The values used are saved in each run's
config.json.
"""

# Settings for the walker follow RL Baselines3 Zoo's tuned TD3 (γ = 0.98, lr 1e-3, σ = 0.1, 10k random
# steps) with 256-256 networks, and TD3 trains with the walker's fall penalty floored: rewards below −10
# count as −10 in training (reward_min; logged returns and evaluations keep the true −100). With the
# full −100, two of five seeds learned to stand still and none reached 300 by 300k steps (final policy
# or best snapshot, on 100 fresh episodes); floored, all five did
# (results/sweep-td3-BipedalWalker-v3-reward-min-10; runs made before this change record reward_min:
# null in their config.json). DDPG keeps the DDPG paper's learning rates (actor 1e-4, critic 1e-3):
# with the actor at 1e-3 it did not learn to walk in 266k steps (its Q ran at +7 to +28 while episodes
# returned −100 to −190: the actor exploited the critic's errors; logs in results/attempts/).
# Pendulum's are shorter.
PRESETS: dict[tuple[str, str], dict[str, dict]] = {
    ("td3", "BipedalWalker-v3"): {
        "agent": dict(hidden=(256, 256), actor_lr=1e-3, critic_lr=1e-3, gamma=0.98, batch_size=256,
                      start_steps=10_000, noise_sigma=0.1),
        "run": dict(steps=1_000_000, eval_every=20_000, eval_episodes=10),
        "env": dict(reward_min=-10.0),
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
    # Hardcore (stumps, pits, stairs; 2,000 steps): the flat walker's TD3 preset, fall penalty floored at
    # −10 in training as there, with γ = 0.99 as RL Baselines3 Zoo uses for Hardcore (obstacles need a
    # longer horizon than flat ground's 50 steps), a 1M buffer and 2M steps. First attempt; the results
    # section of the README says how far it got.
    ("td3", "BipedalWalkerHardcore-v3"): {
        "agent": dict(hidden=(256, 256), actor_lr=1e-3, critic_lr=1e-3, gamma=0.99, batch_size=256,
                      start_steps=10_000, noise_sigma=0.1),
        "run": dict(steps=2_000_000, eval_every=20_000, eval_episodes=10, buffer_size=1_000_000),
        "env": dict(reward_min=-10.0),
    },
    # SAC on Hardcore: the flat walker's SAC preset (below) with the two changes TD3's Hardcore preset makes
    # against the two problems lesson 11 measures — rewards floored at −10 in training (a fall costs −100)
    # and γ = 0.99 (stairs take ~100 steps) — plus RL Baselines3 Zoo's Hardcore SAC's τ = 0.01 and 1M buffer
    # (DLR-RM/rl-baselines3-zoo, hyperparams/sac.yml; its SAC scored 4.4 ± 103.9 after 10M steps, with a
    # fixed α = 0.005 and no floor). α stays learned, as on flat ground (322.7 there). Seeds 0 and 1 passed 150 on
    # 100 fresh episodes at 520k and 320k steps (results/sac-BipedalWalkerHardcore-v3, README).
    ("sac", "BipedalWalkerHardcore-v3"): {
        "agent": dict(hidden=(256, 256), actor_lr=7.3e-4, critic_lr=7.3e-4, alpha_lr=7.3e-4, gamma=0.99,
                      tau=0.01, batch_size=256, start_steps=10_000),
        "run": dict(steps=2_000_000, eval_every=20_000, eval_episodes=10, buffer_size=1_000_000),
        "env": dict(reward_min=-10.0),
    },
    # SAC follows RL Baselines3 Zoo's tuned SAC for the walker (lr 7.3e-4, γ = 0.98, τ = 0.02, a 300k
    # buffer, 10k random steps; one gradient step per env step) with the same 256-256 networks as TD3.
    ("sac", "BipedalWalker-v3"): {
        "agent": dict(hidden=(256, 256), actor_lr=7.3e-4, critic_lr=7.3e-4, alpha_lr=7.3e-4, gamma=0.98,
                      tau=0.02, batch_size=256, start_steps=10_000),
        "run": dict(steps=500_000, eval_every=20_000, eval_episodes=10, buffer_size=300_000),
    },
    ("sac", "Pendulum-v1"): {
        "agent": dict(hidden=(256, 256), actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, gamma=0.98,
                      batch_size=256, start_steps=1_000),
        "run": dict(steps=20_000, eval_every=2_000, eval_episodes=10),
    },
}

# Goal tasks (HER on by default, inputs normalised): γ = 0.95 and lr 1e-3 as RL Baselines3 Zoo's HER
# settings for Fetch; 1,000 random steps (20 episodes); one gradient step per env step. Deterministic
# agents explore with σ = 0.2, the HER paper's action noise. Evaluation: 20 greedy episodes every 1,000 steps.
_REACH = dict(hidden=(256, 256), actor_lr=1e-3, critic_lr=1e-3, gamma=0.95, batch_size=256, start_steps=1_000)
_REACH_RUN = dict(steps=5_000, eval_every=1_000, eval_episodes=20, log_every=500)
PRESETS.update({
    ("ddpg", "FetchReach-v4"): {"agent": dict(_REACH, noise="gaussian", noise_sigma=0.2, critic_action_layer=0,
                                              init="pytorch", critic_weight_decay=0.0, tau=0.005),
                                "run": dict(_REACH_RUN)},
    ("td3", "FetchReach-v4"): {"agent": dict(_REACH, noise_sigma=0.2), "run": dict(_REACH_RUN)},
    ("sac", "FetchReach-v4"): {"agent": dict(_REACH, alpha_lr=1e-3), "run": dict(_REACH_RUN)},
})
# Push needs the arm to find the block first: three hidden layers (as HER's code), τ = 0.05 (as RL Zoo's
# TQC+HER for Push), 500k steps. Evaluation: 20 episodes every 10,000 steps.
_PUSH = dict(hidden=(256, 256, 256), actor_lr=1e-3, critic_lr=1e-3, gamma=0.95, tau=0.05, batch_size=256,
             start_steps=1_000)
_PUSH_RUN = dict(steps=500_000, eval_every=10_000, eval_episodes=20, log_every=2_000, checkpoint_every=20_000)
# DDPG on Push follows the HER code (openai/baselines ``her``, its Fetch defaults) and simulates eight of
# its workers in one process: eight workers collect 2 episodes each (800 env steps), then make 40
# gradient steps, each on the sum of their 8 minibatch gradients of 256 (Adam scales a sum and a mean
# alike), i.e. one minibatch of 2,048 here; its targets move once per cycle by Polyak
# 0.95, i.e. τ = 1 − 0.95^(1/40) per gradient step here. γ = 1 − 1/50, y clipped into [−1/(1 − γ), 0],
# 30 % random actions, σ = 0.2, the action penalty λ = 1. SAC with batch 256 and one gradient step per
# env step (TD3's and SAC's presets here) did not learn Push in 110k steps (results/attempts/); this
# reached 0.92 at 500k (results/ddpg-FetchPush-v4).
_PUSH_HER8 = dict(_PUSH, gamma=0.98, tau=0.00128, batch_size=2048, update_every=800, gradient_steps=40,
                  target_min=-50.0, target_max=0.0, random_eps=0.3, action_l2=1.0)
PRESETS.update({
    ("ddpg", "FetchPush-v4"): {"agent": dict(_PUSH_HER8, noise="gaussian", noise_sigma=0.2, critic_action_layer=0,
                                             init="pytorch", critic_weight_decay=0.0), "run": dict(_PUSH_RUN)},
    # TD3: the same HER settings with four workers simulated (400 env steps, then 40 gradient steps on a
    # minibatch of 1,024; its targets move every second gradient step, so τ = 1 − 0.95^(1/20)): 0.86 at
    # 500k, short of 0.9: this preset does not reach it (results/attempts/td3-FetchPush-v4-s0-4-workers).
    ("td3", "FetchPush-v4"): {"agent": dict(_PUSH_HER8, noise_sigma=0.2, batch_size=1024, update_every=400,
                                            tau=0.00256), "run": dict(_PUSH_RUN)},
    # SAC: the same eight simulated workers (HER's clipped target, random actions and action penalty are
    # DDPG's and TD3's; SAC explores by its own entropy). With batch 256 and one gradient step per env step
    # it learned nothing in 110k steps: α fell from 1 to 4e-4 within 20k steps, the entropy reached
    # H̄ = −4 and stayed there (results/attempts/sac-FetchPush-v4-s0-scratch). With 20× fewer α steps
    # here and α's lr 1e-3, α fell over 200k steps (1 → 0.007), the policy explored nearly uniformly until
    # then, and pushed: 0.90 on 100 fresh episodes at 280k, 0.94 at 314k
    # (results/attempts/sac-FetchPush-v4-s0-alpha-lr-1e-3). With
    # α's lr 3e-3, α falls three times as fast and Push comes 50k steps sooner for seed 0 (0.90 at 230k,
    # 0.93 at 250k: results/attempts/sac-FetchPush-v4-s0-alpha-lr-3e-3), but seeds 1, 2, 3 reach only
    # 0.77, 0.82, 0.73 at 250k; α started at 0.05 instead cut the uniform exploration short and never
    # pushed (0.07: results/attempts/sac-FetchPush-v4-s1-alpha-0.05). This preset: twice the gradient
    # steps (80 per 800 env steps, τ per gradient step unchanged) with α's lr halved to 1.5e-3, so that
    # α's steps per env step add up as with lr 3e-3. More learning per sample brings Push inside 200k:
    # seeds 1, 2, 0 first ≥ 0.9 on 100 fresh episodes at 190k, 180k, 190k; 0.96, 0.97, 0.94 at 250k
    # (results/sac-FetchPush-v4, results/attempts/sac-FetchPush-v4-utd2-s2, -s0).
    ("sac", "FetchPush-v4"): {"agent": dict(_PUSH, gamma=0.98, tau=0.00128, batch_size=2048, update_every=800,
                                            gradient_steps=80, alpha_lr=1.5e-3),
                              "run": dict(_PUSH_RUN, steps=250_000)},
})


# From pixels (``--env-set pixels=true``): these go over the state preset of the same pair. Pendulum-v1:
# 32×32 grayscale frames, three stacked, an encoder of three 3×3 convolutions of 16 channels (the first
# with stride 2: 32 → 15 → 13 → 11, 1,936 features, then 50), minibatches of 128, a gradient step every
# second env step (DrQ-v2 updates every second step too: Yarats et al. 2021, arXiv:2107.09645), shifts of
# up to 2 pixels (DrQ's 4 of 84, scaled), 100k env steps. Chosen for time: one update took 73 ms here
# against 211 ms at 48×48 and about 1.4 s for DrQ-v2's own encoder on 84×84 at batch 256 (two other
# trainings on the cores); results/td3-Pendulum-v1-pixels holds the run and what it scored.
PIXEL_PRESETS: dict[tuple[str, str], dict[str, dict]] = {
    ("td3", "Pendulum-v1"): {
        "agent": dict(batch_size=128, update_every=2, encoder_channels=16, encoder_layers=3, random_shift=2),
        "run": dict(steps=100_000, eval_every=5_000, eval_episodes=10, buffer_size=100_000),
        "env": dict(frame_size=32),
    },
    # BipedalWalker-v3 from pixels: the flat walker's TD3 preset (γ 0.98, the −10 floor, 10k random steps)
    # with the Pendulum encoder and update above, on 32×32 frames of the part of the 600×400 render where
    # the walker is: rows 40–85 %, columns 0–40 % (the camera keeps the hull a fifth of the way across;
    # squeezed whole, the walker would be a few pixels), and each action applied twice (DrQ-v2's action
    # repeat, arXiv:2107.09645): the stacked frames then span 4 env steps, which doubles the motion they
    # show (results/frame_motion.py), and a core-hour covered 1.3× the env steps (81 env steps/s against 61).
    # Without the repeat the same preset learned to stand, never to walk
    # (results/attempts/td3-BipedalWalker-v3-pixels-no-repeat); with it, it walks
    # (results/td3-BipedalWalker-v3-pixels). Steps count agent steps (2 env steps each).
    # Five greedy episodes every 25k, as an episode from pixels costs a render and an encoder pass per step.
    ("td3", "BipedalWalker-v3"): {
        "agent": dict(batch_size=128, update_every=2, encoder_channels=16, encoder_layers=3, random_shift=2),
        "run": dict(steps=500_000, eval_every=25_000, eval_episodes=5, buffer_size=500_000),
        "env": dict(frame_size=32, crop=(0.4, 0.85, 0.0, 0.4), action_repeat=2),
    },
}


def preset(algo: str, env_id: str, pixels: bool = False) -> dict:
    """{"agent": {...}, "run": {...}, "env": {...}} for this pair (the "env" part: fields of the environment
    spec, such as the training-only reward floor), or empty dicts when there is no preset. ``pixels``: the
    pair's pixel preset (``PIXEL_PRESETS``) over its state preset, when it has one."""
    p = PRESETS.get((algo, env_id), {})
    q = PIXEL_PRESETS.get((algo, env_id), {}) if pixels else {}
    return {part: {**p.get(part, {}), **q.get(part, {})} for part in ("agent", "run", "env")}
