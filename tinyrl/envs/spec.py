"""The environment spec: an environment id plus the wrappers around it, built in one place.

A run records its ``EnvSpec`` in config.json (``config["run"]["env"]``) and every command that makes an
environment for it (train, evaluate, record, sweep, baseline, analyze, the lessons) calls
``make_env(spec)``. Wrappers that shape what the agent learns from (``reward_min``) are added only for
training (``training=True``); evaluation always reports the environment's own reward.

    spec = EnvSpec("BipedalWalker-v3", reward_min=-10.0)
    train_env = make_env(spec, training=True)      # rewards max(r, −10) for the agent, true returns logged
    eval_env = make_env(spec)                      # the environment as gymnasium defines it

    pixel_env = make_env(EnvSpec("Pendulum-v1", pixels=True))   # observes (84, 84, 3) uint8: 3 gray frames
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import asdict, dataclass, field, fields, replace
from numbers import Real
from typing import Any

import numpy as np

from ..errors import TinyRLError
from ..settings import FLAG, TEXT, Valid, check_values, integer, number
from .observations import GOAL_KEYS


def _finite(v) -> bool:
    """A real number (not a bool) that a float holds finitely."""
    try:
        return isinstance(v, Real) and not isinstance(v, bool) and math.isfinite(v)
    except OverflowError:                                      # an int too large for a float
        return False


def parse_crop(value) -> tuple[float, float, float, float]:
    """[top, bottom, left, right] -> a tuple of 4 floats, or a ValueError saying what is wrong with it."""
    example = "e.g. [0.4, 0.85, 0, 0.4]"
    if isinstance(value, (str, dict)) or not hasattr(value, "__len__") or len(value) != 4:
        raise ValueError(f"it must be [top, bottom, left, right], four fractions of the frame, {example}")
    if not all(_finite(v) for v in value):
        raise ValueError(f"its four entries must be finite numbers, {example}")
    top, bottom, left, right = (float(v) for v in value)
    for name, low, high in (("top", top, bottom), ("left", left, right)):
        if not 0.0 <= low < high <= 1.0:
            other = "bottom" if name == "top" else "right"
            raise ValueError(f"it needs 0 ≤ {name} < {other} ≤ 1 (fractions of the frame), got {name} {low:g} and "
                             f"{other} {high:g}; {example}")
    return top, bottom, left, right


@dataclass(frozen=True)
class EnvSpec:
    """What a run's environment is: a gymnasium id, its make arguments, and its wrappers."""

    id: str
    """Gymnasium id, e.g. "BipedalWalker-v3"; "module:Env-v0" imports ``module`` first (gymnasium's rule;
    ``import_env_module`` looks in the current folder too)."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for ``gymnasium.make``, e.g. {"max_episode_steps": 400}."""
    reward_min: float | None = None
    """Training-only reward shaping: the agent learns from max(r, reward_min) (``wrappers.RewardFloor``).
    None (default): no shaping. Logged returns and evaluations keep the true reward."""
    pixels: bool = False
    """Observe rendered frames instead of the state vector: (frame_size, frame_size, frame_stack·C) uint8,
    C = 1 if grayscale else 3 (``wrappers.pixel_wrappers``). For training and evaluation alike."""
    frame_size: int = 84
    """Pixels: each frame is resized to frame_size × frame_size (84: DrQ-v2, arXiv:2107.09645)."""
    grayscale: bool = True
    """Pixels: one luma channel per frame (True) or RGB (False)."""
    frame_stack: int = 3
    """Pixels: the observation holds the last frame_stack frames, so that velocities can be seen (3: DrQ-v2)."""
    crop: tuple[float, float, float, float] | None = None
    """Pixels: (top, bottom, left, right), the part of the rendered frame kept before it is resized, as
    fractions of its height and width (``pixels.crop_box``); None: the whole frame. BipedalWalker's camera
    keeps the hull a fifth of the way across a 600×400 frame, so the walker fills a few percent of it:
    (0.4, 0.85, 0.0, 0.4) keeps the 240×180 pixels around it."""
    action_repeat: int = 1
    """Each action the agent takes is applied this many times, the rewards summed (``wrappers.ActionRepeat``),
    in training and evaluation alike: an agent step is ``action_repeat`` environment steps, and a pixel agent
    sees every ``action_repeat``-th frame, so that the motion between its stacked frames is that many times
    larger. 1 (default): none. DrQ-v2 repeats each action twice (arXiv:2107.09645); PlaNet measured 2–8 per
    task (Hafner et al. 2019, arXiv:1811.04551). Every count a run keeps (steps, start_steps, eval_every,
    episode lengths, steps/s) is then of agent steps, k env steps each; only the time limit counts env steps
    (the walker's 1,600 are 800 agent steps at k = 2)."""

    # The type and range of every field above (see tinyrl.settings.Valid).
    VALID = {"id": TEXT, "kwargs": Valid("kwargs"), "reward_min": number(nullable=True), "pixels": FLAG,
             "frame_size": integer(8, 512), "grayscale": FLAG, "frame_stack": integer(1, 16),
             "action_repeat": integer(1, 100), "crop": Valid("parsed", parse=parse_crop, nullable=True,
                           what="[top, bottom, left, right], fractions with 0 ≤ top < bottom ≤ 1 and "
                                "0 ≤ left < right ≤ 1")}

    def __post_init__(self) -> None:
        """Every field checked against ``VALID`` and held in its canonical type (a crop list becomes a tuple,
        an int reward_min a float), however the spec was built: ``EnvSpec("Pendulum-v1", frame_size=0)`` is a
        one-line ValueError here, not a crash inside a wrapper. Then the one rule between fields."""
        given = {f.name: getattr(self, f.name) for f in fields(self)}
        for name, value in check_values("environment", given, self.VALID).items():
            object.__setattr__(self, name, value)               # frozen: set once, here, as dataclasses do
        if self.crop is not None and not self.pixels:      # else it would be recorded and silently unused
            raise ValueError("crop is a part of the rendered frame, for pixel observations only: add pixels=true "
                             "(--env-set pixels=true) or drop the crop")

    @classmethod
    def from_dict(cls, values: dict) -> EnvSpec:
        """A spec from config.json's dict (each field checked against ``VALID``, as ``__post_init__`` checks
        every spec; a ValueError names the first bad one, an unknown name lists the known ones). Fields a
        config.json from before them lacks get their defaults."""
        if not isinstance(values, dict):
            raise ValueError(f"the environment spec {values!r} must be a dict with an 'id'")
        if "id" not in values:
            raise ValueError(f"the environment spec {values!r} has no 'id' (e.g. \"Pendulum-v1\")")
        return cls(**check_values("environment", dict(values), cls.VALID))

    @classmethod
    def of(cls, env: EnvSpec | str) -> EnvSpec:
        """A spec as given, or the spec of a bare id (no make arguments, no wrappers): ``coerce`` for what a
        caller passes as an environment, with a TinyRLError for anything else."""
        if not isinstance(env, (EnvSpec, str)) or not env:
            raise TinyRLError(f"the environment id must be a gymnasium id such as Pendulum-v1, got {env!r}")
        return cls.coerce(env)

    @classmethod
    def coerce(cls, value: EnvSpec | str | dict) -> EnvSpec:
        """A spec from what a setting may hold: a spec, a bare id, or config.json's dict (ValueError if
        none of these)."""
        if isinstance(value, EnvSpec):
            return value
        if isinstance(value, str) and value:
            return cls(value)
        if isinstance(value, dict):
            return cls.from_dict(value)
        raise ValueError('it must be a gymnasium id such as "Pendulum-v1" or a spec {"id": ..., "reward_min": ...}')

    def to_dict(self) -> dict:
        """What config.json records: every field, JSON-ready."""
        return asdict(self)

    def replace(self, **changes) -> EnvSpec:
        """This spec with some fields changed, checked like ``from_dict``."""
        return EnvSpec.from_dict({**self.to_dict(), **changes})

    def without_training_wrappers(self) -> EnvSpec:
        """The spec an evaluation of this run's policy uses: the same environment, unshaped."""
        return replace(self, reward_min=None)


