# %% [markdown]
# # Lesson 9 — SAC: the squashed Gaussian, its log-probability, and a temperature that finds its level
#
#     python lessons/09_sac_squashed_gaussian.py            (about 30 seconds, one seed; --full: 256-256,
#                                                           20k steps, seeds 0, 1, 2)
#
# Soft Actor-Critic (Haarnoja et al., 2018, "Soft Actor-Critic Algorithms and Applications",
# arXiv:1812.05905) replaces "deterministic actor + added noise" by a stochastic policy, and adds to
# every reward a bonus for acting randomly: the entropy of the policy, weighted by a temperature α.
# Its policy samples u ~ N(μ(s), σ(s)²) and squashes it, a = tanh(u), so actions stay in (−1, 1).
# The squash changes the density, and SAC needs log π(a|s) exactly — so the change of variables has
# to be done right, and in a way that does not overflow. Then α is *learned*: it rises when the policy
# is less random than a target entropy H̄, falls when it is more.
#
# You will see: the density of tanh(u) checked against 400,000 samples (with and without the
# correction), the stable formula against the naive one where the naive one breaks, the hand-written
# backward checked by finite differences, and α with the entropy over a short SAC run on Pendulum.
# Exercise at the end: the corrected log-probability, yours (`--solutions` runs the reference; `--answers`
# prints the answers to the questions).

# %%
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
    quote,
    quote_between,
    reference,
    reveal,
    try_exercise,
)
from tinyrl import distributions
from tinyrl.agents import SAC, SACConfig
from tinyrl.distributions import SquashedGaussian
from tinyrl.envs import EnvRunner, make_env
from tinyrl.evaluate import evaluate
from tinyrl.gradcheck import check_function
from tinyrl.train import agent_policy

checks = Checks("Lesson 9")

# %% [markdown]
# ## 1. The change of variables
#
# If u has density p(u) and a = tanh(u), then p_a(a) = p(u) / |da/du| = p(u) / (1 − tanh²u), so
#
#     log π(a|s) = log N(u; μ, σ) − log(1 − tanh² u)          (summed over action dimensions)
#
# `tinyrl/distributions.py` explains it and computes it; quoted from the file:

# %%
print(distributions.__doc__.split("Why bound log σ")[0].strip())
quote(SquashedGaussian.forward)

# %% [markdown]
# ## 2. Checked against samples
#
# One action dimension, μ = 0.8 and σ = 0.9 (so that many samples land near the edge, where the
# correction matters most). The actor's output is [μ, ρ] with log σ = L + ½(H − L)(tanh ρ + 1); we
# pick ρ to give σ = 0.9. Draw 400,000 actions, histogram them, and compare with exp(log π) averaged
# over each bin — and with the density you would get by forgetting the correction.

# %%
pi = SquashedGaussian(1)
mu, sigma = 0.8, 0.9
log_std = np.log(sigma)
rho = np.arctanh((log_std - pi.log_std_min) / (0.5 * (pi.log_std_max - pi.log_std_min)) - 1.0)
out = np.array([[mu, rho]])
eps = np.random.default_rng(0).standard_normal((400_000, 1))
actions, _ = pi.forward(np.repeat(out, len(eps), axis=0), eps)
counts, edges = np.histogram(actions[:, 0], bins=50, range=(-1, 1))
centres = 0.5 * (edges[1:] + edges[:-1])
empirical = counts / (len(eps) * (edges[1] - edges[0]))        # samples per unit of a


def density_at(a_values, corrected=True):
    """π(a) from SquashedGaussian.forward: choose ε so that tanh(μ + σε) = a."""
    u = np.arctanh(a_values)[:, None]
    _, log_prob = pi.forward(np.repeat(out, len(u), axis=0), (u - mu) / sigma)
    if not corrected:                                           # log N(u; μ, σ) alone
        log_prob = log_prob + np.log(1 - np.tanh(u) ** 2)
    return np.exp(log_prob[:, 0])


def bin_average(corrected=True, points=40):
    """The mean density over each histogram bin (what a histogram measures), from 40 points per bin."""
    width = edges[1] - edges[0]
    sub = edges[:-1, None] + (np.arange(points) + 0.5)[None, :] * width / points      # (bins, points)
    return density_at(sub.ravel(), corrected).reshape(sub.shape).mean(axis=1)


model, uncorrected = bin_average(), bin_average(corrected=False)
busy = counts > 2000                                           # bins with enough samples to judge
gap = np.max(np.abs(empirical[busy] / model[busy] - 1))
gap_uncorrected = np.max(np.abs(empirical[busy] / uncorrected[busy] - 1))
print(f"largest relative gap, histogram vs exp(log π): {gap:.3f} with the correction, "
      f"{gap_uncorrected:.2f} without it")
