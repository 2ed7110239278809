"""The environment spec: validated like every setting, training wrappers for training only, and the
returns the runner logs always the environment's own."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from tinyrl.envs import UNSHAPED_REWARD, EnvRunner, EnvSpec, make_env
from tinyrl.errors import TinyRLError


def test_spec_round_trips_through_its_dict_and_fills_defaults():
    spec = EnvSpec("Pendulum-v1", kwargs={"max_episode_steps": 50}, reward_min=-3)
    assert EnvSpec.from_dict(spec.to_dict()) == spec
    assert spec.reward_min == -3.0 and isinstance(EnvSpec.from_dict(spec.to_dict()).reward_min, float)
    assert EnvSpec.from_dict({"id": "Pendulum-v1"}) == EnvSpec("Pendulum-v1")


@pytest.mark.parametrize("values, words", [
    ({"id": ""}, "id"),
    ({"reward_min": -10}, "no 'id'"),
    ({"id": "Pendulum-v1", "reward_min": "low"}, "reward_min"),
    ({"id": "Pendulum-v1", "reward_min": float("nan")}, "reward_min"),
    ({"id": "Pendulum-v1", "kwargs": [1, 2]}, "kwargs"),
    ({"id": "Pendulum-v1", "kwargs": {"": 1}}, "kwargs"),
    ({"id": "Pendulum-v1", "frames": 3}, r"unknown environment settings \['frames'\]"),
    ({"id": "Pendulum-v1", "crop": [0, 1, 0, 1]}, "pixel observations only: add pixels=true"),
])
def test_a_bad_spec_is_one_line_naming_what_is_wrong(values, words):
    with pytest.raises(ValueError, match=words) as e:
        EnvSpec.from_dict(values)
    assert "\n" not in str(e.value)


def test_a_bare_id_is_a_spec_and_a_non_id_is_refused():
    assert EnvSpec.of("Pendulum-v1") == EnvSpec("Pendulum-v1")
    with pytest.raises(TinyRLError, match="gymnasium id"):
        EnvSpec.of(3)


def test_make_env_passes_the_spec_kwargs_to_gymnasium():
    env = make_env(EnvSpec("Pendulum-v1", kwargs={"max_episode_steps": 7}))
    env.reset(seed=0)
    steps = 0
    while True:
        steps += 1
        *_, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
        if terminated or truncated:
            break
    assert steps == 7


def test_reward_floor_is_for_training_only_and_logged_returns_stay_unshaped():
    """Pendulum's reward is about −16 at worst: floored at −1, training sees max(r, −1), evaluation the
    true reward; the runner's logged return is the true one either way."""
    spec = EnvSpec("Pendulum-v1", kwargs={"max_episode_steps": 20}, reward_min=-1.0)
    assert "RewardFloor" not in str(make_env(spec))

    def run(env):
        runner = EnvRunner(env, seed=5)
        rewards, infos = [], []
        for _ in range(20):
            step = runner.step(np.ones(1))
            rewards.append(step.reward)
            infos.append(step.info)
        return runner, np.array(rewards), infos

    shaped_runner, shaped, infos = run(make_env(spec, training=True))
    true_runner, true, _ = run(make_env(spec.without_training_wrappers(), training=True))
    assert true.min() < -1.0                                   # the floor had something to do
    np.testing.assert_array_equal(shaped, np.maximum(true, -1.0))
    np.testing.assert_array_equal([i[UNSHAPED_REWARD] for i in infos], true)
    (shaped_return, length, _), = shaped_runner.finished
    assert length == 20 and shaped_return == true_runner.finished[0][0] == pytest.approx(true.sum())


