"""The shared training machinery: learning on Pendulum, resume, checkpoints, policies, CLI errors."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import tinyrl
from tinyrl.checkpoint import load_npz, save_npz
from tinyrl.cli import main
from tinyrl.envs import make_env
from tinyrl.errors import TinyRLError
from tinyrl.evaluate import evaluate
from tinyrl.train import RunConfig, build, new_run, train

SMALL = {"hidden": [64, 64], "start_steps": 500, "batch_size": 128}


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# Each learning test's settings and bar, chosen from its margin over seeds 0–9 on three numeric paths of
# one Intel Xeon (AVX-512): the default (OpenBLAS SkylakeX kernel), NumPy's SIMD held to its baseline, and
# OpenBLAS's Haswell kernel with two threads (the kernel an AMD EPYC with AVX2 gets, where two threads
# change the bits). A numeric path sends a training run elsewhere much as another seed does, so the bar
# must hold for every seed, not only the one tested. Uniformly random actions score −1,200 to −1,500.
# - DDPG, 64-64 networks, 6,000 steps: final evaluation −146.7 to −159.1 in 28 of the 30 runs, −478 and
#   −622 for seed 8 (default, SIMD), never worse: the bar −800 and 400 above random.
# - TD3 learns later and wobbles (its first swing-ups are lost and found again), so it is judged by its
#   best evaluation, every 2,000 of 8,000 steps, with its Pendulum preset (256-256): −150 to −248 in the
#   committed 10-seed sweep (results/sweep-td3-Pendulum-v1, default path), −151 to −157 with the SIMD
#   lowered (seeds 0–8), −151 on the Haswell kernel with two threads (seed 0 only: the others were not
#   run in time); the bar −400. With 64-64 networks and 6,000 steps (this test until 2026-12-18) the
#   final evaluation was −155 to −785 on the default path and −1,104 (seed 4) with the SIMD lowered, and
#   seed 1 scored −827 on an AMD EPYC: the lucky seed the test passed with was not a margin.
LEARNING = {
    "ddpg": dict(agent=SMALL, run={"steps": 6000, "eval_every": 3000, "eval_episodes": 5}, judge="final", bar=-800),
    "td3": dict(agent={}, run={"steps": 8000, "eval_every": 2000, "eval_episodes": 5}, judge="best", bar=-400),
}


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_learns_pendulum(tmp_path, algo):
    """A short run (seed 0) takes the greedy policy far above a uniform random one on the same
    evaluation episodes; LEARNING says how each bar was chosen."""
    spec = LEARNING[algo]
    run = new_run(algo, "Pendulum-v1", tmp_path / "run", seed=0, agent_overrides=spec["agent"],
                  run_overrides=spec["run"])
    train(run, progress=False)
    evals = [float(r["eval_mean"]) for r in rows(run / "progress.csv") if r["eval_mean"] != ""]
    trained = evals[-1] if spec["judge"] == "final" else max(evals)
    env = make_env("Pendulum-v1")
    env.action_space.seed(0)
    random_mean = evaluate(lambda obs: env.action_space.sample(), env, 5, seed=1_000_000).returns.mean()
    assert random_mean < -900
    assert trained > random_mean + 400 and trained > spec["bar"], (
        f"{algo}: {spec['judge']} evaluation {trained:.0f} (all: {np.round(evals)}) vs random {random_mean:.0f}, "
        f"bar {spec['bar']}")


def test_run_folder_contents_and_policy_api(tmp_path):
    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides=SMALL,
                  run_overrides={"steps": 700, "eval_every": 350, "eval_episodes": 2, "log_every": 100})
    summary = train(run, progress=False)
    assert summary["step"] == 700
    for name in ("config.json", "progress.csv", "episodes.csv", "checkpoint.npz", "policy.npz", "best_policy.npz"):
        assert (run / name).is_file(), name
    config = json.loads((run / "config.json").read_text())
    assert config["agent"]["hidden"] == [64, 64] and config["run"]["steps"] == 700
    progress = rows(run / "progress.csv")
    # a row every log_every steps, and one at each evaluation (every 350 steps)
    assert [int(r["step"]) for r in progress] == [100, 200, 300, 350, 400, 500, 600, 700]
    assert [r["eval_mean"] != "" for r in progress] == [False, False, False, True, False, False, False, True]
    assert len(rows(run / "episodes.csv")) == 3                             # Pendulum: 200-step episodes
    policy = tinyrl.load_policy(run)
    obs = np.array([1.0, 0.0, 0.5], np.float32)
    action = policy(obs)
    assert action.shape == (1,) and -2.0 <= action[0] <= 2.0               # env units: [−2, 2]
    assert policy(np.stack([obs, obs])).shape == (2, 1)
    with pytest.raises(TinyRLError, match="observations of size 3"):
        policy(np.zeros(4))


def test_resume_continues_where_it_stopped(tmp_path):
    over = {"steps": 1200, "eval_every": 600, "eval_episodes": 1, "log_every": 200, "checkpoint_every": 400}
    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides=SMALL, run_overrides=over)
    train(run, steps=800, progress=False)
    arrays, state = load_npz(run / "checkpoint.npz")
    assert state["step"] == 800 and json.loads(str(arrays["counters"]))["env_steps"] == 800
    actor_at_800 = {k: v for k, v in arrays.items() if k.startswith("nets/actor/")}
    # rows logged after the checkpoint (as after a kill) must be dropped on resume
    with open(run / "progress.csv", "a") as f:
        f.write("1000,5,1.0,1.0,,,,,,\n")
    summary = train(run, progress=False)
    assert summary["step"] == 1200
    steps = [int(r["step"]) for r in rows(run / "progress.csv")]
    assert steps == [200, 400, 600, 800, 1000, 1200]                       # no gap, no duplicate
    arrays, state = load_npz(run / "checkpoint.npz")
    counters = json.loads(str(arrays["counters"]))
    assert counters == {"env_steps": 1200, "critic_updates": 1200 - 500 + 1, "actor_updates": (1200 - 500 + 1) // 2}
    assert int(arrays["buffer/size"]) == 1200
    # and the resumed agent really started from the checkpoint's networks, not from a new init:
    config = json.loads((run / "config.json").read_text())
    _, fresh = build(RunConfig(**config["run"]), config["agent"])
    assert any(not np.array_equal(fresh.actor.state[k[len("nets/actor/"):]], v) for k, v in actor_at_800.items())


def test_interrupt_saves_a_good_checkpoint_and_resume_works(tmp_path):
    """SIGINT mid-run: the loop finishes its step, writes the checkpoint, exits 130; resume completes."""
    run = tmp_path / "run"
    cmd = [sys.executable, "-m", "tinyrl.cli", "train", "td3", "--env", "Pendulum-v1", "--out", str(run),
           "--steps", "100000", "--no-progress", "--set", "hidden=[32,32]", "--set", "start_steps=300",
           "--run-set", "eval_every=50000", "--run-set", "log_every=100"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.time() + 60
    while time.time() < deadline and not (run / "progress.csv").exists() or len(rows(run / "progress.csv")) < 5:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "checkpoint saved" in err and "--resume" in err
    _, state = load_npz(run / "checkpoint.npz")
    assert 500 <= state["step"] < 100000
    assert main(["train", "--resume", str(run), "--steps", str(state["step"] + 200), "--no-progress"]) == 0
    _, state2 = load_npz(run / "checkpoint.npz")
    assert state2["step"] == state["step"] + 200


@pytest.mark.filterwarnings("ignore::RuntimeWarning")     # the overflow is the point
def test_divergence_stops_and_keeps_the_last_good_checkpoint(tmp_path, capsys):
    """An absurd critic learning rate makes Q overflow: exit code 3, a message naming what diverged, and
    the checkpoint written before the blow-up still loads. The first gradient step (step 300) leaves
    weights near 1e30, finite but useless: the checkpoint of step 300 is refused too (its critics'
    outputs overflow), so the one kept is step 200's."""
    code = main(["train", "td3", "--env", "Pendulum-v1", "--out", str(tmp_path / "run"), "--steps", "5000",
                 "--no-progress", "--set", "critic_lr=1e30", "--set", "actor_lr=1e30", "--set", "start_steps=300",
                 "--set", "hidden=[16,16]", "--checkpoint-every", "100"])
    err = capsys.readouterr().err
    assert code == 3, err
    assert "non-finite" in err or "critic_loss became" in err or "NaN/inf" in err
    assert "last good checkpoint" in err
    arrays, state = load_npz(tmp_path / "run" / "checkpoint.npz")
    assert state["step"] == 200 and all(np.all(np.isfinite(v)) for k, v in arrays.items() if k.startswith("nets/"))


