"""What a run is made of: its settings (``RunConfig``, and which of them a resume may change), and
building its agent, environment and replay buffer from them.

The agent's own hyperparameters are in ``tinyrl.agents.base.AgentConfig``; the settings here are the
run's: how long, how often to evaluate, log and checkpoint, and which replay buffer the agent learns
from (its size, HER, input normalisation, an episode filter).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..agents import AGENTS
from ..buffers import ReplayBuffer
from ..contracts import Buffer
from ..encoder import make_encoder
from ..envs import EnvSpec, input_dim, is_goal_env, make_env, obs_layout
from ..episode_filter import EpisodeFilter
from ..errors import TinyRLError
from ..frame_buffer import FrameReplayBuffer
from ..her import HERBuffer
from ..normalizer import Normalizer
from ..settings import FLAG, TEXT, Valid, check_values, choice, integer, number

SEED_MAX = 2**64 - 1
"""The largest run seed. The generators take any integer ≥ 0 (``np.random.default_rng(seed)``, the
buffer's ``default_rng([seed, 1])``, an episode filter's ``default_rng([seed, 2])``,
``SeedSequence(seed, spawn_key=(i,))`` per episode), but a checkpoint holds the seed as an array
(``EnvRunner.state_dict``), and NumPy's widest integer is uint64."""


ENV_SPEC = Valid("parsed", parse=EnvSpec.coerce,
                 what='an environment id such as "Pendulum-v1", or a spec {"id": ..., "reward_min": ...}')


@dataclass
class RunConfig:
    """Settings of a run that are not the agent's hyperparameters."""

    algo: str = "td3"
    """Agent name: "ddpg", "td3" or "sac"."""
    env: EnvSpec = field(default_factory=lambda: EnvSpec("Pendulum-v1"))
    """The environment and its wrappers (``tinyrl.envs.EnvSpec``: id, make arguments, training-only reward
    shaping); config.json records it as a dict, and a bare id is accepted where a spec is given."""
    seed: int = 0
    """Seeds the agent's generator (init, noise, sampling) and the first env reset; at most ``SEED_MAX``."""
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
    keep_snapshots: bool = True
    """Keep the policy of every evaluation as snapshots/policy-STEP.npz, so any point of a learning curve
    can be re-evaluated later on fresh episodes (a walker policy is about 300 kB)."""
    init_from: str | None = None
    """A finished run folder whose networks start this run (transfer, e.g. FetchReach -> FetchPush):
    see tinyrl.transfer. The hidden layers must match; inputs the tasks share are mapped by name."""
    buffer_size: int = 1_000_000
    """Replay capacity in transitions; the oldest are overwritten."""
    her: str = "future"
    """Goal environments only: hindsight relabelling strategy of the HER buffer, "future", "final",
    "episode" or "none" (plain replay of the original goals). Ignored for other environments."""
    her_k: int = 4
    """Goal environments only: k relabelled goals per original one; a fraction k/(k + 1) of each
    sampled minibatch is relabelled (k = 4: 80 %)."""
    normalize_obs: bool | None = None
    """Normalise network inputs by running mean/std (clipped to ±5, as in HER's code). None: on for goal
    environments, off otherwise."""
    filter_return: float | None = None
    """Keep the episodes that went wrong (tinyrl.episode_filter): an episode whose training return (the
    rewards after the spec's training wrappers, e.g. reward_min) is below this is always stored, any
    other with probability ``filter_keep``. None: every episode is stored, as it happens. Vector
    observations without HER, in an environment with a time limit, only."""
    filter_keep: float | None = None
    """With ``filter_return``: the probability of storing an episode whose training return is at least
    ``filter_return``. None: 0.1 when filter_return is set (``DEFAULT_FILTER_KEEP``)."""
    stop_at: float | None = None
    """Stop early once an evaluation's mean return is ≥ this (checked after each evaluation; the run can be
    resumed to go on). None: train all ``steps``."""
    stop_at_success: float | None = None
    """Goal environments: stop early once an evaluation's success rate is ≥ this, in [0, 1]. Kept apart
    from ``stop_at`` because a return and a rate are different quantities (a Fetch return lies in [−50, 0])."""

    # The type and range of every field above (see tinyrl.agents.base.Valid).
    VALID = {
        "algo": TEXT, "env": ENV_SPEC, "seed": integer(0, SEED_MAX), "steps": integer(1), "eval_every": integer(1),
        "eval_episodes": integer(1), "eval_seed": integer(0), "log_every": integer(1),
        "checkpoint_every": integer(1), "keep_snapshots": FLAG,
        "init_from": Valid("str", nullable=True), "buffer_size": integer(1),
        "her": choice("future", "final", "episode", "none"), "her_k": integer(0),
        "normalize_obs": Valid("bool", nullable=True), "filter_return": number(nullable=True),
        "filter_keep": number(0, 1, nullable=True), "stop_at": number(nullable=True),
        "stop_at_success": number(0, 1, nullable=True),
    }

    def __post_init__(self) -> None:
        self.env = EnvSpec.coerce(self.env)      # RunConfig(env="Pendulum-v1") and config.json's dict too
        if self.filter_keep is not None and self.filter_return is None:
            raise ValueError(f"filter_keep = {self.filter_keep:g} has no effect without filter_return: set "
                             "filter_return=... too, or drop filter_keep")

    @classmethod
    def from_dict(cls, values: dict) -> RunConfig:
        """The run settings over the defaults, each checked against ``VALID`` (a ValueError names the
        first bad one). A config.json from before a field existed gets that field's default."""
        return cls(**check_values("run", dict(values), cls.VALID))


