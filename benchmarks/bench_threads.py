"""Env steps per second of a training process with 1 and with 2 BLAS threads (``tinyrl train --threads``),
one process at a time, on Pendulum-v1 and BipedalWalker-v3: what ``--threads`` buys when the process
has the machine to itself. (Two processes side by side, each with 2 threads on 2 cores, fight over them;
the README records what that costs.)

Each measurement is ``tinyrl train td3 --env ENV --steps S --set start_steps=1000 --threads N`` in a child
process; its figure is the median of the progress rows' steps/s after the random warm-up. The order
alternates (1, 2, 2, 1) so a slow drift of the machine hits both thread counts alike.

    python benchmarks/bench_threads.py                  # ~4 min on an idle 2-vCPU machine
    python benchmarks/bench_threads.py Pendulum-v1      # one environment
"""

import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def steps_per_s(env: str, steps: int, threads: int) -> float:
    with tempfile.TemporaryDirectory() as scratch:
        run = Path(scratch) / "run"
        env_vars = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
        subprocess.run([sys.executable, "-m", "tinyrl.cli", "train", "td3", "--env", env, "--out", str(run),
                        "--steps", str(steps), "--set", "start_steps=1000", "--eval-every", str(steps),
                        "--eval-episodes", "1", "--run-set", "log_every=500", "--threads", str(threads),
                        "--no-progress"], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                       env=env_vars)
        with open(run / "progress.csv", newline="") as f:
            rows = [r for r in csv.DictReader(f) if int(r["step"]) > 1500 and r["steps_per_s"]]
        return statistics.median(float(r["steps_per_s"]) for r in rows)


def main() -> int:
    envs = sys.argv[1:] or ["Pendulum-v1", "BipedalWalker-v3"]
    print(f"{os.cpu_count()} vCPU; load average before: {os.getloadavg()[0]:.2f}")
    for env, steps in ((env, 4000) for env in envs):
        figures = {1: [], 2: []}
        t0 = time.perf_counter()
        for threads in (1, 2, 2, 1):
            figures[threads].append(steps_per_s(env, steps, threads))
        one, two = statistics.mean(figures[1]), statistics.mean(figures[2])
        print(f"{env:<18} 1 thread {one:6.1f} env steps/s ({figures[1][0]:.1f}, {figures[1][1]:.1f});  2 threads "
              f"{two:6.1f} ({figures[2][0]:.1f}, {figures[2][1]:.1f});  2 / 1 = {two / one:.2f}  "
              f"[{time.perf_counter() - t0:.0f} s]")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
