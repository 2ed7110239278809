"""Where BipedalWalkerHardcore episodes end, policy against policy: the x of each fall by the obstacle
it happened at, and how often each kind of obstacle made the walker fall once it got there.

    RUN=runs/td3-BipedalWalkerHardcore-v3-s0
    OPENBLAS_NUM_THREADS=1 python results/hardcore_falls.py $RUN/snapshots/policy-00200000.npz \\
        $RUN/best_policy.npz --labels "200k steps" "best" --episodes 30 --seed 100 \\
        --out falls.png --json falls.json

Each policy runs the same greedy episodes as ``tinyrl eval --episodes N --seed S`` (episode i reset with
seed S + i, so every policy meets the same N courses), recorded by ``tinyrl.terrain.record_episodes``.

The figure, one row per policy:
- left, a histogram of the falls' x (the hull's centre, m), stacked by the obstacle at the fall
  (``tinyrl.terrain.kind_at``: on it, or up to --before m before it; "flat" elsewhere), with a strip
  beneath of each episode's end: the falls as dots in their colour, the episodes that ran out of time
  (stalled) as black crosses, the finishers as a green triangle at the finish;
- right, for all policies side by side: falls at each kind of obstacle divided by the obstacles of that
  kind the episodes reached (``tinyrl.terrain.fall_rates``), with the counts on each bar; for "flat",
  falls per episode.
The JSON holds the command, seed, episodes and margins, and per policy its path, hash, summary and
every episode's record (return, length, outcome, final x, the obstacle kind there, its course).
"""

import argparse
import json
import shlex
import sys
import time
from datetime import date
from pathlib import Path

import numpy as np

from tinyrl.envs import make_env
from tinyrl.errors import TinyRLError
from tinyrl.evaluate import policy_env
from tinyrl.machine import fingerprint
from tinyrl.policy import load_policy, policy_sha256
from tinyrl.terrain import AFTER, BEFORE, ENV_ID, FLAT, KINDS, fall_rates, finish_x, record_episodes

COLOURS = {"stump": "tab:brown", "pit": "tab:blue", "stairs": "tab:purple", FLAT: "tab:gray"}
BIN = 2.0                      # histogram bin width (m): about 4 terrain steps


def run_policy(path: str, label: str, episodes: int, seed: int, before: float, after: float) -> dict:
    """Record ``episodes`` episodes of the policy at ``path``: its entry in the JSON."""
    policy = load_policy(path)
    if policy.obs_dim != 24 or policy.act_dim != 4:
        raise TinyRLError(f"{path} is a policy for {policy.meta['env']}, not a BipedalWalker policy")
    env = make_env(policy_env(policy, ENV_ID))              # Hardcore, with the policy's own action repeat
    start = time.perf_counter()
    try:
        records = record_episodes(policy, episodes, seed, env=env, before=before, after=after)
    finally:
        env.close()
    seconds = time.perf_counter() - start
    returns = np.array([r["return"] for r in records])
    outcomes = [r["outcome"] for r in records]
    return {"label": label, "path": str(path), "policy_sha256": policy_sha256(path), "trained_on": policy.meta["env"],
            "mean_return": float(returns.mean()), "std_return": float(returns.std()),
            "outcomes": {o: outcomes.count(o) for o in sorted(set(outcomes))},
            "rates": fall_rates(records), "seconds": seconds, "steps": int(sum(r["length"] for r in records)),
            "records": records}