def test_exact_resume_replays_with_the_unshaped_return():
    """The runner's saved return is the unshaped one, and a replay through the floor reproduces it."""
    spec = EnvSpec("Pendulum-v1", reward_min=-1.0)
    runner = EnvRunner(make_env(spec, training=True), seed=2)
    for _ in range(13):
        runner.step(np.full(1, 0.3))
    state = runner.state_dict()
    again = EnvRunner(make_env(spec, training=True), seed=2)
    assert again.load_state_dict(state)
    assert again.episode_return == runner.episode_return < -13.0    # below what 13 floored steps allow


def test_a_policy_file_records_its_environment_and_eval_record_and_sweep_eval_use_it(tmp_path):
    """A run made with make arguments (50-step Pendulum episodes) and a training-only floor: its policy files
    record the spec without the floor, and evaluating or recording the file alone makes that environment."""
    from tinyrl.evaluate import eval_policy_path, policy_env
    from tinyrl.policy import load_policy
    from tinyrl.record import record
    from tinyrl.train import new_run, train

    run = new_run("td3", "Pendulum-v1", tmp_path / "run",
                  agent_overrides={"hidden": [16, 16], "batch_size": 32, "start_steps": 100},
                  run_overrides={"steps": 300, "eval_every": 150, "eval_episodes": 1},
                  env_overrides={"kwargs": {"max_episode_steps": 50}, "reward_min": -1.0})
    train(run, progress=False)
    for name in ("policy.npz", "best_policy.npz"):
        policy = load_policy(run / name)
        assert policy.meta["env_spec"]["kwargs"] == {"max_episode_steps": 50}
        assert policy.meta["env_spec"]["reward_min"] is None                  # never the training wrappers
    assert policy_env(policy) == EnvSpec("Pendulum-v1", kwargs={"max_episode_steps": 50})
    assert policy_env(policy, "Pendulum-v1") == EnvSpec("Pendulum-v1")        # --env asks for gymnasium's own
    result, env_id = eval_policy_path(run, None, 2, 0)
    assert env_id == "Pendulum-v1" and result.returns.min() > -16.3 * 50 - 1  # 50 steps, not 200
    logged = [float(line.split(",")[1]) for line in (run / "episodes.csv").read_text().splitlines()[1:]]
    assert {int(line.split(",")[2]) for line in (run / "episodes.csv").read_text().splitlines()[1:]} == {50}
    assert min(logged) < -50.0                                                # unshaped: below 50 × (−1)
    from PIL import Image

    with Image.open(record(run, tmp_path / "episode.gif")) as gif:
        assert gif.n_frames == 51                                             # the first frame and 50 steps


