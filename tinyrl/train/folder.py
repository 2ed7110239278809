"""A run folder: making a new one (with its config.json), reading its config.json back (old ones
migrated), its lock, and loading the agent it holds.

A run folder holds:
    config.json      the run and agent settings used (and the machine)
    progress.csv     one row every ``log_every`` env steps (tinyrl.train.logs)
    episodes.csv     one row per finished training episode: step, return, length
    checkpoint.npz   everything needed to resume; rewritten atomically every checkpoint_every steps
    policy.npz       the latest policy (written at every evaluation and at the end)
    best_policy.npz  the policy with the best evaluation mean so far
    snapshots/       the policy of every evaluation (keep_snapshots)
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import asdict, replace
from pathlib import Path

from ..agents import AGENTS
from ..checkpoint import atomic_write_text, load_npz
from ..envs import EnvSpec, is_goal_env
from ..errors import TinyRLError
from ..machine import fingerprint
from ..presets import PRESETS, preset
from ..transfer import init_from_agent
from .config import BUFFER_SETTINGS, SET_BY_CALLER, RunConfig, build, refuse_buffer_settings, refuse_env_settings
from .fit import fit_to_length
from .logs import note

RUN_FILES = ("config.json", "checkpoint.npz", "progress.csv", "episodes.csv", "policy.npz", "best_policy.npz",
             "snapshots")


def default_run_dir(algo: str, env_id: str, seed: int) -> Path:
    """runs/ALGO-ENV-sSEED, the run folder a command or the Python API makes when none is named; characters
    of the id a folder name should not hold (the ':' of "module:Env-v0") become '-'."""
    return Path("runs") / re.sub(r"[^A-Za-z0-9._+-]", "-", f"{algo}-{env_id}-s{seed}")


def plan_run(algo: str, env: EnvSpec | str, seed: int = 0, use_preset: bool = True,
             agent_overrides: dict | None = None, run_overrides: dict | None = None,
             env_overrides: dict | None = None) -> tuple[dict, list[str]]:
    """-> (the config.json of a new run, notes on the settings scaled to fit it). Every setting is checked
    (and those that do not fit the run's length scaled or refused, ``tinyrl.train.fit``): paper defaults <
    preset < overrides; the environment spec likewise: ``env`` (a spec or a bare id) < the preset's "env"
    part < ``env_overrides``. Nothing is written or printed; ``new_run`` writes the config and prints the
    notes."""
    agent_overrides, run_overrides = dict(agent_overrides or {}), dict(run_overrides or {})
    run, agent_settings, p = run_settings(algo, env, seed, use_preset, agent_overrides, run_overrides, env_overrides)
    scaled: dict = {}
    notes: list[str] = []
    refuse_buffer_settings(agent_settings)
    try:
        cfg = AGENTS[algo][1].from_dict(agent_settings) if algo in AGENTS else None
    except (TypeError, ValueError):
        cfg = None                               # build() below says what is wrong with it
    if cfg is not None:
        try:
            agent_changes, run_changes, scaled, notes = fit_to_length(
                algo, run.steps, cfg, run.eval_every, given=set(agent_overrides) | set(run_overrides),
                preset_keys=set(p["agent"]) | set(p["run"]))
        except ValueError as e:
            raise TinyRLError(str(e)) from None
        agent_settings.update(agent_changes)
        run = replace(run, **run_changes)
    made_env, agent = build(run, agent_settings)     # validates everything before a folder is made
    try:
        if run.init_from:
            init_from_run(agent, made_env, run.init_from)    # a source that does not fit fails here, not later
        check_goal_settings(run, agent.cfg, made_env)
    finally:
        made_env.close()
    config = {"run": asdict(run), "agent": agent.cfg.to_dict(),
              # true: the preset of this (algo, env) pair was applied; null: there is none; false: --no-preset
              "preset": (True if (algo, run.env.id) in PRESETS else None) if use_preset else False,
              "machine": fingerprint()}                 # where it ran: CPU, SIMD, BLAS kernel, threads
    if scaled:
        config["scaled"] = scaled
    return config, notes


def run_settings(algo: str, env: EnvSpec | str, seed: int = 0, use_preset: bool = True,
                 agent_overrides: dict | None = None, run_overrides: dict | None = None,
                 env_overrides: dict | None = None) -> tuple[RunConfig, dict, dict]:
    """A new run's settings as given, over its preset (if ``use_preset``) and the defaults: -> (the checked
    RunConfig, the agent settings, the preset applied: {"agent", "run", "env"}). The agent settings are
    checked when the agent is built (``build``)."""
    refuse_env_settings(run_overrides or {})
    for key in SET_BY_CALLER:                    # chosen by the command itself: silently replaced otherwise
        if key in (run_overrides or {}):
            flag = {"algo": "ALGO", "env": "--env", "seed": "--seed"}[key]
            raise TinyRLError(f"--run-set {key}: the run's {key} is given by {flag} (the {key} argument in Python), "
                              "not as a run setting")
    if "id" in (env_overrides or {}):
        raise TinyRLError("the environment id is the run's --env (env in Python), not an --env-set field")
    try:
        spec = EnvSpec.of(env)
        pixels = bool((env_overrides or {}).get("pixels", spec.pixels))       # from pixels: the pixel preset too
        p = preset(algo, spec.id, pixels) if use_preset else {"agent": {}, "run": {}, "env": {}}
        spec = spec.replace(**{**p["env"], **(env_overrides or {})})
        run = RunConfig.from_dict({**p["run"], **(run_overrides or {}), "algo": algo, "env": spec, "seed": seed})
    except ValueError as e:
        raise TinyRLError(str(e)) from None
    return run, {**p["agent"], **(agent_overrides or {})}, p


def new_run(algo: str, env: EnvSpec | str, out: Path, seed: int = 0, use_preset: bool = True,
            agent_overrides: dict | None = None, run_overrides: dict | None = None,
            env_overrides: dict | None = None) -> Path:
    """Create a run folder with its config.json (``plan_run``: the settings, each checked).

    Everything is checked first (settings, environment, --init-from source, the folder), so a mistake
    leaves nothing behind."""
    out = Path(out)
    check_new_folder(out)
    config, notes = plan_run(algo, env, seed, use_preset, agent_overrides, run_overrides, env_overrides)
    _write_new_folder(out, config)
    for line in notes:
        note(line)
    return out


def check_goal_settings(run: RunConfig, cfg, env) -> None:
    """Settings that need (or cannot take) a goal environment: ``stop_at_success`` reads an evaluation's
    success rate, which only a goal environment reports; HER samples complete episodes only, so its
    warm-up must hold a minibatch of them, and it recomputes rewards per env step, so it takes no action
    repeat. A TinyRLError says what to change."""
    goal = is_goal_env(env)
    if run.stop_at_success is not None and not goal:
        raise TinyRLError(f"stop_at_success = {run.stop_at_success}: {run.env.id} is not a goal environment and "
                          "reports no success rate; stop on the mean return with stop_at (--stop-at) instead")
    if goal and run.her != "none" and run.env.action_repeat != 1:
        raise TinyRLError(f"action_repeat = {run.env.action_repeat}: HER recomputes each transition's reward from "
                          "one env step's achieved goal, not from the repeated steps' sum; use action_repeat 1 "
                          "with HER (or --run-set her=none)")
    episode = env.spec.max_episode_steps if env.spec is not None else None
    if goal and run.her != "none" and episode:
        # the first gradient step: the first multiple of update_every at or after the warm-up's end
        first = -(-max(cfg.start_steps, cfg.batch_size) // cfg.update_every) * cfg.update_every
        if (first // episode) * episode < cfg.batch_size:
            raise TinyRLError(f"HER samples complete episodes only: at the first gradient step (env step {first}) "
                              f"the finished {episode}-step episodes of {run.env.id} must hold a minibatch of "
                              f"batch_size = {cfg.batch_size}; set start_steps to at least "
                              f"{-(-cfg.batch_size // episode) * episode}")


def _write_new_folder(out: Path, config: dict) -> None:
    """Make the folder ``out`` (and its missing parents) holding ``config`` as config.json; on a failure
    the folders made here are taken away again."""
    created = [d for d in (out, *out.parents) if not d.exists()]     # what a failure must take away again
    try:
        out.mkdir(parents=True, exist_ok=True)
        # Two commands making this folder at once (both passed the check above): under the run's lock, one
        # writes its config.json and the other is refused, by the lock or by the check made again here.
        with RunLock(out) as lock:
            check_new_folder(out)
            try:
                atomic_write_text(out / "config.json", json.dumps(config, indent=2) + "\n")
            except OSError:
                if out in created:                   # our own folder, and we hold its lock: no one else is in it
                    lock.path.unlink(missing_ok=True)
                raise
    except (OSError, TinyRLError) as e:
        for d in created:                            # deepest first; rmdir only ever removes empty folders
            try:
                d.rmdir()
            except OSError:
                pass
        if isinstance(e, TinyRLError):
            raise
        raise TinyRLError(f"cannot create the run folder {out}: {e.strerror or e}") from None


def check_new_folder(out: Path) -> None:
    """``out`` can become a new run folder: not a file, under a writable folder, holding no run."""
    if out.exists() and not out.is_dir():
        raise TinyRLError(f"--out {out} is a file, not a folder")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise TinyRLError(f"--out {out} is under {parent}, which is a file, not a folder")
            if not os.access(parent, os.W_OK | os.X_OK) and not out.exists():
                raise TinyRLError(f"cannot create the run folder {out}: {parent} is not writable")
            break
    if (out / "config.json").exists():
        raise TinyRLError(f"{out} already holds a run; continue it with --resume {out} or choose another --out")
    found = [name for name in RUN_FILES if (out / name).exists()]
    if found:
        raise TinyRLError(f"{out} holds run files ({', '.join(found)}) but no config.json, so tinyrl cannot tell "
                          "what run they belong to; choose another --out (or move them away)")


def load_agent(run_dir) -> tuple:
    """The agent of a run folder, restored from its checkpoint: -> (agent, env, run config)."""
    run_dir = Path(run_dir)
    run, agent_settings = parse_config(read_config(run_dir), run_dir / "config.json")
    env, agent = build(run, agent_settings, training=False)     # to evaluate or analyse, not to train on
    arrays, _ = load_npz(run_dir / "checkpoint.npz", what="checkpoint")
    try:
        agent.load_state_dict(arrays)
    except (KeyError, ValueError) as e:
        env.close()
        raise TinyRLError(f"the checkpoint of {run_dir} does not match its config ({e})") from None
    return agent, env, run


def init_from_run(agent, env, source_run) -> None:
    """Start ``agent`` (built for ``env``) from the networks of the run folder ``source_run``
    (``--init-from``): load that run's agent, then map its networks (tinyrl.transfer)."""
    src, src_env, src_run = load_agent(source_run)
    init_from_agent(agent, env, src, src_env, src_run.env.id, source_run)


