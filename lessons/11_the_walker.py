# %% [markdown]
# # Lesson 11 — the walker: load it, evaluate it, watch it walk
#
#     python lessons/11_the_walker.py            (about 20 seconds; --full: all 100 evaluation episodes)
#
# BipedalWalker-v3 (Box2D): a two-legged robot, 24 observations (hull angle and speed, joint angles
# and speeds, leg contacts, 10 lidar readings), 4 motor torques. It earns about 300 for walking to the
# far end of the terrain in its 1,600-step limit, loses the torque it spends, and gets −100 when its
# hull touches the ground. tinyrl ships a TD3 policy that walks: `results/td3-BipedalWalker-v3/`.
#
# This lesson loads that policy as a plain function, re-evaluates it on the README's episodes,
# renders it to a GIF and a frame strip without a display (`tinyrl.record`), and shows the command
# that trains it from scratch with the learning curve it should draw; then why the Hardcore course
# (stumps, pits, stairs) is hard for TD3, with the committed Hardcore run's falls. Exercise at the end:
# how sure we are of the mean — a 95 % confidence interval (`--solutions` runs the reference;
# `--answers` prints the answers to the questions).

# %%
import csv
import json

import numpy as np
from gymnasium.envs.box2d.bipedal_walker import TERRAIN_STARTPAD, TERRAIN_STEP

from lessonkit import FULL, OUT, REPO, Checks, exercise, figure, pyplot, quote, reference, reveal, try_exercise
from tinyrl import load_policy
from tinyrl.envs import make_env
from tinyrl.evaluate import evaluate
from tinyrl.machine import describe, fingerprint, same_path_as
from tinyrl.presets import preset
from tinyrl.record import record
from tinyrl.stats import interval95, t_quantile, t_two_sided
from tinyrl.train import read_config

checks = Checks("Lesson 11")
RESULTS = REPO / "results" / "td3-BipedalWalker-v3"

# %% [markdown]
# ## 1. The policy as a plain function
#
# `tinyrl.load_policy` needs no training code: it rebuilds the actor from `policy.npz` and returns
# obs → action in the environment's units. What the file records about itself:

# %%
policy = load_policy(RESULTS)
meta = policy.meta
print(f"algorithm {meta['algo']}, environment {meta['env']}, actor sizes {meta['sizes']}, "
      f"head '{meta.get('head', 'tanh')}', saved at step {meta.get('step')}")
quote(type(policy).__call__)
env = make_env("BipedalWalker-v3")
obs, _ = env.reset(seed=100)
action = policy(obs)
print(f"one observation (24 numbers) -> action {np.round(action, 3)}")
checks("the policy maps a 24-number observation to 4 torques within the action bounds",
       obs.shape == (24,) and action.shape == (4,) and np.all(np.abs(action) <= 1.0))

# %% [markdown]
# ## 2. Evaluate it as the README does
#
# Greedy (no noise), episode i reset with seed 100 + i, the environment's own return. The README's
# figure, 319.0 ± 14.6, is over 100 such episodes; `eval.json` beside the policy holds each return.
# We re-run the first few (`--full`: all 100) and compare them with the file.
#
# How closely depends on your machine. A float32 product's last bit depends on the BLAS kernel that
# OpenBLAS picked for your CPU, and a 1,600-step walk is chaotic: one bit at step 3 is another
# episode by step 300. `eval.json` records the fingerprint of the machine that made it and of those
# that reproduced it (`tinyrl/machine.py`). On such a machine every episode comes back to the last
# digit. Anywhere else the episodes are new draws from the same walker, so we compare what one
# forward pass computes instead: the actions at the states the file says the policy visited (its
# `probes`) move by about 1e-5 between kernels, while two different policies differ by 0.27 or more.

# %%
committed = json.loads((RESULTS / "eval.json").read_text())
episodes = 100 if FULL else 5
result = evaluate(policy, make_env("BipedalWalker-v3"), episodes=episodes, seed=committed["seed"])
print("returns now:        ", np.round(result.returns, 3))
print("returns in the file:", np.round(committed["returns"][:episodes], 3))
here = fingerprint()
print(f"this machine: {describe(here)}")
print(f"the file was made on: {describe(committed['machine'])}; reproduced on: "
      f"{[describe(r['machine']) for r in committed.get('reproduced', [])]}")
