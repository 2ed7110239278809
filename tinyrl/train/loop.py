"""The training loop, shared by every agent: restore (from the checkpoint, if there is one), then step,
log, evaluate and checkpoint until the run's last step.

The algorithm is in the agent (``agent.train_step(runner)`` is one pass of its pseudocode's loop body);
this file is the plumbing around it, written once. One env step of the loop, in order:
    1. the agent's train step (an env step, and the gradient steps due), its metrics checked finite
    2. finished training episodes to episodes.csv
    3. every log_every steps, a progress.csv row (every eval_every steps, with a greedy evaluation,
       and the policy files written)
    4. every checkpoint_every steps (and at the last), checkpoint.npz
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..checkpoint import atomic_write_bytes, load_npz, read_meta, remove_stale_temp, save_npz
from ..envs import EnvRunner, is_goal_env, make_env, obs_layout, reset_keeps_state
from ..errors import DivergedError, TinyRLError
from ..evaluate import agent_policy, evaluate
from ..policy import save_policy
from .checks import check_arrays, check_finite, check_outputs, check_policy
from .config import RunConfig, build
from .folder import RunLock, init_from_run, parse_config, read_config
from .logs import CsvLog, episode_columns, kept_rows, note, postfix, progress_bar, progress_columns
from .resume import apply_changes, check_restart_loses_nothing
from .signals import StopFlag


def train(run_dir, steps: int | None = None, progress: bool = True, changes: dict | None = None,
          callback: Callable[[dict], object] | None = None) -> dict:
    """Train (or resume) the run in ``run_dir`` until ``steps`` env steps (default: its config's).

    ``steps`` is for this call only. ``changes`` ({"run": {...}, "agent": {...}}, what ``tinyrl train
    --resume`` was given) are settings to change from here on: those in ``RESUMABLE`` are checked, and
    once the checkpoint has loaded and the logs have been checked (so only a resume that goes on records
    them), saved in config.json (with the step they took effect at, under "changes") and reported; any
    other that differs from the run's own is a TinyRLError, before anything is written.

    ``callback``, if given, is called with a small dict after each progress.csv row (``_Session.callback_info``
    says what it holds); when it returns False the run stops there, as ``stop_at`` stops it.

    Returns a summary; ``summary["stopped"]`` is True when SIGINT/SIGTERM stopped it early (after a
    checkpoint was written); ``summary["early_stop"]`` says why a run ended before its last step on its
    own (``stop_at``, ``stop_at_success`` or the callback), else None. Either way the checkpoint and the
    policy files are those of the step it stopped at, and the run resumes from there."""
    run_dir = Path(run_dir)
    check_restart_loses_nothing(run_dir, read_config(run_dir))   # before the lock: a refusal leaves no file
    with RunLock(run_dir):
        config = read_config(run_dir)
        check_restart_loses_nothing(run_dir, config)    # again, now that no other process can write here
        ckpt_path = run_dir / "checkpoint.npz"
        at_step = int(read_meta(ckpt_path, what="checkpoint").get("step", 0)) if ckpt_path.exists() else 0
        save_changes = None
        if changes or ckpt_path.exists():          # a resume: what it changes, and where it runs
            config, save_changes = apply_changes(run_dir, config, changes or {}, at_step)
        run, agent_settings = parse_config(config, run_dir / "config.json")
        if steps is not None:
            try:
                run.steps = RunConfig.VALID["steps"].check("steps", steps)
            except ValueError as e:
                raise TinyRLError(str(e)) from None
        if run.steps < at_step:
            raise TinyRLError(f"the run in {run_dir} is already at step {at_step}, past steps = {run.steps}; "
                              f"to go on, ask for more (--steps)")
        for folder in (run_dir, run_dir / "snapshots"):
            remove_stale_temp(folder)                    # left by a process killed while writing
        env, agent = build(run, agent_settings)
        try:
            return _loop(run_dir, run, env, agent, progress, save_changes, callback)
        finally:
            env.close()


def _loop(run_dir: Path, run: RunConfig, env, agent, progress: bool, save_changes: Callable | None = None,
          callback: Callable[[dict], object] | None = None) -> dict:
    """The training loop, from the checkpoint if there is one. Everything is read and checked (the
    checkpoint, the episode replay, the logs) before the first write: ``save_changes`` (the settings a
    resume changes), then the logs cut back to the checkpoint."""
    state, runner = restore(run_dir, run, env, agent)
    step = int(state["step"])
    goal_env = is_goal_env(env)
    logs = {run_dir / "progress.csv": progress_columns(agent, goal_env),
            run_dir / "episodes.csv": episode_columns(goal_env)}
    cut_logs(logs, step, save_changes)
    if run.env.action_repeat != 1 and step == 0:
        note(f"action_repeat = {run.env.action_repeat}: each of the {run.steps:,} steps is {run.env.action_repeat} "
             "env steps; every count in the logs is of these agent steps, the time limit of env steps")
    if step >= run.steps:
        note(f"the run in {run_dir} is already at step {step} of {run.steps}; nothing to do (extend it "
             f"with --resume {run_dir} --steps N)")
    return _Session(run_dir, run, env, agent, runner, state, logs, progress, callback).run_to_end()


def restore(run_dir: Path, run: RunConfig, env, agent) -> tuple[dict, EnvRunner]:
    """Where the run goes on from: -> (the saved counters and sums, the env runner). From the checkpoint
    if there is one (the agent loaded, the episode in progress replayed), else from step 0 (the agent
    started from ``run.init_from``'s networks when it is set)."""
    ckpt_path = run_dir / "checkpoint.npz"
    # An episode must not depend on the episodes before it (or a resumed run could not repeat it): where
    # an env's reset keeps simulator state, each episode gets a new env (see EnvRunner). Each evaluation
    # likewise makes its own env.
    fresh = (lambda: make_env(run.env, training=True)) if reset_keeps_state(env) else None
    state: dict[str, Any] = {"step": 0, "episodes": 0, "wall_s": 0.0, "best_eval": None, "recent": [],
                             "recent_success": [], "sums": {}}
    if not ckpt_path.exists():
        if run.init_from:
            init_from_run(agent, env, run.init_from)
        return state, EnvRunner(env, seed=run.seed, new_env=fresh)
    arrays, saved = load_npz(ckpt_path, what="checkpoint")
    state.update(saved)
    try:
        agent.load_state_dict(arrays)
    except (KeyError, ValueError) as e:
        raise TinyRLError(f"the checkpoint {ckpt_path} does not match this run's agent ({e})") from None
    runner = EnvRunner(env, seed=run.seed, episodes=state["episodes"], new_env=fresh)
    runner_state = {k[len("runner/"):]: v for k, v in arrays.items() if k.startswith("runner/")}
    del arrays
    if not runner_state:
        note(f"{ckpt_path} was written by an older tinyrl, without the episode in progress: training goes "
             f"on from step {state['step']} with a new episode (not bit for bit the uninterrupted run)")
        _drop_partial_episode(agent.buffer)
    else:
        try:
            exact = runner.load_state_dict(runner_state)
        except (KeyError, ValueError) as e:
            raise TinyRLError(f"the checkpoint {ckpt_path} has a broken episode record ({e})") from None
        if not exact:
            note(f"the simulator did not replay the episode in progress at step {state['step']} exactly; "
                 "it starts again from its first state (the run goes on, not bit for bit)")
            _drop_partial_episode(agent.buffer)
    return state, runner


def _drop_partial_episode(buffer) -> None:
    """An episode buffer (HER) halfway through an episode that will not go on: forget the steps written
    so far (its slot is not sampleable until the episode closes), so the next episode starts the slot
    afresh instead of growing past the time limit. An episode filter forgets the episode it holds back.
    A transition buffer has nothing to drop."""
    if getattr(buffer, "step", 0):
        buffer.step = 0
    if hasattr(buffer, "drop_episode"):
        buffer.drop_episode()


def cut_logs(logs: dict[Path, list[str]], step: int, save_changes: Callable | None) -> None:
    """Cut each CSV log back to the checkpoint at ``step`` (both checked first, so a refusal changes
    nothing); the settings a resume changes are saved in between, once nothing can refuse it."""
    kept = {path: kept_rows(path, step, columns) for path, columns in logs.items()}    # both checked first
    if save_changes is not None:
        save_changes()
    dropped = 0
    for path, (data, count) in kept.items():
        if data is not None:
            atomic_write_bytes(path, data)
        dropped += count
    if dropped:
        where = f"the checkpoint at step {step}" if step else "step 0 (there was no checkpoint yet)"
        note(f"resuming from {where}: dropped {dropped} CSV rows logged after it")


class _Session:
    """One session of training a run, from the step it restored to the end (or a stop): the agent, its
    env runner, its open logs, and what the loop counts and sums between rows and checkpoints."""

    def __init__(self, run_dir: Path, run: RunConfig, env, agent, runner: EnvRunner, state: dict,
                 logs: dict[Path, list[str]], progress: bool, callback: Callable[[dict], object] | None = None) -> None:
        self.run_dir, self.run, self.env, self.agent, self.runner = run_dir, run, env, agent, runner
        self.ckpt_path, self.state, self.step = run_dir / "checkpoint.npz", state, int(state["step"])
        self.goal_env, self.layout = is_goal_env(env), obs_layout(env)
        self.progress_log, self.episode_log = (CsvLog(path, columns) for path, columns in logs.items())
        self.recent = list(state["recent"])                      # returns of the last 10 training episodes
        self.recent_success = list(state.get("recent_success", []))   # and, for goal tasks, their successes
        self.best = state["best_eval"] if state["best_eval"] is not None else -math.inf
        self.wall0, self.t0 = state["wall_s"], time.perf_counter()
        # metric sums of the progress row in the making: saved with a checkpoint, so a resumed row is the same row
        self.sums = {k: [float(v[0]), int(v[1])] for k, v in state.get("sums", {}).items()}
        self.last_row_step, self.last_row_time = self.step, self.t0
        self.bar = progress_bar(run.algo, run.env.id, run.steps, self.step, progress)
        self.callback = callback
        self.early_stop: dict | None = None          # why the run ended early on its own, if it did
        # The bar's ETA counts from the end of the warm-up (random actions, no gradient steps: much faster)
        self.warmup = max(agent.cfg.start_steps, agent.cfg.batch_size)
        self.rate_from = (self.step, self.t0) if self.step >= self.warmup else None

    def run_to_end(self) -> dict:
        """Train to the run's last step, or until a stop is asked: -> the run's summary."""
        stopped = False
        run_dir = self.run_dir
        # A NaN or an overflow is caught by the checks below and reported in one line; numpy's own warnings
        # about them would only print first.
        with StopFlag() as flag, np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            try:
                stopped = self._steps(flag)
            except DivergedError as e:
                last = (f"the last good checkpoint {self.ckpt_path} (step {read_meta(self.ckpt_path).get('step')}) "
                        "is kept" if self.ckpt_path.exists() else "no checkpoint was written yet")
                raise DivergedError(f"{e}. Training stopped at step {self.step}; {last}. Try lower learning rates "
                                    f"(tinyrl train --resume {run_dir} --set critic_lr=...)") from None
            except OSError as e:
                raise TinyRLError(f"cannot write {e.filename or 'a run file'} at step {self.step}: "
                                  f"{e.strerror or e}; the last checkpoint written is kept") from None
            finally:
                self.bar.close()
                self.progress_log.close()
                self.episode_log.close()
                if self.runner.env is not self.env:
                    self.runner.close()
        best = self.best
        return {"run": str(run_dir), "step": self.step, "stopped": stopped, "early_stop": self.early_stop,
                "best_eval": best if math.isfinite(best) else None,
                "wall_s": round(self.wall0 + time.perf_counter() - self.t0, 1)}

    def _steps(self, flag: StopFlag) -> bool:
        """The loop itself: -> whether a stop ended it before the last step (its checkpoint then written)."""
        run = self.run
        while self.step < run.steps and not flag.stop:
            self._train_step()
            do_eval = self.step % run.eval_every == 0 or self.step == run.steps
            if self.step % run.log_every == 0 or do_eval:
                self._log_row(do_eval)
            if self.step % run.checkpoint_every == 0 or self.step == run.steps:
                self._save_checkpoint()
            elif self.early_stop is not None:       # a run stopped early resumes from here
                self._save_checkpoint()
            self.bar.update(1)
            if self.early_stop is not None:
                if not do_eval:                     # an evaluation has written them already
                    self._save_policies()
                note(f"stopped early at step {self.step}: {self.early_stop['reason']} (continue with tinyrl "
                     f"train --resume {self.run_dir}, with a higher target or none)")
                break
        # A stop asked during the last step's work (its final evaluation, say) came after nothing was left
        # to do: the run ended as an uninterrupted one, and saving a policy without its evaluation over
        # the final one would make it another file.
        stopped = flag.stop and self.step < run.steps
        if flag.stop and not stopped:
            note(f"the stop came during the last step's work; the run is complete (step {self.step})")
        if stopped:
            self._save_checkpoint()
            self._save_policies()
        return stopped

    def _train_step(self) -> None:
        """One env step of the agent (and its gradient steps): its metrics summed, its episodes logged."""
        metrics = self.agent.train_step(self.runner)
        self.step += 1
        check_finite(metrics, self.step)
        for k, v in metrics.items():
            s = self.sums.setdefault(k, [0.0, 0])
            s[0] += float(v)                    # float64 sums, the same whether resumed or not
            s[1] += 1
        for ret, length, success in self.runner.finished:
            self.episode_log.write({"step": self.step, "return": round(ret, 3), "length": length,
                                    **({"success": success} if self.goal_env else {})})
            self.recent = (self.recent + [ret])[-10:]
            if success is not None:
                self.recent_success = (self.recent_success + [success])[-10:]
        self.runner.finished.clear()

    def _log_row(self, do_eval: bool) -> None:
        """A progress.csv row: the run's columns, the agent's metrics averaged since the previous row, and
        (``do_eval``) a greedy evaluation, whose policy is saved."""
        now, step, recent, recent_success = time.perf_counter(), self.step, self.recent, self.recent_success
        row = {"step": step, "episodes": self.runner.episodes, "wall_s": round(self.wall0 + now - self.t0, 1),
               "steps_per_s": round((step - self.last_row_step) / max(now - self.last_row_time, 1e-9), 1),
               "train_return": round(float(np.mean(recent)), 2) if recent else ""}
        if self.goal_env:
            row["train_success"] = round(float(np.mean(recent_success)), 2) if recent_success else ""
        for k in self.agent.METRICS:
            row[k] = round(self.sums[k][0] / self.sums[k][1], 5) if k in self.sums else ""
        self.sums, self.last_row_step, self.last_row_time = {}, step, now
        if do_eval:
            self._evaluate(row)
        self.progress_log.write(row)
        if self.rate_from is None and step >= self.warmup:
            self.rate_from = (step, now)
        eta = None
        if self.rate_from is not None and step > self.rate_from[0]:
            eta = (self.run.steps - step) * (now - self.rate_from[1]) / (step - self.rate_from[0])
        self.bar.set_postfix_str(postfix(row, self.best, eta, warmup=step < self.warmup), refresh=False)
        self._check_stop(row, do_eval)

    def _check_stop(self, row: dict, do_eval: bool) -> None:
        """After a row: stop early when its evaluation reached ``stop_at`` (mean return) or
        ``stop_at_success`` (success rate), or when the callback returned False."""
        run, step = self.run, self.step
        wants_stop = self.callback is not None and self.callback(self.callback_info(row)) is False
        if step >= run.steps:                       # the last row: the run ends here anyway
            return
        if do_eval and run.stop_at is not None and row["eval_mean"] >= run.stop_at:
            self.early_stop = {"reason": f"eval_mean {row['eval_mean']} ≥ stop_at {run.stop_at:g}", "by": "stop_at",
                               "step": step, "eval_mean": row["eval_mean"]}
        elif do_eval and run.stop_at_success is not None and row.get("eval_success", -1.0) >= run.stop_at_success:
            self.early_stop = {"reason": f"eval_success {row['eval_success']} ≥ stop_at_success "
                               f"{run.stop_at_success:g}", "by": "stop_at_success", "step": step,
                               "eval_success": row["eval_success"]}
        if self.early_stop is None and wants_stop:
            self.early_stop = {"reason": "the callback returned False", "by": "callback", "step": step}

    def callback_info(self, row: dict) -> dict:
        """What a ``train(callback=...)`` receives after each progress.csv row: the row (its columns are
        in ``tinyrl.train.GLOSSARY`` and the agent's ``METRICS``; eval_mean, eval_std and, for goal tasks,
        eval_success are None but on evaluation rows), blanks as None, with "evaluated" (bool), "steps"
        (the run's last step) and "best_eval" (the best evaluation mean so far, or None)."""
        info = {k: (None if v == "" else v) for k, v in row.items()}
        for k in ("eval_mean", "eval_std", *(("eval_success",) if self.goal_env else ())):
            info.setdefault(k, None)
        info.update(evaluated="eval_mean" in row, steps=self.run.steps,
                    best_eval=self.best if math.isfinite(self.best) else None)
        return info

    def _evaluate(self, row: dict) -> None:
        """Evaluate the greedy policy on eval_episodes fresh episodes into ``row``, and save the policy."""
        run = self.run
        check_policy(self.agent, self.step)
        eval_env = make_env(run.env)           # no training wrappers: the environment's own rewards
        try:
            result = evaluate(agent_policy(self.agent, self.env), eval_env, run.eval_episodes, run.eval_seed)
        finally:
            eval_env.close()
        returns = result.returns
        row.update(eval_mean=round(float(returns.mean()), 2), eval_std=round(float(returns.std()), 2))
        if result.successes is not None:
            row["eval_success"] = round(float(result.successes.mean()), 3)
        self._save_policies(float(returns.mean()))

    def _save_checkpoint(self) -> None:
        """checkpoint.npz: the agent, the runner, and the counters and sums (only a finite state is written)."""
        step, agent = self.step, self.agent
        arrays = agent.state_dict()
        check_arrays(arrays, step)         # never write a non-finite state: the last good checkpoint stays
        check_outputs(agent, step)
        arrays.update({f"runner/{k}": v for k, v in self.runner.state_dict().items()})
        best = self.best
        self.state.update(step=step, episodes=self.runner.episodes, wall_s=self.wall0 + time.perf_counter() - self.t0,
                          recent=self.recent, recent_success=self.recent_success,
                          best_eval=best if math.isfinite(best) else None, sums=self.sums)
        save_npz(self.ckpt_path, arrays, self.state)

    def _save_policies(self, eval_mean: float | None = None) -> None:
        """policy.npz (and, after an evaluation, its snapshot and best_policy.npz if it is the best)."""
        check_policy(self.agent, self.step)
        run_dir, step = self.run_dir, self.step
        save = dict(agent=self.agent, env_id=self.run.env.id, action_low=self.env.action_space.low,
                    action_high=self.env.action_space.high, layout=self.layout,
                    env_spec=self.run.env.without_training_wrappers().to_dict())
        meta = {"step": step, "eval_mean": eval_mean}   # not the run's path: the same run, the same files
        save_policy(run_dir / "policy.npz", **save, extra=meta)
        if eval_mean is not None and self.run.keep_snapshots:
            (run_dir / "snapshots").mkdir(exist_ok=True)
            save_policy(run_dir / "snapshots" / f"policy-{step:08d}.npz", **save, extra=meta)
        if eval_mean is not None and eval_mean > self.best:
            self.best = eval_mean
            save_policy(run_dir / "best_policy.npz", **save, extra=meta)
