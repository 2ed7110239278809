"""TD3's update from pixels, tinyrl's against its PyTorch twin (benchmarks/_torch_pixel.py), in float64.

The twin is the yardstick benchmarks/bench_pixel_td3.py times tinyrl against, written with autograd
the way DrQ-v2 writes its update (arXiv:2107.09645): random shifts of s and s′, h′ = f_ξ(s′) without a
gradient, h = f_ξ(s) with one, both critics' losses back-propagated into the critics and the encoder,
Adam steps of each, the delayed actor step on h detached, Polyak averages. From the same weights, on
the same minibatches, shifts and smoothing noise, after UPDATES updates every parameter of every
network (encoder and targets included), every Adam moment and the reported losses must agree to
RTOL = 1e-10 (tests/test_torch_twin.py's tolerances and its assert_same). So the benchmark's two sides do
the same work, and tinyrl's hand-written pixel update is the one autograd computes.

The last test breaks tinyrl on purpose (the actor's gradient also trains the encoder, the mistake
DrQ-v2 and SAC-AE avoid) and checks that the comparison fails.
"""

import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="PyTorch is not installed: this test compares tinyrl's pixel update "
                                            "with PyTorch autograd (CI installs torch==2.13.0, CPU build)")

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _torch_pixel import PixelTD3Twin, as_tinyrl  # noqa: E402  (the benchmark's twin, after the skip)
from test_torch_twin import assert_same  # noqa: E402  (the state twin's comparison, the same float64 tolerances)

from tinyrl.agents import TD3, TD3Config  # noqa: E402
from tinyrl.buffers import Batch  # noqa: E402
from tinyrl.encoder import make_encoder  # noqa: E402

OBS_SHAPE, ACT, N = (13, 13, 3), 2, 8          # 13×13, 3 stacked grayscale frames
UPDATES = 4                                     # the actor and targets step twice (policy delay 2)
NETS = ("actor", "critic1", "critic2", "actor_target", "critic1_target", "critic2_target")


def make_agent() -> TD3:
    """A float64 TD3 with a PixelEncoder, built as tinyrl.train.build builds one for EnvSpec(pixels=True):
    two 3×3 convolutions of 4 channels (13×13 -> 6×6 -> 4×4), 6 features, shifts of up to 2 pixels."""
    cfg = TD3Config(hidden=(8, 7), batch_size=N, start_steps=0, tau=0.05, encoder_channels=4, encoder_layers=2,
                    encoder_features=6, random_shift=2)
    encoder = make_encoder(OBS_SHAPE, cfg, seed=3, dtype=np.float64)
    return TD3(encoder.out_dim, ACT, cfg, seed=3, dtype=np.float64, buffer_size=100, encoder=encoder)


def batches(seed: int) -> list[Batch]:
    rng = np.random.default_rng(seed)
    return [Batch(rng.uniform(0, 1, (N, *OBS_SHAPE)), rng.uniform(-0.9, 0.9, (N, ACT)), rng.standard_normal((N, 1)),
                  rng.uniform(0, 1, (N, *OBS_SHAPE)), (rng.random((N, 1)) < 0.25).astype(np.float64))
            for _ in range(UPDATES)]


def run_both(agent: TD3) -> tuple[TD3, PixelTD3Twin]:
    """UPDATES updates of the agent and of its twin, fed the same batches, shifts and smoothing noise;
    the losses compared after each."""
    twin = PixelTD3Twin(torch, agent)
    bs = batches(0)
    queue = list(bs)
    agent.buffer.sample = lambda n: queue.pop(0)                              # [8] the same minibatches
    agent.encoder.shift_rng = np.random.default_rng(21)                       # the same shifts: one seed,
    twin_shifts = np.random.default_rng(21)                                   # drawn in tinyrl's order (s′, s)
    reach = 2 * agent.encoder.shift + 1
    twin.offsets = lambda n: torch.from_numpy(np.concatenate([twin_shifts.integers(0, reach, size=(2, n)),
                                                              twin_shifts.integers(0, reach, size=(2, n))]))
    cfg, rng = agent.cfg, np.random.default_rng(11)
    noises = [np.clip(cfg.target_noise_sigma * rng.standard_normal((N, ACT)), -cfg.target_noise_clip,
                      cfg.target_noise_clip) for _ in bs]
    ours_noise, their_noise = list(noises), list(noises)
    agent.target_noise.sample = lambda step=0, batch=None: ours_noise.pop(0)  # clip(ε, −c, c), ε ~ N(0, σ̃)
    twin.smoothing = lambda n: torch.from_numpy(their_noise.pop(0))
    for b in bs:
        ours, theirs = agent.update(), twin.update(b)
        assert ours.keys() == theirs.keys(), f"metrics: tinyrl {sorted(ours)}, torch {sorted(theirs)}"
        for k in ours:
            assert_same(k, ours[k], theirs[k])
    assert not queue and not ours_noise and not their_noise
    return agent, twin


def assert_agree(agent: TD3, twin: PixelTD3Twin) -> None:
    """Every parameter of every network and the encoder, and the Adam moments of the encoder and both
    critics (Adam's step is nearly blind to a gradient's scale; its moments are not)."""
    enc = agent.encoder
    for name in NETS:
        for key, theirs in as_tinyrl(twin.nets[name], agent.nets[name]).items():
            assert_same(f"{name} '{key}'", agent.nets[name].params[key], theirs)
    for key, theirs in as_tinyrl(twin.encoder, enc.net, enc.obs_shape).items():
        assert_same(f"encoder '{key}'", enc.net.params[key], theirs)
    moments = [("encoder", enc.opt, twin.encoder, enc.net, enc.obs_shape, twin.encoder_opt)]
    moments += [(k, agent.opts[k], twin.nets[k], agent.nets[k], None, twin.critic_opt) for k in ("critic1", "critic2")]
    for name, ours, net, tiny_net, shape, opt in moments:
        for moment, key in (("m", "exp_avg"), ("v", "exp_avg_sq")):
            values = {p: st[key] for p, st in opt.state.items()}
            for k, theirs in as_tinyrl(net, tiny_net, shape, values).items():
                assert_same(f"{name} Adam {moment} '{k}'", getattr(ours, moment)[k], theirs)


def test_pixel_td3_update_matches_its_pytorch_twin():
    agent = make_agent()
    before = {k: v.state_dict() for k, v in agent.nets.items()}
    agent, twin = run_both(agent)
    assert agent.counters["actor_updates"] == UPDATES // 2
    assert_agree(agent, twin)
    for name, state in before.items():             # the comparison means something only if everything moved
        assert any(not np.array_equal(v, agent.nets[name].params[k]) for k, v in state.items()), f"{name} never moved"


def test_the_comparison_fails_if_the_actor_trains_the_encoder():
    """The mistake the recipe forbids: the actor's loss −Q(h, π(h)) also moves ξ (here its gradient
    through π is handed to the encoder after the actor's backward). The twin keeps h detached, so the
    encoder and everything after it must differ."""
    agent = make_agent()
    actor_backward = agent.actor.backward

    def leaky_backward(grad_out, param_grads=True, input_grad=True):
        grad_h = actor_backward(grad_out, param_grads=param_grads, input_grad=True)
        agent.encoder.learn(grad_h)                  # wrong: ξ ← ξ − η ∇_ξ(−J)
        return grad_h if input_grad else None

    agent.actor.backward = leaky_backward
    with pytest.raises(AssertionError, match="differs"):
        assert_agree(*run_both(agent))
