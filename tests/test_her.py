"""The HER buffer: where relabelled goals come from, how often, their rewards, sampling weights, the
episode ring, the normalizer, state, errors; and the real FetchReach reward.

The fake environment writes where every number came from into the numbers themselves: in episode e at
time t, observation = achieved_goal = (e, t), and the desired goal is (e, −1), which no state ever
achieves. So a sampled goal (e′, t′) with t′ ≥ 0 was relabelled from the achieved goal of episode e′ at
time t′, and obs[:, :2] = (e, t) says which transition was drawn.
"""

import io

import numpy as np
import pytest

from tinyrl.her import STRATEGIES, HERBuffer
from tinyrl.normalizer import Normalizer

OBS, GOAL, ACT = 2, 2, 1


def sparse_reward(achieved_goal, desired_goal, info):
    """Our own vectorised reward, Fetch-style: 0 within 0.05 of the goal, −1 elsewhere; (N, g) -> (N,)."""
    return -(np.linalg.norm(achieved_goal - desired_goal, axis=-1) > 0.05).astype(np.float32)


def goal_obs(episode, t, goal=None):
    goal = (episode, -1) if goal is None else goal
    return {"observation": np.array([episode, t], float), "achieved_goal": np.array([episode, t], float),
            "desired_goal": np.array(goal, float)}


def run_episode(buf, episode, length, finish=True, goal=None):
    """``length`` steps of episode ``episode``; the last one is truncated (a time limit) if ``finish``."""
    for t in range(length):
        last = finish and t == length - 1
        buf.add(goal_obs(episode, t, goal), np.array([t], float), -1.0, goal_obs(episode, t + 1, goal),
                terminated=False, truncated=last)


def make(strategy="future", k=4, capacity=1000, T=30, seed=0, **kw):
    return HERBuffer(OBS, GOAL, ACT, capacity, T, sparse_reward, strategy=strategy, k=k,
                     rng=np.random.default_rng(seed), **kw)


def draw(buf, n_batches=400, batch_size=50):
    """Many samples, decoded: (e, t, goal episode, goal time, reward), each (n,)."""
    batches = [buf.sample(batch_size) for _ in range(n_batches)]
    obs = np.concatenate([b.obs for b in batches])
    next_obs = np.concatenate([b.next_obs for b in batches])
    reward = np.concatenate([b.reward for b in batches])[:, 0]
    e, t = obs[:, 0].astype(int), obs[:, 1].astype(int)
    # the rows stay together: s_{t+1} of the same episode, and the same goal in obs and next_obs
    np.testing.assert_array_equal(next_obs[:, :2], np.stack([e, t + 1], axis=1))
    np.testing.assert_array_equal(next_obs[:, 2:], obs[:, 2:])
    np.testing.assert_array_equal(np.concatenate([b.action for b in batches])[:, 0], t)
    return e, t, obs[:, 2].astype(int), obs[:, 3].astype(int), reward


LENGTHS = [5, 9, 3, 12, 30]          # episodes of different lengths, episode id = position


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_relabelled_goals_come_from_the_right_states_of_the_same_episode(strategy):
    buf = make(strategy)
    for episode, length in enumerate(LENGTHS):
        run_episode(buf, episode, length)
    e, t, goal_e, goal_t, reward = draw(buf)
    length = np.array(LENGTHS)[e]                                  # T_ep of each drawn row
    relabelled = goal_t >= 0
    assert relabelled.any() == (strategy != "none")
    assert np.all(goal_e == e)                                      # never another episode's goal
    assert np.all(goal_t[~relabelled] == -1)                        # else the episode's own goal
    gt, tt, lt = goal_t[relabelled], t[relabelled], length[relabelled]
    if strategy == "none":
        assert not relabelled.any()
    elif strategy == "future":
        assert np.all((gt >= tt + 1) & (gt <= lt))                  # t′ ∈ [t + 1, T_ep]
        assert np.any(gt == tt + 1) and np.any((gt == lt) & (tt < lt - 1))
        # every t′ ∈ [1, 30] turns up for t = 0 of the longest episode
        assert set(gt[(e[relabelled] == 4) & (tt == 0)]) == set(range(1, 31))
    elif strategy == "final":
        assert np.all(gt == lt)                                     # t′ = T_ep
    else:  # episode
        assert np.all((gt >= 1) & (gt <= lt))                       # t′ ∈ [1, T_ep]
        assert np.any(gt <= tt)                                     # past states too, unlike "future"
        assert set(gt[e[relabelled] == 4]) == set(range(1, 31))
    # reward = r(ag_{t+1}, g′), with ag_{t+1} = (e, t + 1): 0 exactly when g′ is the next state
    np.testing.assert_array_equal(reward, np.where(relabelled & (goal_t == t + 1), 0.0, -1.0))
    if strategy != "none":
        assert (reward == 0).any()                                  # the check above saw both values