# What ``tinyrl train --resume RUN`` may change: lengths and intervals of a run, and learning rates (to
# resume a run that diverged with gentler ones; Adam's state does not depend on them). Everything else
# would make the checkpoint mean something else, and is an error.
RESUMABLE = {"run": ("steps", "eval_every", "eval_episodes", "log_every", "checkpoint_every", "keep_snapshots",
                     "stop_at", "stop_at_success"),
             "agent": ("actor_lr", "critic_lr", "alpha_lr")}

BUFFER_SETTINGS = ("buffer_size", "her", "her_k", "normalize_obs")
"""The replay buffer's settings: run settings (only the buffer the run builds reads them). config.json
files written before they moved here hold them under "agent" (``tinyrl.train.folder.migrate_config``)."""

FILTER_SETTINGS = ("filter_return", "filter_keep")
"""The episode filter's settings (``tinyrl.episode_filter``): run settings, as the buffer's are; they
were never agent settings, so no config.json holds them under "agent"."""

DEFAULT_FILTER_KEEP = 0.1
"""filter_keep when filter_return is set and filter_keep is not."""


def refuse_buffer_settings(agent_settings: dict, advice: str | None = None) -> None:
    """A buffer setting given as an agent one (``--set buffer_size=…``) is a one-line error naming the
    flag that sets it; ``advice`` (formatted with ``key``) replaces that message where there is no such
    flag (tinyrl bench)."""
    for key in (*BUFFER_SETTINGS, *FILTER_SETTINGS):
        if key in agent_settings:
            raise TinyRLError(advice.format(key=key) if advice else
                              f"{key} is a run setting, not an agent one: set it with --run-set {key}=... "
                              f"(run_overrides in Python)")


def refuse_env_settings(run_settings: dict) -> None:
    """A field of the environment spec given as a run setting (``--run-set reward_min=…``) is a one-line
    error naming the flag that sets it."""
    for key in run_settings:
        if key in EnvSpec.VALID and key not in RunConfig.VALID:
            raise TinyRLError(f"{key} is part of the environment spec, not a run setting: set it with "
                              f"--env-set {key}=... (env_overrides in Python)")


SET_BY_CALLER = ("algo", "env", "seed")
"""Run settings a command or the Python API sets itself (the algorithm, the environment, the seed), so
they are not among the settings ``setting_tables`` offers."""