checks("the corrected density matches the histogram of tanh(u) within 5 % in every well-filled bin",
       gap < 0.05, f"{gap:.3f}")
checks("without the correction it is wrong by more than half somewhere", gap_uncorrected > 0.5,
       f"{gap_uncorrected:.2f}")
u_grid = np.linspace(-12, 12, 200_001)                         # ∫ π(a) da = ∫ π(tanh u)(1 − tanh² u) du
integral = np.sum(density_at(np.tanh(u_grid[np.abs(u_grid) < 9])) * (1 - np.tanh(u_grid[np.abs(u_grid) < 9]) ** 2)) \
    * (u_grid[1] - u_grid[0])
checks("exp(log π) integrates to 1 over (−1, 1)", abs(integral - 1) < 1e-4, f"{integral:.6f}")

# %% [markdown]
# **Question (correction forgotten).** Suppose SAC used log N(u; μ, σ) alone as log π. Which way would
# its entropy estimate be wrong, and what would the actor learn to do with its actions?

# %%
reveal(9, "correction forgotten")

# %% [markdown]
# ## 3. Why the stable form
#
# 1 − tanh²u rounds to exactly 0 once |u| is large (about 9 in float32, 19 in float64), and log 0 is
# −∞. tinyrl computes log(1 − tanh²u) = 2 (log 2 − u − softplus(−2u)) instead, which needs no
# subtraction of nearly equal numbers. Where the naive form still works, the two agree.

# %%
with np.errstate(divide="ignore"):
    first_zero = {dtype.__name__: float(next(u for u in np.arange(0, 30, 0.25, dtype=dtype)
                                             if 1 - np.tanh(u) ** 2 == 0))
                  for dtype in (np.float32, np.float64)}
print(f"1 − tanh²u is exactly 0 from u = {first_zero['float32']} in float32 and u = {first_zero['float64']} in float64")
checks("1 − tanh²u rounds to 0 near u = 9 in float32 and u = 19 in float64",
       8 <= first_zero["float32"] <= 10 and 18 <= first_zero["float64"] <= 20)
u_small = np.linspace(-3, 3, 13)
naive = np.log(1 - np.tanh(u_small) ** 2)
stable = 2 * (np.log(2) - u_small - np.logaddexp(0, -2 * u_small))
with np.errstate(divide="ignore"):
    naive_big = np.log(1 - np.tanh(np.float32(10.0)) ** 2)
_, log_prob_big = SquashedGaussian(1).forward(np.array([[0.0, 0.0]], np.float32), np.array([[10.0]], np.float32))
print(f"|u| ≤ 3: largest difference naive vs stable {np.max(np.abs(naive - stable)):.1e}")
print(f"u = 10, float32: naive log(1 − tanh²u) = {naive_big}; tinyrl's log π = {log_prob_big[0, 0]:.3f}")
checks("the stable form equals the naive one where the naive one is finite", np.allclose(naive, stable, atol=1e-12))
checks("at u = 10 in float32 the naive form is −∞ while tinyrl's log π stays finite",
       np.isneginf(naive_big) and np.isfinite(log_prob_big[0, 0]))

# %% [markdown]
# ## 4. The backward pass, checked
#
# SAC's actor loss needs ∂/∂[μ, ρ] of both a and log π (ε held fixed: the reparameterisation trick).
# `SquashedGaussian.backward` is written by hand; check it with `tinyrl.gradcheck.check_function` on
# J = Σ G_a ⊙ a + Σ G_l ⊙ log π for random upstream gradients G_a, G_l.

# %%
rng = np.random.default_rng(1)
heads = rng.standard_normal((5, 4))                          # N = 5 rows, A = 2: [μ₁, μ₂, ρ₁, ρ₂]
noise = rng.standard_normal((5, 2))
g_a, g_l = rng.standard_normal((5, 2)), rng.standard_normal((5, 1))
squash = SquashedGaussian(2)


def J_and_grad():
    a, log_prob = squash.forward(heads, noise)
    return float(np.sum(g_a * a) + np.sum(g_l * log_prob)), {"heads": squash.backward(g_a, g_l)}


errors = check_function(J_and_grad, {"heads": heads})
print(f"relative error of ∂J/∂[μ, ρ]: {errors['heads']:.1e}")
checks("the squashed Gaussian's hand-written backward matches finite differences", errors["heads"] < 1e-6)

# %% [markdown]
# ## 5. The temperature finds its level
#
# SAC learns log α by one Adam step per gradient step on J(α) = mean(−α (log π + H̄)), with the
# target entropy H̄ = −dim(A) = −1 for Pendulum. Quoted from `tinyrl/agents/sac.py`:

