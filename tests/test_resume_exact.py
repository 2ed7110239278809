"""Bit-exact resume: a run killed at random moments (SIGKILL, and once SIGINT) and resumed after each
kill writes the same episodes.csv, progress.csv (its timing columns aside), policy.npz, best_policy.npz
and snapshots, byte for byte, as the same run uninterrupted, and ends with the same checkpoint.

Each run is a subprocess (``python -m tinyrl.cli train --resume RUN``), as a user's would be. The kills
land at random steps: each waits until the process has logged a progress row at or past a step drawn
at random (in steps, so that a fast machine does not finish the run first), then a random moment more.
The first kill comes right after the first row, well before the first checkpoint (so the resume starts
from step 0 and must drop that row). After every kill the test also leaves what a kill during a write
would leave: a half-written last line in both CSVs and stale ``.tmp`` files. The checkpoint interval is
prime, so checkpoints fall in the middle of episodes and of progress rows (the hard case: the episode in
progress must be replayed and the row's metric sums restored)."""

import csv
import filecmp
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from tinyrl.checkpoint import load_npz
from tinyrl.train import new_run

TIMING = ("wall_s", "steps_per_s")
SMALL = {"hidden": [16, 16], "start_steps": 300, "batch_size": 32}


def _cli(run):
    return [sys.executable, "-m", "tinyrl.cli", "train", "--resume", str(run), "--no-progress"]


def _env():
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def _last_row_step(run):
    """The step of the last whole row of progress.csv (0 if none)."""
    path = run / "progress.csv"
    if not path.exists():
        return 0
    lines = path.read_bytes().splitlines(keepends=True)
    whole = [ln for ln in lines[1:] if ln.endswith(b"\n")]
    return int(whole[-1].split(b",")[0]) if whole else 0


def _checkpoint_step(run):
    path = run / "checkpoint.npz"
    return int(load_npz(path)[1]["step"]) if path.exists() else 0


