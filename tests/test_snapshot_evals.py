"""results/snapshot_evals.py: every kept snapshot from --from on, evaluated on the same fresh episodes as
``tinyrl eval`` would, and the first one at or above --at-least."""

import importlib.util
import json
from pathlib import Path

import pytest

from tinyrl.evaluate import eval_policy_path
from tinyrl.train import new_run, train


def script():
    path = Path(__file__).resolve().parents[1] / "results" / "snapshot_evals.py"
    spec = importlib.util.spec_from_file_location("snapshot_evals", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_snapshot_evals_records_each_snapshot_and_the_first_to_pass(tmp_path):
    run = new_run("td3", "Pendulum-v1", tmp_path / "run", agent_overrides={"hidden": [8], "start_steps": 50},
                  run_overrides={"steps": 300, "eval_every": 100, "eval_episodes": 1, "log_every": 100})
    train(run, progress=False)
    s = script()
    assert [step for step, _ in s.snapshots(run, 200)] == [200, 300]
    out = tmp_path / "evals.json"
    assert s.main([str(run), "--from", "200", "--episodes", "2", "--seed", "7", "--at-least=-1e9",
                   "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert [r["step"] for r in record["snapshots"]] == [200, 300] and record["first_at_least_-1e+09"] == 200
    again, _ = eval_policy_path(run / "snapshots" / "policy-00000300.npz", None, episodes=2, seed=7)
    assert record["snapshots"][1]["mean"] == round(float(again.returns.mean()), 3)   # what tinyrl eval gives
    assert record["snapshots"][0]["success_rate"] is None and record["machine"]["cpu"]
    assert s.main([str(run), "--from", "200", "--episodes", "1", "--at-least", "0", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["first_at_least_0"] is None              # Pendulum's returns are < 0
    with pytest.raises(SystemExit):
        s.main([str(run), "--from", "400", "--at-least", "0", "--out", str(out)])   # no snapshot that late
