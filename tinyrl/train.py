"""Training runs, shared by every agent: the loop, evaluation, logging, checkpoints and resuming.

The algorithm is in the agent (``agent.train_step(runner)`` is one pass of its pseudocode's loop body);
this file is the plumbing around it, written once.

A run folder holds:
    config.json      the run and agent settings used (and the machine)
    progress.csv     one row every ``log_every`` env steps: the run's columns (GLOSSARY), then whatever
                     the agent reports (its METRICS), then the evaluation
    episodes.csv     one row per finished training episode: step, return, length
    checkpoint.npz   everything needed to resume (networks, targets, Adam state, replay buffer, noise,
                     random-generator states, counters); rewritten atomically every checkpoint_every steps
    policy.npz       the latest policy (written at every evaluation and at the end)
    best_policy.npz  the policy with the best evaluation mean so far
"""

from __future__ import annotations

import csv
import json
import platform
import signal
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from .agents import AGENTS
from .buffers import ReplayBuffer
from .checkpoint import load_npz, save_npz
from .envs import ActionScaler, EnvRunner, input_dim, is_goal_env, make_env, obs_layout
from .errors import DivergedError, TinyRLError
from .evaluate import evaluate
from .her import HERBuffer
from .normalizer import Normalizer
from .policy import load_policy, save_policy
from .presets import preset

GLOSSARY = {
    "step": "environment steps so far",
    "episodes": "training episodes finished so far",
    "wall_s": "seconds of training, summed over resumed sessions",
    "steps_per_s": "environment steps per second since the previous row (including gradient steps)",
    "train_return": "mean return of the last 10 training episodes (with exploration noise, unshaped)",
    "train_success": "goal tasks: fraction of the last 10 training episodes whose last state met the goal",
    "eval_mean": "mean greedy (no-noise) return over eval_episodes separately seeded episodes",
    "eval_std": "standard deviation of those returns",
    "eval_success": "goal tasks: fraction of those episodes whose last step had info['is_success']",
}
RUN_COLUMNS = ["step", "episodes", "wall_s", "steps_per_s", "train_return"]
EVAL_COLUMNS = ["eval_mean", "eval_std"]
GOAL_COLUMNS = ("train_success", "eval_success")


def progress_columns(agent, goal_env: bool) -> list[str]:
    """progress.csv's header: the run's columns, the agent's own metrics, the evaluation."""
    columns = RUN_COLUMNS + list(agent.METRICS) + EVAL_COLUMNS
    if goal_env:
        columns.insert(len(RUN_COLUMNS), "train_success")
        columns.append("eval_success")
    return columns


@dataclass
class RunConfig:
    """Settings of a run that are not the agent's hyperparameters."""

    algo: str = "td3"
    """Agent name: "ddpg", "td3" or "sac"."""
    env: str = "Pendulum-v1"
    """Gymnasium environment id."""
    seed: int = 0
    """Seeds the agent's generator (init, noise, sampling) and the first env reset."""
    steps: int = 20_000
    """Total environment steps."""
    eval_every: int = 2_000
    """Env steps between greedy evaluations."""
    eval_episodes: int = 10
    """Episodes per evaluation; episode i is reset with seed eval_seed + i."""
    eval_seed: int = 1_000_000
    """Seed offset of the evaluation episodes (kept apart from training's)."""
    log_every: int = 1_000
    """Env steps between progress.csv rows."""
    checkpoint_every: int = 50_000
    """Env steps between checkpoints."""
    reward_min: float | None = None
    """Training-only reward shaping: rewards below it are raised to it. None (default): no shaping."""
    keep_snapshots: bool = True
    """Keep the policy of every evaluation as snapshots/policy-STEP.npz, so any point of a learning curve
    can be re-evaluated later on fresh episodes (a walker policy is about 300 kB)."""
    init_from: str | None = None
    """A finished run folder whose networks start this run (transfer, e.g. FetchReach -> FetchPush):
    see tinyrl.transfer. The hidden layers must match; inputs the tasks share are mapped by name."""


def build(run: RunConfig, agent_settings: dict):
    if run.algo not in AGENTS:
        raise TinyRLError(f"unknown algorithm '{run.algo}': choose one of {sorted(AGENTS)}")
    agent_cls, cfg_cls = AGENTS[run.algo]
    try:
        cfg = cfg_cls.from_dict(agent_settings)
    except (TypeError, ValueError) as e:
        raise TinyRLError(str(e)) from None
    env = make_env(run.env)
    layout = obs_layout(env)
    obs_dim, act_dim = input_dim(layout), env.action_space.shape[0]
    agent = agent_cls(obs_dim, act_dim, cfg, seed=run.seed, buffer=make_buffer(cfg, env, run.seed))
    return env, agent


