"""The ``tinyrl`` command line: one sub-parser per command, each in a function of its own."""

from __future__ import annotations

import argparse

from .commands import (
    cmd_analyze,
    cmd_baseline,
    cmd_bench,
    cmd_eval,
    cmd_gradcheck,
    cmd_plot,
    cmd_record,
    cmd_sweep,
    cmd_sweep_eval,
    cmd_train,
    cmd_watch,
)


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage mistake is one line (exit code 2), like every other tinyrl error."""

    def error(self, message):
        self.exit(2, f"tinyrl: error: {self.prog}: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The command line: one sub-parser per command, each defined by its own function below."""
    p = _Parser(prog="tinyrl", description="Deep RL for continuous control in NumPy.")
    sub = p.add_subparsers(dest="command", required=True)
    _add_train(sub)
    _add_eval(sub)
    _add_plot(sub)
    _add_sweep(sub)
    _add_sweep_eval(sub)
    _add_baseline(sub)
    _add_analyze(sub)
    _add_record(sub)
    _add_gradcheck(sub)
    _add_bench(sub)
    _add_watch(sub)
    return p


def _add_train(sub) -> None:
    """tinyrl train's arguments."""
    t = sub.add_parser("train", help="train an agent (or --resume a run)")
    t.add_argument("algo", nargs="?", help="ddpg, td3 or sac")
    t.add_argument("--env", help="gymnasium id, e.g. BipedalWalker-v3 or Pendulum-v1; module:Env-v0 imports "
                   "module (from the current folder too) for an environment it registers")
    t.add_argument("--env-kwargs", metavar="JSON", help="the environment's make arguments as a JSON object, e.g. "
                   "'{\"max_episode_steps\": 100}' (recorded in config.json; the same as --env-set kwargs=JSON)")
    t.add_argument("--seed", type=int, help="seed of a new run (default 0)")
    t.add_argument("--steps", type=int, help="total environment steps (default: the preset's)")
    t.add_argument("--out", help="run folder (default runs/ALGO-ENV-sSEED)")
    t.add_argument("--resume", metavar="RUN", help="continue the run in this folder from its checkpoint, exactly "
                   "where it stopped; with it only --steps, --eval-every, --eval-episodes, --checkpoint-every, "
                   "--stop-at, --stop-at-success, --run-set log_every/keep_snapshots and --set "
                   "actor_lr/critic_lr/alpha_lr may change")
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
    t.add_argument("--env-set", action="append", metavar="KEY=VALUE",
                   help="environment spec field (tinyrl.envs.EnvSpec), e.g. --env-set reward_min=-10, "
                   "--env-set pixels=true, --env-set 'crop=[0.4,0.85,0,0.4]' (quoted: a list), "
                   "--env-set action_repeat=2")
    t.add_argument("--reward-min", type=float, help="training-only reward floor, the same as --env-set "
                   "reward_min=X (shaping; off unless the preset sets it: the TD3 walker presets use -10; "
                   "--env-set reward_min=null turns it off)")
    t.add_argument("--stop-at", type=float, metavar="RETURN", help="stop early once an evaluation's mean return "
                   "is ≥ RETURN (negative: --stop-at -200, or --stop-at=-2e2); the run can be resumed to go on")
    t.add_argument("--stop-at-success", type=float, metavar="RATE", help="goal environments: stop early once an "
                   "evaluation's success rate is ≥ RATE, in [0, 1]")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--threads", type=int, help="BLAS threads for this process (default 1: one core per run)")
    t.set_defaults(func=cmd_train)


def _add_eval(sub) -> None:
    """tinyrl eval's arguments."""
    e = sub.add_parser("eval", help="evaluate a policy greedily")
    e.add_argument("policy", help="a run folder, a results folder or a policy .npz")
    e.add_argument("--env", help="environment id (default: the one it was trained on)")
    e.add_argument("--episodes", type=int, default=100, help="an integer in [1, 1000000] (default 100)")
    e.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i")
    e.add_argument("--json", action="store_true", help="print one JSON line")
    e.add_argument("--out", help="also write the summary and every return to this JSON file")
    e.add_argument("--threads", type=int, help="BLAS threads for this process (default 1)")
    e.set_defaults(func=cmd_eval)


