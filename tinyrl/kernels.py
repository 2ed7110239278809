"""Which OpenBLAS kernel runs an update fastest here: measured in child processes, one per kernel.

OpenBLAS picks its matrix-product kernel once, when it loads, from the CPU, or from the variable
``OPENBLAS_CORETYPE`` when it is set, and the one it picks is not always the fastest at an update's small
products: on an AMD EPYC with AVX2, OpenBLAS's Haswell kernel ran the walker's TD3 update in 46 ms and
its Sandybridge kernel in 24 ms. Since the variable is read at load, another kernel can only be measured
in a new process started with it; ``compare_kernels`` starts one per kernel that the CPU's flags allow
(``candidate_kernels``, and the default one, in this process's environment), taking turns round after round so
that the machine's load hits them alike, and ``suggest_kernel`` names another kernel only when it was
clearly faster: ``MARGIN`` faster by the median, and faster in every round.

Only those child processes see ``OPENBLAS_CORETYPE``: tinyrl never sets it in its own process (a kernel
whose instructions the CPU lacks would crash it, and a run's bits depend on its kernel: a run trained
with one kernel resumes bit for bit only with the same one). ``python -m tinyrl.kernels`` is the child.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

from .errors import TinyRLError
from .machine import one_thread_environment

MARGIN = 0.10
"""Another kernel is suggested only if its median is at least this fraction below the current one's
(and it was faster in every round): smaller differences are within what a loaded machine moves."""

# (kernel, the /proc/cpuinfo flags it needs), in OpenBLAS's names for OPENBLAS_CORETYPE (x86-64 only).
KERNEL_FLAGS = (
    ("Sandybridge", {"avx"}),
    ("Haswell", {"avx2", "fma"}),
    ("Zen", {"avx2", "fma"}),                                  # AMD only (see candidate_kernels)
    ("SkylakeX", {"avx512f", "avx512bw", "avx512dq", "avx512vl", "avx512cd"}),
    ("Cooperlake", {"avx512f", "avx512bw", "avx512dq", "avx512vl", "avx512cd", "avx512_bf16"}),
    ("SapphireRapids", {"avx512f", "avx512bw", "avx512dq", "avx512vl", "avx512cd", "avx512_bf16", "avx512_fp16",
                        "amx_tile"}),
)


def cpu_flags() -> tuple[str, set[str]]:
    """(vendor, flags) of this CPU from /proc/cpuinfo; ("", set()) where there is none (macOS)."""
    try:
        with open("/proc/cpuinfo") as f:
            fields = dict(line.split(":", 1) for line in f if ":" in line)
    except OSError:
        return "", set()
    fields = {k.strip(): v.strip() for k, v in fields.items()}
    return fields.get("vendor_id", ""), set(fields.get("flags", "").split())


def candidate_kernels(vendor: str, flags: set[str]) -> list[str]:
    """The OpenBLAS kernels whose instructions this CPU has (Zen only on an AMD CPU), oldest first."""
    return [kernel for kernel, needs in KERNEL_FLAGS
            if needs <= flags and (kernel != "Zen" or vendor == "AuthenticAMD")]


def suggest_kernel(current: str, rounds: dict[str, list[float]], margin: float = MARGIN) -> dict:
    """Which kernel to train with, from per-round ms of one update (``rounds``: kernel -> one median per
    round, the rounds taken in turns; ``current``: the kernel this machine loads by default, a key).

    -> {"kernel": the suggestion or None, "speedup": current median / its median, "reason": a sentence}.
    A kernel is suggested when its median is at least ``margin`` below the current one's and it was
    faster in every round; else None (the current kernel is as good, or the difference is noise)."""
    if current not in rounds or not rounds[current]:
        return {"kernel": None, "speedup": None, "reason": f"the current kernel {current} was not measured"}
    medians = {k: statistics.median(v) for k, v in rounds.items() if v}
    base = medians[current]
    best = min(medians, key=medians.__getitem__)
    if best == current:
        return {"kernel": None, "speedup": 1.0, "reason": f"the current kernel {current} was the fastest"}
    speedup = base / medians[best]
    every = all(b < c for b, c in zip(rounds[best], rounds[current]))
    if medians[best] <= (1 - margin) * base and every:
        return {"kernel": best, "speedup": speedup,
                "reason": f"{best} ran the update {speedup:.2f}x as fast as {current}, faster in every round"}
    why = "not faster in every round" if not every else f"less than {margin:.0%} faster"
    return {"kernel": None, "speedup": speedup,
            "reason": f"{best} was {speedup:.2f}x as fast as {current}, {why}: keep {current}"}


def _child_env(kernel: str | None) -> dict[str, str]:
    """The environment of a child process: ours, one BLAS thread, and OPENBLAS_CORETYPE = ``kernel``.
    None: ours as it is, so OpenBLAS picks as it does for every tinyrl run started from this shell (by the
    CPU, or by an OPENBLAS_CORETYPE the user or the machine already set: some machines set one)."""
    env = dict(os.environ)
    env.update(one_thread_environment())
    package_root = str(Path(__file__).resolve().parents[1])           # this tinyrl, not another installed one
    env["PYTHONPATH"] = os.pathsep.join([package_root] + [p for p in [env.get("PYTHONPATH")] if p])
    if kernel is not None:
        env["OPENBLAS_CORETYPE"] = kernel
    return env


def run_child(kernel: str | None, job: dict, timeout: float = 600) -> dict:
    """Run ``python -m tinyrl.kernels JOB`` with ``kernel``: -> its JSON answer, or {"error": why}."""
    try:
        out = subprocess.run([sys.executable, "-m", "tinyrl.kernels", json.dumps(job)], env=_child_env(kernel),
                             capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"no answer in {timeout:.0f} s"}
    if out.returncode != 0:
        lines = (out.stderr or "").strip().splitlines()
        return {"error": f"exit code {out.returncode}" + (f": {lines[-1]}" if lines else "")}
    return json.loads(out.stdout.strip().splitlines()[-1])


def compare_kernels(algo: str, env_id: str, agent_overrides: dict | None, kernels: list[str], rounds: int = 3,
                    repeats: int = 10, warmup: int = 1000, progress=None) -> dict:
    """ms of one update under each kernel, measured in child processes taking turns for ``rounds``.

    First each kernel asked for is loaded once (``OPENBLAS_CORETYPE`` = it) to see what OpenBLAS makes
    of it: a name this build maps to another kernel (Zen to Haswell, a kernel it was built without to
    the default) is measured once, under the kernel it loads. -> {"default": the kernel a child loads in
    this process's environment, "loads": {asked: loaded or an error}, "rounds": {kernel: [median ms per round]},
    "suggestion": ``suggest_kernel``'s answer}."""
    say = progress or (lambda text: None)
    default = run_child(None, {"probe": True})
    if "error" in default:
        raise TinyRLError(f"cannot start a child process to measure the kernels: {default['error']}")
    loads: dict[str, str] = {}
    contenders: dict[str, str | None] = {default["kernel"]: None}   # loaded kernel -> the variable giving it
    for kernel in kernels:
        answer = run_child(kernel, {"probe": True})
        loads[kernel] = str(answer.get("kernel", answer.get("error")))
        if "kernel" in answer and answer["kernel"] not in contenders:
            contenders[answer["kernel"]] = kernel
    job = {"algo": algo, "env": env_id, "set": agent_overrides or {}, "repeats": repeats, "warmup": warmup}
    times: dict[str, list[float]] = {name: [] for name in contenders}
    names = list(contenders)
    for r in range(rounds):
        for name in names[r % len(names):] + names[:r % len(names)]:       # each round starts one further on
            answer = run_child(contenders[name], job)
            if "error" in answer:
                raise TinyRLError(f"measuring the {name} kernel failed: {answer['error']}")
            times[name].append(statistics.median(answer["update_ms"]))
            say(f"round {r + 1}/{rounds}: {name} {times[name][-1]:.2f} ms")
    return {"default": default["kernel"], "loads": loads, "variables": contenders, "rounds": times,
            "suggestion": suggest_kernel(default["kernel"], times)}


def _child(job: dict) -> dict:
    """What a child process answers: the kernel it loaded, and for a measuring job the update's times."""
    from .machine import blas_info

    answer: dict = {"kernel": blas_info()["blas_kernel"]}
    if not job.get("probe"):
        from .bench import fill, make_agent, time_updates, warmup_steps
        from .envs import EnvRunner

        env, agent, run, _ = make_agent(job["algo"], job["env"], job["set"])
        runner = EnvRunner(env, seed=run.seed)
        try:
            fill(agent, runner, warmup_steps(agent, env, job["warmup"]))
            answer["update_ms"] = time_updates(agent, job["repeats"])
        finally:
            runner.env.close()
    return answer


if __name__ == "__main__":
    print(json.dumps(_child(json.loads(sys.argv[1]))))
