"""The seams of tinyrl as types: what code on one side of a seam may rely on, and nothing more.

Each class below is a ``typing.Protocol``: a class keeps the contract by having these members, without
inheriting from anything here (structural typing). CONTRIBUTING.md's "The contracts" states them in
prose; this file states the same in types, so a type checker (mypy, see pyproject.toml) checks every
place that names a role, and ``tests/test_contracts.py`` checks that the real classes keep them.

    Module     a network layer or stack (``tinyrl.nn``: Linear, MLP, ...)
    Optimizer  updates a module's params from its grads (``tinyrl.optim``: Adam, SGD)
    Buffer     replay memory an agent samples from (``buffers.ReplayBuffer``, ``her.HERBuffer``,
               ``frame_buffer.FrameReplayBuffer``)
    EnvRunner  one environment stepped for a training agent (``envs.EnvRunner``)
    Encoder    what the networks read of an observation, h = f_ξ(s) (``encoder``: NoEncoder, PixelEncoder)
    Agent      what the trainer, checkpoints and policy files use of an agent (``agents``: DDPG, TD3, SAC)
    AgentClass how an agent is made: the constructor every class in ``agents.AGENTS`` has

Shapes: N the batch, in_dim the network input (obs_dim; o + g for a goal environment), act_dim the
action. Importing this module needs NumPy alone; the classes it names in annotations are imported for
the type checker only.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import DTypeLike

    from .agents.base import AgentConfig
    from .buffers import Batch
    from .envs import Step
    from .normalizer import Normalizer

__all__ = ["Module", "Optimizer", "Buffer", "EnvRunner", "Encoder", "Agent", "AgentClass"]


@runtime_checkable
class Module(Protocol):
    """A layer with forward/cache/backward (CS231n); ``tinyrl.nn.Module`` is the base class that keeps it."""

    params: dict[str, np.ndarray]   # trained arrays by name ("W", "b"; an MLP's "<layer index>.W")
    grads: dict[str, np.ndarray]    # dL/dθ, same keys and shapes as params; only ever added to
    buffers: dict[str, np.ndarray]  # saved, untrained state (batch-norm running statistics)
    training: bool                  # True in train mode, False in eval mode (batch norm's running stats)

    @property
    def state(self) -> dict[str, np.ndarray]:
        """params and buffers, by reference (not copied)."""
        ...

    def forward(self, x: np.ndarray, /) -> Any:
        """x: (N, in) -> (N, out); caches what backward needs (a joined critic also takes a: (N, act_dim))."""
        ...

    def backward(self, grad_out: np.ndarray, param_grads: bool = True, input_grad: bool = True) -> Any:
        """grad_out: (N, out) -> dL/dx (N, in) (a joined critic: (dL/dx, dL/da)), or None if not input_grad;
        **adds** dL/dθ into grads unless param_grads=False."""
        ...

    def zero_grad(self) -> None:
        """Sets every gradient to 0: the caller does it before a backward pass (nothing else zeroes)."""
        ...

    def train(self, mode: bool = True) -> Module:
        """Sets train mode (or eval mode for mode=False) and returns the module."""
        ...

    def eval(self) -> Module:
        """Sets eval mode and returns the module."""
        ...

    def state_dict(self) -> dict[str, np.ndarray]:
        """A copy of state, safe to keep while training goes on."""
        ...

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Copies arrays into state in place (optimisers hold references to them); keys and shapes must match."""
        ...


