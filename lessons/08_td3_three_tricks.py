# %% [markdown]
# # Lesson 8 — TD3's three tricks, and the overestimation they fix
#
#     python lessons/08_td3_three_tricks.py            (about 90 seconds, one seed; --full: 256-256 networks,
#                                                      60k steps, seeds 0, 1, 2)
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
# Then a TD3 with a silent bug, for you to diagnose from its curves ("what went wrong?"), and an
# exercise: TD3's target, checked against the real agent's update. `--answers` prints the answers to
# the questions; `--solutions` runs the exercise's reference solution.

# %%
import difflib
import inspect

import numpy as np

from lessonkit import FULL, SEED, SEEDS, SEEDS_NOTE, Checks, exercise, figure, pyplot, reference, reveal, try_exercise
from tinyrl.agents import td3 as td3_module
from tinyrl.agents.ddpg import DDPG, DDPGConfig
from tinyrl.agents.td3 import TD3, TD3Config
from tinyrl.envs import ActionScaler, EnvRunner, make_env
from tinyrl.evaluate import evaluate
from tinyrl.losses import mse_loss
from tinyrl.nn import soft_update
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
       "self.target_noise.sample" in added and "np.clip(self.actor_target.forward(next_obs) + smoothing" in added)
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
#
# One training run is one draw: another seed (or another CPU) can tell a different story for a while
# (in quick mode's seed 0, TD3's bias is above DDPG's until 16,000 steps). So `--full` trains the pair from
# three seeds (`SEEDS`: 0, 1, 2) and each claim below is stated over them; quick mode trains one seed,
# and its checks say so.

# %%
GAMMA = 0.98
STEPS = 60_000 if FULL else 30_000
net = dict(hidden=(256, 256), batch_size=256) if FULL else dict(hidden=(64, 64), batch_size=128)
shared = dict(net, actor_lr=1e-3, critic_lr=1e-3, gamma=GAMMA, tau=0.005, start_steps=1000, noise="gaussian",
              noise_sigma=0.1, critic_action_layer=0, init="pytorch")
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


def train_both(seed):
    """DDPG and TD3 trained side by side from one seed, measured every 2,000 steps on the same states
    -> (the two agents, {name: [(step, mean estimate, mean truth), ...]})."""
    agents = {"DDPG": DDPG(3, 1, DDPGConfig(**shared, critic_weight_decay=0.0), seed=seed),
              "TD3": TD3(3, 1, TD3Config(**shared), seed=seed)}
    runners = {name: EnvRunner(make_env("Pendulum-v1"), seed=seed) for name in agents}
    log = {name: [] for name in agents}
    for step in range(1, STEPS + 1):
        for name, agent in agents.items():
            agent.train_step(runners[name])
        if step % 2000 == 0:
            pick = np.random.default_rng(step)
            states = np.concatenate([a.buffer.obs[pick.integers(0, len(a.buffer), 10)] for a in agents.values()])
            line = f"seed {seed}, step {step:6d}"
            for name, agent in agents.items():
                estimate, truth = estimate_and_truth(agent, states)
                log[name].append((step, estimate.mean(), truth.mean()))
                line += (f"   {name}: estimate {estimate.mean():7.1f}, true {truth.mean():7.1f}, "
                         f"bias {estimate.mean() - truth.mean():+6.1f}")
            print(line)
    return agents, log


eval_env = make_env("Pendulum-v1")
logs, final, td3_counters = {}, {}, {}           # per seed: the log, the greedy returns, TD3's counters
for seed in SEEDS:                               # (SEED,) in quick mode; SEED, SEED + 1, SEED + 2 with --full
    agents, logs[seed] = train_both(seed)
    final[seed] = {name: evaluate(agent_policy(agent, eval_env), eval_env, episodes=10, seed=100).returns.mean()
                   for name, agent in agents.items()}
    td3_counters[seed] = agents["TD3"].counters
log = logs[SEED]                                 # the first seed's run, for the "what went wrong?" comparison

# %% [markdown]
# Both estimates start far above the truth: the critics start near 0 and every reward is negative, so
# early on they are too optimistic and fall as bootstrapping brings the costs in (lesson 7). What
# matters is where they settle: the mean bias over the last quarter of training. Early on the order
# can go either way (seed 0's TD3 sits above DDPG until 16,000 steps), so the claims are about the
# settled bias: DDPG's above TD3's in every seed, and the signs (DDPG over the truth, TD3 under it) on
# the mean over the seeds.