def setting_tables(algo: str) -> dict[str, dict[str, Valid]]:
    """-> {"agent": table, "run": table, "env": table}: the ``VALID`` tables a setting of an ``algo`` run
    is checked against: the agent config's (tinyrl.agents), RunConfig's less ``SET_BY_CALLER``, and the
    environment spec's (tinyrl.envs.EnvSpec) less its id. The table that holds a name is what makes it an
    agent, a run or an environment setting (a sweep's --grid and the Python API's keywords are sorted so)."""
    if algo not in AGENTS:
        raise TinyRLError(f"unknown algorithm '{algo}': choose one of {sorted(AGENTS)}")
    return {"agent": dict(AGENTS[algo][1].VALID),
            "run": {name: valid for name, valid in RunConfig.VALID.items() if name not in SET_BY_CALLER},
            "env": {name: valid for name, valid in EnvSpec.VALID.items() if name != "id"}}


def part_of(tables: dict[str, dict[str, Valid]], key: str) -> str | None:
    """Which part's table holds ``key`` ("agent", "run" or "env"), or None."""
    return next((part for part, table in tables.items() if key in table), None)


def check_run_with_agent(run: RunConfig, cfg) -> None:
    """Rules that tie the run's settings to its agent's (each config checks its own fields): a minibatch
    must fit in the replay buffer. A ValueError names the settings."""
    if cfg.batch_size > run.buffer_size:
        raise ValueError(f"invalid setting batch_size = {cfg.batch_size}: a minibatch cannot be larger "
                         f"than the replay buffer (buffer_size = {run.buffer_size})")