def _add_plot(sub) -> None:
    """tinyrl plot's arguments."""
    pl = sub.add_parser("plot", help="learning curves of one or more runs to PNG")
    pl.add_argument("runs", nargs="+", help="run folders, or one sweep folder")
    pl.add_argument("--out", help="PNG to write (default curve.png; for a sweep SWEEP_DIR/curve.png)")
    pl.add_argument("--metric", default="eval_mean", help="a progress.csv column (default eval_mean)")
    pl.add_argument("--title")
    pl.add_argument("--compare", action="store_true", help="runs of different settings: a labelled line "
                    "each, no mean or band (without it, several runs are drawn as seeds of one setting)")
    pl.add_argument("--baseline", metavar="F.json", help="sweep: the random-agent line from this file "
                    "(default SWEEP_DIR/baseline.json if it exists; see tinyrl baseline)")
    pl.add_argument("--threshold", type=float, help="sweep: report the seeds that reach this value and when")
    pl.set_defaults(func=cmd_plot)


def _add_sweep(sub) -> None:
    """tinyrl sweep's arguments."""
    sw = sub.add_parser("sweep", help="train many seeds (and a grid of settings) in parallel, resumably")
    sw.add_argument("algo", nargs="?", help="ddpg, td3 or sac")
    sw.add_argument("--env", help="gymnasium id")
    sw.add_argument("--seeds", help="e.g. 0-9, 0,3,7 or 0-4,10-14")
    sw.add_argument("--workers", type=int, help="runs at a time (default 2; with --ray, the cluster's CPUs)")
    sw.add_argument("--set", action="append", metavar="KEY=VALUE", help="agent setting for every run")
    sw.add_argument("--run-set", action="append", metavar="KEY=VALUE", help="run setting for every run")
    sw.add_argument("--env-set", action="append", metavar="KEY=VALUE",
                    help="environment spec field for every run, e.g. --env-set reward_min=-10, "
                    "--env-set 'crop=[0.4,0.85,0,0.4]' (quoted: a list)")
    sw.add_argument("--grid", action="append", metavar="KEY=V1,V2", help="one setting per value (agent or run "
                    "setting; several --grid: every combination), e.g. --grid tau=0.005,0.01")
    sw.add_argument("--steps", type=int, help="env steps of every run (default: the preset's)")
    sw.add_argument("--no-preset", action="store_true", help="the paper's defaults, not the tuned preset")
    sw.add_argument("--out", metavar="SWEEP_DIR", help="sweep folder (default runs/sweep-ALGO-ENV)")
    sw.add_argument("--resume", metavar="SWEEP_DIR", help="finish the unfinished runs of this sweep, skip the done")
    sw.add_argument("--ray", metavar="ADDRESS", help="run each run as a Ray task: auto (the running cluster), "
                    "a cluster address, or local (start Ray here); needs pip install -e \".[ray]\"")
    sw.add_argument("--no-progress", action="store_true", help="no progress line")
    sw.set_defaults(func=cmd_sweep)


def _add_sweep_eval(sub) -> None:
    """tinyrl sweep-eval's arguments."""
    se = sub.add_parser("sweep-eval", help="per run of a sweep: the first kept snapshot whose evaluation on "
                        "fresh episodes reaches a threshold")
    se.add_argument("sweep", metavar="SWEEP_DIR")
    se.add_argument("--threshold", type=float, required=True, help="the mean return a snapshot must reach "
                    "(negative: --threshold -200, or --threshold=-2e2)")
    se.add_argument("--episodes", type=int, default=100, help="fresh episodes per snapshot, in [1, 1000000] "
                    "(default 100)")
    se.add_argument("--seed", type=int, default=100, help="episode i is reset with seed + i (default 100)")
    se.add_argument("--max-return", type=float, metavar="M", help="an upper bound on one episode's return "
                    "(Pendulum-v1: 0; BipedalWalker-v3: 400): a snapshot's evaluation stops once even M on every "
                    "remaining episode could not lift its mean to the threshold. Same answer, less time, if M "
                    "truly bounds every return: it is checked only against the episodes that run")
    se.add_argument("--no-progress", action="store_true", help="no line per run")
    se.set_defaults(func=cmd_sweep_eval)


def _add_baseline(sub) -> None:
    """tinyrl baseline's arguments."""
    b = sub.add_parser("baseline", help="the return of a policy that learned nothing: uniform random, or "
                       "the zero action (for comparison)")
    b.add_argument("--env", required=True)
    b.add_argument("--policy", choices=("random", "zero"), default="random", help="random (default): "
                   "uniform actions; zero: always the zero action (Fetch: the arm stays still)")
    b.add_argument("--episodes", type=int, default=100, help="an integer in [1, 1000000] (default 100)")
    b.add_argument("--seed", type=int, default=0, help="seeds the action sampler; episode i is reset with seed + i")
    b.add_argument("--json", action="store_true", help="print one JSON line")
    b.add_argument("--out", metavar="F.json", help="also write the summary and every return to this file "
                   "(SWEEP_DIR/baseline.json is drawn by tinyrl plot SWEEP_DIR)")
    b.set_defaults(func=cmd_baseline)