class FallsAtStep3(gym.Env):
    """Two numbers observed, the step count as reward, and a termination at step 3."""

    observation_space = spaces.Box(-1, 1, (2,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.full(2, self.t / 10, np.float32), float(self.t), self.t == 3, False, {}


def test_action_repeat_sums_the_rewards_and_stops_where_the_episode_ends():
    """Pendulum with a 7-step limit and each action applied twice: 4 agent steps (2 + 2 + 2 + 1), the
    rewards those of the 7 env steps summed in pairs; a termination inside a repeat ends it there."""
    from tinyrl.envs.wrappers import ActionRepeat

    actions = np.linspace(-2, 2, 7, dtype=np.float32)[:, None]
    plain = make_env(EnvSpec("Pendulum-v1", kwargs={"max_episode_steps": 7}))
    plain.reset(seed=3)
    rewards = [plain.step(actions[(i // 2) * 2])[1] for i in range(7)]          # the same action twice
    repeated = make_env(EnvSpec("Pendulum-v1", kwargs={"max_episode_steps": 7}, action_repeat=2))
    repeated.reset(seed=3)
    got, ends = [], []
    for i in range(4):
        _, reward, terminated, truncated, _ = repeated.step(actions[2 * i])
        got.append(reward)
        ends.append(terminated or truncated)
    np.testing.assert_allclose(got, [sum(rewards[j:j + 2]) for j in range(0, 7, 2)], rtol=1e-6)
    assert ends == [False, False, False, True]

    falls = ActionRepeat(FallsAtStep3(), 2)
    falls.reset(seed=0)
    assert falls.step(np.zeros(1))[1:3] == (1.0 + 2.0, False)
    obs, reward, terminated, *_ = falls.step(np.zeros(1))
    assert (reward, terminated) == (3.0, True) and obs[0] == np.float32(0.3)    # step 4 never taken
    with pytest.raises(ValueError, match="action_repeat"):
        EnvSpec.from_dict({"id": "Pendulum-v1", "action_repeat": 0})


def test_with_action_repeat_a_pixel_agent_sees_every_kth_frame():
    """Repeat 2: after two agent steps the stacked frames are those an unrepeated env shows after env steps
    0, 2 and 4 (oldest first): the motion between them twice as large."""
    spec = EnvSpec("Pendulum-v1", pixels=True, frame_size=16)
    plain, repeated = make_env(spec), make_env(spec.replace(action_repeat=2))
    a = np.array([1.5], np.float32)
    frames = [plain.reset(seed=1)[0][..., -1]] + [plain.step(a)[0][..., -1] for _ in range(4)]
    repeated.reset(seed=1)
    repeated.step(a)
    stack = repeated.step(a)[0]
    for i, env_step in enumerate((0, 2, 4)):
        np.testing.assert_array_equal(stack[..., i], frames[env_step])
    assert not np.array_equal(frames[0], frames[4])                       # something moved


def test_the_floor_is_of_a_repeated_steps_sum_and_a_frame_is_rendered_once_per_agent_step(monkeypatch):
    """With a repeat of 2 inside the training floor: the floor is of the pair's summed reward, the unshaped
    sum is logged, and a pixel env renders once per agent step, not once per env step."""
    spec = EnvSpec("Pendulum-v1", kwargs={"max_episode_steps": 10}, action_repeat=2)
    floored = make_env(spec.replace(reward_min=-3.0), training=True)
    true = make_env(spec)
    floored.reset(seed=4)
    true.reset(seed=4)
    for _ in range(5):
        _, r, *_, info = floored.step(np.ones(1, np.float32))
        r_true = true.step(np.ones(1, np.float32))[1]
        assert info[UNSHAPED_REWARD] == pytest.approx(r_true) and r == max(r_true, -3.0)
    assert r_true < -3.0 < -1.6                                   # each env step's reward is above −3, their sum not
    pixels = make_env(EnvSpec("Pendulum-v1", pixels=True, frame_size=8, action_repeat=3))
    renders, pendulum = [], type(pixels.unwrapped)
    original = pendulum.render
    monkeypatch.setattr(pendulum, "render", lambda self: renders.append(1) or original(self))
    pixels.reset(seed=0)
    before = len(renders)
    for _ in range(4):
        pixels.step(np.zeros(1, np.float32))
    assert len(renders) - before == 4


def test_an_action_repeat_is_kept_by_eval_with_env_and_refused_by_her(tmp_path):
    """A policy file's repeat is how it acts: ``--env`` keeps it. HER, which recomputes one env step's reward,
    refuses a repeat in one line (as analyze does, which steps the simulator once per action)."""
    from types import SimpleNamespace

    from tinyrl.evaluate import policy_env
    from tinyrl.train import new_run

    policy = SimpleNamespace(meta={"env": "Pendulum-v1",
                                   "env_spec": EnvSpec("Pendulum-v1", action_repeat=2).to_dict()})
    assert policy_env(policy).action_repeat == policy_env(policy, "Pendulum-v1").action_repeat == 2
    assert policy_env(SimpleNamespace(meta={"env": "Pendulum-v1"}), "Pendulum-v1") == EnvSpec("Pendulum-v1")
    with pytest.raises(TinyRLError, match="action_repeat = 2: HER recomputes") as e:
        new_run("td3", "FetchReach-v4", tmp_path / "her", env_overrides={"action_repeat": 2})
    assert "\n" not in str(e.value) and not (tmp_path / "her").exists()