@pytest.mark.parametrize("k, p", [(4, 0.8), (1, 0.5), (0, 0.0)])
def test_relabel_fraction_is_k_over_k_plus_one(k, p):
    """100,000 draws: the binomial standard deviation of the fraction is sqrt(p(1 − p)/n) ≤ 0.0016;
    the tolerance 0.0065 is four of them."""
    buf = make("future", k=k)
    for episode, length in enumerate(LENGTHS):
        run_episode(buf, episode, length)
    assert buf.relabel_p == pytest.approx(p)
    _, _, _, goal_t, _ = draw(buf, n_batches=2000, batch_size=50)
    fraction = np.mean(goal_t >= 0)
    print(f"relabelled fraction {fraction:.4f}, expected {p}")
    assert abs(fraction - p) < 0.0065


def test_reward_uses_the_achieved_goal_after_the_step():
    """Without relabelling, the reward is the environment's r(ag_{t+1}, g): an episode whose goal is the
    state at time 3 is rewarded at t = 2 (the step that reaches it), not at t = 3."""
    calls = []

    def recording_reward(achieved_goal, desired_goal, info):
        calls.append((achieved_goal.shape, desired_goal.shape, info))
        return sparse_reward(achieved_goal, desired_goal, info)

    buf = HERBuffer(OBS, GOAL, ACT, 100, 10, recording_reward, strategy="none", rng=np.random.default_rng(0))
    for episode in range(10):
        run_episode(buf, episode, 6, goal=(episode, 3))
    batch = buf.sample(60)
    t = batch.obs[:, 1].astype(int)
    np.testing.assert_array_equal(batch.reward[:, 0], np.where(t == 2, 0.0, -1.0))
    assert (t == 2).any() and (t == 3).any()
    assert batch.reward.shape == (60, 1) and batch.reward.dtype == np.float32
    assert calls == [((60, GOAL), (60, GOAL), None)]                 # once per batch, info = None


def test_episodes_of_different_lengths_are_sampled_uniformly_over_transitions():
    """Episodes of 2, 10 and 30 steps: each of the 42 transitions should have probability 1/42. Pearson
    χ² over 84,000 draws, 41 degrees of freedom, 99.9 % quantile 74.7. Drawing the episode uniformly
    first would give each step of the 2-step episode 1/6 and land far above."""
    buf = make("none", T=30)
    lengths = [2, 10, 30]
    for episode, length in enumerate(lengths):
        run_episode(buf, episode, length)
    assert len(buf) == 42
    e, t, _, _, _ = draw(buf, n_batches=2000, batch_size=42)
    cell = np.array([0, 2, 12])[e] + t                              # transition number 0 … 41
    counts = np.bincount(cell, minlength=42)
    expected = len(cell) / 42
    chi2 = ((counts - expected) ** 2 / expected).sum()
    print("draws per transition", counts, "χ²", chi2)
    assert counts.sum() == 84_000 and chi2 < 74.7
    assert np.all(t < np.array(lengths)[e])                         # t within its own episode