def make_env(spec: EnvSpec | str, *, training: bool = False, **make_kwargs):
    """The one place environments are made: ``gymnasium.make(spec.id, **spec.kwargs, **make_kwargs)``
    with gymnasium-robotics registered, the spaces checked, and — for ``training=True`` only — the
    spec's training wrappers around it. ``make_kwargs`` are arguments a caller needs that are not part
    of the environment (``render_mode="rgb_array"`` for recording). A bare id is ``EnvSpec(id)``.
    With ``spec.pixels`` the environment renders into "rgb_array" and observes stacked frames
    (``wrappers.pixel_wrappers``), in evaluation as in training: the policy reads pixels."""
    import gymnasium as gym

    spec = EnvSpec.of(spec)
    env_id = spec.id
    if env_id.startswith("Fetch") or env_id.startswith("Hand"):
        with contextlib.redirect_stderr(io.StringIO()):   # its import prints a notice about Adroit hands
            import gymnasium_robotics
        gym.register_envs(gymnasium_robotics)
    import_env_module(env_id)
    make_args = {**spec.kwargs, **make_kwargs}
    if spec.pixels:
        if make_args.get("render_mode", "rgb_array") != "rgb_array":
            raise TinyRLError(f"{env_id}: pixel observations are rendered with render_mode='rgb_array', "
                              f"not {make_args['render_mode']!r}")
        make_args["render_mode"] = "rgb_array"
    try:
        env = gym.make(env_id, **make_args)
    except gym.error.Error as e:
        raise TinyRLError(f"cannot make environment '{env_id}': {e}. "
                          "Check the id (e.g. BipedalWalker-v3, Pendulum-v1)") from None
    except ImportError as e:        # "module:Env-v0" ids import the module first
        raise TinyRLError(f"cannot make environment '{env_id}': {e}") from None
    except Exception as e:          # the environment's own constructor failed: third-party code
        raise TinyRLError(f"cannot make environment '{env_id}': {type(e).__name__}: {e}") from None
    if spec.action_repeat != 1:         # inside the pixel wrappers: one frame per agent step, not per env step
        from .wrappers import ActionRepeat

        env = ActionRepeat(env, spec.action_repeat)
    if spec.pixels:
        from .wrappers import pixel_wrappers

        env = pixel_wrappers(env, spec.frame_size, spec.grayscale, spec.frame_stack, spec.crop)
    check_spaces(env, env_id, pixels=spec.pixels)
    if training and spec.reward_min is not None:
        from .wrappers import RewardFloor

        env = RewardFloor(env, spec.reward_min)
    return env