def test_corrupt_or_missing_checkpoint_is_a_clear_error(tmp_path, capsys):
    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides=SMALL, run_overrides={"steps": 1000})
    (run / "checkpoint.npz").write_bytes(b"PK\x03\x04 this is not a zip file")
    assert main(["train", "--resume", str(run), "--no-progress"]) == 2
    assert "corrupt or incomplete" in capsys.readouterr().err
    assert main(["train", "--resume", str(tmp_path / "nowhere"), "--no-progress"]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "nothing.npz")]) == 2
    assert "no policy file" in capsys.readouterr().err


def test_atomic_save_leaves_the_old_file_when_a_write_fails(tmp_path, monkeypatch):
    path = tmp_path / "c.npz"
    save_npz(path, {"x": np.arange(3)}, {"step": 1})

    def boom(*a, **k):
        raise OSError("disk full")
    import tinyrl.checkpoint
    monkeypatch.setattr(tinyrl.checkpoint, "_write_array", boom)      # every array write fails midway
    with pytest.raises(OSError, match="disk full"):
        save_npz(path, {"x": np.arange(5)}, {"step": 2})
    arrays, meta = load_npz(path)
    assert meta == {"step": 1} and arrays["x"].tolist() == [0, 1, 2]


@pytest.mark.parametrize("argv,message", [
    (["train", "ppo", "--env", "Pendulum-v1"], "unknown algorithm 'ppo'"),
    (["train", "td3", "--env", "NoSuchEnv-v0"], "cannot make environment 'NoSuchEnv-v0'"),
    (["train", "td3", "--env", "CartPole-v1"], "continuous 1-D Box action space"),
    (["train", "td3", "--env", "CarRacing-v3"], "flat 1-D Box"),
    (["train", "td3", "--env", "Pendulum-v1", "--set", "learning_rate=1"], "unknown TD3Config settings"),
    (["train", "td3", "--env", "Pendulum-v1", "--set", "actor_lr"], "expects key=value"),
    (["train", "td3"], "needs ALGO and --env"),
])
def test_cli_errors_are_messages_not_tracebacks(tmp_path, capsys, argv, message):
    code = main(argv + ["--out", str(tmp_path / "run"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "run").exists()                    # nothing half-made is left behind


def test_existing_run_folder_is_not_overwritten(tmp_path, capsys):
    new_run("td3", "Pendulum-v1", tmp_path / "run", run_overrides={"steps": 10})
    assert main(["train", "td3", "--env", "Pendulum-v1", "--out", str(tmp_path / "run")]) == 2
    assert "--resume" in capsys.readouterr().err


def test_eval_cli_prints_and_writes_json(tmp_path, capsys):
    run = new_run("ddpg", "Pendulum-v1", tmp_path / "run", agent_overrides=SMALL,
                  run_overrides={"steps": 600, "eval_every": 600, "eval_episodes": 1})
    train(run, progress=False)
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "3", "--seed", "4", "--json", "--out", str(tmp_path / "e.json")]) == 0
    line = json.loads(capsys.readouterr().out)
    saved = json.loads((tmp_path / "e.json").read_text())
    assert line["episodes"] == 3 and line["env"] == "Pendulum-v1" and len(saved["returns"]) == 3
    assert line["min"] <= line["mean"] <= line["max"]
    assert saved["mean"] == pytest.approx(np.mean(saved["returns"]), abs=1e-2)
    assert main(["eval", str(run), "--env", "BipedalWalker-v3", "--episodes", "1"]) == 2
    assert "trained on Pendulum-v1" in capsys.readouterr().err


