"""Render a trained policy to an animated GIF or a PNG strip of frames, without a display.

    from tinyrl.record import record
    record("results/td3-BipedalWalker-v3", "walker.gif")                    # one episode, greedy
    record("results/td3-BipedalWalker-v3", "walker.png", max_steps=400)     # a strip of 8 frames

    tinyrl record results/td3-BipedalWalker-v3 --out walker.gif [--episodes 1] [--seed 0]

The environment is made with ``render_mode="rgb_array"``: Box2D (BipedalWalker) and the classic-control
tasks draw into an array with pygame and need no display; MuJoCo tasks (FetchReach) render off-screen
through EGL, so ``MUJOCO_GL=egl`` is set (unless already set) before the environment is made. Pillow,
which matplotlib already installs, writes the files; it is imported here only.

Episode i is reset with seed + i and the policy acts greedily (no noise), as in ``tinyrl eval``.
"""

from __future__ import annotations

import math
import os
from numbers import Integral, Real
from pathlib import Path

import numpy as np

from .errors import TinyRLError
from .evaluate import MAX_EPISODES, policy_env

STRIP_FRAMES = 8
"""How many evenly spaced frames a PNG strip shows."""

MAX_SCALE = 4.0
"""Largest ``scale``: a 600 × 400 walker frame becomes 2400 × 1600 (11.5 MB). ``--scale 1000`` asked the
resize for 500,000² pixels (750 GB) and the kernel killed the process."""

FPS_RANGE = (0.01, 1000.0)
"""Allowed ``fps``: a GIF frame shows for whole hundredths of a second, at most 655.35 s, so 0.01 fps
(100 s a frame) is about the slowest a GIF can say; above 50 fps every frame shows for 20 ms anyway."""

MAX_EVERY = 1000
"""Largest ``every``: a BipedalWalker episode is at most 1,601 frames, so beyond this an episode
keeps one or two."""

MAX_FRAME_BYTES = 1 << 30
"""The kept frames (scaled, uint8) may hold at most this many bytes (1 GiB); more is a TinyRLError
saying how to keep fewer, instead of the kernel killing the process. Pillow holds about a third as
much again while it writes a GIF (one palette byte per pixel)."""


def record(policy_or_run, out, episodes: int = 1, seed: int = 0, fps: float | None = None,
           env_id: str | None = None, max_steps: int | None = None, every: int = 1, scale: float = 1.0) -> Path:
    """Run ``episodes`` greedy episodes of a policy and write what they look like to ``out``.

    policy_or_run  a run folder, a results folder, a policy .npz, or a loaded ``tinyrl.policy.Policy``
    out            ``.gif``: every kept frame, animated;  ``.png``: a strip of STRIP_FRAMES evenly
                   spaced frames, side by side
    episodes       episodes to record, one after the other (episode i reset with seed + i)
    fps            GIF frames per second; default: the environment's render_fps / (every · action_repeat),
                   real time (a frame is rendered once per action, ``action_repeat`` env steps)
    env_id         environment id; default: the one the policy was trained on
    max_steps      stop each episode after this many steps (default: at its end or time limit)
    every          keep every ``every``-th frame (a smaller GIF; BipedalWalker episodes last up to 1,600 steps)
    scale          resize each frame by this factor (e.g. 0.5)

    Ranges: episodes in [1, MAX_EPISODES], every in [1, MAX_EVERY], scale in (0, MAX_SCALE], fps in
    FPS_RANGE, max_steps ≥ 1; all checked before the environment is made. Memory: only the kept frames
    are held, each resized as soon as it is rendered (``_episode_frames``), at most MAX_FRAME_BYTES.
    ``out`` is replaced atomically (``tinyrl.checkpoint.atomic_write``): a failed write (a full disk)
    leaves the old file as it was and no temporary file.

    Returns the path written. Bad input (unknown suffix, a value out of its range, missing policy, a
    policy for another environment, a renderer that cannot start, too many frames) is a ``TinyRLError``.
    """
    from .envs import make_env
    from .policy import Policy, load_policy

    out = Path(out)
    kind = out.suffix.lower()
    if kind not in (".gif", ".png"):
        raise TinyRLError(f"record writes .gif (animation) or .png (a strip of frames), not '{out.suffix or out.name}'")
    def whole(x, low, high=math.inf):
        return isinstance(x, Integral) and not isinstance(x, bool) and low <= x <= high

    def number(x, low, high):
        return isinstance(x, Real) and not isinstance(x, bool) and low <= x <= high      # NaN fails both

    low_fps, high_fps = FPS_RANGE
    for flag, value, ok, allowed in (
            ("--episodes", episodes, whole(episodes, 1, MAX_EPISODES), f"an integer in [1, {MAX_EPISODES}]"),
            ("--every", every, whole(every, 1, MAX_EVERY), f"an integer in [1, {MAX_EVERY}]"),
            ("--scale", scale, number(scale, 0, MAX_SCALE) and scale > 0, f"a number in (0, {MAX_SCALE:g}]"),
            ("--fps", fps, fps is None or number(fps, low_fps, high_fps), f"a number in [{low_fps:g}, {high_fps:g}]"),
            ("--max-steps", max_steps, max_steps is None or whole(max_steps, 1), "an integer ≥ 1")):
        if not ok:
            raise TinyRLError(f"{flag} {value}: it must be {allowed}")
    policy = policy_or_run if isinstance(policy_or_run, Policy) else load_policy(policy_or_run)
    spec = policy_env(policy, env_id)
    env_id = spec.id
    os.environ.setdefault("MUJOCO_GL", "egl")      # MuJoCo off-screen rendering; read when the renderer starts
    env = make_env(spec, render_mode="rgb_array")
    try:
        policy.check_env(env, env_id)
        frames = _episode_frames(env, policy, int(episodes), int(seed), max_steps, int(every), float(scale),
                                 thin_to=8 * STRIP_FRAMES if kind == ".png" else None)
        render_fps = float(env.metadata.get("render_fps") or 30)
    finally:
        env.close()
    fps = fps if fps is not None else render_fps / (int(every) * spec.action_repeat)
    _write(frames, out, kind, fps)
    return out