def import_env_module(env_id: str) -> None:
    """For an id "module:Env-v0" (gymnasium's way to name an environment its own module registers), import
    ``module`` with the current folder on ``sys.path`` for that import only: ``python -m`` puts the folder
    first on the path, but the ``tinyrl`` console script does not, and ``tinyrl train td3 --env
    myenv:Point-v0`` run beside myenv.py must find it. A module already imported (or found on the path
    itself) is left as it is; one that cannot be imported is a TinyRLError saying where it is looked for."""
    import importlib
    import os
    import sys

    module = env_id.split(":", 1)[0] if ":" in env_id else ""
    if not module or module in sys.modules:
        return
    cwd = os.getcwd()
    added = cwd not in sys.path and "" not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        importlib.import_module(module)
    except ModuleNotFoundError as e:
        if e.name != module.split(".")[0] and e.name != module:
            raise TinyRLError(f"cannot make environment '{env_id}': importing {module} failed: {e}") from None
        raise TinyRLError(f"cannot make environment '{env_id}': there is no module {module!r} in the current "
                          f"folder ({cwd}) or on the Python path; run tinyrl from the folder holding "
                          f"{module.replace('.', '/')}.py (or add its folder to PYTHONPATH)") from None
    except Exception as e:           # the module's own code failed: third-party code
        raise TinyRLError(f"cannot make environment '{env_id}': importing {module} failed: "
                          f"{type(e).__name__}: {e}") from None
    finally:
        if added:
            sys.path.remove(cwd)


def check_spaces(env, env_id: str = "", pixels: bool = False) -> None:
    """tinyrl's agents need a flat continuous observation vector (or, with ``pixels``, a uint8 image
    (H, W, C)) and a bounded continuous action vector."""
    from gymnasium import spaces

    obs, act = env.observation_space, env.action_space
    if not isinstance(act, spaces.Box) or len(act.shape) != 1:
        raise TinyRLError(f"{env_id}: the action space is {act}; DDPG, TD3 and SAC need a continuous "
                          "1-D Box action space (for discrete actions use a DQN-style method)")
    if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
        raise TinyRLError(f"{env_id}: the action space {act} is unbounded; a tanh actor needs finite bounds")
    if isinstance(obs, spaces.Dict):
        if set(obs.spaces) != set(GOAL_KEYS) or any(len(obs[k].shape or ()) != 1 for k in GOAL_KEYS):
            raise TinyRLError(f"{env_id}: the observation space is a Dict {list(obs.spaces)}; tinyrl reads "
                              f"dicts only as goal environments with the flat parts {list(GOAL_KEYS)}")
        if not callable(getattr(env.unwrapped, "compute_reward", None)):
            raise TinyRLError(f"{env_id}: a goal environment needs env.unwrapped.compute_reward for HER")
        return
    if pixels:
        if not isinstance(obs, spaces.Box) or len(obs.shape) != 3 or obs.dtype != np.uint8:
            raise TinyRLError(f"{env_id}: pixel observations must be a uint8 Box (H, W, C), got {obs}")
        return
    if not isinstance(obs, spaces.Box) or len(obs.shape) != 1:
        raise TinyRLError(f"{env_id}: the observation space is {obs}; tinyrl's MLPs need a flat 1-D Box "
                          "(for images, EnvSpec(pixels=True) renders frames for a convolutional encoder)")

