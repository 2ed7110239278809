"""Exploration noise: OU mean reversion and stationary variance, clipping, schedules, seeding."""

import numpy as np
import pytest

from tinyrl.noise import GaussianNoise, LinearSchedule, OUNoise


def test_ou_stationary_variance():
    """Var[x] → σ² dt / (1 − (1 − θ dt)²) ≈ σ²/(2θ). Many independent processes side by side (one per
    'action dimension'), started at μ and run for 10 correlation times 1/(θ dt)."""
    theta, sigma, dt = 0.15, 0.2, 1e-1
    ou = OUNoise(20_000, sigma=sigma, theta=theta, dt=dt, rng=np.random.default_rng(0), dtype=np.float64)
    for _ in range(int(10 / (theta * dt))):
        x = ou.sample()
    exact = sigma ** 2 * dt / (1 - (1 - theta * dt) ** 2)
    assert exact == pytest.approx(sigma ** 2 / (2 * theta), rel=0.01)     # the continuous-time limit
    # the sample variance of 20,000 normals has relative standard error √(2/20000) = 1 %; allow 4 %
    assert np.var(x) == pytest.approx(exact, rel=0.04)
    assert abs(np.mean(x)) < 4 * np.sqrt(exact / 20_000)


def test_ou_mean_reversion():
    """Without noise (σ = 0) x decays to μ exactly as (1 − θ dt)^k; with noise it reverts on average."""
    ou = OUNoise(3, sigma=0.0, theta=0.15, mu=0.5, dt=1.0, rng=np.random.default_rng(0), dtype=np.float64)
    ou.x[:] = [2.0, -1.0, 0.5]
    for _ in range(10):
        x = ou.sample()
    np.testing.assert_allclose(x - 0.5, np.array([1.5, -1.5, 0.0]) * 0.85 ** 10, rtol=1e-12)
    noisy = OUNoise(50_000, sigma=0.2, theta=0.15, dt=1.0, rng=np.random.default_rng(1), dtype=np.float64)
    noisy.x[:] = 1.0
    for _ in range(5):
        y = noisy.sample()
    assert np.mean(y) == pytest.approx(0.85 ** 5, abs=0.01)
    noisy.reset()
    assert np.all(noisy.x == 0.0)


def test_ou_is_temporally_correlated_and_gaussian_is_not():
    ou = OUNoise(1, rng=np.random.default_rng(0), dtype=np.float64)
    xs = np.array([ou.sample()[0] for _ in range(20_000)])
    g = GaussianNoise(1, sigma=0.2, rng=np.random.default_rng(0))
    gs = np.array([g.sample()[0] for _ in range(20_000)])
    lag1 = lambda s: np.corrcoef(s[:-1], s[1:])[0, 1]
    assert lag1(xs) > 0.95 and abs(lag1(gs)) < 0.05


def test_gaussian_clipping_bounds_and_scale():
    g = GaussianNoise(3, sigma=0.2, clip=0.5, rng=np.random.default_rng(0))
    eps = g.sample(batch=100_000)
    assert eps.shape == (100_000, 3) and eps.dtype == np.float32
    assert eps.max() <= 0.5 and eps.min() >= -0.5
    assert np.mean(np.abs(eps) == 0.5) == pytest.approx(2 * 0.00621, abs=0.002)   # P(|z| > 2.5) both tails
    assert GaussianNoise(3, sigma=0.2, rng=np.random.default_rng(0)).sample(batch=100_000).std() == \
        pytest.approx(0.2, rel=0.01)


def test_linear_schedule_end_points():
    s = LinearSchedule(0.25, 0.02, 1000)
    assert s(0) == 0.25 and s(1000) == pytest.approx(0.02) and s(10**6) == pytest.approx(0.02)
    assert s(500) == pytest.approx(0.135)
    g = GaussianNoise(1, sigma=s, rng=np.random.default_rng(0))
    assert g.sample(step=10**6, batch=50_000).std() == pytest.approx(0.02, rel=0.02)
    with pytest.raises(ValueError, match="duration"):
        LinearSchedule(1, 0, 0)


def test_seeded_noise_is_reproducible():
    a = OUNoise(4, rng=np.random.default_rng(3))
    b = OUNoise(4, rng=np.random.default_rng(3))
    np.testing.assert_array_equal([a.sample() for _ in range(5)], [b.sample() for _ in range(5)])
    with pytest.raises(ValueError, match="batch"):
        a.sample(batch=3)
