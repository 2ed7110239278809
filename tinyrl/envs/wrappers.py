"""Wrappers an ``EnvSpec`` puts around a gymnasium environment (gymnasium's own where they exist).

Pixel observations (``EnvSpec(pixels=True)``, all made by ``pixel_wrappers``): ``PixelObservation``
replaces the state by the rendered frame, cropped, grayscale and resized (``tinyrl.envs.pixels``); gymnasium's
``FrameStackObservation`` keeps the last k frames (after a reset, the first frame k times); gymnasium's
``TransformObservation`` lays them on the channel axis, (k, H, W, C) -> (H, W, k·C), oldest first, the
layout ``tinyrl.conv`` and ``tinyrl.frame_buffer`` use. uint8 all the way.

``ActionRepeat`` applies each action k times (``EnvSpec.action_repeat``), for training and evaluation.

Training-only wrappers change what the agent learns from, never what is measured: ``EnvSpec.make_env``
adds them only with ``training=True``, so evaluation, recording and baselines always see the
environment's own rewards. Each keeps the unshaped reward in ``info[UNSHAPED_REWARD]``, which the runner
adds up into the returns it logs.

This module imports gymnasium, so only ``make_env`` imports it, inside the function.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .pixels import to_frame
from .runner import UNSHAPED_REWARD


class RewardFloor(gym.Wrapper):
    """Training-only reward shaping: r̃ = max(r, reward_min).

    BipedalWalker's fall costs −100, about as much as a whole walk earns; with that penalty two of five
    TD3 seeds learned to stand still (results/sweep-td3-BipedalWalker-v3, README). Floored at −10, a fall
    still ends the episode (no more reward), but one bad step no longer outweighs everything learned.
    With ``ActionRepeat`` inside it, the floor is of an agent step's summed reward, max(r₁ + … + r_k, reward_min).
    """

    def __init__(self, env: gym.Env, reward_min: float) -> None:
        super().__init__(env)
        self.reward_min = float(reward_min)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        info[UNSHAPED_REWARD] = float(reward)
        return obs, max(float(reward), self.reward_min), terminated, truncated, info


class ActionRepeat(gym.Wrapper):
    """One agent step is ``repeat`` environment steps with the same action: r = r₁ + … + r_k, and the step
    ends early when the episode does (terminated or truncated), so a fall or a time limit is never stepped
    past. The observation and info are the last step's. Made by ``make_env`` for ``EnvSpec.action_repeat``,
    inside the pixel wrappers, so only the last of the k steps is rendered."""

    def __init__(self, env: gym.Env, repeat: int) -> None:
        super().__init__(env)
        if int(repeat) < 1:
            raise ValueError(f"action_repeat must be at least 1, got {repeat}")
        self.repeat = int(repeat)

    def step(self, action):
        total = 0.0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class PixelObservation(gym.ObservationWrapper):
    """The observation is the rendered frame, s = to_frame(env.render(), crop): the crop (None: all of it)
    resized to (size, size, C) uint8, C = 1 (grayscale) or 3. The environment must be made with
    render_mode="rgb_array".

    Gymnasium's ``AddRenderObservation`` does the rendering part, but it learns the frame's shape by
    resetting (unseeded) and rendering in its constructor, and the runner makes a new environment for
    every Box2D episode (``runner.reset_keeps_state``). Here the shape is known without rendering: the
    frame is resized to ``size`` anyway, so one wrapper renders, crops, converts and resizes.

    Rendering can have state of its own: BipedalWalker's ``render`` moves its lidar drawing on at each
    call, so whoever else renders the environment (a video recorder) changes the frames the agent sees.
    """

    def __init__(self, env: gym.Env, size: int, grayscale: bool,
                 crop: tuple[float, float, float, float] | None = None) -> None:
        super().__init__(env)
        if env.render_mode != "rgb_array":
            raise ValueError(f"pixel observations need render_mode='rgb_array', the env has {env.render_mode!r}")
        self.size, self.grayscale, self.crop = int(size), bool(grayscale), crop
        self.observation_space = spaces.Box(0, 255, (self.size, self.size, 1 if grayscale else 3), np.uint8)

    def observation(self, observation) -> np.ndarray:
        return to_frame(np.asarray(self.env.render()), self.size, self.grayscale, self.crop)   # (H, W, 3) uint8 in


def pixel_wrappers(env: gym.Env, size: int, grayscale: bool, frame_stack: int,
                   crop: tuple[float, float, float, float] | None = None) -> gym.Env:
    """env -> observations (size, size, frame_stack·C) uint8: the last frame_stack frames, oldest first,
    each the ``crop`` of the rendered frame (None: all of it)."""
    from gymnasium.wrappers import FrameStackObservation, TransformObservation

    env = PixelObservation(env, size, grayscale, crop)
    channels = 1 if grayscale else 3
    env = FrameStackObservation(env, frame_stack, padding_type="reset")        # (k, H, W, C), oldest first
    stacked = spaces.Box(0, 255, (size, size, frame_stack * channels), np.uint8)
    return TransformObservation(env, lambda frames: np.concatenate(list(frames), axis=-1), stacked)   # (H, W, k·C)
