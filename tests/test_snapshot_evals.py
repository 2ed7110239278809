"""results/snapshot_evals.py: every kept snapshot from --from on, evaluated on the same fresh episodes as
``tinyrl eval`` would, and the first one at or above --at-least."""

import json

import pytest
from conftest import finished_tiny_run, results_script

from tinyrl.evaluate import eval_policy_path


def test_snapshot_evals_records_each_snapshot_and_the_first_to_pass(tmp_path):
    run = finished_tiny_run(tmp_path / "run")                     # snapshots at 200 and 400 steps
    s = results_script("snapshot_evals")
    assert [step for step, _ in s.snapshots(run, 0)] == [200, 400] and [t for t, _ in s.snapshots(run, 201)] == [400]
    assert [t for t, _ in s.snapshots(run, 0, 399)] == [200]
    assert [t for t, _ in s.snapshots(run, 200, 400)] == [200, 400]
    out = tmp_path / "evals.json"
    assert s.main([str(run), "--from", "200", "--episodes", "2", "--seed", "7", "--at-least=-1e9",
                   "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert [r["step"] for r in record["snapshots"]] == [200, 400] and record["first_at_least_-1e+09"] == 200
    again, _ = eval_policy_path(run / "snapshots" / "policy-00000400.npz", None, episodes=2, seed=7)
    assert record["snapshots"][1]["mean"] == round(float(again.returns.mean()), 3)   # what tinyrl eval gives
    assert record["snapshots"][0]["success_rate"] is None and record["machine"]["cpu"]
    assert s.main([str(run), "--from", "200", "--episodes", "1", "--at-least", "0", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["first_at_least_0"] is None              # Pendulum's returns are < 0
    with pytest.raises(SystemExit):
        s.main([str(run), "--from", "600", "--at-least", "0", "--out", str(out)])   # no snapshot that late
    with pytest.raises(SystemExit):
        s.main([str(run), "--from", "201", "--to", "399", "--at-least", "0", "--out", str(out)])   # none between
