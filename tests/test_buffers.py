"""The replay buffer: ring wrap-around, uniform sampling, float32 memory, clear errors."""

import numpy as np
import pytest

from tinyrl.buffers import ReplayBuffer


def fill(buf, n, start=0):
    for i in range(start, start + n):
        buf.add(np.full(buf.obs_dim, i), np.full(buf.act_dim, -i), float(i), np.full(buf.obs_dim, i + 1), i % 7 == 0)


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
    np.testing.assert_array_equal(b.terminated[:, 0], (b.reward[:, 0] % 7 == 0))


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
