# %% [markdown]
# # Lesson 10 — sparse rewards and Hindsight Experience Replay on FetchReach
#
#     python lessons/10_her_fetch_reach.py            (about a minute, one seed; --full: the 10k-step preset,
#                                                     256-256, seeds 0, 1, 2)
#
# FetchReach-v4 (gymnasium-robotics, MuJoCo): move a robot arm's gripper to a goal in the air. The
# reward is sparse — r = 0 if the gripper ends the step within 5 cm of the goal, else −1 — so an agent
# that has never reached a goal sees only −1 and has nothing to tell its actions apart. Hindsight
# Experience Replay (Andrychowicz et al., 2017, "Hindsight Experience Replay", arXiv:1707.01495) reads
# every failed episode a second way: "had the goal been where the gripper went, this would have been
# a success". It relabels stored transitions with goals the agent actually reached and recomputes
# their rewards with the environment's own `compute_reward`.
#
# You will see: relabelling on one real episode, through the very buffer the trainer uses; then TD3
# trained twice with the same settings, with HER and without. Exercise at the end: the "future"
# relabelling, yours (`--solutions` runs the reference; `--answers` prints the answers to the questions).

# %%
import csv
import shutil

import numpy as np

from lessonkit import (
    FULL,
    OUT,
    SEED,
    SEEDS,
    SEEDS_NOTE,
    Checks,
    exercise,
    figure,
    pyplot,
    quote,
    quote_between,
    reference,
    reveal,
    try_exercise,
)
from tinyrl.envs import make_env
from tinyrl.evaluate import evaluate
from tinyrl.her import HERBuffer
from tinyrl.train import RunConfig, make_buffer, new_run, train

checks = Checks("Lesson 10")
env = make_env("FetchReach-v4")

# %% [markdown]
# ## 1. One real episode
#
# Observations are dicts: `observation` (10 numbers: gripper position and velocity, finger state),
# `achieved_goal` (where the gripper is: the first 3 of them) and `desired_goal`. Run 50 steps of
# uniformly random actions and look at the rewards.

# %%
obs, _ = env.reset(seed=3)
actions_rng = np.random.default_rng(3)
episode = []                                      # (obs, action, reward, next_obs, terminated, truncated)
done = False
while not done:
    action = actions_rng.uniform(-1, 1, 4)
    next_obs, reward, terminated, truncated, info = env.step(action)
    episode.append((obs, action, reward, next_obs, terminated, truncated))
    done = terminated or truncated
    obs = next_obs
achieved = np.array([episode[0][0]["achieved_goal"]] + [step[3]["achieved_goal"] for step in episode])   # (T + 1, 3)
goal = episode[0][0]["desired_goal"]
rewards = np.array([step[2] for step in episode])
print(f"{len(episode)} steps; the goal is {np.round(goal, 3)}; the gripper ended at {np.round(achieved[-1], 3)}, "
      f"{100 * np.linalg.norm(achieved[-1] - goal):.1f} cm away")
print(f"rewards: {np.unique(rewards, return_counts=True)}")
checks("the achieved goal is the gripper's position, the first 3 numbers of the observation",
       all(np.allclose(step[3]["observation"][:3], step[3]["achieved_goal"]) for step in episode))
checks("this random episode never reaches the goal: every reward is −1", np.all(rewards == -1.0))
same = env.unwrapped.compute_reward(achieved[1:], np.tile(goal, (len(episode), 1)), None)
checks("the environment's compute_reward(achieved goal after the step, goal) gives the same rewards",
       np.array_equal(same, rewards))

# %% [markdown]
# ## 2. Relabelling, through the trainer's own buffer
#
# `tinyrl.train.make_buffer` builds a `HERBuffer` for a goal environment. When it samples a transition
# (s_t, a_t, s_{t+1}) of an episode of T steps, it keeps the original goal g with probability
# 1/(1 + k), and otherwise replaces it by a goal the gripper achieved in the same episode: with the
# "future" strategy (the paper's best, and tinyrl's default) g′ = ag_{t′} for t′ drawn uniformly from
# t + 1 … T, a state reached after this step; with "final", always the last, g′ = ag_T. That choice is
# `HERBuffer._goals`, quoted from `tinyrl/her.py`:

# %%
goals_source = quote(HERBuffer._goals)
checks("the 'future' strategy draws t′ uniformly from t + 1 … T_ep, as the lesson says",
       "self.rng.integers(t + 1, length + 1)" in goals_source)

