"""The committed results are what they say: each results/<algo>-<env>/eval.json (eval_best.json) was
made by the policy.npz (best_policy.npz) beside it, and re-running that policy gives its returns.

Two checks, each of which fails on its own when a record and a policy do not belong together:

1. Identity. results/export.sh records ``policy_sha256`` (``tinyrl.policy.policy_sha256``: every array
   of the policy file, hashed) in each evaluation record; the policy file in the folder must have that
   hash. Another run's policy, or the best snapshot in place of the final one, has another hash.
2. Behaviour. The first EPISODES evaluation episodes are re-run with the policy and compared with the
   recorded returns episode by episode (the records round returns to 3 decimals). Greedy evaluation is
   deterministic given the seed and the CPU: on the machine that made the records, re-runs reproduce
   every digit. On another CPU, BLAS may round the last bit of a float32 product differently.
   Pendulum is smooth, so that moves a return by far less than TOL; BipedalWalker is chaotic over
   1,600 steps, so such a difference can send an episode somewhere else entirely: there, at most one of
   the re-run episodes may miss its recorded return by more than TOL. A different policy misses on
   almost every episode (DDPG's final and best walker policies differ by 100 or more per episode).

``test_each_check_rejects_every_other_committed_policy`` runs both checks on every wrong pairing of a
policy and a record of the same environment, and requires both to fail, except the episode check on
sparse-reward goal tasks (Fetch): there a return counts the steps spent off the goal, and two policies
that both reach it quickly share those counts, so only the hash can tell them apart.
"""

import functools
import json
from pathlib import Path

import numpy as np
import pytest

from tinyrl.policy import load_policy, policy_sha256
from tinyrl.train import eval_policy_path

RESULTS = sorted(p.parent for p in (Path(__file__).parent.parent / "results").glob("*/eval.json"))
EPISODES = 5                                   # re-run episodes per record
TOL = {"Pendulum-v1": 0.01}                    # |re-run − recorded| per episode: smooth environments
TOL_CHAOTIC = 0.5                              # ... and chaotic ones (BipedalWalker), where
OUTLIERS_CHAOTIC = 1                           # this many of the EPISODES may miss by more
SPARSE_PREFIXES = ("Fetch",)                   # returns = −(steps off the goal): policies can tie
RECORDS = {"eval.json": "policy.npz", "eval_best.json": "best_policy.npz"}
PAIRS = [(folder, which) for folder in RESULTS for which in RECORDS]
IDS = [f"{folder.name}/{which}" for folder, which in PAIRS]


def tolerance(env_id: str) -> tuple[float, int]:
    """(per-episode tolerance, how many episodes may exceed it) for an environment."""
    if env_id in TOL:
        return TOL[env_id], 0
    return TOL_CHAOTIC, OUTLIERS_CHAOTIC


@functools.cache
def rerun(policy: Path, env_id: str, seed: int, episodes: int = EPISODES) -> tuple[float, ...]:
    """Returns of the first ``episodes`` greedy evaluation episodes (episode i reset with seed + i)."""
    result, _ = eval_policy_path(policy, env_id, episodes=episodes, seed=seed)
    return tuple(float(r) for r in result.returns)


def check_identity(policy: Path, record: dict, name: str) -> None:
    """The record says it evaluated exactly this policy file."""
    assert "policy_sha256" in record, (f"{name} has no policy_sha256: re-export the run with results/export.sh, "
                                       "which records the hash of the policy it evaluated")
    actual = policy_sha256(policy)
    assert record["policy_sha256"] == actual, (
        f"{name} evaluated the policy with sha256 {record['policy_sha256'][:16]}…, but {policy.parent.name}/"
        f"{policy.name} has sha256 {actual[:16]}…: the record and the policy file do not belong together")


def check_returns(returns, record: dict, name: str) -> None:
    """Re-run returns against the record's first ones, episode by episode, allowing the chaotic outlier."""
    tol, outliers = tolerance(record["env"])
    recorded = np.array(record["returns"][:len(returns)])
    returns = np.asarray(returns)
    misses = np.abs(returns - recorded) > tol
    table = "\n".join(f"    episode {i} (seed {record['seed'] + i}): re-run {r:10.3f}   recorded {c:10.3f}"
                      f"{'   <- differs' if m else ''}" for i, (r, c, m) in enumerate(zip(returns, recorded, misses)))
    assert misses.sum() <= outliers, (f"{name}: {misses.sum()} of {len(returns)} re-run episodes differ from the "
                                      f"record by more than {tol} (at most {outliers} may):\n{table}")