gaps = [np.max(np.abs(policy(np.array(p["obs"], np.float32)) - np.array(p["action"]))) for p in committed["probes"]]
print(f"largest action difference on the {len(gaps)} probe states: {max(gaps):.2g}")
if same_path_as(committed, here):
    matches = np.isclose(result.returns, committed["returns"][:episodes], atol=1e-3)
    checks("this machine's numeric path made or reproduced the file: every episode matches to 3 decimals",
           matches.all() and max(gaps) == 0.0, f"{matches.sum()} of {episodes}")
else:
    checks("another numeric path: the actions on the recorded states match within 1e-3, as one forward pass should",
           max(gaps) <= 1e-3, f"largest difference {max(gaps):.2g}")
checks("it walks: at least 80 % of these episodes return more than 300 (the README: 99 of 100)",
       np.mean(result.returns > 300) >= 0.8,
       f"{np.sum(result.returns > 300)} of {episodes}, min {result.returns.min():.1f}")

# %% [markdown]
# *Fresh* matters. BipedalWalker keeps one Box2D world for its whole life and rebuilds the walker and
# terrain in it at each reset; what the world did before leaves traces in its internal bookkeeping, and
# a chaotic 1,600-step walk magnifies them. The same evaluation on the environment we already reset
# once above:

# %%
used = evaluate(policy, env, episodes=5, seed=committed["seed"]).returns
print("returns, env reset once before:", np.round(used, 3))
checks("on an environment with a history, the same seeds can give other returns (most still above 300)",
       not np.allclose(used, result.returns[:5], atol=1e-3) and np.mean(used > 300) >= 0.8)

random_rng = np.random.default_rng(0)
random_returns = evaluate(lambda o: random_rng.uniform(-1, 1, 4), make_env("BipedalWalker-v3"),
                          episodes=5, seed=committed["seed"]).returns
print(f"for scale, uniformly random torques: {np.round(random_returns, 1)}")
checks("random torques score below 0",
       np.all(random_returns < 0), f"max {random_returns.max():.1f}")

# %% [markdown]
# ## 3. Watch it walk
#
# `tinyrl.record` makes the environment with `render_mode="rgb_array"` (Box2D draws without a
# display) and writes a GIF of every kept frame, or a PNG strip of 8 evenly spaced ones. The same
# from the shell: `tinyrl record results/td3-BipedalWalker-v3 --out walker.gif`.

# %%
steps_shown = 1600 if FULL else 240           # full: the whole episode (it ends when the walker arrives)
walk_env = make_env("BipedalWalker-v3")
obs, _ = walk_env.reset(seed=100)
start_x, steps_run, done = walk_env.unwrapped.hull.position[0], 0, False
while not done and steps_run < steps_shown:
    obs, _, terminated, truncated, _ = walk_env.step(policy(obs))
    steps_run, done = steps_run + 1, terminated or truncated
walked = walk_env.unwrapped.hull.position[0] - start_x
print(f"in {steps_run} steps the hull moved {walked:.1f} m forward")
checks("in the recorded stretch the walker moves forward, over 10 m", walked > 10, f"{walked:.1f} m")

gif = record(policy, OUT / "11_walker.gif", seed=100, max_steps=steps_shown, every=2, scale=0.5)
strip = record(policy, OUT / "11_walker_strip.png", seed=100, max_steps=steps_shown, scale=0.4)
from PIL import Image  # noqa: E402  (Pillow comes with matplotlib)

with Image.open(gif) as im:
    n_frames, size = im.n_frames, im.size
print(f"GIF: {n_frames} frames of {size[0]}×{size[1]} px, real time at 50 fps / 2;  strip: {strip.name}")
checks("the GIF holds the first frame and one for every second step after it", n_frames == steps_run // 2 + 1,
       f"{n_frames} frames for {steps_run} steps")

