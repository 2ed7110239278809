# %% [markdown]
# # Lesson 7 — DDPG on Pendulum, with the pseudocode running
#
#     python lessons/07_ddpg_on_pendulum.py            (about 15 seconds, one seed; --full: the 20k-step preset,
#                                                      seeds 0, 1, 2)
#
# Everything so far comes together: an actor and a critic (lessons 1–3, 6), exploration noise
# (lesson 4), a replay buffer and Bellman targets with a target network (lesson 5). DDPG (Lillicrap
# et al., 2016, "Continuous control with deep reinforcement learning", arXiv:1509.02971,
# Algorithm 1) is those pieces in one loop. `tinyrl/agents/ddpg.py` opens with that algorithm as a
# numbered list and tags each block of code with the line it implements: `# [11]`, `# [12]`, ….
# Here we *watch* those tags as the code runs, then train on Pendulum-v1 and check what the critic
# learned against the returns the policy really earns.
#
# Pendulum-v1 pays −(θ² + 0.1 θ̇² + 0.001 u²) per step for 200 steps (θ = 0 is upright): an untrained
# policy scores −1,000 or worse; one that swings up and then balances, better than −250 (the README's
# 20k-step runs score about −160).
#
# Then a DDPG with a silent bug, for you to diagnose from its curves ("what went wrong?"), and an
# exercise: the soft target update of line [14]. `--answers` prints the answers to the questions;
# `--solutions` runs the exercise's reference solution.

# %%
import inspect
import re
import sys

import numpy as np

from lessonkit import (
    FULL,
    SEED,
    SEEDS,
    SEEDS_NOTE,
    Checks,
    exercise,
    figure,
    pyplot,
    quote_between,
    reference,
    reveal,
    try_exercise,
)
from tinyrl.agents import ddpg as ddpg_module
from tinyrl.agents.ddpg import DDPG, DDPGConfig
from tinyrl.envs import EnvRunner, make_env
from tinyrl.evaluate import evaluate
from tinyrl.nn import MLP, soft_update
from tinyrl.presets import preset
from tinyrl.train import agent_policy

checks = Checks("Lesson 7")

# %% [markdown]
# ## 1. The pseudocode, read from the agent's file

# %%
PSEUDOCODE = {}
for line in ddpg_module.__doc__.splitlines():
    m = re.match(r"^\s{3,6}(\d{1,2})\s+(\S.*)$", line)
    if m:
        PSEUDOCODE[int(m.group(1))] = m.group(2).strip()
for number, text in PSEUDOCODE.items():
    print(f"{number:3d}  {text}")
checks("the agent's docstring holds the 16 numbered lines of Algorithm 1", sorted(PSEUDOCODE) == list(range(1, 17)))

# %% [markdown]
# ## 2. Watching the tags run
#
# Python can call a function on every line it executes (`sys.settrace`). We map each line of
# `DDPG.train_step` and `DDPG.update` to the most recent `# [n]` tag above it, and print the tags in
# the order the code reaches them. (Lines before the first tag of a function are plumbing and get none.)
# Line [5]'s block runs at every step: it asks the runner whether an episode has just begun (and only
# then resets the noise process N), and reads the current state s_t; the loops [4] and [6] are the
# runner's and the trainer's, so they carry no tag in the agent.

# %%
def tag_map(function):
    """{line number in the file: pseudocode line} for every line of the function after a tag."""
    source, first = inspect.getsourcelines(function)
    tags, current = {}, None
    for offset, text in enumerate(source):
        found = re.search(r"#\s*\[(\d+)\]", text)
        if found:
            current = int(found.group(1))
        if current is not None:
            tags[first + offset] = current
    return tags


TAGS = {DDPG.train_step.__code__: tag_map(DDPG.train_step), DDPG.update.__code__: tag_map(DDPG.update)}


RESET_LINE = next(DDPG.train_step.__code__.co_firstlineno + i
                  for i, text in enumerate(inspect.getsourcelines(DDPG.train_step)[0]) if "noise.reset()" in text)


