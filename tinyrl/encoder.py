"""The seam between what an agent observes and what its networks read: h = f_ξ(s).

With a state vector there is nothing to learn: ``NoEncoder`` hands the networks s itself (h = s), and
the agents run exactly as their pseudocode. With pixels (``EnvSpec(pixels=True)``) s is a stack of k
frames, (H, W, k·C) in [0, 1], and ``PixelEncoder`` turns it into a short feature vector

    h = f_ξ(s) = tanh(LayerNorm(Flatten(conv_L(… conv_1(s))) W + b))        (N, H, W, k·C) -> (N, F)

that the actor and the critics take in place of s: the agents' networks are unchanged MLPs of width F.
The convolutions are DrQ-v2's (four 3×3 of 32 channels, the first with stride 2: Yarats, Fergus,
Lazaric & Pinto 2021, "Mastering Visual Continuous Control: Improved Data-Augmented Reinforcement
Learning", arXiv:2107.09645), the trunk Linear → LayerNorm → tanh to F = 50 features is SAC-AE's
(Yarats et al. 2019, arXiv:1910.01741, section 6); ``tinyrl.conv`` has the layers.

How ξ is trained — the recipe of DrQ-v2 (its agent file, facebookresearch/drqv2 ``drqv2.py``):

  * **by the critics' loss only.** One encoder, shared; its gradient is the critics' TD loss carried
    through h: ∇_ξ Σ_i N⁻¹ Σ (y − Q_i(h, a))², with dL/dh from the critics' backward (``learn``). The
    TD error is the signal that says which parts of the image matter for the value of an action.
  * **the actor reads h detached:** its loss −Q(h, μ(h)) does not move ξ. The actor would otherwise
    pull the features towards whatever makes the critic's current estimate look good, a moving target
    that SAC-AE found destabilising (its section 5); the critic's features serve the actor as they are.
    In NumPy "detached" is the default: the actor's backward simply stops at h.
  * **s′ goes through the same online encoder, without a gradient** (no target encoder: DrQ-v2 has
    none; the target networks after it still move by Polyak averaging).
  * **random shifts** (Kostrikov, Yarats & Fergus 2020, "Image Augmentation Is All You Need", DrQ,
    arXiv:2004.13649): every training image is padded by ``shift`` pixels (edge pixels repeated) and
    cropped back to H × W at a random offset, a fresh one per image, for s and s′ independently. The
    critic must give nearby shifted images the same value, which keeps it from fitting the exact
    pixels of a small replay buffer; DrQ found it the difference between learning and not on DeepMind
    Control from pixels. Acting and greedy evaluation see the frames unshifted.

The contract an agent relies on (``tinyrl.contracts.Encoder``):
    encode(obs, next_obs)  -> (h, h′)     training batches; h's layers keep their cache for ``learn``
    features(obs)          -> h           acting and evaluation: no shift, eval mode
    learn(dL/dh)                          one optimiser step of ξ on the gradient of the critics' losses
    learns                                False for ``NoEncoder``: the agents then ask no dL/dh at all
    net, opt                              saved and restored with the agent (``nets["encoder"]``)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import DTypeLike

from .conv import conv_encoder, feature_dim
from .nn import DTYPE, LayerNorm, Linear, Sequential, Tanh
from .optim import Adam


class NoEncoder:
    """h = s: a state vector is what the networks read. Draws nothing, learns nothing, costs nothing."""

    learns = False

    def encode(self, obs: np.ndarray, next_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return obs, next_obs

    def features(self, obs: np.ndarray) -> np.ndarray:
        return obs

    def learn(self, grad_h: np.ndarray) -> None:
        raise RuntimeError("NoEncoder has no parameters: an agent without an encoder asks for no dL/dh")


def random_shift(x: np.ndarray, shift: int, rng: np.random.Generator) -> np.ndarray:
    """Each image moved by a random whole number of pixels in [−shift, shift] along each axis, the
    border filled by repeating the edge pixels (DrQ's pad-and-crop).   (N, H, W, C) -> (N, H, W, C)

    x_pad = x padded by ``shift`` on every side (mode "edge"); image n is the window of x_pad starting at
    (dy_n, dx_n), dy_n, dx_n uniform in {0, …, 2·shift}: one gather of N·H·W·C values."""
    n, h, w, _ = x.shape
    x_pad = np.pad(x, ((0, 0), (shift, shift), (shift, shift), (0, 0)), mode="edge")
    dy, dx = rng.integers(0, 2 * shift + 1, size=(2, n))                     # (N,) offsets of each window
    rows = dy[:, None] + np.arange(h)                                          # (N, H)
    cols = dx[:, None] + np.arange(w)                                          # (N, W)
    return x_pad[np.arange(n)[:, None, None], rows[:, :, None], cols[:, None, :]]   # (N, H, W, C)


class PixelEncoder:
    """f_ξ: stacked frames (N, H, W, k·C) in [0, 1] -> features (N, F); the module docstring says how it learns.

    obs_shape      (H, W, k·C) of one observation
    channels, layers, first_stride   the convolutions (``tinyrl.conv.conv_encoder``; kernel 3, no padding)
    features       F, the width of h after the trunk Linear → LayerNorm → tanh
    lr             Adam's learning rate for ξ (DrQ-v2: the critic's)
    shift          the random shift's reach in pixels (0: none); DrQ's 4 on 84 × 84 frames
    rng            the generator of the initial weights; ``shift_rng`` draws the shifts (None: the agent's,
                   set when it is plugged in)
    """

    learns = True

    def __init__(self, obs_shape: tuple[int, int, int], channels: int = 32, layers: int = 4, first_stride: int = 2,
                 features: int = 50, lr: float = 1e-4, shift: int = 4, rng: np.random.Generator | None = None,
                 shift_rng: np.random.Generator | None = None, dtype: DTypeLike = DTYPE) -> None:
        rng = rng if rng is not None else np.random.default_rng()
        self.obs_shape = tuple(int(d) for d in obs_shape)
        self.arch = dict(channels=channels, layers=layers, first_stride=first_stride, features=features)
        self.shift, self.shift_rng = int(shift), shift_rng
        conv = conv_encoder(self.obs_shape[2], channels, layers, first_stride=first_stride, rng=rng, dtype=dtype)
        flat = feature_dim(conv, self.obs_shape)                 # e.g. 35·35·32 = 39200 on 84 × 84
        self.net = Sequential([*conv.layers, Linear(flat, features, rng=rng, dtype=dtype),
                               LayerNorm(features, dtype=dtype), Tanh()])
        self.opt = Adam(self.net, lr=lr)
        self.out_dim = features

    def describe(self) -> dict[str, Any]:
        """What rebuilds this encoder's shape (a policy file records it): obs_shape and the architecture."""
        return {"obs_shape": list(self.obs_shape), **self.arch}

    def check(self, obs: np.ndarray) -> None:
        if obs.shape[1:] != self.obs_shape:
            raise ValueError(f"the pixel encoder takes observations of shape {self.obs_shape}, got {obs.shape[1:]}")

    def encode(self, obs: np.ndarray, next_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """h = f_ξ(shift(s)), h′ = f_ξ(shift(s′)) of a training batch.   (N, H, W, k·C) ×2 -> (N, F) ×2

        CRUCIAL: s′ goes first. Each layer caches its last input for backward, and ``learn`` needs the
        cache of s (h carries the gradient; h′ is a target, no gradient flows through it)."""
        self.check(obs)
        self.net.train()
        rng = self.shift_rng
        if not self.shift:
            shift = lambda x: x                                   # noqa: E731  (no augmentation)
        elif rng is None:                           # an unseeded draw here would make runs unrepeatable
            raise ValueError("the pixel encoder's random shifts draw from shift_rng, which is not set: plug the "
                             "encoder into an agent (Agent.use_encoder gives it the agent's generator) or pass one")
        else:
            shift = lambda x: random_shift(x, self.shift, rng)    # noqa: E731
        h_next = self.net.forward(shift(next_obs))
        h = self.net.forward(shift(obs))                         # cached for learn()
        return h, h_next

    def features(self, obs: np.ndarray) -> np.ndarray:
        """h = f_ξ(s), unshifted: what acting and greedy evaluation read.   (N, H, W, k·C) -> (N, F)"""
        self.check(obs)
        return self.net.forward(obs)

    def learn(self, grad_h: np.ndarray) -> None:
        """ξ ← Adam(ξ, dL/dξ), dL/dξ = (dL/dh)(∂h/∂ξ) through the batch ``encode`` saw last.   grad_h: (N, F)"""
        self.net.zero_grad()
        self.net.backward(grad_h, input_grad=False)              # nobody needs dL/d(image)
        self.opt.step()


def make_encoder(obs_shape: tuple[int, ...], cfg, seed: int, shift_rng: np.random.Generator | None = None,
                 dtype: DTypeLike = DTYPE) -> PixelEncoder:
    """The encoder an agent's settings (``AgentConfig.encoder_*``) ask for, for image observations of
    ``obs_shape``. Its weights draw from a generator of their own, seeded from the run's seed, so the
    agent's networks start as they would without it; the shifts draw from ``shift_rng``, or, None, from
    the generator of the agent it is plugged into (``Agent.use_encoder``)."""
    if len(obs_shape) != 3:
        raise ValueError(f"a pixel encoder reads images (H, W, C); the observation has shape {tuple(obs_shape)}")
    lr = cfg.critic_lr if cfg.encoder_lr is None else cfg.encoder_lr
    h, w, c = obs_shape
    return PixelEncoder((h, w, c), channels=cfg.encoder_channels, layers=cfg.encoder_layers,
                        features=cfg.encoder_features, lr=lr, shift=cfg.random_shift,
                        rng=np.random.default_rng([seed, 2]), shift_rng=shift_rng, dtype=dtype)