# %% [markdown]
# ## 4. Training it from scratch, and the curve to expect
#
# The committed run's `config.json` holds every setting it used; the command below is built from it.
# The preset (`tinyrl/presets.py`) supplies the hyperparameters, so the command is short. Since that
# run, the preset floors training rewards at −10 (a fall costs −10 instead of −100 while learning; with
# it, five seeds of five walked by 300k steps, final policy or best snapshot ≥ 300; see the README's
# Results). The committed run trained with the full −100, so its command has to say so:
# `--env-set reward_min=null`. (Its config.json is from before the environment spec existed: read
# through `read_config`, it comes back in today's layout, `run.env` a spec.)

# %%
config = read_config(RESULTS)
run, spec = config["run"], config["run"]["env"]
command = f"tinyrl train {run['algo']} --env {spec['id']} --seed {run['seed']} --steps {run['steps']}"
preset_env = preset(run["algo"], spec["id"])["env"]
if spec["reward_min"] != preset_env.get("reward_min"):     # the preset changed after the run
    command += f" --env-set reward_min={json.dumps(spec['reward_min'])}"
print(command)
with open(RESULTS / "progress.csv", newline="") as f:
    minutes = float(list(csv.DictReader(f))[-1]["wall_s"]) / 60
print(f"(the committed run took {minutes:.0f} minutes on one core: progress.csv's last wall_s)")
tuned = preset(run["algo"], spec["id"])["agent"]
same = all(config["agent"][k] == (list(v) if isinstance(v, tuple) else v) for k, v in tuned.items())
checks("the preset holds the same hyperparameters the committed run used, so the command reproduces them",
       same and config["preset"])

with open(RESULTS / "progress.csv", newline="") as f:
    rows = [r for r in csv.DictReader(f) if r["eval_mean"] != ""]
steps = np.array([int(r["step"]) for r in rows])
evals = np.array([float(r["eval_mean"]) for r in rows])
first_300 = int(steps[np.argmax(evals >= 300)])
after = evals[steps > first_300]
dip_step = int(steps[steps > first_300][np.argmin(after)])
last = evals[-13:]
print(f"first 10-episode evaluation ≥ 300 at step {first_300:,}; "
      f"the worst after that {after.min():.1f} at step {dip_step:,}; "
      f"{np.sum(last >= 300)} of the last 13 evaluations ≥ 300")
checks("the curve: every evaluation is below 0 for the first 60k steps",
       np.all(evals[steps <= 60_000] < 0))
checks("it first passes 300 at about 200k steps", 150_000 <= first_300 <= 250_000, f"{first_300:,}")
checks("after that it can still collapse for one evaluation (to below 0) and recover",
       after.min() < 0 and evals[steps > dip_step][0] > 300, f"{after.min():.1f} at {dip_step:,}")
checks("and in the end it scores 300 or more in most evaluations (11 of the last 13)", np.sum(last >= 300) >= 11)

plt = pyplot()
fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 5.8), gridspec_kw={"height_ratios": [0.7, 1.6]})
ax1.imshow(np.asarray(Image.open(strip)))
ax1.set_axis_off()
ax1.set_title(f"the committed TD3 policy, {steps_run} steps of episode seed 100 (8 frames)", fontsize=9)
ax2.plot(steps, evals, "-o", ms=3, label="greedy evaluation, 10 episodes (progress.csv)")
ax2.axhline(300, color="tab:green", ls="--", lw=1, label="300: walks to the end")
ax2.annotate("one collapse, then recovery", (dip_step, after.min()), (dip_step - 250_000, -40), fontsize=8,
             arrowprops=dict(arrowstyle="->"))
ax2.set_xlabel("environment steps")
ax2.set_ylabel("return")
ax2.set_title(command, fontsize=9, family="monospace")
ax2.legend(fontsize=8, loc="lower right")
ax2.grid(alpha=0.3)
fig.tight_layout()
figure(fig, "11_walker.png")