def make_buffer(cfg, env, seed: int):
    """The buffer a run learns from: for a goal environment HER's episode buffer (unless cfg.her is
    "none"), else a uniform ReplayBuffer; with the input normaliser when cfg.normalize_obs (None: on for
    goal environments). A buffer made here draws from its own generator, seeded from the run's seed; the
agent's checkpoint saves that generator's state with its own."""
    layout, goal_env = obs_layout(env), is_goal_env(env)
    normalize = goal_env if cfg.normalize_obs is None else cfg.normalize_obs
    obs_dim, act_dim = input_dim(layout), env.action_space.shape[0]
    normalizer = Normalizer(obs_dim) if normalize else None
    rng = np.random.default_rng([seed, 1])
    if goal_env and cfg.her != "none":
        steps = env.spec.max_episode_steps if env.spec is not None else None
        if not steps:
            raise TinyRLError(f"{env.spec.id if env.spec else env}: HER needs a time limit (max_episode_steps)")
        try:
            return HERBuffer(layout["observation"], layout["desired_goal"], act_dim, cfg.buffer_size, steps,
                             env.unwrapped.compute_reward, strategy=cfg.her, k=cfg.her_k, rng=rng,
                             normalizer=normalizer)
        except ValueError as e:
            raise TinyRLError(f"HER buffer: {e}") from None
    if normalizer is not None:
        return ReplayBuffer(obs_dim, act_dim, cfg.buffer_size, rng=rng, normalizer=normalizer)
    return None                    # the agent builds its own uniform ReplayBuffer, drawing from its generator


