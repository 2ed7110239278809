"""The episode filter: an episode is held back until it ends, then stored whole when its return is below
the threshold and with probability filter_keep otherwise; its state survives a checkpoint mid-episode;
it wraps only a plain replay buffer, and a run is told so in one line."""

import numpy as np
import pytest

from tinyrl.buffers import ReplayBuffer
from tinyrl.episode_filter import EpisodeFilter
from tinyrl.errors import TinyRLError
from tinyrl.her import HERBuffer
from tinyrl.train import new_run, train

OBS, ACT = 3, 2


def make(below=0.0, keep=0.5, seed=0, capacity=10_000):
    inner = ReplayBuffer(OBS, ACT, capacity, rng=np.random.default_rng([seed, 1]))
    return EpisodeFilter(inner, below, keep, np.random.default_rng([seed, 2]))


def episode(buf, rewards, start=0.0, truncated=True):
    """Add one episode with these per-step rewards; the last step ends it (truncated, or terminated)."""
    for i, r in enumerate(rewards):
        last = i == len(rewards) - 1
        buf.add(np.full(OBS, start + i), np.full(ACT, -(start + i)), r, np.full(OBS, start + i + 1),
                terminated=last and not truncated, truncated=last and truncated)


def test_an_episode_waits_until_it_ends_and_a_bad_one_is_always_kept():
    buf = make(below=0.0, keep=0.0)
    episode(buf, [-1.0] * 4)                      # return −4 < 0: kept
    assert len(buf) == 4 and (buf.kept, buf.dropped) == (1, 0)
    for i in range(3):                            # held back: nothing sampleable yet
        buf.add(np.full(OBS, 10.0 + i), np.zeros(ACT), -1.0, np.full(OBS, 11.0 + i), False, False)
    assert len(buf) == 4
    buf.add(np.full(OBS, 13.0), np.zeros(ACT), -1.0, np.full(OBS, 14.0), True, False)    # terminated ends it
    assert len(buf) == 8 and buf.kept == 2
    inner = buf.inner
    np.testing.assert_array_equal(inner.obs[:8, 0], [0, 1, 2, 3, 10, 11, 12, 13])   # in order, whole
    np.testing.assert_array_equal(inner.terminated[:8, 0], [0, 0, 0, 0, 0, 0, 0, 1])


def test_a_good_episode_is_kept_with_probability_keep():
    """2,000 episodes with return +3 (≥ the threshold 0) and keep = 0.25: the number kept is Binomial(2000,
    0.25), mean 500, σ = 19.4; the check allows 5σ. With keep 0 none is kept, with keep 1 all are."""
    buf = make(below=0.0, keep=0.25)
    for _ in range(2000):
        episode(buf, [1.0, 1.0, 1.0])
    assert buf.kept + buf.dropped == 2000 and abs(buf.kept - 500) <= 5 * 19.4, buf.kept
    assert len(buf) == 3 * buf.kept
    for keep, expected in ((0.0, 0), (1.0, 50)):
        buf = make(below=0.0, keep=keep)
        for _ in range(50):
            episode(buf, [1.0, 2.0])
        assert buf.kept == expected and len(buf) == 2 * expected


def test_the_return_is_the_sum_of_the_rewards_it_was_given():
    """An episode at exactly the threshold counts as good (R_e < R̄ keeps it, R_e = R̄ does not)."""
    buf = make(below=1.5, keep=0.0)
    episode(buf, [0.5, 1.0])                       # 1.5: not below 1.5, dropped
    episode(buf, [0.5, 0.9])                       # 1.4: kept
    assert (buf.kept, buf.dropped, len(buf)) == (1, 1, 2)