# %% [markdown]
# ## 5. Hardcore: why it is hard for TD3, and what helped here
#
# BipedalWalkerHardcore-v3 is the same walker and the same reward on a course of stumps, pits and
# stairs, with 2,000 steps instead of 1,600. Walking pays little per step: 130/30 per metre forward
# minus the torque, about 0.2 a step for the committed Hardcore policy (measured below). A fall costs
# −100 at once and ends the episode. Early in training nearly every episode ends in a fall (97 of the
# 100 below at 200k steps), and one fall outweighs some 500 steps of walking, so a policy that walks up
# to an obstacle and stands there until the time limit, losing only its torque, can score more than one
# that tries: a local optimum. TD3 (Fujimoto, van Hoof & Meger 2018, "Addressing Function Approximation
# Error in Actor-Critic Methods", arXiv:1802.09477) can settle in it: RL Baselines3 Zoo's TD3 (repository
# DLR-RM/rl-baselines3-zoo, its `benchmark.md`) scores −98.1 ± 16.1 on Hardcore after 10M steps, and its
# 75 evaluation episodes took 150,000 steps, so every one ran out the 2,000-step limit: it stalled
# rather than fell. The obstacles also need a longer horizon than flat ground. The critic looks about
# 1/(1 − γ) steps ahead, 50 with the flat walker's γ = 0.98, while a flight of stairs (5.6–7.5 m,
# `tinyrl/terrain.py`) takes about 100 steps at this walker's pace.
#
# The committed Hardcore runs (`results/td3-BipedalWalkerHardcore-v3/`, seed 0, and
# `results/attempts/td3-BipedalWalkerHardcore-v3-s1/`) use the
# flat walker's TD3 preset with γ = 0.99 instead of 0.98, a 1M buffer and 2M steps (`tinyrl/presets.py`):
# one setting against each problem. Training floors each reward at −10, as the flat walker's preset does
# since section 4's run, so a fall costs about 50 steps of walking, not 500 (evaluation always counts the
# environment's −100). And γ = 0.99 looks 100 steps ahead, as RL Zoo's γ for Hardcore. Both seeds' best
# snapshots score above 200 on 100 fresh episodes (219.8 and 212.0), and their kept snapshots first pass
# 150 on 100 fresh episodes at 940k and 440k steps (`tinyrl sweep-eval`; docs/results.md). This is not an
# ablation: no run here trained on Hardcore without the floor or with γ = 0.98, so which setting mattered
# more is not measured. What is measured is where the walker stopped falling. `results/hardcore_falls.py`
# ran seed 0's policies at 200k steps and at its 1.02M best on the same 100 courses (episode seeds
# 100–199), and `falls.json` counts the falls at each kind of obstacle per obstacle of that kind reached.
#
# SAC with the same two settings (`results/sac-BipedalWalkerHardcore-v3/`, seed 0, and
# `results/attempts/sac-BipedalWalkerHardcore-v3-s1/`, seed 1, both 2M steps) passed 150 on the same
# kind of 100-episode evaluation at 520k and 320k steps. Seed 0's best snapshot scores 271.2, with 61 of
# its 100 episodes above 300, where no TD3 evaluation episode here reached 300 (its best: 297.9); seed
# 1's (the one its 10-episode training evaluations picked, at 1.84M) 244.4; the final policies score
# 218.8 and 233.6, and neither seed's snapshots improved on 100 episodes after about 1M steps. RL Zoo's
# SAC, without the floor and with a fixed α = 0.005, scored 4.4 after 10M. Most of what is left is the
# falls: a fall ends the course with −100 on top of what the walk had earned so far, and about three in
# ten of the final policies' episodes still fall, spread over stumps, pits, stairs and flat ground
# (`falls.json` beside SAC's policy). Not all of it: seed 0's finished courses score 299.4 on average,
# just short of 300, and seed 1's 307.0, so a seed-0-like walker that never fell would still need a gait
# that loses less reward to torque and hull tilt on the way. As for TD3, no run here isolates which
# setting made the difference.

# %%
HARDCORE = REPO / "results" / "td3-BipedalWalkerHardcore-v3"
START_X = TERRAIN_STEP * TERRAIN_STARTPAD / 2      # where gymnasium puts the hull at reset, ≈ 4.67 m
hc_config = read_config(HARDCORE)
falls = json.loads((HARDCORE / "falls.json").read_text())
early, best = falls["policies"]                  # 200k steps, and the 1.02M best
print(f"trained with γ = {hc_config['agent']['gamma']}, rewards floored at {hc_config['run']['env']['reward_min']}")
rates = {}
for kind in ("stump", "pit", "stairs"):
    a, b = early["rates"][kind], best["rates"][kind]
    rates[kind] = (a["rate"], b["rate"])
    print(f"{kind:6s} falls per obstacle reached: {a['falls']:2d}/{a['reached']} = {a['rate']:.3f} at 200k -> "
          f"{b['falls']:2d}/{b['reached']} = {b['rate']:.3f} at {best['label']}")