def _add_analyze(sub) -> None:
    """tinyrl analyze's arguments."""
    an = sub.add_parser("analyze", help="goal tasks: final-distance histogram, Q/policy slices, Q vs true return")
    an.add_argument("run", help="a run folder (its checkpoint holds the critics)")
    an.add_argument("--out", help="folder for the figures and analysis.json (default RUN/analysis)")
    an.add_argument("--episodes", type=int, default=100)
    an.add_argument("--seed", type=int, default=100, help="episode i is reset with seed + i")
    an.add_argument("--horizon", type=int, default=200, help="rollout steps for the true discounted return")
    an.set_defaults(func=cmd_analyze)


def _add_record(sub) -> None:
    """tinyrl record's arguments."""
    r = sub.add_parser("record", help="render a policy to an animated GIF (or a PNG strip of frames)")
    r.add_argument("policy", metavar="RUN_OR_POLICY", help="a run folder, a results folder or a policy .npz")
    r.add_argument("--out", required=True, help="walker.gif (animation) or walker.png (8 frames side by side)")
    r.add_argument("--episodes", type=int, default=1, help="episodes to record, in [1, 1000000] (default 1)")
    r.add_argument("--seed", type=int, default=0, help="episode i is reset with seed + i")
    r.add_argument("--env", help="environment id (default: the one it was trained on)")
    r.add_argument("--max-steps", type=int, help="stop each episode after this many steps (≥ 1)")
    r.add_argument("--every", type=int, default=1, help="keep every k-th frame (a smaller GIF), k in [1, 1000]")
    r.add_argument("--scale", type=float, default=1.0, help="resize frames by this factor, in (0, 4], e.g. 0.5")
    r.add_argument("--fps", type=float, help="GIF frames per second, in [0.01, 1000] (default: real time)")
    r.set_defaults(func=cmd_record)


def _add_gradcheck(sub) -> None:
    """tinyrl gradcheck's arguments."""
    g = sub.add_parser("gradcheck", help="check every layer's backward against finite differences")
    g.set_defaults(func=cmd_gradcheck)


def _add_bench(sub) -> None:
    """tinyrl bench's arguments."""
    b = sub.add_parser("bench", help="time an agent's update and env steps/s here, estimate a run's wall-clock, "
                       "and compare the BLAS kernels the CPU allows")
    b.add_argument("algo", help="ddpg, td3 or sac")
    b.add_argument("--env", required=True, help="gymnasium id, e.g. BipedalWalker-v3")
    b.add_argument("--set", action="append", metavar="KEY=VALUE", help="agent setting over the preset's, "
                   "e.g. --set batch_size=64")
    b.add_argument("--repeats", type=int, default=20, help="timed update cycles, in [1, 10000] (default 20)")
    b.add_argument("--burst", type=int, default=1000, help="env steps of the timed training burst, in [1, 1000000] "
                   "(default 1000; rounded up to whole update_every cycles)")
    b.add_argument("--kernels", default="auto", help="auto (default): every OpenBLAS kernel the CPU's flags allow, "
                   "each measured in a child process; none: skip; or names, e.g. Haswell,Sandybridge")
    b.add_argument("--rounds", type=int, default=3, help="rounds of the kernel comparison, in [1, 100] (default 3)")
    b.add_argument("--quick", action="store_true", help="a few seconds: 3 repeats, bursts of 100 steps, "
                   "no kernel comparison")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--threads", type=int, help="BLAS threads for this process (default 1, as training)")
    b.set_defaults(func=cmd_bench)


def _add_watch(sub) -> None:
    """tinyrl watch's arguments."""
    w = sub.add_parser("watch", help="redraw a run's learning curve to a PNG as its progress.csv grows")
    w.add_argument("run", help="a run folder (training or finished)")
    w.add_argument("--out", help="PNG to write (default RUN/watch.png)")
    w.add_argument("--every", type=float, default=30.0, help="seconds between redraws, in [0.1, 86400] (default 30)")
    w.add_argument("--once", action="store_true", help="draw once and exit")
    w.add_argument("--tensorboard", metavar="LOGDIR", help="also write progress.csv's rows as TensorBoard "
                   "scalars to LOGDIR (needs pip install -e \".[tensorboard]\")")
    w.set_defaults(func=cmd_watch)