def test_state_mid_episode_resumes_the_same_filter():
    """Save in the middle of an episode, load into a new filter: both go on to store the same
    transitions and make the same keep-or-drop draws."""
    rng = np.random.default_rng(5)
    a = make(below=0.0, keep=0.5)
    for e in range(30):
        episode(a, list(rng.normal(0.3, 1.0, size=7)), start=100.0 * e)
    for i in range(4):                              # an episode in progress
        a.add(np.full(OBS, 9000.0 + i), np.zeros(ACT), 2.0, np.full(OBS, 9001.0 + i), False, False)
    state = {k: np.copy(v) for k, v in a.state_dict().items()}
    b = make(below=0.0, keep=0.5, seed=99)          # other generators: the state must overwrite them
    b.load_state_dict(state)
    b.rng.bit_generator.state = a.rng.bit_generator.state   # the sampling generator: the agent saves it
    assert (b.kept, b.dropped, len(b)) == (a.kept, a.dropped, len(a))
    for buf in (a, b):
        buf.add(np.full(OBS, 9004.0), np.zeros(ACT), 2.0, np.full(OBS, 9005.0), False, True)
        for e in range(30):
            episode(buf, list(np.random.default_rng(e).normal(0.3, 1.0, size=5)), start=20_000.0 + 100 * e)
    assert (b.kept, b.dropped) == (a.kept, a.dropped) and a.kept > 0 and a.dropped > 0
    for f in ReplayBuffer.FIELDS:
        np.testing.assert_array_equal(getattr(a.inner, f)[:len(a)], getattr(b.inner, f)[:len(b)], err_msg=f)
    np.testing.assert_array_equal(a.sample(64).obs, b.sample(64).obs)


def test_a_state_without_the_filter_is_refused():
    plain = ReplayBuffer(OBS, ACT, 100)
    episode(plain, [1.0, 2.0])
    with pytest.raises(ValueError, match="without an episode filter"):
        make().load_state_dict(plain.state_dict())


def test_bad_input_is_refused_when_it_arrives():
    buf = make()
    with pytest.raises(ValueError, match="obs has shape"):
        buf.add(np.zeros(OBS + 1), np.zeros(ACT), 0.0, np.zeros(OBS), False, False)
    with pytest.raises(ValueError, match="non-finite reward"):
        buf.add(np.zeros(OBS), np.zeros(ACT), float("nan"), np.zeros(OBS), False, False)
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        make(keep=1.5)
    her = HERBuffer(OBS, 2, ACT, 100, 10, lambda a, d, info: -np.ones(len(a)), strategy="future", k=4)
    with pytest.raises(ValueError, match="plain ReplayBuffer"):
        EpisodeFilter(her, 0.0, 0.1, np.random.default_rng(0))


def test_a_run_with_the_filter_trains_and_counts_its_episodes(tmp_path):
    """Pendulum's training returns lie between about −1,900 and 0: with the threshold −1,000 and keep 0,
    the random warm-up's better episodes are left out, and the buffer holds only the worse ones."""
    run = new_run("sac", "Pendulum-v1", tmp_path / "run", agent_overrides={"hidden": [16, 16], "start_steps": 400,
                                                                             "batch_size": 32},
                  run_overrides={"steps": 1200, "eval_every": 1200, "eval_episodes": 1,
                                 "filter_return": -1000.0, "filter_keep": 0.0})
    assert train(run, progress=False)["step"] == 1200
    from tinyrl.checkpoint import load_npz
    arrays, _ = load_npz(run / "checkpoint.npz")
    kept, dropped = arrays["buffer/filter/counts"]
    assert kept + dropped == 6 and kept >= 1 and dropped >= 1, (kept, dropped)
    assert int(arrays["buffer/size"]) == 200 * kept


def test_a_run_refuses_the_filter_where_episodes_are_kept_otherwise(tmp_path):
    with pytest.raises(TinyRLError, match="plain replay buffer") as e:
        run = new_run("td3", "Pendulum-v1", tmp_path / "run", env_overrides={"pixels": True, "frame_size": 32},
                      run_overrides={"filter_return": 0.0})
        train(run, steps=10, progress=False)
    assert "\n" not in str(e.value)


def test_the_filter_is_a_run_setting(tmp_path):
    for key in ("filter_return", "filter_keep"):
        with pytest.raises(TinyRLError, match=f"{key} is a run setting, not an agent one: set it with --run-set"):
            new_run("sac", "Pendulum-v1", tmp_path / key, agent_overrides={key: 0.5})
        assert not (tmp_path / key).exists()