finished = [early["outcomes"].get("finished", 0), best["outcomes"].get("finished", 0)]
walked = [r for r in best["records"] if r["outcome"] == "finished"]
per_step = np.mean([r["return"] / r["length"] for r in walked])
pace = np.mean([(r["final_x"] - START_X) / r["length"] for r in walked])
print(f"finished the course: {finished[0]} of 100 at 200k, {finished[1]} of 100 at the best; those walked "
      f"{pace:.3f} m and earned {per_step:.3f} per step: a fall at −100 costs {100 / per_step:.0f} steps of walking, "
      f"at −10 {10 / per_step:.0f}")
checks("the committed Hardcore run trained with γ = 0.99 and its rewards floored at −10",
       hc_config["agent"]["gamma"] == 0.99 and hc_config["run"]["env"]["reward_min"] == -10.0)
expected = {"stump": (0.34, 0.06), "pit": (0.09, 0.03), "stairs": (0.07, 0.006)}    # docs/results.md
checks("falls per obstacle reached fell at every kind: stumps 0.34 -> 0.06, pits 0.09 -> 0.03, stairs 0.07 -> 0.006",
       all(round(rates[k][0], 2) == a and float(f"{rates[k][1]:.1g}") == b for k, (a, b) in expected.items()),
       ", ".join(f"{k} {a:.3f} -> {b:.4f}" for k, (a, b) in rates.items()))
checks("and 2 of 100 episodes reached the finish at 200k, 58 of 100 at the best", finished == [2, 58])
checks("walking earns about 0.2 a step, so a −100 fall outweighs some 500 steps of it",
       0.15 < per_step < 0.25 and 400 < 100 / per_step < 670, f"{per_step:.3f} a step")

# %% [markdown]
# **Question (the floor).** Trained with falls at −10, the walker is evaluated with falls at −100. Why
# does a policy that learned a fall costs only −10 still learn to avoid falling?

# %%
reveal(11, "the floor")

# %% [markdown]
# ## 6. How sure is "319"?
#
# A mean over n episodes (or seeds) is itself a random number. Its standard error is SE = s/√n (s: the
# sample standard deviation, with n − 1), and a 95 % confidence interval of the mean is x̄ ± q·SE.
# Which q? s is estimated from the same n values, so (x̄ − μ)/SE follows Student's t distribution with
# n − 1 degrees of freedom (for roughly normal values; W. S. Gosset, writing as "Student", 1908, "The
# probable error of a mean", Biometrika 6(1)), whose tails are heavier than the normal's:
# q = t_{0.975, n−1} = 12.71 for n = 2, 3.18 for n = 4, 2.26 for n = 10, falling towards the normal's
# 1.96 as n grows (2.045 at n = 30). `tinyrl.stats.interval95` uses t below 30 values and 1.96 from 30 on.
#
# `tinyrl plot` draws exactly that interval when it is given several runs of one setting (seeds): at
# each logged step, the mean across the runs and its `interval95` band, the legend naming which
# ("95 % CI, Student t, n = 5"). Given one run, it shades ± the standard deviation over that run's
# evaluation episodes instead: their spread, not an interval of the mean. With `--compare`, lines only.

# %%
for n in (2, 4, 10, 30):
    q = t_quantile(0.975, n - 1)
    cover = t_two_sided(1.96, n - 1)
    print(f"n = {n:2d}: t_0.975 = {q:6.3f}; ±1.96 SE would cover {100 * cover:.1f} % instead of 95 %")
checks("with 4 values, ±1.96 SE covers well under 95 % (about 86 %): small n needs Student's t",
       0.85 < t_two_sided(1.96, 3) < 0.86, f"{100 * t_two_sided(1.96, 3):.1f} %")
ci = interval95(committed["returns"])
print(f"the committed policy over {ci.n} episodes: {ci.mean:.1f} ± {ci.half_width:.1f} ({ci.label}); "
      f"the episodes themselves spread with s = {ci.sd:.1f}")
