"""Runs that survive bad input and failed writes: every setting checked with its range before a folder
exists, a one-line error (exit code 2, or 3 for divergence) instead of a traceback, no file of an
earlier run touched, nothing non-finite written, atomic rewrites, resume flags accepted or refused."""

import csv
import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import TINY, finished_tiny_run

from tinyrl.agents import AGENTS
from tinyrl.checkpoint import load_npz, save_npz
from tinyrl.cli import main
from tinyrl.errors import TinyRLError
from tinyrl.train import RunConfig, new_run, train
from tinyrl.train.logs import truncate_csv

PENDULUM = ["train", "td3", "--env", "Pendulum-v1", "--no-progress"]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """An earlier, finished run and the odd files the cases point at."""
    root = tmp_path_factory.mktemp("world")
    run = finished_tiny_run(root / "earlier")
    np.save(root / "array.npy", np.zeros(3))
    (root / "a_file").write_text("not a folder")
    orphan = root / "orphan"                       # run files, but no config.json
    orphan.mkdir()
    (orphan / "checkpoint.npz").write_bytes((run / "checkpoint.npz").read_bytes())
    arrays, meta = load_npz(run / "policy.npz")
    nan = {k: np.full_like(v, np.nan) if v.dtype.kind == "f" else v for k, v in arrays.items()}
    save_npz(root / "nan_policy.npz", nan, meta)
    two = dict(meta, sizes=[3, 8, 8, 2], act_dim=2, action_low=[-2.0, -2.0], action_high=[2.0, 2.0])
    wide = {**arrays, "actor/4.W": np.zeros((8, 2), np.float32), "actor/4.b": np.zeros(2, np.float32)}
    save_npz(root / "two_actions.npz", wide, two)
    for name, data in (("truncated", (run / "checkpoint.npz").read_bytes()[:5000]),
                       ("npy_checkpoint", (root / "array.npy").read_bytes())):
        d = root / name
        d.mkdir()
        (d / "config.json").write_text((run / "config.json").read_text())
        (d / "checkpoint.npz").write_bytes(data)
    other = new_run("td3", "Pendulum-v1", root / "mismatched", agent_overrides={**TINY, "hidden": [4, 4]},
                    run_overrides={"steps": 1000})
    (other / "checkpoint.npz").write_bytes((run / "checkpoint.npz").read_bytes())
    return root


def _files(folder):
    """Every file's bytes, but the empty lock files a resume attempt opens (tinyrl.train.folder.RunLock)."""
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
            and p.name != ".lock"}


