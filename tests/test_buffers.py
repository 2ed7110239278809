"""The replay buffer: ring wrap-around, uniform sampling, float32 memory, goal-env dicts, the
normalizer, clear errors."""

import io

import numpy as np
import pytest

from tinyrl.buffers import ReplayBuffer, flatten_obs
from tinyrl.normalizer import Normalizer


def fill(buf, n, start=0):
    for i in range(start, start + n):
        buf.add(np.full(buf.obs_dim, i), np.full(buf.act_dim, -i), float(i), np.full(buf.obs_dim, i + 1),
                terminated=i % 7 == 0, truncated=i % 5 == 0)


def test_wrap_around_overwrites_the_oldest():
    buf = ReplayBuffer(2, 1, capacity=5, rng=np.random.default_rng(0))
    fill(buf, 8)
    assert len(buf) == 5 and buf.ptr == 3
    assert sorted(buf.reward[:, 0].tolist()) == [3, 4, 5, 6, 7]            # 0, 1, 2 were overwritten
    assert buf.obs[0, 0] == 5 and buf.next_obs[0, 0] == 6 and buf.terminated[0, 0] == 0
    assert buf.terminated[buf.reward[:, 0] == 7, 0][0] == 1                # 7 % 7 == 0


def test_sample_shapes_dtypes_and_consistency():
    buf = ReplayBuffer(3, 2, capacity=100, rng=np.random.default_rng(0))
    fill(buf, 50)
    b = buf.sample(32)
    assert b.obs.shape == (32, 3) and b.action.shape == (32, 2) and b.reward.shape == (32, 1)
    assert b.next_obs.shape == (32, 3) and b.terminated.shape == (32, 1)
    assert all(x.dtype == np.float32 for x in b)
    np.testing.assert_array_equal(b.next_obs[:, 0], b.obs[:, 0] + 1)        # rows stay together
    np.testing.assert_array_equal(b.terminated[:, 0], (b.reward[:, 0] % 7 == 0))   # truncation not stored


def test_sampling_is_uniform():
    """Pearson χ² over 50 stored transitions and 100,000 draws: 49 degrees of freedom, the 99.9 %
    quantile is 85.4; a sampler that favoured recent or old entries would land far above it."""
    buf = ReplayBuffer(1, 1, capacity=50, rng=np.random.default_rng(0))
    fill(buf, 80)                                                          # wrapped: all 50 slots used
    counts = np.zeros(50)
    for _ in range(2000):
        b = buf.sample(50)
        np.add.at(counts, b.reward[:, 0].astype(int) - 30, 1)
    expected = counts.sum() / 50
    chi2 = ((counts - expected) ** 2 / expected).sum()
    assert counts.sum() == 100_000 and chi2 < 85.4


def test_one_million_walker_transitions_fit_in_250_mb():
    buf = ReplayBuffer(24, 4, capacity=1_000_000)
    assert buf.nbytes == 1_000_000 * (2 * 24 + 4 + 2) * 4 == 216_000_000
    assert buf.obs.dtype == np.float32


def test_errors():
    buf = ReplayBuffer(3, 2, capacity=10)
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    fill(buf, 4)
    with pytest.raises(ValueError, match="holds only 4"):
        buf.sample(5)
    with pytest.raises(ValueError, match=r"obs has shape \(4,\), expected \(3,\)"):
        buf.add(np.zeros(4), np.zeros(2), 0.0, np.zeros(3), False)
    with pytest.raises(ValueError, match="action has shape"):
        buf.add(np.zeros(3), np.zeros((1, 2)), 0.0, np.zeros(3), False)
    with pytest.raises(ValueError, match="NaN or inf"):
        buf.add(np.array([0, np.nan, 0]), np.zeros(2), 0.0, np.zeros(3), False)
    with pytest.raises(ValueError, match="non-finite reward"):
        buf.add(np.zeros(3), np.zeros(2), np.inf, np.zeros(3), False)
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(3, 2, capacity=0)
    assert len(buf) == 4                                                   # nothing bad was stored


def test_state_roundtrip():
    a = ReplayBuffer(2, 1, capacity=6, rng=np.random.default_rng(0))
    fill(a, 9)
    b = ReplayBuffer(2, 1, capacity=6)
    b.load_state_dict({k: np.array(v) for k, v in a.state_dict().items()})
    assert (b.ptr, b.size) == (a.ptr, a.size)
    for f in ReplayBuffer.FIELDS:
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


def goal_obs(observation, achieved, desired):
    return {"observation": np.array(observation, float), "achieved_goal": np.array(achieved, float),
            "desired_goal": np.array(desired, float)}


def test_flatten_obs():
    one = goal_obs([1, 2, 3], [7, 7], [8, 9])
    np.testing.assert_array_equal(flatten_obs(one), [1, 2, 3, 8, 9])       # observation ‖ desired goal
    batch = {"observation": np.arange(6).reshape(2, 3), "achieved_goal": np.zeros((2, 2)),
             "desired_goal": np.array([[10, 11], [12, 13]])}
    np.testing.assert_array_equal(flatten_obs(batch), [[0, 1, 2, 10, 11], [3, 4, 5, 12, 13]])
    plain = np.array([[1.0, 2.0]])
    np.testing.assert_array_equal(flatten_obs(plain), plain)
    assert flatten_obs([1.0, 2.0]).shape == (2,)
    missing_goal = r"needs 'observation' and 'desired_goal'.*\['achieved_goal', 'observation'\]"
    with pytest.raises(ValueError, match=missing_goal):
        flatten_obs({"observation": np.zeros(3), "achieved_goal": np.zeros(2)})