def gif_frame_ms(fps: float) -> int:
    """A GIF frame's display time for ``fps``: whole hundredths of a second, at least 2 (20 ms), at most
    65,535 (the format's 16-bit field)."""
    return 10 * min(65535, max(2, round(100 / fps)))


def _episode_frames(env, policy, episodes: int, seed: int, max_steps: int | None, every: int = 1,
                    scale: float = 1.0, thin_to: int | None = None) -> list[np.ndarray]:
    """Every ``every``-th frame of the episodes in a row, each (round(H·scale), round(W·scale), 3) uint8.

    An episode's frames are its first state, then one after every step; frame n of all of them is kept
    when n % every == 0 (``frames[::every]`` of the whole sequence). A frame not kept is never rendered,
    and a kept one is resized as soon as it is rendered, so what is held is what the output needs: the
    raw 1.6 GB of four Pendulum episodes at scale 1 is never in memory at once. Kept frames over
    MAX_FRAME_BYTES in all are a TinyRLError.

    ``thin_to`` (a PNG strip, which shows only STRIP_FRAMES of them): whenever 2·thin_to frames are held,
    every second one is dropped and ``every`` doubles, so that at most 2·thin_to frames, evenly spaced
    over the episodes so far, are ever held, however long the episodes."""
    frames, held, n = [], 0, 0

    def keep():
        nonlocal held, n, every
        if n % every == 0:
            frames.append(_resized(_render(env), scale))
            held += frames[-1].nbytes
            if thin_to is not None and len(frames) >= 2 * thin_to:
                frames[:] = frames[::2]                  # frame k·2·every of the sequence, for every k
                held, every = sum(f.nbytes for f in frames), 2 * every
            if held > MAX_FRAME_BYTES:
                raise TinyRLError(f"the {len(frames)} frames kept so far already take {held / 2**20:.0f} MiB, more "
                                  f"than record holds ({MAX_FRAME_BYTES / 2**20:.0f} MiB): keep fewer with a larger "
                                  "--every, a smaller --scale, --max-steps or fewer --episodes")
        n += 1

    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        keep()
        steps, done = 0, False
        while not done and (max_steps is None or steps < max_steps):
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            keep()
            steps += 1
            done = terminated or truncated
    return frames


def _resized(frame: np.ndarray, scale: float) -> np.ndarray:
    """(H, W, 3) uint8 -> (max(1, round(H·scale)), max(1, round(W·scale)), 3) uint8, Lanczos-filtered."""
    if scale == 1.0:
        return frame
    from PIL import Image

    img = Image.fromarray(frame)
    size = (max(1, round(img.width * scale)), max(1, round(img.height * scale)))
    return np.asarray(img.resize(size, Image.Resampling.LANCZOS))


def _render(env) -> np.ndarray:
    try:
        frame = env.render()
    except Exception as e:     # a renderer that cannot start: no EGL, no pygame, ...
        raise TinyRLError(f"cannot render {env.spec.id if env.spec else env} off-screen ({type(e).__name__}: {e}); "
                          "for MuJoCo tasks try MUJOCO_GL=egl or MUJOCO_GL=osmesa") from None
    if frame is None or np.ndim(frame) != 3:
        raise TinyRLError(f"{env.spec.id if env.spec else env} returned no RGB frame from render()")
    return np.asarray(frame, np.uint8)


def _write(frames: list[np.ndarray], out: Path, kind: str, fps: float) -> None:
    """The kept frames (already scaled) to ``out``, replaced atomically: a failed write leaves the old file."""
    from PIL import Image

    from .checkpoint import atomic_write

    out.parent.mkdir(parents=True, exist_ok=True)
    if kind == ".gif":
        rest = (Image.fromarray(f) for f in frames[1:])      # made one at a time, as Pillow reads them
        # GIF frame times are whole hundredths of a second (and viewers slow anything under 2 to 10):
        # the nearest of those to 1/fps, given to Pillow in milliseconds
        atomic_write(out, lambda f: Image.fromarray(frames[0]).save(
            f, format="GIF", save_all=True, append_images=rest, duration=gif_frame_ms(fps), loop=0))
        return
    picks = np.unique(np.linspace(0, len(frames) - 1, min(STRIP_FRAMES, len(frames))).round().astype(int))
    tiles = [Image.fromarray(frames[i]) for i in picks]
    strip = Image.new("RGB", (sum(t.width for t in tiles), max(t.height for t in tiles)), "white")
    x = 0
    for tile in tiles:
        strip.paste(tile, (x, 0))
        x += tile.width
    atomic_write(out, lambda f: strip.save(f, format="PNG"))
