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

import os
from pathlib import Path

import numpy as np

from .errors import TinyRLError

STRIP_FRAMES = 8
"""How many evenly spaced frames a PNG strip shows."""


def record(policy_or_run, out, episodes: int = 1, seed: int = 0, fps: float | None = None,
           env_id: str | None = None, max_steps: int | None = None, every: int = 1, scale: float = 1.0) -> Path:
    """Run ``episodes`` greedy episodes of a policy and write what they look like to ``out``.

    policy_or_run  a run folder, a results folder, a policy .npz, or a loaded ``tinyrl.policy.Policy``
    out            ``.gif``: every kept frame, animated;  ``.png``: a strip of STRIP_FRAMES evenly
                   spaced frames, side by side
    episodes       episodes to record, one after the other (episode i reset with seed + i)
    fps            GIF frames per second; default: the environment's render_fps / every (real time)
    env_id         environment id; default: the one the policy was trained on
    max_steps      stop each episode after this many steps (default: at its end or time limit)
    every          keep every ``every``-th frame (a smaller GIF; BipedalWalker episodes last up to 1,600 steps)
    scale          resize each frame by this factor (e.g. 0.5)

    Returns the path written. Bad input (unknown suffix, missing policy, a policy for another
    environment, a renderer that cannot start) is a ``TinyRLError``.
    """
    from .envs import input_dim, make_env, obs_layout
    from .policy import Policy, load_policy

    out = Path(out)
    kind = out.suffix.lower()
    if kind not in (".gif", ".png"):
        raise TinyRLError(f"record writes .gif (animation) or .png (a strip of frames), not '{out.suffix or out.name}'")
    if int(episodes) < 1 or int(every) < 1 or not scale > 0 or (max_steps is not None and int(max_steps) < 1):
        raise TinyRLError(f"record needs episodes ≥ 1, every ≥ 1, scale > 0 and max_steps ≥ 1; got "
                          f"episodes={episodes}, every={every}, scale={scale}, max_steps={max_steps}")
    if fps is not None and not fps > 0:
        raise TinyRLError(f"record: fps must be positive, got {fps}")
    policy = policy_or_run if isinstance(policy_or_run, Policy) else load_policy(policy_or_run)
    env_id = env_id or policy.meta["env"]
    os.environ.setdefault("MUJOCO_GL", "egl")      # MuJoCo off-screen rendering; read when the renderer starts
    env = make_env(env_id, render_mode="rgb_array")
    try:
        layout = obs_layout(env)
        if input_dim(layout) != policy.obs_dim or ("desired_goal" in layout) != ("desired_goal" in policy.layout):
            raise TinyRLError(f"the policy takes observations {policy.layout} but {env_id} gives {layout}: "
                              f"it was trained on {policy.meta['env']}")
        frames = _episode_frames(env, policy, int(episodes), int(seed), max_steps)
        render_fps = float(env.metadata.get("render_fps") or 30)
    finally:
        env.close()
    frames = frames[::int(every)]
    fps = fps if fps is not None else render_fps / int(every)
    _write(frames, out, kind, fps, scale)
    return out


def gif_frame_ms(fps: float) -> int:
    """A GIF frame's display time for ``fps``: whole hundredths of a second, at least 2 (20 ms)."""
    return 10 * max(2, round(100 / fps))


def _episode_frames(env, policy, episodes: int, seed: int, max_steps: int | None) -> list[np.ndarray]:
    """The rendered frames of each episode: the first state, then one frame after every step."""
    frames = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed + i)
        frames.append(_render(env))
        steps, done = 0, False
        while not done and (max_steps is None or steps < max_steps):
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            frames.append(_render(env))
            steps += 1
            done = terminated or truncated
    return frames


def _render(env) -> np.ndarray:
    try:
        frame = env.render()
    except Exception as e:     # a renderer that cannot start: no EGL, no pygame, ...
        raise TinyRLError(f"cannot render {env.spec.id if env.spec else env} off-screen ({type(e).__name__}: {e}); "
                          "for MuJoCo tasks try MUJOCO_GL=egl or MUJOCO_GL=osmesa") from None
    if frame is None or np.ndim(frame) != 3:
        raise TinyRLError(f"{env.spec.id if env.spec else env} returned no RGB frame from render()")
    return np.asarray(frame, np.uint8)


def _write(frames: list[np.ndarray], out: Path, kind: str, fps: float, scale: float) -> None:
    from PIL import Image

    def image(frame):
        img = Image.fromarray(frame)
        if scale != 1.0:
            img = img.resize((max(1, round(img.width * scale)), max(1, round(img.height * scale))), Image.LANCZOS)
        return img

    out.parent.mkdir(parents=True, exist_ok=True)
    if kind == ".gif":
        images = [image(f) for f in frames]
        # GIF frame times are whole hundredths of a second (and viewers slow anything under 2 to 10):
        # the nearest of those to 1/fps, given to Pillow in milliseconds
        images[0].save(out, save_all=True, append_images=images[1:], duration=gif_frame_ms(fps), loop=0)
        return
    picks = np.unique(np.linspace(0, len(frames) - 1, min(STRIP_FRAMES, len(frames))).round().astype(int))
    tiles = [image(frames[i]) for i in picks]
    strip = Image.new("RGB", (sum(t.width for t in tiles), max(t.height for t in tiles)), "white")
    x = 0
    for tile in tiles:
        strip.paste(tile, (x, 0))
        x += tile.width
    strip.save(out)
