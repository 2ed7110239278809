"""Sweeps: many seeds and settings as run folders, in parallel processes, resumable; a crash, a kill or a
locked run folder loses no other run; the random baseline; the sweep's plot and table with the right
band; snapshot evaluation. Every training run here is a tiny Pendulum run (8-8 networks, a few hundred
steps, about a second)."""

import csv
import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tinyrl import sweep as sweep_module
from tinyrl.agents import AGENTS
from tinyrl.cli import main
from tinyrl.envs import make_env
from tinyrl.evaluate import eval_policy_path
from tinyrl.sweep import checkpoint_step, create_sweep, parse_grid, parse_seeds, run_sweep
from tinyrl.train import progress_columns
from tinyrl.train.folder import RunLock

TINY = ["--set", "hidden=[8,8]", "--set", "start_steps=100", "--set", "batch_size=32",
        "--run-set", "eval_every=100", "--run-set", "eval_episodes=1", "--run-set", "log_every=100"]
TINY_AGENT = {"hidden": [8, 8], "start_steps": 100, "batch_size": 32}
TINY_RUN = {"steps": 300, "eval_every": 100, "eval_episodes": 1, "log_every": 100}


def steps_of(csv_path):
    with open(csv_path, newline="") as f:
        return [int(r["step"]) for r in csv.DictReader(f)]


