"""The running normaliser: numpy's mean/std over the same data, both clips, the ε floor, state, errors."""

import numpy as np
import pytest

from tinyrl.normalizer import Normalizer


def spread_data(rng, n=1000):
    """Five dimensions unlike each other: large mean, large scale, unit, tiny spread (σ = 0.001 < ε),
    constant (σ = 0 < ε). All inside ±200, so the first clip does not touch them."""
    return np.stack([rng.normal(150.0, 3.0, n), rng.normal(0.0, 40.0, n), rng.normal(-1.0, 1.0, n),
                     rng.normal(2.0, 0.001, n), np.full(n, 7.0)], axis=1)       # (n, 5)


def test_matches_numpy_over_batches_of_any_size():
    rng = np.random.default_rng(0)
    data = spread_data(rng)
    norm = Normalizer(5)
    norm.update(data[0])                                   # one row, (dim,)
    for lo, hi in ((1, 8), (8, 300), (300, 1000)):         # then batches of 7, 292, 700 rows
        norm.update(data[lo:hi])
    ours_mean, ours_std = norm.mean, norm.std
    # numpy's population std (ddof = 0), floored at ε = 0.01
    numpy_mean, numpy_std = data.mean(axis=0), np.maximum(data.std(axis=0), 0.01)
    print("mean ours", ours_mean, "numpy", numpy_mean, "\nstd ours", ours_std, "numpy", numpy_std)
    assert norm.count == 1000
    np.testing.assert_allclose(ours_mean, numpy_mean, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ours_std, numpy_std, rtol=1e-7)
    assert ours_std[3] == ours_std[4] == 0.01              # both below ε: the floor, not σ ≈ 0.001 or 0

    x = spread_data(rng, 64)                               # fresh rows
    x[0, 0] += 30.0                                        # ≈ 10 σ above μ: must come out as 5
    theirs = np.clip((x - numpy_mean) / numpy_std, -5.0, 5.0)
    ours = norm(x)
    assert ours.dtype == np.float32 and ours.shape == (64, 5)
    # float32 arithmetic on inputs up to ~150: 1e-4 absolute is ~100 float32 ulps at that size
    np.testing.assert_allclose(ours, theirs, atol=1e-4)
    assert np.abs(theirs).max() == 5.0                     # the test data does reach the output clip

    one = norm(x[0])                                       # one observation keeps its shape
    assert one.shape == (5,) and one.dtype == np.float32
    np.testing.assert_array_equal(one, ours[0])
    assert norm(x.reshape(8, 8, 5)).shape == (8, 8, 5)


def test_before_any_update_it_only_clips():
    norm = Normalizer(3)
    np.testing.assert_array_equal(norm.mean, np.zeros(3))
    np.testing.assert_array_equal(norm.std, np.ones(3))
    np.testing.assert_array_equal(norm(np.array([0.5, -7.0, 300.0])), [0.5, -5.0, 5.0])


def test_clip_obs_applies_to_the_statistics_and_to_the_inputs():
    norm = Normalizer(1, clip=1e9)                         # the output clip out of the way
    norm.update(np.array([[1000.0], [-1000.0]]))           # stored as ±200
    assert norm.mean[0] == 0.0 and norm.std[0] == 200.0    # unclipped data would give σ = 1000
    # (clip(1000, ±200) − 0) / 200 = 1; without the first clip it would be 5
    np.testing.assert_allclose(norm(np.array([[1000.0], [100.0]])), [[1.0], [0.5]])


def test_output_clip():
    norm = Normalizer(1)
    norm.update(np.array([[1.0], [-1.0]]))                 # μ = 0, σ = 1
    np.testing.assert_allclose(norm(np.array([[3.0], [7.0], [-7.0], [1000.0]])), [[3.0], [5.0], [-5.0], [5.0]])


def test_input_is_not_modified():
    norm = Normalizer(2)
    norm.update(np.array([[1.0, 2.0], [3.0, 6.0]]))
    x = np.array([[500.0, 4.0]], np.float32)
    norm(x)
    np.testing.assert_array_equal(x, [[500.0, 4.0]])


def test_state_roundtrip_continues_identically():
    rng = np.random.default_rng(1)
    a = Normalizer(5)
    a.update(spread_data(rng, 100))
    state = a.state_dict()
    assert set(state) == {"sum", "sumsq", "count"} and all(isinstance(v, np.ndarray) for v in state.values())
    b = Normalizer(5)
    b.load_state_dict({k: np.array(v) for k, v in state.items()})
    x = spread_data(rng, 10)
    np.testing.assert_array_equal(b(x), a(x))              # the float32 cache was refreshed on load
    a.update(x)
    b.update(x)
    np.testing.assert_array_equal(b.sum, a.sum)
    np.testing.assert_array_equal(b.std, a.std)
    assert b.count == a.count == 110
    assert state["count"] == 100                           # the saved state was a copy, not a view


def test_errors_say_what_was_wrong_and_store_nothing():
    norm = Normalizer(3)
    norm.update(np.ones((2, 3)))
    with pytest.raises(ValueError, match="NaN or inf"):
        norm.update(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(ValueError, match="NaN or inf"):
        norm.update(np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ValueError, match=r"shape \(2, 4\), expected \(\.\.\., 3\)"):
        norm.update(np.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"expected \(N, 3\)"):
        norm.update(np.zeros((2, 2, 3)))
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        norm(np.zeros(4))
    assert norm.count == 2 and norm.sum.tolist() == [2.0, 2.0, 2.0]
    with pytest.raises(ValueError, match=r"sum has shape \(4,\), expected \(3,\)"):
        norm.load_state_dict({"sum": np.zeros(4), "sumsq": np.zeros(4), "count": np.array(1)})
    with pytest.raises(ValueError, match="missing"):
        norm.load_state_dict({"sum": np.zeros(3)})
    with pytest.raises(ValueError, match="dim"):
        Normalizer(0)
    with pytest.raises(ValueError, match="positive"):
        Normalizer(3, eps=0.0)