# (argv, exit code, a piece of the message). {w}: the fixture's folder, {run}: the earlier run,
# {tmp}: this case's own empty folder, where a new run would go.
CASES = [
    # 4. settings: checked with their range when the run is made
    (PENDULUM + ["--set", "batch_size=0"], 2, "batch_size = 0: it must be an integer ≥ 1"),
    (PENDULUM + ["--set", "policy_delay=0"], 2, "policy_delay = 0"),
    (PENDULUM + ["--set", "actor_lr=fast"], 2, "actor_lr = 'fast': it must be a number > 0"),
    (PENDULUM + ["--eval-every", "0"], 2, "eval_every = 0"),
    (PENDULUM + ["--checkpoint-every", "0"], 2, "checkpoint_every = 0"),
    (PENDULUM + ["--run-set", "log_every=0"], 2, "log_every = 0"),
    (PENDULUM + ["--set", "critic_lr=-0.001"], 2, "critic_lr = -0.001"),
    (PENDULUM + ["--set", "gamma=2"], 2, "gamma = 2: it must be a number in [0, 1]"),
    (PENDULUM + ["--steps", "0"], 2, "steps = 0"),
    (PENDULUM + ["--seed", "-1"], 2, "seed = -1"),
    (PENDULUM + ["--set", "gamma=NaN"], 2, "gamma = nan"),
    (PENDULUM + ["--set", "tau=0"], 2, "tau = 0: it must be a number in (0, 1]"),
    (PENDULUM + ["--set", "hidden=[0,8]"], 2, "hidden = [0, 8]"),
    (PENDULUM + ["--set", "hidden=8"], 2, "hidden = 8: it must be a list of layer widths"),
    (PENDULUM + ["--set", "start_steps=1.5"], 2, "start_steps = 1.5"),
    (PENDULUM + ["--set", "batch_size=true"], 2, "batch_size = True"),
    (PENDULUM + ["--set", "noise=pink"], 2, "noise = 'pink': it must be one of 'gaussian', 'ou'"),
    (PENDULUM + ["--set", "actor_norm=none"], 2, "actor_norm = 'none'"),
    (PENDULUM + ["--run-set", "normalize_obs=1"], 2, "normalize_obs = 1"),
    (PENDULUM + ["--run-set", "her_k=-1"], 2, "her_k = -1"),
    (PENDULUM + ["--set", "critic_action_layer=5"], 2, "critic_action_layer = 5"),
    (PENDULUM + ["--set", "batch_size=64", "--run-set", "buffer_size=10"], 2, "larger than the replay buffer"),
    (PENDULUM + ["--run-set", "buffer_size=100000000000"], 2, "more than this machine's"),
    (PENDULUM + ["--set", "buffer_size=1000"], 2, "--run-set buffer_size="),      # a run setting now
    (PENDULUM + ["--set", "her=final"], 2, "--run-set her="),
    (PENDULUM + ["--run-set", "eval_episodes=0"], 2, "eval_episodes = 0"),
    (PENDULUM + ["--run-set", "keep_snapshots=maybe"], 2, "keep_snapshots = 'maybe': it must be true or false"),
    (PENDULUM + ["--run-set", "nope=1"], 2, "unknown run settings ['nope']"),
    (PENDULUM + ["--run-set", "reward_min=-1"], 2, "--env-set reward_min="),      # part of the env spec now
    (PENDULUM + ["--env-set", "reward_min=low"], 2, "invalid setting reward_min = 'low'"),
    (PENDULUM + ["--env-set", "frames=3"], 2, "unknown environment settings ['frames']"),
    (PENDULUM + ["--env-set", "pixels=true", "--run-set", "normalize_obs=true"], 2, "drop normalize_obs"),
    (PENDULUM + ["--env-set", "pixels=true", "--env-set", "frame_size=4"], 2, "frame_size = 4"),
    (PENDULUM + ["--set", "random_shift=-1"], 2, "random_shift = -1"),
    (PENDULUM + ["--env-set", "pixels=true", "--env-set", "frame_size=8", "--set", "encoder_layers=4"], 2,
     "are too small for this encoder"),
    (PENDULUM + ["--set", "encoder_channels=0"], 2, "encoder_channels = 0"),
    (PENDULUM + ["--env-set", "id=MountainCarContinuous-v0"], 2, "the environment id is the run's --env"),
    (PENDULUM + ["--env-set", "kwargs=[1]"], 2, "invalid setting kwargs = [1]"),
    (PENDULUM + ["--set", "tau=1" + "0" * 400], 2, "it must be a number"),        # too large for a float
    (PENDULUM + ["--env-set", "pixels=true", "--env-set", "crop=[0.5,0.4,0,1]"], 2, "got top 0.5 and bottom 0.4"),
    (["train", "sac", "--env", "Pendulum-v1", "--set", "alpha=0"], 2, "alpha = 0"),
    (["train", "sac", "--env", "Pendulum-v1", "--set", "log_std_min=3"], 2, "log_std_min = 3.0"),
    (["train", "sac", "--env", "Pendulum-v1", "--set", "policy_delay=2"], 2, "unknown SACConfig settings"),
    # 5. --resume: what cannot change is refused, before anything is written
    (["train", "--resume", "{run}", "--set", "gamma=0.5"], 2, "gamma cannot change when a run resumes"),
    (["train", "--resume", "{run}", "--env", "BipedalWalker-v3"], 2, "env cannot change"),
    (["train", "--resume", "{run}", "--env-set", "reward_min=-3"], 2, "reward_min cannot change"),
    (["train", "sac", "--resume", "{run}"], 2, "algo cannot change"),
    (["train", "--resume", "{run}", "--seed", "3"], 2, "seed cannot change"),
    (["train", "--resume", "{run}", "--her", "final"], 2, "her cannot change"),
    (["train", "--resume", "{run}", "--reward-min", "-1"], 2, "reward_min cannot change"),
    (["train", "--resume", "{run}", "--init-from", "{run}"], 2, "init_from cannot change"),
    (["train", "--resume", "{run}", "--no-preset"], 2, "--no-preset"),
    (["train", "--resume", "{run}", "--out", "{tmp}/elsewhere"], 2, "stays in its folder"),
    (["train", "--resume", "{run}", "--eval-every", "0"], 2, "eval_every = 0"),
    (["train", "--resume", "{run}", "--steps", "100"], 2, "below the step the run has reached (400)"),
    (["train", "--resume", "{run}", "--set", "nope=1"], 2, "unknown TD3Config settings"),
    (["train", "--resume", "{w}/nowhere"], 2, "not a run folder"),
    (["train", "--resume", "{w}/a_file"], 2, "not a run folder"),
    # 6, 8. folders and files
    (PENDULUM + ["--out", "/proc/tinyrl-run"], 2, "cannot create the run folder"),
    (PENDULUM + ["--out", "{w}/a_file/run"], 2, "which is a file, not a folder"),
    (PENDULUM + ["--out", "{w}/a_file"], 2, "is a file, not a folder"),
    (PENDULUM + ["--out", "{w}/orphan"], 2, "holds run files (checkpoint.npz) but no config.json"),
    (PENDULUM + ["--out", "{run}"], 2, "already holds a run"),
    (PENDULUM[:3] + ["foo:Bar-v0", "--no-progress"], 2, "cannot make environment 'foo:Bar-v0'"),
    (PENDULUM[:3] + ["", "--no-progress"], 2, "needs ALGO and --env"),
    (["train", "--resume", "{w}/truncated"], 2, "corrupt or incomplete"),
    (["train", "--resume", "{w}/npy_checkpoint"], 2, "is a single .npy array"),
    (["train", "--resume", "{w}/mismatched"], 2, "does not match this run's agent"),
    # 6, 7, 9. eval
    (["eval", "{run}", "--episodes", "0"], 2, "--episodes 0"),
    (["eval", "{run}", "--seed", "-5"], 2, "--seed -5"),
    (["eval", "{w}/array.npy"], 2, "is a single .npy array"),
    (["eval", "{run}/checkpoint.npz"], 2, "is not a tinyrl policy file"),
    (["eval", "{run}", "--out", "{tmp}/missing/eval.json"], 2, "does not exist"),
    (["eval", "{run}", "--out", "{w}"], 2, "is a folder"),
    (["eval", "{run}", "--env", "BipedalWalker-v3"], 2, "trained on Pendulum-v1"),
    (["eval", "{w}/nan_policy.npz"], 2, "holds NaN/inf"),
    (["eval", "{w}/two_actions.npz", "--episodes", "1"], 2, "outputs 2 actions but Pendulum-v1 takes 1"),
    (["eval", "{run}", "--threads", "0"], 2, "--threads 0"),
    (["eval", "{run}", "--episodes", "many"], 2, "invalid int value: 'many'"),
    # plot, analyze, the command line itself
    (["plot", "{w}/nowhere"], 2, "has no progress.csv"),
    (["plot", "{run}", "--metric", "nope", "--out", "{tmp}/c.png"], 2, "no column 'nope'"),
    (["plot", "{run}", "--out", "{tmp}/missing/c.png"], 2, "does not exist"),
    (["plot", "{run}", "--out", "{tmp}/c.xyz"], 2, "cannot write"),
    (["analyze", "{run}", "--episodes", "0"], 2, "--episodes 0"),
    (["train", "--steps", "x"], 2, "invalid int value: 'x'"),
    ([], 2, "the following arguments are required"),
    # 1, 7. divergence: exit code 3, one line (no numpy warnings before it)
    (PENDULUM + ["--steps", "600", "--set", "critic_lr=1e30", "--set", "hidden=[8,8]", "--set", "start_steps=200",
                 "--set", "batch_size=16", "--checkpoint-every", "100", "--eval-every", "300"], 3,
     "Training stopped at step"),
]