def status(sweep_dir):
    return json.loads((sweep_dir / "status.json").read_text())["runs"]


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """A finished sweep: 2 settings (tau) × 2 seeds of 300 steps; -> (folder, the sweep's stderr)."""
    out = tmp_path_factory.mktemp("sweep") / "sw"
    result = subprocess.run([sys.executable, "-m", "tinyrl.cli", "sweep", "td3", "--env", "Pendulum-v1", "--seeds",
                             "0-1", "--grid", "tau=0.005,0.02", "--steps", "300", *TINY, "--out", str(out)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return out, result.stderr


def test_sweep_makes_a_run_folder_per_setting_and_seed(tiny_sweep):
    out, err = tiny_sweep
    spec = json.loads((out / "sweep.json").read_text())
    assert spec["seeds"] == [0, 1] and spec["grid"] == {"tau": [0.005, 0.02]}
    assert [s["name"] for s in spec["settings"]] == ["tau=0.005", "tau=0.02"]
    for name, tau in (("tau=0.005", 0.005), ("tau=0.02", 0.02)):
        for seed in (0, 1):
            run = out / name / f"s{seed}"
            config = json.loads((run / "config.json").read_text())
            assert config["agent"]["tau"] == tau and config["agent"]["hidden"] == [8, 8]
            assert config["run"]["seed"] == seed and config["run"]["steps"] == 300
            assert checkpoint_step(run) == 300
            assert steps_of(run / "progress.csv") == [100, 200, 300]
            assert sorted(p.name for p in (run / "snapshots").iterdir()) == [
                "policy-00000100.npz", "policy-00000200.npz", "policy-00000300.npz"]
            assert "train --resume" in (run / "train.log").read_text()
    assert {r["state"] for r in status(out).values()} == {"done"}
    # one progress line for the whole sweep, ending with every run done and all env steps summed
    assert "4/4 runs done, 0 running, 0 failed · 1,200/1,200 env steps (100 %)" in err.splitlines()[-1]
    # the seeds differ, the settings of one seed start alike (same seed) and then part
    s0, s1 = (np.loadtxt(out / "tau=0.005" / f"s{s}" / "episodes.csv", delimiter=",", skiprows=1) for s in (0, 1))
    assert not np.array_equal(s0, s1)


def test_resume_skips_runs_that_are_done(tiny_sweep, capsys):
    out, _ = tiny_sweep
    mtimes = {p: p.stat().st_mtime_ns for p in out.glob("*/s*/checkpoint.npz")}
    assert main(["sweep", "--resume", str(out)]) == 0
    err = capsys.readouterr().err
    assert "4 of 4 runs already done, skipped" in err and "0 runs to train" in err
    assert {p: p.stat().st_mtime_ns for p in out.glob("*/s*/checkpoint.npz")} == mtimes


def test_each_run_gets_one_blas_thread():
    env = sweep_module.child_environment()
    assert all(env[k] == "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"))
    assert sweep_module.train_command("R")[1:] == ["-m", "tinyrl.cli", "train", "--resume", "R", "--no-progress"]


def test_a_killed_worker_loses_no_other_run_and_resume_finishes_it(tmp_path, capsys):
    """kill -9 of one run's process mid-run: the other run finishes, the sweep names the killed run and
    exits 1; --resume continues the killed run from its checkpoint, with no gap or repeat in its log."""
    out = tmp_path / "sw"
    cmd = [sys.executable, "-m", "tinyrl.cli", "sweep", "td3", "--env", "Pendulum-v1", "--seeds", "0-1", "--steps",
           "2000", *TINY, "--run-set", "checkpoint_every=500", "--run-set", "eval_every=500", "--out", str(out)]
    sweep = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    victim = out / "default" / "s0"
    deadline = time.time() + 60
    while time.time() < deadline and not (victim.exists() and (checkpoint_step(victim) or 0) >= 500):
        time.sleep(0.05)
    pid = status(out)["default/s0"]["pid"]
    assert checkpoint_step(victim) < 2000, "the run finished before it could be killed"
    os.kill(pid, signal.SIGKILL)
    _, err = sweep.communicate(timeout=120)
    assert sweep.returncode == 1, err
    assert "default/s0: killed by signal 9 (SIGKILL)" in err and "tinyrl sweep --resume" in err
    assert status(out)["default/s0"]["state"] == "failed" and status(out)["default/s1"]["state"] == "done"
    assert checkpoint_step(out / "default" / "s1") == 2000
    assert 500 <= checkpoint_step(victim) < 2000
    capsys.readouterr()
    assert main(["sweep", "--resume", str(out), "--workers", "1"]) == 0
    assert "1 of 2 runs already done, skipped" in capsys.readouterr().err
    assert checkpoint_step(victim) == 2000
    assert steps_of(victim / "progress.csv") == list(range(100, 2001, 100))    # no gap, no duplicate


def test_sigterm_to_the_sweep_checkpoints_every_running_run(tmp_path):
    out = tmp_path / "sw"
    cmd = [sys.executable, "-m", "tinyrl.cli", "sweep", "td3", "--env", "Pendulum-v1", "--seeds", "0", "--steps",
           "100000", *TINY, "--run-set", "eval_every=50000", "--out", str(out)]
    sweep = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    run = out / "default" / "s0"
    deadline = time.time() + 60
    while time.time() < deadline and not ((run / "progress.csv").exists() and len(steps_of(run / "progress.csv")) >= 2):
        time.sleep(0.05)
    sweep.send_signal(signal.SIGTERM)
    _, err = sweep.communicate(timeout=60)
    assert sweep.returncode == 130, err
    assert 200 <= checkpoint_step(run) < 100000
    assert status(out)["default/s0"]["state"] == "stopped" and "tinyrl sweep --resume" in err


def test_a_locked_run_is_reported_and_left_alone(tmp_path, capsys):
    """A run another process trains in (its RUN/.lock held) is not started: the sweep says so and exits 1,
    the other runs go on; once the lock is free, --resume trains it. A second sweep process on the same
    folder is refused at once."""
    out = create_sweep("td3", "Pendulum-v1", tmp_path / "sw", [0, 1], agent=TINY_AGENT, run=TINY_RUN)
    locked, free = out / "default" / "s0", out / "default" / "s1"
    header = ",".join(progress_columns(AGENTS["td3"][0], goal_env=False))
    width = header.count(",") + 1
    (free / "progress.csv").write_text(header + "\n" + "100" + "," * (width - 1) + "\n")   # killed before a checkpoint
    with RunLock(locked):
        assert main(["sweep", "--resume", str(out)]) == 1
        err = capsys.readouterr().err
        assert f"default/s0: another tinyrl process is training in {locked}" in err
        assert status(out)["default/s0"]["state"] == "locked"
        assert not (locked / "train.log").exists()                            # never started
        assert checkpoint_step(free) == 300
        assert steps_of(free / "progress.csv") == [100, 200, 300]            # the lost row was dropped
        lines = (free / "progress.csv").read_text().splitlines()
        assert lines[0] == header and all(line.count(",") == width - 1 for line in lines)
    with open(out / ".lock", "a+") as sweep_lock:                             # another sweep is running here
        fcntl.flock(sweep_lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert main(["sweep", "--resume", str(out)]) == 2
        assert "another tinyrl sweep is running in" in capsys.readouterr().err
    summary = run_sweep(out, workers=2, progress=False)
    assert summary["failed"] == {} and summary["skipped"] == ["default/s1"]
    assert checkpoint_step(locked) == 300


def test_seed_and_grid_parsing():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0,3,7") == [0, 3, 7] and parse_seeds("0-1,10-11") == [0, 1, 10, 11]
    assert parse_grid(["hidden=[8,8],[16,16]", "tau=0.005,0.01", "noise=ou,gaussian"]) == {
        "hidden": [[8, 8], [16, 16]], "tau": [0.005, 0.01], "noise": ["ou", "gaussian"]}


@pytest.mark.parametrize("argv,message", [
    (["--seeds", "5-2"], "the range 5-2 runs backwards"),
    (["--seeds", "a-b"], "expected seeds such as 0-9"),
    (["--seeds", "0-2,2"], "more than once"),
    (["--seeds", "0-1", "--grid", "learning_rate=1,2"], "--grid learning_rate: unknown setting for td3"),
    (["--seeds", "0-1", "--grid", "actor_lr=fast,slow"], 'actor_lr="fast": actor_lr takes a number'),
    (["--seeds", "0-1", "--grid", "hidden=8,16"], "hidden takes a list of layer widths"),
    (["--seeds", "0-1", "--grid", "eval_every=1.5,2"], "eval_every takes an integer"),
    (["--seeds", "0-1", "--grid", "noise=ou,fancy"], '--grid noise="fancy": noise takes one of'),
    (["--seeds", "0-1", "--grid", "tau=0.005,2"], "--grid tau=2: tau takes a number in (0, 1]"),     # a range
    (["--seeds", "0-1", "--run-set", "buffer_size=100", "--grid", "batch_size=32,512"],               # two fields
     "setting batch_size=512: invalid setting batch_size = 512: a minibatch cannot be larger than the replay"),
    (["--seeds", "0-1", "--set", "batch_size=512", "--run-set", "buffer_size=100"], "a minibatch cannot be larger"),
    (["--seeds", "0-1", "--set", "hidden=[8]", "--grid", "critic_action_layer=0,2"], "Linear layers are 0..1"),
    (["--seeds", "0-1", "--grid", "buffer_size=1000,1000000000000000"], "more than this machine's"),  # building
    (["--seeds", "0-1", "--env", "NoSuchEnv-v0"], "NoSuchEnv-v0"),                    # the environment
    (["--seeds", "0-1", "--grid", "seed=1,2"], "a sweep sets seed itself"),
    (["--seeds", "0-1", "--set", "steps=10"], "a run setting: use --run-set"),
    (["--seeds", "0-1", "--grid", "tau"], "--grid expects key=value1,value2"),
    (["--seeds", "0-1", "--workers", "0"], "--workers must be at least 1"),
    ([], "needs ALGO, --env and --seeds"),
])
def test_bad_sweep_input_is_one_line_and_makes_no_folder(tmp_path, capsys, argv, message):
    code = main(["sweep", "td3", "--env", "Pendulum-v1", *argv, "--out", str(tmp_path / "sw"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "sw").exists()


def test_missing_or_wrong_sweep_folders_are_clear_errors(tmp_path, capsys, tiny_sweep):
    for argv, message in ((["sweep", "--resume", str(tmp_path / "nowhere")], "no sweep folder at"),
                          (["sweep", "--resume", str(tmp_path)], "is not a sweep folder (no sweep.json)"),
                          (["sweep", "--resume", str(tiny_sweep[0]), "--seeds", "3"], "drop --seeds"),
                          (["sweep-eval", str(tmp_path / "nowhere"), "--threshold", "0"], "no sweep folder at"),
                          (["plot", str(tiny_sweep[0]), "--baseline", str(tmp_path / "b.json")], "no baseline file"),
                          (["sweep", "td3", "--env", "Pendulum-v1", "--seeds", "0", "--out", str(tiny_sweep[0])],
                           "already holds a sweep")):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err, err


def test_ray_is_imported_only_on_its_path(monkeypatch):
    code = "import sys, tinyrl.cli, tinyrl.sweep, tinyrl.plot; assert 'ray' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
    from tinyrl.errors import TinyRLError
    from tinyrl.sweep import require_ray

    monkeypatch.setitem(sys.modules, "ray", None)                           # as if Ray were not installed
    with pytest.raises(TinyRLError, match=r'pip install -e "\.\[ray\]"'):
        require_ray()


def test_sweep_as_ray_tasks(tmp_path):
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install -e \".[ray]\"); the --ray path "
                                            "is untested here")
    out = create_sweep("td3", "Pendulum-v1", tmp_path / "sw", [0, 1], agent=TINY_AGENT, run=TINY_RUN)
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        summary = run_sweep(out, ray="local", progress=False)               # uses the instance started here
    finally:
        ray.shutdown()
    assert summary["failed"] == {} and summary["done"] == ["default/s0", "default/s1"]
    for seed in (0, 1):
        run = out / "default" / f"s{seed}"
        assert checkpoint_step(run) == 300 and steps_of(run / "progress.csv") == [100, 200, 300]


# ----------------------------------------------------------------------------------------------------
# The random baseline, the sweep's plot and table, snapshot evaluation
# ----------------------------------------------------------------------------------------------------
def test_baseline_is_a_seeded_uniform_random_policy(tmp_path, capsys):
    path = tmp_path / "baseline.json"
    assert main(["baseline", "--env", "Pendulum-v1", "--episodes", "3", "--seed", "5", "--out", str(path)]) == 0
    assert "Pendulum-v1: uniform random policy, 3 episodes, seed 5: mean" in capsys.readouterr().out
    saved = json.loads(path.read_text())
    # the same thing written out: the action sampler seeded with 5, episode i reset with seed 5 + i
    env = make_env("Pendulum-v1")
    env.action_space.seed(5)
    returns = []
    for i in range(3):
        env.reset(seed=5 + i)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            total, done = total + float(reward), terminated or truncated
        returns.append(total)
    mean = sum(returns) / 3
    std = math.sqrt(sum((r - mean) ** 2 for r in returns) / 3)              # over episodes, as tinyrl eval
    np.testing.assert_allclose(saved["returns"], returns, atol=1e-3)
    assert saved["mean"] == pytest.approx(mean) and saved["std"] == pytest.approx(std)
    assert (saved["min"], saved["max"]) == (pytest.approx(min(returns)), pytest.approx(max(returns)))
    assert saved["policy"] == "uniform random" and saved["seed"] == 5 and saved["episodes"] == 3
    assert main(["baseline", "--env", "Pendulum-v1", "--episodes", "3", "--seed", "5", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mean"] == pytest.approx(mean)


def test_zero_action_baseline_is_the_zero_action_every_step(tmp_path, capsys):
    """--policy zero sends np.zeros every step (Pendulum: no torque, so each episode's return depends
    on its start only)."""
    path = tmp_path / "zero.json"
    assert main(["baseline", "--env", "Pendulum-v1", "--policy", "zero", "--episodes", "2", "--seed", "3",
                 "--out", str(path)]) == 0
    assert "Pendulum-v1: zero action policy, 2 episodes, seed 3: mean" in capsys.readouterr().out
    saved = json.loads(path.read_text())
    env = make_env("Pendulum-v1")
    returns = []
    for i in range(2):
        env.reset(seed=3 + i)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(np.zeros(1, np.float32))
            total, done = total + float(reward), terminated or truncated
        returns.append(total)
    np.testing.assert_allclose(saved["returns"], returns, atol=1e-3)
    assert saved["policy"] == "zero action"


def write_fake_sweep(root, curves, steps=30):
    """A sweep folder with hand-written progress.csv files: {setting: [values at steps 10, 20, 30 per seed]}."""
    n_seeds = max(len(v) for v in curves.values())
    spec = {"algo": "td3", "env": "Pendulum-v1", "seeds": list(range(n_seeds)), "preset": True, "agent": {},
            "run": {}, "grid": {}, "settings": [{"name": name, "agent": {}, "run": {}} for name in curves]}
    root.mkdir()
    (root / "sweep.json").write_text(json.dumps(spec))
    for name, per_seed in curves.items():
        for seed in range(n_seeds):
            run = root / name / f"s{seed}"
            run.mkdir(parents=True)
            (run / "config.json").write_text(json.dumps({"run": {"steps": steps}, "agent": {}}))
            if seed < len(per_seed):
                rows = "".join(f"{10 * (i + 1)},{v}\n" for i, v in enumerate(per_seed[seed]))
                (run / "progress.csv").write_text("step,eval_mean\n" + rows)
    return root


def test_plot_of_a_sweep_draws_a_t_band_per_setting_and_the_baseline(tmp_path):
    """Setting "a", 5 seeds; "b", 2 seeds; the band at each step is x̄ ± t_{0.975, n−1} · s / √n, with the
    numbers worked out here, not by tinyrl.stats."""
    import matplotlib.pyplot as plt
    from matplotlib.colors import to_rgb

    from tinyrl.plot import draw_sweep, plot_runs

    a = [[0, 1, 1], [0, 2, 2], [1, 3, 3], [1, 4, 4], [2, 6, 5]]
    b = [[0, 0, 0], [2, 2, 2]]
    sweep = write_fake_sweep(tmp_path / "sw", {"a": a, "b": b})
    (sweep / "baseline.json").write_text(json.dumps({"mean": -83.3, "std": 1.0, "episodes": 100, "seed": 0}))
    fig = draw_sweep(sweep, threshold=4)
    ax = fig.axes[0]
    # a at step 10: x = 0, 0, 1, 1, 2, x̄ = 0.8, squares .64 + .64 + .04 + .04 + 1.44 = 2.8, s² = 0.7, SE = √0.14
    # a at step 20: x = 1, 2, 3, 4, 6, x̄ = 3.2, squares 4.84 + 1.44 + .04 + .64 + 7.84 = 14.8, s² = 3.7, SE = √0.74
    # a at step 30: x = 1, 2, 3, 4, 5, x̄ = 3, s² = 10 / 4 = 2.5, SE = √0.5;   t_{0.975, 4} = 2.776
    # b: x = 0, 2 at every step, x̄ = 1, s = √2, SE = 1;   t_{0.975, 1} = 12.706
    expected = {"a": ([0.8, 3.2, 3.0], 2.776 * np.sqrt([0.14, 0.74, 0.5])), "b": ([1, 1, 1], [12.706] * 3)}
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "a: mean of 5 seeds" in labels and "95 % CI, Student t, n = 5" in labels
    assert "b: mean of 2 seeds" in labels and "95 % CI, Student t, n = 2" in labels
    assert "uniform random policy: -83.3" in labels and "threshold 4" in labels
    means = {line.get_label().split(":")[0]: line for line in ax.lines if "mean of" in line.get_label()}
    bands = dict(zip(["a", "b"], ax.collections))
    for name, (mean, half) in expected.items():
        np.testing.assert_allclose(means[name].get_ydata(), mean, rtol=1e-12)
        v = bands[name].get_paths()[0].vertices
        lower = [v[v[:, 0] == x, 1].min() for x in (10, 20, 30)]
        upper = [v[v[:, 0] == x, 1].max() for x in (10, 20, 30)]
        np.testing.assert_allclose(lower, np.array(mean) - half, atol=2e-3)    # 2.776, 12.706: 3 decimals
        np.testing.assert_allclose(upper, np.array(mean) + half, atol=2e-3)
        assert np.allclose(bands[name].get_facecolor()[0][:3], to_rgb(means[name].get_color()))
    assert means["a"].get_color() != means["b"].get_color(), "one colour per setting"
    base = [line for line in ax.lines if line.get_label().startswith("uniform random")][0]
    assert list(base.get_ydata()) == [-83.3, -83.3]
    thin = [line for line in ax.lines if line.get_label().startswith("_")]   # each seed as a thin line
    assert len(thin) == 7 and all(line.get_linewidth() < means["a"].get_linewidth() for line in thin)
    plt.close(fig)
    assert plot_runs([sweep], tmp_path / "c.png").is_file()                 # plot_runs takes a sweep folder too


def test_sweep_table_final_best_threshold_and_interval(tmp_path, capsys):
    a = [[0, 1, 1], [0, 2, 2], [1, 3, 3], [1, 4, 4], [2, 6, 5]]
    sweep = write_fake_sweep(tmp_path / "sw", {"a": a, "b": [[0, 0, 0]]}, steps=30)
    (sweep / "baseline.json").write_text(json.dumps({"mean": -83.3, "std": 1.0, "episodes": 100, "seed": 0}))
    assert main(["plot", str(sweep), "--threshold", "4"]) == 0
    printed = capsys.readouterr().out
    assert (sweep / "curve.png").is_file()
    summary = json.loads((sweep / "summary.json").read_text())
    sa, sb = summary["settings"]
    assert [row["final"] for row in sa["seeds"]] == [1, 2, 3, 4, 5]
    assert [row["best"] for row in sa["seeds"]] == [1, 2, 3, 4, 6]
    assert [row["best_step"] for row in sa["seeds"]] == [20, 20, 20, 20, 20]
    assert [row["first_step_reaching"] for row in sa["seeds"]] == [None, None, None, 20, 20]
    assert sa["reached"] == {"count": 2, "of": 5, "fraction": 0.4}
    # final: x̄ = 3, SE = √0.5, half-width 2.776 · √0.5; best: x̄ = 3.2, SE = √0.74, half-width 2.776 · √0.74
    assert sa["final"]["mean"] == 3 and sa["final"]["half_width"] == pytest.approx(2.776 * math.sqrt(0.5), abs=4e-4)
    assert sa["best"]["mean"] == pytest.approx(3.2) and sa["best"]["half_width"] == pytest.approx(
        2.776 * math.sqrt(0.74), abs=5e-4)
    assert sa["final"]["label"] == "95 % CI, Student t, n = 5"
    # "b" has one evaluated seed (of 5): no interval, and the seeds without evaluations are listed
    assert sb["n"] == 1 and sb["final"]["half_width"] is None and sb["reached"] == {"count": 0, "of": 5, "fraction": 0}
    assert [row["evaluated"] for row in sb["seeds"]] == [True, False, False, False, False]
    assert summary["baseline"]["mean"] == -83.3
    table = (sweep / "summary.md").read_text()
    assert table in printed
    assert "| a | 4 | 5.000 (30) | 6.000 (20) | 20 |" in table
    # 2.7764 · √0.5 = 1.963 and 2.7764 · √0.74 = 2.388
    assert ("| a | 5 | 3.000 ± 1.963 [1.037, 4.963] | 3.200 ± 2.388 [0.812, 5.588] | 95 % CI, Student t, n = 5 "
            "| 2/5 (40 %) |") in table
    assert "| b | 1 | no evaluation yet |" in table and "Uniform random policy on Pendulum-v1: -83.3" in table
    assert main(["plot", str(sweep / "a" / "s0"), str(sweep / "a" / "s1"), "--threshold", "4"]) == 2   # runs: no


def test_sweep_eval_finds_the_first_snapshot_that_reaches_the_threshold(tiny_sweep, capsys):
    """Snapshots are evaluated in step order and the search stops at the first that reaches the
    threshold: a threshold every policy reaches stops at step 100; one none reaches evaluates all three."""
    out, _ = tiny_sweep
    assert main(["sweep-eval", str(out), "--threshold=-1e9", "--episodes", "2"]) == 0
    record = json.loads((out / "snapshot_eval.json").read_text())
    assert record["episodes"] == 2 and record["seed"] == 100
    assert {name: (r["first_step"], len(r["evaluated"])) for name, r in record["runs"].items()} == {
        name: (100, 1) for name in ("tau=0.005/s0", "tau=0.02/s0", "tau=0.005/s1", "tau=0.02/s1")}
    capsys.readouterr()
    assert main(["sweep-eval", str(out), "--threshold", "1000000000", "--episodes", "2"]) == 0
    assert "never reaches 1e+09 (3 of 3 snapshots evaluated, 2 episodes each)" in capsys.readouterr().err
    record = json.loads((out / "snapshot_eval.json").read_text())
    run = record["runs"]["tau=0.02/s1"]
    assert run["first_step"] is None and [e["step"] for e in run["evaluated"]] == [100, 200, 300]
    # each figure is the mean of a 2-episode evaluation of that snapshot on episodes seeded 100, 101
    result, _ = eval_policy_path(out / "tau=0.02" / "s1" / "snapshots" / "policy-00000200.npz", "Pendulum-v1", 2, 100)
    assert run["evaluated"][1]["mean"] == pytest.approx(float(result.returns.mean()), abs=1e-3)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["snapshot_eval"] == {"threshold": 1e9, "episodes": 2, "seed": 100}
    assert all(row["snapshot_first_step"] is None for s in summary["settings"] for row in s["seeds"])
    assert all(s["snapshot_reached"] == {"count": 0, "of": 2, "fraction": 0} for s in summary["settings"])
    assert "first snapshot ≥ 1e+09 (2 episodes)" in (out / "summary.md").read_text()


def test_sweep_eval_max_return_stops_hopeless_snapshots_with_the_same_answer(tiny_sweep, capsys):
    """Pendulum's rewards are ≤ 0, so 0 bounds an episode's return. With --max-return 0 a snapshot stops
    as soon as its sum so far, over all n episodes, is below the threshold; the first passing step is the
    one a full evaluation finds, and every figure is the mean of the episodes it did run."""
    out, _ = tiny_sweep
    first = {}
    for bound in ([], ["--max-return", "0"]):
        capsys.readouterr()
        assert main(["sweep-eval", str(out), "--threshold=-1100", "--episodes", "4", *bound]) == 0
        record = json.loads((out / "snapshot_eval.json").read_text())
        first[bool(bound)] = {name: r["first_step"] for name, r in record["runs"].items()}
        (out / "snapshot_eval.json").unlink()                  # force a new evaluation next time
    assert first[True] == first[False]
    assert {r["max_return"] for r in record["runs"].values()} == {0}
    counts = [e["episodes"] for r in record["runs"].values() for e in r["evaluated"]]
    assert min(counts) < 4, "no evaluation stopped early: the test's threshold no longer separates the snapshots"
    for r in record["runs"].values():
        for e in r["evaluated"]:
            policy = out / r["setting"] / f"s{r['seed']}" / "snapshots" / f"policy-{e['step']:08d}.npz"
            result, _ = eval_policy_path(policy, "Pendulum-v1", e["episodes"], 100)
            assert e["mean"] == pytest.approx(float(result.returns.mean()), abs=1e-3)
            if e["episodes"] < 4:          # stopped at the first episode after which even 0s cannot pass
                assert result.returns.sum() / 4 < -1100 <= result.returns[:-1].sum() / 4
    assert "stopped early, unable to pass" in capsys.readouterr().err
    # a bound that an episode exceeds is wrong; one below the threshold could pass nothing: both errors
    for bound, message in (("-2900", "is not an upper bound"), ("-3100", "at or above the threshold")):
        assert main(["sweep-eval", str(out), "--threshold=-3000", "--episodes", "2", "--max-return", bound]) == 2
        assert message in capsys.readouterr().err


def test_seeds_still_training_are_shown_but_not_counted(tmp_path):
    """A seed whose curve stops before its run's steps is not a sample of the final return: the table
    leaves it out of n and of the interval (and says so), the plot draws it dashed, outside the band."""
    import matplotlib.pyplot as plt

    from tinyrl.plot import draw_sweep

    sweep = write_fake_sweep(tmp_path / "sw", {"a": [[0, 1, 1], [0, 2, 3], [5, 9]]})     # seed 2 stopped at 20
    summary = sweep_module.summarize_sweep(sweep)
    entry = summary["settings"][0]
    assert (entry["n"], entry["unfinished"]) == (2, 1)
    assert entry["final"]["mean"] == pytest.approx(2.0)                 # (1 + 3) / 2: seed 2's 9 left out
    assert [row["finished"] for row in entry["seeds"]] == [True, True, False]
    assert "| a | 2 (1 unfinished, not counted) |" in sweep_module.summary_markdown(summary)
    fig = draw_sweep(sweep)
    dashed = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "--" and len(ln.get_xdata())]
    assert len(dashed) == 1 and list(dashed[0].get_ydata()) == [5, 9]
    mean_line = next(ln for ln in fig.axes[0].lines if ln.get_label() == "a: mean of 2 seeds")
    np.testing.assert_allclose(mean_line.get_ydata(), [0, 1.5, 2])
    assert "a: 1 unfinished, not in the mean" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    plt.close(fig)


def test_an_old_sweep_json_is_migrated_and_its_missing_runs_made_as_before(tmp_path):
    """A sweep.json written before the environment spec and the run-level buffer settings (as the
    committed reward-min-10 sweep is): read, reward_min sits in the environment part and buffer_size in
    the run part, and a run folder made from it again gets those settings."""
    from pathlib import Path

    from tinyrl.sweep import load_sweep, make_run_folders

    results = Path(__file__).resolve().parent.parent / "results"
    committed = load_sweep(results / "sweep-td3-BipedalWalker-v3-reward-min-10")
    assert committed["env_set"] == {"reward_min": -10} and "reward_min" not in committed["run"]
    assert all(s["env"] == {"reward_min": -10} and "reward_min" not in s["run"] for s in committed["settings"])

    out = create_sweep("td3", "Pendulum-v1", tmp_path / "sw", [0, 1], agent=TINY_AGENT, run=TINY_RUN,
                       env={"reward_min": -1.0})
    spec = json.loads((out / "sweep.json").read_text())
    for part in (spec, *spec["settings"]):                 # back to the old layout, by hand
        part["agent"] = {**part["agent"], "buffer_size": 5_000}
        part["run"] = {**part["run"], "reward_min": -1.0}
        part.pop("env_set" if part is spec else "env")
    (out / "sweep.json").write_text(json.dumps(spec))
    config_before = (out / "default" / "s0" / "config.json").read_text()
    for name in os.listdir(out / "default" / "s1"):
        os.remove(out / "default" / "s1" / name)
    make_run_folders(out, load_sweep(out))
    remade = json.loads((out / "default" / "s1" / "config.json").read_text())
    assert remade["run"]["env"]["reward_min"] == -1.0 and remade["run"]["buffer_size"] == 5_000
    assert (out / "default" / "s0" / "config.json").read_text() == config_before      # left as it was


def test_a_grid_point_whose_warm_up_cannot_fit_is_refused_before_any_folder(tmp_path, capsys):
    out = tmp_path / "sw"
    code = main(["sweep", "td3", "--env", "Pendulum-v1", "--seeds", "0", "--steps", "50", "--set", "hidden=[8,8]",
                 "--grid", "start_steps=10,100", "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "start_steps=100" in lines[0] and "scaled" not in err, err
    assert not out.exists()


def test_grid_check_of_a_pixel_sweep_uses_the_pixel_preset():
    """The run folders get the pixel preset (batch 128 for TD3 on Pendulum-v1 from pixels); the grid check
    once used the state preset's batch of 256, and refused a 200-transition buffer the runs could use."""
    from tinyrl.errors import TinyRLError
    from tinyrl.sweep.grid import check_grid_points

    setting = {"name": "default", "agent": {}, "run": {"buffer_size": 200}, "env": {"pixels": True}}
    check_grid_points("td3", "Pendulum-v1", [setting], seed=0, use_preset=True)
    with pytest.raises(TinyRLError, match="batch_size = 256"):
        check_grid_points("td3", "Pendulum-v1", [{**setting, "env": {}}], seed=0, use_preset=True)