# %%
quote_between(SAC.update, "# [13]", "# [14]")

# %% [markdown]
# The gradient is α · (entropy − H̄): while the policy is more random than H̄, α falls, and with it the
# reward for randomness; if the entropy dropped below H̄, α would rise. Train SAC on Pendulum for
# 10,000 steps (quick: 64-64 networks, batch 128, learning rates 1e-3, γ = 0.98, α starting at 1)
# and watch both. Quick mode trains one seed; `--full` (256-256 networks, batch 256, 20,000 steps)
# trains three (`SEEDS`: 0, 1, 2), and each of the three claims below must hold in every one of them.
# Every 2,000 steps a greedy evaluation (10 episodes) is made, as `tinyrl train` makes them, and the
# swing-up claim reads the best one, as a run keeps its best snapshot: a policy can swing up and then
# lose it for a while. Seed 0 in quick mode did exactly that on an AMD EPYC's lowered numeric path
# (NumPy's SIMD held to its baseline, the path CI's second pass uses): −179 at 6,000 steps, −384 at
# 8,000, −484 at 10,000, where one final evaluation would have called the run a failure. On the default
# path the same seed reads −180, −168, −174.

# %%
STEPS = 20_000 if FULL else 10_000
sizes = dict(hidden=(256, 256), batch_size=256) if FULL else dict(hidden=(64, 64), batch_size=128)
cfg = SACConfig(**sizes, actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, gamma=0.98, start_steps=1000)
env, eval_env = make_env("Pendulum-v1"), make_env("Pendulum-v1")
alphas, entropies, greedy = {}, {}, {}            # per seed: α and the entropy at each gradient step; returns
for seed in SEEDS:                               # (SEED,) in quick mode; SEED, SEED + 1, SEED + 2 with --full
    agent = SAC(3, 1, cfg, seed=seed)
    runner = EnvRunner(env, seed=seed)
    alpha, entropy, greedy[seed] = [], [], []
    for step in range(1, STEPS + 1):
        metrics = agent.train_step(runner)
        if metrics:
            alpha.append(metrics["alpha"])
            entropy.append(metrics["entropy"])
        if step % 2000 == 0:                     # a greedy evaluation, 10 episodes, as tinyrl train makes them
            greedy[seed].append(evaluate(agent_policy(agent, eval_env), eval_env, episodes=10, seed=100).returns.mean())
            print(f"seed {seed}, step {step:6d}   α {np.mean(alpha[-1000:]):.3f}   "
                  f"entropy {np.mean(entropy[-1000:]):+.3f} nats   (target H̄ = {agent.target_entropy:+.0f})   "
                  f"greedy return {greedy[seed][-1]:.1f}")
    alphas[seed], entropies[seed] = np.array(alpha), np.array(entropy)
    print(f"seed {seed}: best greedy return {max(greedy[seed]):.1f}, final {greedy[seed][-1]:.1f};  "
          f"α = {agent.temperature.alpha:.4f}")
target = agent.target_entropy                    # H̄ = −dim(A), the same for every seed
early = {seed: entropies[seed][:3000].mean() for seed in SEEDS}
late = {seed: entropies[seed][-2000:].mean() for seed in SEEDS}
checks(f"α falls more than 5× from its start in every seed, while the policy is more random than the target "
       f"({SEEDS_NOTE})",
       all(alphas[s][-1] < alphas[s][0] / 5 and early[s] > target for s in SEEDS),
       "; ".join(f"seed {s}: α {alphas[s][0]:.2f} -> {alphas[s][-1]:.3f}, mean entropy over the first 3,000 steps "
                 f"{early[s]:+.2f}" for s in SEEDS))
checks("the entropy settles at the target in every seed: within 0.15 nats of H̄ over the last 2,000 gradient steps",
       all(abs(late[s] - target) < 0.15 for s in SEEDS), ", ".join(f"seed {s}: {late[s]:+.3f}" for s in SEEDS))
checks("SAC learned to swing up and balance in every seed (its best greedy evaluation above −250)",
       all(max(g) > -250 for g in greedy.values()), ", ".join(f"seed {s}: {max(g):.1f}" for s, g in greedy.items()))
alpha, entropy = alphas[SEED], entropies[SEED]   # the first seed's run, for the picture

# %% [markdown]
# **Question (negative entropy).** The target entropy is H̄ = −1 nat. How can a policy's entropy be
# negative, and what does −1 mean for a policy whose actions lie in (−1, 1)?

# %%
reveal(9, "negative entropy")

# %% [markdown]
# ## 6. The pictures