def test_goal_env_dicts_are_stored_flattened():
    buf = ReplayBuffer(5, 1, capacity=4)
    buf.add(goal_obs([1, 2, 3], [7, 7], [8, 9]), np.zeros(1), -1.0, goal_obs([4, 5, 6], [6, 6], [8, 9]),
            terminated=False, truncated=True)
    np.testing.assert_array_equal(buf.obs[0], [1, 2, 3, 8, 9])
    np.testing.assert_array_equal(buf.next_obs[0], [4, 5, 6, 8, 9])
    assert buf.terminated[0, 0] == 0                                       # a time limit is not a terminal
    wrong_size = r"obs has shape \(4,\), expected \(5,\).*concat\(observation, desired_goal\)"
    with pytest.raises(ValueError, match=wrong_size):
        buf.add(goal_obs([1, 2], [7, 7], [8, 9]), np.zeros(1), -1.0, goal_obs([4, 5, 6], [6, 6], [8, 9]), False)


def test_normalizer_sees_added_obs_and_normalises_samples_and_inputs():
    norm = Normalizer(3)
    buf = ReplayBuffer(3, 1, capacity=100, rng=np.random.default_rng(0), normalizer=norm)
    assert buf.normalizer is norm
    fill(buf, 40)                                                          # obs i, next_obs i + 1
    assert norm.count == 40                                                # one update per add, obs only
    np.testing.assert_allclose(norm.mean, np.full(3, 19.5))                # mean of 0 … 39, not of 1 … 40
    rng_state = buf.rng.bit_generator.state
    normalised = buf.sample(32)
    buf.rng.bit_generator.state, buf.normalizer = rng_state, None          # the same draw, unnormalised
    raw = buf.sample(32)
    buf.normalizer = norm
    np.testing.assert_array_equal(raw.next_obs, raw.obs + 1)
    assert normalised.obs.dtype == normalised.next_obs.dtype == np.float32
    np.testing.assert_array_equal(normalised.obs, norm(raw.obs))
    np.testing.assert_array_equal(normalised.next_obs, norm(raw.next_obs))
    assert not np.allclose(normalised.obs, raw.obs)                        # the normalizer did something
    np.testing.assert_array_equal(normalised.reward, raw.reward)
    np.testing.assert_array_equal(buf.obs[:40, 0], np.arange(40))          # storage stays raw

    one = buf.inputs(np.array([3.0, 4.0, 5.0]))
    assert one.shape == (3,) and one.dtype == np.float32
    np.testing.assert_array_equal(one, norm(np.array([3.0, 4.0, 5.0])))
    np.testing.assert_array_equal(buf.inputs(raw.obs), normalised.obs)     # acting sees what learning sees


def test_inputs_without_normalizer_and_with_dicts():
    buf = ReplayBuffer(5, 1, capacity=4)
    x = buf.inputs(goal_obs([1, 2, 3], [0, 0], [8, 9]))
    assert x.dtype == np.float32
    np.testing.assert_array_equal(x, [1, 2, 3, 8, 9])
    norm = Normalizer(5)
    norm.update(np.array([[0, 0, 0, 0, 0], [2, 4, 6, 8, 10]]))
    normed = ReplayBuffer(5, 1, capacity=4, normalizer=norm)
    batch = {"observation": np.ones((2, 3)), "achieved_goal": np.zeros((2, 2)), "desired_goal": np.ones((2, 2))}
    np.testing.assert_array_equal(normed.inputs(batch), norm(np.ones((2, 5))))
    with pytest.raises(ValueError, match=r"shape \(4,\) after flatten_obs, expected \(\.\.\., 5\)"):
        buf.inputs(np.zeros(4))
    with pytest.raises(ValueError, match="normalizer is for inputs of size 5.*size 3"):
        ReplayBuffer(3, 1, capacity=4, normalizer=Normalizer(5))


def test_state_roundtrip_with_normalizer_through_npz():
    a = ReplayBuffer(2, 1, capacity=6, rng=np.random.default_rng(0), normalizer=Normalizer(2))
    fill(a, 9)
    state = a.state_dict()
    assert {"normalizer/sum", "normalizer/sumsq", "normalizer/count"} <= set(state)
    file = io.BytesIO()
    np.savez(file, **state)                                                # the way a checkpoint stores it
    file.seek(0)
    with np.load(file) as saved:
        state = {k: saved[k] for k in saved.files}
    b = ReplayBuffer(2, 1, capacity=6, normalizer=Normalizer(2))
    b.load_state_dict(state)
    assert b.normalizer.count == 9
    np.testing.assert_array_equal(b.normalizer.sumsq, a.normalizer.sumsq)
    np.testing.assert_array_equal(b.inputs(np.array([1.0, 2.0])), a.inputs(np.array([1.0, 2.0])))
    with pytest.raises(ValueError, match="has a normalizer but this buffer has none"):
        ReplayBuffer(2, 1, capacity=6).load_state_dict(state)
    with pytest.raises(ValueError, match="has no normalizer but this buffer has one"):
        b.load_state_dict(ReplayBuffer(2, 1, capacity=6).state_dict())
    with pytest.raises(ValueError, match="does not fit this buffer"):
        ReplayBuffer(3, 1, capacity=6, normalizer=Normalizer(3)).load_state_dict(state)