checks("the interval of the mean over 100 episodes is far narrower than their spread (by √100 / 1.96 ≈ 5)",
       abs(ci.sd / ci.half_width - 10 / 1.96) < 1e-9, f"± {ci.half_width:.2f} against s = {ci.sd:.2f}")

# %% [markdown]
# **Question (two numbers).** The README reports the walker as 319.0 ± 14.6 over 100 episodes, and the
# interval above is much narrower. Which is which, and which one shrinks if you run more episodes?

# %%
reveal(11, "two numbers")

# %% [markdown]
# **Question (three seeds).** You trained three seeds of a setting. How much wider is an honest 95 %
# band of their mean than ±1.96 SE?

# %%
reveal(11, "three seeds")

# %% [markdown]
# ## Exercise: a 95 % confidence interval of the mean
#
# Write `mean_ci95(returns)` -> (mean, half-width), in place of the `raise` below: Student's t quantile
# below 30 values (`tinyrl.stats.t_quantile(0.975, n − 1)`, or any library's), 1.96 from 30 on (or
# the t quantile there too: both are accepted). The checker uses a case with a known answer, ten
# returns, and the committed 100; it is also run on `tinyrl.stats.interval95` itself and on t at every
# n (which it must accept), and on two mistakes (`lessons/solutions/11_the_walker.py`).

# %%
@exercise(11)                    # with --solutions: the reference solution from lessons/solutions/
def mean_ci95(returns):
    """-> (x̄, half-width of the 95 % confidence interval of the mean) for a sequence of n ≥ 2 returns."""
    raise NotImplementedError(
        "write mean_ci95(returns): returns is a sequence of n ≥ 2 floats; return (x̄, q·s/√n) with s the sample "
        "standard deviation (ddof = 1) and q = t_quantile(0.975, n − 1) from tinyrl.stats below 30 values, "
        "q = 1.96 from 30 on")


# %%
def check_mean_ci95(fn):
    """None if fn gives the mean and a Student-t (below 30 values) 95 % half-width, else what is wrong.

    The tolerance: x̄ and s are sums of at most 100 terms, so two correct computations differ by about
    100 ε ≈ 2e-14 relative; t quantiles from tinyrl's bisection (to float precision) or another library
    agree to about 1e-15. We allow 1e-9 relative; 1.96 in place of t at n = 4 is off by 38 %."""
    walker = json.loads((REPO / "results" / "td3-BipedalWalker-v3" / "eval.json").read_text())["returns"]
    for values in ([1.0, 2.0, 3.0, 4.0], walker[:10]):
        n = len(values)
        se = np.std(values, ddof=1) / np.sqrt(n)
        expected = (np.mean(values), t_quantile(0.975, n - 1) * se)
        mean, half = (float(v) for v in fn(values))
        if not np.allclose((mean, half), expected, rtol=1e-9, atol=0):
            return (f"for {n} values got {mean:.4f} ± {half:.4f}, expected {expected[0]:.4f} ± {expected[1]:.4f} "
                    f"(t_0.975,{n - 1} = {t_quantile(0.975, n - 1):.3f} times s/√n)")
    se = np.std(walker, ddof=1) / np.sqrt(len(walker))
    mean, half = (float(v) for v in fn(walker))
    low, high = 1.96 * se, t_quantile(0.975, len(walker) - 1) * se          # the normal and the exact t at n = 100
    if not (np.isclose(mean, np.mean(walker), rtol=1e-9) and low * (1 - 1e-9) <= half <= high * (1 + 1e-9)):
        return (f"the 100 committed returns give {mean:.2f} ± {half:.3f}; expected ± {low:.3f} (1.96 s/√n) "
                f"to ± {high:.3f} (t s/√n)")
    return None


ref = reference(11)              # lessons/solutions/11_the_walker.py
try_exercise(checks, "the 95 % confidence interval", check_mean_ci95, mean_ci95,
             wrong_answer=[ref.mean_ci95_normal, ref.mean_pm_std],
             also_right=[ref.mean_ci95_from_tinyrl, ref.mean_ci95_always_t])

# %%
checks.verdict()