@pytest.mark.parametrize("argv,code,message", CASES, ids=[" ".join(c[0])[:70] for c in CASES])
def test_bad_input_is_one_line_and_changes_nothing(world, tmp_path, capsys, argv, code, message):
    run = world / "earlier"
    argv = [a.format(w=world, run=run, tmp=tmp_path) for a in argv]
    if "--out" not in argv and argv[:1] == ["train"] and "--resume" not in argv:
        argv += ["--out", str(tmp_path / "new")]
    before = _files(world)
    capsys.readouterr()
    try:
        got = main(argv)
    except SystemExit as e:                      # argparse's own errors
        got = e.code
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("run folder:")]
    assert got == code, err
    assert len(lines) == 1 and lines[0].startswith("tinyrl: error:"), err
    assert message in lines[0], lines[0]
    assert "Traceback" not in err
    assert _files(world) == before, "a file of an earlier run changed"
    if code == 2 and argv[:1] == ["train"]:
        assert not (tmp_path / "new").exists(), "a half-made run folder was left behind"


def test_the_command_prints_one_line_and_no_traceback(world, tmp_path):
    """The command itself, in a fresh process (no pytest capturing its warnings): one line, and for a
    divergence no numpy overflow warnings before it."""
    diverge = ["train", "td3", "--env", "Pendulum-v1", "--steps", "400", "--set", "critic_lr=1e30", "--set",
               "hidden=[8,8]", "--set", "start_steps=100", "--set", "batch_size=16", "--out", str(tmp_path / "d"),
               "--no-progress", "--eval-every", "200"]
    for argv, code in ((["train", "td3", "--env", "Pendulum-v1", "--set", "batch_size=0", "--out",
                         str(tmp_path / "r")], 2), (["eval", str(world / "array.npy")], 2), (diverge, 3)):
        proc = subprocess.run([sys.executable, "-m", "tinyrl.cli", *argv], capture_output=True, text=True)
        lines = [ln for ln in proc.stderr.splitlines() if not ln.startswith("run folder:")]
        assert proc.returncode == code and len(lines) == 1 and lines[0].startswith("tinyrl: error:"), proc.stderr