def test_full_buffer_overwrites_the_oldest_episode_and_never_samples_the_one_in_progress():
    buf = make("future", capacity=35, T=10)                         # 35 // 10 = 3 episode slots
    assert buf.max_episodes == 3 and buf.obs.shape == (3, 11, OBS)
    run_episode(buf, 0, 3, finish=False)
    assert len(buf) == 0
    with pytest.raises(ValueError, match="no complete episode"):
        buf.sample(1)
    buf.add(goal_obs(0, 3), np.array([3.0]), -1.0, goal_obs(0, 4), False, truncated=True)   # closes at 4
    lengths = {0: 4, 1: 10, 2: 7, 3: 5, 4: 8}
    for episode in (1, 2, 3, 4):
        run_episode(buf, episode, lengths[episode])
    # slots: [3, 4, 2]; episodes 0 and 1 were overwritten
    assert buf.ptr == 2 and len(buf) == 7 + 5 + 8
    np.testing.assert_array_equal(buf.episode_len, [5, 8, 7])
    e, _, goal_e, goal_t, _ = draw(buf, n_batches=20, batch_size=20)
    assert set(e) == {2, 3, 4} and np.all(goal_e == e)
    run_episode(buf, 5, 2, finish=False)                            # episode 5 starts in episode 2's slot
    assert len(buf) == 5 + 8
    e, _, goal_e, goal_t, _ = draw(buf, n_batches=20, batch_size=13)
    assert set(e) == {3, 4}                                         # 2 is gone, 5 is not complete
    assert not np.any(goal_e == 5)                                  # nor used as a source of goals


def test_normalizer_sees_each_complete_episode_once_and_normalises_samples():
    norm = Normalizer(OBS + GOAL)
    buf = make("future", normalizer=norm)
    for episode, length in enumerate(LENGTHS[:3]):
        run_episode(buf, episode, length)
    run_episode(buf, 3, 4, finish=False)                            # in progress: not in the statistics
    assert norm.count == 5 + 9 + 3
    observations = np.array([(e, t) for e, n in enumerate(LENGTHS[:3]) for t in range(n)], float)
    np.testing.assert_allclose(norm.mean[:OBS], observations.mean(axis=0))   # o_t for t < T_ep
    # the goal part saw relabelled goals (time ≥ 1), not only the original goals (time −1)
    assert norm.mean[OBS + 1] > 0

    rng_state = buf.rng.bit_generator.state
    normalised = buf.sample(17)
    buf.rng.bit_generator.state, buf.normalizer = rng_state, None   # the same draw, unnormalised
    raw = buf.sample(17)
    buf.normalizer = norm
    assert normalised.obs.dtype == np.float32
    np.testing.assert_array_equal(normalised.obs, norm(raw.obs))
    np.testing.assert_array_equal(normalised.next_obs, norm(raw.next_obs))
    assert not np.allclose(normalised.obs, raw.obs)
    np.testing.assert_array_equal(normalised.reward, raw.reward)    # rewards come from raw goals

    one = buf.inputs(goal_obs(1, 2))
    assert one.shape == (OBS + GOAL,) and one.dtype == np.float32
    np.testing.assert_array_equal(one, norm(np.array([1.0, 2.0, 1.0, -1.0])))
    batch = {"observation": raw.next_obs[:, :OBS], "achieved_goal": raw.next_obs[:, :OBS],
             "desired_goal": raw.next_obs[:, OBS:]}
    np.testing.assert_array_equal(buf.inputs(batch), normalised.next_obs)   # acting sees what learning sees


