"""The encoder seam (tinyrl/encoder.py): agents learning from pixels through a shared conv encoder.

What is checked: the gradient each agent hands its encoder is exactly dL/dh of its critics' TD losses
(centred differences in float64, targets held fixed as the algorithm holds them); the encoder itself is
gradient-checked; the random shift moves every image by whole pixels and repeats the edges; a state run
has no encoder at all; a pixel run trains, writes a policy file that acts on frames alone, and resumes
bit for bit after a kill."""

import random
import shutil

import numpy as np
import pytest

import tinyrl
from tinyrl.agents import AGENTS
from tinyrl.buffers import Batch
from tinyrl.encoder import NoEncoder, PixelEncoder, random_shift
from tinyrl.envs import EnvSpec
from tinyrl.errors import TinyRLError
from tinyrl.evaluate import eval_policy_path
from tinyrl.gradcheck import check_module, numerical_grad, rel_error
from tinyrl.nn import clone
from tinyrl.train import RunConfig, build, new_run, train

F64 = np.float64
OBS = (10, 10, 2)                      # tiny stacked frames: H, W, k·C


class FixedBatch:
    """A stand-in buffer that always samples the same float64 batch (so float64 reaches the encoder)."""

    normalizer = None

    def __init__(self, n, act_dim, rng):
        self.rng = rng
        self.b = Batch(rng.uniform(0, 1, (n, *OBS)), rng.uniform(-1, 1, (n, act_dim)), rng.standard_normal((n, 1)),
                       rng.uniform(0, 1, (n, *OBS)), (rng.uniform(size=(n, 1)) < 0.2).astype(F64))

    def sample(self, n):
        return self.b


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_the_encoder_gets_exactly_the_critics_loss_gradient(monkeypatch, algo):
    """grad_h handed to ``encoder.learn`` = d/dh Σ_i mse(Q_i(h, a), y), y fixed (no gradient through s′)."""
    agent_cls, cfg_cls = AGENTS[algo]
    cfg = cfg_cls.from_dict(dict(hidden=(8,), batch_size=6, start_steps=0, policy_delay=1) if algo == "td3"
                            else dict(hidden=(8,), batch_size=6, start_steps=0))
    enc = PixelEncoder(OBS, channels=3, layers=2, features=5, shift=0, rng=np.random.default_rng(1), dtype=F64)
    agent = agent_cls(5, 2, cfg, seed=0, dtype=F64, buffer=FixedBatch(6, 2, np.random.default_rng(2)), encoder=enc)
    critics = [name for name in ("critic", "critic1", "critic2") if name in agent.nets]
    before = {name: clone(agent.nets[name]) for name in critics}
    seen = {}
    mse = __import__(f"tinyrl.agents.{algo}", fromlist=["mse_loss"]).mse_loss

    def spy_mse(q, y):
        seen.setdefault("y", y.copy())
        return mse(q, y)

    learn, encode = enc.learn, enc.encode

    def spy_learn(grad_h):
        seen["grad_h"] = grad_h.copy()
        learn(grad_h)

    def spy_encode(obs, next_obs):
        h, h_next = encode(obs, next_obs)
        seen["h"] = h.copy()
        return h, h_next

    monkeypatch.setattr(f"tinyrl.agents.{algo}.mse_loss", spy_mse)
    monkeypatch.setattr(enc, "learn", spy_learn)
    monkeypatch.setattr(enc, "encode", spy_encode)
    xi = enc.net.flat_params.copy()
    agent.update()
    assert not np.array_equal(xi, enc.net.flat_params), "the encoder did not move"

    h, y, a = seen["h"], seen["y"], agent.buffer.b.action

    def loss():
        return sum(float(np.mean((before[c].forward(h, a) - y) ** 2)) for c in critics)

    assert rel_error(seen["grad_h"], numerical_grad(loss, h)) < 1e-6


def test_the_pixel_encoder_passes_its_gradient_check():
    enc = PixelEncoder(OBS, channels=3, layers=2, features=4, rng=np.random.default_rng(3), dtype=F64)
    errors = check_module(enc.net, np.random.default_rng(4).uniform(0, 1, (3, *OBS)))
    assert max(errors.values()) < 1e-6, errors


def test_random_shift_moves_each_image_by_whole_pixels_and_repeats_the_edges():
    rng = np.random.default_rng(5)
    x = rng.uniform(size=(40, 7, 9, 2)).astype(np.float32)
    y = random_shift(x, 2, np.random.default_rng(6))
    assert y.shape == x.shape and y.dtype == x.dtype
    padded = np.pad(x, ((0, 0), (2, 2), (2, 2), (0, 0)), mode="edge")
    offsets = set()
    for n in range(len(x)):     # each image is one window of its edge-padded original, found by search
        found = [(dy, dx) for dy in range(5) for dx in range(5)
                 if np.array_equal(y[n], padded[n, dy:dy + 7, dx:dx + 9])]
        assert found, n
        offsets.add(found[0])
    assert len(offsets) > 10, "the offsets should vary from image to image"
    np.testing.assert_array_equal(random_shift(x, 0, rng), x)
    np.testing.assert_array_equal(random_shift(x, 2, np.random.default_rng(6)), y)   # the generator decides


