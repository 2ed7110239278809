"""tinyrl.terrain reads a BipedalWalkerHardcore episode's obstacles from the environment after reset.

Each test names a mistake: an obstacle missed or seen twice, a pit or flight of stairs that is not one
in the ground line, a reading that moves the environment's random stream, a fall put at the wrong
obstacle, records that disagree with ``tinyrl.evaluate``.
"""

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import results_script

from tinyrl.errors import TinyRLError
from tinyrl.evaluate import evaluate
from tinyrl.terrain import (
    ENV_ID,
    FLAT,
    KINDS,
    Obstacle,
    _boxes,
    fall_rates,
    finish_x,
    ground_line,
    kind_at,
    obstacle_at,
    obstacles,
    reached,
    record_episodes,
)

SEEDS = range(12)                   # 12 courses hold about 170 obstacles, of each kind about 55


@pytest.fixture(scope="module")
def courses():
    """{seed: (course, terrain_x, terrain_y, boxes)} of the Hardcore episodes reset with SEEDS."""
    from tinyrl.envs import make_env

    env = make_env(ENV_ID)
    out = {}
    for seed in SEEDS:
        env.reset(seed=seed)
        out[seed] = (obstacles(env), *ground_line(env), _boxes(env.unwrapped))
    env.close()
    return out


def test_obstacles_are_found_ordered_apart_and_of_every_kind(courses):
    kinds = set()
    for seed, (course, x, _, _) in courses.items():
        assert len(course) >= 5, f"seed {seed}: only {course}"
        for o in course:
            assert o.kind in KINDS and x[0] < o.x_start < o.x_end, f"seed {seed}: {o}"
            assert o.x_start < finish_x(), f"seed {seed}: {o} starts past the finish, where no walker goes"
        for a, b in zip(course, course[1:]):
            assert a.x_end + 2.3 < b.x_start, f"seed {seed}: {a} and {b} overlap or touch (grass lies between)"
        kinds |= {o.kind for o in course}
    assert kinds == set(KINDS)


def test_every_box_before_the_finish_belongs_to_exactly_one_obstacle(courses):
    """A box left out is a missed obstacle; a box in two spans, an obstacle seen twice."""
    for seed, (course, _, _, boxes) in courses.items():
        for x_min, x_max, _, _ in boxes[boxes[:, 0] < finish_x() - 1e-3]:
            holders = [o for o in course if o.x_start - 1e-3 <= x_min and x_max <= o.x_end + 1e-3]
            assert len(holders) == 1, f"seed {seed}: the box at x = {x_min:.2f}–{x_max:.2f} is in {holders}"


def test_a_pit_floor_is_below_its_rims_and_stairs_change_the_ground_height(courses):
    step = 14 / 30                                     # gymnasium's terrain step (m)
    for seed, (course, x, y, boxes) in courses.items():
        for o in course:
            inside = (x > o.x_start + 1e-6) & (x < o.x_end - 1e-6)       # the ground points within the span
            rims = np.interp([o.x_start, o.x_end], x, y)
            if o.kind == "pit":
                assert inside.sum() >= 2 and np.all(y[inside] < rims.min() - 3 * step), \
                    f"seed {seed}: {o}: the ground in it {y[inside]} is not a floor below its rims {rims}"
                walls = boxes[(boxes[:, 0] >= o.x_start - 1e-3) & (boxes[:, 1] <= o.x_end + 1e-3)]
                assert len(walls) == 2 and np.allclose(walls[:, 3], rims, atol=1e-3), \
                    f"seed {seed}: {o}: walls {walls} are not the pit's two sides, level with its rims {rims}"
            elif o.kind == "stairs":
                assert abs(rims[1] - rims[0]) > 2 * step, f"seed {seed}: {o}: the ground goes {rims} across it"
            else:
                under = (x > o.x_start - 1e-3) & (x < o.x_end + 1e-3)       # its corners' ground points too
                assert under.sum() >= 2 and np.ptp(y[under]) < 1e-6, \
                    f"seed {seed}: {o}: a stump stands on level ground, here {y[under]}"


