"""tinyrl from Python, in the style of Stable-Baselines3: a thin layer over the trainer (tinyrl.train).

    import tinyrl
    agent = tinyrl.TD3("Pendulum-v1", hidden=[64, 64], seed=0)   # any agent, run or environment setting
    agent.learn(5_000)                        # trains in runs/td3-Pendulum-v1-s0: the run folder of tinyrl train
    action = agent.predict(obs)               # the greedy action, in the environment's units
    agent.save("pendulum.npz")                # its policy file (what tinyrl eval and tinyrl.load_policy read)
    agent = tinyrl.load("runs/td3-Pendulum-v1-s0")     # the run again; learn() goes on from its checkpoint

What it is. ``learn`` makes the run folder ``tinyrl train`` makes (config.json, the logs, checkpoints,
policies; ``run_dir=`` names another) and trains it; a second ``learn(n)`` resumes it for n more steps,
exactly as ``tinyrl train --resume`` would (config.json records the longer run under "changes"). Settings
are keywords, each sorted into the agent's, the run's or the environment's by the table that holds its
name (``tinyrl.train.setting_tables``); presets apply as on the command line (``preset=False``: the
paper's defaults). Settings that cannot learn in the steps asked for are scaled or refused
(``tinyrl.train.fit``).

Where it differs from Stable-Baselines3:
  • ``predict`` returns the action alone, not (action, state): there is no recurrent state to return.
    ``action, _ = agent.predict(obs)`` would unpack the action itself.
  • ``predict(obs, deterministic=False)`` draws the exploration the agent trains with after its warm-up:
    SAC samples its squashed Gaussian π(·|s); DDPG and TD3 add their exploration noise (Gaussian or OU,
    σ as the schedule gives it at the agent's current step) to μ(s), clipped to the bounds. It does not
    draw the warm-up's uniform actions nor ``random_eps``'s. The draws come from a generator of their
    own (seeded by the run's seed), so predicting never changes what training does.
  • ``save(path)`` writes the policy file (the actor and its input normaliser: what a policy needs to
    act); everything to go on training is in the run folder, which ``tinyrl.load(run_dir)`` opens.
  • An environment object is not trained on itself: tinyrl makes every environment it needs from its
    spec (one per evaluation, a fresh one on resume), so a run can be resumed and evaluated by another
    process. An object made by ``gymnasium.make`` is recorded as its registered id, with the make
    arguments it was given that differ from the registration's (its own construction is not recorded
    beyond that); an object with extra wrappers, or with no registered id, is refused with a message
    saying how to register it.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .agents.base import exploration_noise
from .checkpoint import read_meta
from .envs import ActionScaler, EnvSpec, obs_layout
from .errors import TinyRLError
from .noise import GaussianNoise, OUNoise
from .policy import Policy, greedy_action, load_policy, resolve_policy_path, save_policy
from .train import (
    build,
    default_run_dir,
    load_agent,
    new_run,
    part_of,
    read_config,
    run_settings,
    setting_tables,
    train,
)
from .train.folder import parse_config

UNREGISTERED = ("tinyrl makes each environment it needs again from config.json (for every evaluation, and on "
                "resume), so it needs a registered id: gymnasium.register(id=\"MyEnv-v0\", entry_point=MyEnv) "
                "in a module myenv.py, then pass \"myenv:MyEnv-v0\" (or the object gymnasium.make gives)")


def env_spec(env) -> EnvSpec:
    """What config.json records for ``env``: a gymnasium id, an ``EnvSpec``, or an environment object made
    by ``gymnasium.make`` (its registered id, with its make arguments that differ from the registration's).
    An object tinyrl could not make again is a TinyRLError."""
    if isinstance(env, (str, EnvSpec)):
        return EnvSpec.of(env)
    if not (hasattr(env, "step") and hasattr(env, "reset")):
        raise TinyRLError(f"env must be a gymnasium id such as \"Pendulum-v1\", a tinyrl EnvSpec or a gymnasium "
                          f"environment, got {type(env).__name__}")
    import gymnasium as gym

    spec = getattr(env, "spec", None)
    if spec is None or not spec.id:
        raise TinyRLError(f"this {type(env).__name__} object has no registered id: {UNREGISTERED}")
    try:
        registered = gym.spec(spec.id)
    except gym.error.Error:
        raise TinyRLError(f"the environment object's id {spec.id!r} is not registered: {UNREGISTERED}") from None
    wrappers = [w.name for w in spec.additional_wrappers]
    if wrappers:
        raise TinyRLError(f"the environment object is {spec.id} inside wrappers {wrappers}, which config.json cannot "
                          "record (tinyrl makes each environment again from its id); pass the id, or register the "
                          "wrapped environment under an id of its own")
    missing = object()
    kwargs = {k: v for k, v in spec.kwargs.items() if k != "render_mode" and registered.kwargs.get(k, missing) != v}
    if spec.max_episode_steps != registered.max_episode_steps:
        kwargs["max_episode_steps"] = spec.max_episode_steps
    try:
        json.dumps(kwargs)
    except TypeError:
        raise TinyRLError(f"the environment object {spec.id} was made with arguments {kwargs} that config.json "
                          "cannot record (not JSON); pass the id and give its make arguments as env kwargs") from None
    return EnvSpec(spec.id, kwargs=kwargs)


class Model:
    """A tinyrl agent and its run folder. Made by ``TD3(...)``, ``DDPG(...)``, ``SAC(...)`` or ``tinyrl.load``.

    ``TD3(env, *, seed=0, run_dir=None, preset=True, **settings)``: ``env`` is a gymnasium id, a
    ``tinyrl.envs.EnvSpec`` or an environment object (see the module's docstring); ``settings`` are any
    agent setting (``tinyrl.agents``: hidden, actor_lr, start_steps, …), run setting (``tinyrl.train.RunConfig``:
    steps, eval_every, buffer_size, stop_at, …) or environment setting (``tinyrl.envs.EnvSpec``: kwargs,
    reward_min, action_repeat, and for pixels pixels, frame_size, grayscale, frame_stack, crop). Every one is
    checked, and the agent built, here; the run folder is made by the first ``learn``. Before it, ``predict``
    acts with the untrained networks the run starts from.
    """

    algo = ""

    def __init__(self, env, *, seed: int = 0, run_dir: str | Path | None = None, preset: bool = True,
                 **settings) -> None:
        spec = env_spec(env)
        tables = setting_tables(self.algo)
        parts: dict[str, dict] = {"agent": {}, "run": {}, "env": {}}
        for key, value in settings.items():
            part = part_of(tables, key)
            if part is None:
                raise TinyRLError(f"unknown setting {key!r} for {self.algo}; " + "; ".join(
                    f"{p} settings: {', '.join(sorted(t))}" for p, t in tables.items()))
            parts[part][key] = list(value) if isinstance(value, tuple) else value
        if spec.kwargs and "kwargs" in parts["env"]:
            raise TinyRLError(f"kwargs= and the environment object's own make arguments {spec.kwargs} both give "
                              "its make arguments; give them once")
        self.run_dir = Path(run_dir) if run_dir is not None else default_run_dir(self.algo, spec.id, seed)
        if (self.run_dir / "config.json").exists():
            raise TinyRLError(f"{self.run_dir} already holds a run: open it with tinyrl.load({str(self.run_dir)!r}) "
                              "to go on training it, or give another run_dir=")
        self._new: dict[str, Any] | None = dict(spec=spec, seed=seed, use_preset=preset, parts=parts)
        run, agent_settings, _ = run_settings(self.algo, spec, seed, preset, parts["agent"], parts["run"],
                                              parts["env"])
        env_made, agent = build(run, agent_settings, training=False)
        self._set_agent(agent, env_made, run)

    @classmethod
    def _of_run(cls, run_dir: Path) -> Model:
        """The model of an existing run folder: its agent from its checkpoint (or, before the first one,
        as the run starts)."""
        model = cls.__new__(cls)
        model.run_dir = run_dir
        model._new = None
        if (run_dir / "checkpoint.npz").exists():
            model._set_agent(*load_agent(run_dir))
        else:
            run, agent_settings = parse_config(read_config(run_dir), run_dir / "config.json")
            env_made, agent = build(run, agent_settings, training=False)
            model._set_agent(agent, env_made, run)
        return model

    def _set_agent(self, agent, env, run) -> None:
        """Keep the agent, and what predicting and saving need of its environment (which is closed)."""
        try:
            self.agent, self.run_config, self.layout = agent, run, obs_layout(env)
            self.action_low, self.action_high = env.action_space.low.copy(), env.action_space.high.copy()
        finally:
            env.close()
        self._scaler = ActionScaler(self.action_low, self.action_high)
        self._rng = np.random.default_rng([run.seed, 2])       # predict(deterministic=False)'s own draws
        deterministic_noise = agent.policy_head == "tanh" and getattr(agent.cfg, "noise", None) != "param"
        self._noise: GaussianNoise | OUNoise | None = None
        if deterministic_noise:
            noise = exploration_noise(agent.cfg, agent.act_dim, self._rng)
            assert isinstance(noise, (GaussianNoise, OUNoise))       # noise="param" is excluded above
            self._noise = noise

    @property
    def num_timesteps(self) -> int:
        """Environment steps trained so far (Stable-Baselines3's name)."""
        return int(self.agent.counters["env_steps"])

    @property
    def env_id(self) -> str:
        return self.run_config.env.id

    def learn(self, steps: int | None = None, callback: Callable[[dict], object] | None = None,
              progress_bar: bool = False) -> Model:
        """Train ``steps`` more environment steps (None: to the run's configured ``steps``): the first call
        makes the run folder, later ones resume it. ``callback(info)`` is called after each progress.csv row
        with the row as a dict (``tinyrl.train.loop._Session.callback_info``: "step", "evaluated",
        "eval_mean", "train_return", the agent's metrics, …); returning False stops the run there, with
        its checkpoint and policy files written, and a later ``learn`` goes on from it. -> self."""
        if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps < 1):
            raise TinyRLError(f"learn(steps={steps!r}): steps must be an integer ≥ 1 (more environment steps)")
        if self._new is not None:
            new, parts = self._new, self._new["parts"]
            run_overrides = {**parts["run"], **({"steps": steps} if steps is not None else {})}
            new_run(self.algo, new["spec"], self.run_dir, new["seed"], new["use_preset"], parts["agent"],
                    run_overrides, parts["env"])
            self._new = None
            summary = train(self.run_dir, progress=progress_bar, callback=callback)
        else:
            ckpt = self.run_dir / "checkpoint.npz"
            at = int(read_meta(ckpt, what="checkpoint").get("step", 0)) if ckpt.exists() else 0
            changes = {"run": {"steps": at + steps}} if steps is not None else None
            summary = train(self.run_dir, progress=progress_bar, changes=changes, callback=callback)
        self.summary = summary
        self._set_agent(*load_agent(self.run_dir))
        if summary["stopped"]:
            raise KeyboardInterrupt(f"training stopped at step {summary['step']}; its checkpoint is saved and "
                                    "learn() goes on from it")
        return self

    def predict(self, obs, deterministic: bool = True) -> np.ndarray:
        """The action for one observation (obs_dim,) -> (act_dim,), or a batch (N, obs_dim) -> (N, act_dim),
        in the environment's units (a goal environment's dict observation as it comes). ``deterministic``:
        the greedy action, as evaluation and the policy file take it; False: the agent's exploration (see the
        module's docstring)."""
        agent = self.agent
        try:
            x = agent.buffer.inputs(obs)
        except ValueError as e:
            raise TinyRLError(f"predict: {e}") from None
        single = x.ndim == 1
        x = x[None] if single else x                                           # (N, in_dim)
        actor = agent.nets["actor"]
        actor.eval()                                  # batch norm uses its running statistics
        try:
            out = actor.forward(x)
        finally:
            actor.train()
        if deterministic:
            a = greedy_action(out, agent.policy_head, agent.act_dim)
        elif agent.policy_head == "tanh" and self._noise is None:
            raise TinyRLError("predict(deterministic=False) is not offered with noise=\"param\": parameter noise "
                              "perturbs the actor's weights once per episode, not one action; use deterministic=True")
        elif self._noise is not None:                 # DDPG, TD3: clip(μ(s) + ε, −1, 1)
            if single:
                eps = self._noise.sample(self.num_timesteps)
            elif isinstance(self._noise, OUNoise):
                raise TinyRLError("predict(deterministic=False) with OU noise takes one observation at a time "
                                  "(the noise is one process, carried from call to call)")
            else:
                eps = self._noise.sample(self.num_timesteps, batch=x.shape[0])
            a = np.clip(out + eps, -1.0, 1.0)
        else:                                         # SAC: ã = tanh(μ + σ ε), ε ~ N(0, I)
            eps = self._rng.standard_normal((x.shape[0], agent.act_dim)).astype(out.dtype)
            a, _ = agent.pi.forward(out, eps)
        a = self._scaler.to_env(a)
        return a[0] if single else a

    def save(self, path: str | Path) -> Path:
        """Write the agent's greedy policy to ``path`` (a .npz policy file: ``tinyrl.load`` and ``tinyrl eval``
        read it). -> the path."""
        path = Path(path)
        if path.suffix != ".npz" or path.is_dir():
            raise TinyRLError(f"save({str(path)!r}): name a .npz file for the policy; the run folder {self.run_dir} "
                              "itself holds all it takes to go on training (tinyrl.load on it)")
        if not path.parent.is_dir():
            raise TinyRLError(f"save({str(path)!r}): the folder {path.parent} does not exist")
        save_policy(path, self.agent, self.env_id, self.action_low, self.action_high, self.layout,
                    extra={"step": self.num_timesteps},
                    env_spec=self.run_config.env.without_training_wrappers().to_dict())
        return path

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({self.env_id!r}, run_dir={str(self.run_dir)!r}, "
                f"steps trained {self.num_timesteps})")


class DDPG(Model):
    __doc__ = Model.__doc__
    algo = "ddpg"


class TD3(Model):
    __doc__ = Model.__doc__
    algo = "td3"


class SAC(Model):
    __doc__ = Model.__doc__
    algo = "sac"


MODELS: dict[str, type[Model]] = {"ddpg": DDPG, "td3": TD3, "sac": SAC}


class LoadedPolicy:
    """A policy file opened by ``tinyrl.load``: ``predict(obs)`` is its greedy action (``tinyrl.policy.Policy``).
    A policy file holds the greedy policy only; the exploration needs the run folder."""

    def __init__(self, policy: Policy, path: Path) -> None:
        self.policy, self.path, self.meta = policy, path, policy.meta

    def predict(self, obs, deterministic: bool = True) -> np.ndarray:
        if not deterministic:
            raise TinyRLError(f"{self.path} is a policy file, which holds the greedy policy only; for "
                              "deterministic=False load the run folder it came from")
        return self.policy(obs)

    def __repr__(self) -> str:
        return f"LoadedPolicy({str(self.path)!r}, {self.meta.get('algo')} on {self.meta.get('env')})"


def load(path: str | Path) -> Model | LoadedPolicy:
    """A run folder (with its checkpoint) -> its ``TD3``/``DDPG``/``SAC`` model, which ``learn`` resumes;
    a policy file, or a folder holding one but no checkpoint (an exported results/ folder) -> a
    ``LoadedPolicy`` whose ``predict`` is the greedy action."""
    path = Path(path)
    if path.is_dir() and (path / "config.json").is_file() and (
            (path / "checkpoint.npz").exists() or not (path / "policy.npz").exists()):
        algo = read_config(path)["run"].get("algo")
        if algo not in MODELS:
            raise TinyRLError(f"{path / 'config.json'}: unknown algorithm {algo!r}")
        return MODELS[algo]._of_run(path)
    if not resolve_policy_path(path).exists():
        raise TinyRLError(f"{path} is neither a run folder nor a policy file (.npz); pass a folder made by learn "
                          "or tinyrl train, or a file written by save")
    return LoadedPolicy(load_policy(path), resolve_policy_path(path))


__all__ = ["DDPG", "MODELS", "SAC", "TD3", "LoadedPolicy", "Model", "env_spec", "load"]