def load_record(folder: Path, which: str) -> dict:
    return json.loads((folder / which).read_text())


@pytest.mark.parametrize("folder,which", PAIRS, ids=IDS)
def test_committed_evaluation_is_of_the_policy_beside_it(folder, which):
    record, policy = load_record(folder, which), folder / RECORDS[which]
    check_identity(policy, record, f"{folder.name}/{which}")
    # and the folder, its config, its policy and the record agree on what was trained where
    meta = load_policy(policy).meta
    config = json.loads((folder / "config.json").read_text())
    assert folder.name == f"{config['run']['algo']}-{config['run']['env']}" == f"{meta['algo']}-{meta['env']}"
    assert record["env"] == meta["env"]
    returns = np.array(record["returns"])
    assert record["episodes"] == returns.size == 100
    summary = {"mean": returns.mean(), "std": returns.std(), "min": returns.min(), "max": returns.max()}
    for key, value in summary.items():           # returns are rounded to 3 decimals, the summary is not
        assert record[key] == pytest.approx(value, abs=1e-3), f"{folder.name}/{which}: {key}"


@pytest.mark.parametrize("folder,which", PAIRS, ids=IDS)
def test_committed_evaluation_reproduces(folder, which):
    record = load_record(folder, which)
    returns = rerun(folder / RECORDS[which], record["env"], record["seed"])
    check_returns(returns, record, f"{folder.name}/{which}")


def test_each_check_rejects_every_other_committed_policy():
    """Pair every committed policy with every record of the same environment that is not its own (TD3's
    walker policy with DDPG's eval.json, DDPG's best snapshot with DDPG's final eval.json, …): the hash
    check and the episode-by-episode check must each reject the pair. Re-runs are shared with the test
    above, so this costs no extra episodes."""
    policies = {folder / p: load_policy(folder / p).meta["env"] for folder in RESULTS for p in RECORDS.values()}
    wrong_pairs = 0
    for folder, which in PAIRS:
        record, name = load_record(folder, which), f"{folder.name}/{which}"
        for policy, env_id in policies.items():
            if env_id != record["env"] or policy_sha256(policy) == record.get("policy_sha256"):
                continue                       # another environment, or the very policy (TD3 Pendulum's
            wrong_pairs += 1                   # final and best are one policy)
            with pytest.raises(AssertionError, match="do not belong together"):
                check_identity(policy, record, name)
            if record["env"].startswith(SPARSE_PREFIXES):
                continue
            with pytest.raises(AssertionError, match="re-run episodes differ"):
                check_returns(rerun(policy, record["env"], record["seed"]), record, name)
    assert wrong_pairs >= 12, f"only {wrong_pairs} wrong pairings: are the results folders there?"


def test_results_folders_are_complete():
    assert RESULTS, "no committed results"
    for folder in RESULTS:
        for name in ("config.json", "progress.csv", "episodes.csv", "policy.npz", "best_policy.npz",
                     "curve.png", "eval.json", "eval_best.json"):
            assert (folder / name).is_file(), f"{folder.name}/{name} is missing"


# ---- sweeps: results/sweep-<algo>-<env>/<setting>/s<seed>/, written by results/export_sweep.sh ----------
SWEEP_RUNS = sorted(p.parent for p in (Path(__file__).parent.parent / "results").glob("sweep-*/*/s*/eval.json"))
SWEEP_PAIRS = [(run, which) for run in SWEEP_RUNS for which in RECORDS]
SWEEP_EPISODES = 2                             # re-run episodes per record: many records, the same checks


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
    assert (meta["algo"], meta["env"]) == (config["run"]["algo"], config["run"]["env"]) == (sweep["algo"], sweep["env"])
    assert run.name == f"s{config['run']['seed']}" and config["run"]["seed"] in sweep["seeds"]
    assert record["episodes"] == len(record["returns"]) == 100
    check_returns(rerun(policy, record["env"], record["seed"], SWEEP_EPISODES), record, name)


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