# ---- settings --------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [RunConfig] + [cfg for _, cfg in AGENTS.values()], ids=lambda c: c.__name__)
def test_every_setting_has_a_type_and_range_and_its_default_is_valid(cls):
    names = {f.name for f in dataclasses.fields(cls)}
    assert set(cls.VALID) == names, f"{cls.__name__}: fields without a VALID entry: {names - set(cls.VALID)}"
    defaults = dataclasses.asdict(cls())
    for name, value in defaults.items():
        cls.VALID[name].check(name, value)


def test_presets_are_valid():
    from tinyrl.presets import PRESETS

    for (algo, env_id), p in PRESETS.items():
        AGENTS[algo][1].from_dict(p["agent"])
        RunConfig.from_dict({**p["run"], "algo": algo, "env": env_id})


# ---- 1. divergence: the kept checkpoint is the last good one, and a gentler resume then works --------
def test_divergence_keeps_a_good_checkpoint_and_a_resume_with_a_lower_learning_rate_works(tmp_path, capsys):
    """The issue's command, smaller: DDPG's Pendulum preset (1,000 random steps first) with a critic
    learning rate of 1e30. Its first gradient step (step 1,000) leaves critic weights near 1e30, finite
    but overflowing: the checkpoint of step 1,000 is refused, the one of step 500 kept. Resuming it with
    a sane critic_lr goes on to the end (and config.json records the change)."""
    run = tmp_path / "div"
    argv = ["train", "ddpg", "--env", "Pendulum-v1", "--steps", "1500", "--eval-every", "500",
            "--checkpoint-every", "500", "--set", "critic_lr=1e30", "--set", "hidden=[16,16]", "--out", str(run),
            "--no-progress"]
    assert main(argv) == 3
    err = capsys.readouterr().err
    assert "(step 500) is kept" in err and "Traceback" not in err, err
    arrays, state = load_npz(run / "checkpoint.npz")
    assert state["step"] == 500 and all(np.all(np.isfinite(v)) for v in arrays.values() if v.dtype.kind == "f")
    assert main(["train", "--resume", str(run), "--set", "critic_lr=1e-3", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "critic_lr 0.001 (was 1e+30)" in err, err
    _, state = load_npz(run / "checkpoint.npz")
    assert state["step"] == 1500
    config = json.loads((run / "config.json").read_text())
    assert config["agent"]["critic_lr"] == 1e-3
    assert config["changes"] == [{"step": 500, "agent": {"critic_lr": [1e30, 1e-3]}}]


def test_resume_says_what_it_changed_and_keeps_it(tmp_path, capsys):
    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides=TINY,
                  run_overrides={"steps": 300, "eval_every": 300, "eval_episodes": 1, "checkpoint_every": 150})
    train(run, progress=False)
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--steps", "400", "--eval-every", "200", "--run-set",
                 "log_every=50", "--env", "Pendulum-v1", "--no-progress"]) == 0      # the same env: no change
    err = capsys.readouterr().err
    for change in ("steps 400 (was 300)", "eval_every 200 (was 300)", "log_every 50 (was 1000)"):
        assert change in err, err
    config = json.loads((run / "config.json").read_text())["run"]
    assert (config["steps"], config["eval_every"], config["log_every"]) == (400, 200, 50)
    steps = [int(r["step"]) for r in csv.DictReader(open(run / "progress.csv"))]
    assert steps[-3:] == [300, 350, 400]
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0           # already done: says so
    assert "already at step 400 of 400" in capsys.readouterr().err