def test_a_filter_that_kept_too_little_for_a_batch_says_what_to_change(tmp_path):
    """Every Pendulum episode returns more than −5,000 (about −1,900 at worst), so the threshold −5,000
    with keep 0 drops them all: when updates start, one line says how many transitions were kept and
    which settings to change, and the run's last checkpoint stays."""
    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides={"hidden": [8], "start_steps": 400,
                                                                             "batch_size": 32},
                  run_overrides={"steps": 1000, "eval_every": 1000, "eval_episodes": 1, "checkpoint_every": 200,
                                 "filter_return": -5000.0, "filter_keep": 0.0})
    with pytest.raises(TinyRLError, match=r"stored 0 transitions \(0 episodes kept, 2 dropped\), fewer than a "
                                          r"batch of 32: start a new run with a higher --run-set filter_return "
                                          r"\(now -5000\).*a resume cannot change them") as e:
        train(run, progress=False)
    assert "\n" not in str(e.value)
    from tinyrl.checkpoint import load_npz
    assert load_npz(run / "checkpoint.npz")[1]["step"] == 200          # the last one before step 400


def test_an_episode_that_will_not_go_on_is_forgotten():
    """A resume that cannot replay the episode in progress starts a new one (tinyrl.train.loop): the steps
    held back from the old one must not join it, or its return and length would be wrong."""
    from tinyrl.train.loop import _drop_partial_episode

    buf = make(below=5.0, keep=0.0)
    for i in range(3):
        buf.add(np.full(OBS, float(i)), np.zeros(ACT), 2.0, np.full(OBS, i + 1.0), False, False)
    _drop_partial_episode(buf)
    episode(buf, [1.0, 1.0], start=50.0)          # return 2 < 5: kept (with the old steps it would be 8)
    assert (buf.kept, buf.dropped, len(buf)) == (1, 0, 2)
    np.testing.assert_array_equal(buf.inner.obs[:2, 0], [50.0, 51.0])


def test_the_normaliser_sees_only_kept_episodes_and_nbytes_counts_the_held_one():
    from tinyrl.normalizer import Normalizer

    inner = ReplayBuffer(OBS, ACT, 100, rng=np.random.default_rng(0), normalizer=Normalizer(OBS))
    buf = EpisodeFilter(inner, 0.0, 0.0, np.random.default_rng(1))
    empty = buf.nbytes
    episode(buf, [1.0] * 4)                        # good, keep 0: dropped
    episode(buf, [-1.0] * 3, start=10.0)           # kept
    buf.add(np.full(OBS, 99.0), np.zeros(ACT), -1.0, np.zeros(OBS), False, False)   # held back
    assert inner.normalizer.count == len(inner) == 3
    np.testing.assert_allclose(inner.normalizer.mean, 11.0)          # obs 10, 11, 12: not 0–3, not 99
    # the inner arrays are preallocated, so what grows is the one step held back: float32 obs, next_obs
    # and action, a float64 reward, a bool
    assert buf.nbytes - empty == 2 * OBS * 4 + ACT * 4 + 8 + 1


def test_the_draws_do_not_take_numbers_from_the_minibatches():
    """The keep-or-drop generator is the filter's own: sampling between episodes does not change which
    episodes are kept."""
    decisions = []
    for sample_between in (False, True):
        buf = make(below=0.0, keep=0.5)
        for e in range(40):
            episode(buf, [1.0, 1.0, 1.0], start=10.0 * e)
            if sample_between and len(buf) >= 8:
                buf.sample(8)
        decisions.append((buf.kept, buf.dropped, buf.inner.obs[:len(buf), 0].tolist()))
    assert decisions[0] == decisions[1]


def test_settings_that_cannot_work_are_one_line_errors(tmp_path):
    from gymnasium.envs.classic_control import PendulumEnv

    from tinyrl.train.config import RunConfig, make_buffer

    with pytest.raises(TinyRLError, match="filter_keep = 0.5 has no effect without filter_return") as e:
        new_run("sac", "Pendulum-v1", tmp_path / "a", run_overrides={"filter_keep": 0.5})
    assert "\n" not in str(e.value) and not (tmp_path / "a").exists()
    run = RunConfig(algo="sac", env="Pendulum-v1", filter_return=0.0)
    with pytest.raises(TinyRLError, match="has no time limit: give it one") as e:
        make_buffer(run, PendulumEnv(), 0)                # made directly: no TimeLimit, no spec
    assert "\n" not in str(e.value)
    assert make_buffer(run, __import__("gymnasium").make("Pendulum-v1"), 0).keep == 0.1   # the default
