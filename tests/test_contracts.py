"""The real classes keep the contracts of tinyrl/contracts.py: every member each Protocol names exists, and
every method accepts the call the Protocol describes (same parameter names, kinds and defaults).

``isinstance`` with a runtime-checkable Protocol only asks whether each member exists; the signature check
below is what catches a renamed parameter or a dropped default. Both are shown to reject a class that
breaks the contract, so these tests can fail.
"""

import inspect

import numpy as np
import pytest

from tinyrl import contracts
from tinyrl.agents import AGENTS
from tinyrl.buffers import ReplayBuffer
from tinyrl.envs import EnvRunner
from tinyrl.episode_filter import EpisodeFilter
from tinyrl.her import HERBuffer
from tinyrl.nn import MLP, Linear
from tinyrl.optim import SGD, Adam

from test_agents import ToyEnv

OBS, GOAL, ACT = 5, 3, 2


def protocol_members(proto) -> dict[str, object]:
    """name -> the Protocol's own definition (a function, a property, or None for a data member)."""
    members: dict[str, object] = {}
    for klass in reversed(proto.__mro__):
        if klass is object or not getattr(klass, "_is_protocol", False) or klass.__name__ in ("Protocol", "Generic"):
            continue
        members.update(dict.fromkeys(getattr(klass, "__annotations__", {})))
        for name, value in vars(klass).items():
            if (callable(value) or isinstance(value, property)) and (not name.startswith("_") or name in (
                    "__len__", "__call__")):
                members[name] = value
    return members


