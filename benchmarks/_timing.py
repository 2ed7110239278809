"""Shared timing helpers for the benchmark scripts: best-of-repeats wall-clock and this machine's peak.

Thread counts are pinned to 1 before numpy (and torch) load, so both frameworks get the same core.
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


def best_time(fn, repeats=7, number=50, warmup=20):
    """Seconds per call: the best of `repeats` means over `number` calls (the least disturbed one)."""
    for _ in range(warmup):
        fn()
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def best_times(fns: dict, rounds=7, number=25, warmup=10) -> dict:
    """Seconds per call of each function, timed in turns: every round times `number` calls of each (the
    order rotating from round to round), and each keeps its best round. Taking turns means a disturbance on a shared machine
    (another process, a frequency change) hits every contender alike, so their ratios stay fair."""
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    best = dict.fromkeys(fns, float("inf"))
    names = list(fns)
    for r in range(rounds):
        for name in names[r % len(names):] + names[:r % len(names)]:     # each round starts one further on
            fn = fns[name]
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / number)
    return best


def peak_gflops(n=2048):
    """float32 GFLOP/s of one large square matmul: the most this core's BLAS can do."""
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((n, n), dtype=np.float32), rng.standard_normal((n, n), dtype=np.float32)
    return 2 * n ** 3 / best_time(lambda: a @ b, repeats=5, number=3, warmup=2) / 1e9


def torch_or_none():
    try:
        import torch
    except ImportError:
        return None
    torch.set_num_threads(1)
    return torch


def machine():
    """The CPU, its SIMD level and BLAS kernel as tinyrl.machine records them: a speed means nothing
    without them (the same code ran several times slower on an AMD EPYC's AVX2 kernels)."""
    from tinyrl.machine import describe, fingerprint
    return f"{describe(fingerprint())}, {os.cpu_count()} vCPU, Python {platform.python_version()}"
