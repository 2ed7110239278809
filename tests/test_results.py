"""The committed results are what they say: each results/<algo>-<env>/eval.json (eval_best.json) was
made by the policy.npz (best_policy.npz) beside it, and re-running that policy gives its returns.

Two checks, each of which fails on its own when a record and a policy do not belong together:

1. Identity. results/export.sh records ``policy_sha256`` (``tinyrl.policy.policy_sha256``: every array
   of the policy file, hashed) in each evaluation record; the policy file in the folder must have that
   hash. Another run's policy, or the best snapshot in place of the final one, has another hash.
2. Behaviour: the policy does what the record says it did. How closely depends on where the test runs.
   A record carries the fingerprint of the machine that made it (``tinyrl.machine``), and of the
   machines that re-ran it and reproduced it (``reproduced``).
   - **On such a machine, every digit**: the first EPISODES evaluation episodes, re-run, give the
     recorded returns to their 3 decimals, and the policy's actions on the record's probe states (what it
     saw and did in those episodes, ``tinyrl.evaluate.probe``) are the recorded float32 values exactly.
   - **Anywhere else, what a CPU cannot move.** Another BLAS kernel rounds float32 products otherwise.
     Measured on the committed policies by forcing OpenBLAS's Haswell and Sandybridge kernels on the
     records' Xeon (SkylakeX kernel): every re-run episode changed, Pendulum returns by up to 0.077, the
     walker's from the first steps on (by up to 1.2 within 25 steps, 310 over an episode), so no
     per-episode return check can hold there and still tell two good walkers apart (TD3's final and best
     policies score 319.0 and 320.4). A single forward pass moves far less: the actions on the probe
     states moved by at most 1.35e-5, while every two different committed policies differ by at least
     0.27 somewhere on them. So: the probe actions within PROBE_TOL (1e-3: 74× the largest move seen,
     270× below the closest pair of policies), and the returns consistent with the record — all but at
     most one within SMOOTH_TOL of its own (Pendulum, 6.5× the largest move seen), or, where episodes are chaotic or
     sparse, most of the re-run returns within the range of the 100 recorded ones. Not a tighter
     statistic: returns are heavy-tailed (one fall in SAC's first five episodes puts their mean 1.9 σ
     below the record's), and on the Haswell kernel one of five re-runs fell outside its record's range
     for four of the 26 walker records (by 0.11 to 181: a fall), never two.
   NumPy's SIMD level lowered from X86_V4 to X86_V3, and two BLAS threads, changed no bit of these
   re-runs; lowered to its baseline (X86_V2) it changed every episode, as another kernel does (those are
   the paths .ci/run's second pass uses, after .ci/changes_bits.py shows which change bits).

``test_each_check_rejects_every_other_committed_policy`` runs both checks on every wrong pairing of a
policy and a record of the same environment, and requires both to fail, with the behaviour check in
each of its two forms (every digit, and what a CPU cannot move), whatever machine the test runs on.
"""

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from tinyrl.evaluate import eval_policy_path
from tinyrl.machine import same_path_as
from tinyrl.policy import load_policy, policy_sha256

RESULTS = sorted(p.parent for p in (Path(__file__).parent.parent / "results").glob("*/eval.json"))
EPISODES = 5                                   # re-run episodes per record
ROUNDING = 5e-4 + 1e-9                         # records round returns to 3 decimals
PROBE_TOL = 1e-3                               # |action − recorded| on another machine (docstring)
SMOOTH_TOL = {"Pendulum-v1": 0.5}              # |return − recorded| per episode on another machine
RECORDS = {"eval.json": "policy.npz", "eval_best.json": "best_policy.npz"}
PAIRS = [(folder, which) for folder in RESULTS for which in RECORDS]
IDS = [f"{folder.name}/{which}" for folder, which in PAIRS]


@functools.cache
def rerun(policy: Path, env_id: str, seed: int, episodes: int = EPISODES) -> tuple[float, ...]:
    """Returns of the first ``episodes`` greedy evaluation episodes (episode i reset with seed + i), in
    the environment the policy file records (``env_id`` is its id: the records name it; a pixel policy's
    file adds its frames)."""
    result, evaluated = eval_policy_path(policy, None, episodes=episodes, seed=seed)
    assert evaluated == env_id, f"{policy} acts in {evaluated}, its record says {env_id}"
    return tuple(float(r) for r in result.returns)