# ---- 3, 9. atomic rewrites, stale temporary files, shapes on load ------------------------------------
def test_a_failed_csv_rewrite_leaves_the_old_file(tmp_path, monkeypatch):
    path = tmp_path / "episodes.csv"
    path.write_bytes(b"step,return,length\r\n100,-1.0,100\r\n200,-2.0,100\r\n300,-3")
    original = path.read_bytes()

    def killed(*a, **k):
        raise KeyboardInterrupt                    # as a second Ctrl-C in the middle of the rewrite
    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        truncate_csv(path, 100)
    assert path.read_bytes() == original and not list(tmp_path.glob("*.tmp"))
    monkeypatch.undo()
    assert truncate_csv(path, 100) == 2                                    # row 200 and the cut-short row
    assert path.read_bytes() == b"step,return,length\r\n100,-1.0,100\r\n"


def test_same_arrays_give_the_same_file_bytes(tmp_path):
    arrays = {"a": np.arange(5, dtype=np.float32), "b/c": np.ones((2, 3))}
    save_npz(tmp_path / "x.npz", arrays, {"step": 1})
    os.utime(tmp_path / "x.npz", (0, 0))
    save_npz(tmp_path / "y.npz", arrays, {"step": 1})
    assert (tmp_path / "x.npz").read_bytes() == (tmp_path / "y.npz").read_bytes()
    loaded, meta = load_npz(tmp_path / "y.npz")
    assert meta == {"step": 1} and np.array_equal(loaded["b/c"], arrays["b/c"])


def test_adam_state_of_another_shape_is_refused():
    from tinyrl.nn import MLP
    from tinyrl.optim import Adam

    opt = Adam(MLP([3, 4, 1], rng=np.random.default_rng(0)))
    state = opt.state_dict()
    state["m.0.W"] = np.zeros(1, np.float32)           # would broadcast into (3, 4) without the check
    with pytest.raises(ValueError, match="m.0.W"):
        opt.load_state_dict(state)


def test_a_nan_policy_is_refused_and_a_nan_action_stops_evaluation(world):
    import tinyrl
    from tinyrl.envs import make_env
    from tinyrl.errors import DivergedError
    from tinyrl.evaluate import evaluate

    with pytest.raises(TinyRLError, match="NaN/inf"):
        tinyrl.load_policy(world / "nan_policy.npz")
    with pytest.raises(DivergedError, match="not finite"):
        evaluate(lambda obs: np.array([np.nan]), make_env("Pendulum-v1"), 1, 0)


def test_plot_skips_a_row_cut_short(tmp_path):
    from tinyrl.plot import read_curve

    (tmp_path / "progress.csv").write_text("step,eval_mean,eval_std\n100,-5.0,1.0\n200,-4.0,1.0\n300,-3")
    steps, values = read_curve(tmp_path)
    assert steps.tolist() == [100, 200] and values.tolist() == [-5.0, -4.0]
    assert main(["plot", str(tmp_path), "--out", str(tmp_path / "c.png")]) == 0


# ---- 10. one BLAS thread per process by default ------------------------------------------------------
def test_the_command_imports_no_numpy_before_choosing_blas_threads():
    code = ("import sys, tinyrl, tinyrl.cli; assert 'numpy' not in sys.modules, 'numpy imported'; "
            "tinyrl.cli.set_blas_threads({n}); import numpy as np; a = np.ones((400, 400)); a @ a; "
            "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('Threads')][0])")
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                              "MKL_NUM_THREADS")}
    for n, threads in (("None", "1"), ("2", "2")):
        out = subprocess.run([sys.executable, "-c", code.format(n=n)], capture_output=True, text=True, env=env)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == threads, (n, out.stdout)
