"""A run's kept snapshots, each evaluated greedily on the same fresh episodes, and the first one to reach a
success rate (goal tasks) or a mean return.

    python results/snapshot_evals.py runs/sac-FetchPush-v4-s1 --from 150000 --at-least 0.9 \\
        --out results/attempts/sac-FetchPush-v4-s1/snapshot_evals.json

Reads RUN/snapshots/policy-STEP.npz (``keep_snapshots``, on by default), evaluates every one from --from on
(to --to, inclusive: two processes, one core each, can split a long run's snapshots between them) with
``tinyrl.evaluate.eval_policy_path`` (episode i reset with --seed + i, as ``tinyrl eval`` does), and
writes one JSON record: the command, the episodes and seed, each snapshot's success rate (or None), mean
and standard deviation of its return, the first step at or above --at-least (on the success rate when the
environment reports one, on the mean return otherwise), the wall-clock and the machine's fingerprint.
"""

import argparse
import json
import re
import sys
import time
from pathlib import Path

from tinyrl.evaluate import eval_policy_path
from tinyrl.machine import fingerprint

SNAPSHOT = re.compile(r"policy-(\d+)\.npz$")


def snapshots(run: Path, start: int, stop: int | None = None) -> list[tuple[int, Path]]:
    """(step, path) of RUN/snapshots/policy-STEP.npz with start ≤ STEP (≤ stop, if given), in step order."""
    found = [(int(m.group(1)), p) for p in (run / "snapshots").glob("policy-*.npz") if (m := SNAPSHOT.search(p.name))]
    return sorted(s for s in found if s[0] >= start and (stop is None or s[0] <= stop))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a run folder with snapshots/")
    parser.add_argument("--from", dest="start", type=int, default=0, help="the first step to evaluate")
    parser.add_argument("--to", dest="stop", type=int, default=None, help="the last step to evaluate (default: all)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=100)
    parser.add_argument("--at-least", type=float, required=True,
                        help="report the first snapshot whose success rate (or mean return) is ≥ this")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    found = snapshots(args.run, args.start, args.stop)
    if not found:
        upto = "" if args.stop is None else f" and ≤ {args.stop}"
        parser.error(f"{args.run}/snapshots holds no policy-STEP.npz with STEP ≥ {args.start}{upto}; "
                     "was the run made with keep_snapshots off?")
    if not args.out.parent.is_dir():
        parser.error(f"--out {args.out}: there is no folder {args.out.parent}; make it first")

    started, rows, first = time.perf_counter(), [], None
    for step, path in found:
        result, _ = eval_policy_path(path, None, episodes=args.episodes, seed=args.seed)
        success = None if result.successes is None else float(result.successes.mean())
        score = success if success is not None else float(result.returns.mean())
        rows.append({"step": step, "success_rate": success, "mean": round(float(result.returns.mean()), 3),
                     "std": round(float(result.returns.std()), 3)})
        if first is None and score >= args.at_least:
            first = step
        print(f"{step:>9}: success {success}, mean {result.returns.mean():.2f}", flush=True)
    record = {"command": "python results/snapshot_evals.py " + " ".join(sys.argv[1:] if argv is None else argv),
              "episodes": args.episodes, "seed": args.seed, "snapshots": rows,
              f"first_at_least_{args.at_least:g}": first, "wall_s": round(time.perf_counter() - started, 1),
              "machine": fingerprint()}
    args.out.write_text(json.dumps(record, indent=1) + "\n")
    print(f"first snapshot ≥ {args.at_least:g}: {first}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