# %% [markdown]
# Whatever the goal, `HERBuffer.sample` then recomputes the reward with the environment's own rule,
# r′ = compute_reward(ag_{t+1}, g′): the achieved goal *after* the step, against the new goal.

# %%
quote_between(HERBuffer.sample, "# [9]", "if reward.shape")

# %% [markdown]
# We store the episode once and sample from it (inputs left unnormalised, so that the goals can be
# read back; k = 10⁶ makes nearly every sampled transition a relabelled one).

# %%
final_buffer = make_buffer(RunConfig(her="final", her_k=1e6, normalize_obs=False, buffer_size=1000), env, seed=0)
for step in episode:
    final_buffer.add(*step)
def draw(buffer, rounds):
    """Sample 50 transitions (all the buffer holds) `rounds` times; -> one joined Batch of arrays."""
    parts = [buffer.sample(50) for _ in range(rounds)]
    return type(parts[0])(*(np.concatenate(field) for field in zip(*parts)))


batch = draw(final_buffer, 10)
batch_goal, batch_next_achieved = batch.obs[:, -3:], batch.next_obs[:, :3]    # g′ and ag_{t+1} (grip position)
relabelled = np.all(np.isclose(batch_goal, achieved[-1], atol=1e-6), axis=1)
recomputed = env.unwrapped.compute_reward(batch_next_achieved, batch_goal, None)
print(f"{relabelled.mean():.1%} of sampled transitions carry g′ = ag_T; "
      f"{np.mean(batch.reward[:, 0] == 0):.1%} of them now have reward 0")
checks("with the 'final' strategy the sampled goals are the episode's last achieved goal", relabelled.mean() > 0.99)
checks("each sampled reward is compute_reward(ag_{t+1}, g′): the reward agrees with its new goal",
       np.array_equal(recomputed, batch.reward[:, 0]))
checks("after relabelling the failed episode contains successes", np.any(batch.reward[:, 0] == 0))

future = make_buffer(RunConfig(her="future", her_k=4, normalize_obs=False, buffer_size=1000), env, seed=0)
for step in episode:
    future.add(*step)
many = draw(future, 400)
kept = np.mean(np.all(np.isclose(many.obs[:, -3:], goal, atol=1e-6), axis=1))
print(f"'future', k = 4: {1 - kept:.1%} relabelled (expected k/(k + 1) = 80 %), "
      f"{np.mean(many.reward == 0):.1%} of all sampled rewards are 0")
checks("with 'future' and k = 4, about 80 % of the sampled transitions are relabelled", 0.78 < 1 - kept < 0.82,
       f"{1 - kept:.3f}")

# %% [markdown]
# **Question (why 80 %).** Where does k/(k + 1) come from? What fraction did the 'final' buffer above,
# with k = 10⁶, relabel?

# %%
reveal(10, "why 80 %")

# %% [markdown]
# ## 3. Training with and without HER
#
# TD3 through tinyrl's own trainer (`new_run` + `train`, the same code as `tinyrl train td3 --env
# FetchReach-v4`), twice, identical but for `her`: 64-64 networks, batch 128, 500 random steps,
# γ = 0.95, inputs normalised, 2,500 steps; every 500 steps 20 greedy evaluation episodes
# (`--full`: the preset's 256-256 networks, batch 256 and 10,000 steps). The run folders, with their
# CSV logs, go to the lesson's output folder. Quick mode trains the pair from one seed; `--full` from
# three (`SEEDS`: 0, 1, 2), and both claims below must hold in every one of them.