def run_traced(agent, runner):
    """One agent.train_step -> (the pseudocode lines it ran, in order, each once per visit; whether the
    line that resets the noise process ran)."""
    visited, lines = [], set()

    def on_line(frame, event, arg):
        if event == "line":
            lines.add((frame.f_code, frame.f_lineno))
            tag = TAGS[frame.f_code].get(frame.f_lineno)
            if tag is not None and (not visited or visited[-1] != tag):
                visited.append(tag)
        return on_line

    def on_call(frame, event, arg):
        return on_line if frame.f_code in TAGS else None

    previous = sys.gettrace()
    sys.settrace(on_call)
    try:
        agent.train_step(runner)
    finally:
        sys.settrace(previous)
    return visited, (DDPG.train_step.__code__, RESET_LINE) in lines


# Small settings so that this part runs at once: 16-16 networks, learning starts after 5 steps.
tiny = DDPG(3, 1, DDPGConfig(hidden=(16, 16), batch_size=4, start_steps=5), seed=0)
tiny_runner = EnvRunner(make_env("Pendulum-v1"), seed=0)
runs = [run_traced(tiny, tiny_runner) for _ in range(6)]
traces = [visited for visited, _ in runs]
for step, (visited, reset) in enumerate(runs, start=1):
    print(f"env step {step}: " + " → ".join(f"[{n}]" for n in visited) + ("   (noise process reset)" if reset else ""))
print()
for n in traces[-1]:
    print(f"  [{n:2d}] {PSEUDOCODE[n]}")
checks("a warm-up step (uniform random actions) runs [5] [7] [8] [9] and no gradient step",
       traces[0] == traces[1] == [5, 7, 8, 9])
checks("line [5]'s reset of the noise process N runs at the first step of an episode only",
       [reset for _, reset in runs] == [True] + [False] * 5)
checks("once learning starts, one env step runs lines [5] and [7] to [14] in the paper's order",
       traces[-1] == [5, 7, 8, 9, 10, 11, 12, 13, 14])

# %% [markdown]
# The target of line [11], in the file, with the one change from the paper the box at the top of
# `ddpg.py` explains: the factor (1 − d), with d = *terminated* (lesson 5).

# %%
quote_between(DDPG.update, "# [11]", "# [12]")

# %% [markdown]
# **Question (no termination).** Pendulum-v1 never terminates; its episodes are only truncated. What
# would change in the training run below if the (1 − d) were left out of line [11]?

# %%
reveal(7, "no termination")

# %% [markdown]
# ## 3. Training
#
# Quick mode: 64-64 networks, batch 128, 1,000 uniform-random steps, then 9,000 steps of DDPG with
# Gaussian noise σ = 0.1, actor and critic learning rates 1e-3, τ = 0.005, γ = 0.98, and the critic
# taking the action at its input (these follow `tinyrl/presets.py`'s Pendulum settings, with smaller
# networks). `--full` uses the preset itself: 256-256, batch 256, 20,000 steps.
#
# Every 2,000 steps we evaluate the greedy policy on 10 seeded episodes and compare what the critic
# *believes* — Q(s₀, μ(s₀)) at each episode's first state — with what the policy *earns* from there:
# the discounted return G = Σ γᵏ rₖ, followed for 400 steps (γ⁴⁰⁰ ≈ 3·10⁻⁴, so nothing is lost
# by stopping there).
#
# A claim that DDPG learns rests on a training run, and one run is one draw. Quick mode trains one
# seed; `--full` trains three (`SEEDS`: 0, 1, 2), and every claim below must hold in each of them (each
# check prints every seed's number).

# %%
GAMMA = 0.98
settings = dict(hidden=(256, 256), batch_size=256) if FULL else dict(hidden=(64, 64), batch_size=128)
cfg = DDPGConfig(**settings, actor_lr=1e-3, critic_lr=1e-3, critic_weight_decay=0.0, gamma=GAMMA, tau=0.005,
                 start_steps=1000, noise="gaussian", noise_sigma=0.1, critic_action_layer=0, init="pytorch")
STEPS = 20_000 if FULL else 10_000
env, eval_env = make_env("Pendulum-v1"), make_env("Pendulum-v1")
long_env = make_env("Pendulum-v1", max_episode_steps=400)


def belief_and_truth(agent, policy, n=10, seed=100):
    """Q(s₀, μ(s₀)) and the discounted return of the greedy policy from s₀, for n seeded start states."""
    q, g = np.zeros(n), np.zeros(n)
    for i in range(n):
        obs, _ = long_env.reset(seed=seed + i)
        q[i] = agent.critic.forward(obs[None].astype(np.float32), agent.act_greedy(obs)[None])[0, 0]
        discount, done = 1.0, False
        while not done:
            obs, reward, terminated, truncated, _ = long_env.step(policy(obs))
            g[i] += discount * reward
            discount *= GAMMA
            done = terminated or truncated
    return q, g