def test_plot_compare_labels_runs_by_their_path_below_a_common_folder(tmp_path):
    """Sweep runs are all called sN: --compare labels them SETTING/sN, so two settings stay apart."""
    import matplotlib.pyplot as plt

    from tinyrl.plot import draw_runs

    runs = []
    for setting, values in (("a", (1, 2)), ("b", (3, 4))):
        run = tmp_path / setting / "s0"
        run.mkdir(parents=True)
        (run / "progress.csv").write_text(f"step,eval_mean\n10,{values[0]}\n20,{values[1]}\n")
        runs.append(run)
    fig = draw_runs(runs, compare=True)
    assert [ln.get_label() for ln in fig.axes[0].lines] == ["a/s0", "b/s0"]
    assert fig.axes[0].get_xlabel() == "environment steps"
    plt.close(fig)


def test_a_run_with_an_action_repeat_is_drawn_against_env_steps(tmp_path):
    """A run that repeats each action twice logs agent steps: its curve (and its ± std band) lands at twice
    its logged steps beside a run without a repeat; a folder without a readable config.json counts 1."""
    import matplotlib.pyplot as plt

    from tinyrl.curves import env_steps_per_step
    from tinyrl.plot import draw_runs

    plain, repeated = tmp_path / "plain", tmp_path / "repeated"
    for run, repeat in ((plain, 1), (repeated, 2)):
        run.mkdir()
        (run / "progress.csv").write_text("step,eval_mean,eval_std\n10,1,0.5\n20,2,0.5\n")
        (run / "config.json").write_text(json.dumps({"run": {"env": {"id": "X-v0", "action_repeat": repeat}}}))
    fig = draw_runs([plain, repeated], compare=True)
    assert [ln.get_xdata().tolist() for ln in fig.axes[0].lines] == [[10, 20], [20, 40]]
    assert "action_repeat" in fig.axes[0].get_xlabel()
    plt.close(fig)
    fig = draw_runs([repeated])
    (band,) = fig.axes[0].collections
    assert band.get_paths()[0].vertices[:, 0].min() == 20 and band.get_paths()[0].vertices[:, 0].max() == 40
    plt.close(fig)
    (plain / "config.json").write_text("{not json")
    assert env_steps_per_step(plain) == env_steps_per_step(tmp_path) == 1


