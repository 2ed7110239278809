# %% [markdown]
# # Lesson 8 — TD3's three tricks, and the overestimation they fix
#
#     python lessons/08_td3_three_tricks.py            (about 90 seconds; --full: 256-256 networks, 60k steps)
#
# Fujimoto, van Hoof & Meger (2018), "Addressing Function Approximation Error in Actor-Critic
# Methods", arXiv:1802.09477, noticed that DDPG's critic *overestimates*: the actor climbs the critic
# towards actions where the critic happens to be too high, and the target y = r + γQ′(s′, μ′(s′))
# passes that error on to every state before it. TD3 makes three changes to DDPG:
#
# 1. **clipped double Q**: two critics, and the target uses the smaller: y = r + γ min(Q′₁, Q′₂);
# 2. **target policy smoothing**: ã = clip(μ′(s′) + clip(ε, −c, c), −1, 1), so a narrow peak of Q′
#    cannot be exploited;
# 3. **delayed policy updates**: the actor and the targets move once per d = 2 critic updates.
#
# In tinyrl the two agents are written alike on purpose, so the diff of their `update()` methods
# *is* the three tricks. Then we repeat the paper's first figure on Pendulum: each agent's value
# estimate against the true discounted return of its own greedy policy, from the same states.
#
# Exercise at the end: TD3's target, checked against the real agent's update.

# %%
import difflib
import inspect

import numpy as np

from lessonkit import FULL, SEED, Checks, figure, pyplot, try_exercise
from tinyrl.agents.ddpg import DDPG, DDPGConfig
from tinyrl.agents.td3 import TD3, TD3Config
from tinyrl.envs import ActionScaler, EnvRunner, make_env
from tinyrl.evaluate import evaluate
from tinyrl.losses import mse_loss
from tinyrl.train import agent_policy

checks = Checks("Lesson 8")

# %% [markdown]
# ## 1. The three tricks, as a diff
#
# `diff` of `DDPG.update` (tinyrl/agents/ddpg.py) against `TD3.update` (tinyrl/agents/td3.py), read
# from the two files. Lines starting with `+` are TD3's; with `-`, DDPG's.

# %%
ddpg_source = inspect.getsource(DDPG.update).splitlines()
td3_source = inspect.getsource(TD3.update).splitlines()
diff = list(difflib.unified_diff(ddpg_source, td3_source, "ddpg.py: DDPG.update", "td3.py: TD3.update",
                                 n=1, lineterm=""))
print("\n".join(diff))
added = "\n".join(line for line in diff if line.startswith("+"))
checks("the diff adds the min over two target critics (clipped double Q)", "np.minimum(q1_next, q2_next)" in added)
checks("the diff adds clipped noise on the target action (target policy smoothing)",
       "self.target_noise.sample" in added and "np.clip(self.actor_target.forward(b.next_obs) + smoothing" in added)
checks("the diff adds the delay: the actor and targets update only every policy_delay critic updates",
       "% cfg.policy_delay == 0" in added)

# %% [markdown]
# ## 2. Training both, measuring what they believe
#
# The same settings for both agents: 64-64 networks, batch 128, learning rates 1e-3, γ = 0.98,
# τ = 0.005, Gaussian exploration σ = 0.1, 1,000 random steps, the critic taking the action at its
# input; 30,000 steps each (`--full`: 256-256, batch 256, 60,000 steps). The only differences are
# TD3's three tricks.
#
# Every 2,000 steps, 20 states are drawn from the two replay buffers (10 from each) — the same
# states for both agents. From each state we read the agent's estimate Q(s, π(s)) (for TD3, its
# first critic, the one its actor climbs), and we measure the truth: we put the pendulum in that
# state and follow the agent's own greedy policy for 300 steps, summing γᵏ rₖ (γ³⁰⁰ ≈ 0.002).

# %%
GAMMA = 0.98
STEPS = 60_000 if FULL else 30_000
net = dict(hidden=(256, 256), batch_size=256) if FULL else dict(hidden=(64, 64), batch_size=128)
shared = dict(net, actor_lr=1e-3, critic_lr=1e-3, gamma=GAMMA, tau=0.005, start_steps=1000, noise="gaussian",
              noise_sigma=0.1, critic_action_layer=0, init="pytorch")