# %%
STEPS = 10_000 if FULL else 2_500
agent_settings = {} if FULL else dict(hidden=(64, 64), batch_size=128, start_steps=500)
success = {}                                     # {(seed, her): (evaluation steps, greedy success rates)}
for seed in SEEDS:                               # (SEED,) in quick mode; SEED, SEED + 1, SEED + 2 with --full
    for her in ("future", "none"):
        run_dir = OUT / "10_runs" / f"seed-{seed}" / f"her-{her}"
        shutil.rmtree(run_dir, ignore_errors=True)              # a fresh run every time the lesson runs
        new_run("td3", "FetchReach-v4", run_dir, seed=seed, agent_overrides=agent_settings,
                run_overrides=dict(steps=STEPS, eval_every=500, eval_episodes=20, log_every=500,
                                   checkpoint_every=10 ** 9, her=her))
        train(run_dir, progress=False)
        with open(run_dir / "progress.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if r["eval_success"] != ""]
        success[seed, her] = (np.array([int(r["step"]) for r in rows]),
                              np.array([float(r["eval_success"]) for r in rows]))
        with open(run_dir / "episodes.csv", newline="") as f:
            reached = [float(r["success"]) for r in csv.DictReader(f)]
        print(f"seed {seed}, HER {her:6s}: greedy success "
              + ", ".join(f"{s}: {v:.2f}" for s, v in zip(*success[seed, her]))
              + f";  training episodes ending at the goal: {int(sum(reached))} of {len(reached)}")

zero_action = evaluate(lambda o: np.zeros(4), env, episodes=20, seed=1_000_000).successes.mean()
print(f"for scale: doing nothing (a zero action) succeeds in {zero_action:.2f} of those evaluation episodes")
last = {key: rates[-1] for key, (_, rates) in success.items()}        # the last evaluation's success rate
checks(f"with HER, TD3 reaches the goal in at least 80 % of the evaluation episodes, in every seed ({SEEDS_NOTE})",
       all(last[seed, "future"] >= 0.8 for seed in SEEDS),
       ", ".join(f"seed {seed}: {last[seed, 'future']:.2f}" for seed in SEEDS))
def first_at_least(rates, level):
    """The index of the first evaluation whose success rate is ≥ level (the last one if none is)."""
    hits = np.flatnonzero(rates >= level)
    return int(hits[0]) if hits.size else len(rates) - 1


solved_at = {seed: first_at_least(success[seed, "future"][1], 0.8) for seed in SEEDS}    # where HER reaches 80 %
plain_then = {seed: success[seed, "none"][1][solved_at[seed]] for seed in SEEDS}
checks("without HER, the same agent is still stalled when HER has solved the task, in every seed: 10 % success "
       f"or less at the evaluation where HER first reaches 80 % ({SEEDS_NOTE})",
       all(plain_then[seed] <= 0.1 for seed in SEEDS),
       ", ".join(f"seed {seed}: {plain_then[seed]:.2f} at step {success[seed, 'none'][0][solved_at[seed]]:,}, "
                 f"{last[seed, 'none']:.2f} at the end" for seed in SEEDS))

# %% [markdown]
# Plain replay is not hopeless on Reach, only slow: in `--full` (10,000 steps) it ended at 0.20, 0.70 and
# 1.00 in seeds 0, 1, 2 (seed 2 passed 80 % at 6,000 steps, four times HER's 1,500), but at the step where
# HER first passed 80 % it was at 0.00, 0.05 and 0.00. So the claim is made there, not at the end.
#
# **Question (why plain replay stalls).** Both agents see the same kind of states and take the same
# kind of actions. Why does the plain one learn nothing while HER learns the task? (Think of the critic it
# can fit to its rewards, and of lesson 6's flat critic.)

# %%
reveal(10, "why plain replay stalls")

# %% [markdown]
# ## 4. The pictures

# %%
plt = pyplot()
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4.2))
ax1.plot(achieved[:, 0], achieved[:, 1], "-", color="grey", lw=1)
ax1.scatter(achieved[:, 0], achieved[:, 1], c=np.arange(len(achieved)), cmap="viridis", s=12,
            label="gripper, t = 0 … 50")
ax1.plot(*goal[:2], "r*", ms=15, label="desired goal g (never reached)")
ax1.plot(*achieved[-1, :2], "bX", ms=11, label="relabelled goal g′ = ag_T")
ax1.add_patch(plt.Circle(goal[:2], 0.05, color="r", fill=False, ls="--"))
ax1.add_patch(plt.Circle(achieved[-1, :2], 0.05, color="b", fill=False, ls="--"))
ax1.set_aspect("equal")
ax1.set_xlabel("x (m)")
ax1.set_ylabel("y (m)")
ax1.set_title("one random episode seen from above; circles: 5 cm", fontsize=9)
ax1.legend(fontsize=7, loc="best")
ax1.grid(alpha=0.3)
for her, colour, name in (("future", "tab:blue", "TD3 + HER ('future', k = 4)"),
                          ("none", "tab:red", "TD3, plain replay")):
    for seed in SEEDS:                                           # one line per seed, named once
        ax2.plot(*success[seed, her], "-o", color=colour, alpha=1.0 if len(SEEDS) == 1 else 0.6,
                 label=name if seed == SEED else None)
ax2.axhline(zero_action, color="grey", ls=":", label="zero action")
ax2.set_xlabel("environment steps")
ax2.set_ylabel("greedy success rate, 20 episodes")
ax2.set_ylim(-0.05, 1.05)
ax2.set_title("FetchReach-v4: the same agent with and without hindsight"
              + f", seed{'s' if len(SEEDS) > 1 else ''} {', '.join(map(str, SEEDS))}", fontsize=9)