def read_config(run_dir: Path) -> dict:
    """config.json as a dict (with its "run" and "agent" parts checked to be there), in today's layout
    (``migrate_config``)."""
    path = run_dir / "config.json"
    if not path.is_file():
        raise TinyRLError(f"{run_dir} is not a run folder (no config.json)")
    try:
        config = json.loads(path.read_text())
        if not (isinstance(config, dict) and isinstance(config.get("run"), dict)
                and isinstance(config.get("agent"), dict)):
            raise ValueError("it needs a 'run' and an 'agent' object")
        return migrate_config(config)
    except (ValueError, OSError) as e:         # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise TinyRLError(f"{path} is not a valid run config ({e})") from None


def migrate_config(config: dict) -> dict:
    """A config.json written by an earlier tinyrl, in today's layout. Two rules, each for one change:

    1. The replay buffer's settings became run settings: each of ``BUFFER_SETTINGS`` (buffer_size, her,
       her_k, normalize_obs) found under "agent" moves to "run" with its value, unless "run" already has
       it (then the run's value stands and the agent's copy goes).
    2. The environment became a spec (``tinyrl.envs.EnvSpec``): a bare id in "run"/"env" becomes
       {"id": that id, "kwargs": {}, "reward_min": run's "reward_min" (None if absent)}, and "reward_min"
       leaves "run".

    Nothing else changes, and a config.json in today's layout comes back equal; the file itself is not
    rewritten (a resume that changes a setting saves the migrated layout)."""
    agent, run = config["agent"], dict(config["run"])
    for key in BUFFER_SETTINGS:
        if key in agent:
            run.setdefault(key, agent[key])
    agent = {key: value for key, value in agent.items() if key not in BUFFER_SETTINGS}
    if isinstance(run.get("env"), str):
        run["env"] = {"id": run["env"], "kwargs": {}, "reward_min": run.pop("reward_min", None)}
    if agent == config["agent"] and run == config["run"]:
        return config
    return {**config, "run": run, "agent": agent}


def parse_config(config: dict, path: Path) -> tuple[RunConfig, dict]:
    """config.json's parts: -> (the checked RunConfig, the agent settings); a bad one is a TinyRLError."""
    try:
        return RunConfig.from_dict(config["run"]), config["agent"]
    except ValueError as e:
        raise TinyRLError(f"{path}: {e}") from None


class RunLock:
    """One training process per run folder: a second one (another sweep, a stray --resume) would
    interleave its rows and checkpoints with the first's. An flock on RUN/.lock, released on exit (and
    by the OS when a process dies, so a killed run never leaves a stale lock)."""

    def __init__(self, run_dir: Path) -> None:
        self.path = run_dir / ".lock"

    def __enter__(self) -> RunLock:
        import fcntl

        try:
            self.file = open(self.path, "a+")
        except OSError as e:
            raise TinyRLError(f"cannot open the run lock {self.path}: {e.strerror or e}") from None
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.file.close()
            raise TinyRLError(f"another tinyrl process is training in {self.path.parent}; wait for it to "
                              "finish (or stop it) before running this one") from None
        return self

    def __exit__(self, *exc) -> None:
        self.file.close()
