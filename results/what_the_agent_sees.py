"""What a pixel policy sees: the render, the part of it that is kept (the spec's crop), and the stacked
frames the network reads at one moment of a greedy episode, with the motion between the oldest and the
newest frame. Frame times are in env steps: with an action repeat k the stacked frames are k env steps apart.

    python results/what_the_agent_sees.py results/td3-BipedalWalker-v3-pixels --step 120 --seed 100 \\
        --out results/td3-BipedalWalker-v3-pixels/what_the_agent_sees.png

The run's policy.npz records its environment spec (frame size, grayscale, stack, crop), so the frames
here are made by the same ``make_env`` as in training. The policy plays ``--step`` steps of the episode
reset with ``--seed``; the render is taken beside the observation, from the same environment.
"""

import argparse
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from tinyrl.envs import EnvSpec, make_env  # noqa: E402
from tinyrl.envs.pixels import crop_box  # noqa: E402
from tinyrl.errors import TinyRLError  # noqa: E402
from tinyrl.policy import load_policy, resolve_policy_path  # noqa: E402


def agent_view(path, step: int, seed: int):
    """(spec, render, obs): a pixel policy's environment spec, and the render and the stacked frames it
    reads after ``step`` greedy steps of the episode reset with ``seed``. A ValueError says what is wrong."""
    policy = load_policy(path)
    if "env_spec" not in policy.meta:
        raise ValueError(f"{path} records no environment spec (a policy file from before pixels); nothing to show")
    spec = EnvSpec.from_dict(policy.meta["env_spec"])
    if not spec.pixels:
        raise ValueError(f"{path} is not a pixel policy (its environment spec has pixels=false)")
    env = make_env(spec)
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(step):
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            if terminated or truncated:
                raise ValueError(f"the episode ended before step {step}; choose a smaller --step")
        return spec, np.asarray(env.unwrapped.render()), obs  # the render the newest frame was made from
    finally:
        env.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a pixel run's folder or its policy .npz")
    parser.add_argument("--step", type=int, default=120, help="how many greedy steps before the picture")
    parser.add_argument("--seed", type=int, default=100, help="the episode's reset seed")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if not args.out.parent.is_dir():
        parser.error(f"--out {args.out}: there is no folder {args.out.parent}; make it first")
    try:
        spec, render, obs = agent_view(args.run, args.step, args.seed)
    except (ValueError, TinyRLError) as e:
        parser.error(str(e))

    k, c, r = spec.frame_stack, 1 if spec.grayscale else 3, spec.action_repeat   # frames r env steps apart
    fig, axes = plt.subplots(1, k + 2, figsize=(2.6 * (k + 2) + 1.4, 3.0),
                             gridspec_kw={"width_ratios": [1.6] + [1] * (k + 1)})
    axes[0].imshow(render)
    if spec.crop is not None:
        rows, cols = crop_box(render.shape[0], render.shape[1], spec.crop)
        axes[0].add_patch(Rectangle((cols.start, rows.start), cols.stop - cols.start, rows.stop - rows.start,
                                    fill=False, edgecolor="red", linewidth=1.5))
    axes[0].set_title(f"the render ({render.shape[1]}×{render.shape[0]})" + (", the crop in red" if spec.crop else ""),
                      fontsize=8)
    for i in range(k):
        frame = obs[..., i * c:(i + 1) * c]
        axes[i + 1].imshow(frame[..., 0] if c == 1 else frame, cmap="gray", vmin=0, vmax=255)
        axes[i + 1].set_title(f"frame t − {(k - 1 - i) * r}" if i < k - 1 else "frame t (newest)", fontsize=8)
    motion = obs[..., (k - 1) * c].astype(int) - obs[..., 0].astype(int)
    axes[k + 1].imshow(motion, cmap="coolwarm", vmin=-120, vmax=120)
    axes[k + 1].set_title(f"frame t − frame t − {(k - 1) * r} (motion)", fontsize=8)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    every = f", one every {r} env steps (action repeat)" if r > 1 else ""
    fig.suptitle(f"{spec.id} from pixels: {k} stacked {spec.frame_size}×{spec.frame_size} frames{every}, agent step "
                 f"{args.step} of a greedy episode (seed {args.seed}), policy {resolve_policy_path(args.run).name}; "
                 "t in env steps", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