def test_reading_the_obstacles_changes_neither_the_episode_nor_the_random_stream():
    """Two environments, one read after each reset and one not: the same random state, the same steps,
    and the same next course from an unseeded reset (which draws from the stream)."""
    from tinyrl.envs import make_env

    read, untouched = make_env(ENV_ID), make_env(ENV_ID)
    actions = np.random.default_rng(0).uniform(-1, 1, (200, 4)).astype(np.float32)
    for reset_seed in (7, None):
        obs_read, _ = read.reset(seed=reset_seed)
        obstacles(read)
        obs_untouched, _ = untouched.reset(seed=reset_seed)
        assert read.unwrapped.np_random.bit_generator.state == untouched.unwrapped.np_random.bit_generator.state
        np.testing.assert_array_equal(read.unwrapped.terrain_y, untouched.unwrapped.terrain_y)
        np.testing.assert_array_equal(obs_read, obs_untouched)
        for a in actions:
            step_read, step_untouched = read.step(a), untouched.step(a)
            np.testing.assert_array_equal(step_read[0], step_untouched[0])
            assert step_read[1:3] == step_untouched[1:3]
            if step_read[2]:
                break
    read.close()
    untouched.close()


def test_the_flat_walker_has_no_obstacles():
    from tinyrl.envs import make_env

    env = make_env("BipedalWalker-v3")
    env.reset(seed=0)
    assert obstacles(env) == []
    env.close()


