"""``tinyrl bench``: how fast an agent trains on this machine, and whether another BLAS kernel is faster.

For an agent and an environment, at its preset's sizes (networks, minibatch; ``--set`` changes them):

- **one gradient step** (``agent.update``), timed ``repeats`` times, each time over one whole cycle of
  the agent's delays (TD3: two gradient steps, one of them with the actor step); the median, in ms per
  gradient step;
- **env steps/s end to end**: a burst of the real training step (act, env.step, store, and its
  gradient steps), in whole ``update_every`` cycles; a burst of the random warm-up (act at random,
  store, no gradient step); and greedy steps (an evaluation's: actor forward and env.step);
- **the BLAS** in use: library, kernel and threads (``tinyrl.machine.fingerprint``);
- **a run's wall-clock** (``estimate``): the warm-up's steps at the warm-up rate, the rest at the
  training rate, and beside them an upper bound on the evaluations (every episode to its time limit).

The kernel: OpenBLAS picks one when it loads, and it is not always the fastest at an update's small
products. ``--kernels`` (``tinyrl.kernels``) measures the others the CPU allows, each in a process of its
own, and says when one is clearly faster and how to train with it.
"""

from __future__ import annotations

import math
import os
import statistics
import time

from .errors import TinyRLError
from .machine import describe, fingerprint


def estimate(steps: int, start_steps: int, warmup_rate: float, train_rate: float,
             eval_steps_max: int = 0, greedy_rate: float = math.inf) -> dict:
    """A run's wall-clock in seconds from measured rates (env steps/s): the first min(start_steps,
    steps) steps at the warm-up's rate, the rest at the training rate; the evaluations apart, as an
    upper bound (``eval_steps_max`` greedy steps at ``greedy_rate``)."""
    warm = min(start_steps, steps)
    warmup_s, train_s = warm / warmup_rate, (steps - warm) / train_rate
    eval_s = eval_steps_max / greedy_rate
    return {"warmup_s": warmup_s, "train_s": train_s, "total_s": warmup_s + train_s,
            "eval_max_s": eval_s, "total_max_s": warmup_s + train_s + eval_s}


def make_agent(algo: str, env_id: str, agent_overrides: dict | None = None, buffer_size: int = 100_000):
    """(env, agent, run, settings) as ``tinyrl train ALGO --env ENV`` would build them (preset, then the
    overrides), but with a replay buffer of at most ``buffer_size``: an update's cost does not depend on
    the buffer's capacity, and a bench should not take a run's memory."""
    from .presets import preset
    from .train import RunConfig, build, refuse_buffer_settings

    p = preset(algo, env_id)
    try:
        run = RunConfig.from_dict({**p["run"], "algo": algo, "env": {"id": env_id, **p["env"]}, "seed": 0})
        run.buffer_size = min(run.buffer_size, buffer_size)
    except ValueError as e:
        raise TinyRLError(str(e)) from None
    refuse_buffer_settings(agent_overrides or {}, advice=(  # build() would name --run-set, which bench lacks
        "--set {key}: a replay buffer setting, and tinyrl bench times updates, whose cost does not depend on it "
        "(its buffer holds at most 100,000 transitions); drop it"))
    settings = {**p["agent"], **(agent_overrides or {})}
    env, agent = build(run, settings)
    return env, agent, run, settings


def _cycle(agent) -> int:
    """Gradient steps in one cycle of the agent's delays (TD3: policy_delay, one of them with the actor)."""
    return int(getattr(agent.cfg, "policy_delay", 1))


def time_updates(agent, repeats: int) -> list[float]:
    """ms per gradient step, ``repeats`` times, each over one cycle of ``_cycle(agent)`` updates (after a
    few untimed ones: first calls allocate)."""
    n = _cycle(agent)
    for _ in range(2 * n):
        agent.update()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            agent.update()
        times.append((time.perf_counter() - t0) / n * 1e3)
    return times