def test_plot_one_and_several_runs(tmp_path):
    """The plot draws the data: read back from the figure, one run is exactly its points (and its ± std
    band), several runs are each a thin line plus their mean and a Student-t band, mean ± t_{0.975, n−1}
    SE (numbers written out here, not taken from tinyrl.plot); and the saved PNG shows each curve where the figure
    put it, in its colour."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb
    from matplotlib.image import imread

    from tinyrl.plot import draw_runs, mean_ci_band, plot_runs, read_curve

    def write_run(name, header, rows):
        d = tmp_path / name
        d.mkdir()
        (d / "progress.csv").write_text(header + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))
        return d

    r0 = write_run("r0", "step,eval_mean", [(10, 1), (20, 2), (30, 3)])
    r1 = write_run("r1", "step,eval_mean", [(10, 3), (20, 4), (30, 5)])
    r_std = write_run("r_std", "step,eval_mean,eval_std", [(10, 1, 0.5), (20, 2, 0.25), (30, 3, 1.0)])

    def band_edges(collection, xs):
        """(lower, upper) of a fill_between band at each x, from its polygon's vertices."""
        v = collection.get_paths()[0].vertices
        return (np.array([v[v[:, 0] == x, 1].min() for x in xs]), np.array([v[v[:, 0] == x, 1].max() for x in xs]))

    # one run: one line through exactly its points; no band without eval_std
    fig = draw_runs([r0])
    assert len(fig.axes[0].lines) == 1, "one run: expected exactly one line"
    line = fig.axes[0].lines[0]
    np.testing.assert_array_equal(line.get_xdata(), [10, 20, 30])
    np.testing.assert_array_equal(line.get_ydata(), [1, 2, 3])
    assert not fig.axes[0].collections
    plt.close(fig)
    # one run with eval_std: the band is eval_mean ± eval_std
    fig = draw_runs([r_std])
    assert len(fig.axes[0].collections) == 1, "one run with eval_std: expected its ± std band"
    lower, upper = band_edges(fig.axes[0].collections[0], [10, 20, 30])
    np.testing.assert_allclose(lower, [0.5, 1.75, 2.0])
    np.testing.assert_allclose(upper, [1.5, 2.25, 4.0])
    plt.close(fig)
    # two runs: each as a thin line, the mean [2, 3, 4] thick, the band mean ± t_{0.975, 1} · std([1, 3]) / √2
    # with t_{0.975, 1} = 12.706 (the t table, 1 degree of freedom): two seeds say very little
    fig = draw_runs([r0, r1])
    assert len(fig.axes[0].lines) == 3, "two runs: expected a thin line each and their mean"
    thin0, thin1, mean_line = fig.axes[0].lines
    np.testing.assert_array_equal(thin0.get_ydata(), [1, 2, 3])
    np.testing.assert_array_equal(thin1.get_ydata(), [3, 4, 5])
    np.testing.assert_array_equal(mean_line.get_xdata(), [10, 20, 30])
    np.testing.assert_allclose(mean_line.get_ydata(), [2, 3, 4])
    assert mean_line.get_linewidth() > thin0.get_linewidth()
    half = 12.7062 * np.std([1, 3], ddof=1) / np.sqrt(2)                              # = 12.706
    lower, upper = band_edges(fig.axes[0].collections[0], [10, 20, 30])
    np.testing.assert_allclose(lower, np.array([2, 3, 4]) - half, rtol=1e-5)
    np.testing.assert_allclose(upper, np.array([2, 3, 4]) + half, rtol=1e-5)
    assert fig.axes[0].collections[0].get_label() == "95 % CI, Student t, n = 2"
    plt.close(fig)
    fig = draw_runs([r0, r1], compare=True)                 # two settings: a labelled line each, no band
    assert [ln.get_label() for ln in fig.axes[0].lines] == ["r0", "r1"] and not fig.axes[0].collections
    np.testing.assert_array_equal(fig.axes[0].lines[1].get_ydata(), [3, 4, 5])
    plt.close(fig)
    grid, mean, half_width, _ = mean_ci_band([read_curve(r0), read_curve(r1)])
    np.testing.assert_allclose(mean, [2, 3, 4])
    np.testing.assert_allclose(half_width, half, rtol=1e-5)

    # the PNG that plot_runs writes: the pixel where the figure maps a data point has the curve's colour
    def pixel_colours(runs, png, points):
        fig = draw_runs(runs)                  # the same figure plot_runs saves: find where points land
        fig.canvas.draw()
        xy = fig.axes[0].transData.transform(points)
        plt.close(fig)
        image = imread(plot_runs(runs, png))[:, :, :3]                            # (H, W, RGB) in [0, 1]
        height = image.shape[0]
        # the 3×3 pixels around each point (display y runs upwards, image rows downwards)
        return [image[int(round(height - y)) - 1:int(round(height - y)) + 2, int(round(x)) - 1:int(round(x)) + 2]
                for x, y in xy]

    def has_colour(patch, rgb, tol=0.08):
        return bool(np.any(np.all(np.abs(patch - np.array(rgb)) < tol, axis=-1)))

    blue = to_rgb("tab:blue")
    on_line, off_line = pixel_colours([r0], tmp_path / "one.png", [(20, 2), (20, 2.9)])
    assert has_colour(on_line, blue), "one.png: the run's line is not where its point (20, 2) is"
    assert np.all(off_line > 0.8), "one.png: something is drawn at (20, 2.9), away from the line"
    on_mean, in_band = pixel_colours([r0, r1], tmp_path / "two.png", [(20, 3), (17, 4.3)])
    assert has_colour(on_mean, blue), "two.png: the mean line is not at (20, 3)"
    band_rgb = 1 - 0.25 * (1 - np.array(blue))                 # tab:blue at alpha 0.25 over white
    assert has_colour(in_band, band_rgb, tol=0.05), "two.png: (17, 4.3) should be inside the 95 % band"

    with pytest.raises(TinyRLError, match="no column"):
        plot_runs([r0], tmp_path / "x.png", metric="nope")