def check_identity(policy: Path, record: dict, name: str) -> None:
    """The record says it evaluated exactly this policy file."""
    assert "policy_sha256" in record, (f"{name} has no policy_sha256: re-export the run with results/export.sh, "
                                       "which records the hash of the policy it evaluated")
    actual = policy_sha256(policy)
    assert record["policy_sha256"] == actual, (
        f"{name} evaluated the policy with sha256 {record['policy_sha256'][:16]}…, but {policy.parent.name}/"
        f"{policy.name} has sha256 {actual[:16]}…: the record and the policy file do not belong together")


def check_probes(policy: Path, record: dict, name: str, tol: float) -> None:
    """The policy's actions on the record's probe states are the recorded ones, within ``tol``."""
    assert record.get("probes"), f"{name} has no probes: re-export it (tinyrl eval --out records them)"
    act = load_policy(policy)
    for p in record["probes"]:
        obs = ({k: np.array(v, np.float32) for k, v in p["obs"].items()} if isinstance(p["obs"], dict)
               else np.array(p["obs"], np.float32))
        if act.encoder is not None:                 # a pixel policy's probe: its frames, flattened row-major
            obs = obs.reshape(act.encoder.obs_shape)
        gap = float(np.max(np.abs(np.asarray(act(obs), np.float32) - np.array(p["action"], np.float32))))
        assert gap <= tol, (f"{name}: the policy's actions on the recorded probe states differ from the record by "
                            f"{gap:.3g} (allowed {tol:g}) at episode {p['episode']}, step {p['step']}")   # NaN fails


def check_returns(returns, record: dict, name: str, exact: bool) -> None:
    """Re-run returns against the record: every digit (``exact``), else consistent with it (docstring)."""
    recorded, returns = np.array(record["returns"][:len(returns)]), np.asarray(returns)
    if exact or record["env"] in SMOOTH_TOL:
        tol = ROUNDING if exact else SMOOTH_TOL[record["env"]]
        misses = ~(np.abs(returns - recorded) <= tol)                 # NaN misses
        allowed = 0 if exact else 1                                   # an episode that swings up the other way
        rows = enumerate(zip(returns, recorded, misses))
        table = "\n".join(f"    episode {i} (seed {record['seed'] + i}): re-run {r:10.3f}   recorded {c:10.3f}"
                          f"{'   <- differs' if m else ''}" for i, (r, c, m) in rows)
        assert misses.sum() <= allowed, (f"{name}: {misses.sum()} of {len(returns)} re-run episodes differ from "
                                         f"the record by more than {tol:.4g} (at most {allowed} may):\n{table}")
        return
    low, high = min(record["returns"]) - ROUNDING, max(record["returns"]) + ROUNDING
    inside = (returns >= low) & (returns <= high)
    assert 2 * inside.sum() > len(returns), (
        f"{name}: the re-run episodes differ from the record: only {inside.sum()} of {len(returns)} lie within "
        f"the range of its {len(record['returns'])} returns [{low:.3f}, {high:.3f}]; re-run {np.round(returns, 3)}")


def check_behaviour(policy: Path, record: dict, name: str, exact: bool, episodes: int = EPISODES) -> None:
    """Probes, then returns, held to every digit (``exact``) or to what a CPU cannot move."""
    check_probes(policy, record, name, 0.0 if exact else PROBE_TOL)
    check_returns(rerun(policy, record["env"], record["seed"], episodes), record, name, exact)


def load_record(folder: Path, which: str) -> dict:
    return json.loads((folder / which).read_text())


@pytest.mark.parametrize("folder,which", PAIRS, ids=IDS)
def test_committed_evaluation_is_of_the_policy_beside_it(folder, which):
    record, policy = load_record(folder, which), folder / RECORDS[which]
    check_identity(policy, record, f"{folder.name}/{which}")
    # and the folder, its config, its policy and the record agree on what was trained where
    meta = load_policy(policy).meta
    config = json.loads((folder / "config.json").read_text())
    env = config["run"]["env"] if isinstance(config["run"]["env"], dict) else {"id": config["run"]["env"]}
    pixels = "-pixels" if env.get("pixels") else ""                  # a spec since 2026-12; a bare id before
    assert folder.name == f"{config['run']['algo']}-{env['id']}{pixels}" == f"{meta['algo']}-{meta['env']}{pixels}"
    assert record["env"] == meta["env"]
    returns = np.array(record["returns"])
    assert record["episodes"] == returns.size == 100
    summary = {"mean": returns.mean(), "std": returns.std(), "min": returns.min(), "max": returns.max()}
    for key, value in summary.items():           # returns are rounded to 3 decimals, the summary is not
        assert record[key] == pytest.approx(value, abs=1e-3), f"{folder.name}/{which}: {key}"