def _rate(fn, steps: int) -> float:
    """Calls per second of ``fn`` over ``steps`` calls."""
    t0 = time.perf_counter()
    for _ in range(steps):
        fn()
    return steps / max(time.perf_counter() - t0, 1e-9)


def episode_limit(env) -> int:
    """The environment's time limit in steps (1,000 if it has none)."""
    return env.spec.max_episode_steps if env.spec is not None and env.spec.max_episode_steps else 1000


def warmup_steps(agent, env, asked: int) -> int:
    """At least ``asked`` random steps, and enough for a minibatch of whole episodes (HER samples only
    from complete ones): a minibatch and one episode more."""
    return max(asked, agent.cfg.batch_size + episode_limit(env))


def fill(agent, runner, steps: int) -> float:
    """``steps`` warm-up steps (uniform random actions, stored, no gradient step): -> env steps/s."""
    agent.cfg.start_steps = agent.counters["env_steps"] + steps     # these steps are the warm-up
    return _rate(lambda: agent.train_step(runner), steps)


def measure(algo: str, env_id: str, agent_overrides: dict | None = None, repeats: int = 20, burst: int = 1000,
            warmup: int = 1000, greedy: int = 500) -> dict:
    """Everything ``tinyrl bench`` reports but the kernels: see the module docstring. The bursts are env
    steps: ``warmup`` random ones first (at least a minibatch and an episode), then ``burst`` training
    steps (rounded up to whole update_every cycles), ``greedy`` evaluation steps."""
    from .envs import EnvRunner, make_env, reset_keeps_state

    env, agent, run, settings = make_agent(algo, env_id, agent_overrides)
    fresh = (lambda: make_env(run.env, training=True)) if reset_keeps_state(env) else None
    runner = EnvRunner(env, seed=run.seed, new_env=fresh)
    try:
        cfg = agent.cfg
        preset_start = cfg.start_steps
        warmup = warmup_steps(agent, env, warmup)
        warmup_rate = fill(agent, runner, warmup)
        update_ms = time_updates(agent, repeats)
        cycle = cfg.update_every
        burst = max(cycle, math.ceil(burst / cycle) * cycle)
        for _ in range(min(burst, 2 * cycle)):                          # untimed: the first gradient steps
            agent.train_step(runner)
        train_rate = _rate(lambda: agent.train_step(runner), burst)
        greedy_rate = _rate(lambda: runner.step(agent.act_greedy(runner.obs)), greedy)
        episode = episode_limit(env)
    finally:
        runner.env.close()
    evals = math.ceil(run.steps / run.eval_every)
    eval_steps_max = evals * run.eval_episodes * episode
    fp = fingerprint()
    return {
        "algo": algo, "env": env_id, "machine": describe(fp),
        "blas": {k: fp.get(k) for k in ("blas", "blas_kernel", "blas_version", "blas_threads")},
        "load": _load(), "sizes": {"hidden": list(cfg.hidden), "batch_size": cfg.batch_size,
                                   "obs_dim": agent.obs_dim, "act_dim": agent.act_dim},
        "update_ms": statistics.median(update_ms), "update_ms_all": update_ms, "update_cycle": _cycle(agent),
        "gradient_steps_per_env_step": cfg.gradient_steps / cycle,
        "rates": {"warmup": warmup_rate, "train": train_rate, "greedy": greedy_rate},
        "bursts": {"warmup": warmup, "train": burst, "greedy": greedy},
        "run": {"steps": run.steps, "start_steps": preset_start, "eval_every": run.eval_every,
                "eval_episodes": run.eval_episodes, "episode_limit": episode, "eval_steps_max": eval_steps_max},
        "estimate": estimate(run.steps, preset_start, warmup_rate, train_rate, eval_steps_max, greedy_rate),
        "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in settings.items()},
    }


def _load() -> dict:
    """The load average over the last minute beside the number of CPUs: a loaded machine's times are slow."""
    try:
        load = os.getloadavg()[0]
    except (OSError, AttributeError):
        load = None
    return {"load_1min": load, "cpus": os.cpu_count()}