def test_gradcheck_command(capsys):
    assert main(["gradcheck"]) == 0
    out = capsys.readouterr().out
    assert "critic, action at layer 1 (DDPG)" in out and "all backward passes agree" in out


# ----------------------------------------------------------------------------------------------------
# SAC and goal environments on the shared machinery
# ----------------------------------------------------------------------------------------------------
def test_sac_learns_pendulum_and_logs_its_own_metrics(tmp_path):
    """SAC through the same trainer: it beats a random policy by far in 6,000 steps, and progress.csv
    carries the metrics SAC reports (α, entropy) with α learned downwards from 1."""
    run = new_run("sac", "Pendulum-v1", tmp_path / "run", seed=0, agent_overrides=SMALL,
                  run_overrides={"steps": 6000, "eval_every": 3000, "eval_episodes": 5})
    train(run, progress=False)
    progress = rows(run / "progress.csv")
    assert {"alpha", "entropy", "critic_loss", "actor_loss", "q"} <= set(progress[0])
    assert "noise_sigma" not in json.loads((run / "config.json").read_text())["agent"]   # SAC has no noise
    assert float(progress[-1]["alpha"]) < 0.5
    assert float(progress[-1]["eval_mean"]) > -800, progress[-1]
    policy = tinyrl.load_policy(run)
    assert policy.meta["head"] == "squashed_gaussian"
    obs = np.array([1.0, 0.0, 0.5], np.float32)
    # the policy file's greedy action is the live agent's tanh(μ(s)), rescaled to [−2, 2]
    config = json.loads((run / "config.json").read_text())
    _, agent = build(RunConfig(**config["run"]), config["agent"])
    arrays, _ = load_npz(run / "checkpoint.npz")
    agent.load_state_dict(arrays)
    np.testing.assert_allclose(policy(obs), 2.0 * agent.act_greedy(obs), rtol=1e-5)