def _run_with_kills(run, kills, rng, timeout=120):
    """Resume ``run`` until it finishes, killing it ``kills`` times: -> [(signal, last row step at the
    kill, checkpoint step after it), ...]."""
    landed = []
    deadline = time.time() + timeout
    if kills:    # where the kills after the first land, in steps (not seconds: the machine's speed varies)
        cfg = json.loads((run / "config.json").read_text())["run"]
        every, steps = cfg["log_every"], cfg["steps"]
        targets = [0] + sorted(rng.sample(range(3 * every, steps - 4 * every + 1, every), kills - 1))
    while True:
        proc = subprocess.Popen(_cli(run), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        if len(landed) < kills:
            start, target = _last_row_step(run), targets[len(landed)]
            while proc.poll() is None and time.time() < deadline and (
                    _last_row_step(run) <= start or _last_row_step(run) < target):
                time.sleep(0.005)                       # until a new row at or past the target step
            if landed:                                   # the first kill: right after the first row
                time.sleep(rng.uniform(0.0, 0.02))
            sig = signal.SIGINT if len(landed) == 1 else signal.SIGKILL
            if proc.poll() is None:
                proc.send_signal(sig)
        _, err = proc.communicate(timeout=timeout)
        assert time.time() < deadline, "the runs took too long"
        if proc.returncode == 0:
            return landed
        assert proc.returncode in (-signal.SIGKILL, 130), err
        landed.append(("SIGKILL" if proc.returncode < 0 else "SIGINT", _last_row_step(run), _checkpoint_step(run)))
        # what a kill in the middle of a write leaves behind
        for name in ("progress.csv", "episodes.csv"):
            if (run / name).exists():
                with open(run / name, "ab") as f:
                    f.write(b"99999,1")
        (run / "checkpoint.npz.tmp").write_bytes(b"PK\x03\x04 half a checkpoint")
        (run / "policy.npz.tmp").write_bytes(b"")


def _progress(run):
    with open(run / "progress.csv", newline="") as f:
        return [{k: v for k, v in r.items() if k not in TIMING} for r in csv.DictReader(f)]


def _assert_same_run(ref, run):
    assert filecmp.cmp(ref / "episodes.csv", run / "episodes.csv", shallow=False), "episodes.csv differs"
    assert _progress(ref) == _progress(run), "progress.csv differs (timing columns aside)"
    for name in ("policy.npz", "best_policy.npz"):
        assert filecmp.cmp(ref / name, run / name, shallow=False), f"{name} differs"
    snaps = sorted(os.listdir(ref / "snapshots"))
    assert snaps and snaps == sorted(os.listdir(run / "snapshots"))
    for name in snaps:
        assert filecmp.cmp(ref / "snapshots" / name, run / "snapshots" / name, shallow=False), name
    (a, meta_a), (b, meta_b) = load_npz(ref / "checkpoint.npz"), load_npz(run / "checkpoint.npz")
    assert sorted(a) == sorted(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    meta_a.pop("wall_s"), meta_b.pop("wall_s")
    assert meta_a == meta_b
    assert not list(run.glob("*.tmp")), "stale temporary files were left"


def _train_uninterrupted_then_killed(template, tmp_path, kills, seed, label):
    """Train a copy of ``template`` without a stop, then another copy with ``kills`` kills, in the same
    folder (policy files no longer record it): -> (the reference run, the killed run). Checks that every
    kill landed and the first before any checkpoint; the caller compares the two with _assert_same_run."""
    run = tmp_path / "run"
    shutil.copytree(template, run)
    assert _run_with_kills(run, 0, None) == []
    ref = run.rename(tmp_path / "reference")
    shutil.copytree(template, run)
    landed = _run_with_kills(run, kills, random.Random(seed))
    print(f"{label}: kills (signal, last row step, checkpoint step): {landed}")
    assert len(landed) == kills and landed[0][2] == 0, landed       # the first before any checkpoint
    return ref, run


@pytest.mark.parametrize("env_id,steps,kills,seed", [("Pendulum-v1", 2500, 4, 0), ("BipedalWalker-v3", 2500, 3, 1)])
def test_killed_and_resumed_run_is_the_uninterrupted_run(tmp_path, env_id, steps, kills, seed):
    template = new_run("td3", env_id, tmp_path / "template", agent_overrides=SMALL,
                       run_overrides={"steps": steps, "eval_every": 1000, "eval_episodes": 1, "log_every": 100,
                                      "checkpoint_every": 457})
    _assert_same_run(*_train_uninterrupted_then_killed(template, tmp_path, kills, seed, env_id))


def test_a_checkpoint_from_before_exact_resume_still_resumes(tmp_path, capsys):
    """A checkpoint written by the earlier tinyrl (no episode record, no metric sums) and a config.json
    without the newer run fields still resume: a new episode starts, and one line says so."""
    from tinyrl.checkpoint import save_npz
    from tinyrl.train import train

    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides=SMALL,
                  run_overrides={"steps": 500, "eval_every": 500, "eval_episodes": 1, "checkpoint_every": 250})
    train(run, steps=450, progress=False)
    arrays, meta = load_npz(run / "checkpoint.npz")
    arrays = {k: v for k, v in arrays.items() if not k.startswith("runner/")}
    meta.pop("sums")
    meta["best_eval"] = -float("inf")                 # as the earlier code saved it (-Infinity)
    save_npz(run / "checkpoint.npz", arrays, meta)
    config = json.loads((run / "config.json").read_text())
    for key in ("keep_snapshots", "init_from"):
        del config["run"][key]
    (run / "config.json").write_text(json.dumps(config))
    capsys.readouterr()
    assert train(run, progress=False)["step"] == 500
    notes = [line for line in capsys.readouterr().err.splitlines() if line.startswith("tinyrl:")]
    assert len(notes) == 1 and "older tinyrl" in notes[0] and "step 450" in notes[0], notes


def test_a_killed_and_resumed_parameter_noise_run_is_the_uninterrupted_run(tmp_path):
    """The same for ``--set noise=param``: σ, the episode's perturbed actor θ̃ and the generator must be in
    the checkpoint. σ adapts every 10 env steps and θ̃ is also redrawn every 61 (prime, like the checkpoint
    interval), so kills and checkpoints land between adaptations and in the middle of a perturbation."""
    param = {**SMALL, "noise": "param", "actor_norm": "layer", "param_noise_adapt_every": 10,
             "param_noise_resample_every": 61}
    template = new_run("td3", "Pendulum-v1", tmp_path / "template", agent_overrides=param,
                       run_overrides={"steps": 2500, "eval_every": 1000, "eval_episodes": 1, "log_every": 100,
                                      "checkpoint_every": 457})
    ref, run = _train_uninterrupted_then_killed(template, tmp_path, 4, 2, "parameter noise")
    rows = _progress(ref)
    assert all(r["param_noise_sigma"] and r["param_noise_distance"] for r in rows if int(r["step"]) > 400), rows
    _assert_same_run(ref, run)
    assert "noise/sigma" in load_npz(run / "checkpoint.npz")[0]


def test_a_killed_and_resumed_episode_filter_run_is_the_uninterrupted_run(tmp_path):
    """The same with an episode filter (``filter_return``): the episode it holds back, its counts and its
    generator must be in the checkpoint, which every 457 steps lands inside a 200-step Pendulum episode."""
    template = new_run("sac", "Pendulum-v1", tmp_path / "template", agent_overrides=SMALL,
                       run_overrides={"steps": 2500, "eval_every": 1000, "eval_episodes": 1, "log_every": 100,
                                      "checkpoint_every": 457, "filter_return": -1100.0, "filter_keep": 0.3})
    ref, run = _train_uninterrupted_then_killed(template, tmp_path, 3, 3, "episode filter")
    kept, dropped = load_npz(ref / "checkpoint.npz")[0]["buffer/filter/counts"]
    assert kept > 0 and dropped > 0, (kept, dropped)       # the filter did drop episodes in this run
    _assert_same_run(ref, run)