@runtime_checkable
class Optimizer(Protocol):
    """Updates its module's params in place from its grads; never zeroes the grads."""

    def step(self) -> None:
        """One update θ ← θ − (the rule's step) for every parameter of the module."""
        ...

    def state_dict(self) -> dict[str, np.ndarray]:
        """Its state in plain arrays (Adam: m, v, t), for checkpoints."""
        ...

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restores what state_dict returned."""
        ...


@runtime_checkable
class Buffer(Protocol):
    """Replay memory (``tinyrl.buffers`` states it in full); an agent holds one and never asks which kind."""

    @property
    def normalizer(self) -> Normalizer | None:
        """Observation statistics applied in sample and inputs, or None (a plain attribute satisfies it)."""
        ...

    @property
    def rng(self) -> np.random.Generator:
        """What sample draws with (the agent's own unless one was plugged in)."""
        ...

    def add(self, obs: Any, action: np.ndarray, reward: float, next_obs: Any, terminated: bool,
            truncated: bool = False) -> None:
        """One env step as env.step returned it: obs, next_obs (obs_dim,) or a goal dict; action (act_dim,)."""
        ...

    def sample(self, batch_size: int) -> Batch:
        """-> Batch(obs (N, in_dim), action (N, act_dim), reward (N, 1), next_obs (N, in_dim), terminated (N, 1))."""
        ...

    def inputs(self, obs: Any) -> np.ndarray:
        """What the networks see for an observation (or a batch): flattened, normalised if it normalises."""
        ...

    def state_dict(self) -> dict[str, np.ndarray]:
        """Everything needed to resume; the normaliser's arrays under ``normalizer/`` keys."""
        ...

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restores what state_dict returned."""
        ...

    def __len__(self) -> int:
        """How many transitions can be sampled."""
        ...

    @property
    def nbytes(self) -> int:
        """The memory its arrays hold, in bytes."""
        ...


@runtime_checkable
class EnvRunner(Protocol):
    """One environment stepped for a training agent; ``tinyrl.envs.EnvRunner`` keeps it."""

    obs: Any                        # the current state s_t: float32 (obs_dim,), or a goal env's dict of parts
    new_episode: bool               # True when obs is the first state of an episode
    finished: list[tuple[float, int, float | None]]   # (return, length, success) of episodes ended since read

    def step(self, action: np.ndarray) -> Step:
        """a ∈ [−1, 1]^act_dim, rescaled to the env's bounds -> Step(reward, next_obs, terminated, truncated,
        info); then s ← s′, or a reset when the episode ended."""
        ...


@runtime_checkable
class Encoder(Protocol):
    """h = f_ξ(s): what an agent's networks read of the buffer's inputs (``tinyrl.encoder``). ``NoEncoder``
    is h = s; ``PixelEncoder`` (convolutions, trained by the critics' loss) has ``net``, ``opt``, ``out_dim``."""

    learns: bool                    # False: h = s, and the agents ask for no dL/dh

    def encode(self, obs: np.ndarray, next_obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A training batch's (h, h′): (N, ...) ×2 -> (N, in_dim) ×2; h keeps the cache ``learn`` uses."""
        ...

    def features(self, obs: np.ndarray) -> np.ndarray:
        """h for acting and evaluation (no augmentation): (N, ...) -> (N, in_dim)."""
        ...

    def learn(self, grad_h: np.ndarray) -> None:
        """One optimiser step of ξ on dL/dh (N, in_dim) of the batch ``encode`` saw last."""
        ...


@runtime_checkable
class Agent(Protocol):
    """What the trainer, checkpoints and policy files use of an agent (``tinyrl.agents.base``)."""

    # Read-only (properties), so that an agent may hold narrower types: DDPGConfig for cfg, MLPs in nets.
    @property
    def name(self) -> str:
        """The registry name ("ddpg", "td3", "sac")."""
        ...

    @property
    def METRICS(self) -> Mapping[str, str]:
        """Metric name -> what it means and what healthy looks like."""
        ...

    @property
    def policy_head(self) -> str:
        """How the actor's output becomes the greedy action (a key of tinyrl.policy.HEADS)."""
        ...

    @property
    def cfg(self) -> AgentConfig:
        """Its hyperparameters, an AgentConfig subclass."""
        ...

    @property
    def obs_dim(self) -> int:
        """in_dim, the size of the network input."""
        ...

    @property
    def act_dim(self) -> int:
        """The size of an action."""
        ...

    @property
    def nets(self) -> Mapping[str, Module]:
        """Every network by name; nets["actor"] is what a policy file stores."""
        ...

    @property
    def opts(self) -> Mapping[str, Optimizer]:
        """Every optimiser by name."""
        ...

    @property
    def buffer(self) -> Buffer:
        """Its replay memory."""
        ...

    @property
    def rng(self) -> np.random.Generator:
        """Its random generator (saved in checkpoints)."""
        ...

    @property
    def encoder(self) -> Encoder:
        """What its networks read of the buffer's inputs: h = s (NoEncoder), or a pixel encoder's features."""
        ...

    @property
    def counters(self) -> dict[str, int]:
        """env_steps, critic_updates, actor_updates."""
        ...

    def train_step(self, runner: EnvRunner, /) -> dict[str, float]:
        """One env step of the pseudocode's loop body (runner passed by position) -> METRICS, or {} if no update."""
        ...

    def update(self) -> dict[str, float]:
        """One gradient step of the algorithm on self.buffer.sample(cfg.batch_size) -> its metrics."""
        ...

    def updates(self, n: int) -> dict[str, float]:
        """n calls of update -> each metric's mean over them ({} for n = 0); train_step's last line."""
        ...

    def gradient_steps_due(self) -> int:
        """How many gradient steps follow the env step just taken (0 in the warm-up; update_every, ...)."""
        ...

    def act_greedy(self, obs: Any) -> np.ndarray:
        """The greedy action: obs (obs_dim,) or a goal dict -> (act_dim,) in [−1, 1], on buffer.inputs(obs)."""
        ...

    def state_dict(self) -> dict[str, np.ndarray]:
        """nets/<name>/…, opts/<name>/…, buffer/…, noise/… (if any), rng and counters, for checkpoints."""
        ...

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        """Restores what state_dict returned, into an agent built with the same config."""
        ...


@runtime_checkable
class AgentClass(Protocol):
    """An agent's class: how the trainer makes one (``tinyrl.agents.AGENTS`` maps names to these)."""

    def __call__(self, obs_dim: int, act_dim: int, cfg: AgentConfig, seed: int = 0, dtype: DTypeLike = np.float32,
                 buffer: Buffer | None = None, buffer_size: int = 1_000_000, encoder: Encoder | None = None) -> Agent:
        """-> an agent for inputs (obs_dim,) and actions (act_dim,); buffer None: its own ReplayBuffer;
        encoder: the networks read h = encoder(s), obs_dim = its width (None: h = s)."""
        ...