GOAL_SMALL = {"hidden": [64, 64], "start_steps": 500, "batch_size": 128}


def test_td3_with_her_learns_fetch_reach_and_reports_success(tmp_path, capsys):
    """HER on by default for a goal environment: 2,500 steps take the greedy success rate from the
    0.02 a zero action gets to far above it; eval --json reports success_rate beside mean."""
    run = new_run("td3", "FetchReach-v4", tmp_path / "run", seed=0, agent_overrides=GOAL_SMALL,
                  run_overrides={"steps": 2500, "eval_every": 2500, "eval_episodes": 20, "log_every": 500})
    train(run, progress=False)
    progress = rows(run / "progress.csv")
    assert float(progress[-1]["eval_success"]) >= 0.5, progress[-1]
    assert rows(run / "episodes.csv")[0]["success"] in ("0.0", "1.0")
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "10", "--seed", "100", "--json"]) == 0
    line = json.loads(capsys.readouterr().out)
    assert line["success_rate"] >= 0.5 and "mean" in line
    policy = tinyrl.load_policy(run)
    assert policy.meta["normalized"] and policy.meta["layout"] == {"observation": 10, "achieved_goal": 3,
                                                                   "desired_goal": 3}
    env = make_env("FetchReach-v4")
    obs, _ = env.reset(seed=3)
    assert policy(obs).shape == (4,)
    with pytest.raises(TinyRLError, match="dict observation"):
        policy(obs["observation"])
    arrays, _ = load_npz(run / "checkpoint.npz")
    assert "buffer/normalizer/sum" in arrays and "buffer/episode_len" in arrays


def test_her_none_and_resume_of_a_goal_run(tmp_path):
    """--her none: a plain (normalised) replay buffer on the flattened dict; a goal run resumes."""
    assert main(["train", "sac", "--env", "FetchReach-v4", "--her", "none", "--out", str(tmp_path / "run"),
                 "--steps", "300", "--no-progress", "--set", "hidden=[16,16]", "--set", "start_steps=200",
                 "--set", "batch_size=32", "--checkpoint-every", "200", "--eval-every", "300",
                 "--eval-episodes", "1"]) == 0
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert config["run"]["her"] == "none" and "her" not in config["agent"]
    arrays, state = load_npz(tmp_path / "run" / "checkpoint.npz")
    assert "buffer/next_obs" in arrays and arrays["buffer/obs"].shape[1] == 13          # concat(o, g)
    assert main(["train", "--resume", str(tmp_path / "run"), "--steps", "400", "--no-progress"]) == 0
    _, state = load_npz(tmp_path / "run" / "checkpoint.npz")
    assert state["step"] == 400