# %%
def settled_bias(rows):
    """The mean of estimate − truth over the last quarter of a run's evaluations (at least two)."""
    rows = rows[-max(2, len(rows) // 4):]
    return float(np.mean([estimate - truth for _, estimate, truth in rows]))


bias = {seed: {name: settled_bias(logs[seed][name]) for name in ("DDPG", "TD3")} for seed in SEEDS}
for seed in SEEDS:
    print(f"seed {seed}: settled bias: DDPG {bias[seed]['DDPG']:+.1f}, TD3 {bias[seed]['TD3']:+.1f}")
mean_bias = {name: float(np.mean([bias[seed][name] for seed in SEEDS])) for name in ("DDPG", "TD3")}
print(f"mean over {len(SEEDS)} seed(s): DDPG {mean_bias['DDPG']:+.1f}, TD3 {mean_bias['TD3']:+.1f}")
checks(f"in every seed DDPG's critic settles above TD3's ({SEEDS_NOTE})",
       all(bias[seed]["DDPG"] > bias[seed]["TD3"] for seed in SEEDS),
       "; ".join(f"seed {seed}: DDPG {bias[seed]['DDPG']:+.1f}, TD3 {bias[seed]['TD3']:+.1f}" for seed in SEEDS))
checks(f"on the mean over the seeds, DDPG's critic settles above the true return: it overestimates ({SEEDS_NOTE})",
       mean_bias["DDPG"] > 0, f"{mean_bias['DDPG']:+.1f}")
checks("on the mean over the seeds, TD3's critic settles below it: clipped double Q errs on the side of caution "
       f"({SEEDS_NOTE})", mean_bias["TD3"] < 0, f"{mean_bias['TD3']:+.1f}")

# %% [markdown]
# **Question (is underestimation harmless).** TD3's estimate settles *below* the truth. Is an
# underestimate as harmful as an overestimate? Think about what the actor does with the critic.

# %%
reveal(8, "is underestimation harmless")

returns = "; ".join(f"seed {seed}: " + ", ".join(f"{name} {value:.1f}" for name, value in final[seed].items())
                    for seed in SEEDS)
print(f"greedy return over 10 episodes: {returns}")
checks(f"both agents learned to swing up and balance in every seed (greedy return above −250; {SEEDS_NOTE})",
       all(min(final[seed].values()) > -250 for seed in SEEDS), returns)
for seed in SEEDS:
    print(f"seed {seed}: TD3 counters: {td3_counters[seed]}")
checks("TD3 updated its actor once per two critic updates (the delay d = 2)",
       all(c["critic_updates"] // 2 == c["actor_updates"] for c in td3_counters.values()))

# %% [markdown]
# ## 3. The picture — the paper's Figure 1, on Pendulum
#
# With `--full`, each line is the mean over the three seeds and the shaded band spans their minimum to
# maximum at each evaluation; quick mode draws its one seed.

# %%
plt = pyplot()
fig, (ax, ax_bias) = plt.subplots(1, 2, figsize=(13, 4.2))
steps_axis = [step for step, *_ in log["DDPG"]]
for name, colour in (("DDPG", "tab:red"), ("TD3", "tab:blue")):
    estimates = np.array([[e for _, e, _ in logs[seed][name]] for seed in SEEDS])      # (seeds, evaluations)
    truths = np.array([[t for *_, t in logs[seed][name]] for seed in SEEDS])
    for values, style, what, axis in ((estimates, "-o", f"{name}: estimate Q(s, π(s))", ax),
                                      (truths, "--", f"{name}: true discounted return", ax),
                                      (estimates - truths, "-o", name, ax_bias)):
        axis.plot(steps_axis, values.mean(axis=0), style, ms=3, color=colour, label=what)
        if len(SEEDS) > 1:                                                            # the spread over seeds
            axis.fill_between(steps_axis, values.min(axis=0), values.max(axis=0), color=colour, alpha=0.12)
over = (f"mean of seeds {', '.join(map(str, SEEDS))}, band: min–max" if len(SEEDS) > 1
        else f"seed {SEED}; --full: the mean and min–max of three seeds")
ax.set_xlabel("environment steps")
ax.set_ylabel("value, mean over 20 buffer states")
ax.set_title(f"value estimates against the truth (Fujimoto et al. 2018, Fig. 1, on Pendulum-v1)\n{over}",
             fontsize=9)
ax.legend(fontsize=8)
ax.grid(alpha=0.3)
ax_bias.axhline(0, color="k", lw=1)
ax_bias.axvspan(log["TD3"][-max(2, len(log["TD3"]) // 4)][0], STEPS, color="grey", alpha=0.15,
                label="where 'settled' is measured")
ax_bias.set_ylim(-30, 60)
ax_bias.set_xlabel("environment steps")
ax_bias.set_ylabel("estimate − truth (cut at +60: both start far above)")
ax_bias.set_title(f"the bias: DDPG settles above 0, TD3 below\n{over}", fontsize=9)
ax_bias.legend(fontsize=8)
ax_bias.grid(alpha=0.3)
fig.tight_layout()
figure(fig, "08_overestimation.png")

# %% [markdown]
# ## 4. What went wrong?
#
# A TD3 with a silent bug, trained with the same settings and seed(s) for 6,000 steps and measured as
# above, from states of its own replay buffer (the figure shows the first seed). It raises no error;
# its critic loss is the smallest of any run in this lesson. Diagnose it from the numbers and the
# figure, then read `MysteryTD3`.

# %%
class MysteryTD3(TD3):
    """TD3 whose update sees a different soft_update (the few lines below are where to look)."""

    def update(self):
        td3_module.soft_update = lambda target, source, tau: soft_update(source, target, tau)
        try:
            return super().update()
        finally:
            td3_module.soft_update = soft_update          # tinyrl's own, back in place


MYSTERY_STEPS = 6_000


def train_mystery(seed):
    """MysteryTD3 from one seed -> [(step, mean estimate, mean truth, greedy return, critic loss)]."""
    mystery = MysteryTD3(3, 1, TD3Config(**shared), seed=seed)
    mystery_runner = EnvRunner(make_env("Pendulum-v1"), seed=seed)
    rows = []
    for step in range(1, MYSTERY_STEPS + 1):
        metrics = mystery.train_step(mystery_runner)
        if step % 2000 == 0:
            pick = np.random.default_rng(step)
            estimate, truth = estimate_and_truth(mystery, mystery.buffer.obs[pick.integers(0, len(mystery.buffer), 20)])
            greedy = evaluate(agent_policy(mystery, eval_env), eval_env, episodes=10, seed=100).returns.mean()
            rows.append((step, estimate.mean(), truth.mean(), greedy, metrics["critic_loss"]))
            print(f"mystery, seed {seed}, step {step:5d}   estimate {estimate.mean():7.1f}, true {truth.mean():7.1f}   "
                  f"greedy return {greedy:8.1f}   critic loss {metrics['critic_loss']:.3f}")
    return rows


mystery_logs = {seed: train_mystery(seed) for seed in SEEDS}
mystery_log = mystery_logs[SEED]

fig, ax = plt.subplots(figsize=(7, 3.8))
for rows, name, colour in ((log["TD3"][:MYSTERY_STEPS // 2000], "TD3 (section 2)", "tab:blue"),
                           (mystery_log, "the mystery TD3", "tab:red")):
    ax.plot([r[0] for r in rows], [r[1] for r in rows], "-o", color=colour, label=f"{name}: estimate Q(s, π(s))")
    ax.plot([r[0] for r in rows], [r[2] for r in rows], "--s", color=colour, label=f"{name}: true discounted return")
ax.set_xlabel("environment steps")
ax.set_ylabel("value, mean over 20 buffer states")
ax.set_title(f"a TD3 with a silent bug (seed {SEED})", fontsize=9)
ax.legend(fontsize=8)
ax.grid(alpha=0.3)
fig.tight_layout()
figure(fig, "08_what_went_wrong.png")

# %% [markdown]
# **Question (what went wrong).** The mystery critic's estimate hardly moves after the first
# evaluation, and it sits close to a single step's cost (Pendulum pays between about −16 and 0 per
# step). Which networks must have stopped learning to give a critic that knows only the next
# reward? Read `MysteryTD3`: what does it change?

# %%
reveal(8, "what went wrong")
stuck = {seed: np.array([r[1] for r in mystery_logs[seed]]) for seed in SEEDS}        # the mystery's estimates
healthy = {seed: logs[seed]["TD3"][MYSTERY_STEPS // 2000 - 1][1] for seed in SEEDS}    # TD3's, same seed and step
checks("the mystery critic is measurably wrong as the answer says, in every seed: its estimate stays within "
       "one step's cost (above −16) and moves by under 5 across the evaluations, while TD3's fell below −40 "
       f"({SEEDS_NOTE})",
       all(stuck[seed].min() > -16 and np.ptp(stuck[seed]) < 5 and healthy[seed] < -40 for seed in SEEDS),
       "; ".join(f"seed {seed}: mystery {np.round(stuck[seed], 1)}, TD3 at {MYSTERY_STEPS:,}: {healthy[seed]:.1f}"
                 for seed in SEEDS))
best_mystery = {seed: max(r[3] for r in mystery_logs[seed]) for seed in SEEDS}
checks("and it never learns to swing up: its greedy return stays at or below −1,000 in every seed",
       max(best_mystery.values()) <= -1000, ", ".join(f"seed {seed}: best {v:.1f}" for seed, v in best_mystery.items()))

# %% [markdown]
# ## Exercise: TD3's target
#
# Write y = r + γ (1 − d) min(q′₁, q′₂) from the two target critics' values at the smoothed target
# action, in place of the `raise` below. The checker builds a small float64 TD3 agent, computes your
# target on exactly the minibatch (and smoothing noise) its next `update()` will draw, and checks that
# your y gives the critic loss the real update reports. It is also run on another correct way of
# writing it and on two mistakes (`lessons/solutions/08_td3_three_tricks.py`).

# %%
@exercise(8)                     # with --solutions: the reference solution from lessons/solutions/
def td3_target(reward, terminated, q1_next, q2_next, gamma):
    """y (N, 1) from r, d = terminated, and the target critics' q′₁, q′₂ (N, 1 each)."""
    raise NotImplementedError(
        "write td3_target(reward, terminated, q1_next, q2_next, gamma): all arrays (N, 1); return "
        "y = reward + γ·(1 − terminated)·min(q1_next, q2_next) elementwise, shape (N, 1)")


# %%
def check_td3_target(target_fn):
    """None if target_fn's y gives the critic loss that TD3.update reports on the same minibatch.

    The tolerance, from the arithmetic. The buffer keeps r and d in float32 (even for this float64 agent),
    and NumPy keeps a float32 array's precision when it multiplies it by a Python float, so the agent's
    γ(1 − d) carries γ rounded to float32: off by up to 2⁻²⁴γ ≈ 6e-8 relative. A correct y written another
    way (np.where, say) keeps γ in float64 and so differs from the agent's by up to δ = 2⁻²⁴γ·max|q′|, plus
    a few ulps. A loss mean((Q − y)²) moves by at most 2·mean|Q − y|·δ + δ² when y moves by δ: that, with a
    little room for rounding, is what we allow. One critic instead of the min changes the loss by percents."""
    agent = TD3(3, 1, TD3Config(hidden=(8, 8), batch_size=16, start_steps=0), seed=3, dtype=np.float64)
    data = np.random.default_rng(4)
    for i in range(64):
        agent.buffer.add(data.standard_normal(3), data.uniform(-1, 1, 1), data.normal(), data.standard_normal(3),
                         terminated=i % 5 == 0)
    saved = agent.rng.bit_generator.state                 # replay exactly what update() will draw
    b = agent.buffer.sample(16)
    smoothing = agent.target_noise.sample(batch=16)
    next_action = np.clip(agent.actor_target.forward(b.next_obs) + smoothing, -1.0, 1.0)
    y = np.asarray(target_fn(b.reward, b.terminated, agent.critic1_target.forward(b.next_obs, next_action),
                             agent.critic2_target.forward(b.next_obs, next_action), agent.cfg.gamma))
    if y.shape != (16, 1):
        return f"y has shape {y.shape}, expected (16, 1)"
    mine = 0.5 * (mse_loss(agent.critic1.forward(b.obs, b.action), y)[0]
                  + mse_loss(agent.critic2.forward(b.obs, b.action), y)[0])
    q_next = np.minimum(agent.critic1_target.forward(b.next_obs, next_action),
                        agent.critic2_target.forward(b.next_obs, next_action))
    delta = 2.0 ** -24 * agent.cfg.gamma * np.max(np.abs(q_next)) + 1e-15 * (1 + np.max(np.abs(y)))
    gap = np.mean([np.mean(np.abs(critic.forward(b.obs, b.action) - y)) for critic in (agent.critic1, agent.critic2)])
    agent.rng.bit_generator.state = saved              # (the forward passes above drew no random numbers)
    reported = agent.update()["critic_loss"]
    allowed = 2 * gap * delta + delta ** 2 + 1e-14 * abs(reported)
    if not abs(mine - reported) <= allowed:
        return (f"your target gives critic loss {mine:.10f}; TD3.update computed {reported:.10f} "
                f"(allowed difference {allowed:.1e})")
    return None


ref = reference(8)               # lessons/solutions/08_td3_three_tricks.py
try_exercise(checks, "TD3's target", check_td3_target, td3_target,
             wrong_answer=[ref.ddpg_style_target, ref.td3_target_mean], also_right=[ref.td3_target_where])

# %%
checks.verdict()