tuned = {k: v for k, v in preset("ddpg", "Pendulum-v1")["agent"].items() if FULL or k not in ("hidden", "batch_size")}
checks("these are tinyrl/presets.py's Pendulum settings for DDPG"
       + ("" if FULL else ", but for the network and batch size"),
       all(getattr(cfg, k) == v for k, v in tuned.items()))
def train_and_watch(agent, runner, steps, label):
    """Train for ``steps`` env steps; every 2,000: the greedy return, Q(s₀, μ(s₀)) and the true G.
    -> [(step, greedy return, mean Q, mean G)]"""
    policy = agent_policy(agent, env)
    rows = []
    for step in range(1, steps + 1):
        metrics = agent.train_step(runner)             # lines [5]-[14], once
        if step % 2000 == 0:
            greedy = evaluate(policy, eval_env, episodes=10, seed=100).returns.mean()
            q, g = belief_and_truth(agent, policy)
            rows.append((step, greedy, q.mean(), g.mean()))
            print(f"{label}, step {step:6d}  greedy return {greedy:8.1f}   Q(s₀, μ(s₀)) {q.mean():8.1f}   "
                  f"discounted return G {g.mean():8.1f}   critic loss {metrics['critic_loss']:.3f}")
    return rows


before, logs, finished = {}, {}, {}              # per seed: untrained return, evaluations, training episodes
for seed in SEEDS:                               # (SEED,) in quick mode; SEED, SEED + 1, SEED + 2 with --full
    agent = DDPG(3, 1, cfg, seed=seed)
    runner = EnvRunner(env, seed=seed)
    before[seed] = evaluate(agent_policy(agent, env), eval_env, episodes=10, seed=100).returns.mean()
    print(f"seed {seed}: untrained greedy policy: {before[seed]:8.1f}")
    logs[seed] = train_and_watch(agent, runner, STEPS, f"seed {seed}")
    finished[seed] = runner.finished
checks(f"the untrained policy scores −1,000 or worse in every seed ({SEEDS_NOTE})",
       all(b <= -1000 for b in before.values()), ", ".join(f"seed {s}: {b:.1f}" for s, b in before.items()))
# DDPG's greedy policy wobbles: one evaluation can lose an episode's swing-up that the one before had
# (over seeds 0–9, the last of these five evaluations was −166 to −176 in nine, and −423 for seed 6,
# after −167 at 8,000 steps). So the claim is about the best evaluation, as `best_policy.npz` keeps it.
best = {seed: max(rows, key=lambda row: row[1]) for seed, rows in logs.items()}   # (step, greedy, Q, G)
for seed, rows in logs.items():
    print(f"seed {seed}: best evaluation at step {best[seed][0]:,}: {best[seed][1]:.1f}; the last: {rows[-1][1]:.1f}")
checks(f"DDPG learns to swing up and balance in every seed: its best greedy return above −250 ({SEEDS_NOTE})",
       all(row[1] > -250 for row in best.values()), ", ".join(f"seed {s}: {row[1]:.1f}" for s, row in best.items()))
checks("and beats its untrained self by more than 800 in every seed",
       all(best[seed][1] > before[seed] + 800 for seed in SEEDS),
       ", ".join(f"seed {s}: {before[s]:.1f} -> {best[s][1]:.1f}" for s in SEEDS))
log = logs[SEED]                                 # the first seed's run, for the pictures

# %% [markdown]
# The critic starts near 0 — far above the truth, since every reward is negative — and its estimate
# falls as bootstrapping carries the costs back from later states. Check that it has arrived:

# %%
bias = {seed: [q - g for _, _, q, g in rows] for seed, rows in logs.items()}
for seed in SEEDS:
    print(f"seed {seed}: Q − G at each evaluation: " + ", ".join(f"{b:+.1f}" for b in bias[seed]))