def signature_problems(expected: inspect.Signature, actual: inspect.Signature) -> list[str]:
    """What stops ``actual`` from accepting every call that ``expected`` allows (both without self)."""
    problems = []
    exp = [p for p in expected.parameters.values() if p.name != "self"]
    act = [p for p in actual.parameters.values() if p.name != "self"]
    by_name = {p.name: p for p in act}
    positional = [p for p in act if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    takes_varargs = any(p.kind == p.VAR_POSITIONAL for p in act)
    used = set()
    for i, p in enumerate(exp):
        if p.kind == p.POSITIONAL_ONLY:                # matched by position, its name is free
            if i < len(positional):
                match = positional[i]
            elif takes_varargs:
                continue
            else:
                problems.append(f"takes no positional argument {i + 1} ({p.name})")
                continue
        else:
            match = by_name.get(p.name)
            if match is None:
                problems.append(f"has no parameter '{p.name}'")
                continue
            if p.kind == p.POSITIONAL_OR_KEYWORD and (i >= len(positional) or positional[i] is not match):
                problems.append(f"'{p.name}' is not positional argument {i + 1}")
        used.add(match.name)
        if p.default is not p.empty:
            if match.default is match.empty:
                problems.append(f"'{match.name}' has no default (the contract's is {p.default!r})")
            elif not (match.default is p.default or match.default == p.default):
                problems.append(f"'{match.name}' defaults to {match.default!r}, the contract says {p.default!r}")
    for p in act:
        if p.name not in used and p.default is p.empty and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            problems.append(f"needs an argument '{p.name}' the contract does not pass")
    return problems


def contract_problems(proto, obj, owner=None) -> list[str]:
    """Every way ``obj`` (an instance, or for AgentClass a class) breaks ``proto``: missing members, and
    methods whose signature does not accept the contract's call."""
    owner = owner or type(obj)
    problems = []
    for name, spec in protocol_members(proto).items():
        if name == "__call__" and isinstance(obj, type):          # a class: calling it runs __init__
            actual = inspect.signature(obj)
        elif not hasattr(obj, name):
            problems.append(f"{owner.__name__} has no '{name}'")
            continue
        else:
            if spec is None or isinstance(spec, property):
                continue                                          # a data member: existing is all we can check
            actual = inspect.signature(getattr(obj, name))
        expected = inspect.signature(spec)
        problems += [f"{owner.__name__}.{name}: {p}" for p in signature_problems(expected, actual)]
    return problems


def goal_reward(achieved_goal, desired_goal, info):
    return -(np.linalg.norm(achieved_goal - desired_goal, axis=-1) > 0.05).astype(np.float32)


def buffers():
    return {"ReplayBuffer": ReplayBuffer(OBS, ACT, 100),
            "HERBuffer": HERBuffer(OBS, GOAL, ACT, 100, 10, goal_reward, strategy="future", k=4),
            "EpisodeFilter": EpisodeFilter(ReplayBuffer(OBS, ACT, 100), 0.0, 0.1, np.random.default_rng(0))}


def agent(algo):
    agent_cls, cfg_cls = AGENTS[algo]
    return agent_cls(OBS, ACT, cfg_cls(hidden=(7, 6)), seed=0, buffer=ReplayBuffer(OBS, ACT, 100))


@pytest.mark.parametrize("name", ["ReplayBuffer", "HERBuffer", "EpisodeFilter"])
def test_buffers_keep_the_buffer_contract(name):
    buf = buffers()[name]
    assert isinstance(buf, contracts.Buffer)
    assert contract_problems(contracts.Buffer, buf) == []


@pytest.mark.parametrize("algo", sorted(AGENTS))
def test_agents_keep_the_agent_contract(algo):
    a = agent(algo)
    assert isinstance(a, contracts.Agent)
    assert contract_problems(contracts.Agent, a) == []
    for name, net in a.nets.items():
        assert isinstance(net, contracts.Module), name
        assert contract_problems(contracts.Module, net) == []
    for name, opt in a.opts.items():
        assert isinstance(opt, contracts.Optimizer), name
        assert contract_problems(contracts.Optimizer, opt) == []
    assert isinstance(a.buffer, contracts.Buffer)


@pytest.mark.parametrize("algo", sorted(AGENTS))
def test_agent_classes_take_the_contract_constructor(algo):
    agent_cls, _ = AGENTS[algo]
    assert isinstance(agent_cls, contracts.AgentClass)
    assert contract_problems(contracts.AgentClass, agent_cls, owner=agent_cls) == []


def test_env_runner_keeps_the_runner_contract():
    runner = EnvRunner(ToyEnv(), seed=0)
    assert isinstance(runner, contracts.EnvRunner)
    assert contract_problems(contracts.EnvRunner, runner) == []


def test_layers_and_optimisers_keep_theirs():
    mlp = MLP([OBS, 4, ACT], join_at=1, join_dim=ACT)
    for module in (Linear(OBS, ACT), mlp, *mlp.layers):
        assert isinstance(module, contracts.Module), type(module).__name__
        assert contract_problems(contracts.Module, module) == []
    for opt in (Adam(mlp), SGD(mlp)):
        assert isinstance(opt, contracts.Optimizer)
        assert contract_problems(contracts.Optimizer, opt) == []


# ---- the checks can fail --------------------------------------------------------------------------------
class BufferWithoutInputs:
    """A buffer that forgot ``inputs``: the agent could not act on what the networks learn from."""

    def __init__(self):
        self.normalizer, self.rng, self.nbytes = None, np.random.default_rng(), 0

    def add(self, obs, action, reward, next_obs, terminated, truncated=False): ...
    def sample(self, batch_size): ...
    def state_dict(self): ...
    def load_state_dict(self, state): ...
    def __len__(self): return 0


class BufferWithWrongSignatures(BufferWithoutInputs):
    """Every member present, but add has no truncated flag and sample renamed its argument."""

    def add(self, obs, action, reward, next_obs, terminated): ...
    def sample(self, n): ...
    def inputs(self, obs): ...


def test_a_buffer_missing_a_member_is_rejected():
    buf = BufferWithoutInputs()
    assert not isinstance(buf, contracts.Buffer)
    assert contract_problems(contracts.Buffer, buf) == ["BufferWithoutInputs has no 'inputs'"]


def test_a_buffer_with_a_wrong_signature_is_rejected():
    buf = BufferWithWrongSignatures()
    assert isinstance(buf, contracts.Buffer)          # isinstance only sees names ...
    problems = contract_problems(contracts.Buffer, buf)
    assert problems == ["BufferWithWrongSignatures.add: has no parameter 'truncated'",      # ... this sees more
                        "BufferWithWrongSignatures.sample: has no parameter 'batch_size'",
                        "BufferWithWrongSignatures.sample: needs an argument 'n' the contract does not pass"], problems


def test_an_agent_class_with_another_constructor_is_rejected():
    class Reordered:
        def __init__(self, act_dim, obs_dim, cfg, seed=1, buffer=None): ...

    problems = contract_problems(contracts.AgentClass, Reordered, owner=Reordered)
    assert "Reordered.__call__: 'obs_dim' is not positional argument 1" in problems
    assert "Reordered.__call__: 'seed' defaults to 1, the contract says 0" in problems
    assert "Reordered.__call__: has no parameter 'dtype'" in problems


def test_contracts_import_with_numpy_alone():
    import subprocess
    import sys
    code = ("import sys, tinyrl.contracts; heavy = [m for m in sys.modules if m.split('.')[0] in "
            "('gymnasium', 'mujoco', 'matplotlib', 'tqdm', 'torch', 'Box2D')]; assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True)