def fake_env(y: list[float], boxes: list[tuple[float, float, float, float]] = ()):
    """An object shaped like the environment after reset: a ground line of len(y) points a terrain step
    apart and boxes (x_min, x_max, y_min, y_max) as polygon bodies."""
    from Box2D import b2PolygonShape

    bodies = []
    for x0, x1, y0, y1 in boxes:
        shape = b2PolygonShape(vertices=[(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
        bodies.append(SimpleNamespace(fixtures=[SimpleNamespace(shape=shape)], transform=_Identity()))
    world = SimpleNamespace(terrain=bodies, terrain_x=list(np.arange(len(y)) * 14 / 30), terrain_y=list(y))
    return SimpleNamespace(unwrapped=world)


class _Identity:
    """A body transform at the origin: body.transform * v is v."""

    def __mul__(self, v):
        return v


@pytest.mark.parametrize("y, boxes, message", [
    ([4.0] * 10 + [2.0] * 10, [], "not one side of a pit"),                  # a drop that never climbs back
    ([4.0] * 10 + [2.0] * 3 + [4.0] * 7, [], "has no walls"),                # a pit without its walls
    ([4.0] * 20, [(1.4, 1.87, 4.5, 5.0)], "does not stand on the ground"),   # a box floating above the ground
    ([4.0] * 20, [(1.4, 1.87, 4.0, 4.47), (1.87, 2.33, 4.0, 4.47)], "not stairs"),   # a flat run of boxes
])
def test_terrain_it_cannot_read_is_an_error_not_a_guess(y, boxes, message):
    with pytest.raises(TinyRLError, match=message):
        obstacles(fake_env(y, boxes))


def test_a_position_is_at_the_obstacle_it_is_on_or_just_before():
    course = [Obstacle("stump", 10.0, 11.0), Obstacle("pit", 20.0, 22.0), Obstacle("stairs", 30.0, 36.0)]
    assert [kind_at(x, course) for x in (8.9, 9.1, 10.5, 11.0, 11.2, 19.5, 21.0, 29.0, 36.5)] == \
        [FLAT, "stump", "stump", "stump", FLAT, "pit", "pit", "stairs", FLAT]
    assert kind_at(11.4, course, after=0.5) == "stump" and kind_at(11.6, course, after=0.5) == FLAT
    assert kind_at(9.6, course, before=0.3) == FLAT
    assert obstacle_at(21.0, course) is course[1] and obstacle_at(50.0, course) is None
    assert reached(9.5, course) == {"stump": 1, "pit": 0, "stairs": 0}
    assert reached(88.0, course) == {"stump": 1, "pit": 1, "stairs": 1}


@pytest.mark.parametrize("action", [[0.5, 1.0, 0.5, 1.0], [1.0, -1.0, -1.0, 1.0]])
def test_records_agree_with_evaluate_and_with_the_course(action):
    """A walker that falls at once (38 steps) and one that stands braced until the time limit (2,000)."""
    from tinyrl.envs import make_env

    def policy(obs):
        return np.array(action, np.float32)

    records = record_episodes(policy, episodes=2, seed=5)
    expected = evaluate(policy, make_env(ENV_ID), episodes=2, seed=5).returns
    assert [r["return"] for r in records] == list(expected), "not the episodes tinyrl eval runs"
    for r in records:
        course = [Obstacle(*o) for o in r["obstacles"]]
        assert r["seed"] == 5 + r["episode"] and r["end_kind"] == kind_at(r["final_x"], course)
        assert r["reached"] == reached(r["final_x"], course)
        if r["fell"]:
            assert r["outcome"] == "fell" and r["length"] < 2000 and r["fall_kind"] == r["end_kind"]
        else:
            assert r["outcome"] == "time limit" and r["length"] == 2000 and r["fall_kind"] is None
    assert {r["fell"] for r in records} == {action[0] == 0.5}


def test_a_trained_walker_is_recorded_as_tinyrl_eval_runs_it():
    """A committed Hardcore policy over 4 episodes (about 1.5 s): it meets obstacles and falls at some.
    One environment for every episode, as ``evaluate`` keeps it: Box2D keeps state across resets, so a
    new environment per episode gives other returns from the second episode on."""
    from tinyrl.envs import make_env
    from tinyrl.policy import load_policy

    found = sorted(Path(__file__).resolve().parents[1].glob(f"results/**/td3-{ENV_ID}*/best_policy.npz"))
    if not found:
        pytest.skip(f"no committed {ENV_ID} policy")
    policy = load_policy(found[0])
    records = record_episodes(policy, episodes=4, seed=0)
    assert [r["return"] for r in records] == list(evaluate(policy, make_env(ENV_ID), episodes=4, seed=0).returns)
    assert sum(sum(r["reached"].values()) for r in records) >= 8, records
    for r in records:
        course = [Obstacle(*o) for o in r["obstacles"]]
        assert r["end_kind"] == kind_at(r["final_x"], course)
        behind = [o for o in course if o.x_end < r["final_x"]]
        assert r["past"] == ([behind[-1].kind, r["final_x"] - behind[-1].x_end] if behind else None)
        assert r["fell"] == (r["outcome"] == "fell") and (r["return"] < 0) <= r["fell"]


def test_the_falls_script_writes_its_figure_and_every_episode(tmp_path):
    """results/hardcore_falls.py end to end on a committed Hardcore policy, 2 episodes."""
    import json

    root = Path(__file__).resolve().parents[1]
    found = sorted(root.glob(f"results/**/td3-{ENV_ID}*/best_policy.npz"))
    if not found:
        pytest.skip(f"no committed {ENV_ID} policy")
    script = results_script("hardcore_falls")
    out, records = tmp_path / "falls.png", tmp_path / "falls.json"
    assert script.main([str(found[0]), str(found[0]), "--labels", "a", "b", "--episodes", "2", "--seed", "3",
                        "--out", str(out), "--json", str(records)]) == 0
    saved = json.loads(records.read_text())
    assert out.stat().st_size > 10_000 and (saved["seed"], saved["episodes"]) == (3, 2)
    assert "--episodes 2 --seed 3" in saved["command"] and [p["label"] for p in saved["policies"]] == ["a", "b"]
    assert saved["policies"][0]["records"] == saved["policies"][1]["records"], "one policy, two different runs"
    assert [r["seed"] for r in saved["policies"][0]["records"]] == [3, 4]


def test_importing_the_module_needs_numpy_alone():
    import subprocess
    import sys

    code = ("import sys, tinyrl.terrain; "
            "loaded = [m for m in ('gymnasium', 'Box2D', 'matplotlib') if m in sys.modules]; assert not loaded, loaded")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).resolve().parents[1])


def test_fall_rates_divide_the_falls_at_a_kind_by_the_obstacles_of_that_kind_reached():
    def record(fall_kind, reached):
        return {"fall_kind": fall_kind, "reached": dict(zip(KINDS, reached))}

    records = [record("stump", (2, 1, 0)), record(None, (3, 3, 3)), record(FLAT, (1, 0, 0)), record("stump", (1, 0, 0))]
    rates = fall_rates(records)
    assert rates["stump"] == {"falls": 2, "reached": 7, "rate": 2 / 7}
    assert rates["pit"] == {"falls": 0, "reached": 4, "rate": 0.0}
    assert rates["stairs"] == {"falls": 0, "reached": 3, "rate": 0.0}
    assert rates[FLAT] == {"falls": 1, "reached": 4, "rate": 0.25}