@pytest.mark.parametrize("folder,which", PAIRS, ids=IDS)
def test_committed_evaluation_reproduces(folder, which):
    """Every digit where the record was made or reproduced; what a CPU cannot move everywhere (so that
    check is exercised on every machine, the records' own included)."""
    record, name = load_record(folder, which), f"{folder.name}/{which}"
    if same_path_as(record):
        check_behaviour(folder / RECORDS[which], record, name, exact=True)
    check_behaviour(folder / RECORDS[which], record, name, exact=False)


def reads_pixels(policy: Path) -> bool:
    return "encoder" in load_policy(policy).meta


def test_each_check_rejects_every_other_committed_policy():
    """Pair every committed policy with every record of the same environment that is not its own (TD3's
    walker policy with DDPG's eval.json, DDPG's best snapshot with DDPG's final eval.json, …): the hash
    check and the behaviour check, in both its forms, must each reject the pair. Where the policy's own
    record lies clearly outside the range of the other record — its median, and all but at most one of the
    first EPISODES episodes the re-run replays (so that one episode moved by another CPU still leaves a
    majority outside) — the loose returns check alone must reject the pair too, so that it is seen to
    bite and not carried by the probes. (A bimodal record, SAC's on Hardcore, can have its median
    outside and most of its first episodes inside.) Re-runs are shared with the test above, so this
    costs no extra episodes."""
    policies = {folder / p: load_record(folder, w) for folder in RESULTS for w, p in RECORDS.items()}
    wrong_pairs = by_returns = 0
    for folder, which in PAIRS:
        record, name = load_record(folder, which), f"{folder.name}/{which}"
        for policy, own in policies.items():
            if own["env"] != record["env"] or policy_sha256(policy) == record.get("policy_sha256") \
                    or reads_pixels(policy) != reads_pixels(folder / RECORDS[which]):
                continue                       # another environment (pixels are another observation), or the
            wrong_pairs += 1                   # very policy (TD3 Pendulum's final and best are one policy)
            with pytest.raises(AssertionError, match="do not belong together"):
                check_identity(policy, record, name)
            for exact in (True, False):
                with pytest.raises(AssertionError, match="differ"):
                    check_behaviour(policy, record, name, exact)
            low, high = min(record["returns"]), max(record["returns"])
            first = np.array(own["returns"][:EPISODES])
            if not low <= np.median(own["returns"]) <= high and ((first >= low) & (first <= high)).sum() <= 1:
                by_returns += 1
                with pytest.raises(AssertionError, match="re-run episodes differ"):
                    check_returns(rerun(policy, record["env"], record["seed"]), record, name, exact=False)
    assert wrong_pairs >= 12, f"only {wrong_pairs} wrong pairings: are the results folders there?"
    assert by_returns >= 4, f"only {by_returns} pairings far enough apart to test the returns check alone"


def test_results_folders_are_complete():
    assert RESULTS, "no committed results"
    for folder in RESULTS:
        for name in ("config.json", "progress.csv", "episodes.csv", "policy.npz", "best_policy.npz",
                     "curve.png", "eval.json", "eval_best.json"):
            assert (folder / name).is_file(), f"{folder.name}/{name} is missing"


# ---- held-out evaluations: results/<algo>-<env>/heldout/*.json -------------------------------------------
# Policies chosen by their means on one set of episodes, evaluated again on another (a mean chosen as the
# largest of many is biased upwards). Each record names its policy file beside the folder, or null where
# that snapshot is not committed (its hash still names it).
HELDOUT = sorted((Path(__file__).parent.parent / "results").glob("*/heldout/*.json"))


@pytest.mark.parametrize("path", HELDOUT, ids=[f"{p.parent.parent.name}/{p.name}" for p in HELDOUT])
def test_heldout_evaluation_is_of_the_policy_it_names_and_reproduces(path):
    record, name = json.loads(path.read_text()), f"{path.parent.parent.name}/{path.name}"
    returns = np.array(record["returns"])
    assert record["episodes"] == returns.size == 100
    assert record["mean"] == pytest.approx(returns.mean(), abs=1e-3), f"{name}: mean is not its returns' mean"
    assert record["seed"] != 100, f"{name}: a held-out evaluation uses other episodes than the records' seed 100"
    assert "policy_file" in record, f"{name} names no policy_file (null where the policy is not committed)"
    if record["policy_file"] is None:
        return
    policy = (path.parent / record["policy_file"]).resolve()
    check_identity(policy, record, name)
    if same_path_as(record):
        check_behaviour(policy, record, name, exact=True)
    check_behaviour(policy, record, name, exact=False)