agents = {"DDPG": DDPG(3, 1, DDPGConfig(**shared, critic_weight_decay=0.0), seed=SEED),
          "TD3": TD3(3, 1, TD3Config(**shared), seed=SEED)}
runners = {name: EnvRunner(make_env("Pendulum-v1"), seed=SEED) for name in agents}
rollout_envs = [make_env("Pendulum-v1", max_episode_steps=300) for _ in range(20)]
scaler = ActionScaler(rollout_envs[0].action_space.low, rollout_envs[0].action_space.high)


def estimate_and_truth(agent, states):
    """Q(s, π(s)) for each state, and the discounted return of the agent's greedy policy from it."""
    actor = agent.nets["actor"]
    critic = agent.nets["critic"] if "critic" in agent.nets else agent.nets["critic1"]
    estimate = critic.forward(states, actor.forward(states))[:, 0]
    obs = np.zeros_like(states)
    for env, state, row in zip(rollout_envs, states, obs):
        env.reset(seed=0)
        env.unwrapped.state = np.array([np.arctan2(state[1], state[0]), state[2]])   # obs = (cos θ, sin θ, θ̇)
        row[:] = state
    truth, discount = np.zeros(len(states)), 1.0
    for _ in range(300):                                   # all 20 rollouts in lockstep, one batched actor call
        actions = scaler.to_env(actor.forward(obs.astype(np.float32)))
        for i, env in enumerate(rollout_envs):
            next_obs, reward, *_ = env.step(actions[i])
            obs[i] = next_obs
            truth[i] += discount * reward
        discount *= GAMMA
    return estimate, truth


log = {name: [] for name in agents}
for step in range(1, STEPS + 1):
    for name, agent in agents.items():
        agent.train_step(runners[name])
    if step % 2000 == 0:
        pick = np.random.default_rng(step)
        states = np.concatenate([a.buffer.obs[pick.integers(0, len(a.buffer), 10)] for a in agents.values()])
        line = f"step {step:6d}"
        for name, agent in agents.items():
            estimate, truth = estimate_and_truth(agent, states)
            log[name].append((step, estimate.mean(), truth.mean()))
            line += (f"   {name}: estimate {estimate.mean():7.1f}, true {truth.mean():7.1f}, "
                     f"bias {estimate.mean() - truth.mean():+6.1f}")
        print(line)

# %% [markdown]
# Both estimates start far above the truth: the critics start near 0 and every reward is negative, so
# early on they are too optimistic and fall as bootstrapping brings the costs in (lesson 7). What
# matters is where they settle. Over the last quarter of training:

