# %% [markdown]
# # Lesson 12 — seeing: control from pixels
#
#     python lessons/12_seeing.py          (about 30 seconds)
#
# Until now every agent read the state: Pendulum's cos θ, sin θ and θ̇. A camera gives none of
# that, only pixels. This lesson follows what tinyrl does when a run is made with
# `EnvSpec(pixels=True)`: the environment renders a frame, shrinks it to a small grayscale image and
# stacks the last three; a convolutional encoder (`tinyrl/conv.py`, `tinyrl/encoder.py`) turns the stack
# into 50 features that the actor and the critics read in place of the state.
#
# You will see: a convolution written as loops and checked against tinyrl's `Conv2d` (forward, and its
# gradient by finite differences); how im2col turns a convolution into one matrix product, and what
# `col2im_add` does going back; why one frame cannot tell which way the pendulum swings and three can
# (the figure of what the agent sees); what a random shift of a few pixels does to a small regressor
# fitted on a few dozen frames, measured; how tinyrl trains the encoder (by the critics' loss only); and
# the committed pixel policy playing, once it is in the repository. Exercise at the end: im2col for a
# stride s.

# %%
import json

import numpy as np

from lessonkit import (
    FULL,
    REPO,
    SEED,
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
from tinyrl import load_policy
from tinyrl.agents.td3 import TD3
from tinyrl.conv import Conv2d, col2im_add, im2col, out_size
from tinyrl.encoder import PixelEncoder, random_shift
from tinyrl.envs import EnvSpec, make_env
from tinyrl.envs.pixels import to_frame
from tinyrl.evaluate import eval_policy_path, policy_env
from tinyrl.frame_buffer import FrameReplayBuffer
from tinyrl.gradcheck import check_module
from tinyrl.losses import mse_loss
from tinyrl.machine import describe, fingerprint, same_path_as
from tinyrl.nn import Linear
from tinyrl.optim import Adam

checks = Checks("Lesson 12")
EPS = np.finfo(np.float64).eps                # 2.2e-16: float64's rounding unit, for the tolerances below

# %% [markdown]
# ## 1. A convolution by hand
#
# A convolution slides a small kernel over the image and, at every position, takes the sum of the
# products of the kernel and the pixels under it (deep-learning libraries do not flip the kernel: it is
# a cross-correlation, and everyone calls it a convolution). For one channel and stride 1:
#
#     y[h, w] = b + Σ_i Σ_j x[h + i, w + j] · K[i, j]          i < kh, j < kw
#
# A 5 × 6 image with a bright vertical bar, and a kernel that answers "brighter on the left than on the
# right": the output is large where the bar's left edge is and negative at its right edge.

# %%
image = np.zeros((5, 6))
image[:, 2:4] = 1.0                                            # a bar two pixels wide
edge = np.array([[1.0, 0.0, -1.0]] * 3)                        # (kh, kw) = (3, 3)
kh, kw = edge.shape
by_loops = np.zeros((image.shape[0] - kh + 1, image.shape[1] - kw + 1))     # (3, 4)
for h in range(by_loops.shape[0]):
    for w in range(by_loops.shape[1]):
        for i in range(kh):
            for j in range(kw):
                by_loops[h, w] += image[h + i, w + j] * edge[i, j]
print("image:\n", image, "\nkernel:\n", edge, "\ny by the loops:\n", by_loops)

conv = Conv2d(1, 1, 3, rng=np.random.default_rng(0), dtype=np.float64)
conv.params["W"][:, :, 0, 0] = edge                            # W: (kh, kw, C_in, C_out)
conv.params["b"][:] = 0.0
by_conv2d = conv.forward(image[None, :, :, None])[0, :, :, 0]  # images are (N, H, W, C): channels last
checks("tinyrl's Conv2d gives the loops' output exactly (whole numbers: no rounding at all)",
       np.array_equal(by_conv2d, by_loops), f"y = {by_conv2d.tolist()}")

# %% [markdown]
# The general layer has C_in input channels (stacked frames, or colours), C_out output channels (one
# kernel each), a stride s (the kernel moves s pixels at a time) and padding p (zeros around the image):
#
#     y[n, h, w, o] = b[o] + Σ_i Σ_j Σ_c x_pad[n, s·h + i, s·w + j, c] · W[i, j, c, o]
#     Ho = ⌊(H + 2p − kh) / s⌋ + 1
#
# The same loops, now over every index, against `Conv2d(2, 3, 3, stride=2, padding=1)` on random
# numbers. They add the same products in another order, so they may differ by rounding: at most about
# K·ε·Σ|x·W| for K = kh·kw·C_in products of each sum, which is the tolerance.

# %%
def conv_by_loops(x, W, b, stride, padding):
    """The formula above, one output number at a time.   x (N, H, W, C_in), W (kh, kw, C_in, C_out) -> y"""
    x_pad = np.pad(x, ((0, 0), (padding, padding), (padding, padding), (0, 0)))
    n, height, width, c_in = x_pad.shape
    kh, kw, _, c_out = W.shape
    ho, wo = (height - kh) // stride + 1, (width - kw) // stride + 1
    y = np.zeros((n, ho, wo, c_out))
    for image_index in range(n):
        for h in range(ho):
            for w in range(wo):
                for o in range(c_out):
                    total = b[o]
                    for i in range(kh):
                        for j in range(kw):
                            for c in range(c_in):
                                total += x_pad[image_index, stride * h + i, stride * w + j, c] * W[i, j, c, o]
                    y[image_index, h, w, o] = total
    return y


rng = np.random.default_rng(0)
conv = Conv2d(2, 3, 3, stride=2, padding=1, rng=rng, dtype=np.float64)
x = rng.standard_normal((2, 7, 6, 2))                          # odd sizes: the last window must not fit
y = conv.forward(x)
expected = conv_by_loops(x, conv.params["W"], conv.params["b"], stride=2, padding=1)
K = conv.params["W"][..., 0].size                              # kh·kw·C_in = 18
weights, biases = np.abs(conv.params["W"]), np.abs(conv.params["b"])
bound = K * EPS * (np.abs(x).max() * weights.sum(axis=(0, 1, 2)).max() + biases.max())
gap = np.abs(y - expected).max()
print(f"x {x.shape} -> y {y.shape}: Ho = ⌊(7 + 2 − 3)/2⌋ + 1 = {out_size(7, 3, 2, 1)}, "
      f"Wo = ⌊(6 + 2 − 3)/2⌋ + 1 = {out_size(6, 3, 2, 1)}")
checks("with channels, stride 2 and padding 1, Conv2d and the loops agree within float64 rounding",
       y.shape == (2, 4, 3, 3) and gap <= bound, f"largest difference {gap:.1e}, bound K·ε·Σ|xW| = {bound:.1e}")

# %% [markdown]
# Its backward is checked as lesson 2 taught: centred differences in float64, every weight, every bias
# and every input pixel (`tinyrl.gradcheck.check_module`). A convolution is linear in W, in b and in x,
# so the centred difference has no truncation error at all (f‴ = 0): what is left is rounding, about
# ε·|f|/h ≈ 10⁻¹⁰ in absolute terms for this f (a sum of 72 outputs times random weights), which is
# 10⁻⁹ to 10⁻⁸ relative to the smaller entries of dL/dW. A correct backward should then agree ten
# times better than tinyrl's tolerance of 10⁻⁶, at least.

# %%
errors = check_module(conv, x)
print("relative errors:", {name: f"{e:.1e}" for name, e in errors.items()})
checks("Conv2d's dL/dW, dL/db and dL/dx agree with centred differences to better than 1e-7 (linear: rounding only)",
       max(errors.values()) < 1e-7, f"largest {max(errors.values()):.1e}")

# %% [markdown]
# ## 2. The im2col picture
#
# Seven nested loops are slow in Python. tinyrl's `Conv2d` does the same arithmetic with one matrix
# product: write the patch under every output pixel as one row of a matrix (the "columns", as Caffe
# named it; CS231n's assignments do the same), flattened in the order (i, j, c), and the sum over
# i, j, c becomes a row times a column of W.reshape(K, C_out):
#
#     y.reshape(N·Ho·Wo, C_out) = im2col(x_pad) @ W.reshape(kh·kw·C_in, C_out) + b
#
# which is a Linear layer applied to every patch. Here is `im2col`, quoted from its file:

# %%
quote(im2col)

# %% [markdown]
# On a 4 × 5 image of the numbers 1 … 20 with a 3 × 3 kernel, there are 2 × 3 output pixels, so the
# columns matrix has 6 rows of 9 numbers. Row (h, w) is the patch whose top-left corner is (h, w). The
# numbers are shuffled: each still names its pixel, and the output is not the same everywhere (on a
# linear ramp such as 1, 2, 3, … in order, every patch would give the edge kernel the same answer).

# %%
grid = (np.random.default_rng(3).permutation(20) + 1.0).reshape(1, 4, 5, 1)     # (N, H, W, C) = (1, 4, 5, 1)
columns = im2col(grid, (3, 3), stride=1)                       # (N·Ho·Wo, kh·kw·C) = (6, 9)
print("columns =\n", columns.astype(int))
rows_are_patches = all(np.array_equal(columns[h * 3 + w], grid[0, h:h + 3, w:w + 3, 0].ravel())
                       for h in range(2) for w in range(3))
checks("row h·Wo + w of the columns is the 3 × 3 patch at (h, w), read row by row", rows_are_patches)
conv = Conv2d(1, 1, 3, rng=rng, dtype=np.float64)
conv.params["W"][:, :, 0, 0] = edge
conv.params["b"][:] = 0.0
product = columns @ conv.params["W"].reshape(9, 1)              # (6, 9) @ (9, 1) -> (6, 1)
print("columns @ W.reshape(9, 1) =", product.ravel(), "-> as a 2 × 3 image:\n", product.reshape(2, 3))
checks("columns @ W.reshape(K, C_out), reshaped to (Ho, Wo), is Conv2d's output",
       np.array_equal(product.reshape(2, 3), conv.forward(grid)[0, :, :, 0]))

# %% [markdown]
# Backward runs the same picture the other way. dL/dcolumns = dL/dy Wᵀ gives one gradient row per
# patch, and each of its numbers belongs to the pixel that row was read from; a pixel read by several
# patches collects the sum. That is `col2im_add`, one strided add per kernel offset:

# %%
quote(col2im_add)
reads = np.zeros_like(grid)
col2im_add(reads, np.ones_like(columns), (3, 3), stride=1)     # a gradient of 1 on every entry of the columns
print("how many patches read each pixel (col2im_add of ones):\n", reads[0, :, :, 0].astype(int))
checks("col2im_add of ones counts the patches that read each pixel: corners 1, the middle row's centre 6",
       reads[0, 0, 0, 0] == 1 and reads[0, 1, 2, 0] == 6 and reads.sum() == columns.size)

# %% [markdown]
# Why adding is right: im2col is a linear map that copies pixels, so its backward is its transpose,
# and the transpose of "copy pixel p into these entries" is "add those entries back into p". The
# defining property of a transpose, ⟨im2col(x), G⟩ = ⟨x, col2im_add(G)⟩ for every x and G, checked on
# random numbers (stride 2, 3 channels); the two sums add the same products in another order, so they
# agree up to rounding, about (number of products)·ε·Σ|x·G|.

# %%
xr = rng.standard_normal((2, 7, 8, 3))
G = rng.standard_normal(im2col(xr, (3, 3), 2).shape)
back = np.zeros_like(xr)
col2im_add(back, G, (3, 3), stride=2)
left, right = float(np.sum(im2col(xr, (3, 3), 2) * G)), float(np.sum(xr * back))
tolerance = G.size * EPS * float(np.sum(np.abs(im2col(xr, (3, 3), 2) * G)))
checks("⟨im2col(x), G⟩ = ⟨x, col2im_add(G)⟩: col2im_add is im2col's transpose",
       abs(left - right) <= tolerance, f"{left:.12f} vs {right:.12f}, tolerance {tolerance:.0e}")

# %%
plt = pyplot()
fig, axes = plt.subplots(1, 4, figsize=(15, 3.6), gridspec_kw={"width_ratios": [5, 9, 3, 5]})
colours = {0: "tab:red", 5: "tab:blue"}                        # row 0: patch at (0, 0); row 5: patch at (1, 2)
ax = axes[0]
ax.imshow(grid[0, :, :, 0], cmap="Greys", alpha=0.25)
for (h, w), value in np.ndenumerate(grid[0, :, :, 0]):
    ax.text(w, h, int(value), ha="center", va="center", fontsize=9)
for row, colour in colours.items():
    h, w = divmod(row, 3)
    ax.add_patch(plt.Rectangle((w - 0.45, h - 0.45), 2.9, 2.9, fill=False, ec=colour, lw=2))
ax.set_title("the image (4 × 5): two of its 3 × 3 patches", fontsize=9)
ax = axes[1]
ax.imshow(columns, cmap="Greys", alpha=0.25, aspect="auto")
for (r, k), value in np.ndenumerate(columns):
    ax.text(k, r, int(value), ha="center", va="center", fontsize=8)
for row, colour in colours.items():
    ax.add_patch(plt.Rectangle((-0.45, row - 0.45), 8.9, 0.9, fill=False, ec=colour, lw=2))
ax.set_yticks(range(6), [f"(h, w) = {divmod(r, 3)}" for r in range(6)], fontsize=7)
ax.set_xticks(range(9), [f"{i},{j}" for i in range(3) for j in range(3)], fontsize=7)
ax.set_xlabel("kernel offset i, j (c = 0)")
ax.set_title("im2col: one row per output pixel, (6, 9)", fontsize=9)
ax = axes[2]
ax.imshow(product, cmap="coolwarm", aspect="auto", vmin=-40, vmax=40)
for r, value in enumerate(product[:, 0]):
    ax.text(0, r, f"{value:g}", ha="center", va="center", fontsize=9,
            color=colours.get(r, "k"), fontweight="bold" if r in colours else "normal")
ax.set_xticks([])
ax.set_yticks([])
ax.set_title("columns @ W.reshape(9, 1)\n= y, one number per pixel", fontsize=9)
ax = axes[3]
ax.imshow(reads[0, :, :, 0], cmap="Greens", vmin=0, vmax=9)
for (h, w), value in np.ndenumerate(reads[0, :, :, 0]):
    ax.text(w, h, int(value), ha="center", va="center", fontsize=10)
ax.set_title("backward: col2im_add of ones\n= how many patches read each pixel", fontsize=9)
for ax in (axes[0], axes[3]):
    ax.set_xticks([])
    ax.set_yticks([])
fig.tight_layout()
figure(fig, "12_im2col.png")

# %% [markdown]
# One more thing the columns cost: memory. The matrix holds every pixel kh·kw times (nine times, for a
# 3 × 3 kernel). For a batch of 256 stacks of 84 × 84 frames through DrQ-v2's second layer (32 channels on
# 41 × 41) that is 448 MB, so `Conv2d` builds the columns of a few images at a time (`COLUMN_BYTES`),
# multiplies, and drops them; backward rebuilds them rather than keeping them.
#
# ## 3. Why frames are stacked
#
# `EnvSpec("Pendulum-v1", pixels=True, frame_size=32)` renders the pendulum (500 × 500 RGB), turns it
# to grayscale, shrinks it to 32 × 32 by area averaging (`tinyrl/envs/pixels.py`), and keeps the last 3
# frames on the channel axis, oldest first: an observation is (32, 32, 3) uint8. After a reset the
# stack holds the first frame three times (gymnasium's `FrameStackObservation`, padding "reset").

# %%
env = make_env(EnvSpec("Pendulum-v1", pixels=True, frame_size=32))
pendulum = env.unwrapped                                       # gymnasium's PendulumEnv: its state is (θ, θ̇)
obs, _ = env.reset(seed=0)
print(f"observation {obs.shape} {obs.dtype}, pixel values {obs.min()} … {obs.max()}")
checks("a pixel observation is 3 stacked 32 × 32 grayscale frames, uint8; after a reset all three are the first",
       obs.shape == (32, 32, 3) and obs.dtype == np.uint8
       and np.array_equal(obs[..., 0], obs[..., 1]) and np.array_equal(obs[..., 1], obs[..., 2]))
torques = np.random.default_rng(0).uniform(-2, 2, (12, 1)).astype(np.float32)
for torque in torques:
    obs, *_ = env.step(torque)
seen, full_view = obs.copy(), np.asarray(pendulum.render())    # what the agent sees, and what a person would
print(f"after 12 random torques: θ = {pendulum.state[0]:.2f} rad, θ̇ = {pendulum.state[1]:.2f} rad/s")

# %% [markdown]
# A single frame holds the angle, but not the angular velocity: the same picture is a pendulum on its
# way up and one on its way down. To show it, we put the pendulum in two states with the same angle and
# opposite velocities, θ = 2.5 rad and θ̇ = ±3 rad/s, and let the environment itself render the three
# frames before each. To arrive at (θ, θ̇) after three steps of zero torque, we start three steps
# earlier: gymnasium's Pendulum steps θ̇ ← θ̇ + (3g/2l) sin θ · dt, then θ ← θ + θ̇ · dt, and that
# step can be undone exactly (θ ← θ − θ̇ · dt, then θ̇ ← θ̇ − (3g/2l) sin θ · dt).

# %%
def stack_arriving_at(theta, omega, k=3):
    """The observation the pixel environment gives when its pendulum reaches (θ, θ̇) after k steps of zero
    torque: the state set k steps back (the step undone k times), then k real env.step calls."""
    env.reset(seed=0)
    gravity, dt = 3 * pendulum.g / (2 * pendulum.l), pendulum.dt
    state = (theta, omega)
    for _ in range(k):                                         # undo one step of the integrator
        earlier_theta = state[0] - state[1] * dt
        state = (earlier_theta, state[1] - gravity * np.sin(earlier_theta) * dt)
    pendulum.state = np.array(state)
    for _ in range(k):
        stacked, *_ = env.step(np.zeros(1, np.float32))
    return stacked, pendulum.state.copy()


rising, state_a = stack_arriving_at(2.5, 3.0)
falling, state_b = stack_arriving_at(2.5, -3.0)
print(f"state reached: {np.round(state_a, 12)} and {np.round(state_b, 12)}")
same_newest = int(np.sum(rising[..., 2] != falling[..., 2]))
differ_oldest = int(np.sum(rising[..., 0] != falling[..., 0]))
checks("both runs reach the same angle with opposite velocities",
       np.allclose(state_a, [2.5, 3.0], atol=1e-12) and np.allclose(state_b, [2.5, -3.0], atol=1e-12))
checks("their newest frames are identical: one frame cannot tell the two states apart",
       same_newest == 0, f"{same_newest} of 1024 pixels differ")
checks("their stacks are not: the oldest frames differ", differ_oldest > 10, f"{differ_oldest} pixels differ")
motion = rising[..., 2].astype(int) - rising[..., 0].astype(int)
print(f"newest − oldest frame of the rising stack: {np.sum(motion != 0)} pixels changed")

# %% [markdown]
# One more thing the picture shows: gymnasium draws the last torque as a curved arrow at the pivot, its
# size |u|, its direction the sign. So a single frame does show the last action (after the random
# torques above, the arrow is in the frame); with zero torque, as in the two stacks, there is none.
#
# **Question (two frames or three).** Would a stack of two frames be enough to act well? What does the
# third frame tell the critic that the second does not?

# %%
reveal(12, "two frames or three")

# %%
plt = pyplot()
fig, axes = plt.subplots(3, 4, figsize=(10, 7.6))
axes[0, 0].imshow(full_view)
axes[0, 0].set_title("the render (500 × 500 RGB)", fontsize=8)
for c in range(3):
    axes[0, c + 1].imshow(seen[..., c], cmap="gray", vmin=0, vmax=255)
    axes[0, c + 1].set_title(f"what the agent sees: frame t − {2 - c}" if c < 2 else "frame t (newest)", fontsize=8)
for r, (stack, label) in enumerate(((rising, "θ̇ = +3"), (falling, "θ̇ = −3")), start=1):
    for c in range(3):
        axes[r, c].imshow(stack[..., c], cmap="gray", vmin=0, vmax=255)
        axes[r, c].set_title(f"θ = 2.5, {label}: frame t − {2 - c}" if c < 2 else f"{label}: frame t", fontsize=8)
    axes[r, 3].imshow(stack[..., 2].astype(int) - stack[..., 0].astype(int), cmap="coolwarm", vmin=-120, vmax=120)
    axes[r, 3].set_title("frame t − frame t − 2 (motion)", fontsize=8)
for ax in axes.ravel():
    ax.set_xticks([])
    ax.set_yticks([])
fig.suptitle("Pendulum-v1 from pixels: one frame holds the angle, the stack of three the direction of the swing",
             fontsize=9)
fig.tight_layout()
figure(fig, "12_what_the_agent_sees.png")

# %% [markdown]
# Stacks are what the agent reads, but not what its replay buffer stores: consecutive stacks share two
# of their three frames, so `tinyrl/frame_buffer.py` keeps each frame once and rebuilds the stacks of a
# sampled batch (s and s′) from them.

# %%
frames_kept = FrameReplayBuffer((32, 32, 1), frame_stack=3, act_dim=1, capacity=10_000)
per_transition = frames_kept.nbytes / frames_kept.capacity
as_stacks = 2 * 32 * 32 * 3 + 4 + 4 + 1                        # s and s′ as uint8 stacks, action, reward, flag
print(f"bytes per transition: {per_transition:.0f} with each frame once, {as_stacks} storing both stacks")
checks("storing each frame once takes about a sixth of the memory of storing s and s′",
       5 < as_stacks / per_transition < 6.5, f"{as_stacks / per_transition:.2f}× less")

# %% [markdown]
# ## 4. What a random shift does to the critic
#
# A critic from pixels has a great many weights and, early in training, a replay buffer of only a few
# thousand frames: it can fit the exact pixels of those frames rather than what they show. Kostrikov,
# Yarats & Fergus (2020, "Image Augmentation Is All You Need: Regularizing Deep Reinforcement Learning
# from Pixels", DrQ, arXiv:2004.13649) found one augmentation enough to turn that around on DeepMind
# Control: pad each training image by a few pixels (repeating the edge) and crop it back at a random
# offset. `tinyrl.encoder.random_shift` does this with a fresh offset per image:

# %%
quote(random_shift)
frame = seen[None, :, :, 2:3].astype(np.float32) / 255         # the newest frame, scaled as sampled: (1, 32, 32, 1)
shift_rng = np.random.default_rng(SEED)
shifted_frames = random_shift(np.repeat(frame, 5, axis=0), 2, shift_rng)   # 5 draws of the pixel run's shift = 2
padded = np.pad(frame[0, :, :, 0], 2, mode="edge")
windows = {(dy, dx): padded[dy:dy + 32, dx:dx + 32] for dy in range(5) for dx in range(5)}
found = [[key for key, window in windows.items() if np.array_equal(window, s[:, :, 0])] for s in shifted_frames]
print("each shifted frame is the window of the edge-padded frame at offset:", [f[0] if f else None for f in found])
checks("each shifted frame is a 32 × 32 window of the frame padded by 2 (edge pixels repeated)", all(found))

# %% [markdown]
# A small, fast experiment. The critic needs to read the pendulum's angle from pixels, so fit just that:
# a regressor from one 32 × 32 frame to (cos θ, sin θ), built from tinyrl's pieces — a `PixelEncoder`
# (smaller than the pixel run's: 2 convolutions of 8 channels, then Linear → LayerNorm → tanh to 50
# features) and a `Linear` head — trained with Adam on 24 frames of random angles, and judged on 64
# other frames it never saw. The encoder learns through `PixelEncoder.learn(dL/dh)`, the very call the
# agents make. Once with the 24 frames as they are, once with a fresh random shift of up to 2 pixels at
# every step; the held-out frames are never shifted (nor are the frames an agent acts on). Two seeds in
# quick mode, five with `--full`.

# %%
pendulum.last_u = None                                         # no torque arrow in these frames


def frame_at(theta):
    """The 32 × 32 grayscale frame of the pendulum at angle θ, rendered by the environment."""
    pendulum.state = np.array([theta, 0.0])
    return to_frame(np.asarray(pendulum.render()), 32, grayscale=True)     # (32, 32, 1) uint8


angles = np.random.default_rng(100).uniform(-np.pi, np.pi, 24 + 64)
frames = np.stack([frame_at(a) for a in angles]).astype(np.float32) / 255  # (88, 32, 32, 1) in [0, 1]
targets = np.stack([np.cos(angles), np.sin(angles)], axis=1).astype(np.float32)    # (88, 2)
train_x, train_y, test_x, test_y = frames[:24], targets[:24], frames[24:], targets[24:]


def fit_angle(shift, seed, steps=300, lr=1e-3):
    """Fit encoder + head on the 24 frames (full batch, Adam) -> (training MSE, held-out MSE), both unshifted."""
    encoder = PixelEncoder((32, 32, 1), channels=8, layers=2, features=50, lr=lr, shift=0,
                           rng=np.random.default_rng([seed, 0]))
    head = Linear(50, 2, rng=np.random.default_rng([seed, 1]))
    head_opt, draws = Adam(head, lr=lr), np.random.default_rng([seed, 2])
    for _ in range(steps):
        x_in = random_shift(train_x, shift, draws) if shift else train_x
        h = encoder.net.forward(x_in)                          # h = f_ξ(x): (24, 50)
        _, grad_pred = mse_loss(head.forward(h), train_y)
        head.zero_grad()
        grad_h = head.backward(grad_pred)                      # dL/dh, what a critic hands its encoder
        head_opt.step()
        encoder.learn(grad_h)                                  # ξ ← Adam(ξ, dL/dh · ∂h/∂ξ)
    mse = [float(np.mean((head.forward(encoder.features(xs)) - ys) ** 2)) for xs, ys in
           ((train_x, train_y), (test_x, test_y))]
    return tuple(mse)


seeds = range(SEED, SEED + (5 if FULL else 2))
plain = np.array([fit_angle(0, s) for s in seeds])              # (seeds, 2): training, held-out MSE
with_shift = np.array([fit_angle(2, s) for s in seeds])
for s, a, b in zip(seeds, plain, with_shift):
    print(f"seed {s}: no shift: training MSE {a[0]:.5f}, held-out {a[1]:.4f}  |  "
          f"shift 2: training {b[0]:.5f}, held-out {b[1]:.4f}")
ratio = plain[:, 1] / with_shift[:, 1]
print(f"held-out MSE without / with the shift: {np.round(ratio, 1)}")
gap_plain, gap_shift = plain[:, 1] / plain[:, 0], with_shift[:, 1] / with_shift[:, 0]
print(f"held-out MSE / training MSE: no shift {np.round(gap_plain, 1)}, shift 2 {np.round(gap_shift, 1)}")
checks("without the shift the regressor memorises its 24 frames: held-out error over 30× its training error, "
       "every seed", np.all(gap_plain > 30), f"{np.round(gap_plain).astype(int).tolist()}×")
checks("with the shift the held-out error is lower than without, on average over the seeds",
       with_shift[:, 1].mean() < plain[:, 1].mean(),
       f"mean held-out MSE {with_shift[:, 1].mean():.4f} against {plain[:, 1].mean():.4f}")

# %% [markdown]
# What we measured, on this small problem: without the shift the regressor fits its 24 frames almost
# exactly and misses the held-out ones by far more; with the shift its training error is higher (it can
# no longer fit the exact pixels) and its held-out error lower. When this lesson was written (seeds 0–9,
# `--seed 0`, `--seed 2`, … `--seed 8`, on the Intel Xeon of `lessons/README.md`), the memorising held in
# all ten (held-out error 126× to 3,900× the training error) and the shift lowered the held-out error in
# all ten, but by very different amounts: from 1.09× (seed 4: 0.049 against 0.045) to 8× (seed 1), about
# 3.6× in the middle. So the lesson claims only what held for every seed — the memorising, and a lower
# held-out error on average. This is a regressor of the angle, not a critic; DrQ's evidence for critics
# is its paper's learning curves.
#
# **Question (what the shift hides).** What can the regressor without shifts use to fit its training
# frames that the one with shifts cannot, and why does that matter for frames it has not seen?

# %%
reveal(12, "what the shift hides")

# %%
plt = pyplot()
fig, axes = plt.subplots(1, 7, figsize=(15, 2.8), gridspec_kw={"width_ratios": [1] * 6 + [2.4]})
axes[0].imshow(frame[0, :, :, 0], cmap="gray", vmin=0, vmax=1)
axes[0].set_title("the frame", fontsize=8)
for k in range(5):
    axes[k + 1].imshow(shifted_frames[k, :, :, 0], cmap="gray", vmin=0, vmax=1)
    dy, dx = found[k][0]                                       # the window's corner in the padded frame
    axes[k + 1].set_title(f"moved {2 - dy:+d} down, {2 - dx:+d} right", fontsize=8)
for ax in axes[:6]:
    ax.set_xticks([])
    ax.set_yticks([])
ax = axes[6]
positions = np.arange(len(plain))
ax.semilogy(positions - 0.1, plain[:, 1], "o", color="tab:red", label="no shift: held-out")
ax.semilogy(positions - 0.1, plain[:, 0], "x", color="tab:red", label="no shift: training")
ax.semilogy(positions + 0.1, with_shift[:, 1], "o", color="tab:blue", label="shift 2: held-out")
ax.semilogy(positions + 0.1, with_shift[:, 0], "x", color="tab:blue", label="shift 2: training")
ax.set_xticks(positions, [f"seed {s}" for s in seeds], fontsize=8)
ax.set_ylabel("MSE of (cos θ, sin θ)", fontsize=8)
ax.set_title("24 training frames, 64 held out", fontsize=8)
ax.set_ylim(top=2.0)
ax.legend(fontsize=6, loc="upper center", ncol=2)
ax.grid(alpha=0.3, which="both")
fig.tight_layout()
figure(fig, "12_random_shift.png")

# %% [markdown]
# ### How tinyrl trains the encoder
#
# In an agent, the encoder f_ξ is shared by the actor and both critics, and it is trained the way
# DrQ-v2 trains it (Yarats, Fergus, Lazaric & Pinto 2021, "Mastering Visual Continuous Control: Improved
# Data-Augmented Reinforcement Learning", arXiv:2107.09645; its agent file is `drqv2.py` in the
# repository facebookresearch/drqv2):
#
# * **by the critics' loss only**: ∇_ξ of the critics' TD losses, carried through h;
# * **the actor reads h detached**: its loss −Q(h, μ(h)) never moves ξ;
# * **s′ goes through the same encoder, without a gradient** (there is no target encoder);
# * training batches are randomly shifted (s and s′ each with their own offsets); acting and evaluation
#   see the frames as they are.
#
# In `TD3.update` that is three lines, each marked "(box)" or commented where it stands. First, after
# sampling, the batch's stacks become features:

# %%
quote_between(TD3.update, "obs, next_obs = self.encoder.encode", "# [9]")
quote(PixelEncoder.encode)

# %% [markdown]
# `encode` runs s′ first and s second: each layer keeps the cache of its last forward, and only h must
# carry a gradient back. Second, each critic's backward also returns dL/dh, but only when the encoder
# learns (for a state run, `NoEncoder`, there is nothing to hand it):

# %%
quote_between(TD3.update, "dx1 = self.critic1.backward", "self.critic1_opt.step()")

# %% [markdown]
# Third, after both critics' steps, the encoder takes one Adam step on the sum of the two critics'
# dL/dh:

# %%
quote_between(TD3.update, "if self.encoder.learns:", 'self.counters["critic_updates"]')

# %% [markdown]
# And the actor? It reads the same `obs` (that is, h), and its backward is
# `self.actor.backward(da, input_grad=False)`: it stops at h, and nothing is handed to the encoder. In
# NumPy "detached" needs no special call; it is a gradient nobody passes on.
#
# **Question (why detach the actor).** Why not let the actor's loss train the encoder too? It would be
# one more line.

# %%
reveal(12, "why detach the actor")

# %% [markdown]
# ## 5. The trained pixel policy playing
#
# A TD3 agent trained from these 32 × 32 stacks alone, no state vector (`tinyrl train td3 --env
# Pendulum-v1 --env-set pixels=true`: the pixel preset, 100k env steps, 98 minutes on one busy core;
# the run's `config.json` has every setting) is committed at `results/td3-Pendulum-v1-pixels/`, as
# `policy.npz` with its evaluation `eval.json`: −167.8 ± 89.1 on 100 fresh episodes, where the
# state-based agents of lesson 7 reach about −160 and random torques −1,310.
# `tinyrl.load_policy` rebuilds its encoder and actor; `tinyrl.evaluate.eval_policy_path` makes the pixel
# environment its file describes and plays greedy episodes, episode i reset with seed + i.

# %%
PIXEL_RUN = REPO / "results" / "td3-Pendulum-v1-pixels"
POLICY_FILE, EVAL_FILE = PIXEL_RUN / "policy.npz", PIXEL_RUN / "eval.json"
HAVE_POLICY = POLICY_FILE.exists() and EVAL_FILE.exists()
if not HAVE_POLICY:
    print("NOT THERE YET: the committed pixel policy, results/td3-Pendulum-v1-pixels/policy.npz with its "
          "eval.json, is not in this checkout. This section is skipped: nothing below is a result, and "
          "no check is made in its place.")
else:
    policy = load_policy(POLICY_FILE)
    meta = policy.meta
    print(f"algorithm {meta['algo']}, environment {meta['env']}, saved at step {meta.get('step')}; "
          f"it reads frames {policy.encoder.obs_shape} through its encoder {meta.get('encoder')}")
    checks("the committed policy reads 32 × 32 stacks of 3 grayscale frames through its own encoder",
           policy.encoder is not None and tuple(policy.encoder.obs_shape) == (32, 32, 3))

# %% [markdown]
# Its returns, re-played here and compared with `eval.json`. As in lesson 11, a machine whose numeric
# path made (or reproduced) the file must give every episode back to the last digit; anywhere else we
# compare single forward passes, the actions at the states the file recorded (its `probes`). And for
# scale, uniformly random torques on the same seeds.

# %%
if HAVE_POLICY:
    committed = json.loads(EVAL_FILE.read_text())
    episodes = committed["episodes"] if FULL else 2
    result, _ = eval_policy_path(POLICY_FILE, None, episodes=episodes, seed=committed["seed"])
    print("returns now:        ", np.round(result.returns, 3))
    print("returns in the file:", np.round(committed["returns"][:episodes], 3))
    print(f"the file's mean over {committed['episodes']} episodes: {committed['mean']:.1f} ± {committed['std']:.1f}; "
          f"this machine: {describe(fingerprint())}")
    if same_path_as(committed):
        matches = np.isclose(result.returns, committed["returns"][:episodes], atol=1e-3)
        checks("this machine's numeric path made or reproduced the file: every episode matches to 3 decimals",
               matches.all(), f"{matches.sum()} of {episodes}")
    elif committed.get("probes"):
        frames_shape = policy.encoder.obs_shape
        probe_frames = [np.array(p["obs"], np.float32).reshape(frames_shape).astype(np.uint8)
                        for p in committed["probes"]]                    # each probe's stack, as the env gave it
        gaps = [np.max(np.abs(policy(frames) - np.array(p["action"])))
                for frames, p in zip(probe_frames, committed["probes"])]
        checks("another numeric path: the actions on the recorded states match within 1e-3",
               max(gaps) <= 1e-3, f"largest difference {max(gaps):.2g}")
    random_env = make_env(policy_env(policy))
    random_draws = np.random.default_rng(0)
    random_returns = []
    for i in range(episodes):
        _, _ = random_env.reset(seed=committed["seed"] + i)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = random_env.step(random_draws.uniform(-2, 2, 1).astype(np.float32))
            total, done = total + reward, terminated or truncated
        random_returns.append(total)
    print(f"uniformly random torques on the same seeds: {np.round(random_returns, 1)}")
    checks("the pixel policy earns more than random torques on the same episodes",
           result.returns.mean() > np.mean(random_returns),
           f"{result.returns.mean():.1f} against {np.mean(random_returns):.1f}")
else:
    print("skipped: no committed pixel policy yet (see above)")

# %% [markdown]
# What it sees while it plays: one greedy episode, the render a person would watch above, the agent's
# newest 32 × 32 frame below.

# %%
if HAVE_POLICY:
    play_env = make_env(policy_env(policy))
    obs, _ = play_env.reset(seed=committed["seed"])
    shown_at, renders, agent_frames, t, done = (0, 20, 40, 60, 100, 199), [], [], 0, False
    while not done:
        if t in shown_at:
            renders.append(np.asarray(play_env.unwrapped.render()))
            agent_frames.append(obs[..., -1])
        obs, _, terminated, truncated, _ = play_env.step(policy(obs))
        t, done = t + 1, terminated or truncated
    plt = pyplot()
    fig, axes = plt.subplots(2, len(renders), figsize=(2 * len(renders), 4.2))
    for k, (render, small) in enumerate(zip(renders, agent_frames)):
        axes[0, k].imshow(render)
        axes[0, k].set_title(f"step {shown_at[k]}", fontsize=8)
        axes[1, k].imshow(small, cmap="gray", vmin=0, vmax=255)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("the committed TD3 pixel policy: the render (top) and the agent's newest frame (bottom)", fontsize=9)
    fig.tight_layout()
    figure(fig, "12_pixel_policy_playing.png")
else:
    print("skipped: no committed pixel policy yet (see above)")

# %% [markdown]
# ### The walker from pixels: what a frame must show
#
# The same agent and encoder on BipedalWalker-v3 (`tinyrl train td3 --env BipedalWalker-v3 --env-set
# pixels=true`) first needs a crop: the camera keeps the hull a fifth of the way across a 600 × 400
# render, so squeezed whole the walker would be a few pixels of a 32 × 32 frame. The preset keeps rows
# 40–85 % and columns 0–40 % (`EnvSpec.crop`), where the walker fills the frame
# (`results/td3-BipedalWalker-v3-pixels/what_the_agent_sees.png`). With a frame every env step, trained for
# 312k env steps (85 minutes), it learned to stand until the time limit, not to walk: −84.8 on 100 fresh
# episodes, where random actions score −98 and the state-based TD3 walks past 290 by 140k. Measured with the
# state policy walking (`results/frame_motion.py`): in the crop the sky never changes, and away from the
# walker only the ground's bumpy edge moves, by 3.65 gray levels between the oldest and newest of three
# frames. The reward pays for forward speed, and the frames barely show it.
#
# The fix was the one DrQ-v2 uses everywhere: **repeat each action twice** (`--env-set action_repeat=2`,
# now in the preset). The same three frames then span 4 env steps, and the edge moves 6.61 gray levels
# across them; a walk is 800 decisions instead of 1,600, and a core-hour covered 1.3× the env steps. Trained
# for 93 minutes (454k env steps), it walks: its 5-episode evaluations passed 100 at 250k env steps and 180
# at 350k (`results/td3-BipedalWalker-v3-pixels/curve-vs-state.png`).
#
# **Question (what a frame must show).** Which entries of the walker's 24-number state can you read
# from three stacked frames of the crop, and which not at all? Besides the repeat, what else would put the
# walker's speed into the pixels?

# %%
reveal(12, "what a frame must show")

# %% [markdown]
# ## Exercise: im2col for a stride s
#
# Write `image_to_columns(x, kernel, stride)`, in place of the `raise` below: the matrix whose row
# (n, h, w), numbered n·Ho·Wo + h·Wo + w, is the patch x[n, s·h : s·h + kh, s·w : s·w + kw, :] flattened
# in the order (i, j, c), with Ho = ⌊(H − kh)/s⌋ + 1 and Wo alike (no padding: pad first if you want
# it). Loops are fine; so is a strided view. The checker compares it with a loop of its own on images
# with several channels and on strides 1, 2 and 3, including sizes where the last window does not fit,
# and checks that your columns times W.reshape(K, C_out) is `Conv2d`'s output. It is also run on two
# other correct ways of writing it and on four typical mistakes (`lessons/solutions/12_seeing.py`).

# %%
@exercise(12)                    # with --solutions: the reference solution from lessons/solutions/
def image_to_columns(x, kernel, stride):
    """The patches of x as rows: (n, H, W, C) -> (n·Ho·Wo, kh·kw·C), kernel = (kh, kw), stride s."""
    raise NotImplementedError(
        "write image_to_columns(x, kernel, stride): x is (n, H, W, C), kernel = (kh, kw), stride = s ≥ 1; "
        "return the (n·Ho·Wo, kh·kw·C) array whose row n·Ho·Wo + h·Wo + w is x[n, s·h : s·h + kh, "
        "s·w : s·w + kw, :].ravel(), with Ho = (H − kh) // s + 1 and Wo = (W − kw) // s + 1")


# %%
def check_image_to_columns(fn):
    """None if fn builds the columns of every case exactly and they reproduce Conv2d, else what is wrong.

    Tolerances from the arithmetic: im2col only copies numbers, so a right answer returns the very same
    float64 values and is compared exactly (the inputs are distinct random numbers, so a value from the
    wrong pixel can never match by chance). The product columns @ W adds K = kh·kw·C products; Conv2d
    adds the same products, possibly in another order (another memory layout, another BLAS kernel), so
    the two may differ by at most about K·ε·Σ|x·W|: bounded here by K·ε·max|x|·max Σ|W|, ≈ 1e-14."""
    cases = [((2, 7, 8, 3), (3, 3), 2),      # windows at 0, 2, 4: the last row and column of pixels unused
             ((1, 6, 9, 2), (2, 3), 3),      # a kernel that is not square, a stride of 3
             ((1, 5, 5, 2), (3, 3), 1)]      # stride 1: every window
    rng = np.random.default_rng(12)
    for shape, (kh, kw), s in cases:
        x = rng.standard_normal(shape)
        n, height, width, c = shape
        ho, wo = (height - kh) // s + 1, (width - kw) // s + 1
        expected = np.array([x[i, s * h:s * h + kh, s * w:s * w + kw, :].ravel()
                             for i in range(n) for h in range(ho) for w in range(wo)])    # (n·Ho·Wo, kh·kw·C)
        where = f"x of shape {shape}, kernel {(kh, kw)}, stride {s}"
        got = np.asarray(fn(x.copy(), (kh, kw), s))
        if got.shape != expected.shape:
            return (f"{where}: your columns have shape {got.shape}, expected {expected.shape} "
                    f"(n·Ho·Wo = {n}·{ho}·{wo} rows of kh·kw·C = {kh * kw * c}; Ho = (H − kh) // s + 1)")
        if got.dtype != x.dtype:
            return f"{where}: your columns are {got.dtype}; keep x's dtype ({x.dtype}): im2col only copies"
        if not np.array_equal(got, expected):
            row = int(np.argmax(np.any(got != expected, axis=1)))
            i, (h, w) = row // (ho * wo), divmod(row % (ho * wo), wo)
            patch = x[i, s * h:s * h + kh, s * w:s * w + kw, :]                 # (kh, kw, C)
            hint = ("; yours holds the right numbers in the order (c, i, j)"
                    if np.array_equal(got[row], patch.transpose(2, 0, 1).ravel()) else
                    "; yours holds the patch with its two spatial axes swapped"
                    if kh == kw and np.array_equal(got[row], patch.transpose(1, 0, 2).ravel()) else "")
            return (f"{where}: row {row} (image {i}, output pixel (h, w) = ({h}, {w})) should be "
                    f"x[{i}, {s * h}:{s * h + kh}, {s * w}:{s * w + kw}, :].ravel(), in the order (i, j, c){hint}")
        conv = Conv2d(c, 4, (kh, kw), stride=s, rng=rng, dtype=np.float64)
        W = conv.params["W"]
        product = (got @ W.reshape(-1, 4) + conv.params["b"]).reshape(n, ho, wo, 4)
        bound = kh * kw * c * EPS * (np.abs(x).max() * np.abs(W).sum(axis=(0, 1, 2)).max() + 1.0)
        if not np.abs(product - conv.forward(x)).max() <= bound:
            return f"{where}: columns @ W.reshape(K, C_out) + b is not Conv2d's output"
    return None


ref = reference(12)              # lessons/solutions/12_seeing.py
try_exercise(checks, "im2col for a stride s", check_image_to_columns, image_to_columns,
             wrong_answer=[ref.image_to_columns_ignoring_the_stride, ref.image_to_columns_channels_first,
                           ref.image_to_columns_one_window_short, ref.image_to_columns_transposed_patch],
             also_right=[ref.image_to_columns_by_offsets, ref.image_to_columns_by_windows])

# %%
checks.verdict()