# The critic judges the policy of the moment and lags it: when an evaluation dips (the policy has just
# lost a swing-up), G drops at once and Q follows later. So the critic is judged at the last
# evaluation where the policy swings up (greedy return above −250). Over seeds 0–9, and seed 0 with
# NumPy's SIMD held to its baseline (whose last evaluation dipped to −520), the gap there was 0.7 % to
# 7.3 % of G and under 3 % of its first value.
good = {seed: max(k for k in range(len(rows)) if rows[k][1] > -250) for seed, rows in logs.items()}
for seed in SEEDS:
    print(f"seed {seed}: the last evaluation where the policy swings up: step {logs[seed][good[seed]][0]:,}")
checks("Q falls towards the discounted return in every seed: the gap shrinks to under a tenth of its first value "
       f"({SEEDS_NOTE})", all(abs(bias[s][good[s]]) < abs(bias[s][0]) / 10 for s in SEEDS),
       ", ".join(f"seed {s}: {bias[s][0]:+.1f} -> {bias[s][good[s]]:+.1f}" for s in SEEDS))
checks("there, Q(s₀, μ(s₀)) is within 15 % of the return the policy really earns, in every seed",
       all(abs(bias[s][good[s]]) < 0.15 * abs(logs[s][good[s]][3]) for s in SEEDS),
       ", ".join(f"seed {s}, step {logs[s][good[s]][0]:,}: Q {logs[s][good[s]][2]:.1f} vs G {logs[s][good[s]][3]:.1f}"
                 for s in SEEDS))

# %% [markdown]
# ## 4. The pictures
#
# The first seed's run (with `--full`, the other two seeds' numbers are in the checks above).

# %%
plt = pyplot()
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4))
ends = np.cumsum([length for _, length, _ in finished[SEED]])
ax1.plot(ends, [ret for ret, *_ in finished[SEED]], ".", ms=4, alpha=0.6, label="training episodes (with noise)")
ax1.plot([s for s, *_ in log], [r for _, r, *_ in log], "o-", lw=2, label="greedy evaluation, 10 episodes")
ax1.axvline(cfg.start_steps, color="grey", lw=0.8, ls=":")
ax1.set_xlabel("environment steps")
ax1.set_ylabel("episode return")
ax1.set_title(f"DDPG on Pendulum-v1, seed {SEED}", fontsize=9)
ax1.legend(fontsize=8)
ax1.grid(alpha=0.3)
ax2.plot([s for s, *_ in log], [q for *_, q, _ in log], "o-", label="critic's belief Q(s₀, μ(s₀))")
ax2.plot([s for s, *_ in log], [g for *_, g in log], "s--", label="discounted return G from s₀")
ax2.set_xlabel("environment steps")
ax2.set_ylabel("value, mean over 10 start states")
ax2.set_title("the critic's belief comes down to the truth", fontsize=9)
ax2.legend(fontsize=8)
ax2.grid(alpha=0.3)
fig.tight_layout()
figure(fig, "07_ddpg_pendulum.png")

# %% [markdown]
# ## 5. What went wrong?
#
# Here is a DDPG with a silent bug: it runs without an error, its critic loss looks ordinary, and it
# uses the same settings and seed(s) as the runs above. Train it for 8,000 steps and measure it exactly as
# above (`MysteryDDPG`'s few lines hold the bug; diagnose it from the numbers and the figure, which shows
# the first seed, first).

# %%
class MysteryDDPG(DDPG):
    """DDPG whose critic's backward pass is wrapped (the wrapper below is where to look)."""

    def update(self):
        backward = self.critic.backward

        def wrapped(grad_out, param_grads=True, input_grad=True):
            if param_grads:                               # the critic's own step, [12]
                return backward(grad_out, input_grad=input_grad)
            self.critic.zero_grad()                       # the actor's step, [13]
            result = backward(grad_out, param_grads=True, input_grad=input_grad)
            self.critic_opt.step()
            return result

        self.critic.backward = wrapped
        try:
            return super().update()
        finally:
            del self.critic.backward                      # back to the class's own method


MYSTERY_STEPS = 8_000
mystery_logs = {}
for seed in SEEDS:
    mystery_logs[seed] = train_and_watch(MysteryDDPG(3, 1, cfg, seed=seed),
                                         EnvRunner(make_env("Pendulum-v1"), seed=seed), MYSTERY_STEPS,
                                         f"mystery, seed {seed}")