def draw(runs: list[dict], out: Path, seed: int, before: float, after: float) -> None:
    """The figure described in the module docstring, written to ``out``; ``before``, ``after``: the margins
    (m) the records were classified with, for the title."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, finish = len(runs), finish_x()
    fig = plt.figure(figsize=(14, 1.0 + 2.4 * rows), dpi=110)
    grid = fig.add_gridspec(rows, 2, width_ratios=(2.3, 1), hspace=0.45, wspace=0.18)
    bins = np.arange(0.0, finish + BIN, BIN)
    kinds = (*KINDS, FLAT)
    for row, run in enumerate(runs):
        ax = fig.add_subplot(grid[row, 0])
        falls = [r for r in run["records"] if r["fell"]]
        xs = [[r["final_x"] for r in falls if r["fall_kind"] == kind] for kind in kinds]
        counts, _, _ = ax.hist(xs, bins=bins, stacked=True, color=[COLOURS[k] for k in kinds],
                               label=[f"{k} ({len(x)})" for k, x in zip(kinds, xs)])
        top = max(1.0, float(np.max(counts))) if len(falls) else 1.0
        strip = -0.12 * top                                    # the strip of episode ends, below the bars
        for r in run["records"]:
            if r["fell"]:
                ax.plot(r["final_x"], strip, "o", ms=3.5, color=COLOURS[r["fall_kind"]], alpha=0.8)
            elif r["outcome"] == "time limit":
                ax.plot(r["final_x"], strip, "x", ms=5, color="black")
        done = run["outcomes"].get("finished", 0)
        ax.plot([finish], [strip], "^", ms=7, color="tab:green")
        ax.annotate(str(done), (finish, strip), xytext=(6, -3), textcoords="offset points", fontsize=8)
        ax.axvline(finish, color="tab:green", lw=0.8, ls=":")
        ax.set_xlim(0, finish + 2)
        ax.set_ylim(2 * strip, top * 1.15)
        ax.set_yticks(range(0, int(top) + 1, max(1, int(top) // 4)))
        ax.set_ylabel("falls")
        stalled = run["outcomes"].get("time limit", 0)
        ax.set_title(f"{run['label']}: mean return {run['mean_return']:.1f}; of {len(run['records'])} episodes "
                     f"{len(falls)} fell, {stalled} ran out of time (×), {done} finished (▲)", fontsize=10, loc="left")
        ax.legend(fontsize=8, loc="upper left", ncol=4, frameon=False)
        if row == rows - 1:
            ax.set_xlabel("x of the hull at the end of the episode (m); obstacles lie between x ≈ 9 and the finish")

    ax = fig.add_subplot(grid[:, 1])
    width = 0.8 / len(runs)
    for i, run in enumerate(runs):
        rates = [run["rates"][k]["rate"] or 0.0 for k in kinds]
        bars = ax.bar(np.arange(len(kinds)) + (i - (len(runs) - 1) / 2) * width, rates, width,
                      label=run["label"], color=plt.cm.viridis(i / max(1, len(runs) - 1) * 0.8))
        for bar, kind in zip(bars, kinds):
            cell = run["rates"][kind]
            ax.annotate(f"{cell['falls']}/{cell['reached']}", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                        ha="center", va="bottom", fontsize=8, xytext=(0, 2), textcoords="offset points")
    ax.set_xticks(np.arange(len(kinds)), [*KINDS, "flat\n(per episode)"])
    ax.set_ylabel("falls there / obstacles of that kind reached")
    ax.set_title(f"Falls per obstacle reached (episodes {seed}…{seed + len(runs[0]['records']) - 1})", fontsize=10)
    ax.legend(fontsize=8, frameon=False)
    ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{ENV_ID}: where the episodes end (at an obstacle: from {before:g} m before it to {after:g} m "
                 "after it)", fontsize=12)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("policies", nargs="+", help="policy .npz files (or run folders: their policy.npz)")
    parser.add_argument("--labels", nargs="+", help="one per policy (default: the file names)")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=100, help="episode i is reset with seed + i")
    parser.add_argument("--before", type=float, default=BEFORE, help="m before an obstacle that count as at it")
    parser.add_argument("--after", type=float, default=AFTER, help="m after an obstacle that count as at it")
    parser.add_argument("--out", type=Path, required=True, help="the figure (.png)")
    parser.add_argument("--json", type=Path, required=True, help="the per-episode records")
    args = parser.parse_args(argv)
    labels = args.labels or [Path(p).stem for p in args.policies]
    if len(labels) != len(args.policies):
        parser.error(f"{len(args.policies)} policies but {len(labels)} labels")
    if args.episodes < 1 or args.seed < 0 or args.before < 0 or args.after < 0:
        parser.error("--episodes must be ≥ 1, and --seed, --before and --after ≥ 0")

    runs = []
    for path, label in zip(args.policies, labels):
        run = run_policy(path, label, args.episodes, args.seed, args.before, args.after)
        runs.append(run)
        cells = ", ".join(f"{k} {c['falls']}/{c['reached']}" for k, c in run["rates"].items())
        print(f"{label}: mean return {run['mean_return']:.1f} ± {run['std_return']:.1f}, {run['outcomes']}; "
              f"falls/reached: {cells}; {run['seconds'] / args.episodes:.2f} s per episode "
              f"({run['steps'] / run['seconds']:.0f} steps/s)")
    draw(runs, args.out, args.seed, args.before, args.after)
    record = {"command": shlex.join([sys.argv[0], *argv]), "env": ENV_ID, "seed": args.seed,
              "episodes": args.episodes, "before": args.before, "after": args.after,
              "date": date.today().isoformat(), "machine": fingerprint(), "policies": runs}
    args.json.write_text(json.dumps(record, indent=1) + "\n")
    print(f"wrote {args.out} and {args.json}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except TinyRLError as e:
        sys.exit(f"error: {e}")