def new_run(algo: str, env_id: str, out: Path, seed: int = 0, use_preset: bool = True,
            agent_overrides: dict | None = None, run_overrides: dict | None = None) -> Path:
    """Create a run folder with its config.json. Settings: paper defaults < preset < overrides."""
    p = preset(algo, env_id) if use_preset else {"agent": {}, "run": {}}
    run_values = {**p["run"], **(run_overrides or {}), "algo": algo, "env": env_id, "seed": seed}
    known = {f.name for f in fields(RunConfig)}
    if set(run_values) - known:
        raise TinyRLError(f"unknown run settings {sorted(set(run_values) - known)}; known: {sorted(known)}")
    run = RunConfig(**run_values)
    agent_settings = {**p["agent"], **(agent_overrides or {})}
    env, agent = build(run, agent_settings)          # validates everything before a folder is made
    if run.init_from:
        from .transfer import init_from_run
        init_from_run(agent, env, run.init_from)     # a source that does not fit fails here, not later
    env.close()
    out = Path(out)
    if (out / "config.json").exists():
        raise TinyRLError(f"{out} already holds a run; continue it with --resume {out} or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    config = {"run": asdict(run), "agent": agent.cfg.to_dict(), "preset": use_preset,
              "machine": {"python": platform.python_version(), "platform": platform.platform(),
                          "processor": platform.processor() or platform.machine(), "numpy": np.__version__}}
    (out / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    return out


def load_agent(run_dir):
    """The agent of a run folder, restored from its checkpoint: -> (agent, env, run config)."""
    run_dir = Path(run_dir)
    run, agent_settings = _read_config(run_dir)
    env, agent = build(run, agent_settings)
    arrays, _ = load_npz(run_dir / "checkpoint.npz", what="checkpoint")
    try:
        agent.load_state_dict(arrays)
    except (KeyError, ValueError) as e:
        raise TinyRLError(f"the checkpoint of {run_dir} does not match its config ({e})") from None
    return agent, env, run


def _read_config(run_dir: Path):
    path = run_dir / "config.json"
    if not path.is_file():
        raise TinyRLError(f"{run_dir} is not a run folder (no config.json)")
    try:
        config = json.loads(path.read_text())
        return RunConfig(**config["run"]), config["agent"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise TinyRLError(f"{path} is not a valid run config ({e})") from None


class _RunLock:
    """One training process per run folder: a second one (another sweep, a stray --resume) would
    interleave its rows and checkpoints with the first's. An flock on RUN/.lock, released on exit (and
    by the OS when a process dies, so a killed run never leaves a stale lock)."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / ".lock"

    def __enter__(self):
        import fcntl

        self.file = open(self.path, "a+")
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.close()
            raise TinyRLError(f"another tinyrl process is training in {self.path.parent}; wait for it to "
                              "finish (or stop it) before running this one") from None
        return self

    def __exit__(self, *exc):
        self.file.close()


class _StopFlag:
    """SIGINT/SIGTERM ask the loop to stop after the current step, so the checkpoint it writes is whole."""

    def __init__(self) -> None:
        self.stop = False

    def __enter__(self):
        self.previous = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        return self

    def _handler(self, signum, frame):
        if self.stop:                          # a second Ctrl-C stops at once (the checkpoint stays good)
            raise KeyboardInterrupt
        self.stop = True

    def __exit__(self, *exc):
        for s, h in self.previous.items():
            signal.signal(s, h)


def train(run_dir, steps: int | None = None, progress: bool = True) -> dict:
    """Train (or resume) the run in ``run_dir`` until ``steps`` env steps (default: its config's).

    Returns a summary; ``summary["stopped"]`` is True when SIGINT/SIGTERM stopped it early (after a
    checkpoint was written)."""
    run_dir = Path(run_dir)
    run, agent_settings = _read_config(run_dir)
    if steps is not None:
        run.steps = steps
    with _RunLock(run_dir):
        return _train(run_dir, run, agent_settings, progress)


def _train(run_dir: Path, run: RunConfig, agent_settings: dict, progress: bool) -> dict:
    env, agent = build(run, agent_settings)
    eval_env = make_env(run.env)
    ckpt_path = run_dir / "checkpoint.npz"
    state = {"step": 0, "episodes": 0, "wall_s": 0.0, "best_eval": -np.inf, "recent": [], "recent_success": []}
    if ckpt_path.exists():
        arrays, state = load_npz(ckpt_path, what="checkpoint")
        try:
            agent.load_state_dict(arrays)
        except (KeyError, ValueError) as e:
            raise TinyRLError(f"the checkpoint {ckpt_path} does not match this run's agent ({e})") from None
        # A resumed run starts a fresh episode: a simulator's state is not saved.
        runner = EnvRunner(env, seed=run.seed + 7919 * (state["step"] + 1), reward_min=run.reward_min)
        _truncate_csv(run_dir / "progress.csv", state["step"])
        _truncate_csv(run_dir / "episodes.csv", state["step"])
    else:
        if run.init_from:
            from .transfer import init_from_run
            init_from_run(agent, env, run.init_from)
        runner = EnvRunner(env, seed=run.seed, reward_min=run.reward_min)
    runner.episodes = state["episodes"]
    goal_env = is_goal_env(env)
    layout = obs_layout(env)
    progress_log = _CsvLog(run_dir / "progress.csv", progress_columns(agent, goal_env))
    episode_log = _CsvLog(run_dir / "episodes.csv", ["step", "return", "length"] + (["success"] if goal_env else []))
    recent = list(state["recent"])                      # returns of the last 10 training episodes
    recent_success = list(state.get("recent_success", []))   # and, for goal tasks, their successes
    step, wall0, t0 = state["step"], state["wall_s"], time.perf_counter()
    sums, last_row_step, last_row_time = {}, step, t0
    bar = _progress_bar(run, step, progress)
    policy_meta = {"run": str(run_dir)}

    def check_weights():
        for name, net in agent.nets.items():
            for k, v in net.params.items():
                if not np.all(np.isfinite(v)):
                    raise DivergedError(f"the {name} network's '{k}' holds NaN/inf at env step {step}; "
                                        "nothing was written at this step")

    def save_checkpoint():
        check_weights()                 # never write a non-finite state: the last good checkpoint stays
        state.update(step=step, episodes=runner.episodes, wall_s=wall0 + time.perf_counter() - t0, recent=recent,
                     recent_success=recent_success)
        save_npz(ckpt_path, agent.state_dict(), state)

    def save_policies(eval_mean=None):
        check_weights()
        save_policy(run_dir / "policy.npz", agent, run.env, env.action_space.low, env.action_space.high, layout,
                    {**policy_meta, "step": step, "eval_mean": eval_mean})
        if eval_mean is not None and run.keep_snapshots:
            (run_dir / "snapshots").mkdir(exist_ok=True)
            save_policy(run_dir / "snapshots" / f"policy-{step:08d}.npz", agent, run.env, env.action_space.low,
                        env.action_space.high, layout, {**policy_meta, "step": step, "eval_mean": eval_mean})
        if eval_mean is not None and eval_mean > state["best_eval"]:
            state["best_eval"] = eval_mean
            save_policy(run_dir / "best_policy.npz", agent, run.env, env.action_space.low,
                        env.action_space.high, layout, {**policy_meta, "step": step, "eval_mean": eval_mean})

    stopped = False
    with _StopFlag() as flag:
        try:
            while step < run.steps and not flag.stop:
                metrics = agent.train_step(runner)
                step += 1
                _check_finite(metrics, step)
                for k, v in metrics.items():
                    s = sums.setdefault(k, [0.0, 0])
                    s[0] += v
                    s[1] += 1
                for ret, length, success in runner.finished:
                    episode_log.write({"step": step, "return": round(ret, 3), "length": length,
                                       **({"success": success} if goal_env else {})})
                    recent = (recent + [ret])[-10:]
                    if success is not None:
                        recent_success = (recent_success + [success])[-10:]
                runner.finished.clear()
                do_eval = step % run.eval_every == 0 or step == run.steps
                if step % run.log_every == 0 or do_eval:
                    now = time.perf_counter()
                    row = {"step": step, "episodes": runner.episodes, "wall_s": round(wall0 + now - t0, 1),
                           "steps_per_s": round((step - last_row_step) / max(now - last_row_time, 1e-9), 1),
                           "train_return": round(float(np.mean(recent)), 2) if recent else ""}
                    if goal_env:
                        row["train_success"] = round(float(np.mean(recent_success)), 2) if recent_success else ""
                    for k in agent.METRICS:
                        row[k] = round(sums[k][0] / sums[k][1], 5) if k in sums else ""
                    sums, last_row_step, last_row_time = {}, step, now
                    if do_eval:
                        result = evaluate(agent_policy(agent, env), eval_env, run.eval_episodes, run.eval_seed)
                        returns = result.returns
                        row.update(eval_mean=round(float(returns.mean()), 2), eval_std=round(float(returns.std()), 2))
                        if result.successes is not None:
                            row["eval_success"] = round(float(result.successes.mean()), 3)
                        save_policies(float(returns.mean()))
                    progress_log.write(row)
                    bar.set_postfix_str(_postfix(row, state["best_eval"]), refresh=False)
                if step % run.checkpoint_every == 0 or step == run.steps:
                    save_checkpoint()
                bar.update(1)
            stopped = flag.stop
            if stopped:
                save_checkpoint()
                save_policies()
        except DivergedError as e:
            last = f"the last good checkpoint {ckpt_path} is kept" if ckpt_path.exists() else "no checkpoint was written yet"
            raise DivergedError(f"{e}. Training stopped at step {step}; {last}. Try lower learning rates.") from None
        finally:
            bar.close()
            progress_log.close()
            episode_log.close()
            env.close()
            eval_env.close()
    return {"run": str(run_dir), "step": step, "stopped": stopped, "best_eval": state["best_eval"],
            "wall_s": round(wall0 + time.perf_counter() - t0, 1)}


def _check_finite(metrics: dict, step: int) -> None:
    """A loss or estimate that turned NaN/inf means training diverged: stop before anything is saved."""
    bad = {k: v for k, v in metrics.items() if not np.isfinite(v)}
    if bad:
        raise DivergedError(f"{', '.join(f'{k} became {v}' for k, v in bad.items())} at env step {step} "
                            f"(the agent's other metrics: {metrics})")


def agent_policy(agent, env):
    """obs -> env action, greedy, straight from the live agent (what evaluation runs during training)."""
    scaler = ActionScaler(env.action_space.low, env.action_space.high)
    return lambda obs: scaler.to_env(agent.act_greedy(obs))


def _postfix(row, best):
    parts = [f"ret {row['train_return']}"] if row.get("train_return") != "" else []
    if row.get("eval_mean") is not None:
        parts.append(f"eval {row['eval_mean']}")
    if np.isfinite(best):
        parts.append(f"best {best:.1f}")
    return " ".join(parts)


def _progress_bar(run: RunConfig, step: int, enabled: bool):
    from tqdm import tqdm

    interactive = sys.stderr.isatty()
    return tqdm(total=run.steps, initial=step, unit="step", desc=f"{run.algo} {run.env}", disable=not enabled,
                mininterval=0.5 if interactive else 30.0, dynamic_ncols=True, smoothing=0.05)


class _CsvLog:
    """Append rows to a CSV (header written once), flushed after each row so a kill loses nothing."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        new = not path.exists() or path.stat().st_size == 0
        self.file = open(path, "a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=columns)
        if new:
            self.writer.writeheader()

    def write(self, row: dict) -> None:
        self.writer.writerow(row)
        self.file.flush()

    def close(self) -> None:
        self.file.close()


def _truncate_csv(path: Path, step: int) -> None:
    """On resume, drop rows logged after the checkpoint: the run continues from that step."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    kept = [rows[0]] + [r for r in rows[1:] if r and int(r[0]) <= step]
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(kept)


def eval_policy_path(path, env_id: str | None, episodes: int, seed: int):
    """Load a policy (run folder or .npz) and evaluate it: -> (Evaluation, env_id)."""
    policy = load_policy(path)
    env_id = env_id or policy.meta["env"]
    env = make_env(env_id)
    layout = obs_layout(env)
    if input_dim(layout) != policy.obs_dim or ("desired_goal" in layout) != ("desired_goal" in policy.layout):
        env.close()
        raise TinyRLError(f"the policy takes observations {policy.layout} but {env_id} gives {layout}: "
                          f"it was trained on {policy.meta['env']}")
    try:
        return evaluate(policy, env, episodes, seed), env_id
    finally:
        env.close()