# %%
plt = pyplot()
fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(12, 4))
ax1.bar(centres, empirical, width=edges[1] - edges[0], alpha=0.35, label="400,000 samples of tanh(u)")
ax1.plot(centres, model, "k", lw=2, label="exp(log π): with the correction")
ax1.plot(centres, uncorrected, "r--", lw=1.5, label="N(u; μ, σ) alone: correction forgotten")
ax1.set_xlabel("action a")
ax1.set_ylabel("density")
ax1.set_title(f"squashed Gaussian, μ = {mu}, σ = {sigma}", fontsize=9)
ax1.legend(fontsize=8)
ax1.grid(alpha=0.3)
grad_steps = np.arange(1, len(alpha) + 1)
ax2.plot(grad_steps, alpha, color="tab:purple", lw=1.5, label="temperature α")
ax2.set_xlabel("gradient steps")
ax2.set_ylabel("α", color="tab:purple")
ax2.set_yscale("log")
ax2b = ax2.twinx()
smooth = np.convolve(entropy, np.ones(100) / 100, mode="valid")
ax2b.plot(grad_steps[99:], smooth, color="tab:green", lw=1.2, label="entropy estimate (100-step mean)")
ax2b.axhline(target, color="tab:green", ls="--", lw=1, label="target H̄ = −1")
ax2b.set_ylabel("entropy, nats", color="tab:green")
ax2.set_title(f"SAC on Pendulum, seed {SEED}: α falls until the entropy reaches H̄", fontsize=9)
lines = ax2.get_legend_handles_labels()
lines2 = ax2b.get_legend_handles_labels()
ax2.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="upper right")
ax2.grid(alpha=0.3)
fig.tight_layout()
figure(fig, "09_sac.png")

# %% [markdown]
# ## Exercise: the corrected log-probability
#
# Write log π(a) for one action dimension from u, μ and log σ (a = tanh u): the Gaussian log-density
# of u minus log(1 − tanh²u) — in a form that stays finite and accurate for large |u| — in place of the
# `raise` below. The checker compares with `SquashedGaussian` for u from −25 to 25; it is also run on
# two other stable forms (which it must accept) and on two mistakes, among them the naive
# log(1 − tanh²u) (`lessons/solutions/09_sac_squashed_gaussian.py`).

# %%
@exercise(9)                     # with --solutions: the reference solution from lessons/solutions/
def squashed_log_prob(u, mu, log_std):
    """log π(tanh u) for u (N,) and the floats μ, log σ -> (N,)."""
    raise NotImplementedError(
        "write squashed_log_prob(u, mu, log_std): u is an array (N,), mu and log_std floats; return (N,) "
        "log N(u; μ, σ) − log(1 − tanh²u), with log N = −½((u − μ)/σ)² − log σ − ½ log 2π and log(1 − tanh²u) "
        "computed stably, e.g. as 2(log 2 − u − softplus(−2u)) (np.logaddexp(0, −2u) is softplus(−2u))")


# %%
def check_squashed_log_prob(fn):
    """None if fn matches SquashedGaussian's log π for u in [−25, 25], else the first u where it does not.

    The tolerance: |log π| reaches about 27 here, where one ulp is 3.6e-15; each side is some fifteen float64
    operations, and the stable forms measured within 1.5e-14 of each other. We allow 1e-12. The naive
    log(1 − tanh²u) loses ε/(1 − tanh²u) to rounding: 4e-11 already at |u| = 6, −∞ from |u| ≈ 19."""
    u = np.linspace(-25, 25, 101)
    mu, log_std = 0.3, np.log(4.0)
    reference_pi = SquashedGaussian(1, log_std_min=-5.0, log_std_max=2.0)
    low, high = reference_pi.log_std_min, reference_pi.log_std_max
    rho = np.arctanh((log_std - low) / (0.5 * (high - low)) - 1)
    _, expected = reference_pi.forward(np.tile([mu, rho], (len(u), 1)), ((u - mu) / 4.0)[:, None])
    with np.errstate(all="ignore"):
        got = np.asarray(fn(u, mu, log_std), float)
    if got.shape != u.shape:
        return f"shape {got.shape}, expected {u.shape}"
    bad = ~(np.abs(got - expected[:, 0]) <= 1e-12)
    if bad.any():
        i = int(np.argmax(bad))
        return f"at u = {u[i]:.1f} your log π is {got[i]:.6f}, SquashedGaussian gives {expected[i, 0]:.6f}"
    return None


ref = reference(9)               # lessons/solutions/09_sac_squashed_gaussian.py
try_exercise(checks, "the squashed log-probability", check_squashed_log_prob, squashed_log_prob,
             wrong_answer=[ref.gaussian_log_prob_only, ref.squashed_log_prob_naive],
             also_right=[ref.squashed_log_prob_cosh, ref.squashed_log_prob_symmetric])

# %%
checks.verdict()
