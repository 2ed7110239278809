"""The ``tinyrl`` command: train, eval, plot, gradcheck.

    tinyrl train td3 --env BipedalWalker-v3 --seed 0 --steps 1000000
    tinyrl train --resume runs/td3-BipedalWalker-v3-s0
    tinyrl eval results/td3-BipedalWalker-v3 --env BipedalWalker-v3 --episodes 100 --seed 7
    tinyrl plot runs/td3-*-s* --out curve.png
    tinyrl gradcheck
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .errors import TinyRLError


def _parse_value(text: str):
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _key_values(pairs, flag):
    out = {}
    for pair in pairs or []:
        if "=" not in pair:
            raise TinyRLError(f"{flag} expects key=value, got '{pair}' (e.g. {flag} actor_lr=3e-4)")
        k, v = pair.split("=", 1)
        out[k.strip()] = _parse_value(v)
    return out


def cmd_train(args) -> int:
    from .train import new_run, train

    if args.resume:
        run_dir = Path(args.resume)
    else:
        if not args.algo or not args.env:
            raise TinyRLError("tinyrl train needs ALGO and --env (e.g. tinyrl train td3 --env Pendulum-v1), "
                              "or --resume RUN")
        run_overrides = _key_values(args.run_set, "--run-set")
        for name in ("steps", "eval_every", "eval_episodes", "checkpoint_every", "reward_min", "init_from"):
            if getattr(args, name) is not None:
                run_overrides[name] = getattr(args, name)
        agent_overrides = _key_values(args.set, "--set")
        if args.her is not None:
            agent_overrides["her"] = args.her
        out = Path(args.out or f"runs/{args.algo}-{args.env}-s{args.seed}")
        run_dir = new_run(args.algo, args.env, out, seed=args.seed, use_preset=not args.no_preset,
                          agent_overrides=agent_overrides, run_overrides=run_overrides)
        print(f"run folder: {run_dir}", file=sys.stderr)
    summary = train(run_dir, steps=args.steps if args.resume else None, progress=not args.no_progress)
    print(json.dumps(summary))
    if summary["stopped"]:
        print(f"tinyrl: interrupted at step {summary['step']}; checkpoint saved, continue with: "
              f"tinyrl train --resume {run_dir}", file=sys.stderr)
        return 130
    return 0


def cmd_eval(args) -> int:
    from .evaluate import summarize
    from .train import eval_policy_path

    result, env_id = eval_policy_path(args.policy, args.env, args.episodes, args.seed)
    s = {"policy": str(args.policy), "env": env_id, "seed": args.seed, **summarize(result)}
    if args.out:
        record = {**s, "returns": [round(r, 3) for r in result.returns]}
        if result.successes is not None:
            record["successes"] = [int(x) for x in result.successes]
        Path(args.out).write_text(json.dumps(record, indent=2) + "\n")
    if args.json:
        print(json.dumps(s))
    else:
        success = f", success rate {s['success_rate']:.2f}" if "success_rate" in s else ""
        print(f"{env_id}: {s['episodes']} episodes, seed {args.seed}: mean {s['mean']:.1f} ± {s['std']:.1f} "
              f"(min {s['min']:.1f}, max {s['max']:.1f}){success}")
    return 0


def cmd_plot(args) -> int:
    from .plot import plot_runs

    out = plot_runs(args.runs, args.out, metric=args.metric, title=args.title)
    print(out)
    return 0


def cmd_analyze(args) -> int:
    from .analyze import analyze

    summary = analyze(args.run, out=args.out, episodes=args.episodes, seed=args.seed, horizon=args.horizon)
    print(f"{summary['env']}: success {summary['success_rate']:.2f} over {summary['episodes']} episodes, "
          f"median final distance {summary['final_distance_m']['median']:.3f} m, mean Q − G "
          f"{summary['q_vs_return']['mean_gap']:+.2f}; figures in {args.out or Path(args.run) / 'analysis'}")
    return 0


def cmd_gradcheck(args) -> int:
    from .gradcheck import demo

    return demo()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="tinyrl", description="Deep RL for continuous control in NumPy.")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser("train", help="train an agent (or --resume a run)")
    t.add_argument("algo", nargs="?", help="ddpg, td3 or sac")
    t.add_argument("--env", help="gymnasium id, e.g. BipedalWalker-v3 or Pendulum-v1")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--steps", type=int, help="total environment steps (default: the preset's)")
    t.add_argument("--out", help="run folder (default runs/ALGO-ENV-sSEED)")
    t.add_argument("--resume", metavar="RUN", help="continue the run in this folder from its checkpoint")
    t.add_argument("--no-preset", action="store_true", help="use the paper's defaults, not the tuned preset")
    t.add_argument("--set", action="append", metavar="KEY=VALUE", help="agent setting, e.g. --set actor_lr=3e-4")
    t.add_argument("--run-set", action="append", metavar="KEY=VALUE", help="run setting, e.g. --run-set log_every=500")
    t.add_argument("--eval-every", type=int)
    t.add_argument("--eval-episodes", type=int)
    t.add_argument("--checkpoint-every", type=int)
    t.add_argument("--her", choices=["future", "final", "episode", "none"],
                   help="goal environments: HER relabelling strategy (default future; none switches HER off)")
    t.add_argument("--init-from", metavar="RUN", help="start from this run's trained networks (transfer, "
                   "e.g. a FetchReach run for FetchPush; shared inputs mapped by name)")
    t.add_argument("--reward-min", type=float, help="training-only reward floor (shaping; off by default)")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_train)

    e = sub.add_parser("eval", help="evaluate a policy greedily")
    e.add_argument("policy", help="a run folder, a results folder or a policy .npz")
    e.add_argument("--env", help="environment id (default: the one it was trained on)")
    e.add_argument("--episodes", type=int, default=100)
    e.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i")
    e.add_argument("--json", action="store_true", help="print one JSON line")
    e.add_argument("--out", help="also write the summary and every return to this JSON file")
    e.set_defaults(func=cmd_eval)

    pl = sub.add_parser("plot", help="learning curves of one or more runs to PNG")
    pl.add_argument("runs", nargs="+")
    pl.add_argument("--out", default="curve.png")
    pl.add_argument("--metric", default="eval_mean", help="a progress.csv column (default eval_mean)")
    pl.add_argument("--title")
    pl.set_defaults(func=cmd_plot)

    an = sub.add_parser("analyze", help="goal tasks: final-distance histogram, Q/policy slices, Q vs true return")
    an.add_argument("run", help="a run folder (its checkpoint holds the critics)")
    an.add_argument("--out", help="folder for the figures and analysis.json (default RUN/analysis)")
    an.add_argument("--episodes", type=int, default=100)
    an.add_argument("--seed", type=int, default=100, help="episode i is reset with seed + i")
    an.add_argument("--horizon", type=int, default=200, help="rollout steps for the true discounted return")
    an.set_defaults(func=cmd_analyze)

    g = sub.add_parser("gradcheck", help="check every layer's backward against finite differences")
    g.set_defaults(func=cmd_gradcheck)

    args = p.parse_args(argv)
    try:
        return args.func(args)
    except TinyRLError as err:
        print(f"tinyrl: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt as err:
        print(f"tinyrl: interrupted{': ' + str(err) if str(err) else ''}", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