mystery_log = mystery_logs[SEED]

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 3.8))
for rows, name, colour in ((log, "DDPG (section 3)", "tab:blue"), (mystery_log, "the mystery DDPG", "tab:red")):
    ax1.plot([s for s, *_ in rows], [r for _, r, *_ in rows], "o-", color=colour, label=name)
    ax2.plot([s for s, *_ in rows], [q for *_, q, _ in rows], "o-", color=colour, label=f"{name}: Q(s₀, μ(s₀))")
    ax2.plot([s for s, *_ in rows], [g for *_, g in rows], "s--", color=colour, label=f"{name}: G")
ax1.set_xlabel("environment steps")
ax1.set_ylabel("greedy return, 10 episodes")
ax1.set_title("returns", fontsize=9)
ax1.legend(fontsize=8)
ax1.grid(alpha=0.3)
ax2.set_xlabel("environment steps")
ax2.set_ylabel("value, mean over 10 start states")
ax2.set_title("the critic's belief and the truth", fontsize=9)
ax2.legend(fontsize=7)
ax2.grid(alpha=0.3)
fig.tight_layout()
figure(fig, "07_what_went_wrong.png")

# %% [markdown]
# **Question (what went wrong).** Compare the two critics' Q(s₀, μ(s₀)) with their G. Which part of
# the update must be broken to give that picture: the target of line [11], the critic's step [12],
# the actor's step [13], or the target networks [14]? Then read `MysteryDDPG` and say what it does.

# %%
reveal(7, "what went wrong")
healthy_gap = {seed: next(q - g for step, _, q, g in logs[seed] if step == MYSTERY_STEPS) for seed in SEEDS}
mystery_gap = {seed: rows[-1][2] - rows[-1][3] for seed, rows in mystery_logs.items()}
checks(f"the mystery critic is measurably worse as the answer says, in every seed: at step {MYSTERY_STEPS:,} its "
       f"Q − G is over 100 and over 3× the correct DDPG's at the same step ({SEEDS_NOTE})",
       all(mystery_gap[s] > 100 and mystery_gap[s] > 3 * abs(healthy_gap[s]) for s in SEEDS),
       ", ".join(f"seed {s}: {mystery_gap[s]:+.1f} against {healthy_gap[s]:+.1f}" for s in SEEDS))

# %% [markdown]
# ## Exercise: the soft target update, line [14]
#
# Write θ′ ← τθ + (1 − τ)θ′ for every array of a target network, *in place* (optimisers and the
# network's own flat buffer hold references to those arrays), in place of the `raise` below. The
# checker runs your function and `tinyrl.nn.soft_update` on copies of the same networks and compares;
# it is also run on another correct way and on two mistakes (`lessons/solutions/07_ddpg_on_pendulum.py`).

# %%
@exercise(7)                     # with --solutions: the reference solution from lessons/solutions/
def polyak(target, source, tau):
    """θ′ ← τθ + (1 − τ)θ′ for every array of target.params, in place; returns nothing."""
    raise NotImplementedError(
        "write polyak(target, source, tau): for every key k of target.params (arrays of the same shape as "
        "source.params[k]), set target.params[k][...] = τ·source.params[k] + (1 − τ)·target.params[k], "
        "in place (no new arrays); return None")


# %%
def check_polyak(update):
    """None if update moves every target array in place as soft_update does, else what differs.

    The tolerance: each update is two products and a sum on weights below 1, each rounded by at most half
    an ulp (1.1e-16); three updates, however the formula is arranged, stay within about 1e-15 of
    soft_update's. We allow 1e-13; τ on the wrong side is off by about the size of the weights."""
    make = lambda seed: MLP([3, 8, 1], rng=np.random.default_rng(seed), dtype=np.float64)
    source, mine, reference_net = make(1), make(2), make(2)
    arrays = dict(mine.params)
    for _ in range(3):
        update(mine, source, 0.005)
        soft_update(reference_net, source, 0.005)
    if any(mine.params[k] is not arrays[k] for k in arrays):
        return "target.params now holds new arrays: update the existing ones in place (p[...] = … or p += …)"
    gap = max(np.max(np.abs(mine.params[k] - reference_net.params[k])) for k in mine.params)
    return None if gap < 1e-13 else f"the target differs from soft_update's by up to {gap:.2e}"


ref = reference(7)               # lessons/solutions/07_ddpg_on_pendulum.py
try_exercise(checks, "the soft target update", check_polyak, polyak,
             wrong_answer=[ref.polyak_swapped, ref.polyak_not_in_place], also_right=[ref.polyak_step_towards])

# %%
checks.verdict()