def test_a_state_run_has_no_encoder_and_a_pixel_run_has_one(tmp_path):
    env, agent = build(RunConfig(algo="td3", env=EnvSpec("Pendulum-v1"), buffer_size=1000), {"hidden": (8,)})
    env.close()
    assert isinstance(agent.encoder, NoEncoder) and "encoder" not in agent.nets
    spec = EnvSpec("Pendulum-v1", pixels=True, frame_size=16, frame_stack=2)
    env, agent = build(RunConfig(algo="td3", env=spec, buffer_size=1000),
                       {"hidden": (8,), "encoder_channels": 4, "encoder_layers": 2, "encoder_features": 6})
    env.close()
    assert agent.obs_dim == 6 and agent.encoder.obs_shape == (16, 16, 2)
    assert "encoder" in agent.nets and "encoder" in agent.opts
    assert agent.encoder.shift_rng is agent.rng        # the shifts are in the agent's checkpointed generator


PIXEL_AGENT = {"hidden": [16, 16], "start_steps": 150, "batch_size": 16, "encoder_channels": 4, "encoder_layers": 2,
               "encoder_features": 8, "random_shift": 1}
PIXEL_ENV = {"pixels": True, "frame_size": 16, "frame_stack": 2, "crop": (0.1, 0.9, 0.05, 0.95),   # all recorded
             "action_repeat": 2}


def test_a_pixel_run_trains_and_its_policy_file_acts_on_frames(tmp_path):
    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides=PIXEL_AGENT, env_overrides=PIXEL_ENV,
                  run_overrides={"steps": 300, "eval_every": 300, "eval_episodes": 1, "log_every": 100,
                                 "buffer_size": 1000})
    summary = train(run, progress=False)
    assert summary["step"] == 300
    policy = tinyrl.load_policy(run)
    assert policy.encoder is not None and policy.meta["env_spec"]["pixels"]
    assert policy.meta["env_spec"]["action_repeat"] == 2
    assert {line.split(",")[2] for line in (run / "episodes.csv").read_text().splitlines()[1:]} == {"100"}   # 200 / 2
    _, agent = build(RunConfig(algo="td3", env=EnvSpec("Pendulum-v1", **PIXEL_ENV), buffer_size=1000), PIXEL_AGENT)
    frames = np.random.default_rng(0).integers(0, 256, (3, 16, 16, 2), dtype=np.uint8)
    assert policy(frames).shape == (3, 1) and policy(frames[0]).shape == (1,)
    np.testing.assert_allclose(policy(frames[0]), policy(frames)[0], rtol=1e-5, atol=1e-6)
    with pytest.raises(TinyRLError, match="stacked frames of shape"):
        policy(np.zeros(3, np.float32))
    evaluation, env_id = eval_policy_path(run / "policy.npz", None, episodes=1, seed=0)   # the file alone
    assert env_id == "Pendulum-v1" and len(evaluation.returns) == 1 and np.isfinite(evaluation.returns[0])


def test_a_killed_and_resumed_pixel_run_is_the_uninterrupted_run(tmp_path):
    """The frame buffer, the encoder and its Adam state, and the shifts' generator are all in the
    checkpoint: a pixel run killed at random moments and resumed writes the same files, bit for bit."""
    from test_resume_exact import _assert_same_run, _run_with_kills

    template = new_run("td3", "Pendulum-v1", tmp_path / "template", agent_overrides=PIXEL_AGENT,
                       env_overrides=PIXEL_ENV,
                       run_overrides={"steps": 600, "eval_every": 300, "eval_episodes": 1, "log_every": 50,
                                      "checkpoint_every": 97, "buffer_size": 2000})
    run = tmp_path / "run"
    shutil.copytree(template, run)
    assert _run_with_kills(run, 0, None, timeout=300) == []
    ref = run.rename(tmp_path / "reference")
    shutil.copytree(template, run)
    landed = _run_with_kills(run, 3, random.Random(3), timeout=300)
    assert len(landed) == 3, landed
    _assert_same_run(ref, run)


def test_pixels_true_takes_the_pixel_preset_over_the_state_one():
    from tinyrl.presets import PIXEL_PRESETS, preset
    from tinyrl.train.folder import plan_run

    state, _ = plan_run("td3", "Pendulum-v1")
    pixels, _ = plan_run("td3", "Pendulum-v1", env_overrides={"pixels": True})
    extra = PIXEL_PRESETS[("td3", "Pendulum-v1")]
    assert state["run"]["env"]["pixels"] is False and state["agent"]["batch_size"] == preset("td3", "Pendulum-v1")[
        "agent"]["batch_size"] != extra["agent"]["batch_size"]
    assert {k: pixels["agent"][k] for k in extra["agent"]} == extra["agent"]
    assert {k: pixels["run"][k] for k in extra["run"]} == extra["run"]
    assert pixels["run"]["env"]["pixels"] and pixels["run"]["env"]["frame_size"] == extra["env"]["frame_size"]
    assert pixels["agent"]["gamma"] == state["agent"]["gamma"]          # the state preset's other settings stay
    mine, _ = plan_run("td3", "Pendulum-v1", env_overrides={"pixels": True, "frame_size": 48},
                       agent_overrides={"batch_size": 64})
    assert mine["run"]["env"]["frame_size"] == 48 and mine["agent"]["batch_size"] == 64      # yours win


def test_shifting_without_a_generator_is_an_error_not_an_unseeded_draw():
    enc = PixelEncoder(OBS, channels=3, layers=2, features=4, shift=1, rng=np.random.default_rng(3), dtype=F64)
    x = np.random.default_rng(4).uniform(0, 1, (2, *OBS))
    with pytest.raises(ValueError, match="shift_rng"):
        enc.encode(x, x)
    enc.shift_rng = np.random.default_rng(5)
    first = enc.encode(x, x)[0]
    enc.shift_rng = np.random.default_rng(5)
    assert np.array_equal(enc.encode(x, x)[0], first)            # the same generator, the same shifts