# ---- config.json files from before the replay buffer's settings became run settings -----------------
def test_an_old_config_json_is_migrated_on_read_buffer_settings_to_run():
    """Every results/ config.json keeps buffer_size, her, her_k and normalize_obs under "agent" (written
    before they were run settings): read, they sit under "run" with the same values, and the config
    builds the same agent settings (the committed SAC walker: buffer 300,000)."""
    from pathlib import Path

    from tinyrl.agents import AGENTS
    from tinyrl.train import BUFFER_SETTINGS, migrate_config, read_config

    folder = Path(__file__).resolve().parent.parent / "results" / "sac-BipedalWalker-v3"
    old = json.loads((folder / "config.json").read_text())
    assert all(key in old["agent"] and key not in old["run"] for key in BUFFER_SETTINGS)     # the old layout
    config = read_config(folder)
    assert config == migrate_config(old)
    assert {key: config["run"][key] for key in BUFFER_SETTINGS} == {key: old["agent"][key] for key in BUFFER_SETTINGS}
    assert config["run"]["buffer_size"] == 300_000 and not set(BUFFER_SETTINGS) & set(config["agent"])
    assert config["agent"] == {k: v for k, v in old["agent"].items() if k not in BUFFER_SETTINGS}
    # the environment became a spec: the bare id and the run's reward_min (null here) form it
    assert config["run"]["env"] == {"id": old["run"]["env"], "kwargs": {}, "reward_min": old["run"].get("reward_min")}
    assert {k: v for k, v in config["run"].items() if k not in (*BUFFER_SETTINGS, "env")} == {
        k: v for k, v in old["run"].items() if k not in ("env", "reward_min")}
    run = RunConfig.from_dict(config["run"])
    AGENTS["sac"][1].from_dict(config["agent"])
    assert (run.buffer_size, run.her, run.her_k, run.normalize_obs) == (300_000, "future", 4, None)
    assert migrate_config(config) == config                                    # today's layout: unchanged


def test_an_old_run_resumes_unchanged(tmp_path, capsys):
    """A run whose config.json has the old layout (the buffer settings under "agent") resumes as it was:
    the same buffer, no change recorded or reported, and its config.json is left as it is."""
    from tinyrl.train import BUFFER_SETTINGS

    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides=SMALL | {"start_steps": 100},
                  run_overrides={"steps": 400, "eval_every": 200, "eval_episodes": 1, "checkpoint_every": 200,
                                 "buffer_size": 5_000})
    config = json.loads((run / "config.json").read_text())
    for key in BUFFER_SETTINGS:
        config["agent"][key] = config["run"].pop(key)
    spec = config["run"].pop("env")                       # and the environment a bare id, as before EnvSpec
    config["run"]["env"], config["run"]["reward_min"] = spec["id"], spec["reward_min"]
    (run / "config.json").write_text(json.dumps(config, indent=2) + "\n")
    old_text = (run / "config.json").read_text()
    train(run, steps=200, progress=False)
    capsys.readouterr()
    summary = train(run, progress=False)
    assert summary["step"] == 400 and not summary["stopped"]
    assert "resuming" not in capsys.readouterr().err
    assert (run / "config.json").read_text() == old_text
    from tinyrl.train import load_agent

    agent, env, _ = load_agent(run)
    env.close()
    assert agent.buffer.obs.shape[0] == 5_000                  # the run's buffer_size, read from "agent"


def test_a_buffer_setting_given_as_an_agent_one_names_the_run_flag(tmp_path):
    from tinyrl.train import BUFFER_SETTINGS

    for key in BUFFER_SETTINGS:
        with pytest.raises(TinyRLError, match=f"--run-set {key}="):
            new_run("td3", "Pendulum-v1", tmp_path / key, agent_overrides={key: 1000})
        assert not (tmp_path / key).exists()


def test_the_environment_spec_is_recorded_and_the_preset_floor_can_be_turned_off(tmp_path):
    """config.json records the run's environment spec; the walker preset's training-only floor is in it,
    --env-set (env_overrides) changes it, and a spec field given as a run setting names the right flag."""
    walker = new_run("td3", "BipedalWalker-v3", tmp_path / "walker")
    assert json.loads((walker / "config.json").read_text())["run"]["env"] == {
        "id": "BipedalWalker-v3", "kwargs": {}, "reward_min": -10.0,
        "pixels": False, "frame_size": 84, "grayscale": True, "frame_stack": 3,
        "crop": None, "action_repeat": 1}                                          # every field, defaults too
    unshaped = new_run("td3", "BipedalWalker-v3", tmp_path / "unshaped", env_overrides={"reward_min": None})
    assert json.loads((unshaped / "config.json").read_text())["run"]["env"]["reward_min"] is None
    with pytest.raises(TinyRLError, match="--env-set reward_min="):
        new_run("td3", "BipedalWalker-v3", tmp_path / "wrong", run_overrides={"reward_min": -10})
    with pytest.raises(TinyRLError, match="reward_min"):
        new_run("td3", "Pendulum-v1", tmp_path / "bad", env_overrides={"reward_min": "low"})
    assert not (tmp_path / "wrong").exists() and not (tmp_path / "bad").exists()
