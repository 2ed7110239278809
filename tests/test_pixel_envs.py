"""Pixel observations through the environment spec: the fields validated and recorded, the wrappers'
frames (grayscale, area-resized, stacked oldest first, uint8), headless rendering of Pendulum and
BipedalWalker, a crop of the frame, seeded episodes that repeat exactly, the frame buffer rebuilding
exactly the stacks the environment gave the agent, and results/what_the_agent_sees.py's figure."""

import numpy as np
import pytest
from conftest import results_script

from tinyrl.envs import EnvRunner, EnvSpec, make_env
from tinyrl.envs.pixels import area_weights, crop_box, resize_area, to_frame
from tinyrl.errors import TinyRLError
from tinyrl.frame_buffer import FrameReplayBuffer


def test_pixel_fields_round_trip_default_and_are_checked():
    spec = EnvSpec("Pendulum-v1", pixels=True, frame_size=32, grayscale=False, frame_stack=4)
    assert EnvSpec.from_dict(spec.to_dict()) == spec
    assert {"pixels": True, "frame_size": 32, "grayscale": False, "frame_stack": 4}.items() <= spec.to_dict().items()
    old = EnvSpec.from_dict({"id": "Pendulum-v1", "kwargs": {}, "reward_min": None})     # a config.json from before
    assert (old.pixels, old.frame_size, old.grayscale, old.frame_stack) == (False, 84, True, 3)
    assert spec.without_training_wrappers().pixels          # evaluation reads pixels too
    for bad in ({"pixels": "yes"}, {"frame_size": 0}, {"frame_stack": 2.5}, {"grayscale": 1}, {"action_repeat": 0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            EnvSpec.from_dict({"id": "Pendulum-v1", **bad})
        with pytest.raises(ValueError, match=f"invalid setting {next(iter(bad))} ="):     # built directly too
            EnvSpec("Pendulum-v1", **bad)
    direct = EnvSpec("Pendulum-v1", reward_min=-10, pixels=True, crop=[0, 1, 0, 0.5])      # canonical types
    assert direct == EnvSpec.from_dict(direct.to_dict()) and direct.crop == (0.0, 1.0, 0.0, 0.5)
    assert type(direct.reward_min) is float


def test_a_crop_is_checked_recorded_and_keeps_its_part_of_the_frame():
    spec = EnvSpec.from_dict({"id": "BipedalWalker-v3", "pixels": True, "crop": [0.4, 0.85, 0, 0.4]})
    assert spec.crop == (0.4, 0.85, 0.0, 0.4) and EnvSpec.from_dict(spec.to_dict()) == spec
    assert EnvSpec.from_dict({"id": "Pendulum-v1"}).crop is None             # a config.json from before it
    for bad, words in (([0.5, 0.4, 0, 1], "got top 0.5 and bottom 0.4"), ([0, 1, 0], "four fractions"),
                       ("top", "four fractions"), ([0, 1, 0, True], "finite numbers"),
                       ([0, 1, 0.7, 0.2], "got left 0.7"), ([0, 1.5, 0, 1], "got top 0 and bottom 1.5"),
                       ([0, 1, 0, float("nan")], "finite numbers")):
        with pytest.raises(ValueError, match=f"crop = .*{words}"):
            EnvSpec.from_dict({"id": "Pendulum-v1", "crop": bad})
    assert crop_box(400, 600, (0.4, 0.85, 0.0, 0.4)) == (slice(160, 340), slice(0, 240))
    assert crop_box(10, 10, (0.5, 0.51, 0.0, 0.01)) == (slice(5, 6), slice(0, 1))      # never empty,
    assert crop_box(10, 10, (0.96, 1.0, 0.96, 1.0)) == (slice(9, 10), slice(9, 10))    # even at the edge
    rgb = np.random.default_rng(1).integers(0, 256, (400, 600, 3), dtype=np.uint8)
    np.testing.assert_array_equal(to_frame(rgb, 32, True, (0.4, 0.85, 0.0, 0.4)),
                                  to_frame(rgb[160:340, :240], 32, True))
    env, plain = make_env(spec.replace(frame_size=24)), make_env("BipedalWalker-v3", render_mode="rgb_array")
    obs, _ = env.reset(seed=2)
    plain.reset(seed=2)
    assert obs.shape == (24, 24, 3)
    np.testing.assert_array_equal(obs[..., 2:], to_frame(plain.render()[160:340, :240], 24, grayscale=True))


def test_area_resize_averages_what_each_output_pixel_covers():
    w = area_weights(10, 4)                                   # 2.5 input pixels per output pixel
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=1e-6)
    np.testing.assert_allclose(w[0], [0.4, 0.4, 0.2, 0, 0, 0, 0, 0, 0, 0], atol=1e-7)
    image = np.random.default_rng(0).uniform(0, 255, (6, 9)).astype(np.float32)
    blocks = image.reshape(3, 2, 3, 3).mean(axis=(1, 3))     # an integer factor: block means
    np.testing.assert_allclose(resize_area(image, 3), blocks, rtol=1e-5)
    flat = np.full((400, 600, 3), 77, np.uint8)               # a constant stays that constant
    assert np.all(to_frame(flat, 84, grayscale=False) == 77) and to_frame(flat, 84, grayscale=True).shape == (84, 84, 1)


@pytest.mark.parametrize("env_id", ["Pendulum-v1", "BipedalWalker-v3"])
def test_pixel_envs_render_headless_and_stack_frames_oldest_first(env_id):
    """Beside a plain env in lockstep, rendered once per reset and step like the wrapper does (each
    BipedalWalker render moves its lidar drawing on, so a second render would not be the same frame)."""
    env = make_env(EnvSpec(env_id, pixels=True, frame_size=40))
    plain = make_env(env_id, render_mode="rgb_array")
    assert env.observation_space.shape == (40, 40, 3) and env.observation_space.dtype == np.uint8
    obs, _ = env.reset(seed=0)
    plain.reset(seed=0)
    assert obs.dtype == np.uint8 and obs.shape == (40, 40, 3)
    assert np.array_equal(obs[..., 0], obs[..., 2]) and np.array_equal(obs[..., 1], obs[..., 2])   # reset: 3 × s_0
    np.testing.assert_array_equal(obs[..., 2:], to_frame(plain.render(), 40, grayscale=True))
    action = np.full(env.action_space.shape, 0.5, np.float32)
    for _ in range(3):
        next_obs, *_ = env.step(action)
        plain.step(action)
        assert np.array_equal(next_obs[..., :2], obs[..., 1:])              # the window moved by one frame
        np.testing.assert_array_equal(next_obs[..., 2:], to_frame(plain.render(), 40, grayscale=True))
        obs = next_obs
    assert obs.std() > 0                                                    # something was drawn
    rgb = make_env(EnvSpec(env_id, pixels=True, frame_size=40, grayscale=False, frame_stack=2))
    assert rgb.reset(seed=0)[0].shape == (40, 40, 6)


def test_seeded_pixel_episodes_repeat_exactly():
    """Two environments from one spec, one seed and the same actions see the same frames (what the
    runner's exact resume relies on)."""
    def frames(seed):
        env = make_env(EnvSpec("BipedalWalker-v3", pixels=True, frame_size=24))
        out = [env.reset(seed=seed)[0]]
        out += [env.step(np.full(4, 0.4, np.float32))[0] for _ in range(15)]
        return np.stack(out)
    assert np.array_equal(frames(3), frames(3))


def test_image_observations_need_the_pixels_spec():
    with pytest.raises(TinyRLError, match="render_mode='rgb_array'"):
        make_env(EnvSpec("Pendulum-v1", pixels=True), render_mode="human")
    from tinyrl.envs import check_spaces

    image_env = make_env(EnvSpec("Pendulum-v1", pixels=True, frame_size=16))
    with pytest.raises(TinyRLError, match="pixels=True"):
        check_spaces(image_env, "Pendulum-v1")
    check_spaces(image_env, "Pendulum-v1", pixels=True)


def test_the_frame_buffer_rebuilds_exactly_the_stacks_the_agent_acted_on():
    """Through the runner (uint8 kept), over several time-limited episodes: each stored transition's
    stacks are the observations the environment returned, termination never set by the time limit."""
    spec = EnvSpec("Pendulum-v1", kwargs={"max_episode_steps": 4}, pixels=True, frame_size=16)
    runner = EnvRunner(make_env(spec), seed=0)
    buf = FrameReplayBuffer((16, 16, 1), 3, 1, capacity=100, rng=np.random.default_rng(0))
    rng, seen = np.random.default_rng(1), []
    for _ in range(11):
        obs = runner.obs
        assert obs.dtype == np.uint8
        action = rng.uniform(-1, 1, 1)
        step = runner.step(action)
        buf.add(obs, action, step.reward, step.next_obs, step.terminated, step.truncated)
        seen.append((obs, step.next_obs, step.terminated))
    b = buf.batch(buf.transitions())
    assert len(b.obs) == len(seen) == 11
    for j, (obs, next_obs, terminated) in enumerate(seen):
        np.testing.assert_array_equal(b.obs[j], buf.inputs(obs))
        np.testing.assert_array_equal(b.next_obs[j], buf.inputs(next_obs))
        assert b.terminated[j, 0] == terminated == 0.0


def test_exact_resume_of_a_pixel_episode():
    spec = EnvSpec("Pendulum-v1", pixels=True, frame_size=16)
    runner = EnvRunner(make_env(spec), seed=4)
    for _ in range(5):
        runner.step(np.array([0.3]))
    state = runner.state_dict()
    other = EnvRunner(make_env(spec), seed=0)
    assert other.load_state_dict(state)
    assert np.array_equal(other.obs, runner.obs) and other.obs.dtype == np.uint8


@pytest.mark.parametrize("run", ["td3-Pendulum-v1-pixels", "td3-BipedalWalker-v3-pixels"])
def test_what_the_agent_sees_shows_the_frames_the_policy_reads(run, tmp_path):
    """results/what_the_agent_sees.py on a committed pixel policy: the newest frame of the stack it shows
    is the render beside it, cropped and resized by the policy's own spec; a state policy is refused."""
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "results" / run
    if not (folder / "policy.npz").exists():
        pytest.skip(f"no committed policy in results/{run}")
    script = results_script("what_the_agent_sees")
    spec, render, obs = script.agent_view(folder, step=10, seed=100)
    assert obs.shape == (spec.frame_size, spec.frame_size, spec.frame_stack) and obs.dtype == np.uint8
    newest = to_frame(render, spec.frame_size, spec.grayscale, spec.crop)[..., 0].astype(int)
    if spec.id == "Pendulum-v1":                     # its render has no state of its own: the same frame
        np.testing.assert_array_equal(newest, obs[..., -1])
    else:                                            # BipedalWalker draws its lidar on some renders only
        assert np.abs(newest - obs[..., -1]).mean() < 1.0
    out = tmp_path / "sees.png"
    assert script.main([str(folder), "--step", "10", "--out", str(out)]) == 0 and out.stat().st_size > 10_000
    with pytest.raises(ValueError, match="not a pixel policy"):              # a state policy with its spec
        script.agent_view(folder.parent / "sac-FetchPush-v4", step=1, seed=0)
    with pytest.raises(ValueError, match="records no environment spec"):     # from before specs
        script.agent_view(folder.parent / "td3-Pendulum-v1", step=1, seed=0)


def test_frame_motion_measures_the_change_a_walk_makes_in_the_frames(capsys):
    """results/frame_motion.py on the committed state walker: the frames are the crop's, a larger gap
    shows more change in the ground's rows, rows that show nothing show 0; a pixel policy is refused."""
    from pathlib import Path

    results = Path(__file__).resolve().parents[1] / "results"
    if not (results / "td3-BipedalWalker-v3" / "policy.npz").exists():
        pytest.skip("no committed state walker")
    script = results_script("frame_motion")
    frames, speeds = script.walk_frames(results / "td3-BipedalWalker-v3", 60, 100, 16, (0.4, 0.85, 0.0, 0.4))
    assert frames.shape == (60, 16, 16) and speeds.shape == (60,) and 0 <= frames.min() <= frames.max() <= 255
    one, two = script.motion_by_row(frames[20:], 2, 3), script.motion_by_row(frames[20:], 4, 3)
    assert one.shape == (16,) and two.max() > one.max() > 0.5 and one[:4].max() == 0.0   # the sky: still
    assert script.main([str(results / "td3-BipedalWalker-v3"), "--steps", "40", "--skip", "10", "--size", "16"]) == 0
    assert "gap 4: largest row" in capsys.readouterr().out
    with pytest.raises(ValueError, match="pixel policy"):
        script.walk_frames(results / "td3-BipedalWalker-v3-pixels", 5, 0, 16, None)
    with pytest.raises(SystemExit):
        script.main([str(results / "td3-BipedalWalker-v3"), "--crop", "[0.5, 0.4, 0, 1]"])