# ---- sweeps: results/sweep-<algo>-<env>/<setting>/s<seed>/, written by results/export_sweep.sh ----------
SWEEP_RUNS = sorted(p.parent for p in (Path(__file__).parent.parent / "results").glob("sweep-*/*/s*/eval.json"))
SWEEP_PAIRS = [(run, which) for run in SWEEP_RUNS for which in RECORDS]
SWEEP_EPISODES = EPISODES                      # re-run episodes per record: a majority needs five


@pytest.mark.parametrize("run,which", SWEEP_PAIRS,
                         ids=[f"{r.parent.parent.name}/{r.parent.name}/{r.name}/{w}" for r, w in SWEEP_PAIRS])
def test_committed_sweep_evaluation_is_of_its_run_and_reproduces(run, which):
    """Each seed of a committed sweep: its record evaluated the policy beside it (hash), that policy was
    trained by the sweep's algorithm on its environment with the folder's seed, and re-running it gives
    the record's first episodes."""
    sweep = json.loads((run.parent.parent / "sweep.json").read_text())
    record, policy = load_record(run, which), run / RECORDS[which]
    name = f"{run.parent.parent.name}/{run.parent.name}/{run.name}/{which}"
    check_identity(policy, record, name)
    meta, config = load_policy(policy).meta, json.loads((run / "config.json").read_text())
    env = config["run"]["env"]["id"] if isinstance(config["run"]["env"], dict) else config["run"]["env"]   # a spec
    assert (meta["algo"], meta["env"]) == (config["run"]["algo"], env) == (sweep["algo"], sweep["env"])
    assert run.name == f"s{config['run']['seed']}" and config["run"]["seed"] in sweep["seeds"]
    assert record["episodes"] == len(record["returns"]) == 100
    if same_path_as(record):
        check_behaviour(policy, record, name, exact=True, episodes=SWEEP_EPISODES)
    check_behaviour(policy, record, name, exact=False, episodes=SWEEP_EPISODES)


def test_committed_sweeps_are_complete():
    """Every seed that the sweep's summary counts as finished is committed with its policies and records
    (a sweep still running elsewhere may be committed with its finished seeds only; its summary then
    says which are not)."""
    sweeps = sorted({run.parent.parent for run in SWEEP_RUNS})
    assert sweeps, "no committed sweeps"
    for sweep_dir in sweeps:
        for name in ("sweep.json", "summary.md", "summary.json", "curve.png"):
            assert (sweep_dir / name).is_file(), f"{sweep_dir.name}/{name} is missing"
        sweep, summary = (json.loads((sweep_dir / n).read_text()) for n in ("sweep.json", "summary.json"))
        finished = [row for setting in summary["settings"] for row in setting["seeds"] if row.get("finished")]
        assert finished, f"{sweep_dir.name}: its summary counts no finished run"
        for row in finished:
            assert row["seed"] in sweep["seeds"]
            for name in ("config.json", "progress.csv", "episodes.csv", "policy.npz", "best_policy.npz",
                         "eval.json", "eval_best.json"):
                assert (sweep_dir / row["run"] / name).is_file(), f"{sweep_dir.name}/{row['run']}/{name} is missing"


def test_committed_first_passing_snapshots_are_the_ones_sweep_eval_scored():
    """Where a committed sweep's snapshot_eval.json names a run's first passing step, that snapshot is
    committed, its hash is recorded, and the record's mean is the one sweep-eval measured (≥ threshold)."""
    checked = 0
    for sweep_dir in sorted({run.parent.parent for run in SWEEP_RUNS}):
        if not (sweep_dir / "snapshot_eval.json").is_file():
            continue
        scored = json.loads((sweep_dir / "snapshot_eval.json").read_text())
        for name, run in scored["runs"].items():
            if run["first_step"] is None or not (sweep_dir / name).is_dir():
                continue
            record = json.loads((sweep_dir / name / "snapshots" / "first_passing.json").read_text())
            check_identity(sweep_dir / name / record["policy"], record, f"{sweep_dir.name}/{name} first passing")
            assert record["step"] == run["first_step"] == run["evaluated"][-1]["step"]
            assert record["mean"] == run["evaluated"][-1]["mean"] >= scored["threshold"]
            checked += 1
    assert checked, "no first passing snapshot committed"
