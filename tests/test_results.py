"""The committed results reproduce: each results/<algo>-<env>/eval.json was produced by its policy.npz.

Greedy evaluation is deterministic given the seed and the CPU, so re-running the first episodes gives
the returns eval.json recorded. Pendulum is smooth: a last-bit difference in float32 BLAS results on
another CPU changes its returns by far less than 0.01. BipedalWalker is chaotic over 1,600 steps: such
a difference can send an episode elsewhere, so there the check is statistical — the re-run episodes
must be consistent with the recorded distribution (a different or broken policy is not)."""

import json
from pathlib import Path

import numpy as np
import pytest

from tinyrl.train import eval_policy_path

RESULTS = sorted(p.parent for p in (Path(__file__).parent.parent / "results").glob("*/eval.json"))


@pytest.mark.parametrize("folder", RESULTS, ids=[p.name for p in RESULTS])
@pytest.mark.parametrize("which", ["eval.json", "eval_best.json"])
def test_committed_evaluation_reproduces(folder, which):
    record = json.loads((folder / which).read_text())
    policy = folder / ("policy.npz" if which == "eval.json" else "best_policy.npz")
    result, env_id = eval_policy_path(policy, record["env"], episodes=3, seed=record["seed"])
    returns = result.returns
    recorded = np.array(record["returns"][:3])
    if env_id.startswith("Pendulum"):
        np.testing.assert_allclose(returns, recorded, atol=0.01)
    else:
        gap = abs(returns.mean() - recorded.mean())
        assert gap <= 4 * record["std"] / np.sqrt(3) + 1.0, f"re-run {returns} vs recorded {recorded}"
    assert record["episodes"] == len(record["returns"]) == 100
    assert record["mean"] == pytest.approx(np.mean(record["returns"]), abs=0.01)


def test_results_folders_are_complete():
    assert RESULTS, "no committed results"
    for folder in RESULTS:
        for name in ("config.json", "progress.csv", "episodes.csv", "policy.npz", "best_policy.npz",
                     "curve.png", "eval.json", "eval_best.json"):
            assert (folder / name).is_file(), f"{folder.name}/{name} is missing"