def test_state_roundtrip_continues_identically():
    def fresh():
        return make("future", capacity=40, T=10, seed=1, normalizer=Normalizer(OBS + GOAL))

    a = fresh()
    for episode, length in enumerate([4, 10, 6]):
        run_episode(a, episode, length)
    run_episode(a, 3, 5, finish=False)                              # mid-episode
    assert a.slots_used == 4
    state = a.state_dict()
    assert state["obs"].shape == (4, 11, OBS) and "normalizer/count" in state
    file = io.BytesIO()
    np.savez(file, **state)                                         # the way a checkpoint stores it
    file.seek(0)
    with np.load(file) as saved:
        state = {k: saved[k] for k in saved.files}
    b = fresh()
    b.rng = np.random.default_rng(999)                              # the agent restores its own rng:
    b.load_state_dict(state)
    b.rng.bit_generator.state = a.rng.bit_generator.state           # copy it, as the agent would
    for buf in (a, b):
        for t in range(5, 7):                                       # finish episode 3 at 7 steps
            buf.add(goal_obs(3, t), np.array([t], float), -1.0, goal_obs(3, t + 1), False, truncated=t == 6)
        run_episode(buf, 4, 9)                                      # and overwrite the oldest
    assert len(a) == len(b) == 10 + 6 + 7 + 9 and b.ptr == a.ptr == 1     # episode 0 was overwritten
    for _ in range(3):
        for x, y in zip(a.sample(16), b.sample(16)):
            np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(a.normalizer.sum, b.normalizer.sum)

    small = fresh()
    run_episode(small, 0, 4)
    run_episode(small, 1, 6)
    used = fresh()                                                  # loading into a buffer already in use:
    for episode in range(4):                                        # all 4 slots full
        run_episode(used, 10 + episode, 10)
    used.load_state_dict(small.state_dict())                        # 2 saved slots; the other 2 must empty
    assert len(used) == 10 and (used.ptr, used.step, used.slots_used) == (2, 0, 2)
    used.normalizer = None                                          # to read episode ids off the samples
    assert set(used.sample(10).obs[:, 0]) <= {0, 1}


def test_nbytes_of_one_million_fetch_push_transitions():
    buf = HERBuffer(25, 3, 4, 1_000_000, 50, sparse_reward)
    per_episode = (51 * (25 + 3) + 50 * (3 + 4 + 1)) * 4 + 8        # the module docstring's formula
    assert per_episode == 7320 and buf.nbytes == 20_000 * per_episode == 146_400_000


def test_errors():
    with pytest.raises(ValueError, match="'future', 'final', 'episode', 'none'; got 'futur'"):
        make("futur")
    with pytest.raises(ValueError, match=r"k .* ≥ 0"):
        make(k=-1)
    with pytest.raises(ValueError, match=r"k .* ≥ 0"):
        make(k="4")
    with pytest.raises(ValueError, match="holds no episode"):
        make(capacity=29, T=30)
    with pytest.raises(ValueError, match="normalizer is for inputs of size 3"):
        make(normalizer=Normalizer(3))
    buf = make(T=3)
    with pytest.raises(ValueError, match="goal-environment dict"):
        buf.add(np.zeros(4), np.zeros(1), 0.0, goal_obs(0, 1), False)
    with pytest.raises(ValueError, match=r"obs\['desired_goal'\] has shape \(3,\), expected \(2,\)"):
        buf.add(goal_obs(0, 0, goal=(1, 2, 3)), np.zeros(1), 0.0, goal_obs(0, 1), False)
    with pytest.raises(ValueError, match="has no 'achieved_goal'"):
        no_achieved = {"observation": np.zeros(2), "desired_goal": np.zeros(2)}
        buf.add(no_achieved, np.zeros(1), 0.0, goal_obs(0, 1), False)
    with pytest.raises(ValueError, match="NaN or inf"):
        buf.add(goal_obs(0, np.nan), np.zeros(1), 0.0, goal_obs(0, 1), False)
    with pytest.raises(ValueError, match="non-finite reward"):
        buf.add(goal_obs(0, 0), np.zeros(1), np.nan, goal_obs(0, 1), False)
    assert buf.step == 0                                            # nothing bad was stored
    run_episode(buf, 0, 3, finish=False)
    with pytest.raises(ValueError, match="longer than max_episode_steps = 3"):
        buf.add(goal_obs(0, 3), np.zeros(1), 0.0, goal_obs(0, 4), False)
    one_episode = make(T=3)
    run_episode(one_episode, 0, 3)
    with pytest.raises(ValueError, match="hold only 3"):
        one_episode.sample(4)
    with pytest.raises(ValueError, match=r"shape \(3,\) after flatten_obs, expected \(\.\.\., 4\)"):
        buf.inputs(np.zeros(3))
    bad = HERBuffer(OBS, GOAL, ACT, 30, 3, lambda ag, g, info: 0.0, rng=np.random.default_rng(0))
    run_episode(bad, 0, 3)
    with pytest.raises(ValueError, match=r"compute_reward returned shape \(\), expected \(2,\)"):
        bad.sample(2)
    other = HERBuffer(OBS, GOAL, ACT, 30, 5, sparse_reward)          # another episode length
    with pytest.raises(ValueError, match="does not fit this buffer"):
        other.load_state_dict(bad.state_dict())
    with pytest.raises(ValueError, match="has no normalizer but this buffer has one"):
        make(T=3, normalizer=Normalizer(OBS + GOAL)).load_state_dict(bad.state_dict())
    with pytest.raises(ValueError, match="HER state is missing"):
        bad.load_state_dict({"obs": np.zeros((0, 4)), "size": np.array(0)})