def build(run: RunConfig, agent_settings: dict, training: bool = True):
    """The run's environment and a new agent for it (its replay buffer chosen by ``make_buffer``):
    -> (env, agent). Every setting is checked; a bad one is a TinyRLError. ``training``: the environment
    has the spec's training-only wrappers (what the agent learns from); False gives the one an
    evaluation sees."""
    if run.algo not in AGENTS:
        raise TinyRLError(f"unknown algorithm '{run.algo}': choose one of {sorted(AGENTS)}")
    refuse_buffer_settings(agent_settings)
    agent_cls, cfg_cls = AGENTS[run.algo]
    try:
        cfg = cfg_cls.from_dict(agent_settings)
    except (TypeError, ValueError) as e:
        raise TinyRLError(str(e)) from None
    try:
        check_run_with_agent(run, cfg)
    except ValueError as e:
        raise TinyRLError(str(e)) from None
    env = make_env(run.env, training=training)
    try:
        layout, act_dim = obs_layout(env), env.action_space.shape[0]
        encoder = None
        if run.env.pixels:                 # the networks read h = f_ξ(frames) (tinyrl.encoder): obs_dim = F
            try:
                encoder = make_encoder(env.observation_space.shape, cfg, run.seed)
            except ValueError as e:
                raise TinyRLError(f"{e} (frame_size = {run.env.frame_size}, encoder_layers = {cfg.encoder_layers}): "
                                  "use larger frames (--env-set frame_size=) or fewer layers") from None
            obs_dim = encoder.out_dim
            _check_memory(run.buffer_size, 0, act_dim, frame_bytes=int(np.prod(env.observation_space.shape))
                          // run.env.frame_stack)
        else:
            obs_dim = input_dim(layout)
            _check_memory(run.buffer_size, obs_dim, act_dim)
        try:
            agent = agent_cls(obs_dim, act_dim, cfg, seed=run.seed, buffer=make_buffer(run, env, run.seed),
                              buffer_size=run.buffer_size, encoder=encoder)
        except MemoryError:
            raise TinyRLError(f"not enough memory for a replay buffer of buffer_size = {run.buffer_size}; "
                              "choose a smaller one") from None
        except ValueError as e:
            raise TinyRLError(f"cannot build the {run.algo} agent: {e}") from None
    except BaseException:
        env.close()
        raise
    return env, agent


def _check_memory(buffer_size: int, obs_dim: int, act_dim: int, frame_bytes: int = 0) -> None:
    """A replay buffer larger than the machine's memory fails when the run is made, not hours later when
    it has filled: about (2 obs + act + 2) float32 per transition (216 B for the walker); for pixels, one
    uint8 frame + 17 B + the action per frame slot (``tinyrl.frame_buffer``)."""
    need = buffer_size * ((2 * obs_dim + act_dim + 2) * 4 + (frame_bytes + 17 if frame_bytes else 0))
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return
    if need > total:
        raise TinyRLError(f"invalid setting buffer_size = {buffer_size}: its arrays would take {need / 1e9:.1f} GB, "
                          f"more than this machine's {total / 1e9:.1f} GB of memory")


def make_buffer(run: RunConfig, env, seed: int) -> Buffer | None:
    """The buffer a run learns from: for a goal environment HER's episode buffer (unless run.her is
    "none"); for pixel observations a FrameReplayBuffer (each frame once, ``buffer_size`` frames); else a
    uniform ReplayBuffer, behind an EpisodeFilter when run.filter_return is set; with the input normaliser
    when run.normalize_obs (None: on for goal environments; pixels are scaled to [0, 1], never
    normalised). ``run`` is a RunConfig (its ``BUFFER_SETTINGS``, ``FILTER_SETTINGS`` and env spec). A buffer made here
    draws from its own generator, seeded from the run's seed; the agent's checkpoint saves that
    generator's state with its own. None: the agent builds its own uniform ReplayBuffer, drawing from its
    generator."""
    layout, goal_env = obs_layout(env), is_goal_env(env)
    if run.filter_return is not None:
        if run.env.pixels:
            raise TinyRLError("filter_return filters the episodes of a plain replay buffer; the pixel frame buffer "
                              "keeps episodes its own way: drop filter_return")
        if goal_env and run.her != "none":
            raise TinyRLError("filter_return filters the episodes of a plain replay buffer; HER's episode buffer "
                              "keeps episodes its own way: drop filter_return, or add --run-set her=none")
        if not (env.spec is not None and env.spec.max_episode_steps):
            raise TinyRLError(f"filter_return holds each episode back until it ends, and {run.env.id} has no time "
                              "limit: give it one (--env-kwargs '{\"max_episode_steps\": N}') or drop filter_return")
    if run.env.pixels:
        if run.normalize_obs or goal_env:
            raise TinyRLError("pixels=true trains from frames scaled to [0, 1]: drop normalize_obs (and HER's goal "
                              "environments, whose goals are vectors, are not observed as pixels here)")
        h, w, kc = env.observation_space.shape
        return FrameReplayBuffer((h, w, kc // run.env.frame_stack), run.env.frame_stack, env.action_space.shape[0],
                                 run.buffer_size, rng=np.random.default_rng([seed, 1]))
    normalize = goal_env if run.normalize_obs is None else run.normalize_obs
    obs_dim, act_dim = input_dim(layout), env.action_space.shape[0]
    normalizer = Normalizer(obs_dim) if normalize else None
    rng = np.random.default_rng([seed, 1])
    if goal_env and run.her != "none":
        steps = env.spec.max_episode_steps if env.spec is not None else None
        if not steps:
            raise TinyRLError(f"{env.spec.id if env.spec else env}: HER needs a time limit (max_episode_steps)")
        try:
            return HERBuffer(layout["observation"], layout["desired_goal"], act_dim, run.buffer_size, steps,
                             env.unwrapped.compute_reward, strategy=run.her, k=run.her_k, rng=rng,
                             normalizer=normalizer)
        except ValueError as e:
            raise TinyRLError(f"HER buffer: {e}") from None
    if run.filter_return is not None:          # uniform replay of the episodes an EpisodeFilter keeps
        keep = DEFAULT_FILTER_KEEP if run.filter_keep is None else run.filter_keep
        return EpisodeFilter(ReplayBuffer(obs_dim, act_dim, run.buffer_size, rng=rng, normalizer=normalizer),
                             run.filter_return, keep, np.random.default_rng([seed, 2]))
    if normalizer is not None:
        return ReplayBuffer(obs_dim, act_dim, run.buffer_size, rng=rng, normalizer=normalizer)
    return None                    # the agent builds its own uniform ReplayBuffer, drawing from its generator
