"""How much of a walker's forward motion a pixel agent's frames show: a state policy walks, each step's
render is turned into the frame a pixel spec makes of it (crop, grayscale, resize), and for each gap g
(the environment steps between the oldest and the newest stacked frame: (frame_stack − 1) · action_repeat)
this prints the mean absolute change |frame_t − frame_{t−g}| in gray levels, row by row, in the columns
away from the walker — what the ground and the sky show of the motion, apart from the legs.

    python results/frame_motion.py results/td3-BipedalWalker-v3 --gaps 2 4 --seed 100

The frame is the pixel preset's: 32×32 of the crop (0.4, 0.85, 0.0, 0.4) unless --size and --crop say
otherwise. The first --skip steps (the walker starting up) are left out.
"""

import argparse
import json
from pathlib import Path

import numpy as np

from tinyrl.envs import make_env
from tinyrl.envs.pixels import to_frame
from tinyrl.envs.spec import parse_crop
from tinyrl.errors import TinyRLError
from tinyrl.evaluate import policy_env
from tinyrl.policy import load_policy


def walk_frames(path, steps: int, seed: int, size: int, crop) -> tuple[np.ndarray, np.ndarray]:
    """(frames (T, size, size) int, forward speeds (T,)): a state policy's greedy episode reset with ``seed``,
    each step's render made into a grayscale frame of ``crop``; the speed is the observation's hull vel.x."""
    policy = load_policy(path)
    spec = policy_env(policy)
    if spec.pixels:
        raise ValueError(f"{path} is a pixel policy; this needs a state policy to walk the walker")
    env = make_env(spec, render_mode="rgb_array")
    frames, speeds = [], []
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(steps):
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            frames.append(to_frame(np.asarray(env.render()), size, True, crop)[..., 0].astype(int))
            speeds.append(float(obs[2]))
            if terminated or truncated:
                break
    finally:
        env.close()
    return np.array(frames), np.array(speeds)


def motion_by_row(frames: np.ndarray, gap: int, away: int) -> np.ndarray:
    """(H,) the mean |frame_t − frame_{t−gap}| of each row over time, in the ``away`` columns at either edge."""
    d = np.abs(frames[gap:] - frames[:-gap])                     # (T − gap, H, W)
    cols = list(range(away)) + list(range(frames.shape[2] - away, frames.shape[2]))
    return d[:, :, cols].mean(axis=(0, 2))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a state run's folder or policy .npz (BipedalWalker)")
    parser.add_argument("--gaps", type=int, nargs="+", default=[2, 4])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--skip", type=int, default=100)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--size", type=int, default=32)
    parser.add_argument("--crop", default="[0.4, 0.85, 0.0, 0.4]", help="[top, bottom, left, right] or null")
    parser.add_argument("--away", type=int, default=6, help="columns at each edge counted as away from the walker")
    args = parser.parse_args(argv)
    try:
        crop = None if args.crop == "null" else parse_crop(json.loads(args.crop))
    except (ValueError, json.JSONDecodeError) as e:
        parser.error(f"--crop {args.crop}: {e}")
    if min(args.gaps) < 1 or args.steps <= args.skip + max(args.gaps):
        parser.error("--gaps must be ≥ 1 and --steps larger than --skip plus the largest gap")
    try:
        frames, speeds = walk_frames(args.run, args.steps, args.seed, args.size, crop)
    except (ValueError, TinyRLError) as e:
        parser.error(str(e))
    frames, speeds = frames[args.skip:], speeds[args.skip:]
    if len(frames) <= max(args.gaps):
        parser.error(f"the episode ended after {len(frames) + args.skip} steps; lower --skip")
    print(f"{len(frames)} steps (after {args.skip}), mean hull vel.x (observation) {speeds.mean():.2f}; "
          f"{args.size}×{args.size} frames of crop {crop}; mean |Δ| in gray levels, columns within {args.away} "
          f"of the edges, by row")
    for gap in args.gaps:
        rows = motion_by_row(frames, gap, args.away)
        print(f"gap {gap}: largest row {int(rows.argmax())}: {rows.max():.2f}; rows: "
              + " ".join(f"{v:.2f}" for v in rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