def test_rewards_match_fetch_reach_compute_reward():
    """Two real FetchReach-v4 episodes of random actions. Each sampled reward must equal
    env.unwrapped.compute_reward on that row's achieved goal ag_{t+1} and its goal g′; with strategy
    "none", it must equal the reward env.step returned for that step."""
    gym = pytest.importorskip("gymnasium")
    gymnasium_robotics = pytest.importorskip("gymnasium_robotics")
    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchReach-v4")
    T = env.spec.max_episode_steps
    space = env.observation_space
    o, g, a = space["observation"].shape[0], space["desired_goal"].shape[0], env.action_space.shape[0]
    compute_reward = env.unwrapped.compute_reward
    future = HERBuffer(o, g, a, 2 * T, T, compute_reward, strategy="future", rng=np.random.default_rng(0))
    plain = HERBuffer(o, g, a, 2 * T, T, compute_reward, strategy="none", rng=np.random.default_rng(0))
    env.action_space.seed(0)
    step_rewards = np.zeros((2, T))
    for episode in range(2):
        obs, _ = env.reset(seed=episode)
        for t in range(T):
            action = env.action_space.sample()
            next_obs, reward, terminated, truncated, _ = env.step(action)
            step_rewards[episode, t] = reward
            for buf in (future, plain):
                buf.add(obs, action, reward, next_obs, terminated, truncated)
            obs = next_obs
        assert truncated and len(future) == (episode + 1) * T       # the time limit closed the episode
    env.close()

    def locate(buf, batch):
        """(episode, t) of each row, found by matching next_obs's o_{t+1} against the stored states."""
        stored = buf.obs[:, 1:].reshape(2 * T, o)                   # o_1 … o_T of both episodes
        same = np.all(batch.next_obs[:, None, :o] == stored[None], axis=2)   # (N, 2T)
        assert np.all(same.sum(axis=1) == 1)                        # every row matches one state
        flat = same.argmax(axis=1)
        return flat // T, flat % T

    batch = future.sample(2 * T)
    episode, t = locate(future, batch)
    theirs = compute_reward(future.achieved_goal[episode, t + 1], batch.next_obs[:, o:], None)
    ours = batch.reward[:, 0]
    assert np.array_equal(ours, theirs), f"ours {ours[ours != theirs]} theirs {theirs[ours != theirs]}"
    assert (ours == 0).any() and (ours == -1).any()                 # relabelled goals do get reached

    batch = plain.sample(2 * T)
    episode, t = locate(plain, batch)
    ours, theirs = batch.reward[:, 0], step_rewards[episode, t]
    assert np.array_equal(ours, theirs), f"ours {ours[ours != theirs]} theirs {theirs[ours != theirs]}"