# %%
def settled_bias(name):
    rows = log[name][-max(2, len(log[name]) // 4):]
    return float(np.mean([estimate - truth for _, estimate, truth in rows]))


bias = {name: settled_bias(name) for name in agents}
print(f"settled bias: DDPG {bias['DDPG']:+.1f}, TD3 {bias['TD3']:+.1f}")
checks("DDPG's critic settles above the true return: it overestimates", bias["DDPG"] > 0, f"{bias['DDPG']:+.1f}")
checks("TD3's critic settles below it: clipped double Q errs on the side of caution", bias["TD3"] < 0,
       f"{bias['TD3']:+.1f}")

eval_env = make_env("Pendulum-v1")
final = {name: evaluate(agent_policy(agent, eval_env), eval_env, episodes=10, seed=100).returns.mean()
         for name, agent in agents.items()}
print("greedy return over 10 episodes: " + ", ".join(f"{name} {value:.1f}" for name, value in final.items()))
checks("both agents learned to swing up and balance (greedy return above −250)", min(final.values()) > -250,
       ", ".join(f"{k} {v:.1f}" for k, v in final.items()))
td3 = agents["TD3"].counters
print(f"TD3 counters: {td3}")
checks("TD3 updated its actor once per two critic updates (the delay d = 2)",
       td3["critic_updates"] // 2 == td3["actor_updates"])

# %% [markdown]
# ## 3. The picture — the paper's Figure 1, on Pendulum

# %%
plt = pyplot()
fig, (ax, ax_bias) = plt.subplots(1, 2, figsize=(13, 4.2))
for name, colour in (("DDPG", "tab:red"), ("TD3", "tab:blue")):
    steps_axis = [s for s, *_ in log[name]]
    ax.plot(steps_axis, [e for _, e, _ in log[name]], "-o", ms=3, color=colour, label=f"{name}: estimate Q(s, π(s))")
    ax.plot(steps_axis, [t for *_, t in log[name]], "--", color=colour, label=f"{name}: true discounted return")
    ax_bias.plot(steps_axis, [e - t for _, e, t in log[name]], "-o", ms=3, color=colour, label=f"{name}")
ax.set_xlabel("environment steps")
ax.set_ylabel("value, mean over 20 buffer states")
ax.set_title("value estimates against the truth (Fujimoto et al. 2018, Fig. 1, on Pendulum-v1)", fontsize=9)
ax.legend(fontsize=8)
ax.grid(alpha=0.3)
ax_bias.axhline(0, color="k", lw=1)
ax_bias.axvspan(log["TD3"][-max(2, len(log["TD3"]) // 4)][0], STEPS, color="grey", alpha=0.15,
                label="where 'settled' is measured")
ax_bias.set_ylim(-30, 60)
ax_bias.set_xlabel("environment steps")
ax_bias.set_ylabel("estimate − truth (cut at +60: both start far above)")
ax_bias.set_title("the bias: DDPG settles above 0, TD3 below", fontsize=9)
ax_bias.legend(fontsize=8)
ax_bias.grid(alpha=0.3)
fig.tight_layout()
figure(fig, "08_overestimation.png")

# %% [markdown]
# ## Exercise: TD3's target
#
# Write y = r + γ (1 − d) min(q′₁, q′₂) from the two target critics' values at the smoothed target
# action. The checker builds a small float64 TD3 agent, computes your target on exactly the minibatch
# (and smoothing noise) its next `update()` will draw, and checks that your y gives the critic loss
# the real update reports.

# %%
def td3_target(reward, terminated, q1_next, q2_next, gamma):
    return reward + gamma * (1.0 - terminated) * np.minimum(q1_next, q2_next)


def ddpg_style_target(reward, terminated, q1_next, q2_next, gamma):    # one critic: no clipped double Q
    return reward + gamma * (1.0 - terminated) * q1_next


def check_td3_target(target_fn):
    agent = TD3(3, 1, TD3Config(hidden=(8, 8), batch_size=16, start_steps=0), seed=3, dtype=np.float64)
    data = np.random.default_rng(4)
    for i in range(64):
        agent.buffer.add(data.standard_normal(3), data.uniform(-1, 1, 1), data.normal(), data.standard_normal(3),
                         terminated=i % 5 == 0)
    saved = agent.rng.bit_generator.state                 # replay exactly what update() will draw
    b = agent.buffer.sample(16)
    smoothing = agent.target_noise.sample(batch=16)
    next_action = np.clip(agent.actor_target.forward(b.next_obs) + smoothing, -1.0, 1.0)
    y = target_fn(b.reward, b.terminated, agent.critic1_target.forward(b.next_obs, next_action),
                  agent.critic2_target.forward(b.next_obs, next_action), agent.cfg.gamma)
    mine = 0.5 * (mse_loss(agent.critic1.forward(b.obs, b.action), y)[0]
                  + mse_loss(agent.critic2.forward(b.obs, b.action), y)[0])
    agent.rng.bit_generator.state = saved
    reported = agent.update()["critic_loss"]
    if not np.isclose(mine, reported, rtol=1e-10, atol=0):
        return f"your target gives critic loss {mine:.8f}; TD3.update computed {reported:.8f}"
    return None


try_exercise(checks, "TD3's target", check_td3_target, td3_target, ddpg_style_target)

# %%
checks.verdict()