ax2.legend(fontsize=8)
ax2.grid(alpha=0.3)
fig.tight_layout()
figure(fig, "10_her.png")

# %% [markdown]
# ## Exercise: the "future" relabelling
#
# Given one episode's achieved goals ag_0 … ag_T (shape (T + 1, 3)), a time t (0 ≤ t < T), a NumPy
# random generator and the environment's `compute_reward`, return the "future" strategy's g′ and r′
# for the transition (s_t, a_t, s_{t+1}), in place of the `raise` below: t′ uniform in t + 1 … T,
# g′ = ag_{t′}, r′ = compute_reward(ag_{t+1}, g′). Mind which achieved goal the reward belongs to: the
# one *after* the step. The checker makes its own episode (a random walk of the gripper, 50 steps),
# draws many relabellings for several t and checks that g′ is always a later achieved goal, that every
# t′ in t + 1 … T comes up about equally often, and that each r′ agrees with compute_reward. It is also
# run on two other correct ways of drawing t′ and on three mistakes (`lessons/solutions/10_her_fetch_reach.py`).

# %%
@exercise(10)                    # with --solutions: the reference solution from lessons/solutions/
def relabel_future(achieved_goals, t, rng, compute_reward):
    """-> (g′ (3,), r′ float) for transition t of the episode whose achieved goals are achieved_goals (T + 1, 3)."""
    raise NotImplementedError(
        "write relabel_future(achieved_goals, t, rng, compute_reward): achieved_goals is (T + 1, 3), 0 ≤ t < T; "
        "draw t′ uniformly from t + 1 … T (rng.integers(t + 1, T + 1)), g′ = achieved_goals[t′] of shape (3,), "
        "r′ = compute_reward(achieved_goals[t + 1][None], g′[None], None)[0]; return (g′, float(r′))")


# %%
def check_relabel_future(fn):
    """None if fn relabels as the 'future' strategy does, else what is wrong.

    Exact where the answer is exact: g′ must be a row of the episode's achieved goals and r′ the very value
    compute_reward gives. Statistical where it is random: 2,000 draws for each t, each allowed t′ expected
    2000/(T − t) times; a count more than 5 standard deviations from that (a false alarm about once in
    3 million counts) says the draw is not uniform on t + 1 … T."""
    compute_reward = make_env("FetchReach-v4").unwrapped.compute_reward
    walk = np.random.default_rng(0)
    T = 50
    ag = np.cumsum(np.vstack([[1.3, 0.75, 0.5], walk.normal(0, 0.015, (T, 3))]), axis=0)   # ag_0 … ag_T
    draws = np.random.default_rng(1)
    for t in (0, 17, 36, T - 2, T - 1):
        counts = np.zeros(T + 1)
        for _ in range(2000):
            new_goal, reward = fn(ag, t, draws, compute_reward)
            rows = np.flatnonzero(np.all(ag == np.asarray(new_goal), axis=1))
            if rows.size == 0:
                return f"t = {t}: g′ = {np.round(new_goal, 3)} is none of the episode's achieved goals"
            t_new = rows[-1]
            if t_new <= t:
                return f"t = {t}: g′ = ag_{t_new}, not a goal achieved after the step (t′ must be in {t + 1} … {T})"
            expected = float(compute_reward(ag[t + 1][None], ag[t_new][None], None)[0])
            if reward != expected:
                return (f"t = {t}, t′ = {t_new}: r′ = {reward}, but compute_reward(ag_{t + 1}, g′) = {expected} "
                        "(the achieved goal after the step is what counts)")
            counts[t_new] += 1
        p = 1.0 / (T - t)
        spread = 5 * np.sqrt(2000 * p * (1 - p))
        off = np.abs(counts[t + 1:] - 2000 * p)
        if np.any(off > spread + 1e-9):
            worst = t + 1 + int(np.argmax(off))
            return (f"t = {t}: t′ = {worst} came up {int(counts[worst])} times in 2,000 draws, expected about "
                    f"{2000 * p:.0f}: t′ should be uniform on {t + 1} … {T}")
    return None


ref = reference(10)              # lessons/solutions/10_her_fetch_reach.py
try_exercise(checks, "the 'future' relabelling", check_relabel_future, relabel_future,
             wrong_answer=[ref.relabel_future_from_now, ref.relabel_future_off_by_one, ref.relabel_final],
             also_right=[ref.relabel_future_by_fraction, ref.relabel_future_with_choice])

# %%
checks.verdict()
