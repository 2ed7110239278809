"""`tinyrl record`: a policy rendered to a GIF or a PNG strip, off-screen, for Box2D/classic control and MuJoCo."""

from pathlib import Path

import numpy as np
import pytest

from tinyrl import load_policy
from tinyrl.cli import main
from tinyrl.errors import TinyRLError
from tinyrl.record import STRIP_FRAMES, gif_frame_ms, record

PIL = pytest.importorskip("PIL")
from PIL import Image  # noqa: E402

RESULTS = Path(__file__).parent.parent / "results"
PENDULUM = RESULTS / "td3-Pendulum-v1"          # 500 × 500 frames, render_fps 30
WALKER = RESULTS / "td3-BipedalWalker-v3"       # 600 × 400 frames, render_fps 50


def frames_of(path):
    with Image.open(path) as im:
        return im.n_frames, im.size, im.info.get("duration")


def test_gif_has_one_frame_per_step_plus_the_first(tmp_path):
    out = record(PENDULUM, tmp_path / "p.gif", max_steps=10, scale=0.2)
    assert out == tmp_path / "p.gif"
    n, size, duration = frames_of(out)
    assert n == 11 and size == (100, 100)
    assert duration == 30                          # real time, 30 fps, in whole hundredths: 3/100 s


def test_episodes_every_and_fps(tmp_path):
    out = record(PENDULUM, tmp_path / "p.gif", episodes=2, max_steps=5, every=2, scale=0.1)
    n, _, duration = frames_of(out)
    assert n == 6                                  # 2 × (1 + 5) frames, every second one kept
    assert duration == 70                          # 30 fps / 2 = 15 fps: 1/15 s ≈ 7/100 s
    _, _, duration = frames_of(record(PENDULUM, tmp_path / "q.gif", max_steps=3, scale=0.1, fps=10))
    assert duration == 100
    repeating = load_policy(PENDULUM)                 # a policy that acts every 2nd env step: a frame per action
    repeating.meta["env_spec"] = {"id": "Pendulum-v1", "action_repeat": 2}
    n, _, duration = frames_of(record(repeating, tmp_path / "r.gif", max_steps=4, scale=0.1))
    assert (n, duration) == (5, 70)                    # still real time: 30 fps / 2


def test_png_strip_of_the_walker_and_a_loaded_policy(tmp_path):
    policy = load_policy(WALKER)
    out = record(policy, tmp_path / "w.png", max_steps=40, scale=0.25)
    with Image.open(out) as im:
        assert im.size == (STRIP_FRAMES * 150, 100)
        strip = np.asarray(im)
    tiles = np.split(strip, STRIP_FRAMES, axis=1)
    assert not np.array_equal(tiles[0], tiles[-1])     # the walker moved


def test_gif_frame_times_are_whole_hundredths():
    assert [gif_frame_ms(f) for f in (50, 30, 25, 15, 10, 200)] == [20, 30, 40, 70, 100, 20]


def test_the_same_seed_renders_the_same_frames(tmp_path):
    a = np.asarray(Image.open(record(PENDULUM, tmp_path / "a.png", max_steps=8, scale=0.2)))
    b = np.asarray(Image.open(record(PENDULUM, tmp_path / "b.png", max_steps=8, scale=0.2)))
    c = np.asarray(Image.open(record(PENDULUM, tmp_path / "c.png", max_steps=8, scale=0.2, seed=5)))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_mujoco_goal_env_renders_headless(tmp_path):
    from tinyrl.agents import TD3, TD3Config
    from tinyrl.envs import input_dim, make_env, obs_layout
    from tinyrl.policy import save_policy
    from tinyrl.train import RunConfig, make_buffer

    env = make_env("FetchReach-v4")
    cfg = TD3Config(hidden=(8, 8))
    layout = obs_layout(env)
    agent = TD3(input_dim(layout), 4, cfg, seed=0, buffer=make_buffer(RunConfig(buffer_size=1000), env, 0))
    save_policy(tmp_path / "reach.npz", agent, "FetchReach-v4", env.action_space.low, env.action_space.high, layout)
    env.close()
    try:
        out = record(tmp_path / "reach.npz", tmp_path / "reach.gif", max_steps=2, scale=0.25)
    except TinyRLError as e:
        if "cannot render" in str(e):
            pytest.skip(f"no off-screen OpenGL here: {e}")
        raise
    n, size, _ = frames_of(out)
    assert n == 3 and size == (120, 120)


def test_cli_writes_and_prints_the_path(tmp_path, capsys):
    out = tmp_path / "p.gif"
    assert main(["record", str(PENDULUM), "--out", str(out), "--max-steps", "3", "--scale", "0.1"]) == 0
    assert capsys.readouterr().out.strip() == str(out) and out.is_file()


@pytest.mark.parametrize("args, says", [
    (["record", str(PENDULUM), "--out", "x.mp4"], "writes .gif"),
    (["record", "no/such/run", "--out", "x.gif"], "no policy file"),
    (["record", str(PENDULUM), "--out", "x.gif", "--env", "BipedalWalker-v3"], "trained on Pendulum-v1"),
    (["record", str(PENDULUM), "--out", "x.gif", "--episodes", "0"], "--episodes 0: it must be an integer in [1, "),
    (["record", str(PENDULUM), "--out", "x.gif", "--fps", "-1"], "--fps -1.0: it must be a number in [0.01, 1000]"),
])
def test_cli_bad_input_is_one_line_and_exit_code_2(args, says, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("tinyrl: error:") and says in err and len(err.splitlines()) == 1
    assert not list(tmp_path.iterdir())           # nothing written