def duration(seconds: float) -> str:
    """'2 h 05 min', '7 min 30 s' or '42 s'."""
    s = round(seconds)
    if s >= 3600:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    if s >= 60:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{seconds:.0f} s" if seconds >= 10 else f"{seconds:.1f} s"


def kernel_advice(suggestion: dict, algo: str, env_id: str) -> str:
    """What to do with ``tinyrl.kernels.suggest_kernel``'s answer, in words."""
    kernel = suggestion.get("kernel")
    if kernel is None:
        return f"kernel: {suggestion['reason']}."
    return (f"kernel: {suggestion['reason']}. To train with it, set the variable for the run's process (OpenBLAS "
            f"reads it when it loads): OPENBLAS_CORETYPE={kernel} tinyrl train {algo} --env {env_id}. The run's "
            f"config.json then records blas_kernel {kernel}; resume it with the same variable, since another "
            "kernel rounds differently and the run would no longer continue bit for bit. Only for training on "
            "this CPU: never in tests or CI, and never a kernel the CPU's flags do not allow.")


def report(r: dict, kernels: dict | None = None) -> str:
    """``measure``'s result (and ``compare_kernels``') as lines a person reads."""
    sz, rates, run, est = r["sizes"], r["rates"], r["run"], r["estimate"]
    load = r["load"]
    lines = [f"tinyrl bench {r['algo']} --env {r['env']}", f"machine: {r['machine']}"]
    if load["load_1min"] is not None:
        busy = load["load_1min"] > 1.5                   # more than this process and a little
        lines.append(f"load: {load['load_1min']:.1f} over the last minute on {load['cpus']} CPUs"
                     + (" (the machine is busy: these times are slower than an idle core's; compare ratios "
                        "measured together)" if busy else ""))
    hidden, g = "-".join(str(h) for h in sz["hidden"]), r["gradient_steps_per_env_step"]
    times = r["update_ms_all"]
    lines += [
        f"sizes: obs {sz['obs_dim']}, act {sz['act_dim']}, hidden {hidden}, batch {sz['batch_size']}",
        f"one gradient step: {r['update_ms']:.2f} ms (median of {len(times)} cycles of {r['update_cycle']} "
        f"gradient step{'s' if r['update_cycle'] != 1 else ''}; fastest {min(times):.2f}, slowest {max(times):.2f})",
        f"env steps/s: {rates['train']:.0f} training ({r['bursts']['train']} steps, "
        f"{g:g} gradient step{'s' if g != 1 else ''} per env step), {rates['warmup']:.0f} in the random "
        f"warm-up, {rates['greedy']:.0f} greedy (evaluation)",
        f"a run of {run['steps']:,} steps (the preset's): about {duration(est['total_s'])} "
        f"(warm-up {run['start_steps']:,} steps: {duration(est['warmup_s'])}; then {duration(est['train_s'])}), "
        f"plus at most {duration(est['eval_max_s'])} of evaluations ({math.ceil(run['steps'] / run['eval_every'])}"
        f" × {run['eval_episodes']} episodes of up to {run['episode_limit']:,} steps)",
    ]
    if kernels is not None:
        default = kernels["default"]
        parts = [f"{name}{' (default)' if name == default else ''} {statistics.median(ms):.2f}"
                 for name, ms in kernels["rounds"].items()]
        n = len(next(iter(kernels["rounds"].values())))
        lines.append(f"kernels, ms per gradient step (median of {n} rounds in turns, each a new process): "
                     + ", ".join(parts))
        odd = {k: v for k, v in kernels["loads"].items() if v != k}
        if odd:
            lines.append("  (OPENBLAS_CORETYPE=" + ", ".join(f"{k} loads {v}" for k, v in odd.items()) + " here)")
        lines.append(kernel_advice(kernels["suggestion"], r["algo"], r["env"]))
    return "\n".join(lines)
